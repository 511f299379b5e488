"""The main job end to end at a small size: simulate, train, predict, evaluate, plan."""

import json

import pytest

from ropedyn.cli import main
from ropedyn.pipelines import demo


@pytest.mark.slow
def test_demo_runs_end_to_end(tmp_path) -> None:
    out = tmp_path / "demo"
    argv = [
        "demo",
        "--out",
        str(out),
        "--transitions",
        "40",
        "--test-transitions",
        "20",
        "--epochs",
        "1",
        "--trials",
        "2",
        "--workers",
        "1",
        "--models",
        "lld",
        "--train",
    ]
    assert main(argv) == 0
    metrics = json.loads((out / "evaluate" / "metrics.json").read_text())["runs"]["lld"]
    assert metrics["steps"] == list(range(1, 11))
    plan = json.loads((out / "plan" / "plan.json").read_text())
    assert plan["baselines"]["ground_truth"]["closed_loop"]["iou"]["mean"] > 0.99
    for name in ("predict.png", "evaluate/comparison.png", "plan/overlay.png", "report.md"):
        assert (out / name).stat().st_size > 0
    runs = json.loads((out / "evaluate" / "metrics.json").read_text())["runs"]
    assert set(runs) == {"lld", "pretrained-lld"}  # trained here, beside the shipped one
    # a second run reuses the simulated data and the finished training runs
    assert main(argv) == 0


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


def test_demo_uses_the_shipped_weights_by_default(tmp_path, capsys) -> None:
    """No training: a fresh held-out set, the shipped lld beside copy and no-op, report.md."""
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--test-transitions", "20", "--trials", "2"]
    assert main(argv + ["--workers", "1", "--models", "lld"]) == 0
    assert not (out / "data" / "train.h5").exists() and not (out / "runs").exists()
    metrics = json.loads((out / "evaluate" / "metrics.json").read_text())
    assert metrics["runs"]["lld"]["run_dir"] == "pretrained:default"
    plan = json.loads((out / "plan" / "plan.json").read_text())
    assert set(plan["baselines"]) == {"ground_truth", "random", "no_op"}
    report = (out / "report.md").read_text()
    for text in ("`copy`", "`no_op`", "pretrained", "plan/success.png", "Wall time"):
        assert text in report
    assert f"report: {out / 'report.md'}" in capsys.readouterr().out


def test_models_without_shipped_weights_need_train(tmp_path, capsys) -> None:
    assert main(["demo", "--out", str(tmp_path / "d"), "--models", "e2c"]) == 2
    assert "--models: no shipped weights for 'e2c'" in capsys.readouterr().err
