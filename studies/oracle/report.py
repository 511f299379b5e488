"""Write docs/studies/oracle.md from the oracle's results files.

    python studies/oracle/report.py            # rewrites the page
    python studies/oracle/report.py --check    # exit 1 if the page differs from the results

Reads results/oracle/population.json (`studies/oracle/population.py`, the development file)
and, when it exists, results/oracle/plan-sealed/plan.json (`ropedyn plan --oracle` on the
sealed test file) beside the models' results/centreline/plan-sealed/plan.json.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "studies"))
from generated import write_or_check  # noqa: E402  (the studies' page writer)

PAGE = ROOT / "docs" / "studies" / "oracle.md"
POPULATION = ROOT / "results" / "oracle" / "population.json"
SEALED = ROOT / "results" / "oracle" / "plan-sealed" / "plan.json"
MODELS = ROOT / "results" / "centreline" / "plan-sealed" / "plan.json"


def _ci(stat: dict, scale: float = 1.0, digits: int = 3) -> str:
    text = f"{scale * stat['mean']:.{digits}f}"
    if stat.get("ci"):
        low, high = stat["ci"]
        text += f" [{scale * low:.{digits}f}, {scale * high:.{digits}f}]"
    return text


def population_table(p: dict) -> list[str]:
    m = p["machine"]
    out = [
        f"Data: `{Path(p['data']).name}` (the development file), {p['trials']} one-step trials "
        f"x(t) -> x(t+1) drawn with seed {p['seed']} from every episode, the same trials for "
        f"every population; at most {next(iter(p['populations'].values()))['max_iterations']} "
        "CEM iterations, half of each population elites. Machine: "
        f"{m['cpu']}, {m['cores_available']} cores, one thread, beside other work (the seconds "
        "are wall time per plan under that load). 95% intervals resample whole episodes.",
        "",
        "| population | simulated drags per plan | s per plan | centreline cm | IoU | "
        "within 2 cm |",
        "|---|---|---|---|---|---|",
    ]
    for n, e in sorted(p["populations"].items(), key=lambda kv: int(kv[0])):
        out.append(
            f"| {n} | {e['simulated_per_plan']:.0f} | {e['seconds_per_plan']:.1f} | "
            f"{_ci(e['centreline_m'], 100, 2)} | {_ci(e['iou'])} | {_ci(e['success_rate'], 1, 2)} |"
        )
    z = p["no_op"]
    out.append(
        f"| doing nothing | 0 | - | {_ci(z['centreline_m'], 100, 2)} | {_ci(z['iou'])} | "
        f"{_ci(z['success_rate'], 1, 2)} |"
    )
    return out


def sealed_table(oracle: dict, models: dict) -> list[str]:
    o, s = oracle["baselines"]["oracle"], oracle["settings"]
    rows = {"oracle": o, **models["runs"]}
    rows.update({k: oracle["baselines"][k] for k in ("ground_truth", "no_op")})
    same = s["frames"] == models["settings"]["frames"]
    ks = list(o["goals"] or {})
    out = [
        f"On the sealed file `{Path(s['data']).name}`: the oracle at population "
        f"{o['population']} on {s['trials']} one-step goals "
        + ("(the models' own trials)" if same else "(other trials than the models')")
        + f" and {max(s['goal_trials'].values())} goals per k of its own draw; the models "
        f"with {max(models['settings']['goal_trials'].values())} per k. Success: the "
        f"centreline within {100 * s['success_m']:.0f} cm, up to {s['max_actions']} actions.",
        "",
        "| policy | one-step IoU | one-step centreline cm | "
        + " | ".join(f"k = {k}: success" for k in ks)
        + " |",
        "|---|---|---|" + "---|" * len(ks),
    ]
    for name, r in rows.items():
        c = r["closed_loop"]
        cells = [_ci(c["iou"]), _ci(c["centreline_m"], 100, 2)]
        for k in ks:
            g = (r.get("goals") or {}).get(k)
            cells.append(
                "-"
                if g is None
                else _ci({"mean": g["success_rate"], "ci": g.get("success_rate_ci")}, 1, 2)
            )
        out.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return out


def page() -> str:
    lines = [
        "# The planning upper bound: the simulator as the planner's model",
        "",
        "**Question.** How much of the planning gap is the model's, and how much the search's? "
        "`ropedyn plan --oracle` plans with the same CEM, grasp constraint, horizon and trials, "
        "scoring each candidate by simulating it from the exact current state "
        "([../planning.md](../planning.md)). Each candidate costs a simulated drag, so the "
        "oracle can afford only small populations on this machine: how does its result "
        "depend on the population?",
        "",
        "**Rerun.** `python studies/oracle/population.py --data test2k.h5 --trials 30 "
        "--populations 5 10 20`; `ropedyn plan --oracle --data sealed2k.h5 --split all "
        "--trials 100 --goal-trials 10 --seed 0 --threads 1 --out results/oracle/plan-sealed`; "
        "`python studies/oracle/report.py` writes this page.",
        "",
        "## Population, on the development file",
        "",
    ]
    if not POPULATION.is_file():
        raise SystemExit(f"{POPULATION.relative_to(ROOT)} is missing")
    population = json.loads(POPULATION.read_text())
    lines += population_table(population)
    if SEALED.is_file():
        lines += ["", "## The bound on the sealed file", ""]
        lines += sealed_table(json.loads(SEALED.read_text()), json.loads(MODELS.read_text()))
    lines += ["", "## Verdict", "", *verdict(population), ""]
    return "\n".join(lines)


def verdict(p: dict) -> list[str]:
    pops = sorted(p["populations"].items(), key=lambda kv: int(kv[0]))
    (lo, first), (hi, last) = pops[0], pops[-1]
    models = json.loads(MODELS.read_text())
    population = models["settings"]["cem"]["population"]
    scored = {n: population * r["iterations"]["mean"] for n, r in models["runs"].items()}
    fewest = min(scored.values())
    out = [
        f"The search, not the prediction, limits the oracle at these sizes: from population "
        f"{lo} to {hi} its one-step success within 2 cm goes from "
        f"{first['success_rate']['mean']:.2f} to {last['success_rate']['mean']:.2f} and its "
        f"centreline error from {100 * first['centreline_m']['mean']:.2f} to "
        f"{100 * last['centreline_m']['mean']:.2f} cm, with exact predictions throughout, and "
        "it has not levelled off. The model planners score "
        f"{fewest:.0f} or more candidates per plan (N = {population} times their mean "
        f"iterations on the sealed file); the oracle at most {last['simulated_per_plan']:.0f}. "
        "Its numbers are therefore a lower bound on what exact prediction allows, not the "
        "ceiling: where a model plans better than the oracle it does so by searching more. "
        "The split of a gap into model error and search error holds only at equal search; "
        "on this machine the oracle cannot be given the models' budget (one simulated drag "
        "per candidate).",
    ]
    if SEALED.is_file():
        o = json.loads(SEALED.read_text())["baselines"]["oracle"]
        out += [
            "",
            f"On the sealed file the oracle ran at population {o['population']}, "
            f"{o['plan_seconds']['mean']:.1f} s per plan on average (one core, beside other "
            "work).",
        ]
    return out


def main(argv: list[str] | None = None) -> int:
    return write_or_check(PAGE, page, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    raise SystemExit(main())
