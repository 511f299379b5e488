"""Write docs/studies/fair-baselines-planning.md: the compared models that the shipped set does
not plan (the fair E2C and E2C++, `lld-warp`), each with the cost that planned it best on the
development file, on the sealed file's trials.

    python studies/fair_baselines/report.py [--check]

Every number on the page comes from these files; nothing is typed:

    results/plan-study/DEV/NAME-COST-H1.json             the development file: chooses the cost
    results/fair-baselines/plan-sealed-NAME/plan.json    the sealed file, the chosen cost
    results/centreline/plan-sealed/plan.json             the shipped models, the same trials
"""

from __future__ import annotations

import csv
import functools
import json
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "studies"))
from generated import write_or_check  # noqa: E402  (the studies' page writer)

PAGE = ROOT / "docs" / "studies" / "fair-baselines-planning.md"
STUDY = ROOT / "results" / "plan-study"
SEALED = ROOT / "results" / "fair-baselines"
SHIPPED = ROOT / "results" / "centreline" / "plan-sealed" / "plan.json"
ORACLE = ROOT / "results" / "oracle" / "plan-sealed" / "plan.json"
COSTS = ("latent", "bce")


@dataclass(frozen=True)
class Compared:
    """A model planned apart: where its development-file study lies and how it was trained."""

    dev: str
    """Its folder under results/plan-study/."""
    trained: str
    """How it was trained, for the page's budget paragraph."""


E2C_TRAINING = (
    "5 joint epochs from the default's autoencoder (`ropedyn train --model e2c|e2c++ --preset "
    "default --set train.order=joint --set train.window=1 --set train.epochs_joint=5 --set "
    "train.patience=0 --set train.lr=3e-4 --init-autoencoder pretrained:default --seed 0 "
    "--threads 1`)"
)
MODELS = {
    "e2c-s0": Compared("e2c-fair", E2C_TRAINING),
    "e2c++-s0": Compared("e2c-fair", E2C_TRAINING),
    "lld-warp-s0": Compared(
        "lld-warp-fair",
        "the `default` preset's dynamics stage cut to its first 6 of 16 epochs, on the default's "
        "autoencoder (`ropedyn train --model lld-warp --preset default --init-autoencoder "
        "pretrained:default --set train.epochs_dynamics=6 --seed 0 --threads 1`), a budget "
        "of this CPU: with the default's 4 rigid copies of every episode each epoch is five "
        "passes over the training file",
    ),
}


def _dev(name: str) -> Path:
    return STUDY / MODELS[name].dev


def planned() -> tuple[str, ...]:
    """The models planned so far: those with their sealed plan.json (the page names the others
    as not planned yet)."""
    return tuple(m for m in MODELS if (SEALED / f"plan-sealed-{m}" / "plan.json").is_file())


def dev_settings() -> dict:
    """The development study's settings, the same for every model planned (checked): the
    page states them once."""
    settings = [_load(_dev(n) / "baselines.json")["settings"] for n in planned()]
    keys = ("trials", "goal_trials", "seed", "frames", "goal_frames")
    first = settings[0]
    for s in settings[1:]:
        same_file = Path(s["data"]).name == Path(first["data"]).name
        if not same_file or any(s[k] != first[k] for k in keys):
            raise SystemExit("the models' development studies ran on different trials")
    return first


@functools.cache  # the page reads some files from several places
def _load(path: Path) -> dict:
    if not path.is_file():
        raise SystemExit(f"{path.relative_to(ROOT)} is missing: the page needs it")
    return json.loads(path.read_text())


def choice_key(r: dict) -> tuple[float, float]:
    """What chose each model's cost on the development file: the mean goal success rate over
    k = 3 and 5, then the one-step closed-loop IoU."""
    rates = [g["success_rate"] for g in r["goals"].values()]
    return sum(rates) / len(rates), r["closed_loop"]["iou"]["mean"]


def chosen_costs() -> dict[str, str]:
    """Each model's cost: the best `choice_key` on the development file."""
    return {
        name: max(COSTS, key=lambda c: choice_key(_load(_dev(name) / f"{name}-{c}-H1.json")))
        for name in planned()
    }


def sealed_plans() -> dict[str, dict]:
    """name -> its sealed plan.json, checked to hold the shipped models' one-step trials."""
    shipped = _load(SHIPPED)["settings"]
    plans = {}
    for name in planned():
        plan = _load(SEALED / f"plan-sealed-{name}" / "plan.json")
        s = plan["settings"]
        if s["frames"] != shipped["frames"] or s["goal_frames"] != shipped["goal_frames"]:
            raise SystemExit(f"{name} was planned on other trials than the shipped models")
        plans[name] = plan
    return plans


def _rate(g: dict) -> str:
    ci = g.get("success_rate_ci")
    return f"{g['success_rate']:.2f}" + ("" if ci is None else f" [{ci[0]:.2f}, {ci[1]:.2f}]")


def _iou(c: dict) -> str:
    ci = c["iou"].get("ci")
    return f"{c['iou']['mean']:.3f}" + ("" if ci is None else f" [{ci[0]:.3f}, {ci[1]:.3f}]")


def dev_table() -> list[str]:
    rows = [
        "| model | cost | one-step IoU | k = 3 success | k = 5 success | seconds per plan |",
        "|---|---|---|---|---|---|",
    ]
    chosen = chosen_costs()
    for name in planned():
        for cost in COSTS:
            r = _load(_dev(name) / f"{name}-{cost}-H1.json")
            mark = " (chosen)" if chosen[name] == cost else ""
            rows.append(
                f"| `{name}` | `{cost}`{mark} | {_iou(r['closed_loop'])} | "
                f"{_rate(r['goals']['3'])} | {_rate(r['goals']['5'])} | "
                f"{r['plan_seconds']['mean']:.2f} |"
            )
    return rows


def sealed_entries() -> dict[str, dict]:
    """Row label -> plan entry: the fair baselines, the shipped models and the references."""
    shipped = _load(SHIPPED)
    entries = {
        f"`{name}`, cost `{shipped['settings']['cost']}`": r for name, r in shipped["runs"].items()
    }
    for name, plan in sealed_plans().items():
        entries[f"`{name}`, cost `{plan['settings']['cost']}`"] = plan["runs"][name]
    # the oracle: the same one-step trials, its own goals per k (docs/studies/oracle.md)
    if ORACLE.is_file():
        oracle = _load(ORACLE)
        if oracle["settings"]["frames"] != shipped["settings"]["frames"]:
            raise SystemExit("the oracle was planned on other one-step trials than the models")
        goals = oracle["settings"]["goal_trials"]
        population = oracle["settings"]["oracle_population"]
        entries[f"`oracle` (N = {population}, {max(goals.values())} goals per k)"] = oracle[
            "baselines"
        ]["oracle"]
    entries.update({f"`{n}`": b for n, b in shipped["baselines"].items()})
    return entries


def sealed_table() -> list[str]:
    rows = [
        "| policy | one-step IoU | k = 3 success | cm | actions | k = 5 success | cm | actions "
        "| action score | state score (pixel mean) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, r in sealed_entries().items():
        cells = [_iou(r["closed_loop"])]
        for k in ("3", "5"):
            g = (r.get("goals") or {}).get(k)
            cells += (
                ["-", "-", "-"]
                if g is None
                else [
                    _rate(g),
                    f"{100 * g['centreline_m']['mean']:.2f}",
                    f"{g['actions_taken']['mean']:.1f}",
                ]
            )
        for key, digits in (("action_score", 2), ("state_score", 4)):
            v = r.get(key)
            cells.append("-" if v is None else f"{v['mean']:.{digits}f} +- {v['std']:.{digits}f}")
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    return rows


def verdict() -> str:
    shipped = _load(SHIPPED)
    lld = shipped["runs"]["lld"]
    no_op = shipped["baselines"]["no_op"]["closed_loop"]["iou"]["mean"]
    words = []
    for name, plan in sealed_plans().items():
        r = plan["runs"][name]
        one = r["closed_loop"]["iou"]["mean"]
        rates = {k: g["success_rate"] for k, g in r["goals"].items()}
        ci = r["closed_loop"]["iou"].get("ci")
        above = ci is not None and ci[0] > no_op
        words.append(
            f"`{name}` (cost `{plan['settings']['cost']}`) ends one-step trials at IoU {one:.3f} "
            f"({'above' if above else 'not clearly above'} no-op's {no_op:.3f}) and reaches "
            f"{rates['3']:.2f} / {rates['5']:.2f} of the goals 3 / 5 actions away, against "
            f"`lld`'s {lld['closed_loop']['iou']['mean']:.3f} and "
            f"{lld['goals']['3']['success_rate']:.2f} / {lld['goals']['5']['success_rate']:.2f}"
        )
    return "; ".join(words) + "."


def training_curve(name: str) -> str:
    """In words, from the run's metrics.csv kept beside its sealed plan (where it was kept):
    each epoch's validation total and seconds, and the epoch whose weights were planned."""
    path = SEALED / f"{name}-metrics.csv"
    if not path.is_file():
        return ""
    with path.open() as f:
        rows = [r for r in csv.DictReader(f) if r["stage"] == "dynamics"]
    totals = [float(r["val_total"]) for r in rows]
    seconds = [float(r["seconds"]) for r in rows]
    best = totals.index(min(totals)) + 1
    where = (
        "the last, so the loss was still falling when the budget ended"
        if best == len(totals)
        else f"of {len(totals)}"
    )
    return (
        f" `{name}`'s dynamics epochs (`{path.relative_to(ROOT)}`) took "
        f"{min(seconds):.0f}-{max(seconds):.0f} s each; validation total by epoch "
        + ", ".join(f"{t:,.0f}" for t in totals)
        + f"; the planned weights are epoch {best}'s, {where}."
    )


def _grouped(field: str) -> dict[str, list[str]]:
    """The planned models by one field of their `Compared` (its value -> the names, in order)."""
    groups: dict[str, list[str]] = {}
    for name in planned():
        groups.setdefault(getattr(MODELS[name], field), []).append(name)
    return groups


def _listed(names) -> str:
    quoted = [f"`{n}`" for n in names]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " and " + quoted[-1]


def page() -> str:
    first = planned()[0]
    some = _load(_dev(first) / f"{first}-{COSTS[0]}-H1.json")
    dev = dev_settings()
    sealed = next(iter(sealed_plans().values()))["settings"]
    trained = "; ".join(f"{_listed(names)}: {how}" for how, names in _grouped("trained").items())
    trained += "." + "".join(training_curve(name) for name in planned())
    studies = "; ".join(
        "`python studies/planning/planning.py --data test2k.h5 --split all "
        + " ".join(f"--run {n}=runs/{n}" for n in names)
        + f" --costs {' '.join(COSTS)} --horizons 1 --trials {dev['trials']} --goal-trials "
        f"{max(dev['goal_trials'].values())} --seed 0 --out results/plan-study/{folder}`"
        for folder, names in _grouped("dev").items()
    )
    lines = [
        "# The compared models, planned apart",
        "",
        "**Question.** `e2c-s0` and `e2c++-s0` are E2C and E2C++ trained as their paper says "
        "on the `default` preset's autoencoder, the same latent size and the same data "
        "([e2c-fairness.md](e2c-fairness.md)); `lld-warp-s0` is `lld` with a next-mask head "
        "that moves x(t) instead of redrawing it ([lld-warp.md](lld-warp.md)), on the same "
        "autoencoder. None of them is shipped, so the shipped set's plan does not hold them. "
        "Which planning cost suits each, and how do they plan beside `lld`?",
        "",
        f"**Data and roles.** The cost of each is chosen on the development file "
        f"`{Path(dev['data']).name}` (seed 1): {dev['trials']} one-step trials and "
        f"{max(dev['goal_trials'].values())} goal trials per k, seed {dev['seed']}, the same "
        "trials for every model, by the mean "
        "success rate over k = 3 and 5, then the one-step IoU; so few trials tell only large "
        "differences apart (a rate of 10 trials moves in steps of 0.1). Then each is planned "
        "once with its "
        f"cost on the sealed file `{Path(sealed['data']).name}`: {sealed['trials']} one-step "
        f"trials and {max(sealed['goal_trials'].values())} goals per k, the very trials of "
        "the shipped models ([centreline.md](centreline.md)).",
        "",
        f"**Budget, machine, seed.** {trained} {some['machine']['cpu']}, "
        f"{some['machine']['cores_available']} cores, one thread per job, beside one or two "
        "other one-thread jobs; seed 0.",
        "",
        f"**Rerun.** {studies}; then for "
        "each model `ropedyn plan --runs runs/NAME --names NAME --data sealed2k.h5 --split all "
        "--goal-trials 50 --threads 1 --cost COST --out results/fair-baselines/plan-sealed-NAME` "
        "and `python studies/fair_baselines/report.py`.",
        "",
        "## The development file: which cost",
        "",
        *dev_table(),
        "",
        "## The sealed file",
        "",
        "Closed loop in MuJoCo; 95% intervals resample whole episodes; the goal columns are "
        "the success rate within 10 actions, the final centreline error and the actions taken. "
        "The action and state scores are the paper's Table I measures (README, Results):",
        "",
        *sealed_table(),
        "",
        "## Verdict",
        "",
        verdict(),
        "",
    ]
    waiting = [f"`{m}`" for m in MODELS if m not in planned()]
    if waiting:
        lines += [
            f"Not planned yet: {', '.join(waiting)}: its training has not finished; then the "
            "commands above plan it.",
            "",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return write_or_check(PAGE, page, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    sys.exit(main())
