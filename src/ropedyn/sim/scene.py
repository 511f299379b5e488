"""The MJCF scene: a table plane, a MuJoCo 3.x cable composite, and a mocap gripper.

The gripper grasps by activating one of the weld constraints prepared between it and every rope
body. Each weld's relative pose is the identity, and the gripper is placed exactly at the grasped
body's pose before the weld is switched on, so the grasp does not yank the rope (a weld keeps the
relative pose it was compiled with). Rope geoms collide with the table only: contype/conaffinity
bits are chosen so that rope-rope pairs never generate contacts (self-contact is not needed on the
no-loop subset and costs a factor of several in speed).
"""

from __future__ import annotations

from ropedyn.sim.config import SimConfig

ROPE_PREFIX = "r"


def rope_body_names(n_segments: int) -> list[str]:
    """Names the cable composite gives its bodies, first to last."""
    middle = [f"{ROPE_PREFIX}B_{i}" for i in range(1, n_segments - 1)]
    return [f"{ROPE_PREFIX}B_first", *middle, f"{ROPE_PREFIX}B_last"]


def build_scene_xml(config: SimConfig) -> str:
    n = config.n_segments
    geom_mass = config.rope_mass / n
    welds = "\n    ".join(
        f'<weld name="grasp{i}" body1="gripper" body2="{name}" active="false" '
        f'relpose="0 0 0 1 0 0 0" solref="0.01 1"/>'
        for i, name in enumerate(rope_body_names(n))
    )
    friction = f"{config.friction} 0.005 0.0001"
    return f"""
<mujoco model="ropedyn-table">
  <compiler autolimits="true"/>
  <option timestep="{config.timestep}" integrator="implicitfast" cone="pyramidal"/>
  <extension>
    <plugin plugin="mujoco.elasticity.cable"/>
  </extension>
  <worldbody>
    <geom name="table" type="plane" size="2 2 0.01" contype="0" conaffinity="1"
          friction="{friction}"/>
    <body name="gripper" mocap="true" pos="0 0 0.5"/>
    <composite type="cable" prefix="{ROPE_PREFIX}" curve="s" count="{n + 1} 1 1"
               size="{config.rope_length}" offset="0 0 {config.rope_radius}" initial="free">
      <plugin plugin="mujoco.elasticity.cable">
        <config key="twist" value="{config.twist_stiffness}"/>
        <config key="bend" value="{config.bend_stiffness}"/>
        <config key="vmax" value="0"/>
      </plugin>
      <joint kind="main" damping="{config.joint_damping}"/>
      <geom type="capsule" size="{config.rope_radius}" mass="{geom_mass}"
            contype="1" conaffinity="0" condim="3" friction="{friction}"/>
    </composite>
  </worldbody>
  <equality>
    {welds}
  </equality>
</mujoco>
"""
