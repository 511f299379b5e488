"""The rope simulator: random initial shapes, pick-and-drag execution, masks, exact state.

`RopeSim` owns one MuJoCo model and data. Everything random comes from the `np.random.Generator`
passed in, so the same generator state gives the same episode, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ropedyn.actions import ActionError, validate_actions
from ropedyn.camera import Camera
from ropedyn.sim.config import SimConfig
from ropedyn.sim.geometry import (
    point_segment_distance,
    polyline_self_intersects,
    random_smooth_shape,
)
from ropedyn.sim.raster import MaskRasteriser
from ropedyn.sim.scene import build_scene_xml, rope_body_names

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
LAY_DEPTH = 1e-4  # m; see set_shape


@dataclass(frozen=True)
class ActionResult:
    valid: bool
    reason: str  # "ok", "missed" (no rope within the grasp radius), "did-not-follow" or "unstable"
    grasped_body: int  # index along the rope, -1 when missed
    grasp_point: np.ndarray  # (3,) table point the action's (x, y) back-projects to
    displacement: np.ndarray  # (2,) xy motion of the grasped body from grasp to release


class RopeSim:
    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config or SimConfig()
        # MuJoCo prints instability warnings to stderr; they are detected through
        # data.warning instead (the action is then flagged "unstable" and undone).
        mujoco.set_mju_user_warning(_ignore_warning)
        c = self.config
        self.model = mujoco.MjModel.from_xml_string(build_scene_xml(c))
        self.data = mujoco.MjData(self.model)
        self.body_ids = np.array([self.model.body(n).id for n in rope_body_names(c.n_segments)])
        self.weld_ids = np.array([self.model.equality(f"grasp{i}").id for i in range(c.n_segments)])
        self.gripper_mocap = int(self.model.body("gripper").mocapid[0])
        self.camera = Camera.from_config(c)
        self.rasteriser = MaskRasteriser.from_config(self.camera, c)
        self.state_size = mujoco.mj_stateSize(self.model, STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)

    # ----- state -----
    def get_state(self) -> np.ndarray:
        """The full integration state (qpos, qvel, mocap, active welds, time, ...), float64."""
        state = np.empty(self.state_size)
        mujoco.mj_getState(self.model, self.data, state, STATE_SPEC)
        return state

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.state_size,):
            raise ValueError(
                f"simulator state must have shape ({self.state_size},), got {state.shape}; "
                "was it written with other simulator settings?"
            )
        if not np.all(np.isfinite(state)):
            raise ValueError("simulator state contains non-finite values")
        mujoco.mj_resetData(self.model, self.data)  # clears warnings and weld flags first
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)

    # ----- observation -----
    def centreline(self) -> np.ndarray:
        """Rope centreline vertices (n_segments + 1, 3), metres, world frame."""
        pos = self.data.xpos[self.body_ids]
        last_axis = self.data.xmat[self.body_ids[-1]].reshape(3, 3)[:, 0]
        return np.concatenate([pos, pos[-1:] + self.config.segment_length * last_axis[None]])

    def observe(self) -> np.ndarray:
        return self.rasteriser.rasterise(self.centreline())

    def in_view(self, margin_px: float | None = None) -> bool:
        m = self.config.view_margin_px if margin_px is None else margin_px
        px = self.camera.project(self.centreline())
        size = self.config.image_size
        return bool(np.all((px >= m) & (px <= size - m)))

    def unstable(self) -> bool:
        """Whether MuJoCo flagged a diverging simulation since the last reset or restore."""
        bad = self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0
        return bool(bad or not np.all(np.isfinite(self.data.qpos)))

    def crossed(self) -> bool:
        return polyline_self_intersects(self.centreline()[:, :2])

    # ----- shapes -----
    def set_shape(self, vertices: np.ndarray) -> None:
        """Lay the rope flat along planar vertices (n_segments + 1, 2), at rest, and settle it."""
        n = self.config.n_segments
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != (n + 1, 2):
            raise ValueError(f"rope shape must have shape ({n + 1}, 2), got {vertices.shape}")
        d = np.diff(vertices, axis=0)
        heading = np.arctan2(d[:, 1], d[:, 0])
        mujoco.mj_resetData(self.model, self.data)
        qpos = self.data.qpos
        root_adr = self.model.jnt_qposadr[self.model.body_jntadr[self.body_ids[0]]]
        # Lay the rope slightly into the table (about its rest depth under gravity) rather than
        # exactly touching it: at distance 0 round-off decides which capsule-table contacts
        # exist at the first step, so a mirrored or shifted copy of a shape would settle a
        # little apart and then drift far apart over one drag.
        z = self.config.rope_radius - LAY_DEPTH
        qpos[root_adr : root_adr + 3] = [vertices[0, 0], vertices[0, 1], z]
        qpos[root_adr + 3 : root_adr + 7] = _zquat(heading[0])
        for i in range(1, n):
            adr = self.model.jnt_qposadr[self.model.body_jntadr[self.body_ids[i]]]
            qpos[adr : adr + 4] = _zquat(_wrap_pi(heading[i] - heading[i - 1]))
        self.data.mocap_pos[self.gripper_mocap] = [0.0, 0.0, 0.5]
        mujoco.mj_forward(self.model, self.data)
        self._settle()

    def reset(self, rng: np.random.Generator, max_tries: int = 100) -> np.ndarray:
        """A random smooth rope without loops, fully in view; returns its mask."""
        c = self.config
        for attempt in range(max_tries):
            turn = c.max_total_turn * (1 - attempt / max_tries)
            shape = random_smooth_shape(rng, c.n_segments, c.rope_length, turn)
            shape = shape + rng.uniform(-0.08, 0.08, size=2)
            if polyline_self_intersects(shape):
                continue
            px = self.camera.project(np.column_stack([shape, np.full(len(shape), c.rope_radius)]))
            m, size = c.start_margin_px, c.image_size
            if np.all((px >= m) & (px <= size - m)):
                self.set_shape(shape)
                if self.in_view() and not self.crossed():
                    return self.observe()
        raise RuntimeError(
            f"no valid initial rope shape in {max_tries} tries; check the camera settings"
        )

    # ----- actions -----
    def locate_grasp(self, x: float, y: float) -> tuple[int, np.ndarray, float]:
        """The rope body a grasp at image point (x, y) takes.

        Returns (body index or -1 for a miss, table point (3,), distance to the rope in m).
        """
        point = self.camera.backproject(np.array([x, y]), self.config.rope_radius)
        line = self.centreline()[:, :2]
        dist, t = point_segment_distance(point[None, :2], line[:-1], line[1:])
        seg = int(np.argmin(dist[0]))
        if dist[0, seg] > self.config.grasp_radius:
            return -1, point, float(dist[0, seg])
        # Bodies sit at segment starts: take the nearer end of the nearest segment, so the
        # grasp error is at most half a segment (12.5 mm, under a pixel).
        body = seg if t[0, seg] < 0.5 or seg + 1 >= self.config.n_segments else seg + 1
        return body, point, float(dist[0, seg])

    def execute(self, action: np.ndarray) -> ActionResult:
        """Pick at (x, y), lift, drag l metres in direction theta, release, settle."""
        u = validate_actions(action, name="action")  # ActionError naming the bad field
        if u.size != 4:  # validate first: a bare reshape gave numpy's unhelpful message
            raise ActionError(f"execute takes one action (x, y, l, theta), got shape {u.shape}")
        u = u.reshape(4)
        x, y, length, theta = u
        body, point, _ = self.locate_grasp(x, y)
        if body < 0:  # a miss leaves the rope untouched: no physics step at all
            return ActionResult(False, "missed", -1, point, np.zeros(2))
        c, m, d = self.config, self.model, self.data
        bid, weld = self.body_ids[body], self.weld_ids[body]
        start = d.xpos[bid].copy()
        d.mocap_pos[self.gripper_mocap] = start
        d.mocap_quat[self.gripper_mocap] = d.xquat[bid]
        d.eq_active[weld] = 1
        direction = np.array([math.cos(theta), math.sin(theta), 0.0])
        lift_steps = max(1, round(c.lift_time / c.timestep))
        drag_steps = max(1, round(length / c.drag_speed / c.timestep))
        path = [start + [0, 0, c.lift_height * (k + 1) / lift_steps] for k in range(lift_steps)]
        top = start + [0, 0, c.lift_height]
        path += [top + direction * length * (k + 1) / drag_steps for k in range(drag_steps)]
        end = top + direction * length
        path += [end - [0, 0, c.lift_height * (k + 1) / lift_steps] for k in range(lift_steps)]
        for target in path:
            d.mocap_pos[self.gripper_mocap] = target
            mujoco.mj_step(m, d)
        moved = d.xpos[bid, :2] - start[:2]
        d.eq_active[weld] = 0
        d.mocap_pos[self.gripper_mocap] = [0.0, 0.0, 0.5]
        self._settle()
        if self.unstable():
            return ActionResult(False, "unstable", body, point, moved)
        error = np.linalg.norm(moved - direction[:2] * length)
        if error > c.follow_tolerance * length + 0.005:
            return ActionResult(False, "did-not-follow", body, point, moved)
        return ActionResult(True, "ok", body, point, moved)

    def _settle(self) -> None:
        c = self.config
        check = 10
        min_steps = round(c.settle_min_time / c.timestep)
        max_steps = max(min_steps, round(c.settle_max_time / c.timestep))
        prev = self.centreline()
        for k in range(1, max_steps + 1):
            mujoco.mj_step(self.model, self.data)
            if k % check == 0:
                now = self.centreline()
                speed = np.abs(now - prev).max() / (check * c.timestep)
                prev = now
                if k >= min_steps and speed < c.settle_speed:
                    break
        # Zero the residual creep so that a settled frame is a true rest state.
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)


def _ignore_warning(message: bytes) -> None:
    pass


def _zquat(angle: float) -> np.ndarray:
    return np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
