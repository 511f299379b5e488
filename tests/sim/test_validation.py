"""Bad input fails loudly, with a message that names what is wrong."""

from __future__ import annotations

import numpy as np
import pytest

from ropedyn.actions import ActionError
from ropedyn.sim import RopeSim, SimConfig

from .helpers import wavy_shape

GOOD = np.array([25.0, 25.0, 0.05, 1.0])


@pytest.mark.parametrize("field, index", [("x", 0), ("y", 1), ("l", 2), ("theta", 3)])
def test_nan_action_names_the_field(sim: RopeSim, field: str, index: int) -> None:
    u = GOOD.copy()
    u[index] = np.nan
    with pytest.raises(ActionError, match=f"non-finite {field}"):
        sim.execute(u)


@pytest.mark.parametrize(
    "field, index, value",
    [
        ("x", 0, -1.0),
        ("x", 0, 50.5),
        ("y", 1, 60.0),
        ("l", 2, 0.0),
        ("l", 2, 0.2),
        ("theta", 3, -0.1),
        ("theta", 3, 7.0),
    ],
)
def test_out_of_range_action_names_the_field(
    sim: RopeSim, field: str, index: int, value: float
) -> None:
    sim.set_shape(wavy_shape(sim, 0.5, 0.0, 0.0))
    state = sim.get_state()
    u = GOOD.copy()
    u[index] = value
    with pytest.raises(ActionError, match=rf"action {field}=.* is outside"):
        sim.execute(u)
    assert np.array_equal(sim.get_state(), state)  # nothing was simulated


@pytest.mark.parametrize(
    "u, message",
    [
        (GOOD[:3], r"shape \(\.\.\., 4\) as \(x, y, l, theta\), got \(3,\)"),
        (np.append(GOOD, 0.0), r"got \(5,\)"),
        (np.float64(1.0), r"got \(\)"),
        (np.stack([GOOD, GOOD]), r"one action \(x, y, l, theta\), got shape \(2, 4\)"),
    ],
)
def test_wrong_action_shape(sim: RopeSim, u: np.ndarray, message: str) -> None:
    with pytest.raises(ActionError, match=message):
        sim.execute(u)


def test_action_error_is_a_value_error() -> None:
    assert issubclass(ActionError, ValueError)


def test_set_state_checks_the_vector(sim: RopeSim) -> None:
    state = sim.get_state()
    with pytest.raises(ValueError, match=rf"shape \({sim.state_size},\)"):
        sim.set_state(state[:-1])
    with pytest.raises(ValueError, match="shape"):
        sim.set_state(np.concatenate([state, state]))
    bad = state.copy()
    bad[3] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        sim.set_state(bad)


def test_set_shape_checks_the_vertices(sim: RopeSim) -> None:
    with pytest.raises(ValueError, match="rope shape must have shape"):
        sim.set_shape(np.zeros((sim.config.n_segments, 2)))


@pytest.mark.parametrize(
    "field, value",
    [
        ("rope_length", 0.0),
        ("rope_radius", -0.01),
        ("timestep", float("nan")),
        ("grasp_radius", float("inf")),
        ("n_segments", 2),
        ("n_segments", 20.5),
        ("camera_tilt_deg", 85.0),
        ("p_off_rope", 1.5),
        ("coverage_threshold", 1.0),
        ("image_size", 64),
        ("supersample", 0),
        ("max_episode_actions", 0),
        ("friction", -0.1),
        ("follow_tolerance", -1.0),
    ],
)
def test_sim_config_rejects_bad_values(field: str, value) -> None:
    with pytest.raises(ValueError, match=rf"SimConfig\.{field}"):
        SimConfig(**{field: value})


@pytest.mark.parametrize(
    "field, value", [("timestep", 1e-300), ("drag_speed", 1e-300), ("settle_max_time", 1e6)]
)
def test_settings_whose_actions_would_never_finish_are_refused(field: str, value) -> None:
    """`simulate --set sim.timestep=1e-300` once passed as positive and never progressed."""
    with pytest.raises(ValueError, match=r"one action would take .* physics steps"):
        SimConfig(**{field: value})
    SimConfig(timestep=1e-4)  # small but finite work: accepted


def test_sim_config_dict_round_trip_and_unknown_fields() -> None:
    config = SimConfig(n_segments=16, timestep=0.005)
    assert SimConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="unknown SimConfig fields: segments"):
        SimConfig.from_dict({"segments": 3})
