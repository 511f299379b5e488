"""The IoU scale study: a rope redrawn where it is scores exactly; moved, it scores less."""

from __future__ import annotations

import json

from ropedyn.experiments.iou_scale import SHIFTS_MM, main
from ropedyn.sim.collect import collect


def test_iou_falls_as_the_rope_moves(tmp_path) -> None:
    data = collect(tmp_path / "ropes.h5", 30, seed=2, progress=False)
    out = tmp_path / "iou.json"
    assert main(["--data", str(data), "--every", "3", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["moved_rope"]
    assert [r["shift_mm"] for r in rows] == [0.0, *SHIFTS_MM]
    assert rows[0]["iou"] == 1.0 and rows[0]["chamfer_px"] == 0.0  # the simulator's own masks
    ious = [r["iou"] for r in rows]
    chamfers = [r["chamfer_px"] for r in rows]
    assert ious == sorted(ious, reverse=True) and len(set(ious)) == len(ious)
    assert chamfers == sorted(chamfers) and len(set(chamfers)) == len(chamfers)
    assert 0.3 < ious[-1] < 0.8  # 12 mm is under a pixel, yet IoU loses about half
