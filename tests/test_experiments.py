"""The study scripts' measurements on inputs whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from ropedyn.experiments.autoencoder import CANDIDATES
from ropedyn.experiments.rope_shape import turning_angles


def test_turning_angles_of_known_polylines() -> None:
    straight = np.stack([np.linspace(0, 1, 5), np.zeros(5), np.zeros(5)], axis=1)
    assert np.allclose(turning_angles(straight), 0)
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
    assert np.allclose(turning_angles(square), np.pi / 2)
    # a zigzag folds back by 135 degrees each time, whichever way it turns
    zigzag = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    assert np.allclose(np.degrees(turning_angles(zigzag)), [135, 135])
    # the z coordinate (height above the table) is ignored
    lifted = straight.copy()
    lifted[2, 2] = 0.5
    assert np.allclose(turning_angles(lifted), 0)


def test_autoencoder_candidates_are_valid_overrides() -> None:
    from ropedyn.config import get_preset

    for name, overrides in CANDIDATES.items():
        config = get_preset("default").with_overrides(overrides)
        assert config.preset == "default", name
    with pytest.raises(ValueError, match="unknown config key"):
        get_preset("default").with_overrides({"model_config.no_such_field": 1})
