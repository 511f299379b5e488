"""The paper's building blocks (docs/design.md, Architecture): state and action autoencoders,
the image branch.

Layer order and pooling follow the paper's appendix figures; only the widths are parameters,
so the `paper` preset is the reference network and smaller presets are the same network,
narrower. Spatial sizes for a 50x50 input, checked in tests:

    state encoder  50 -conv,pool3/2-> 24 -> 11 -> 5 -conv,conv,pool3/2p1-> 3  (C x 3 x 3)
    state decoder  3 -tconv3/2p1-> 5 -> 9 -tconv3/2p2-> 15 -> 27 -tconv2/2p2-> 50
                   (its FC may write any of the sides 3, 5, 9, 15, 27: decoder_start)
    image branch   50 -pool3/1-> 48 -> 46 -pool3/2-> 22 -> 10 -> 4 -conv,conv,pool3/2p1-> 2
"""

from __future__ import annotations

import torch
from torch import nn

from ropedyn.actions import ACTION_DIM, ACTION_LOW, ACTION_SCALE, IMAGE_SIZE
from ropedyn.config import DECODER_STARTS

# Conv weights and activations are kept channels-last (NHWC): on a CPU it makes max-pooling
# and a whole training step markedly faster than NCHW (docs/studies/first-design.md).
NHWC = torch.channels_last

# (kernel, stride, padding) of the max-pool after each conv; None: no pool after that conv.
STATE_POOLS = ((3, 2, 0), (3, 2, 0), (3, 2, 0), None, (3, 2, 1))
DYNAMICS_POOLS = ((3, 1, 0), (3, 1, 0), (3, 2, 0), (3, 2, 0), (3, 2, 0), None, (3, 2, 1))
# (kernel, stride, padding) of the decoder's transposed convs; the last one outputs 1 channel.
# The map entering DECODER_TCONVS[i] has side DECODER_STARTS[i] (ModelConfig.decoder_start).
DECODER_TCONVS = ((3, 2, 1), (3, 2, 1), (3, 2, 2), (3, 2, 2), (2, 2, 2))


def conv_stack(
    channels: tuple[int, ...], pools: tuple, in_channels: int = 1
) -> tuple[nn.Sequential, int]:
    """3x3 convs (stride 1, padding 1) from in_channels planes, each with ReLU and max-pool.

    Returns the stack and its output's side length for a 50x50 input.
    """
    layers: list[nn.Module] = []
    side, c_in = IMAGE_SIZE, in_channels
    for c_out, pool in zip(channels, pools, strict=True):
        layers.append(nn.Conv2d(c_in, c_out, 3, 1, 1))
        if pool is not None:
            k, s, p = pool
            layers.append(nn.MaxPool2d(k, s, p))
            side = (side + 2 * p - k) // s + 1
        # ReLU after the pool: max-pool and ReLU commute exactly (ReLU is monotone, padding is
        # -inf), and the pooled map is up to 4x smaller, which matters at 50 x 50 on a CPU.
        layers.append(nn.ReLU())
        c_in = c_out
    return nn.Sequential(*layers), side


def action_input_dim(theta_as_trig: bool) -> int:
    """Size of the action as the networks see it: 4, or 5 with theta as (cos, sin)."""
    return ACTION_DIM + 1 if theta_as_trig else ACTION_DIM


class CoordinatePlanes(nn.Module):
    """Masks B x 1 x 50 x 50 -> B x 3 x 50 x 50: the mask, then each pixel's column and row
    scaled to [-1, 1] (ModelConfig.encoder_coords)."""

    def __init__(self) -> None:
        super().__init__()
        ramp = torch.linspace(-1.0, 1.0, IMAGE_SIZE, device="cpu")
        planes = torch.stack([ramp.expand(IMAGE_SIZE, -1), ramp[:, None].expand(-1, IMAGE_SIZE)])
        self.register_buffer("planes", planes[None], persistent=False)  # 1 x 2 x 50 x 50

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        planes = self.planes.to(x.dtype).expand(x.shape[0], -1, -1, -1)
        return torch.cat([x, planes], dim=1)


class StateEncoder(nn.Module):
    """phi_e: mask B x 1 x 50 x 50 -> latent state g, B x p.

    activation 'relu' (the paper's: g >= 0) or 'none' (a linear latent); coords: the
    convs also see CoordinatePlanes."""

    def __init__(
        self,
        channels: tuple[int, ...],
        latent: int,
        activation: str = "relu",
        coords: bool = False,
    ) -> None:
        super().__init__()
        if activation not in ("relu", "none"):
            raise ValueError(f"activation={activation!r}: must be 'relu' or 'none'")
        self.activation = activation
        self.coords = CoordinatePlanes() if coords else None  # no parameters: same state keys
        self.convs, side = conv_stack(channels, STATE_POOLS, 3 if coords else 1)
        self.convs.to(memory_format=NHWC)
        self.fc = nn.Linear(channels[-1] * side * side, latent)  # paper: 1152 -> 80

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        g = self.fc(conv_features(self.convs, self.coords, x))
        return torch.relu(g) if self.activation == "relu" else g


def conv_features(
    convs: nn.Module, coords: CoordinatePlanes | None, x: torch.Tensor
) -> torch.Tensor:
    """convs applied to masks x (with their CoordinatePlanes when given), flattened, B x F.

    flatten follows the logical (c, h, w) order whatever the memory layout, so the features
    are ordered as in the paper's NCHW network."""
    if coords is not None:
        x = coords(x)
    return convs(x.contiguous(memory_format=NHWC)).flatten(1)


class StateDecoder(nn.Module):
    """phi_d: latent g, B x p -> logits B x 1 x 50 x 50 (the paper's Sigmoid is applied by the
    model, so that the loss can use the numerically stable BCE on logits).

    start: side of the map that the FC writes, one of DECODER_STARTS (3: the paper's 80 -> 1152,
    reshaped 128 x 3 x 3). A larger start writes channels[i] x start x start, where start is
    DECODER_STARTS[i], and only the transposed convs from there on run; the widths before i are
    unused (ModelConfig.decoder_start).
    refine > 0: the last transposed conv outputs `refine` channels, and ReLU and a 3x3 conv
    (padding 1) at 50 x 50 draw the logits from them (ModelConfig.decoder_refine)."""

    def __init__(
        self, channels: tuple[int, ...], latent: int, refine: int = 0, start: int = 3
    ) -> None:
        super().__init__()
        if start not in DECODER_STARTS:
            raise ValueError(f"start={start!r}: must be one of {DECODER_STARTS}")
        first = DECODER_STARTS.index(start)
        self.c0, self.side = channels[first], start
        self.fc = nn.Linear(latent, self.c0 * start * start)
        layers: list[nn.Module] = []
        outs = (*channels[1:], refine or 1)
        for i in range(first, len(outs)):
            k, s, p = DECODER_TCONVS[i]
            layers.append(nn.ConvTranspose2d(channels[i], outs[i], k, s, p))
            if i < len(outs) - 1:
                layers.append(nn.ReLU())
        if refine:
            layers += [nn.ReLU(), nn.Conv2d(refine, 1, 3, 1, 1)]
        self.tconvs = nn.Sequential(*layers).to(memory_format=NHWC)

    def forward(self, g: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.fc(g)).view(-1, self.c0, self.side, self.side)
        return self.tconvs(h.contiguous(memory_format=NHWC))


class ActionEncoder(nn.Module):
    """vphi_e: action B x 4 (or B x 5 with theta as cos, sin; see ModelConfig) -> latent
    action a, B x q."""

    def __init__(self, hidden: int, latent: int, in_dim: int = ACTION_DIM) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, latent), nn.ReLU()
        )

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        return self.net(u)


class ActionDecoder(nn.Module):
    """vphi_d: latent action a, B x q -> action B x 4 in canonical units, always in bounds:
    Sigmoid, times [50, 50, 0.14, 2 pi], plus [0, 0, 0.01, 0] (docs/design.md, Actions)."""

    def __init__(self, hidden: int, latent: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(latent, hidden), nn.ReLU(), nn.Linear(hidden, ACTION_DIM)
        )
        self.register_buffer("low", torch.tensor(ACTION_LOW, dtype=torch.float32), persistent=False)
        self.register_buffer(
            "scale", torch.tensor(ACTION_SCALE, dtype=torch.float32), persistent=False
        )

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(a)) * self.scale + self.low


class ImageFeatures(nn.Module):
    """The dynamics model's own image branch: mask B x 1 x 50 x 50 -> features B x F.

    Paper widths give F = 512 x 2 x 2 = 2048."""

    def __init__(self, channels: tuple[int, ...]) -> None:
        super().__init__()
        self.convs, side = conv_stack(channels, DYNAMICS_POOLS)
        self.convs.to(memory_format=NHWC)
        self.out_features = channels[-1] * side * side

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.convs(x.contiguous(memory_format=NHWC)).flatten(1)


def drag_planes(u: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """The drag of canonical actions u (B x 4) as B x 3 x 1 x 1 planes to expand over an image:
    l scaled to [0, 1] over its range, cos theta and sin theta."""
    l_n = (u[:, 2] - ACTION_LOW[2]) / ACTION_SCALE[2]
    planes = torch.stack([l_n, torch.cos(u[:, 3]), torch.sin(u[:, 3])], dim=1)
    return planes.to(dtype)[:, :, None, None]


def mlp(sizes: tuple[int, ...], final_relu: bool) -> nn.Sequential:
    """Linear layers with ReLU between them (and after the last one when final_relu)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or final_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)
