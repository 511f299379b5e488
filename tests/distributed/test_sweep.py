"""`ropedyn sweep`: a grid of tiny train + evaluate jobs completes, resumes and reports."""

from __future__ import annotations

import json

import pytest

from ropedyn.cli import main
from ropedyn.commands.sweep import parse_grid
from ropedyn.config import get_preset
from ropedyn.distributed.sweep import grid_jobs, run_name
from ropedyn.errors import CommandError

TINY = {"train.epochs_autoencoder": 1, "train.epochs_dynamics": 1, "train.progress": False}


def test_parse_grid_reads_lists_and_comma_separated_values():
    grid = parse_grid(["train.seed=0,1", 'model=["lld","global"]', "train.lr=1e-3"])
    assert grid == {"train.seed": [0, 1], "model": ["lld", "global"], "train.lr": [0.001]}
    assert parse_grid(["model_config.encoder_channels=[[8,8,16,16,16],[4,4,8,8,8]]"]) == {
        "model_config.encoder_channels": [[8, 8, 16, 16, 16], [4, 4, 8, 8, 8]]
    }
    with pytest.raises(CommandError, match="expected KEY=V1,V2"):
        parse_grid(["train.seed"])
    with pytest.raises(CommandError, match="given twice"):
        parse_grid(["train.seed=0", "train.seed=1"])


def test_grid_jobs_one_per_combination_with_readable_names(tmp_path):
    base = get_preset("tiny")
    jobs = grid_jobs(base, {"model": ["lld", "global"], "train.seed": [0, 1]}, "d.h5", tmp_path)
    assert [j.name for j in jobs] == [
        "model-lld_seed-0",
        "model-lld_seed-1",
        "model-global_seed-0",
        "model-global_seed-1",
    ]
    assert jobs[3].config["model"] == "global" and jobs[3].config["train"]["seed"] == 1
    assert run_name({"model_config.encoder_channels": [8, 8]}) == "encoder_channels-8x8"
    with pytest.raises(ValueError, match="unknown config key"):
        grid_jobs(base, {"train.sede": [0]}, "d.h5", tmp_path)
    with pytest.raises(ValueError, match="given twice"):
        grid_jobs(base, {"train.seed": [0, 0]}, "d.h5", tmp_path)


def test_a_grid_over_models_gives_each_its_familys_preset(tmp_path):
    """A family's own defaults (its registered preset keys) come with it when a grid varies
    the model; what the base sets beyond its preset is kept for every job."""
    import ropedyn.models  # noqa: F401  (registers the families)
    from ropedyn.config import preset_for

    base = preset_for("tiny", "lld").with_overrides({"train.seed": 5})
    jobs = grid_jobs(base, {"model": ["lld", "centreline"]}, "d.h5", tmp_path)
    lld, centreline = (j.config for j in jobs)
    assert lld == base.to_dict()
    assert centreline["model_config"]["centreline"]["hidden"] == 16  # the family's tiny preset
    assert centreline["train"]["window"] == 2 and centreline["train"]["seed"] == 5


@pytest.mark.slow
def test_a_sweep_of_two_jobs_completes_and_resumes(tiny_h5, long_h5, tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = [
        "sweep",
        "--data",
        str(tiny_h5),
        "--test",
        str(long_h5),
        "--out",
        str(out),
        "--preset",
        "tiny",
        "--grid",
        "model=lld,global",
        "--workers",
        "2",
    ]
    argv += [
        item for key, value in TINY.items() for item in ("--set", f"{key}={json.dumps(value)}")
    ]
    assert main(argv) == 0
    summary = json.loads((out / "sweep.json").read_text())
    assert [r["run"] for r in summary["runs"]] == ["model-lld", "model-global"]
    for row in summary["runs"]:
        assert (out / row["run"] / "checkpoints" / "best.pt").is_file()
        assert (out / row["run"] / "evaluate" / "metrics.json").is_file()
        ev = row["result"]["evaluation"]
        assert len(ev[row["run"]]["iou"]) == 10 and len(ev["copy"]["iou"]) == 10
    table = (out / "sweep.md").read_text()
    assert "| `copy` |" in table and "| global |" in table
    capsys.readouterr()
    # the rerun keeps both runs (in this process: a finished run needs no worker of its own)
    argv[argv.index("--workers") + 1] = "1"
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert text.count("finished before, kept") == 2
    again = json.loads((out / "sweep.json").read_text())
    assert [r["result"]["epochs_now"] for r in again["runs"]] == [0, 0]


def test_sweep_flags_are_checked_before_anything_runs(tiny_h5, tmp_path):
    base = ["sweep", "--data", str(tiny_h5), "--out", str(tmp_path / "s"), "--preset", "tiny"]
    assert main([*base, "--grid", "train.sede=0,1"]) != 0
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("command", ["sweep", "reproduce"])
def test_ray_missing_is_one_line_before_anything_runs(
    command, tiny_h5, tmp_path, monkeypatch, capsys
):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    out = tmp_path / "out"
    argv = {
        "sweep": ["sweep", "--data", str(tiny_h5), "--grid", "train.seed=0"],
        "reproduce": ["reproduce", "--scale", "tiny"],
    }[command]
    assert main([*argv, "--out", str(out), "--ray"]) != 0
    assert 'pip install "ropedyn[distributed]"' in capsys.readouterr().err
    assert not out.exists()


def test_grid_keys_by_their_old_names_are_recorded_as_given(tmp_path):
    """A key the config moved into a section (model_config.rank) names its runs and rows.
    (The rows are what a sweep records whether its jobs finish or fail: here they fail at
    once, on a data file that is not there.)"""
    from ropedyn.distributed.jobs import JobsFailed
    from ropedyn.distributed.sweep import run_sweep

    grid = {"model_config.rank": [2, 3]}
    base = get_preset("tiny").with_overrides(TINY)
    jobs = grid_jobs(base, grid, tmp_path / "missing.h5", tmp_path / "s")
    assert [j.config["model_config"]["latent_dynamics"]["rank"] for j in jobs] == [2, 3]
    with pytest.raises(JobsFailed, match="data file not found"):
        run_sweep(jobs, tmp_path / "s", grid, workers=1, log=lambda _: None)
    summary = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert [r["values"] for r in summary["runs"]] == [
        {"model_config.rank": 2},
        {"model_config.rank": 3},
    ]
    assert [r["run"] for r in summary["runs"]] == ["rank-2", "rank-3"]
    assert (tmp_path / "s" / "sweep.md").read_text().startswith("| model_config.rank |")
