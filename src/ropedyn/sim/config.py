"""Simulator settings (docs/design.md, Simulator), one validated dataclass.

Defaults were chosen by measurement on a 2-core CPU (see benchmarks/simulate.py): a 20-segment
cable at a 6 ms timestep, rope-table contacts only, and settling that stops once the rope is at
rest, keep one pick-and-drag well under the 0.09 s per action that 20,000 transitions in
15 minutes on 2 cores requires.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

from ropedyn.actions import ACTION_HIGH, IMAGE_SIZE

MAX_STEPS_PER_ACTION = 200_000
"""Physics steps one action may take at most (lift, the longest drag, lower, the longest
settle); the defaults take a few hundred. A timestep or drag speed near zero would otherwise pass
as positive and never finish an episode."""


@dataclass(frozen=True)
class SimConfig:
    # --- rope: a cotton-like rope of about 0.6 m (issue: 0.5 to 1 m) ---
    rope_length: float = 0.6
    """Rope length in metres."""
    n_segments: int = 20
    """Capsules of the MuJoCo cable composite; 30 mm each at the default length (about 1.7 px)."""
    rope_radius: float = 0.006
    """Capsule radius in metres (a 12 mm rope)."""
    rope_mass: float = 0.06
    """Total rope mass in kg (about 100 g/m, cotton rope)."""
    bend_stiffness: float = 1e5
    """Cable plugin `bend` (Young's modulus like, Pa). EI = E pi r^4 / 4 = 1e-4 N m^2, a bending
    length (EI / weight per metre)^(1/3) of about 5 cm, as for a cotton rope: a drag bends the
    rope in arcs. A much softer cable (a bending length near 1 cm) folds it into zigzag kinks
    instead (docs/simulator.md)."""
    twist_stiffness: float = 1e5
    """Cable plugin `twist` (shear modulus like, Pa)."""
    joint_damping: float = 1e-4
    """Damping of the cable's ball joints (N m s / rad): damps wiggles without slowing the fall,
    and keeps the cable stable with room above the default stiffness, where much less damping
    does not."""
    friction: float = 0.9
    """Sliding friction between rope and table."""

    # --- integration ---
    timestep: float = 0.006
    """Physics timestep in seconds (a longer step goes unstable now and then)."""

    # --- gripper and action execution ---
    grasp_radius: float = 0.03
    """A grasp succeeds when the commanded table point lies within this distance (m) of the rope."""
    lift_height: float = 0.02
    """The grasped point is lifted this far (m) before dragging."""
    lift_time: float = 0.05
    """Seconds to lift, and again to lower."""
    drag_speed: float = 0.35
    """Drag speed in m/s; a drag of l metres takes l / drag_speed seconds."""
    follow_tolerance: float = 0.3
    """The transition is invalid when the grasped point ends further than this fraction of l
    (plus 5 mm) from where the gripper took it: the rope did not follow the command."""
    settle_min_time: float = 0.05
    settle_max_time: float = 1.0
    settle_speed: float = 0.003
    """Settling stops once every rope body is slower than this (m/s), checked every 10 steps."""

    # --- camera (oblique pinhole, docs/design.md, Camera and frames) ---
    image_size: int = IMAGE_SIZE
    camera_tilt_deg: float = 30.0
    """Angle between the optical axis and the table normal; 0 would look straight down."""
    camera_distance: float = 1.1
    """Distance from the camera to the table point at the image centre (m)."""
    camera_fovy_deg: float = 44.0
    """Vertical field of view."""
    mask_halfwidth: float = 0.009
    """Half width (m) of the rope as drawn; with the 0.3 coverage threshold the rope is one to
    two pixels wide in the 50x50 mask, as in the real data."""
    supersample: int = 4
    """Each mask pixel is the mean coverage of supersample x supersample sub-pixels."""
    coverage_threshold: float = 0.3
    """Binarisation threshold of the coverage (the reference preprocessing binarises at > 0.3)."""

    # --- episodes ---
    max_episode_actions: int = 40
    """An episode resets after this many actions, or earlier when the rope leaves the view or
    crosses itself (the no-loop subset)."""
    view_margin_px: float = 1.0
    """The rope has left the view when a centreline vertex projects closer than this to the
    border."""
    start_margin_px: float = 6.0
    """Initial shapes keep this distance from the border."""
    max_total_turn: float = 1.6 * math.pi
    """Bound on the total turning of a random initial shape; crossings are rejected anyway."""
    p_off_rope: float = 0.1
    """Fraction of actions whose grasp point is drawn uniformly over the image (mostly misses)."""

    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        positive = [
            "rope_length",
            "rope_radius",
            "rope_mass",
            "bend_stiffness",
            "twist_stiffness",
            "timestep",
            "grasp_radius",
            "drag_speed",
            "lift_time",
            "camera_distance",
            "camera_fovy_deg",
            "mask_halfwidth",
            "settle_speed",
            "settle_max_time",
        ]
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"SimConfig.{name} must be a positive number, got {value!r}")
        longest = 2 * self.lift_time + ACTION_HIGH[2] / self.drag_speed + self.settle_max_time
        steps = longest / self.timestep
        if steps > MAX_STEPS_PER_ACTION:
            raise ValueError(
                f"SimConfig: one action would take {steps:.3g} physics steps ({longest:.3g} s "
                f"at timestep {self.timestep!r} s); at most {MAX_STEPS_PER_ACTION:,} are "
                "simulated: raise timestep or drag_speed, or lower settle_max_time or lift_time"
            )
        non_negative = [
            "friction",
            "joint_damping",
            "lift_height",
            "follow_tolerance",
            "settle_min_time",
            "view_margin_px",
            "start_margin_px",
            "max_total_turn",
        ]
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"SimConfig.{name} must be a number >= 0, got {value!r}")
        for name in ("n_segments", "supersample", "max_episode_actions"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise ValueError(f"SimConfig.{name} must be an integer, got {value!r}")
        if not 4 <= self.n_segments <= 200:
            raise ValueError(f"SimConfig.n_segments must be in [4, 200], got {self.n_segments}")
        if not 0 <= self.camera_tilt_deg < 80:
            raise ValueError(
                f"SimConfig.camera_tilt_deg must be in [0, 80), got {self.camera_tilt_deg}"
            )
        if not 0 <= self.p_off_rope <= 1:
            raise ValueError(f"SimConfig.p_off_rope must be in [0, 1], got {self.p_off_rope}")
        if not 0 < self.coverage_threshold < 1:
            raise ValueError(
                f"SimConfig.coverage_threshold must be in (0, 1), got {self.coverage_threshold}"
            )
        if self.image_size != IMAGE_SIZE:
            raise ValueError(f"SimConfig.image_size must be {IMAGE_SIZE}, got {self.image_size}")
        for name in ("supersample", "max_episode_actions"):
            if getattr(self, name) < 1:
                raise ValueError(f"SimConfig.{name} must be >= 1, got {getattr(self, name)}")

    @property
    def segment_length(self) -> float:
        return self.rope_length / self.n_segments

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SimConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown SimConfig fields: {', '.join(unknown)}")
        return cls(**values)
