"""`lld-skip` (beyond the paper): `lld` whose next mask is drawn from the predicted latent
state and the mask now, by a full-resolution refiner. Its config section is
`ModelConfig.lld_skip` (`ropedyn.config.SkipConfig`)."""

from __future__ import annotations

import torch
from torch import nn

from ropedyn.actions import IMAGE_SIZE
from ropedyn.config import ModelConfig
from ropedyn.models.base import LatentDynamicsModel
from ropedyn.models.lld import LocallyLinearModel
from ropedyn.models.networks import NHWC, drag_planes
from ropedyn.models.registry import register_model


class MaskRefiner(nn.Module):
    """The next mask at full resolution from what the latent decoder draws and the mask now.

    Inputs, each B x 1 x 50 x 50: the decoder's probabilities of the predicted latent state,
    the previous mask x(t), and the action drawn as an image (a Gaussian blob of 1.5 px at
    the grasp point); plus the action's normalised (l, cos theta, sin theta) as constant
    planes. Four 3x3 convs with dilations 1, 2, 4, 1 (a 17 px receptive field, more than the
    longest drag at the bottom of the image, about 11 px) return logits B x 1 x 50 x 50.
    The decoder's coarse next shape says where the rope goes; x(t) keeps what does not move
    sharp, which an 80-number bottleneck alone cannot.

    The convs add to a learned multiple of (2 x(t) - 1), which starts at 4 (probability 0.98
    on the rope, 0.02 off it) while the last conv starts at zero: an untrained refiner copies
    x(t), and training learns what changes."""

    IN_CHANNELS = 6

    def __init__(self, width: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = self.IN_CHANNELS
        for dilation in (1, 2, 4):
            layers += [nn.Conv2d(c_in, width, 3, 1, dilation, dilation=dilation), nn.ReLU()]
            c_in = width
        last = nn.Conv2d(width, 1, 3, 1, 1)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        layers.append(last)
        self.net = nn.Sequential(*layers).to(memory_format=NHWC)
        self.copy_gain = nn.Parameter(torch.tensor(4.0))
        centres = torch.arange(IMAGE_SIZE, dtype=torch.float32, device="cpu") + 0.5
        self.register_buffer("centres", centres, persistent=False)

    def forward(self, decoded: torch.Tensor, x_prev: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """decoded, x_prev: B x 1 x 50 x 50 probabilities; u: B x 4 canonical actions."""
        b = u.shape[0]
        dx = (self.centres[None, :] - u[:, 0:1]).square()  # B x 50 (columns)
        dy = (self.centres[None, :] - u[:, 1:2]).square()  # B x 50 (rows)
        blob = torch.exp(-(dy[:, :, None] + dx[:, None, :]) / (2 * 1.5**2)).unsqueeze(1)
        planes = drag_planes(u, decoded.dtype).expand(b, 3, IMAGE_SIZE, IMAGE_SIZE)
        h = torch.cat([decoded, x_prev, blob.to(decoded.dtype), planes], dim=1)
        return self.net(h.contiguous(memory_format=NHWC)) + self.copy_gain * (2 * x_prev - 1)


class LocallyLinearSkipModel(LocallyLinearModel):
    """`lld` whose next mask is drawn from the predicted latent state and the mask now.

    The autoencoders and the dynamics are `lld`'s, trained the same way; a full-resolution
    `MaskRefiner`, trained with the dynamics, turns the plain decoder's drawing of g(t+1), the
    previous mask x(t) and the action into the next mask. Beyond the paper (its decoder sees
    only g): an 80-number latent redraws a 1-2 px rope only roughly, while most of the rope
    does not move in one action. Reconstruction (decode(encode(x))) is the plain decoder's."""

    decoder_sees_previous_mask = True
    DYNAMICS_PARTS = ("dynamics", "refiner")

    def __init__(self, config: ModelConfig) -> None:
        super().__init__(config)
        self.refiner = MaskRefiner(config.lld_skip.refiner_channels)

    def _predict_logits(
        self, g_next: torch.Tensor, x_prev: torch.Tensor, u: torch.Tensor
    ) -> torch.Tensor:
        decoded = torch.sigmoid(self._decode_logits(g_next))
        return self.refiner(decoded, x_prev, u)


@register_model("lld-skip")
def _build_lld_skip(config: ModelConfig) -> LatentDynamicsModel:
    return LocallyLinearSkipModel(config)


__all__ = ["LocallyLinearSkipModel", "MaskRefiner"]
