"""`ropedyn reproduce` end to end at the tiny scale, its resume, and its report's content."""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, replace
from pathlib import Path

import pytest

from fixtures.make_fixtures import FIXTURES, sim_config
from ropedyn.pipelines import reproduce_report
from ropedyn.pipelines.reproduce import run_reproduce, training_jobs
from ropedyn.pipelines.scales import BEYOND, COMPARED, SCALES

pytestmark = pytest.mark.slow
TINY = SCALES["tiny"]


@pytest.fixture(scope="module")
def done(tmp_path_factory, tiny_reproduction_files):
    """One tiny reproduction, run once for the module: (folder, its log lines). Its data are
    the files its simulate stage writes, simulated once into tests/fixtures/ (byte for byte
    the same: `make_fixtures.py --check`), so the stage keeps them; the stage's own call of
    the simulator is tested apart (test_the_simulate_stage_simulates_what_the_scale_names).
    One job at a time, in this process: the suite's other worker has the other core, and the
    process pool is tested apart (tests/distributed/test_jobs.py)."""
    out = tmp_path_factory.mktemp("repro") / "tiny"
    (out / "data").mkdir(parents=True)
    for split, path in tiny_reproduction_files.items():
        shutil.copyfile(path, out / "data" / f"{split}.h5")
    lines: list[str] = []
    run_reproduce(TINY, out, workers=1, log=lines.append)
    return out, lines


def test_the_simulate_stage_simulates_what_the_scale_names(tmp_path, collect_calls):
    """Without data, the stage simulates each file with the scale's size, seed and simulator
    settings (and the --workers count); with it, kept_file_problem decides (tests below)."""
    with pytest.raises(KeyboardInterrupt):
        run_reproduce(TINY, tmp_path / "r", workers=2, log=lambda _: None)
    assert collect_calls == [("train.h5", TINY.transitions, 0, 2, TINY.sim_config())]
    for name, n, seed in (
        ("tiny-train-40", TINY.transitions, 0),
        ("tiny-test-24", TINY.test_transitions, 1),
    ):
        fixture = FIXTURES[name]
        assert (fixture.transitions, fixture.seed) == (n, seed)
        assert sim_config(fixture) == TINY.sim_config()


def test_every_stage_writes_its_files(done):
    out, lines = done
    for name in (
        "report.md",
        "results.json",
        "prediction.csv",
        "planning.csv",
        "ablations.csv",
        "ablations.png",
        "success.png",
        "stages.json",
        "runs/jobs.json",
        "plan/baselines.json",
    ):
        assert (out / name).is_file(), name
    stages = json.loads((out / "stages.json").read_text())
    assert set(stages) == {"simulate", "train", "evaluate", "plan", "report"}
    assert all(s["done"] and s["seconds"] >= 0 for s in stages.values())
    assert [line.split("]")[0] for line in lines if line.startswith("[")] == [
        f"[{i}/5" for i in range(1, 6)
    ]


def test_every_job_trained_and_evaluated(done):
    out, _ = done
    jobs = training_jobs(TINY, out / "data" / "train.h5", out / "runs")
    trained = json.loads((out / "runs" / "jobs.json").read_text())
    assert list(trained) == [j.name for j in jobs]
    assert {"ae", *COMPARED, "lld-p8", "lld-q4", *BEYOND} == set(trained)
    assert all(t["epochs"] >= 1 for t in trained.values())
    for mode in ("image", "latent"):
        metrics = json.loads((out / "evaluate" / mode / "metrics.json").read_text())
        assert set(metrics["runs"]) == set(trained) - {"ae"}
        assert metrics["evaluation"]["mode"] == mode


def test_report_numbers_are_those_of_the_result_files(done):
    out, _ = done
    report = (out / "report.md").read_text()
    results = json.loads((out / "results.json").read_text())
    metrics = json.loads((out / "evaluate" / "image" / "metrics.json").read_text())
    copy_iou = metrics["baselines"]["copy"]["iou"]["mean"]
    assert results["prediction"]["image"]["copy"]["iou"] == copy_iou
    assert results["prediction"]["image"]["lld"]["iou"] == metrics["runs"]["lld"]["iou"]["mean"]
    # the copy row of the first IoU table carries the file's numbers, formatted
    row = next(line for line in report.splitlines() if line.startswith("| `copy` |"))
    assert row.split("|")[2].strip() == f"{copy_iou[0]:.3f}"
    no_op = json.loads((out / "plan" / "baselines.json").read_text())["baselines"]["no_op"]
    assert results["planning"]["no_op"]["iou"] == no_op["closed_loop"]["iou"]["mean"]
    assert f"| `no_op` | {no_op['closed_loop']['iou']['mean']:.3f} |" in report
    planned = json.loads((out / "plan" / "lld.json").read_text())
    assert results["planning"]["lld"]["iou"] == planned["closed_loop"]["iou"]["mean"]
    for name in COMPARED:
        assert f"| `{name}` |" in report
    # the compared runs are planned on goals, the ablation runs on one-step goals only
    assert results["planning"]["lld"]["goals"] and not results["planning"]["lld-p8"]["goals"]
    # the models beyond the paper: their own section, after the claims, with lld and copy
    beyond = report[report.index("## Beyond the paper") : report.index("## Run")]
    assert report.index("## The paper's claims") < report.index("## Beyond the paper")
    iou = metrics["runs"]["centreline"]["iou"]["mean"]  # its first table: IoU, image mode
    row = next(line for line in beyond.splitlines() if line.startswith("| `centreline` |"))
    assert row.split("|")[2].strip().strip("*") == f"{iou[0]:.3f}"
    for name in ("centreline", "lld", "copy"):
        assert f"| `{name}` |" in beyond
    assert results["planning"]["centreline"]["goals"]
    assert not any(c["claim"] == "centreline" for c in results["claims"])


def test_the_scale_sets_the_planners_search(done):
    """The tiny scale's small CEM and few random draws are what every plan ran with."""
    settings = json.loads((done[0] / "plan" / "baselines.json").read_text())["settings"]
    defaults = asdict(SCALES["full"].cem_config())  # the planner's own
    assert settings["cem"] == {**defaults, **TINY.cem} != defaults
    assert settings["random_draws"] == TINY.random_draws
    with pytest.raises(ValueError, match="cem"):
        replace(TINY, cem={"population": 0})
    with pytest.raises(ValueError, match="cem"):
        replace(TINY, cem={"populaton": 20})


def test_report_has_ablations_and_a_verdict_per_claim(done):
    out, _ = done
    report = (out / "report.md").read_text()
    results = json.loads((out / "results.json").read_text())
    assert [r["size"] for r in results["ablations"]["latent_state"]] == [8, 16]
    assert [r["run"] for r in results["ablations"]["latent_action"]] == ["lld-q4", "lld"]
    claims = {c["claim"]: c for c in results["claims"]}
    assert {"local", "order", "action_ae", "e2c", "e2c++"} <= set(claims)
    for claim in claims.values():
        assert claim["verdict"] in ("supported", "not supported", "mixed", "level")
        assert claim["sentence"] in report
    assert "Latent state size" in report and "| 8 | `lld-p8` |" in report


def test_a_rerun_redoes_nothing(done, tmp_path):
    out = tmp_path / "again"
    shutil.copytree(done[0], out)
    metrics = out / "evaluate" / "image" / "metrics.json"
    before = metrics.stat().st_mtime_ns
    lines: list[str] = []
    run_reproduce(TINY, out, workers=1, log=lines.append)
    text = "\n".join(lines)
    assert text.count("finished before, kept") == len(training_jobs(TINY, "x", "y"))
    assert "simulated before, kept" in text and "evaluated before, kept" in text
    assert "every candidate was planned before, kept" in text
    assert metrics.stat().st_mtime_ns == before


def test_a_folder_of_another_scale_is_refused(done, tmp_path):
    out = tmp_path / "other"
    shutil.copytree(done[0], out)
    with pytest.raises(ValueError, match="scale 'tiny' with other settings"):
        run_reproduce(replace(TINY, plan_trials=3), out, workers=1, log=lambda _: None)


def test_a_data_file_of_another_seed_is_refused(done, tmp_path):
    out = tmp_path / "seed"
    (out / "data").mkdir(parents=True)
    shutil.copy(done[0] / "data" / "test.h5", out / "data" / "train.h5")  # seed 1, 24
    with pytest.raises(ValueError, match="train.h5 was simulated with seed 1, not 0; move it away"):
        run_reproduce(TINY, out, workers=1, log=lambda _: None)


def _pred(iou: float, chamfer: float) -> dict:
    return {"iou_mean": iou, "chamfer_mean": chamfer}


@pytest.mark.parametrize(
    ("lld", "glob", "closed", "verdict"),
    [
        ((0.30, 1.0), (0.20, 1.5), (0.45, 0.30), "supported"),
        ((0.20, 1.5), (0.30, 1.0), (0.30, 0.45), "not supported"),
        ((0.30, 1.5), (0.20, 1.0), (0.45, 0.30), "mixed"),
        ((0.300, 1.00), (0.298, 1.02), (0.450, 0.445), "level"),
        ((0.300, 1.00), (0.298, 1.50), (0.450, 0.445), "supported"),  # the rest is level
    ],
)
def test_verdicts(lld, glob, closed, verdict):
    pred = {"lld": _pred(*lld), "global": _pred(*glob)}
    planned = {"lld": {"iou": closed[0]}, "global": {"iou": closed[1]}}
    claims = reproduce_report.verdicts(pred, planned, {"latent_state": {}, "latent_action": {}})
    assert [c["claim"] for c in claims] == ["local"]
    assert claims[0]["verdict"] == verdict


def test_size_claims_compare_small_sizes_with_large_ones():
    pred = {
        "lld-p10": _pred(0.05, 5.0),
        "lld-p20": _pred(0.10, 3.0),
        "lld": _pred(0.30, 1.0),
        "lld-p160": _pred(0.29, 1.1),
    }
    sizes = {
        "latent_state": {10: "lld-p10", 20: "lld-p20", 80: "lld", 160: "lld-p160"},
        "latent_action": {},
    }
    (claim,) = reproduce_report.verdicts(pred, {}, sizes)
    assert claim["claim"] == "latent_state_small" and claim["verdict"] == "supported"
    pred["lld-p20"] = _pred(0.288, 1.12)  # a small size as good as the worst large one
    (claim,) = reproduce_report.verdicts(pred, {}, sizes)
    assert claim["verdict"] == "level"
    pred["lld-p20"] = _pred(0.32, 0.9)  # better than every large one
    (claim,) = reproduce_report.verdicts(pred, {}, sizes)
    assert claim["verdict"] == "not supported"


def test_reproduce_flags_are_checked_before_anything_runs(tmp_path, capsys):
    from ropedyn.cli import main

    file = tmp_path / "a-file"
    file.write_text("")
    assert main(["reproduce", "--out", str(file), "--scale", "tiny"]) != 0
    assert "is a file, not a folder" in capsys.readouterr().err
    assert main(["reproduce", "--out", str(tmp_path / "r"), "--workers", "0"]) != 0
    assert "--workers must be an integer >= 1, got 0" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_a_partial_report_leaves_unfinished_runs_out_and_the_full_call_trains_them(done, tmp_path):
    out = tmp_path / "partial"
    shutil.copytree(done[0], out)
    shutil.rmtree(out / "runs" / "lld-q4")  # as if its job had not started yet
    (out / "runs" / "e2c" / "checkpoints" / "last.pt").unlink()  # nor this one finished
    (out / "runs" / "e2c" / "checkpoints" / "best.pt").unlink()
    stages = (out / "stages.json").read_text()
    lines: list[str] = []
    tree = run_reproduce(TINY, out, workers=1, log=lines.append, partial=True)
    assert tree["missing_runs"] == ["e2c", "lld-q4"]
    assert "partial: 8 of 10 runs finished" in "\n".join(lines)
    assert not (out / "runs" / "lld-q4").exists()  # nothing trained
    assert (out / "stages.json").read_text() == stages  # left to the call that trains
    report = (out / "report.md").read_text()
    assert "**Partial report**: 2 runs had not finished training" in report
    assert "| `e2c` |" not in report and "| `e2c++` |" in report
    assert [r["run"] for r in tree["ablations"]["latent_action"]] == ["lld"]
    # the full call then trains the lost runs and redoes what depends on them, keeping every
    # other run and plan
    shutil.rmtree(out / "runs" / "e2c")  # results without checkpoints are refused, not resumed
    lines.clear()
    run_reproduce(TINY, out, workers=1, log=lines.append)
    text = "\n".join(lines)
    assert "train lld-q4: 2 epochs" in text and "train e2c: 1 epochs" in text
    assert "train lld: finished before, kept" in text
    assert "image: evaluating" in text  # the new checkpoints are newer than metrics.json
    assert "plan lld-q4: planning" in text and "plan e2c: planning" in text
    assert "plan lld: done before, kept" in text
    assert "| `e2c` |" in (out / "report.md").read_text()


def test_stage_time_survives_a_killed_call(tmp_path) -> None:
    import time

    from ropedyn.pipelines.reproduce import Stages

    path = tmp_path / "stages.json"
    first = Stages(path, log=lambda m: None)
    first.start(2, "train", "jobs")
    time.sleep(0.05)
    first.progress()  # as after a job event; then the call is killed: no finish
    written = json.loads(path.read_text())["train"]
    assert written["seconds"] >= 0.05 and "done" not in written
    second = Stages(path, log=lambda m: None)  # the rerun resumes the stage
    second.start(2, "train", "jobs")
    time.sleep(0.02)
    second.finish("train")
    total = json.loads(path.read_text())["train"]
    assert total["done"] is True
    assert total["seconds"] >= written["seconds"] + 0.02  # both calls' time, not only the last


def test_a_scale_sets_rigid_copies_of_every_job_or_leaves_the_presets() -> None:
    from ropedyn.config import for_model, get_preset

    full = training_jobs(SCALES["full"], "x.h5", "runs")
    small = training_jobs(SCALES["small"], "x.h5", "runs")
    preset = get_preset("default").train.augment_world
    assert preset > 0
    paper = [job for job in full if job.name not in BEYOND]
    assert {job.config["train"]["augment_world"] for job in paper} == {preset}
    (centreline,) = [job for job in full if job.name == "centreline"]
    family = for_model(get_preset("default"), "centreline").train.augment_world
    assert centreline.config["train"]["augment_world"] == family == 0
    assert centreline.config["model"] == "centreline"
    assert {job.config["train"]["augment_world"] for job in small} == {0}
    with pytest.raises(ValueError, match="augment_world"):
        replace(SCALES["small"], augment_world=-1)


def test_the_full_scale_reports_on_the_sealed_file_and_the_others_on_the_next_seed() -> None:
    from ropedyn.pipelines.scales import SEALED_SEED

    assert SCALES["full"].held_out_seed == SEALED_SEED != SCALES["full"].seed
    assert TINY.held_out_seed == SCALES["small"].held_out_seed == 1
    docs = (Path(__file__).resolve().parents[2] / "docs" / "evaluation.md").read_text()
    assert f"--transitions 2000 --seed {SEALED_SEED}" in docs  # the sealed file users simulate
    with pytest.raises(ValueError, match="another seed than training"):
        replace(TINY, test_seed=TINY.seed)


def test_a_folder_written_before_the_held_out_seed_existed_is_the_same_scale(tmp_path) -> None:
    from ropedyn.pipelines.reproduce import _check_same_scale

    out = tmp_path / "old"
    out.mkdir()
    _check_same_scale(out, TINY)
    small = SCALES["small"]
    _check_same_scale(tmp_path, small)
    written = json.loads((tmp_path / "scale.json").read_text())
    for name in ("test_seed", "cem", "random_draws"):  # as a folder of an earlier version
        del written[name]
    (tmp_path / "scale.json").write_text(json.dumps(written))
    _check_same_scale(tmp_path, small)  # their defaults are what that folder used
    written = json.loads((out / "scale.json").read_text())
    del written["test_seed"]
    (out / "scale.json").write_text(json.dumps(written))
    _check_same_scale(out, TINY)  # its default (seed + 1) is what that folder used
    with pytest.raises(ValueError, match="other settings"):
        _check_same_scale(out, replace(TINY, test_seed=7))
