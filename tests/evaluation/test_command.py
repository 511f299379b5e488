"""End-to-end `ropedyn evaluate` and `ropedyn predict` on tiny runs, and their error messages."""

from __future__ import annotations

import csv
import json
import math
import re

import numpy as np
import pytest
import torch

from ropedyn.cli import main
from ropedyn.data.format import load_dataset
from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation import step_metrics
from ropedyn.evaluation.protocol import select_windows
from ropedyn.lock import LOCK_NAME, exclusive_lock
from ropedyn.results import complete_set
from ropedyn.sim.camera import Camera

PNG = b"\x89PNG\r\n\x1a\n"
METRICS = ("iou", "chamfer_px", "mse", "bce", "centreline_m", "centreline_m_all")


def evaluate(runs, data, out, *extra: str) -> list[str]:
    args = ["evaluate", "--runs", *map(str, runs), "--data", str(data), "--out", str(out)]
    return [*args, *extra]


def without_figures(monkeypatch) -> None:
    """`evaluate` and `predict` skip drawing their PNGs (seconds a call), for the tests about
    something else; the tests of the commands' own output draw and check them."""
    from pathlib import Path

    from ropedyn.evaluation import figures, protocol

    monkeypatch.setattr(protocol, "draw_figures", lambda out: None)
    monkeypatch.setattr(figures, "draw_rollout", lambda *args: Path(args[3]))


@pytest.mark.slow
def test_evaluate_writes_results_and_figures(
    tmp_path, camera_rope_file, tiny_runs, capsys, monkeypatch
) -> None:
    out = tmp_path / "eval"
    args = evaluate(tiny_runs, camera_rope_file, out, "--split", "all", "--max-windows", "5")
    assert main([*args, "--names", "ours", "global"]) == 0
    printed = capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics["runs"]) == ["ours", "global"]
    assert list(metrics["baselines"]) == ["copy", "copy_calibrated"]
    assert metrics["data"]["split"] == "all" and metrics["data"]["n_windows"] == 5
    assert metrics["data"]["n_windows_in_split"] == 30  # 10 episodes x (12 - 10 + 1)
    assert metrics["data"]["centreline_m"]["available"]
    for result in metrics["runs"].values():
        assert result["steps"] == list(range(1, 11))
        for name in METRICS:
            assert len(result[name]["mean"]) == len(result[name]["std"]) == 10
        for name in (*METRICS[:4], "centreline_m_all"):
            assert all(math.isfinite(v) for v in result[name]["mean"] + result[name]["std"])
        # a 1-epoch model may predict nothing above 0.5: such steps have no centreline mean
        line = result["centreline_m"]
        for mean, empty in zip(line["mean"], line["empty_predictions"], strict=True):
            assert (mean is None) == (empty == 5) and 0 <= empty <= 5
            assert mean is None or 0 <= mean < 1
        assert all(0 <= v <= 1 for v in result["iou"]["mean"])
        assert line["empty_predictions"] == result["empty"]
        assert result["empty_fraction"] == [e / 5 for e in result["empty"]]
        rec = result["reconstruction"]
        assert set(rec) == {"iou", "chamfer_px", "bce", "n_frames"} and rec["n_frames"] == 55
        assert 0 <= rec["iou"] <= 1 and rec["chamfer_px"] >= 0 and rec["bce"] > 0
        assert result["latent_units"]["total"] == 16  # the tiny preset's p
        assert 0 <= result["latent_units"]["live"] <= 16
        # window by window against copy: the mean difference is the difference of the means
        paired = result["vs_copy"]["iou"]
        copy_mean = metrics["baselines"]["copy"]["iou"]["mean"]
        assert paired["n"] == [5] * 10
        means = zip(paired["diff"], result["iou"]["mean"], copy_mean, strict=True)
        for diff, mine, theirs in means:
            assert diff == pytest.approx(mine - theirs, abs=1e-6)
        assert all(se >= 0 for se in paired["se"])
        assert all(f in (0, 0.2, 0.4, 0.6, 0.8, 1) for f in paired["better_fraction"])
    # every run after the first, window by window against the first: the same arithmetic
    ours, other = metrics["runs"]["ours"], metrics["runs"]["global"]
    assert "vs_first" not in ours and other["vs_first"]["run"] == "ours"
    for metric in ("iou", "chamfer_px"):
        paired, copy_paired = other["vs_first"][metric], other["vs_copy"][metric]
        for i, diff in enumerate(paired["diff"]):
            expected = other[metric]["mean"][i] - ours[metric]["mean"][i]
            assert diff == pytest.approx(expected, abs=1e-6)
            # against copy, both: ours's difference from copy plus this one
            assert ours["vs_copy"][metric]["diff"][i] + diff == pytest.approx(
                copy_paired["diff"][i], abs=1e-6
            )
    assert re.search(r"^against ours, window by window", printed, re.MULTILINE), printed
    assert re.search(r"^global +1 +[-+]\d\.\d{3} \+- \d\.\d{3}", printed.split("against ours")[1],
                     re.MULTILINE)  # fmt: skip
    # the copy baseline: a run's keys and per-step fields, no autoencoder
    copy = metrics["baselines"]["copy"]
    assert list(copy) == list(metrics["runs"]["ours"])
    for name in METRICS:
        assert set(copy[name]) == set(metrics["runs"]["ours"][name])
    assert copy["reconstruction"] is None and copy["latent_units"] is None
    assert copy["vs_copy"] is None
    assert copy["model"] == "copy" and copy["empty"] == [0] * 10
    # the calibrated copy: cut where the shipped calibration says, every run paired with it
    calibrated = metrics["baselines"]["copy_calibrated"]
    assert list(calibrated) == list(copy)
    assert calibrated["threshold"]["value"] == 0.25 and calibrated["threshold"]["sigma"] == 0.5
    for result in metrics["runs"].values():
        diffs = result["vs_copy_calibrated"]["iou"]["diff"]
        for diff, mine, theirs in zip(diffs, result["iou"]["mean"], calibrated["iou"]["mean"],
                                      strict=True):  # fmt: skip
            assert diff == pytest.approx(mine - theirs, abs=1e-6)
    assert "against copy_calibrated, window by window" in printed
    data = load_dataset(camera_rope_file)
    starts = np.asarray(metrics["data"]["window_starts"])
    x0 = data.masks[starts] > 0.5
    for k in (1, 5, 10):
        xk = data.masks[starts + k] > 0.5
        hand = ((x0 & xk).sum(axis=(1, 2)) / (x0 | xk).sum(axis=(1, 2))).mean()
        assert copy["iou"]["mean"][k - 1] == pytest.approx(hand, rel=1e-6)
    penalty = metrics["data"]["centreline_m"]["empty_penalty_m"]
    assert penalty == pytest.approx(1.4268, abs=1e-3)
    # printed: a table row for every run and the baselines, and the reconstructions
    for name in ("ours", "global", "copy", "copy_calibrated"):
        assert re.search(rf"^{name} +\d", printed, re.MULTILINE), printed
    assert "autoencoder reconstruction" in printed and "live units" in printed
    assert re.search(r"^ours +1 +[-+]\d\.\d{3} \+- \d\.\d{3}", printed, re.MULTILINE), printed
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    # (2 runs + 2 baselines) x (6 metrics + empty_fraction) x 10 steps
    assert len(rows) == 4 * 7 * 10 and set(rows[0]) == {"run", "step", "metric", "mean", "std"}
    copy_iou = [float(r["mean"]) for r in rows if r["run"] == "copy" and r["metric"] == "iou"]
    assert copy_iou == pytest.approx(copy["iou"]["mean"])
    empties = [r for r in rows if r["run"] == "copy" and r["metric"] == "empty_fraction"]
    assert [float(r["mean"]) for r in empties] == [0.0] * 10 and empties[0]["std"] == ""
    for name in ("metrics.png", "comparison.png"):
        assert (out / name).read_bytes()[:8] == PNG
    # one result set, its record written last
    written = ["comparison.npz", "comparison.png", "metrics.csv", "metrics.json", "metrics.png"]
    assert sorted(complete_set(out)["files"]) == written
    with np.load(out / "comparison.npz") as z:
        assert z["truth"].shape == (3, 11, 50, 50) and z["predictions"].shape == (2, 3, 10, 50, 50)
        assert z["windows"].tolist() == metrics["evaluation"]["comparison_windows"] == [0, 14, 29]
        assert z["baseline_names"].tolist() == ["copy", "copy_calibrated"]
        copied = np.repeat(z["truth"][None, :, :1], 10, axis=2)  # x(0) for each step
        np.testing.assert_array_equal(z["baseline_predictions"][:1], copied)
    # same inputs, same results (no randomness anywhere; metrics.json is written before the
    # figures, which are left out this time)
    without_figures(monkeypatch)
    again = tmp_path / "again"
    assert main([*evaluate(tiny_runs, camera_rope_file, again, "--split", "all",
                           "--max-windows", "5"), "--names", "ours", "global"]) == 0  # fmt: skip
    assert (again / "metrics.json").read_text() == (out / "metrics.json").read_text()


@pytest.mark.slow
def test_evaluate_defaults_and_data_without_centrelines(
    tmp_path, camera_rope_file, plain_rope_file, tiny_runs
) -> None:
    out = tmp_path / "test-split"
    assert main(evaluate(tiny_runs[:1], camera_rope_file, out, "--mode", "latent")) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics["runs"]) == ["lld"]  # the run folder's name
    assert metrics["data"]["n_windows"] == 3 and metrics["evaluation"]["mode"] == "latent"
    out = tmp_path / "plain"
    assert main(evaluate(tiny_runs, plain_rope_file, out, "--steps", "3", "--split", "all")) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    entries = [*metrics["runs"].values(), *metrics["baselines"].values()]
    assert len(entries) == 4  # two runs, copy and copy_calibrated
    for r in entries:
        assert "centreline_m" not in r and "centreline_m_all" not in r
        assert len(r["iou"]["mean"]) == len(r["empty"]) == len(r["empty_fraction"]) == 3
    assert not metrics["data"]["centreline_m"]["available"]
    assert (out / "metrics.png").exists() and (out / "comparison.png").exists()


def test_true_masks_score_as_perfect(camera_rope_file) -> None:
    data = load_dataset(camera_rope_file)
    windows = RopeWindows(data, k=10, split="test")
    masks, _ = windows.batch(np.arange(len(windows)))
    lines = data.centrelines[windows.starts[:, None] + np.arange(1, 11)]
    scores = step_metrics(masks[:, 1:], masks[:, 1:], lines, Camera.from_dict(data.camera))
    assert torch.all(scores["iou"] == 1) and torch.all(scores["chamfer_px"] == 0)
    assert torch.all(scores["centreline_m"] < 0.01)  # about a third of a pixel's footprint


def test_predict_writes_png(tmp_path, camera_rope_file, tiny_runs, capsys) -> None:
    out = tmp_path / "fig" / "rollout.png"
    args = ["predict", "--run", str(tiny_runs[0]), "--data", str(camera_rope_file)]
    assert main([*args, "--index", "2", "--steps", "10", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == PNG and "IoU at step 1" in capsys.readouterr().out


def test_predict_names_the_file_it_writes(tmp_path, camera_rope_file, tiny_runs, capsys) -> None:
    folder = tmp_path / "figures"  # an --out without a suffix (here a folder) gets .png
    folder.mkdir()
    args = ["predict", "--run", str(tiny_runs[0]), "--data", str(camera_rope_file)]
    assert main([*args, "--index", "0", "--steps", "2", "--out", str(folder)]) == 0
    written = tmp_path / "figures.png"
    assert capsys.readouterr().out.startswith(f"wrote {written}: IoU")
    assert written.read_bytes()[:8] == PNG and not any(folder.iterdir())


def test_evaluate_refuses_a_file_as_out_before_any_work(
    tmp_path, camera_rope_file, tiny_runs, capsys
) -> None:
    out = tmp_path / "eval"
    out.write_text("a file")
    assert main(evaluate(tiny_runs, camera_rope_file, out)) == 2
    err = capsys.readouterr().err
    assert err == f"ropedyn evaluate: error: --out {out} is a file, not a folder\n"
    assert out.read_text() == "a file"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--index", "3"], "--index 3 is out of range: split 'test' of .* has 3 windows"),
        (["--index", "0", "--steps", "13"], "no windows of 13 consecutive valid transitions"),
        (["--index", "0", "--steps", "0"], "--steps must be at least 1"),
    ],
)
def test_predict_errors(tmp_path, camera_rope_file, tiny_runs, capsys, extra, message) -> None:
    args = ["predict", "--run", str(tiny_runs[0]), "--data", str(camera_rope_file)]
    assert main([*args, "--out", str(tmp_path / "x.png"), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ropedyn predict: error:")
    assert re.search(message, err), err
    assert not (tmp_path / "x.png").exists()


def test_missing_inputs_and_bad_names(tmp_path, camera_rope_file, tiny_runs, capsys) -> None:
    missing = tmp_path / "nowhere"
    args = ["predict", "--run", str(missing), "--data", str(camera_rope_file), "--index", "0"]
    assert main([*args, "--out", str(tmp_path / "x.png")]) == 2
    assert f"run folder not found: {missing}" in capsys.readouterr().err
    out = tmp_path / "eval"
    cases = [
        (evaluate([tiny_runs[0], missing], camera_rope_file, out), "run folder not found"),
        (evaluate(tiny_runs, tmp_path / "none.h5", out), "dataset file not found"),
        (evaluate([tmp_path], camera_rope_file, out), "has no checkpoints/best.pt"),
        (evaluate(tiny_runs, camera_rope_file, out, "--names", "a"), "gives 1 names for 2 runs"),
        (evaluate(tiny_runs, camera_rope_file, out, "--names", "a", "a"), "must be unique"),
        (evaluate(tiny_runs, camera_rope_file, out, "--names", "a", "copy"), "baseline"),
        (evaluate(tiny_runs, camera_rope_file, out, "--steps", "13"), "try fewer --steps"),
        (evaluate(tiny_runs, camera_rope_file, out, "--max-windows", "0"), "at least 1"),
    ]
    for args, message in cases:
        assert main(args) == 2, args
        assert message in capsys.readouterr().err, args
    assert not out.exists()


def test_select_windows_is_even_and_deterministic() -> None:
    assert select_windows(5, None).tolist() == [0, 1, 2, 3, 4]
    assert select_windows(5, 9).tolist() == [0, 1, 2, 3, 4]
    assert select_windows(30, 5).tolist() == [0, 7, 14, 22, 29]
    assert select_windows(4, 3).tolist() == [0, 2, 3]
    assert select_windows(1, 3).tolist() == [0]


def test_evaluate_and_predict_take_the_free_cores_by_default(
    tmp_path, camera_rope_file, tiny_runs, capsys, monkeypatch
) -> None:
    from ropedyn import threads

    monkeypatch.setattr(threads, "available_cores", lambda: 2)
    monkeypatch.setattr(threads, "machine_load", lambda: 1.2)  # another process holds a core
    without_figures(monkeypatch)
    torch.set_num_threads(2)  # torch's default on a 2-core machine: the cliff beside a busy one
    out = tmp_path / "eval"
    assert main(evaluate(tiny_runs[:1], camera_rope_file, out, "--max-windows", "1")) == 0
    assert torch.get_num_threads() == 1
    torch.set_num_threads(2)
    args = ["predict", "--run", str(tiny_runs[0]), "--data", str(camera_rope_file)]
    assert main([*args, "--index", "0", "--steps", "2", "--out", str(tmp_path / "p.png")]) == 0
    assert torch.get_num_threads() == 1
    assert main([*args, "--index", "0", "--threads", "0", "--out", str(tmp_path / "q.png")]) == 0
    assert torch.get_num_threads() == 1  # 0 leaves the count as it was
    capsys.readouterr()
    assert main(evaluate(tiny_runs[:1], camera_rope_file, tmp_path / "e2", "--threads", "-1")) == 2
    err = capsys.readouterr().err
    assert "--threads must be 'auto' or an integer >= 0" in err and not (tmp_path / "e2").exists()


def test_evaluation_is_a_function_and_matches_the_command(
    tmp_path, camera_rope_file, tiny_runs, monkeypatch
) -> None:
    """`evaluate_runs` needs no command line and gives what `ropedyn evaluate` writes."""
    without_figures(monkeypatch)
    from ropedyn.data.format import load_dataset
    from ropedyn.data.windows import RopeWindows
    from ropedyn.evaluation.protocol import EvaluationSettings, evaluate_runs
    from ropedyn.training import load_run

    data = load_dataset(camera_rope_file)
    settings = EvaluationSettings(steps=3, split="all", max_windows=5)
    windows = RopeWindows(data, 3, "all")
    model, config = load_run(tiny_runs[0], "best", "cpu")
    result = evaluate_runs({"lld": (model, config, tiny_runs[0])}, data, windows, settings)
    got = result.metrics
    assert got["evaluation"]["steps"] == 3 and got["evaluation"]["split"] == "all"
    assert got["data"]["n_windows"] == 5 and set(got["baselines"]) == {"copy", "copy_calibrated"}
    argv = ["evaluate", "--runs", str(tiny_runs[0]), "--names", "lld", "--data"]
    argv += [str(camera_rope_file), "--split", "all", "--steps", "3", "--max-windows", "5"]
    assert main(argv + ["--out", str(tmp_path / "e")]) == 0
    written = json.loads((tmp_path / "e" / "metrics.json").read_text())
    assert written["runs"]["lld"]["iou"]["mean"] == pytest.approx(got["runs"]["lld"]["iou"]["mean"])
    assert written["evaluation"]["comparison_windows"] == got["evaluation"]["comparison_windows"]
    with pytest.raises(ValueError, match="name of a baseline"):
        evaluate_runs({"copy": (model, config, tiny_runs[0])}, data, windows, settings)


def test_paired_difference_with_copy_by_hand() -> None:
    from ropedyn.evaluation.protocol import paired_difference

    run = {
        "iou": torch.tensor([[0.5, 0.2], [0.3, 0.2], [0.4, 0.1]]),
        "chamfer_px": torch.tensor([[1.0, float("nan")], [2.0, 3.0], [0.5, 4.0]]),
    }
    copy = {
        "iou": torch.tensor([[0.4, 0.2], [0.4, 0.1], [0.1, 0.1]]),
        "chamfer_px": torch.tensor([[2.0, 1.0], [1.0, 1.0], [1.0, 1.0]]),
    }
    got = paired_difference(run, copy)
    iou = got["iou"]
    assert iou["diff"][0] == pytest.approx((0.1 - 0.1 + 0.3) / 3)
    d = np.array([0.1, -0.1, 0.3])
    assert iou["se"][0] == pytest.approx(d.std(ddof=1) / math.sqrt(3))
    assert iou["better_fraction"] == pytest.approx([2 / 3, 1 / 3])  # a tie is not better
    assert iou["n"] == [3, 3]
    chamfer = got["chamfer_px"]  # lower is better; the NaN window is left out of step 2
    assert chamfer["n"] == [3, 2]
    assert chamfer["diff"] == pytest.approx([(-1.0 + 1.0 - 0.5) / 3, (2.0 + 3.0) / 2])
    assert chamfer["better_fraction"] == pytest.approx([2 / 3, 0.0])
    one = paired_difference({"iou": run["iou"][:1]}, {"iou": copy["iou"][:1]})["iou"]
    assert one == {"diff": [None, None], "se": [None, None], "better_fraction": [None, None],
                   "n": [1, 1]}  # fmt: skip


def test_evaluate_has_one_writer_and_never_writes_through_a_link(
    tmp_path, camera_rope_file, tiny_runs, capsys, monkeypatch
) -> None:
    without_figures(monkeypatch)
    out, precious = tmp_path / "eval", tmp_path / "precious.json"
    out.mkdir()
    precious.write_text("keep me")
    (out / "metrics.json").symlink_to(precious)
    args = evaluate(tiny_runs[:1], camera_rope_file, out, "--split", "all", "--max-windows", "2")
    with exclusive_lock(out / LOCK_NAME, "a test"):  # another evaluate at work in the folder
        assert main(args) == 2
    assert f"output folder {out} is in use by process" in capsys.readouterr().err
    assert main(args) == 0
    assert precious.read_text() == "keep me"
    assert not (out / "metrics.json").is_symlink()
    assert "runs" in json.loads((out / "metrics.json").read_text())
    assert complete_set(out, ("metrics.json",)) is not None
