"""The main job end to end at a small size: simulate, train, predict, evaluate, plan."""

import json
import shutil

import pytest

from fixtures.make_fixtures import FIXTURES, sim_config
from ropedyn.cli import main
from ropedyn.pipelines import demo

# The rope settles for at most 0.15 s of simulated time after each action (the default allows
# 1 s): a third of the simulation's cost, which is most of the demo's at these sizes.
FAST_SIM = ["--set", "sim.settle_max_time=0.15"]


def test_the_simulate_stage_simulates_the_files_the_flags_name(tmp_path, collect_calls) -> None:
    """The held-out file (seed + 1, never the shipped weights' seed 0) and, with --train, the
    training file first, each with the flags' size, workers and simulator settings; the
    fixtures the end-to-end test starts from are exactly those files."""
    sim = {"settle_max_time": 0.15}
    shipped = demo.DemoSettings(test_transitions=24, workers=1, sim=sim)
    trained = demo.DemoSettings(transitions=40, test_transitions=24, workers=1, sim=sim, train=True)
    for settings, expected in ((shipped, ("test.h5", 24, 1)), (trained, ("train.h5", 40, 0))):
        collect_calls.clear()
        with pytest.raises(KeyboardInterrupt):
            demo.run_demo(settings, tmp_path / "d", log=lambda _: None)
        assert collect_calls == [(*expected, 1, settings.sim_config())]
    for name, n, seed in (("tiny-train-40", 40, 0), ("tiny-test-24", 24, 1)):
        fixture = FIXTURES[name]
        assert (fixture.transitions, fixture.seed) == (n, seed)
        assert sim_config(fixture) == shipped.sim_config()


@pytest.mark.slow
def test_demo_runs_end_to_end(tmp_path, monkeypatch, capsys, tiny_reproduction_files) -> None:
    """First as a user runs it (the shipped weights, no training: the held-out set, the
    shipped lld beside copy and no-op, report.md), then with --train in the same folder,
    which keeps the held-out file and trains beside the shipped model. The data are the files
    the simulate stage writes (the tiny reproduction's, simulated once into tests/fixtures/),
    so the demo keeps them; the stage's own call of the simulator is tested above."""
    out = tmp_path / "demo"
    (out / "data").mkdir(parents=True)
    shutil.copyfile(tiny_reproduction_files["test"], out / "data" / "test.h5")
    shipped = ["demo", "--out", str(out), "--test-transitions", "24", "--trials", "2", *FAST_SIM]
    assert main([*shipped, "--workers", "1", "--models", "lld"]) == 0
    assert not (out / "data" / "train.h5").exists() and not (out / "runs").exists()
    metrics = json.loads((out / "evaluate" / "metrics.json").read_text())
    assert metrics["runs"]["lld"]["run_dir"] == "pretrained:default"
    plan = json.loads((out / "plan" / "plan.json").read_text())
    assert set(plan["baselines"]) == {"ground_truth", "random", "no_op"}
    report = (out / "report.md").read_text()
    for text in ("`copy`", "`no_op`", "pretrained", "plan/success.png", "Wall time"):
        assert text in report
    assert f"report: {out / 'report.md'}" in capsys.readouterr().out

    shutil.copyfile(tiny_reproduction_files["train"], out / "data" / "train.h5")
    argv = ["demo", "--out", str(out), "--transitions", "40", "--test-transitions", "24"]
    argv += ["--epochs", "1", "--trials", "2", "--workers", "1", "--models", "lld", "--train"]
    argv += FAST_SIM
    assert main(argv) == 0
    said = capsys.readouterr().out
    assert said.count("exists, reused") == 2  # the two files
    # the shipped model's trials are kept from the first call: only the new run is planned
    assert "planning with pretrained-lld (" in said and "trials kept from an earlier call" in said
    assert "planning with lld (" not in said
    metrics = json.loads((out / "evaluate" / "metrics.json").read_text())["runs"]["lld"]
    assert metrics["steps"] == list(range(1, 11))
    plan = json.loads((out / "plan" / "plan.json").read_text())
    assert plan["baselines"]["ground_truth"]["closed_loop"]["iou"]["mean"] > 0.99
    for name in ("predict.png", "evaluate/comparison.png", "plan/overlay.png", "report.md"):
        assert (out / name).stat().st_size > 0
    runs = json.loads((out / "evaluate" / "metrics.json").read_text())["runs"]
    assert set(runs) == {"lld", "pretrained-lld"}  # trained here, beside the shipped one
    assert "settle_max_time=0.15" in (out / "report.md").read_text()
    # a second run reuses the simulated data and the finished training run: neither is done
    # again (its prediction, evaluation and planning are the first run's, stubbed here)
    import importlib

    collect = importlib.import_module("ropedyn.sim.collect")  # the module, not the function

    def never(*args, **kwargs):
        raise AssertionError("the second demo run simulated again")

    best = out / "runs" / "lld" / "checkpoints" / "best.pt"
    trained_at = best.stat().st_mtime_ns
    first = {"metrics": json.loads((out / "evaluate" / "metrics.json").read_text()), "plan": plan}
    monkeypatch.setattr(collect, "collect", never)
    monkeypatch.setattr(demo, "_predict", lambda *args: None)
    monkeypatch.setattr(demo, "_evaluate", lambda *args: first["metrics"])
    monkeypatch.setattr(demo, "_plan", lambda *args: first["plan"])
    capsys.readouterr()
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert printed.count("exists, reused") == 2
    assert best.stat().st_mtime_ns == trained_at  # the finished run was kept
    # other settings than the files were made with are refused, not silently reused
    assert main([*argv[:-2], "--set", "sim.settle_max_time=0.2"]) == 2
    assert "simulated with other simulator settings (settle_max_time)" in capsys.readouterr().err
    bigger = [*argv]
    bigger[bigger.index("--test-transitions") + 1] = "30"
    assert main(bigger) == 2
    assert "holds a run of 24 transitions, not 30; remove it" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--epochs", "-1"], "--epochs must be at least 1, got -1"),
        (["--models", "nosuch"], "--models: unknown model 'nosuch'; choose from lld"),
        (["--models", "lld", "lld"], "--models names lld more than once"),
        (["--trials", "0"], "--trials must be at least 1, got 0"),
        (["--transitions", "0"], "--transitions must be at least 1, got 0"),
        (["--workers", "0"], "--workers must be at least 1, got 0"),
        (["--test-transitions", "5"], "--test-transitions must be at least 10"),
        (["--test-transitions", "20", "--trials", "30"], "--trials 30 is more than the 20"),
        (["--set", "sim.nope=1"], "--set sim: unknown SimConfig fields: nope"),
        (["--set", "trials=3"], "--set trials: demo sets simulator fields, as sim.FIELD"),
    ],
)
def test_bad_arguments_are_refused_before_simulating(
    tmp_path, monkeypatch, capsys, extra, message
) -> None:
    def never(*args, **kwargs):
        raise AssertionError("the demo simulated before checking its flags")

    monkeypatch.setattr(demo, "_simulate", never)
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ropedyn demo: error: {message}") and err.count("\n") == 1
    assert not out.exists()
    out.write_text("a file")
    assert main(["demo", "--out", str(out)]) == 2
    assert f"--out {out} is a file, not a folder" in capsys.readouterr().err


@pytest.mark.slow
def test_models_without_shipped_weights_need_train(tmp_path, capsys) -> None:
    assert main(["demo", "--out", str(tmp_path / "d"), "--models", "e2c"]) == 2
    assert "--models: no shipped weights for 'e2c'" in capsys.readouterr().err
