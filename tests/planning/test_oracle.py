"""The planning upper bound: CEM with the simulator as its model (`ropedyn plan --oracle`)."""

import csv
import json

import numpy as np
import pytest

from ropedyn.cli import main
from ropedyn.data.format import load_dataset
from ropedyn.planning.cem import CEMConfig
from ropedyn.planning.closed_loop import ClosedLoop, centreline_distance_m
from ropedyn.planning.goals import run_episode
from ropedyn.planning.oracle import OraclePlanner, oracle_cem, oracle_policy
from ropedyn.sim.config import SimConfig
from ropedyn.sim.rope import RopeSim


@pytest.fixture(scope="module")
def setting(data_file):
    data = load_dataset(data_file)
    config = SimConfig.from_dict(data.settings["sim"])
    return data, config


def test_oracle_settings() -> None:
    cem = oracle_cem(12, CEMConfig(kl_threshold=0.2))
    assert (cem.population, cem.elites, cem.max_iterations) == (12, 6, 4)
    assert cem.kl_threshold == 0.2  # the rest is the model planners'
    assert oracle_cem(10, CEMConfig(max_iterations=2)).max_iterations == 2
    with pytest.raises(ValueError, match="population must be an integer >= 2"):
        oracle_cem(1)


@pytest.mark.slow
def test_oracle_reaches_a_one_step_goal_and_its_cost_is_what_happens(setting) -> None:
    """Frame 13's goal lies 4 cm away; with this seed the oracle's best candidate ends within
    the 2 cm success radius (at 40 simulated candidates it does not always: other seeds end
    1-4 cm away), and executing its action from the stored state gives exactly its cost."""
    data, config = setting
    t = 13
    oracle = OraclePlanner(RopeSim(config))
    oracle.reset(3)
    plan = oracle.plan(data.sim_states[t], data.masks[t], data.centrelines[t + 1])
    start = centreline_distance_m(data.centrelines[t], data.centrelines[t + 1])
    assert start > 0.04 and plan.cost <= 0.02
    assert plan.simulated == 10 * plan.iterations and plan.action.shape == (4,)
    sim = RopeSim(config)
    sim.set_state(data.sim_states[t])
    sim.execute(plan.action)
    assert centreline_distance_m(sim.centreline(), data.centrelines[t + 1]) == plan.cost
    assert np.array_equal(sim.observe(), plan.final_mask)
    # seeded: the same plan again
    oracle.reset(3)
    again = oracle.plan(data.sim_states[t], data.masks[t], data.centrelines[t + 1])
    assert np.array_equal(again.action, plan.action)


def test_oracle_policy_reads_the_executing_state_without_changing_it(setting) -> None:
    data, config = setting
    loop = ClosedLoop(RopeSim(config))
    oracle = OraclePlanner(RopeSim(config), oracle_cem(4))
    s, k = 4, 2  # episode 1: frames 4..7, a goal two true actions away
    seen = []

    def policy(mask, j):
        before = loop.sim.get_state()
        u = oracle_policy(oracle, loop, data.centrelines[s + k])(mask, j)
        assert np.array_equal(loop.sim.get_state(), before)
        seen.append(u)
        return u

    episode = run_episode(loop, data, s, k, policy, max_actions=2)
    assert episode.actions_taken == len(seen) >= 1
    assert np.array_equal(np.stack(episode.actions), np.stack(seen))
    no_op = episode.start["centreline_m"]
    assert min(sc["centreline_m"] for sc in episode.scores) < no_op


@pytest.mark.slow
def test_plan_oracle_writes_the_upper_bound(data_file, tmp_path, capsys) -> None:
    out = tmp_path / "oracle"
    args = ["plan", "--oracle", "--oracle-population", "4", "--data", str(data_file)]
    args += ["--out", str(out), "--split", "all", "--trials", "2", "--goal-steps", "2"]
    args += ["--goal-trials", "1", "--max-actions", "2", "--random-draws", "2"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "oracle" in printed
    report = json.loads((out / "plan.json").read_text())
    assert report["runs"] == {}
    oracle = report["baselines"]["oracle"]
    assert oracle["model"] == "simulator"
    assert (oracle["population"], oracle["elites"], oracle["max_iterations"]) == (4, 2, 4)
    assert oracle["simulated_per_plan"]["mean"] == 16
    assert report["settings"]["oracle"] is True and report["settings"]["oracle_population"] == 4
    # the fields of a run: one-step scores, closed loop, goals keyed by k
    closed = oracle["closed_loop"]
    assert {"iou", "centreline_m", "normalised", "normalised_vs_no_op"} <= set(closed)
    assert oracle["state_score_true_action"]["mean"] == 0.0  # its prediction is exact
    assert oracle["cost"]["mean"] == pytest.approx(closed["centreline_m"]["mean"])
    assert set(oracle["goals"]) == {"2"} and oracle["goals"]["2"]["trials"] == 1
    # intervals resample episodes: two trials from two episodes
    low, high = closed["iou"]["ci"]
    assert low <= closed["iou"]["mean"] <= high
    rows = list(csv.DictReader(open(out / "trials.csv")))
    assert [r["kind"] for r in rows if r["run"] == "oracle"] == ["one_step"] * 2 + ["goal_2"]
    assert (out / "overlay.png").exists() and (out / "success.png").exists()


@pytest.mark.parametrize(
    "extra, message",
    [
        ([], "nothing to plan with: give --runs, or --oracle"),
        (["--oracle", "--oracle-population", "1"], "--oracle-population must be an integer >= 2"),
        (["--oracle", "--no-closed-loop"], "--oracle simulates every candidate"),
    ],
)
def test_oracle_flags_are_checked(data_file, tmp_path, capsys, extra, message) -> None:
    args = ["plan", "--data", str(data_file), "--out", str(tmp_path / "o"), *extra]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
