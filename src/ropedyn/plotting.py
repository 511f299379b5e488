"""Layout shared by the figures of evaluation, planning and the reproduction report.

Figures are laid out with fixed margins in inches rather than matplotlib's constrained layout,
which measures every tick label and title of every axes before drawing and took about half of
each figure's drawing time (measured on the evaluation's metric curves; docs/architecture.md,
"Tests", has the suite's times).
"""

from __future__ import annotations

from typing import Any


def set_margins(
    fig: Any,
    *,
    left: float = 0.6,
    right: float = 0.15,
    top: float = 0.4,
    bottom: float = 0.5,
    wspace: float = 0.3,
    hspace: float = 0.45,
) -> None:
    """Margins around the grid of axes in inches (left for tick labels and a y label, bottom
    for an x label, top for titles); wspace and hspace as matplotlib's `subplots_adjust`
    takes them (fractions of the mean axes width and height)."""
    width, height = fig.get_size_inches()
    if left + right >= width or top + bottom >= height:
        raise ValueError(f"margins leave no room in a {width:.1f} x {height:.1f} in figure")
    fig.subplots_adjust(
        left=left / width,
        right=1 - right / width,
        top=1 - top / height,
        bottom=bottom / height,
        wspace=wspace,
        hspace=hspace,
    )
