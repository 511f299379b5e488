"""Seconds per converged CEM plan step (N = 100) for each cost, beside the one-at-a-time
reference, and one full 10-action MPC episode in the simulator.

    python benchmarks/plan.py                   # an untrained `default`-preset lld model
    python benchmarks/plan.py --run runs/lld    # a trained run folder

One plan step is a whole `RopePlanner.plan` call: CEM iterations until the KL stop
(docs/design.md, Planner), from a uniform start. The current and goal masks are one simulated
transition (a random rope and a random on-rope drag, seeded). Each mode is timed over --reps steps
after two warm-up steps, each step with its own seed; the reference mode (`plan_unbatched`,
one model call per candidate) over fewer. The batched mode runs twice: with torch's native
CPU kernels (the planner's default) and with oneDNN, and once per planning cost. The MPC
episode plans towards a rope five random drags away and executes ten planned actions in MuJoCo
(no early stop), timing planning and simulation apart. Results go to
benchmarks/results/plan.json with the machine they were measured on. Target (docs/design.md,
Targets): under 0.1 s per converged step on the CPU.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from machine import machine_info, record  # benchmarks/machine.py, beside this script
from ropedyn.planning import COSTS, CEMConfig, RopePlanner
from ropedyn.planning.rope_cost import DEFAULT_COST

RESULTS = Path(__file__).parent / "results" / "plan.json"


def benchmark_model(run: str | None):
    """(model, description): a trained run's best checkpoint (`load_run`, the one loader), or an
    untrained default lld."""
    if run is not None:
        from ropedyn.training.run import load_run

        model, config = load_run(run, "best", "cpu")
        return model, f"run {run} ({config.model}, preset {config.preset}, trained)"
    from ropedyn.config import get_preset
    from ropedyn.models import build_model

    torch.manual_seed(0)
    model = build_model("lld", get_preset("default").model_config).eval()
    return model, "lld, preset default, UNTRAINED (no --run given)"


def transition(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A simulated (current, goal) mask pair: a random rope, one random on-rope drag."""
    from ropedyn.sim.episodes import sample_action
    from ropedyn.sim.rope import RopeSim

    sim, rng = RopeSim(), np.random.default_rng(seed)
    current = sim.reset(rng)
    sim.execute(sample_action(rng, current, p_off_rope=0.0))
    return current, sim.observe()


def mpc_episode(model, seed: int, actions: int, cost: str) -> dict:
    """Seconds of one MPC episode: `actions` times plan (H = 1) from the observed mask, execute."""
    from ropedyn.sim.episodes import sample_action
    from ropedyn.sim.rope import RopeSim

    sim, rng = RopeSim(), np.random.default_rng(seed)
    start = sim.reset(rng)
    state = sim.get_state()
    for _ in range(5):
        sim.execute(sample_action(rng, sim.observe(), p_off_rope=0.0))
    goal = torch.as_tensor(sim.observe()).float()
    sim.set_state(state)
    planner = RopePlanner(model, CEMConfig(), cost=cost)
    planner.reset(seed=seed)
    plan_s = sim_s = 0.0
    mask = start
    for _ in range(actions):
        t0 = time.perf_counter()
        u = planner.plan(torch.as_tensor(mask).float(), goal).action.double().numpy()
        t1 = time.perf_counter()
        sim.execute(u)
        mask = sim.observe()
        t2 = time.perf_counter()
        plan_s, sim_s = plan_s + t1 - t0, sim_s + t2 - t1
    return {
        "actions": actions,
        "cost": cost,
        "total_s": plan_s + sim_s,
        "plan_s": plan_s,
        "simulate_s": sim_s,
    }


def time_steps(planner: RopePlanner, current, goal, reps: int, batched: bool) -> dict:
    plan = planner.plan if batched else planner.plan_unbatched
    for seed in (-1, -2):  # warm-up: allocations, kernel choice
        planner.reset(seed=seed + 2**31)
        plan(current, goal)
    seconds, iterations, converged = [], [], []
    for i in range(reps):
        planner.reset(seed=i)
        start = time.perf_counter()
        result = plan(current, goal)
        seconds.append(time.perf_counter() - start)
        iterations.append(result.iterations)
        converged.append(result.converged)
    per_iteration = sum(seconds) / sum(iterations)
    return {
        "reps": reps,
        "median_s": statistics.median(seconds),
        "p90_s": float(np.quantile(seconds, 0.9)),
        "iterations_median": statistics.median(iterations),
        "iterations_max": max(iterations),
        "converged_fraction": sum(converged) / reps,
        "seconds_per_iteration": per_iteration,
        "candidates_per_s": planner.config.population / per_iteration,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", help="trained run folder (default: untrained default lld)")
    parser.add_argument("--reps", type=int, default=20, help="timed batched plan steps")
    parser.add_argument("--unbatched-reps", type=int, default=3, help="timed reference steps")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    model, described = benchmark_model(args.run)
    current, goal = (torch.as_tensor(m).float() for m in transition(args.seed))
    config = CEMConfig()  # N = 100, K = 50, the KL stop
    modes = {}
    runs = [(f"batched, cost {c}", True, False, args.reps, c) for c in COSTS]
    runs += [("batched, cost bce, oneDNN kernels", True, True, args.reps, "bce")]
    runs += [("one at a time (reference), cost bce", False, False, args.unbatched_reps, "bce")]
    for name, batched, onednn, reps, cost in runs:
        planner = RopePlanner(model, config, cpu_onednn=onednn, cost=cost)
        modes[name] = time_steps(planner, current, goal, reps, batched)
    reference = modes["one at a time (reference), cost bce"]["seconds_per_iteration"]
    for m in modes.values():
        m["speedup_vs_reference"] = reference / m["seconds_per_iteration"]

    print(f"model: {described}; CEM N={config.population}, K={config.elites}, H=1")
    print(
        f"{'mode':<38} {'median s':>9} {'p90 s':>8} {'iters':>6} {'conv.':>6} {'s/iter':>8} "
        f"{'cand/s':>8}"
    )
    for name, m in modes.items():
        print(
            f"{name:<38} {m['median_s']:>9.4f} {m['p90_s']:>8.4f} {m['iterations_median']:>6} "
            f"{m['converged_fraction']:>6.0%} {m['seconds_per_iteration']:>8.4f} "
            f"{m['candidates_per_s']:>8.0f}"
        )
    main_mode = modes[f"batched, cost {DEFAULT_COST}"]
    if main_mode["converged_fraction"] < 1:
        print("note: some steps hit CEMConfig.max_iterations (an untrained model's cost is flat)")
    target = main_mode["median_s"] < 0.1
    verdict = "met" if target else "MISSED"
    print(f"target < 0.1 s per converged step (default cost {DEFAULT_COST}): {verdict}")
    episode = mpc_episode(model, args.seed, 10, DEFAULT_COST)
    print(
        f"MPC episode, 10 actions, cost {DEFAULT_COST}: {episode['total_s']:.2f} s "
        f"(planning {episode['plan_s']:.2f} s, simulation {episode['simulate_s']:.2f} s)"
    )
    report = {
        "model": described,
        "cem": {"population": config.population, "elites": config.elites, "horizon": 1},
        "kl_threshold": config.kl_threshold,
        "modes": modes,
        "mpc_episode": episode,
        "target_s": 0.1,
        "target_met": target,
        "machine": machine_info(torch=torch.__version__, torch_threads=torch.get_num_threads()),
    }
    record(args.out, report)


if __name__ == "__main__":
    main()
