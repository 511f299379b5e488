"""torch threads of the commands that evaluate and plan in their own process (demo, reproduce)."""

from __future__ import annotations

import pytest
import torch

from ropedyn.cli import main
from ropedyn.pipelines import demo, reproduce, scales
from ropedyn.threads import torch_threads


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
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="threads must be an integer >= 0"):
            with torch_threads(bad):
                pass


@pytest.mark.parametrize(("threads", "inside"), [(1, 1), (0, 2)])
def test_demo_and_reproduce_evaluate_and_plan_at_their_thread_count(
    tmp_path, monkeypatch, threads, inside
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
    demo.run_demo(demo.DemoSettings(threads=threads), tmp_path / "demo")
    reproduce.run_reproduce(scales.SCALES["tiny"], tmp_path / "repro", threads=threads)
    assert seen == {"demo": inside, "reproduce": inside}
    assert torch.get_num_threads() == 2


def test_the_default_is_one_thread_and_the_flags_are_checked(tmp_path, capsys) -> None:
    assert demo.DemoSettings().threads == 1
    for command in ("demo", "reproduce"):
        out = tmp_path / command
        assert main([command, "--out", str(out), "--threads", "-1"]) == 2
        assert "--threads must be >= 0 (0: torch's default), got -1" in capsys.readouterr().err
        assert not out.exists()
