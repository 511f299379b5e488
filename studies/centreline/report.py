"""Write the centreline study's page from the results.

    python studies/centreline/report.py            # writes docs/studies/centreline.md
    python studies/centreline/report.py --check    # exit 1 if it differs from the results

Every number on the page comes from the JSON files this reads; nothing is typed. (The
README's results block, written by studies/readme.py, takes its planning table from here.)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "studies"))
from generated import write_or_check  # noqa: E402  (the studies' page writer)

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
PAGE = ROOT / "docs" / "studies" / "centreline.md"
SEALED = ROOT / "results" / "centreline"


def _load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.exists() else None


def _f(value, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _ci(entry: dict, step: int, digits: int = 3, scale: float = 1.0) -> str:
    ci = (entry.get("ci") or [None] * (step + 1))[step]
    if ci is None:
        return ""
    return f" [{ci[0] * scale:.{digits}f}, {ci[1] * scale:.{digits}f}]"


def perception_table() -> list[str]:
    r = _load(RESULTS / "perception.json")
    if r is None:
        return ["(not run yet)"]
    rows = [
        f"Frames: {r['classical']['frames']} of {_file(r['decided_on'])}. Machine: "
        f"{_machine(r['machine'])}.",
        "",
        "| perception | mean vertex error, mm | frame median | frame 90th pct | drawn again: IoU "
        "with its own mask | ms per frame |",
        "|---|---|---|---|---|---|",
    ]
    for name in ("classical", "learned"):
        if name in r:
            e = r[name]
            rows.append(
                f"| {name} | {e['vertex_error_mm']:.2f} | {e['frame_median_mm']:.2f} | "
                f"{e['frame_p90_mm']:.2f} | {e['redraw_iou']:.3f} | {e['ms_per_frame']:.2f} |"
            )
    return rows


def _network_results() -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(RESULTS.glob("dynamics_network-*.json"))]


def _iou_vs_copy(one_step: dict) -> str:
    """A result's step-1 IoU with copy's on the same windows in brackets."""
    return f"{one_step['iou']:.3f} ({one_step['copy_iou']:.3f})"


def network_table() -> list[str]:
    """The candidates at the family's 12 epochs (other budgets: `budget_table`)."""
    runs = [r for r in _network_results() if r["epochs"] == 12]
    if not runs:
        return ["(not run yet)"]
    rows = [
        "| network | trained on | parameters | epochs | train s (threads) | "
        "vertex error mm, step 1 | step 5 | step 10 | IoU at step 1 (copy) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    copy = None
    for r in runs:
        err = r["rollout"]["vertex_error_mm"]
        copy = r["rollout"]["copy_vertex_error_mm"]
        what = "masks only (perceived)" if r.get("masks_only") else "centrelines"
        extra = "".join(f", {k.split('.')[-1]}={v}" for k, v in (r.get("overrides") or {}).items())
        rows.append(
            f"| `{r['network']}`{extra} (seed {r['seed']}) | {what} | {r['parameters']:,} | "
            f"{r['epochs']} | {r['train_seconds']:.0f} ({r['threads']}) | {err[0]:.2f} | "
            f"{err[4]:.2f} | {err[9]:.2f} | {_iou_vs_copy(r['one_step'])} |"
        )
    rows.append(
        f"| copy (the first centreline) | | | | | {copy[0]:.2f} | {copy[4]:.2f} | {copy[9]:.2f} | |"
    )
    first = runs[0]
    rows += [
        "",
        f"Decided on {_file(first['decided_on'])} ({first['rollout']['windows']} ten-step windows; "
        f"step-1 IoU on {first['one_step']['windows']} windows). Machine: "
        f"{_machine(first['machine'])}.",
    ]
    return rows


def budget_table() -> list[str]:
    """The chosen network (seed 0, no overrides) at each epoch count that was trained."""
    runs = sorted(
        (
            r
            for r in _network_results()
            if r["network"] == "transformer"
            and r["seed"] == 0
            and not r.get("overrides")
            and not r.get("masks_only")
        ),
        key=lambda r: r["epochs"],
    )
    if len(runs) < 2:
        return ["(not run yet)"]
    rows = [
        "| epochs | train s (threads) | s per epoch | validation error mm, last epoch | "
        "rollout mm, step 1 | step 5 | step 10 | IoU at step 1 (copy) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        err, seconds = r["rollout"]["vertex_error_mm"], [h["seconds"] for h in r["history"]]
        rows.append(
            f"| {r['epochs']} | {r['train_seconds']:.0f} ({r['threads']}) | "
            f"{min(seconds):.0f}-{max(seconds):.0f} | {r['history'][-1]['val_pred_mm']:.2f} | "
            f"{err[0]:.2f} | {err[4]:.2f} | {err[9]:.2f} | {_iou_vs_copy(r['one_step'])} |"
        )
    rows += [
        "",
        f"Decided on {_file(runs[0]['decided_on'])}. Machines: "
        + "; ".join(f"{r['epochs']} epochs: {_machine(r['machine'])}" for r in runs)
        + ".",
    ]
    return rows


AGAIN = RESULTS / "batch"
"""The 12-epoch default run trained again beside the larger batch, for its time alone."""


def batch_table() -> list[str]:
    """The chosen network (seed 0, 12 epochs) at each batch size trained, with the default's
    run trained again beside them (the host's speed changes from one day to the next)."""
    chosen = [
        r
        for r in _network_results()
        if r["network"] == "transformer"
        and r["seed"] == 0
        and r["epochs"] == 12
        and not r.get("masks_only")
        and set(r.get("overrides") or {}) <= {"train.batch_size"}
    ]
    again = [json.loads(p.read_text()) for p in sorted(AGAIN.glob("*.json"))]
    if not any(r.get("overrides") for r in chosen):
        return ["(not run yet)"]
    rows = [
        "| batch | run | train s (threads) | s per epoch | validation error mm, last epoch | "
        "rollout mm, step 1 | step 5 | step 10 | IoU at step 1 (copy) | machine |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    runs = [(r, "the default's") for r in chosen if not r.get("overrides")]
    runs += [(r, "the default's, again beside the larger batch") for r in again]
    runs += [(r, "candidate") for r in chosen if r.get("overrides")]
    for r, what in runs:
        batch = (r.get("overrides") or {}).get("train.batch_size", 64)
        err, seconds = r["rollout"]["vertex_error_mm"], [h["seconds"] for h in r["history"]]
        rows.append(
            f"| {batch} | {what} | {r['train_seconds']:.0f} ({r['threads']}) | "
            f"{min(seconds):.0f}-{max(seconds):.0f} | {r['history'][-1]['val_pred_mm']:.2f} | "
            f"{err[0]:.2f} | {err[4]:.2f} | {err[9]:.2f} | {_iou_vs_copy(r['one_step'])} | "
            f"{_machine(r['machine'])}, {r['machine']['date'][:16]} |"
        )
    rows += ["", f"Decided on {_file(chosen[0]['decided_on'])}."]
    return rows


def drawing_table() -> list[str]:
    r = _load(RESULTS / "drawing.json")
    if r is None:
        return ["(not run yet)"]
    rows = [
        f"Run `{Path(r['run']).name}`, {r['windows']} ten-step windows of "
        f"{_file(r['decided_on'])}; IoU cut at 0.5. Machine: {_machine(r['machine'])}.",
        "",
        "| drawing | mode | IoU step 1 | step 3 | step 5 | step 10 | Chamfer px step 1 | step 10 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    entries = [(d, m, v) for d, modes in r["drawings"].items() for m, v in modes.items()]
    entries += [("copy", m, v) for m, v in r["copy"].items()]
    for drawing, mode, v in entries:
        i, c = v["iou"], v["chamfer_px"]
        rows.append(
            f"| {drawing} | {mode} | {i[0]:.3f} | {i[2]:.3f} | {i[4]:.3f} | {i[9]:.3f} | "
            f"{c[0]:.2f} | {c[9]:.2f} |"
        )
    return rows


def _machine(m: dict) -> str:
    load = m.get("load_average_at_start") or [None]
    # a benchmark's machine is its parent process's: the command's threads are in its entry
    threads = f"torch {m['torch_threads']} thread(s), " if "torch_threads" in m else ""
    return (
        f"{m.get('cpu', '?')}, {m.get('cores_available', '?')} cores, {threads}"
        f"load {_f(load[0], 1)} at the start"
    )


def _file(decided_on: str) -> str:
    """'/path/to/train20k.h5, val split' -> 'train20k.h5, val split'."""
    path, _, rest = decided_on.partition(",")
    return f"{Path(path).name},{rest}" if rest else Path(path).name


def sealed_tables() -> list[str]:
    """Prediction on the sealed file, both modes, every run beside copy, with intervals."""
    out: list[str] = []
    seen = _load(SEALED / "perception-sealed.json")
    if seen is not None:
        c = seen["classical"]
        out += [
            f"Perception (classical) on {c['frames']} frames of `sealed2k.h5`: mean vertex "
            f"error {c['vertex_error_mm']:.2f} mm (frame median {c['frame_median_mm']:.2f}, 90th "
            f"percentile {c['frame_p90_mm']:.2f}); drawn again, IoU {c['redraw_iou']:.3f} "
            "with the mask it was read from.",
            "",
        ]
    for mode in ("image", "latent"):
        m = _load(SEALED / f"evaluate-sealed-{mode}" / "metrics.json")
        if m is None:
            continue
        entries = {**m["runs"], **m["baselines"]}
        out += [
            f"{mode.capitalize()} mode, {m['data']['n_windows']} ten-step windows of "
            f"`{Path(m['data']['path']).name}` "
            f"({m['evaluation']['intervals']['episodes']} episodes); 95% intervals resample "
            "whole episodes:",
            "",
            "| model | IoU step 1 | step 5 | step 10 | Chamfer px step 1 | step 10 | centreline "
            "cm step 1 | step 10 |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name, e in entries.items():
            i, c, cl = e["iou"], e["chamfer_px"], e["centreline_m_all"]
            out.append(
                f"| `{name}` | {i['mean'][0]:.3f}{_ci(i, 0)} | {i['mean'][4]:.3f} | "
                f"{i['mean'][9]:.3f}{_ci(i, 9)} | {c['mean'][0]:.2f} | {c['mean'][9]:.2f} | "
                f"{100 * cl['mean'][0]:.2f} | {100 * cl['mean'][9]:.2f} |"
            )
        out.append("")
    plan = _load(SEALED / "plan-sealed" / "plan.json")
    if plan is not None:
        out += plan_table(plan, _load(SEALED / "plan-sealed" / "intervals.json"))
    return out or ["(not run yet)"]


def _with_ci(value: float, stat: dict | None, digits: int) -> str:
    ci = None if stat is None else stat.get("ci")
    return _f(value, digits) + ("" if ci is None else f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]")


def _plan_ci(name: str, stat: dict | None, intervals: dict | None, key: str) -> dict | None:
    """A planning mean's interval: inline in plan.json (`ropedyn plan` writes them), else from
    an intervals.json that `studies/centreline/plan_intervals.py` wrote for an older file."""
    if stat is not None and stat.get("ci") is not None:
        return stat
    found = (((intervals or {}).get("runs") or {}).get(name) or {}).get(key)
    return found


def plan_table(
    plan: dict,
    intervals: dict | None,
    oracle: dict | None = None,
    others: dict[str, dict] | None = None,
) -> list[str]:
    """The closed-loop planning table of a plan.json; oracle: a plan.json with
    baselines.oracle on the same one-step trials (`ropedyn plan --oracle`), its row added;
    others: {name: plan.json} of runs planned apart on the same trials (each with the cost its
    settings name, shown beside it), their rows added after the plan's own runs."""
    s = plan["settings"]
    entries = dict(plan["runs"])
    labels: dict[str, str] = {}
    for name, other in (others or {}).items():
        o = other["settings"]
        same_goals = not o["goal_trials"] or o["goal_frames"] == s["goal_frames"]
        same_file = Path(o["data"]).name == Path(s["data"]).name
        if o["frames"] != s["frames"] or not same_file or not same_goals:
            raise SystemExit(f"{name}'s plan.json has other trials than the models'")
        entries[name] = other["runs"][name]
        labels[name] = f"`{name}` (`{o['cost']}`)"
    note = ""
    if oracle is not None:
        o = oracle["settings"]
        if o["frames"] != s["frames"] or o["data"] != s["data"]:
            raise SystemExit("the oracle's plan.json has other one-step trials than the models'")
        entries["oracle"] = oracle["baselines"]["oracle"]
        pop = entries["oracle"]
        note = (
            f" `oracle` is the same planner with the simulator as its model, on the same "
            f"one-step goals and its own {max(o['goal_trials'].values())} goals per k (N = "
            f"{pop['population']}, at most {pop['max_iterations']} iterations: "
            f"{pop['simulated_per_plan']['mean']:.0f} simulated drags per plan, "
            "[docs/planning.md](docs/planning.md))."
        )
    entries.update(plan["baselines"])
    ks = list(next(iter(plan["runs"].values()))["goals"])
    head = "| policy | one-step IoU | centreline cm | " + " | ".join(
        f"k = {k}: success | cm | actions" for k in ks
    )
    rows = [
        f"Closed loop in MuJoCo on `{Path(s['data']).name}`: {s['trials']} one-step goals, "
        f"{max(s['goal_trials'].values())} goals per k (k true actions away, up to "
        f"{s['max_actions']} actions, success: the centreline within {100 * s['success_m']:.0f}"
        f" cm of the goal's), CEM cost `{s['cost']}`, H = {s['horizon']}, N = "
        f"{s['cem']['population']}; 95% intervals resample whole episodes." + note,
        "",
        head + " |",
        "|---|---|---|" + "---|---|---|" * len(ks),
    ]
    for name, r in entries.items():
        label = labels.get(name, f"`{name}`")
        rows.append(f"| {label} | " + " | ".join(_plan_cells(name, r, ks, intervals)) + " |")
    return rows


def _plan_cells(name: str, r: dict, ks, intervals: dict | None = None) -> list[str]:
    """One policy's closed-loop cells of a plan.json entry: one-step IoU (with its interval)
    and centreline cm, then per goal distance k its success rate (with its interval), final
    centreline cm and actions taken; '-' where the entry has none."""
    c = r.get("closed_loop")
    cells = ["-", "-"]
    if c is not None:
        cells = [
            _with_ci(c["iou"]["mean"], _plan_ci(name, c["iou"], intervals, "one_step_iou"), 3),
            _f(100 * c["centreline_m"]["mean"], 2),
        ]
    for k in ks:
        g = (r.get("goals") or {}).get(k)
        if g is None:
            cells += ["-", "-", "-"]
            continue
        inline = {"ci": g.get("success_rate_ci")}
        ci = _plan_ci(name, inline, intervals, f"goal_{k}_success")
        cells += [
            _with_ci(g["success_rate"], ci, 2),
            _f(100 * g["centreline_m"]["mean"], 2),
            _f(g["actions_taken"]["mean"], 1),
        ]
    return cells


def _probe(bench: dict) -> str:
    """The host's speed when a benchmark ran (benchmarks/machine.py's speed probe)."""
    p = bench.get("speed_probe")
    if p is None:
        return "the host's speed not recorded"
    return (
        f"host speed probe: 200 products of 512 x 512 matrices in {p['matmul_512_x200_s']:.2f} s "
        f"on one thread"
    )


def cost_lines() -> list[str]:
    """Training and planning cost of the shipped model, from the study and the benchmark."""
    out = []
    bench_train = _load(ROOT / "benchmarks" / "results" / "train_centreline.json")
    if bench_train is not None:
        for r in bench_train["runs"]:
            threads = f", {r['threads']} torch thread(s)" if "threads" in r else ""
            out.append(
                f"- Training with `ropedyn train --data train20k.h5 --out RUN --model "
                f"centreline` {r['flags']}{threads} (`python benchmarks/train_command.py`, "
                f"`benchmarks/results/train_centreline.json`): {r['wall_s']:.0f} s in all, "
                f"{r['epochs']} epochs of {min(r['epoch_seconds']):.0f}-"
                f"{max(r['epoch_seconds']):.0f} s, the mask threshold's calibration included; "
                f"{_machine(bench_train['machine'])}, {_probe(bench_train)}. "
                "Target: at most 10 minutes: " + ("met." if r["wall_s"] <= 600 else "missed.")
            )
        earlier = _load(ROOT / "benchmarks" / "results" / "train_centreline_earlier.json")
        if earlier is not None:
            r = earlier["runs"][0]
            out.append(
                f"- The same benchmark on an earlier, slower hour of the host "
                f"(`benchmarks/results/train_centreline_earlier.json`, {r['flags']}): "
                f"{r['wall_s']:.0f} s, {_probe(earlier)}; so whether the 10 minutes are met "
                "depends on the hour, and the host's speed is recorded beside each figure."
            )
    study = _load(RESULTS / "dynamics_network-transformer-s0.json")
    if study is not None and bench_train is None:
        out.append(
            f"- Training (the shipped run, the study's `transformer` candidate): "
            f"{study['train_seconds']:.0f} s for {study['epochs']} epochs at one thread, beside "
            "one to three other jobs on the two cores; the target, 10 minutes with the command's "
            "default flags on an idle machine, was not benchmarked."
        )
    bench = _load(ROOT / "benchmarks" / "results" / "plan_centreline.json")
    if bench is not None:
        latent = bench["modes"]["batched, cost latent"]
        mpc = bench["mpc_episode"]
        out.append(
            f"- Planning (`python benchmarks/plan.py --run pretrained:centreline`, "
            f"`benchmarks/results/plan_centreline.json`): one converged CEM step with the "
            f"default cost {latent['median_s']:.2f} s median ({latent['iterations_median']} "
            f"iterations, {latent['seconds_per_iteration']:.3f} s each); a 10-action MPC "
            f"episode {mpc['total_s']:.1f} s. The target, 0.02 s a step, is missed: each "
            "iteration runs 100 candidates through the four symmetric copies of a four-layer "
            "transformer over 21 vertices."
        )
    floor = _load(ROOT / "benchmarks" / "results" / "cem.json")
    if floor is not None:
        out.append(
            f"- The optimiser alone (`python benchmarks/cem.py`, `benchmarks/results/cem.json`): "
            f"CEM at N = {floor['cem']['population']} with a cost that costs nothing converges "
            f"in {floor['iterations_median']:.0f} iterations and {1000 * floor['median_s']:.0f} ms "
            f"median ({1000 * floor['seconds_per_iteration']:.1f} ms an iteration); "
            f"{_machine(floor['machine'])}. "
            + (
                "So no model reaches 0.02 s a step with this optimiser at these settings: the "
                "sampling, fitting and KL stop of its small tensors take longer by themselves."
                if floor["median_s"] > 0.02
                else "That leaves the model "
                f"{1000 * (0.02 - floor['median_s']) / floor['iterations_median']:.1f} ms an "
                "iteration within 0.02 s a step."
            )
        )
    return out or ["(not run yet)"]


HORIZON = RESULTS / "horizon"


def _goal_count(settings: dict) -> str:
    goals = settings["goal_trials"]  # one count, or one per k
    return ", ".join(sorted({str(v) for v in goals.values()})) if isinstance(goals, dict) else goals


def horizon_table() -> list[str]:
    """One row per planning horizon H: one-step closed-loop IoU and centreline error, goals
    3 and 5 away (success, final error, actions), and the planner's seconds per step."""
    plans = sorted(HORIZON.glob("H*/plan.json"), key=lambda p: int(p.parent.name[1:]))
    if not plans:
        return ["(not run yet)"]
    out = [
        "| H | one-step IoU | centreline cm | k = 3: success | cm | actions | "
        "k = 5: success | cm | actions | s per plan |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    first = None
    for path in plans:
        plan = json.loads(path.read_text())
        first = first or plan
        r = plan["runs"]["centreline"]
        cells = [str(plan["settings"]["horizon"]), *_plan_cells("centreline", r, ("3", "5"))]
        cells.append(_f(r["plan_seconds"]["mean"], 2))
        out.append("| " + " | ".join(cells) + " |")
    settings = first["settings"]
    goals = _goal_count(settings)
    no_op = first["baselines"]["no_op"]["closed_loop"]
    out += [
        "",
        f"On the same trials no-op scores one-step IoU {_stat(no_op['iou'])}. "
        f"{settings['trials']} one-step trials and {goals} goals per k "
        f"(success: the centreline within {100 * settings['success_m']:.0f} cm of the goal's, "
        f"within {settings['max_actions']} actions); 95% intervals resample whole episodes; "
        f"seconds per plan at {settings['torch_threads']} torch thread(s) on the 2-core "
        "machine of the other studies, beside one other job.",
    ]
    return out


COPIES = RESULTS / "copies"


def copies_table() -> list[str]:
    """One row per count of symmetric copies averaged at inference: prediction on the
    validation split, closed-loop planning on the development file, seconds per plan."""
    runs = sorted(COPIES.glob("C*/plan.json"), key=lambda p: -int(p.parent.name[1:]))
    if not runs:
        return ["(not run yet)"]
    out = [
        "| copies | rollout mm, step 1 | step 10 | IoU at step 1 (copy) | one-step IoU | "
        "centreline cm | k = 3: success | cm | actions | k = 5: success | cm | actions | "
        "s per plan |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    plan = scores = None
    for path in runs:
        plan = json.loads(path.read_text())
        scores = json.loads((path.parent / "scores.json").read_text())
        r, err = plan["runs"]["centreline"], scores["rollout"]["vertex_error_mm"]
        cells = [str(scores["copies"]), _f(err[0], 2), _f(err[9], 2)]
        cells += [_iou_vs_copy(scores["one_step"]), *_plan_cells("centreline", r, ("3", "5"))]
        cells.append(_f(r["plan_seconds"]["mean"], 2))
        out.append("| " + " | ".join(cells) + " |")
    copy, no_op = scores["rollout"]["copy_vertex_error_mm"], plan["baselines"]["no_op"]
    cells = ["copy / `no_op` (doing nothing)", _f(copy[0], 2), _f(copy[9], 2), ""]
    cells += [*_plan_cells("no_op", no_op, ("3", "5")), ""]
    out.append("| " + " | ".join(cells) + " |")
    settings = plan["settings"]
    out += [
        "",
        f"Prediction scored on {_file(scores['decided_on'].split(';')[0])} "
        f"({scores['rollout']['windows']} ten-step windows, step-1 IoU on "
        f"{scores['one_step']['windows']}); planning on `{Path(settings['data']).name}`, "
        f"{settings['trials']} one-step trials and {_goal_count(settings)} goals per k, "
        f"H = {settings['horizon']}, "
        f"N = {settings['cem']['population']}, {settings['torch_threads']} torch thread. "
        f"Machine: {_machine(scores['machine'])}, the {len(runs)} counts one after another.",
    ]
    return out


CHECK_SEED = 4711
"""The second held-out file's seed, one that no issue or study names: read only for the
targets' check, after every choice (`check2k.h5`)."""
RIVALS = ("lld", "lld-warp-s0", "copy")
"""What the model must beat at every step, in both modes."""
HIGHER_IS_BETTER = {"iou": True, "chamfer_px": False, "centreline_m_all": False}
"""The metrics compared step by step, and which way each is better."""


def _files() -> dict[str, str]:
    """Folder suffix -> the column's heading, for the files evaluated so far."""
    return {
        suffix: heading
        for suffix, heading in (
            ("sealed", "`sealed2k.h5` (seed 2026)"),
            ("check", f"`check2k.h5` (seed {CHECK_SEED})"),
        )
        if (SEALED / f"evaluate-{suffix}-image" / "metrics.json").is_file()
    }


def _met(ok: bool, by: str = "") -> str:
    return "met" if ok else "**missed**" + (f" by {by}" if by else "")


def _every_step(metrics: dict[str, dict]) -> str:
    """Whether `centreline` is strictly better than each rival at every step, metric and mode
    (metrics: mode -> its metrics.json)."""
    lost, compared, absent = [], 0, set()
    for mode, m in metrics.items():
        entries = {**m["runs"], **m["baselines"]}
        ours = entries["centreline"]
        for rival in RIVALS:
            if rival not in entries:
                absent.add(rival)
                continue
            for key, higher in HIGHER_IS_BETTER.items():
                for step, (a, b) in enumerate(
                    zip(ours[key]["mean"], entries[rival][key]["mean"], strict=True)
                ):
                    compared += 1
                    if not (a > b if higher else a < b):
                        lost.append(f"{rival} {key} step {step + 1} ({mode})")
    said = f"{compared - len(lost)} of {compared} (rival, metric, step, mode) better"
    if lost:
        said += ": not " + ", ".join(lost)
    if absent:
        said += f"; {', '.join(sorted(absent))} not evaluated"
    return f"{_met(not lost and not absent)}: {said}"


def _target_cells(suffix: str) -> dict[str, str]:
    cells: dict[str, str] = {}
    seen = _load(SEALED / f"perception-{suffix}.json")
    if seen is not None:
        mm = seen["classical"]["vertex_error_mm"]
        cells["perception"] = f"{mm:.2f} mm: {_met(mm <= 10, f'{mm - 10:.2f} mm')}"
        cells["perception, stretch"] = f"{mm:.2f} mm: {_met(mm <= 6, f'{mm - 6:.2f} mm')}"
    metrics = {
        mode: m
        for mode in ("image", "latent")
        if (m := _load(SEALED / f"evaluate-{suffix}-{mode}" / "metrics.json")) is not None
    }
    one = metrics["image"]["runs"]["centreline"]["iou"]["mean"][0]
    cells["step-1 IoU"] = f"{one:.3f}: {_met(one >= 0.60, f'{0.60 - one:.3f}')}"
    cells["step-1 IoU, stretch"] = f"{one:.3f}: {_met(one >= 0.689, f'{0.689 - one:.3f}')}"
    cells["every step"] = _every_step(metrics) if len(metrics) == 2 else "-"
    halves = []
    for mode, m in metrics.items():
        ours = m["runs"]["centreline"]["centreline_m_all"]["mean"][9]
        lld = m["runs"]["lld"]["centreline_m_all"]["mean"][9]
        halves.append((mode, ours / lld, 100 * ours, 100 * lld))
    cells["half of lld's"] = "; ".join(
        f"{mode} {a:.2f} against {b:.2f} cm, {ratio:.2f} of it: "
        + _met(ratio <= 0.5, f"{ratio - 0.5:.2f} of lld's")
        for mode, ratio, a, b in halves
    )
    plan = _load(SEALED / f"plan-{suffix}" / "plan.json")
    if plan is not None:
        r = plan["runs"]["centreline"]
        iou = r["closed_loop"]["iou"]["mean"]
        cells["one-step IoU"] = f"{iou:.3f}: {_met(iou >= 0.65, f'{0.65 - iou:.3f}')}"
        g = r["goals"]["5"]
        rate, trials = g["success_rate"], g["trials"]
        enough = trials >= 50
        cells["five-step goals"] = f"{rate:.2f} of {trials}: " + _met(
            rate >= 0.80 and enough, f"{0.80 - rate:.2f}" if enough else "too few trials"
        )
        oracle = _load(ROOT / "results" / "oracle" / f"plan-{suffix}" / "plan.json")
        if oracle is not None:
            o = oracle["baselines"]["oracle"]["goals"]["5"]
            gap = o["success_rate"] - rate
            apart = f"{100 * gap:.0f} points below it" if gap >= 0 else f"{-100 * gap:.0f} above it"
            cells["within the oracle"] = (
                f"oracle {o['success_rate']:.2f} of {o['trials']}, the model {apart}: "
                + _met(gap <= 0.10, f"{100 * gap - 10:.0f} points")
            )
    return cells


TARGET_ROWS = (
    ("perception", "perception: mean vertex error at most 10 mm"),
    ("perception, stretch", "stretch: 6 mm"),
    ("step-1 IoU", "prediction: step-1 IoU at least 0.60 (image mode)"),
    ("step-1 IoU, stretch", "stretch: 0.689 (x(t) moved by the true motion)"),
    (
        "every step",
        "better than `lld`, `lld-warp` and `copy` at every step 1-10 in IoU, Chamfer "
        "and centreline error, in both modes",
    ),
    ("half of lld's", "ten-step centreline error at most half of `lld`'s"),
    ("one-step IoU", "planning: one-step closed-loop IoU at least 0.65"),
    ("five-step goals", "five-step goals reached in at least 80% of at least 50 trials"),
    ("within the oracle", "within 10 points of the oracle's five-step success"),
)


def targets_table() -> list[str]:
    """The model's targets, measured on the sealed file and on the second held-out file."""
    files = _files()
    if not files:
        return ["(not run yet)"]
    cells = {suffix: _target_cells(suffix) for suffix in files}
    out = [
        "| target | " + " | ".join(files.values()) + " |",
        "|---|" + "---|" * len(files),
    ]
    for key, text in TARGET_ROWS:
        out.append(f"| {text} | " + " | ".join(cells[s].get(key, "-") for s in files) + " |")
    return out


def _stat(stat: dict, digits: int = 3) -> str:
    return _with_ci(stat["mean"], stat, digits)


def page() -> str:
    text = (HERE / "page.md").read_text()
    blocks = {
        "PERCEPTION": perception_table(),
        "NETWORK": network_table(),
        "BUDGET": budget_table(),
        "BATCH": batch_table(),
        "DRAWING": drawing_table(),
        "HORIZON": horizon_table(),
        "COPIES": copies_table(),
        "SEALED": sealed_tables(),
        "COST": cost_lines(),
        "TARGETS": targets_table(),
    }
    for key, lines in blocks.items():
        text = text.replace("{{" + key + "}}", "\n".join(lines))
    return text


def main(argv: list[str] | None = None) -> int:
    return write_or_check(PAGE, page, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    raise SystemExit(main())
