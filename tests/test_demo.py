"""The main job end to end at a small size: simulate, train, predict, evaluate, plan."""

import json

import pytest

from ropedyn.cli import main


@pytest.mark.slow
def test_demo_runs_end_to_end(tmp_path) -> None:
    out = tmp_path / "demo"
    argv = [
        "demo",
        "--out",
        str(out),
        "--transitions",
        "150",
        "--test-transitions",
        "40",
        "--epochs",
        "1",
        "--trials",
        "2",
        "--workers",
        "1",
        "--models",
        "lld",
    ]
    assert main(argv) == 0
    metrics = json.loads((out / "evaluate" / "metrics.json").read_text())["runs"]["lld"]
    assert metrics["steps"] == list(range(1, 11))
    plan = json.loads((out / "plan" / "plan.json").read_text())
    assert plan["baselines"]["ground_truth"]["closed_loop"]["iou"]["mean"] > 0.99
    for name in ("predict.png", "evaluate/comparison.png", "plan/overlay.png"):
        assert (out / name).stat().st_size > 0
    # a second run reuses the simulated data and the finished training runs
    assert main(argv) == 0
