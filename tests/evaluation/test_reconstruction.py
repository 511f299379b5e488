"""Autoencoder reconstruction scores and live latent units, on hand-made models."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from ropedyn.data.format import load_dataset
from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation.reconstruction import (
    live_units,
    reconstruct,
    reconstruction_summary,
    window_frames,
)


class IdentityAutoencoder(nn.Module):
    """encode: the 2500 pixels as the latent state; decode: the same pixels back."""

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return x.flatten(1)

    def decode(self, g: torch.Tensor) -> torch.Tensor:
        return g.view(-1, 1, 50, 50)


class DeadUnitsAutoencoder(nn.Module):
    """Five latent units of which two are live (0 and 3) and three dead; decodes to nothing."""

    def __init__(self) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.ones(()))  # a parameter, so it has a device

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        n = x.shape[0]
        mean = x.mean(dim=(1, 2, 3))
        return torch.stack(
            [
                self.scale * mean,  # live
                torch.zeros(n),  # dead: always 0
                torch.relu(-x.sum(dim=(1, 2, 3)) - 1.0),  # dead ReLU: masks are >= 0
                x[:, 0, :, :25].sum(dim=(1, 2)),  # live: pixels in the left half
                torch.full((n,), 3.0),  # dead: a constant other than 0
            ],
            dim=1,
        )

    def decode(self, g: torch.Tensor) -> torch.Tensor:
        return torch.zeros(g.shape[0], 1, 50, 50)


def rope_masks() -> torch.Tensor:
    """Six different vertical bars, uint8 N x 1 x 50 x 50."""
    masks = torch.zeros(6, 1, 50, 50, dtype=torch.uint8)
    for i in range(6):
        masks[i, 0, 5 : 20 + 4 * i, 5 + 7 * i : 7 + 7 * i] = 1
    return masks


def test_identity_reconstruction_is_perfect_and_chunked() -> None:
    masks = rope_masks()
    scores, latents = reconstruct(IdentityAutoencoder(), masks, batch_size=4)
    assert set(scores) == {"iou", "chamfer_px", "bce"}
    assert torch.all(scores["iou"] == 1) and torch.all(scores["chamfer_px"] == 0)
    assert torch.all(scores["bce"] < 1e-5)  # -log(1 - 1e-6) per pixel: the clamp
    assert latents.shape == (6, 2500) and latents.dtype == torch.float32
    # live units of the identity: the pixels that differ between the masks
    varying = int((masks.float().flatten(1).std(dim=0) > 0).sum())
    assert live_units(latents) == {"total": 2500, "live": varying}


def test_live_units_count_dead_units() -> None:
    model = DeadUnitsAutoencoder().train()
    scores, latents = reconstruct(model, rope_masks(), batch_size=256)
    assert model.training  # eval mode only inside
    assert live_units(latents) == {"total": 5, "live": 2}
    assert torch.all(scores["iou"] == 0)  # an empty reconstruction of a rope
    hand = torch.tensor(
        [[1.0, 0.0, 3.0, 0.5], [2.0, 0.0, 3.0, 0.5 + 1e-8], [3.0, 0.0, 3.0, 0.5]],
        dtype=torch.float64,
    )
    assert live_units(hand) == {"total": 4, "live": 1}
    assert live_units(hand[:1]) == {"total": 4, "live": 0}  # one frame: nothing varies
    assert live_units(hand, tol=1e-9) == {"total": 4, "live": 2}
    with pytest.raises(ValueError, match="latents must have shape N x p"):
        live_units(torch.zeros(0, 4))


def test_reconstruction_summary_of_the_windows_frames(camera_rope_file) -> None:
    data = load_dataset(camera_rope_file)
    windows = RopeWindows(data, k=10, split="test")  # one episode of 12 transitions: 3 windows
    assert window_frames(windows, np.arange(3)).tolist() == list(
        range(windows.starts[0], windows.starts[0] + 13)
    )
    assert len(window_frames(windows, np.array([0, 2]))) == 13
    assert len(window_frames(windows, np.array([1]))) == 11
    summary = reconstruction_summary(IdentityAutoencoder(), windows, np.array([0, 2]))
    rec = summary["reconstruction"]
    assert rec["iou"] == 1.0 and rec["chamfer_px"] == 0.0 and rec["bce"] < 1e-5
    assert rec["n_frames"] == 13 and summary["latent_units"]["total"] == 2500
    assert 0 < summary["latent_units"]["live"] < 2500


def test_reconstruct_scores_several_cuts_in_one_pass() -> None:
    class Faded(IdentityAutoencoder):
        """Redraws the rope exactly, at probability 0.3."""

        def decode(self, g: torch.Tensor) -> torch.Tensor:
            return 0.3 * super().decode(g)

    masks = rope_masks()
    scores, _ = reconstruct(Faded(), masks, batch_size=4, threshold=0.5, cuts=(0.2, 0.29, 0.31))
    assert scores["iou_by_cut"].shape == (6, 3)
    by_cut = scores["iou_by_cut"]
    assert torch.all(by_cut[:, :2] == 1) and torch.all(by_cut[:, 2] == 0)
    assert torch.all(scores["iou"] == 0)  # the main cut, 0.5, is unchanged by the extra cuts
    plain, _ = reconstruct(Faded(), masks, batch_size=4)
    assert "iou_by_cut" not in plain
    empty, _ = reconstruct(Faded(), masks[:0], cuts=(0.2, 0.4))
    assert empty["iou_by_cut"].shape == (0, 2)
    for bad in ((0.0,), (0.5, 1.0), (float("nan"),)):
        with pytest.raises(ValueError, match="cuts must lie strictly between 0 and 1"):
            reconstruct(Faded(), masks, cuts=bad)


def test_reconstruct_errors() -> None:
    with pytest.raises(ValueError, match="N x 1 x 50 x 50"):
        reconstruct(IdentityAutoencoder(), torch.zeros(3, 50, 50))
    with pytest.raises(ValueError, match="batch_size"):
        reconstruct(IdentityAutoencoder(), torch.zeros(3, 1, 50, 50), batch_size=0)

    class Flat(IdentityAutoencoder):
        def encode(self, x: torch.Tensor) -> torch.Tensor:
            return x.flatten()

    with pytest.raises(ValueError, match="encode of 3 masks must return 3 x p"):
        reconstruct(Flat(), torch.zeros(3, 1, 50, 50))
