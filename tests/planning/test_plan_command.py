"""`ropedyn plan` end to end on a tiny simulated dataset, its errors, and its helpers."""

import csv
import json
import math

import numpy as np
import pytest

from ropedyn.cli import main
from ropedyn.config import get_preset
from ropedyn.data.format import RopeData, load_dataset, save_dataset
from ropedyn.planning.closed_loop import centreline_distance_m, normalised_scores
from ropedyn.planning.figures import arrow_delta, pixels_per_metre
from ropedyn.planning.trials import action_scores, select_transitions
from ropedyn.results import complete_set


@pytest.fixture(scope="module")
def run_dir(data_file, tmp_path_factory):
    from ropedyn.training.run import train

    config = get_preset("tiny").with_overrides(
        {
            "train.device": "cpu",
            "train.num_threads": 1,
            "train.epochs_autoencoder": 1,
            "train.epochs_dynamics": 1,
        }
    )
    path = tmp_path_factory.mktemp("runs") / "tiny-lld"
    train(config, data_file, path)
    return path


def plan_args(run_dir, data_file, out, *extra) -> list[str]:
    return ["plan", "--runs", str(run_dir), "--data", str(data_file), "--out", str(out)] + [
        "--trials", "3", "--goal-steps", "2", "3", "--goal-trials", "1", "--max-actions", "3",
        "--random-draws", "2", "--seed", "0", *extra
    ]  # fmt: skip


@pytest.fixture(scope="module")
def planned(run_dir, data_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    assert main(plan_args(run_dir, data_file, out)) == 0
    return out


def numbers(node, path="plan.json"):
    """Every leaf number of a JSON tree, with its path."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from numbers(v, f"{path}.{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from numbers(v, f"{path}[{i}]")
    elif isinstance(node, int | float) and not isinstance(node, bool):
        yield path, node


@pytest.mark.slow
def test_plan_writes_documented_results(planned) -> None:
    report = json.loads((planned / "plan.json").read_text())
    assert set(report) == {"runs", "baselines", "settings"}
    run = report["runs"]["tiny-lld"]
    scores = ("action_score", "action_score_wrapped", "state_score", "state_score_sum")
    for key in scores:
        assert set(run[key]) == {"mean", "std"}
    assert run["state_score_sum"]["mean"] == pytest.approx(2500 * run["state_score"]["mean"])
    closed = run["closed_loop"]
    assert {"iou", "chamfer_px", "centreline_m", "normalised", "normalised_vs_no_op"} <= set(closed)
    for key in ("normalised", "normalised_vs_no_op"):
        assert {"mean", "std", "n", "skipped"} <= set(closed[key])
        assert closed[key]["n"] + closed[key]["skipped"] == 3
    assert 0.0 <= closed["iou"]["mean"] <= 1.0
    base = report["baselines"]
    assert set(base) == {"ground_truth", "random", "no_op"}
    truth, rand, no_op = base["ground_truth"], base["random"], base["no_op"]
    # replaying the true action is exact; doing nothing is x(t) against x(t+1)
    assert truth["closed_loop"]["iou"]["mean"] > 0.999
    assert truth["closed_loop"]["centreline_m"]["mean"] < 1e-5
    assert rand["closed_loop"]["iou"]["mean"] < 1.0 and rand["draws_per_trial"] == 2
    assert rand["action_score"]["mean"] > 0
    assert 0.0 < no_op["closed_loop"]["iou"]["mean"] < 1.0
    rows = list(csv.DictReader(open(planned / "trials.csv")))
    one = [r for r in rows if r["kind"] == "one_step"]
    mean_no_op = np.mean([float(r["no_op_iou"]) for r in one])
    assert no_op["closed_loop"]["iou"]["mean"] == pytest.approx(mean_no_op)
    gain = [float(r["sim_iou"]) - float(r["no_op_iou"]) for r in one]
    assert closed["iou_minus_no_op"]["mean"] == pytest.approx(np.mean(gain))

    for policy in (run, truth, rand, no_op):  # goals keyed by k, as documented
        assert set(policy["goals"]) == {"2", "3"}
        for g in policy["goals"].values():
            assert g["trials"] == 1 and g["max_actions"] == 3 and len(g["success_curve"]) == 3
            assert all(0.0 <= v <= 1.0 for v in g["success_curve"])
            assert g["success_curve"] == sorted(g["success_curve"])  # success is kept
            assert g["success_rate"] == g["success_curve"][-1]
            assert {"mean", "std"} <= set(g["iou"]) and {"mean", "std"} <= set(g["actions_taken"])
    for k in ("2", "3"):  # the true actions reach the goal after exactly k of them
        g = truth["goals"][k]
        assert g["success_rate"] == 1.0 and g["actions_taken"]["mean"] == int(k)
        assert g["success_curve"][int(k) - 1] == 1.0 and g["centreline_m"]["mean"] < 1e-5
        assert no_op["goals"][k]["actions_taken"]["mean"] == 0
    assert all(1 <= run["goals"][k]["actions_taken"]["mean"] <= 3 for k in ("2", "3"))

    settings = report["settings"]
    assert settings["trials"] == 3 and len(settings["frames"]) == 3
    assert settings["goal_steps"] == [2, 3] and settings["goal_trials"] == {"2": 1, "3": 1}
    assert settings["closed_loop"] is True and settings["cost"] == "latent"
    assert settings["cem"]["population"] == 100 and settings["horizon"] == 1
    values = list(numbers(report))
    assert values and all(math.isfinite(v) for _, v in values), [p for p, v in values]

    assert [r["kind"] for r in rows] == ["one_step"] * 3 + ["goal_2", "goal_3"] * 4
    assert {"planned_x", "true_t", "sim_iou", "truth_iou", "random_iou"} <= set(rows[0])
    assert all(float(r["truth_iou"]) > 0.999 for r in one)
    for name in ("overlay.png", "episode.png", "success.png"):
        png = (planned / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    # plan.json, trials.csv and the figures are one result set, recorded last
    written = ["episode.png", "overlay.png", "plan.json", "success.png", "trials.csv"]
    assert sorted(complete_set(planned)["files"]) == written


def test_plans_are_seeded_and_independent_of_the_simulator(
    planned, run_dir, data_file, tmp_path
) -> None:
    assert main(plan_args(run_dir, data_file, tmp_path, "--no-closed-loop")) == 0
    first = json.loads((planned / "plan.json").read_text())["runs"]["tiny-lld"]
    again = json.loads((tmp_path / "plan.json").read_text())["runs"]["tiny-lld"]
    for key in ("action_score", "state_score", "cost", "iterations"):
        assert again[key] == first[key]
    assert again["closed_loop"] is None and again["goals"] is None
    assert (tmp_path / "overlay.png").exists()


def test_clear_errors(run_dir, data_file, tmp_path, capsys) -> None:
    assert main(plan_args(tmp_path / "nope", data_file, tmp_path / "o1")) == 2
    assert "run folder not found" in capsys.readouterr().err

    data = load_dataset(data_file)
    bare = RopeData(data.masks, data.actions, data.valid, data.episode_starts, camera=data.camera)
    bare_file = save_dataset(tmp_path / "bare.h5", bare)
    assert main(plan_args(run_dir, bare_file, tmp_path / "o2", "--closed-loop")) == 2
    err = capsys.readouterr().err
    assert "sim_states" in err and "--no-closed-loop" in err

    args = plan_args(run_dir, data_file, tmp_path / "o3")
    args[args.index("--trials") + 1] = "4"
    assert main(args) == 2
    assert "asked for 4 trials but split 'test' has only 3" in capsys.readouterr().err
    assert not (tmp_path / "o3").exists()


# -- helpers ---------------------------------------------------------------------------------


def test_action_scores_raw_and_wrapped_theta() -> None:
    truth = np.array([[10.0, 20.0, 0.05, 0.1]])
    planned = np.array([[12.0, 20.0, 0.05, 2 * np.pi - 0.1]])
    raw, wrapped = action_scores(planned, truth)
    assert raw[0] == pytest.approx((4 + (2 * np.pi - 0.2) ** 2) / 4)
    assert wrapped[0] == pytest.approx((4 + 0.04) / 4)


def test_centreline_distance_ignores_which_end_is_first() -> None:
    line = np.column_stack([np.linspace(0, 0.6, 21), np.zeros(21), np.full(21, 0.006)])
    assert centreline_distance_m(line, line[::-1]) == 0.0
    assert centreline_distance_m(line, line + [0.0, 0.01, 0.0]) == pytest.approx(0.01)
    with pytest.raises(ValueError, match="V x 3"):
        centreline_distance_m(line, line[:5])


def test_normalised_scores_skip_zero_denominators() -> None:
    s = normalised_scores([0.5, 0.9, 0.3], zero=[0.0, 0.5, 0.3], truth=[1.0, 1.0, 0.3])
    assert s["n"] == 2 and s["skipped"] == 1
    assert s["mean"] == pytest.approx((0.5 + 0.8) / 2)
    assert normalised_scores([0.2], [0.4], [0.4])["mean"] is None


def test_select_transitions_is_seeded_and_checked(data_file) -> None:
    data = load_dataset(data_file)
    a = select_transitions(data, "all", 10, seed=3)
    assert np.array_equal(a, select_transitions(data, "all", 10, seed=3))
    assert len(set(a.tolist())) == 10 and np.all(np.diff(a) > 0) and data.valid[a].all()
    runs = select_transitions(data, "all", 5, seed=3, k=3)
    assert all(data.valid[s : s + 3].all() for s in runs)
    with pytest.raises(ValueError, match="only 1 runs of 3 consecutive"):
        select_transitions(data, "test", 2, seed=0, k=3)


def test_arrows_follow_the_camera() -> None:
    ppm = pixels_per_metre(None)  # the default camera: 50 px over about 0.9 m of table
    assert 40 < ppm < 80
    dx, dy = arrow_delta(np.array([25, 25, 0.1, 0.0]), ppm)
    assert dx == pytest.approx(0.1 * ppm) and dy == pytest.approx(0.0)
    dx, dy = arrow_delta(np.array([25, 25, 0.1, np.pi / 2]), ppm)  # world +y is image up
    assert dx == pytest.approx(0.0, abs=1e-9) and dy == pytest.approx(-0.1 * ppm)


@pytest.mark.slow
def test_plan_each_matches_plan_and_resumes(run_dir, data_file, tmp_path) -> None:
    """`pipelines.planning.plan_each` (the reproduction's plan stage) plans each candidate on
    the same trials as `ropedyn plan`, and resumes."""
    from ropedyn.pipelines.planning import plan_each
    from ropedyn.planning.cem import CEMConfig
    from ropedyn.planning.protocol import PlanStudy

    study = PlanStudy(
        trials=3,
        split="test",
        seed=0,
        goal_steps=(2,),
        goal_trials=1,
        max_actions=2,
        cem=CEMConfig(population=100, elites=50),
        random_draws=2,
    )
    candidates = {
        f"tiny-{cost}-H1": (str(run_dir), {"cost": cost, "horizon": 1})
        for cost in ("bce", "latent")
    }
    out, messages = tmp_path / "study", []

    def plan() -> None:
        messages.clear()
        plan_each(study, load_dataset(data_file), data_file, candidates, out, log=messages.append)

    plan()
    common = ["--trials", "3", "--goal-steps", "2", "--goal-trials", "1", "--max-actions", "2"]
    planned = [*common, "--random-draws", "2", "--cost", "latent"]
    base = ["plan", "--runs", str(run_dir), "--data", str(data_file), "--seed", "0"]
    assert main(base + planned + ["--out", str(tmp_path / "plan")]) == 0
    report = json.loads((tmp_path / "plan" / "plan.json").read_text())
    entry = json.loads((out / "tiny-latent-H1.json").read_text())
    refs = json.loads((out / "baselines.json").read_text())
    assert entry["closed_loop"] == report["runs"]["tiny-lld"]["closed_loop"]
    assert entry["goals"] == report["runs"]["tiny-lld"]["goals"]
    assert refs["baselines"] == report["baselines"]
    assert entry["cost"] == "latent" and entry["horizon"] == 1 and "machine" in entry

    before = (out / "tiny-bce-H1.json").stat().st_mtime_ns
    plan()
    assert "plan: every candidate was planned before, kept" in messages
    assert (out / "tiny-bce-H1.json").stat().st_mtime_ns == before
    # one candidate lost, and cut short while it plans again: the next call plans only the
    # rest of it, on the same trials, with the same result
    from ropedyn.planning import journal

    (out / "tiny-latent-H1.json").unlink()
    keep = journal.Scope._keep

    def cut(self, name, arrays):
        keep(self, name, arrays)
        if name == "one-step-1":
            raise KeyboardInterrupt

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(journal.Scope, "_keep", cut)
        with pytest.raises(KeyboardInterrupt):
            plan()
    assert not (out / "tiny-latent-H1.json").exists()
    plan()
    assert "plan tiny-bce-H1: done before, kept" in messages
    assert "plan tiny-latent-H1: 2 trials kept from an earlier call" in messages
    again = json.loads((out / "tiny-latent-H1.json").read_text())
    assert again["closed_loop"] == entry["closed_loop"] and again["goals"] == entry["goals"]
    assert not list((out / ".trials").glob("*"))  # written: its kept trials removed
    # one candidate's entry damaged (cut mid-write by something else): planned again, named
    (out / "tiny-latent-H1.json").write_text('{"closed_loop": ')
    plan()
    assert any("cannot be read as a planned run; planning it again" in m for m in messages)
    assert (
        json.loads((out / "tiny-latent-H1.json").read_text())["closed_loop"] == entry["closed_loop"]
    )


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--goal-steps", "3", "3"], "--goal-steps must be distinct"),
        (["--goal-steps", "0"], "--goal-steps must be distinct integers >= 1"),
        (["--random-draws", "0"], "--random-draws must be at least 1"),
        (["--max-actions", "0"], "--max-actions must be at least 1"),
        (["--success-m", "0"], "--success-m must be > 0"),
        (["--goal-trials", "-1"], "--goal-trials must be >= 0"),
        (["--threads", "-2"], "--threads must be 'auto' or an integer >= 0"),
    ],
)
def test_goal_flags_are_checked(run_dir, data_file, tmp_path, capsys, extra, message) -> None:
    assert main(plan_args(run_dir, data_file, tmp_path / "o", *extra)) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_out_naming_a_file_is_refused(run_dir, data_file, tmp_path, capsys) -> None:
    (tmp_path / "taken").write_text("x")
    assert main(plan_args(run_dir, data_file, tmp_path / "taken")) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert (tmp_path / "taken").read_text() == "x"


def test_set_reaches_the_cem_and_is_recorded(run_dir, data_file, tmp_path, capsys) -> None:
    extra = ["--no-closed-loop", "--set", "cem.max_resamples=3", "--set", "cem.alpha=0.1"]
    assert main(plan_args(run_dir, data_file, tmp_path / "o", *extra)) == 0
    cem = json.loads((tmp_path / "o" / "plan.json").read_text())["settings"]["cem"]
    assert cem["max_resamples"] == 3 and cem["alpha"] == 0.1 and cem["population"] == 100
    assert main(plan_args(run_dir, data_file, tmp_path / "p", "--set", "cem.nope=1")) == 2
    assert "CEMConfig has no such field" in capsys.readouterr().err
    assert main(plan_args(run_dir, data_file, tmp_path / "q", "--set", "trials=3")) == 2
    assert "as cem.FIELD" in capsys.readouterr().err


def _without_timings(node):
    """A JSON tree without what differs between two calls that plan alike: times, machine."""
    if isinstance(node, dict):
        return {
            k: _without_timings(v)
            for k, v in node.items()
            if "seconds" not in k and k not in ("machine", "torch_threads")
        }
    if isinstance(node, list):
        return [_without_timings(v) for v in node]
    return node


@pytest.mark.slow
def test_a_plan_cut_short_resumes_from_its_kept_trials(
    planned, run_dir, data_file, tmp_path, monkeypatch, capsys
) -> None:
    """Each finished trial is kept under OUT/.trials/ at once; a call cut short (Ctrl-C right
    after its tenth trial, the model's first after the references', as a kill would leave it)
    and then made again plans only the rest, says how many it kept, and writes what an
    unbroken call writes (the `planned` fixture's). Published, the kept trials are removed."""
    from ropedyn.planning import journal

    keep, kept = journal.Scope._keep, []

    def cut(self, name, arrays):
        keep(self, name, arrays)
        kept.append(name)
        if len(kept) == 10:
            raise KeyboardInterrupt

    out = tmp_path / "cut"
    monkeypatch.setattr(journal.Scope, "_keep", cut)
    assert main(plan_args(run_dir, data_file, out)) == 130
    references = ["references-0", "references-1", "references-2"]
    references += [f"goal-{r}-{k}-0" for k in (2, 3) for r in ("ground_truth", "random", "no_op")]
    assert kept == [*references, "one-step-0"]
    assert len(list((out / ".trials").glob("*/*.npz"))) == 10 and not (out / "plan.json").exists()
    kept.clear()
    assert main(plan_args(run_dir, data_file, out)) == 0
    assert kept == ["one-step-1", "one-step-2", "goal-2-0", "goal-3-0"]  # only the rest
    said = capsys.readouterr().out
    assert "references: ground truth, random, no-op (9 trials kept from an earlier call)" in said
    assert "planning with tiny-lld (1 trial kept from an earlier call)" in said
    assert "  tiny-lld: 5 of 5 trials, " in said  # how far it has come, and at its end
    assert not (out / ".trials").exists()
    whole = json.loads((planned / "plan.json").read_text())
    resumed = json.loads((out / "plan.json").read_text())
    assert _without_timings(resumed) == _without_timings(whole)
    rows = [list(csv.DictReader(open(d / "trials.csv"))) for d in (out, planned)]
    assert _without_timings(rows[0]) == _without_timings(rows[1])
    # kept trials of other settings are not taken for these: a new key, a new folder
    other = journal.Journal(out / ".trials").scope("tiny-lld", {"study": "another"})
    assert other.kept == 0
