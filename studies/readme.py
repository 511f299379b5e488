"""Write the README's results block from the results files.

    python studies/readme.py            # rewrites README.md between the results markers
    python studies/readme.py --check    # exit 1 if the README differs from the results

Every number between `<!-- results:begin -->` and `<!-- results:end -->` comes from these
files; nothing is typed:

    results/centreline/evaluate-sealed-image/metrics.json   prediction, sealed test file
    results/centreline/plan-sealed/plan.json                 planning, sealed test file
    results/oracle/plan-sealed/plan.json                     its upper bound (`plan --oracle`)
    results/fair-baselines/plan-sealed-NAME/plan.json        the fair E2C and E2C++, planned
    results/paper-preset/plan-sealed/plan.json               the paper preset's one-step plans,
                                                             once it has them
    docs/results/full/results.json                           the paper's claims
"""

from __future__ import annotations

import functools
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "studies" / "centreline"))
from generated import write_or_check  # noqa: E402  (the studies' page writer)
from report import _ci as interval  # noqa: E402  (the centreline study's table pieces)
from report import plan_table  # noqa: E402

README = ROOT / "README.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
SEALED = ROOT / "results" / "centreline"
FULL = ROOT / "docs" / "results" / "full" / "results.json"
ORACLE = ROOT / "results" / "oracle" / "plan-sealed" / "plan.json"
FAIR = ROOT / "results" / "fair-baselines"
PAPER = ROOT / "results" / "paper-preset"


FAIR_RUNS = ("e2c-s0", "e2c++-s0")
WARP_RUN = "lld-warp-s0"


def other_plans() -> dict[str, dict]:
    """Runs planned apart on the sealed file's trials: {run name: its plan.json}; of the fair
    baselines and `lld-warp`, those planned so far (docs/studies/fair-baselines-planning.md
    names the rest)."""
    plans = {
        name: _load(FAIR / f"plan-sealed-{name}" / "plan.json")
        for name in (*FAIR_RUNS, WARP_RUN)
        if (FAIR / f"plan-sealed-{name}" / "plan.json").is_file()
    }
    if (PAPER / "plan-sealed" / "plan.json").is_file():
        plans["paper"] = _load(PAPER / "plan-sealed" / "plan.json")
    return plans


@functools.cache  # the page reads some files from several places
def _load(path: Path) -> dict:
    if not path.is_file():
        raise SystemExit(f"{path.relative_to(ROOT)} is missing: the README's tables need it")
    return json.loads(path.read_text())


def _ci(entry: dict, step: int, scale: float = 1.0, digits: int = 3) -> str:
    """The step's mean and its interval: '0.609 [0.596, 0.621]'."""
    return f"{scale * entry['mean'][step]:.{digits}f}" + interval(entry, step, digits, scale)


def prediction() -> list[str]:
    m = _load(SEALED / "evaluate-sealed-image" / "metrics.json")
    data, ev = m["data"], m["evaluation"]
    out = [
        f"**Prediction**, ten steps from one mask and the true actions (the paper's image-feedback "
        f"mode), on the {data['n_windows']} ten-step windows of the sealed test file "
        f"`{Path(data['path']).name}` ({ev['intervals']['episodes']} episodes), beside `copy` "
        "(x(t+k) = x(t)); 95% intervals resample whole episodes:",
        "",
        "| model | IoU step 1 | IoU step 10 | Chamfer px step 1 | step 10 | centreline cm step 1 "
        "| step 10 |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, e in {**m["runs"], **m["baselines"]}.items():
        i, c, cl = e["iou"], e["chamfer_px"], e["centreline_m_all"]
        out.append(
            f"| `{name}` | {_ci(i, 0)} | {_ci(i, 9)} | {_ci(c, 0, digits=2)} | "
            f"{_ci(c, 9, digits=2)} | {_ci(cl, 0, 100, 2)} | {_ci(cl, 9, 100, 2)} |"
        )
    fair = m["baselines"].get("copy_calibrated")
    if fair is not None:
        first = fair["iou"]["mean"][0]
        below = [f"`{n}`" for n, e in m["runs"].items() if e["iou"]["mean"][0] <= first]
        plain = m["baselines"]["copy"]["iou"]["mean"][0]
        words = (
            "`copy_calibrated` is the copy blurred and cut where the training file's validation "
            f"split chose (docs/evaluation.md): step-1 IoU {first:.3f} against `copy`'s "
            f"{plain:.3f}."
        )
        if below:
            verb = "predicts" if len(below) == 1 else "predict"
            words += f" {', '.join(below)} {verb} step 1 no better than it, in IoU."
        out += ["", words]
    return out


def planning() -> list[str]:
    plan = _load(SEALED / "plan-sealed" / "plan.json")
    old = (
        SEALED / "plan-sealed" / "intervals.json"
    )  # intervals of a file from before plan.json had them
    intervals = _load(old) if old.is_file() else None
    oracle = _load(ORACLE) if ORACLE.is_file() else None
    rows = plan_table(plan, intervals, oracle, other_plans())
    out = ["**Planning**, " + rows[0][0].lower() + rows[0][1:], *rows[1:]]
    said = planning_words(plan, oracle, other_plans())
    return out + (["", said] if said else [])


def planning_words(plan: dict, oracle: dict | None, others: dict[str, dict]) -> str:
    """In plain words: the rows planned apart, models that plan no better than doing nothing,
    and what the oracle's row means beside the models'."""
    one_step = {n: r["closed_loop"]["iou"]["mean"] for n, r in plan["runs"].items()}
    one_step.update({n: o["runs"][n]["closed_loop"]["iou"]["mean"] for n, o in others.items()})
    no_op = plan["baselines"]["no_op"]["closed_loop"]["iou"]["mean"]
    fair = [n for n in FAIR_RUNS if n in others]
    missing = [f"`{n}`" for n in FAIR_RUNS if n not in others]
    parts = []
    if fair:
        parts.append(
            f"{' and '.join(f'`{n}`' for n in fair)} {'is' if len(fair) == 1 else 'are'} the "
            f"fair E2C baseline{'' if len(fair) == 1 else 's'} on the default's autoencoder, "
            "with the cost that planned best "
            "on the development file "
            "([docs/studies/fair-baselines-planning.md](docs/studies/fair-baselines-planning.md))"
            + (f"; {', '.join(missing)} is not planned yet" if missing else "")
        )
    if WARP_RUN in others:
        cost = others[WARP_RUN]["settings"]["cost"]
        parts.append(
            f"`{WARP_RUN}` is `lld` that moves x(t) instead of redrawing it, trained for a CPU's "
            f"budget, with cost `{cost}`, chosen the same way"
        )
    if "paper" in others:
        parts.append(
            "`paper` is the paper's preset after a CPU's budget of training, with the paper's "
            "cost, on the one-step goals only "
            "([docs/studies/paper-preset.md](docs/studies/paper-preset.md))"
        )
    words = ["; ".join(parts) + "."] if parts else []
    losers = [f"`{n}`" for n, v in one_step.items() if v <= no_op]
    if losers:
        words.append(
            f"{', '.join(losers)} {'plans' if len(losers) == 1 else 'plan'} one-step goals no "
            "better than doing nothing."
        )
    if oracle is not None:
        o = oracle["baselines"]["oracle"]
        best = max(one_step, key=one_step.get)
        searched = o["simulated_per_plan"]["mean"]
        population = plan["settings"]["cem"]["population"]
        planned = [*plan["runs"].values(), *(o["runs"][n] for n, o in others.items())]
        scored = min(population * r["iterations"]["mean"] for r in planned)
        goals = o.get("goals") or {}
        reached = ", ".join(
            f"k = {k}: {g['success_rate']:.2f} of {g['trials']}" for k, g in goals.items()
        )
        if o["closed_loop"]["iou"]["mean"] < one_step[best]:
            words.append(
                f"The oracle predicts exactly yet plans one-step goals worse than `{best}`: it "
                f"searches {searched:.0f} simulated candidates per plan where the models score "
                f"{scored:.0f} or more, so on one step it is search-limited and bounds nothing "
                "from above."
            )
        else:
            words.append(
                f"Between `{best}` and the oracle lies the model's error: the oracle predicts "
                f"exactly with {searched:.0f} simulated candidates per plan."
            )
        if reached:
            words.append(
                f"Replanning after every action, it reaches the goals ({reached}) "
                "([docs/studies/oracle.md](docs/studies/oracle.md))."
            )
    return " ".join(words)


PAPER_TABLE_I = {
    "ours (paper)": (18.20, 9.46, 0.59, 0.27),
    "E2C++ (paper)": (29.35, 5.86, 1.12, 0.18),
}
"""The paper's Table I: action score and state score, mean +- std over its 100 trials."""


def table_one() -> list[str]:
    """The paper's Table I beside the same scores of the planned models on the sealed file."""
    plan = _load(SEALED / "plan-sealed" / "plan.json")
    entries = dict(plan["runs"])
    entries.update({name: other["runs"][name] for name, other in other_plans().items()})
    if ORACLE.is_file():
        entries["oracle"] = _load(ORACLE)["baselines"]["oracle"]
    entries["random"] = plan["baselines"]["random"]
    out = [
        "**The paper's Table I** beside the same scores of these one-step trials: the action "
        "score is the mean over (x, y, l, theta) of (planned - true)^2, here in pixels, metres "
        "and radians (theta's raw difference, as the paper's MSE), so x and y dominate it; the "
        "paper does not give its units. The state score is the pixel MSE of the model's "
        "prediction under the planned action against the goal, here the mean over the 2,500 "
        "pixels and the sum; the paper's scale is not stated (as a mean, 0.59 would be 59% of "
        "the pixels wrong; as a sum, under one pixel). Several actions reach one goal, so a low "
        "action score is not needed to plan well:",
        "",
        "| planner | action score | state score, the paper's scale | pixel mean | pixel sum |",
        "|---|---|---|---|---|",
    ]
    for name, (a, a_sd, st, st_sd) in PAPER_TABLE_I.items():
        out.append(f"| {name} | {a:.2f} +- {a_sd:.2f} | {st:.2f} +- {st_sd:.2f} | - | - |")
    for name, r in entries.items():
        action = r.get("action_score")
        cells = ["-"] if action is None else [f"{action['mean']:.2f} +- {action['std']:.2f}"]
        cells.append("-")
        for key, digits in (("state_score", 4), ("state_score_sum", 1)):
            v = r.get(key)
            cells.append("-" if v is None else f"{v['mean']:.{digits}f} +- {v['std']:.{digits}f}")
        out.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return out


def claims() -> list[str]:
    r = _load(FULL)
    scale = r["scale"]
    out = [
        f"**The paper's claims**, by `ropedyn reproduce --scale {scale['name']}` "
        f"({scale['transitions']:,} training transitions, every compared model and ablation; "
        "[its report](docs/results/full/report.md)). It ran the earlier default preset and was "
        "measured on the development file (seed 1), not the sealed one:",
        "",
        "| claim of the paper | verdict here |",
        "|---|---|",
    ]
    for c in r["claims"]:
        numbers = c["sentence"].split(" here ", 1)[-1].strip().rstrip(".")
        out.append(f"| {c['text']} | **{c['verdict']}** {numbers} |")
    return out


def block() -> str:
    lines = [BEGIN, *prediction(), "", *planning(), "", *table_one(), "", *claims(), END]
    return "\n".join(lines)


def updated(text: str) -> str:
    if BEGIN not in text or END not in text:
        raise SystemExit(f"README.md has no {BEGIN} ... {END} block")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head + block() + tail


def main(argv: list[str] | None = None) -> int:
    return write_or_check(
        README, lambda: updated(README.read_text()), __doc__.splitlines()[0], argv
    )


if __name__ == "__main__":
    raise SystemExit(main())
