"""torch threads: `auto` from the cores and the load, counts, and the commands that set them."""

from __future__ import annotations

import pytest
import torch

from ropedyn import threads
from ropedyn.cli import main
from ropedyn.config import get_preset
from ropedyn.models import build_model
from ropedyn.pipelines import demo, reproduce, scales
from ropedyn.threads import auto_threads, resolve_threads, torch_threads


def test_torch_threads_sets_and_restores_the_count() -> None:
    torch.set_num_threads(2)
    with torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == 2
    with torch_threads(0):  # torch's count, as it is
        assert torch.get_num_threads() == 2
    with pytest.raises(RuntimeError, match="inside"), torch_threads(1):
        raise RuntimeError("inside")
    assert torch.get_num_threads() == 2  # restored after an error too
    for bad in (-1, 1.5, True, "two", 10**6):
        with pytest.raises(ValueError, match="threads must be"):
            with torch_threads(bad):
                pass


@pytest.mark.parametrize(
    ("cores", "load", "share", "count"),
    [
        (2, 0.05, 1, 2),  # idle: both cores
        (2, 1.3, 1, 1),  # another process holds a core
        (2, 7.0, 1, 1),  # overloaded: still one
        (2, None, 1, 2),  # no load average on this OS: the cores
        (8, 2.6, 1, 5),
        (8, 0.0, 2, 4),  # two jobs side by side split the cores
        (2, 0.0, 4, 1),
    ],
)
def test_auto_takes_the_free_cores_and_at_least_one(monkeypatch, cores, load, share, count) -> None:
    monkeypatch.setattr(threads, "available_cores", lambda: cores)
    monkeypatch.setattr(threads, "machine_load", lambda: load)
    chosen, why = auto_threads(share)
    assert chosen == count
    assert why.startswith(f"auto: {cores} cores")
    assert resolve_threads(3) == (3, "asked for")


def test_auto_under_torchrun_shares_the_cores_between_local_ranks(monkeypatch) -> None:
    monkeypatch.setattr(threads, "available_cores", lambda: 8)
    monkeypatch.setattr(threads, "machine_load", lambda: 0.0)
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "4")
    assert auto_threads()[0] == 2


def test_one_and_two_threads_compute_the_same_bits() -> None:
    """`auto` changes how long a run takes, not what it computes (docs/reliability.md): the
    default model's ten-step rollout and its gradients at one and two threads."""

    def run(count: int):
        torch.set_num_threads(count)
        torch.manual_seed(0)
        config = get_preset("default")
        model = build_model(config.model, config.model_config)
        x = (torch.rand(16, 1, 50, 50) > 0.9).float()
        u = torch.rand(16, 3, 4) * torch.tensor([50.0, 50.0, 0.1, 6.28])
        out = model.rollout(x, u, mode="latent")
        out.sum().backward()
        return out.detach(), [p.grad for p in model.parameters() if p.grad is not None]

    (a, grads_a), (b, grads_b) = run(1), run(2)
    assert torch.equal(a, b)
    assert all(torch.equal(x, y) for x, y in zip(grads_a, grads_b, strict=True))


@pytest.mark.parametrize(("count", "inside"), [(1, 1), (0, 2)])
def test_demo_and_reproduce_evaluate_and_plan_at_their_thread_count(
    tmp_path, monkeypatch, count, inside
) -> None:
    seen = {}

    def record(name):
        def stages(*args, **kwargs):
            seen[name] = torch.get_num_threads()
            return {}

        return stages

    monkeypatch.setattr(demo, "_run", record("demo"))
    monkeypatch.setattr(reproduce, "_reproduce", record("reproduce"))
    torch.set_num_threads(2)
    demo.run_demo(demo.DemoSettings(threads=count), tmp_path / "demo")
    reproduce.run_reproduce(scales.SCALES["tiny"], tmp_path / "repro", threads=count)
    assert seen == {"demo": inside, "reproduce": inside}
    assert torch.get_num_threads() == 2


def test_the_default_is_auto_and_the_flags_are_checked(tmp_path, capsys) -> None:
    assert demo.DemoSettings().threads == "auto"
    for command in ("demo", "reproduce"):
        out = tmp_path / command
        assert main([command, "--out", str(out), "--threads", "-1"]) == 2
        err = capsys.readouterr().err
        assert "--threads must be 'auto' or an integer >= 0 (0: torch's default), got -1" in err
        assert not out.exists()
    with pytest.raises(SystemExit):
        main(["evaluate", "--runs", "r", "--data", "d.h5", "--out", "o", "--threads", "two"])
    assert "'auto' or an integer, got 'two'" in capsys.readouterr().err


def test_a_job_graph_splits_auto_threads_between_its_workers(monkeypatch) -> None:
    from ropedyn.distributed.jobs import TrainJob, _threads_shared

    monkeypatch.setattr(threads, "available_cores", lambda: 2)
    monkeypatch.setattr(threads, "machine_load", lambda: 0.0)
    config = get_preset("default").to_dict()
    job = TrainJob("lld", config, "train.h5", "runs/lld")
    assert _threads_shared(job, 2).config["train"]["num_threads"] == 1  # two jobs, two cores
    assert _threads_shared(job, 1).config["train"]["num_threads"] == 2
    fixed = TrainJob("g", {**config, "train": {**config["train"], "num_threads": 3}}, "t", "r")
    assert _threads_shared(fixed, 2) is fixed  # a count is kept
