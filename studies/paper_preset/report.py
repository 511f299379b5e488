"""Write docs/studies/paper-preset.md from results/paper-preset/ (and the sealed planning of
the shipped models, for the same one-step trials).

    python studies/paper_preset/report.py [--check]

Every number on the page comes from these files; nothing is typed:

    results/paper-preset/training.json                      each stage's epochs (record.py)
    results/paper-preset/evaluate-sealed-image/metrics.json  `paper` beside `lld` and `copy`
    results/paper-preset/plan-sealed/plan.json               `paper`'s one-step plans
    results/centreline/plan-sealed/plan.json                 `lld`'s, on the same trials
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "studies"))
from generated import write_or_check  # noqa: E402  (the studies' page writer)

PAGE = ROOT / "docs" / "studies" / "paper-preset.md"
RESULTS = ROOT / "results" / "paper-preset"
SHIPPED_PLAN = ROOT / "results" / "centreline" / "plan-sealed" / "plan.json"
STEPS = (1, 2, 3, 5, 10)


def _load(path: Path) -> dict:
    if not path.is_file():
        raise SystemExit(f"{path.relative_to(ROOT)} is missing: the page needs it")
    return json.loads(path.read_text())


def _ci(entry: dict, i: int, digits: int = 3, scale: float = 1.0) -> str:
    """'0.345 [0.334, 0.356]' of a per-step entry (mean and ci lists)."""
    text = f"{scale * entry['mean'][i]:.{digits}f}"
    ci = (entry.get("ci") or [None] * (i + 1))[i]
    if ci is None:
        return text
    return text + f" [{scale * ci[0]:.{digits}f}, {scale * ci[1]:.{digits}f}]"


def paper_parameters() -> int:
    """The `paper` preset's `lld`, counted on the meta device (nothing allocated)."""
    from ropedyn.config import get_preset
    from ropedyn.models.registry import parameter_count

    return parameter_count("lld", get_preset("paper").model_config)


def _machine(m: dict) -> str:
    return f"{m['cpu']}, {m['cores_available']} cores"


def _span(values: list[float], digits: int) -> str:
    """'219-327', or one value when there is one."""
    low, high = f"{min(values):.{digits}f}", f"{max(values):.{digits}f}"
    return low if low == high else f"{low}-{high}"


def _epochs(n: int) -> str:
    return f"{n} epoch" + ("" if n == 1 else "s")


def training_table(t: dict) -> list[str]:
    rows = [
        "| stage | epochs run (the paper's) | seconds per epoch | windows per second | "
        "validation loss, first -> last | epoch kept |",
        "|---|---|---|---|---|---|",
    ]
    for stage, epochs in t["stages"].items():
        secs = [e["seconds"] for e in epochs]
        rate = [e["samples_per_s"] for e in epochs]
        kept = [e["epoch"] for e in epochs if e["best"]]
        rows.append(
            f"| {stage} | {len(epochs)} ({t['paper_epochs'][stage]}) | {_span(secs, 0)} | "
            f"{_span(rate, 1)} | "
            f"{epochs[0]['val_total']:.1f} -> {epochs[-1]['val_total']:.1f} | "
            f"{kept[-1] if kept else '-'} |"
        )
    return rows


def prediction_table(m: dict) -> list[str]:
    entries = {**m["runs"], **m["baselines"]}
    head = " | ".join(f"IoU {s}" for s in STEPS)
    rows = [
        f"| model | reconstruction IoU | threshold | {head} | Chamfer px 1 | 10 | "
        "centreline cm 1 | 10 |",
        "|---|---|---|" + "---|" * (len(STEPS) + 4),
    ]
    for name, e in entries.items():
        recon = e.get("reconstruction")
        threshold = e.get("threshold")
        cells = [
            "-" if recon is None else f"{recon['iou']:.3f}",
            "-" if threshold is None else f"{threshold['value']:.2f}",
            *(_ci(e["iou"], s - 1) for s in STEPS),
            _ci(e["chamfer_px"], 0, 2),
            _ci(e["chamfer_px"], 9, 2),
            _ci(e["centreline_m_all"], 0, 2, 100),
            _ci(e["centreline_m_all"], 9, 2, 100),
        ]
        rows.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return rows


def planning_table(plan: dict, shipped: dict) -> list[str]:
    if plan["settings"]["frames"] != shipped["settings"]["frames"]:
        raise SystemExit("the paper preset was planned on other one-step trials than lld")
    entries = {
        f"`paper`, cost `{plan['settings']['cost']}`": plan["runs"]["paper"],
        f"`lld`, cost `{shipped['settings']['cost']}`": shipped["runs"]["lld"],
        **{f"`{n}`": b for n, b in plan["baselines"].items()},
    }
    rows = [
        "| policy | closed-loop IoU | centreline cm | normalised (no-op 0, truth 1) | "
        "action score | seconds per plan |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in entries.items():
        c = r["closed_loop"]
        iou = f"{c['iou']['mean']:.3f}"
        if c["iou"].get("ci"):
            iou += f" [{c['iou']['ci'][0]:.3f}, {c['iou']['ci'][1]:.3f}]"
        norm = c.get("normalised_vs_no_op")
        action = r.get("action_score")
        secs = r.get("plan_seconds")
        rows.append(
            f"| {name} | {iou} | {100 * c['centreline_m']['mean']:.2f} | "
            f"{'-' if norm is None else format(norm['mean'], '.2f')} | "
            f"{'-' if action is None else format(action['mean'], '.2f')} | "
            f"{'-' if secs is None else format(secs['mean'], '.2f')} |"
        )
    return rows


def verdict(m: dict, plan: dict | None, shipped: dict) -> str:
    paper, lld, copy = m["runs"]["paper"], m["runs"]["lld"], m["baselines"]["copy"]
    # lld's paired differences are lld minus the first run, `paper`
    diff = lld["vs_first"]["iou"]
    first, last = paper["iou"]["mean"], lld["iou"]["mean"]
    words = []
    for i, step in ((0, 1), (9, 10)):
        lo, hi = diff["ci"][i]
        if lo > 0:
            how = "below `lld`'s"
        elif hi < 0:
            how = "above `lld`'s"
        else:
            how = "level with `lld`'s (the interval of the difference holds 0)"
        beat = "above" if first[i] > copy["iou"]["mean"][i] else "not above"
        words.append(
            f"at step {step} its IoU {first[i]:.3f} is {how} {last[i]:.3f} "
            f"(difference [{-hi:.3f}, {-lo:.3f}]) and {beat} `copy`'s "
            f"{copy['iou']['mean'][i]:.3f}"
        )
    if plan is None:
        return "At this budget, " + "; ".join(words) + "."
    p = plan["runs"]["paper"]["closed_loop"]["iou"]["mean"]
    s = shipped["runs"]["lld"]["closed_loop"]["iou"]["mean"]
    n = plan["baselines"]["no_op"]["closed_loop"]["iou"]["mean"]
    plan_words = (
        f"Planned one step ahead, it ends at closed-loop IoU {p:.3f}, against `lld`'s {s:.3f} "
        f"and doing nothing's {n:.3f}."
    )
    return "At this budget, " + "; ".join(words) + ". " + plan_words


def page() -> str:
    t = _load(RESULTS / "training.json")
    m = _load(RESULTS / "evaluate-sealed-image" / "metrics.json")
    planned = (RESULTS / "plan-sealed" / "plan.json").is_file()
    plan = _load(RESULTS / "plan-sealed" / "plan.json") if planned else None
    shipped = _load(SHIPPED_PLAN)
    parameters = paper_parameters()
    ae, dyn = t["stages"]["autoencoder"], t["stages"]["dynamics"]
    hours = (sum(e["seconds"] for e in ae) + sum(e["seconds"] for e in dyn)) / 3600
    data = m["data"]
    lines = [
        "# The paper's own design, at a CPU budget",
        "",
        "**Question.** Every other study trains the `default` preset. How does the `paper` "
        "preset, the paper's design as written (K and L from the image through a seven-conv "
        f"branch and two 6400-wide heads: {parameters:,} parameters, a ReLU latent, "
        f"batch {t['train']['batch_size']} at a rate of {t['train']['lr']:g}, +-10 px shifts "
        "and both flips, two stages), do beside the shipped "
        "`lld` when it trains as long as a CPU allows in a session?",
        "",
        f"**Data and roles.** `{t['data']}` (seed 0) trains; its validation split keeps each "
        "stage's best epoch and chooses the mask threshold (`ropedyn calibrate`). The numbers "
        f"below are measured on the sealed test file `{Path(data['path']).name}` "
        f"({data['n_windows']} ten-step windows, evenly spaced among its "
        f"{data['n_windows_in_split']}, "
        f"{m['evaluation']['intervals']['episodes']} episodes); nothing on this page chose a "
        "setting, and the `paper` preset's settings are the paper's.",
        "",
        f"**Budget, machine, seed.** {_epochs(len(ae))} of the autoencoder stage "
        f"({t['budget']['autoencoder']}) and {_epochs(len(dyn))} of the dynamics stage, "
        f"{hours:.1f} hours of epochs in all, against the paper's "
        f"{t['paper_epochs']['autoencoder']} + {t['paper_epochs']['dynamics']}; "
        f"{t['threads']} torch thread, beside one or two other one-thread jobs; "
        f"{_machine(t['machine'])}; seed {t['train']['seed']}. The two stages ran as two "
        "runs: the autoencoder stage was stopped at its budget, and the dynamics stage "
        "trained from its best autoencoder (`--init-autoencoder`), which is the two-stage "
        "schedule itself. Both resume where they stop.",
        "",
        "**Rerun.**",
        "",
        "```bash",
        "ropedyn train --data train20k.h5 --out runs/paper-s0 --model lld --preset paper "
        "--seed 0 --threads 1 --set train.epochs_autoencoder=" + str(len(ae)),
        "ropedyn train --data train20k.h5 --out runs/paper-dyn-s0 --model lld --preset paper "
        f"--seed 0 --threads 1 --set train.epochs_dynamics={len(dyn)} "
        "--init-autoencoder runs/paper-s0",
        "ropedyn calibrate --run runs/paper-dyn-s0 --threads 1",
        "ropedyn evaluate --runs runs/paper-dyn-s0 pretrained:default --names paper lld "
        "--data sealed2k.h5 --split all --steps 10 --max-windows 240 --threads 1 "
        "--out runs/paper/evaluate",
        "ropedyn plan --runs runs/paper-dyn-s0 --names paper --data sealed2k.h5 --split all "
        "--goal-steps --cost bce --threads 1 --out runs/paper/plan",
        "python studies/paper_preset/record.py --autoencoder-run runs/paper-s0 "
        "--dynamics-run runs/paper-dyn-s0 --evaluate runs/paper/evaluate --plan runs/paper/plan "
        '--stop "..."',
        "python studies/paper_preset/report.py",
        "```",
        "",
        "## Training",
        "",
        *training_table(t),
        "",
        "## Prediction",
        "",
        "Image mode (the paper's: each predicted mask encoded again), ten steps from the first "
        "mask and the true actions, each run cut at its calibrated threshold; 95% intervals "
        "resample whole episodes:",
        "",
        *prediction_table(m),
        "",
        "## Planning",
        "",
        *(
            [
                f"{plan['settings']['trials']} one-step trials of the sealed file, in closed "
                "loop in MuJoCo, CEM H = 1, N = "
                f"{plan['settings']['cem']['population']}: the same trials as the shipped "
                "models' ([centreline.md](centreline.md)). `paper` plans with the paper's "
                "cost, `bce`; `lld` with its own, `latent`. The paper's "
                f"{parameters / 1e6:.0f}M-parameter dynamics "
                "make every candidate cost a pass of its L head, so no goal trials were run:",
                "",
                *planning_table(plan, shipped),
            ]
            if planned
            else [
                "Not planned yet: the command above (100 one-step trials of the sealed file, "
                "cost `bce`, the shipped models' trials) had not finished when this page was "
                "written."
            ]
        ),
        "",
        "## Verdict",
        "",
        verdict(m, plan, shipped)
        + " This is the paper's design after a small fraction of its schedule, so it says "
        "what the design gives at a CPU's budget, not what it gives converged; a GPU run of "
        "the full schedule is still to do.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return write_or_check(PAGE, page, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    sys.exit(main())
