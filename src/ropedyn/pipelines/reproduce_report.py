"""The reproduction's report: tables, ablation curves and a verdict per paper claim.

`write(out, scale, evaluation, plan, trained, stages)` reads nothing but its arguments (the
trees of metrics.json, the planned runs and baselines, the training jobs and the stage times)
and writes, into `out`:

    report.md        every table (prediction beside `copy`, planning beside no-op and random),
                     the ablations, one sentence per paper claim, wall times and the machine
    results.json     every number of the report
    prediction.csv   run, mode, step, IoU, Chamfer px (runs and `copy`)
    planning.csv     run, one-step closed-loop IoU, normalised scores, goal success and error
    ablations.png    ten-step IoU and Chamfer against the latent sizes, `copy` as a line
    success.png      goal success rate against actions taken, beside the references
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from ropedyn.atomic import save_figure_atomic, write_json_atomic, write_text_atomic
from ropedyn.evaluation.tables import fixed, markdown_steps
from ropedyn.pipelines.scales import BEYOND, COMPARED, ablation_runs
from ropedyn.plotting import set_margins

CLAIMS = (
    ("local", "Locally linear dynamics predict better than globally linear ones", "lld", "global"),
    ("order", "Two-stage training beats joint training (joint: blurry)", "lld", "lld-joint"),
    ("action_ae", "Without the action autoencoder prediction is poor", "lld", "lld-noact"),
    ("e2c", "Ours predicts better than E2C", "lld", "e2c"),
    ("e2c++", "Ours predicts better than E2C++", "lld", "e2c++"),
)
"""(key, the paper's claim, the run it favours, the run it says is worse)."""


def _mean(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def prediction_summary(metrics: dict) -> dict[str, dict]:
    """name -> per-step IoU and Chamfer, their means over the steps, steps that beat copy."""
    copy = metrics["baselines"]["copy"]
    out = {}
    for name, entry in {**metrics["runs"], **metrics["baselines"]}.items():
        iou, cham = entry["iou"]["mean"], entry["chamfer_px"]["mean"]
        row = {"iou": iou, "chamfer_px": cham, "iou_mean": _mean(iou), "chamfer_mean": _mean(cham)}
        if name not in metrics["baselines"]:
            row["beats_copy_iou"] = [a > b for a, b in zip(iou, copy["iou"]["mean"], strict=True)]
            row["beats_copy_chamfer"] = [
                a is not None and b is not None and a < b
                for a, b in zip(cham, copy["chamfer_px"]["mean"], strict=True)
            ]
            row["reconstruction"] = entry.get("reconstruction")
            row["latent_units"] = entry.get("latent_units")
            row["empty_fraction"] = entry.get("empty_fraction")
        out[name] = row
    return out


def planning_summary(plan: dict) -> dict[str, dict]:
    """name -> one-step closed-loop IoU, its gain over no-op, normalised scores, goals."""
    out = {}
    rows = {**plan["runs"], **plan["baselines"]["baselines"]}
    for name, entry in rows.items():
        closed = entry.get("closed_loop") or {}
        goals = json.loads(json.dumps(entry.get("goals") or {}))  # keys as strings
        out[name] = {
            "iou": (closed.get("iou") or {}).get("mean"),
            "iou_minus_no_op": (closed.get("iou_minus_no_op") or {}).get("mean"),
            "normalised": (closed.get("normalised") or {}).get("mean"),
            "normalised_vs_no_op": (closed.get("normalised_vs_no_op") or {}).get("mean"),
            "goals": {
                k: {
                    "success_rate": g["success_rate"],
                    "centreline_cm": 100 * g["centreline_m"]["mean"],
                    "actions": g["actions_taken"]["mean"],
                }
                for k, g in goals.items()
            },
        }
    return out


def verdicts(pred: dict[str, dict], planned: dict[str, dict], sizes: dict) -> list[dict]:
    """One verdict per paper claim from the image-mode prediction (mean IoU and Chamfer over
    the ten steps) and the one-step closed-loop IoU: 'supported' when all three favour the
    claim, 'not supported' when none does, 'mixed' otherwise."""
    out = []
    for key, claim, better, worse in CLAIMS:
        if better not in pred or worse not in pred:
            continue
        b, w = pred[better], pred[worse]
        votes = {
            "ten-step IoU": (b["iou_mean"], w["iou_mean"], b["iou_mean"] > w["iou_mean"]),
            "ten-step Chamfer px": (
                b["chamfer_mean"],
                w["chamfer_mean"],
                b["chamfer_mean"] < w["chamfer_mean"],
            ),
        }
        pb, pw = (planned.get(n, {}).get("iou") for n in (better, worse))
        if pb is not None and pw is not None:
            votes["closed-loop IoU"] = (pb, pw, pb > pw)
        out.append(_verdict(key, claim, f"`{better}` against `{worse}`", votes))
    for axis, limit, label in (("latent_state", 50, "state"), ("latent_action", 10, "action")):
        runs = sizes[axis]
        small = [n for n in runs if n < limit and runs[n] in pred]
        large = [n for n in runs if n >= limit and runs[n] in pred]
        if not small or not large:
            continue
        worst_large = min(pred[runs[n]]["iou_mean"] for n in large)
        best_small = max(pred[runs[n]]["iou_mean"] for n in small)
        cham_large = max(pred[runs[n]]["chamfer_mean"] for n in large)
        cham_small = min(pred[runs[n]]["chamfer_mean"] for n in small)
        votes = {
            f"ten-step IoU, best below {limit} against worst at {limit}+": (
                best_small,
                worst_large,
                best_small < worst_large,
            ),
            f"ten-step Chamfer px, best below {limit} against worst at {limit}+": (
                cham_small,
                cham_large,
                cham_small > cham_large,
            ),
        }
        claim = f"A latent {label} below {limit} fails"
        out.append(_verdict(f"{axis}_small", claim, f"sizes {small} against {large}", votes))
    return out


LEVEL = {"IoU": 0.005, "Chamfer": 0.05, "closed-loop": 0.02}
"""Differences smaller than these are 'level', not a win: about the spread between two seeds
of one run (docs/studies/default-second-seed.md) and the standard error of 100 closed-loop
trials."""


def _level(what: str) -> float:
    return next(v for k, v in LEVEL.items() if what.startswith(("ten-step " + k, k)))


def _verdict(key: str, claim: str, compared: str, votes: dict) -> dict:
    """'supported' when every measure that is not level agrees, 'not supported' when every
    one that is not level disagrees, 'level' when all are level, else 'mixed'."""
    signs = []
    for what, (a, b, agrees) in votes.items():
        level = a is None or b is None or abs(a - b) < _level(what)
        signs.append(None if level else agrees)
    decided = [s for s in signs if s is not None]
    if not decided:
        verdict = "level (no measure differs beyond noise)"
    elif all(decided):
        verdict = "supported"
    elif not any(decided):
        verdict = "not supported"
    else:
        verdict = "mixed"
    numbers = "; ".join(
        f"{what} {fixed(a)} against {fixed(b)}" for what, (a, b, _) in votes.items()
    )
    return {
        "claim": key,
        "text": claim,
        "verdict": verdict.split(" (")[0],
        "sentence": f"{claim}: **{verdict}** here ({compared}: {numbers}).",
        "votes": {
            what: {"ours": a, "other": b, "agrees": ok, "level": sign is None}
            for (what, (a, b, ok)), sign in zip(votes.items(), signs, strict=True)
        },
    }


def _planning_table(planned: dict, names: list[str]) -> list[str]:
    ks = sorted({k for n in names for k in planned[n]["goals"]}, key=int)
    head = ["policy", "IoU", "- no-op", "norm. vs random", "norm. vs no-op"]
    for k in ks:
        head += [f"k={k} success", f"k={k} cm"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for name in [*names, "ground_truth", "random", "no_op"]:
        p = planned[name]
        gain = p["iou_minus_no_op"]
        cells = [f"`{name}`", fixed(p["iou"]), "-" if gain is None else f"{gain:+.3f}"]
        cells += [fixed(p["normalised"], 2), fixed(p["normalised_vs_no_op"], 2)]
        for k in ks:
            g = p["goals"].get(k)
            cells += (
                ["-", "-"]
                if g is None
                else [fixed(g["success_rate"], 2), fixed(g["centreline_cm"], 2)]
            )
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _ablation_rows(pred: dict, planned: dict, runs: dict[int, str]) -> list[dict]:
    rows = []
    for size, name in sorted(runs.items()):
        if name not in pred:
            continue
        p = pred[name]
        rows.append(
            {
                "size": size,
                "run": name,
                "iou_1": p["iou"][0],
                "iou_10": p["iou"][-1],
                "iou_mean": p["iou_mean"],
                "chamfer_1": p["chamfer_px"][0],
                "chamfer_10": p["chamfer_px"][-1],
                "chamfer_mean": p["chamfer_mean"],
                "reconstruction_iou": (p["reconstruction"] or {}).get("iou"),
                "closed_loop_iou": planned.get(name, {}).get("iou"),
            }
        )
    return rows


def draw_ablations(ablations: dict, pred: dict, planned: dict, path: Path) -> None:
    """IoU and Chamfer (steps 1 and 10) and closed-loop IoU against each latent size."""
    from matplotlib.figure import Figure  # no pyplot: no global figure state in the library

    fig = Figure(figsize=(12, 3.2 * len(ablations)))
    axes = fig.subplots(len(ablations), 3, squeeze=False)
    set_margins(fig, left=0.7, top=0.2, bottom=0.55, wspace=0.3, hspace=0.45)
    copy, no_op = pred["copy"], planned["no_op"]["iou"]
    for row, (axis, rows) in zip(axes, ablations.items(), strict=True):
        sizes = [r["size"] for r in rows]
        for ax, (metric, ref, label) in zip(
            row,
            (
                ("iou", copy["iou"], "IoU"),
                ("chamfer", copy["chamfer_px"], "Chamfer px"),
                ("closed_loop_iou", None, "closed-loop IoU"),
            ),
            strict=True,
        ):
            if metric == "closed_loop_iou":
                ax.plot(sizes, [r[metric] for r in rows], "o-", label="one step, planned")
                if no_op is not None:
                    ax.axhline(no_op, ls="--", c="grey", label="no-op")
            else:
                for step, colour in ((1, "C0"), (10, "C1")):
                    ax.plot(
                        sizes,
                        [r[f"{metric}_{step}"] for r in rows],
                        "o-",
                        c=colour,
                        label=f"step {step}",
                    )
                    ax.axhline(
                        ref[step - 1], ls="--", c=colour, alpha=0.6, label=f"copy, step {step}"
                    )
            ax.set_xscale("log")
            ax.minorticks_off()  # the sizes alone are labelled, not 9 x 10^0 between them
            ax.set_xticks(sizes, [str(s) for s in sizes])
            ax.set_xlabel(axis.replace("_", " ") + " size")
            ax.set_ylabel(label)
            ax.legend(fontsize=7)
    save_figure_atomic(fig, path, dpi=90)


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def write(
    out: Path,
    scale: Any,
    evaluation: dict,
    plan: dict,
    trained: dict,
    stages: dict,
    missing: list[str] | None = None,
) -> dict:
    """Write the report files into `out`; returns results.json's tree. missing: runs not
    finished yet (a partial report says so at its top and leaves them out)."""
    from dataclasses import asdict

    from ropedyn.machine import machine_info, machine_line

    pred = {mode: prediction_summary(m) for mode, m in evaluation.items()}
    planned = planning_summary(plan)
    sizes = ablation_runs(scale)
    image = pred["image"]
    ablations = {axis: _ablation_rows(image, planned, runs) for axis, runs in sizes.items()}
    claims = verdicts(image, planned, sizes)
    compared = [n for n in COMPARED if n in image]
    beyond = [n for n in BEYOND if n in image]
    machine = machine_info()
    tree = {
        "scale": asdict(scale),
        "prediction": pred,
        "planning": planned,
        "ablations": ablations,
        "claims": claims,
        "training": trained,
        "stages": stages,
        "machine": machine,
        "data": evaluation["image"]["data"],
        "missing_runs": list(missing or []),
    }
    write_json_atomic(out / "results.json", tree)
    rows = [
        {"run": name, "mode": mode, "step": i + 1, "iou": iou, "chamfer_px": p["chamfer_px"][i]}
        for mode, runs in pred.items()
        for name, p in runs.items()
        for i, iou in enumerate(p["iou"])
    ]
    write_text_atomic(out / "prediction.csv", _csv(rows))
    plan_rows = [
        {
            "policy": name,
            "iou": p["iou"],
            "iou_minus_no_op": p["iou_minus_no_op"],
            "normalised": p["normalised"],
            "normalised_vs_no_op": p["normalised_vs_no_op"],
            **{f"k{k}_{key}": g[key] for k, g in p["goals"].items() for key in g},
        }
        for name, p in planned.items()
    ]
    keys = list(dict.fromkeys(k for r in plan_rows for k in r))
    write_text_atomic(out / "planning.csv", _csv([{k: r.get(k) for k in keys} for r in plan_rows]))
    ablation_csv = [{"axis": axis, **r} for axis, rows_ in ablations.items() for r in rows_]
    if ablation_csv:
        write_text_atomic(out / "ablations.csv", _csv(ablation_csv))
        draw_ablations(ablations, image, planned, out / "ablations.png")
    curves = {n: r["goals"] for n, r in {**plan["runs"], **plan["baselines"]["baselines"]}.items()}
    curves = json.loads(json.dumps({n: g for n, g in curves.items() if g}))  # k as strings
    if curves:
        from ropedyn.planning.figures import success_figure

        success_figure(curves, out / "success.png")
    extra = _beyond_markdown(pred, planned, beyond) if beyond else []
    line = machine_line(machine)
    text = _markdown(scale, tree, pred, planned, ablations, claims, compared, line, extra)
    write_text_atomic(out / "report.md", text)
    return tree


def _prediction_tables(pred: dict, titles: dict[str, str], names) -> list[str]:
    """Per mode (titles: mode -> its title) an IoU and a Chamfer table over the ten steps,
    beside `copy`: one row per name of names(mode), in that order."""
    lines: list[str] = []
    for mode, title in titles.items():
        for key, label, better in (("iou", "IoU", "higher"), ("chamfer_px", "Chamfer px", "lower")):
            lines += [f"{label} ({better} is better), {title}:", ""]
            rows = {name: pred[mode][name][key] for name in names(mode)}
            steps = range(1, len(rows["copy"]) + 1)
            lines += markdown_steps(rows, steps, reference="copy", better=better)
            lines.append("")
    return lines


def _beyond_markdown(pred: dict, planned: dict, beyond: list[str]) -> list[str]:
    """The models beyond the paper beside the reproduction's `lld` and `copy`, on the same
    held-out windows and planning trials."""
    mine = [n for n in ("lld",) if n in pred["image"]]
    lines = [
        "## Beyond the paper",
        "",
        f"{', '.join(f'`{n}`' for n in beyond)}: "
        "trained on the same data with its own family's settings (docs/centreline.md), "
        "evaluated on the same windows and planned on the same trials; no claim above "
        "depends on it. Bold: better than `copy`.",
        "",
    ]
    titles = {"image": "image-feedback mode", "latent": "latent mode"}
    lines += _prediction_tables(pred, titles, lambda mode: [*beyond, *mine, "copy"])
    lines += ["Planning in closed loop, as above:", ""]
    lines += _planning_table(planned, [*beyond, *mine])
    lines.append("")
    return lines


def _markdown(scale, tree, pred, planned, ablations, claims, compared, machine, extra) -> str:
    data = tree["data"]
    recon = pred["image"]
    lines = [f"# ropedyn reproduction, scale `{scale.name}`", ""]
    if tree["missing_runs"]:
        lines += [
            f"**Partial report**: {len(tree['missing_runs'])} runs had not finished training "
            f"and are left out ({', '.join(tree['missing_runs'])}); wall times cover the "
            "stages finished so far.",
            "",
        ]
    lines += [
        f"Data: {scale.transitions} training transitions simulated with seed {scale.seed}; held "
        f"out: {scale.test_transitions} transitions with seed {scale.held_out_seed} "
        f"({data['n_windows']} ten-step windows evaluated). Preset `{scale.preset}`"
        + (f", epochs at most {scale.epochs}" if scale.epochs else ", its own schedule")
        + f"; E2C and E2C++ {scale.e2c_epochs} joint epochs. Machine: {machine}.",
        "",
        "## Prediction, ten steps, beside `copy` (x(t+k) = x(t)); bold: better than `copy`",
        "",
    ]
    titles = {"image": "image-feedback mode (the paper's)", "latent": "latent mode"}
    baselines = ("copy", "copy_calibrated")
    lines += _prediction_tables(
        pred, titles, lambda mode: [*compared, *(n for n in baselines if n in pred[mode])]
    )
    lines += [
        "Each run's autoencoder on the true held-out frames (the ceiling of its predictions):",
        "",
        "| run | reconstruction IoU | Chamfer px | live latent units | empty at step 1 |",
        "|---|---|---|---|---|",
    ]
    for name in compared:
        r = recon[name]["reconstruction"] or {}
        units = recon[name]["latent_units"] or {}
        empty = (recon[name]["empty_fraction"] or [None])[0]
        lines.append(
            f"| `{name}` | {fixed(r.get('iou'))} | {fixed(r.get('chamfer_px'))} | "
            f"{units.get('live', '-')} of {units.get('total', '-')} | {fixed(empty, 2)} |"
        )
    lines += [
        "",
        "![metrics per step](evaluate/image/metrics.png)",
        "",
        "![predictions beside the truth](evaluate/image/comparison.png)",
        "",
        "## Planning in closed loop (MuJoCo), beside doing nothing",
        "",
        f"{scale.plan_trials} one-step goals (Table I): closed-loop IoU of the executed plan "
        "against x(t+1), its gain over no-op, and scores normalised so that 0 is random (or "
        f"no-op) and 1 the true action. Goals k actions away ({scale.goal_trials} per k, "
        f"the compared runs only): success rate within {scale.max_actions} actions and final "
        "centreline error.",
        "",
    ]
    lines += _planning_table(planned, compared)
    lines += ["", "![success rate against actions taken](success.png)", ""]
    lines += ["## Ablations", ""]
    for axis, rows in ablations.items():
        if not rows:
            continue
        copy = pred["image"]["copy"]
        lines += [
            f"{axis.replace('_', ' ').capitalize()} size (copy: IoU {fixed(copy['iou'][0])} at "
            f"step 1, {fixed(copy['iou'][-1])} at 10; Chamfer {fixed(copy['chamfer_px'][0])} / "
            f"{fixed(copy['chamfer_px'][-1])}; no-op closed-loop IoU "
            f"{fixed(planned['no_op']['iou'])}):",
            "",
            "| size | run | IoU@1 | IoU@10 | Chamfer@1 | Chamfer@10 | recon. IoU "
            "| closed-loop IoU |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            keys = ("iou_1", "iou_10", "chamfer_1", "chamfer_10", "reconstruction_iou")
            cells = [fixed(r[k]) for k in (*keys, "closed_loop_iou")]
            lines.append(f"| {r['size']} | `{r['run']}` | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "![ablations](ablations.png)",
        "",
        "## The paper's claims on this data",
        "",
        "Each claim is judged on the image-mode prediction (mean over the ten steps of IoU and "
        "of Chamfer distance) and the one-step closed-loop IoU; differences under "
        f"{LEVEL['IoU']} IoU, {LEVEL['Chamfer']} px and {LEVEL['closed-loop']} closed-loop IoU "
        "count as level.",
        "",
    ]
    lines += [f"- {c['sentence']}" for c in claims]
    lines += ["", *extra]
    lines += [
        "## Run",
        "",
        "| stage | wall time |",
        "|---|---|",
    ]
    for stage, entry in tree["stages"].items():
        lines.append(f"| {stage} | {entry['seconds'] / 60:.1f} min |")
    lines += ["", "| run | epochs per stage | training time (sum of epochs) |", "|---|---|---|"]
    for name, job in tree["training"].items():
        stages = ", ".join(f"{s} {n}" for s, n in job["stages"].items())
        lines.append(f"| `{name}` | {stages} | {job['train_seconds'] / 60:.1f} min |")
    lines += [
        "",
        "Every number here is in results.json, prediction.csv, planning.csv and ablations.csv; "
        "per-run details in evaluate/*/metrics.json and plan/*.json.",
        "",
    ]
    return "\n".join(lines)
