"""The autoencoder and rope-shape studies' measurements on inputs whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from .helpers import load_study

autoencoder = load_study("autoencoder", "autoencoder")
CANDIDATES = autoencoder.CANDIDATES
turning_angles = load_study("rope_shape", "rope_shape").turning_angles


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


def test_autoencoder_study_scores_the_cut_that_validation_frames_choose() -> None:
    import torch

    from ropedyn.evaluation.calibration import GRID

    chosen_cut, iou_by_cut = autoencoder.chosen_cut, autoencoder.iou_by_cut
    reconstruction = autoencoder.reconstruction

    class Faded(torch.nn.Module):
        """Redraws the rope exactly, at probability 0.3 (under the 0.5 cut)."""

        def encode(self, x: torch.Tensor) -> torch.Tensor:
            return x.flatten(1)

        def decode(self, g: torch.Tensor) -> torch.Tensor:
            return 0.3 * g.view(-1, 1, 50, 50)

    masks = np.zeros((5, 50, 50), dtype=np.uint8)
    masks[:, 20, 10:30] = 1
    by_cut = iou_by_cut(Faded(), masks, batch_size=2)
    assert by_cut[0] == 1.0 and by_cut[-1] == 0.0  # 0.10: the whole rope; 0.70: nothing
    chosen = chosen_cut(by_cut, iou_by_cut(Faded(), masks[:3]))
    assert chosen["cut"] < 0.3 and chosen["iou_cut"] == 1.0 and chosen["val_iou_cut"] == 1.0
    # the study's one pass over the held-out frames gives the same IoUs at every cut
    one_pass = reconstruction(Faded(), masks, cuts=GRID)
    assert one_pass["iou_by_cut"] == by_cut and one_pass["iou"] == 0.0
    assert chosen_cut(by_cut, one_pass["iou_by_cut"]) == chosen
    with pytest.raises(ValueError, match="one IoU per cut"):
        chosen_cut(by_cut[:-1], by_cut)


def test_autoencoder_study_stops_at_max_epochs(small_rope_file, tmp_path) -> None:
    import json

    main = autoencoder.main
    out = tmp_path / "narrow.json"
    args = ["--train", str(small_rope_file), "--test", str(small_rope_file)]
    assert main([*args, "--candidate", "narrow", "--max-epochs", "2", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert [row["epoch"] for row in result["curve"]] == [1, 2] and result["max_epochs"] == 2
    assert all(0.0 <= row["iou"] <= 1.0 and row["latent_units"] == 80 for row in result["curve"])
    with pytest.raises(SystemExit):
        main([*args, "--candidate", "narrow", "--max-epochs", "0", "--out", str(out)])
