"""Plain-text tables of an evaluation, drawn from the content of metrics.json.

`step_tables`: one table per reported step (the first and the last), a row per run and then
per baseline, a column per metric (means) and the fraction of empty predictions.
`reconstruction_table`: a row per run, its autoencoder's reconstruction scores and live units.
`markdown_steps`: the Markdown table of one metric per step that the reports (the demo's, the
reproduction's) show, a row per run, optionally bold where a run beats a reference row.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

STEP_COLUMNS = ("iou", "chamfer_px", "mse", "bce", "centreline_m", "centreline_m_all")


def entries(metrics: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """(name, entry) of every run, then every baseline, in the order of metrics.json."""
    return [*metrics["runs"].items(), *metrics.get("baselines", {}).items()]


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def fixed(value: float | None, digits: int = 3) -> str:
    """`value` with `digits` decimals; '-' for None (a step with no finite value)."""
    return "-" if value is None else f"{value:.{digits}f}"


def markdown_steps(
    values: dict[str, list[float | None]],
    steps: Sequence[int],
    reference: str | None = None,
    better: str = "higher",
) -> list[str]:
    """Markdown lines: a header of `steps` (1-based) and a row per name of its per-step values.

    With `reference` (a name of `values`, e.g. 'copy'), another row's value is bold where it
    is better than the reference's at that step ('higher' or 'lower' is better)."""
    lines = [
        "| step | " + " | ".join(str(s) for s in steps) + " |",
        "|---" * (len(steps) + 1) + "|",
    ]
    ref = values.get(reference) if reference is not None else None
    for name, row in values.items():
        cells = []
        for s in steps:
            v, r = row[s - 1], None if ref is None or name == reference else ref[s - 1]
            wins = v is not None and r is not None and (v > r if better == "higher" else v < r)
            cells.append(f"**{fixed(v)}**" if wins else fixed(v))
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return lines


def format_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """Columns padded to their widest cell: the first left-aligned, the others right-aligned.

    Values are printed with 4 significant digits (floats) and '-' for None."""
    cells = [list(header), *[[_cell(v) for v in row] for row in rows]]
    if any(len(row) != len(header) for row in cells):
        raise ValueError(f"every row must have {len(header)} cells like the header")
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    lines = []
    for row in cells:
        first = row[0].ljust(widths[0])
        rest = [cell.rjust(width) for cell, width in zip(row[1:], widths[1:], strict=True)]
        lines.append("  ".join([first, *rest]).rstrip())
    return "\n".join(lines)


def step_tables(metrics: dict[str, Any]) -> str:
    """Mean of every metric at the first and at the last step, runs then baselines.

    The last column, `empty`, is the fraction of empty predictions (no pixel above 0.5)."""
    rows = entries(metrics)
    if not rows:
        raise ValueError("metrics.json has no runs and no baselines to tabulate")
    steps = rows[0][1]["steps"]
    columns = [m for m in STEP_COLUMNS if any(m in entry for _, entry in rows)]
    n = metrics.get("data", {}).get("n_windows", "?")
    out = []
    for i in sorted({0, len(steps) - 1}):
        table = []
        for name, entry in rows:
            values = [entry[m]["mean"][i] if m in entry else None for m in columns]
            fraction = entry.get("empty_fraction")
            table.append([name, *values, None if fraction is None else fraction[i]])
        title = f"step {steps[i]} (means over {n} windows; empty: fraction of empty predictions)"
        out.append(title + "\n" + format_table(["name", *columns, "empty"], table))
    return "\n\n".join(out)


def reconstruction_table(metrics: dict[str, Any]) -> str:
    """Each run's decode(encode(x)) scores over the true frames, its live latent units, and the
    threshold its masks were drawn at (`ropedyn.evaluation.calibration`)."""
    table = []
    for name, entry in metrics["runs"].items():
        rec, units = entry.get("reconstruction") or {}, entry.get("latent_units") or {}
        live = f"{units['live']}/{units['total']}" if units else None
        scores = [rec.get(m) for m in ("iou", "chamfer_px", "bce", "n_frames")]
        threshold = (entry.get("threshold") or {}).get("value")
        table.append([name, *scores, live, threshold])
    header = ["name", "iou", "chamfer_px", "bce", "frames", "live units", "threshold"]
    return "autoencoder reconstruction of the true frames\n" + format_table(header, table)


def copy_table(metrics: dict[str, Any]) -> str:
    """Each run against `copy` window by window at the first and the last step: the mean
    difference (run - copy), its paired standard error, and the fraction of windows where the
    run is better, for IoU (higher is better) and Chamfer px (lower is better)."""
    title = "against copy, window by window (difference +- paired standard error; better: "
    return title + "fraction of windows)\n" + paired_table(metrics, "vs_copy", "copy")


def calibrated_copy_table(metrics: dict[str, Any]) -> str | None:
    """`copy_table` against `copy_calibrated` ("vs_copy_calibrated"); None in files without it."""
    if not any(e.get("vs_copy_calibrated") for e in metrics["runs"].values()):
        return None
    title = "against copy_calibrated, window by window (difference +- paired standard error; "
    table = paired_table(metrics, "vs_copy_calibrated", "copy_calibrated")
    return title + "better: fraction of windows)\n" + table


def first_run_table(metrics: dict[str, Any]) -> str | None:
    """`copy_table` of every later run against the first one ("vs_first"); None with one run."""
    later = [e["vs_first"] for e in metrics["runs"].values() if e.get("vs_first")]
    if not later:
        return None
    first = later[0]["run"]
    title = f"against {first}, window by window (difference +- paired standard error; better: "
    return title + "fraction of windows)\n" + paired_table(metrics, "vs_first", first)


def paired_table(metrics: dict[str, Any], key: str, reference: str) -> str:
    """The rows of each run's paired differences under `key` at the first and last step."""
    table = []
    for name, entry in metrics["runs"].items():
        paired = entry.get(key)
        if not paired:
            continue
        steps = entry["steps"]
        for i in sorted({0, len(steps) - 1}):
            row: list[Any] = [name, steps[i]]
            for metric in ("iou", "chamfer_px"):
                e = paired.get(metric)
                if e is None or e["diff"][i] is None:
                    row += ["-", None]
                    continue
                row += [f"{e['diff'][i]:+.3f} +- {e['se'][i]:.3f}", e["better_fraction"][i]]
            table.append(row)
    header = ["name", "step", f"iou - {reference}", "better", f"chamfer_px - {reference}"]
    return format_table([*header, "better"], table)
