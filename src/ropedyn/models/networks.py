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

# Conv weights and activations are kept channels-last (NHWC): on a CPU this made max-pooling
# about 3x and a whole training step about 2x faster than NCHW (docs/models.md).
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


class DragWarp(nn.Module):
    """The next mask as the mask now moved along a field linear in the drag (`lld-warp`).

    Output pixel p takes x(t) at p - M(p) d: d = l (cos theta, sin theta) is the drag in metres
    on the table, M(p) a 2 x 2 matrix in pixels per metre (the camera's local scale times how
    much of the drag reaches that part of the rope). M is computed on a `grid` x `grid` grid of
    locations by an MLP of each location's offset from the grasp point, its place in the image
    and its distance from the grasp, conditioned on a context vector of the predicted latent
    state and the action; it is upsampled bilinearly to 50 x 50, and x(t) is sampled
    bilinearly there (zero outside the image).

    Linear in d, so what short drags (a pixel or less, where the sampled mask's gradient still
    sees the rope) teach carries over to long ones (up to about 11 px). The last layer starts
    at zero: an untrained field copies x(t). A warp keeps the rope as thin and sharp as x(t)
    is, which an 80-number bottleneck redraws only roughly; it cannot add rope that x(t) lacks.
    Returns probabilities B x 1 x 50 x 50."""

    def __init__(
        self,
        latent: int,
        action_in: int,
        hidden: int,
        grid: int,
        mask_channels: int = 0,
        unet_channels: int = 0,
        crop: int = 0,
        crop_channels: int = 8,
    ) -> None:
        super().__init__()
        self.grid = grid
        self.context = mlp((latent + action_in, hidden, hidden), final_relu=False)
        self.register_buffer("pixels", self.pixel_grid(), False)  # 1 x 2 x 50 x 50
        # With crop, a full-resolution net adds to M around the grasp (GraspCrop).
        self.crop = GraspCrop(crop, crop_channels, hidden) if crop else None
        # With unet_channels the field is a U-Net's output at every pixel instead (FieldUNet),
        # and the grid's networks below are not built.
        self.unet: FieldUNet | None = None
        self.mask_features: nn.Module | None = None  # built below with mask_channels
        if unet_channels:
            self.unet = FieldUNet(unet_channels, hidden)
            return
        self.place = nn.Linear(5, hidden)
        # With mask_channels, each location also sees x(t) around it: 3x3 convs (dilations
        # 1, 2, 4: 15 grid cells across) on x(t) averaged down to the grid, so that the field
        # can tell the rope near the grasp, which the drag pulls, from rope further along.
        if mask_channels:
            layers: list[nn.Module] = []
            c_in = 1
            for dilation in (1, 2, 4):
                conv = nn.Conv2d(c_in, mask_channels, 3, 1, dilation, dilation=dilation)
                layers += [conv, nn.ReLU()]
                c_in = mask_channels
            layers.append(nn.Conv2d(mask_channels, hidden, 1))
            self.mask_features = nn.Sequential(*layers)
        last = nn.Linear(hidden, 4)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.field = nn.Sequential(nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), last)
        side = IMAGE_SIZE / grid
        centres = (
            torch.arange(grid, dtype=torch.float32, device="cpu") + 0.5
        ) * side  # pixel coordinates
        cols, rows = centres[None, :].expand(grid, grid), centres[:, None].expand(grid, grid)
        self.register_buffer("places", torch.stack([cols, rows], -1).reshape(-1, 2), False)

    SCALE = 50.0
    """M's unit: the network's outputs times SCALE pixels per metre (the camera has 31-73)."""

    def matrices(
        self,
        g_next: torch.Tensor,
        u_in: torch.Tensor,
        u: torch.Tensor,
        x_prev: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """M at every pixel, B x 4 x 50 x 50 (rows of M: [m_xx, m_xy, m_yx, m_yy]): the grid's
        or the U-Net's, plus the patch's correction near the grasp with `crop`; x_prev
        (B x 1 x 50 x 50) is needed when the field sees the mask."""
        parts = (self.unet, self.mask_features, self.crop)
        if any(part is not None for part in parts) and x_prev is None:
            raise ValueError("this drag field sees the mask: pass x_prev")
        context = self.context(torch.cat([g_next, u_in], -1))
        if self.unet is not None:
            m = self.unet(x_prev, self.pixels, u, context)
        else:
            m = self._grid_matrices(context, u, x_prev)
        if self.crop is not None:
            m = m + self.crop(x_prev, self.pixels, u, context)
        return m * self.SCALE

    def _grid_matrices(
        self, context: torch.Tensor, u: torch.Tensor, x_prev: torch.Tensor | None
    ) -> torch.Tensor:
        """The grid field's M (SCALE units), upsampled to B x 4 x 50 x 50."""
        b = u.shape[0]
        rel = (self.places[None] - u[:, None, :2]) / IMAGE_SIZE  # B x G^2 x 2
        where = (self.places / IMAGE_SIZE - 0.5)[None].expand(b, -1, -1)
        dist = rel.norm(dim=-1, keepdim=True)
        h = self.place(torch.cat([rel, where, dist], -1)) + context[:, None, :]
        if self.mask_features is not None:
            pooled = nn.functional.adaptive_avg_pool2d(x_prev, self.grid)
            h = h + self.mask_features(pooled).flatten(2).transpose(1, 2)  # B x G^2 x hidden
        m = self.field(h).transpose(1, 2).reshape(b, 4, self.grid, self.grid)
        if self.grid == IMAGE_SIZE:
            return m
        return nn.functional.interpolate(
            m, size=(IMAGE_SIZE, IMAGE_SIZE), mode="bilinear", align_corners=False
        )

    def flow(
        self, g_next: torch.Tensor, u_in: torch.Tensor, u: torch.Tensor, x_prev: torch.Tensor
    ) -> torch.Tensor:
        """The displacement M(p) d at every pixel, B x 2 x 50 x 50 in pixels (column, row)."""
        m = self.matrices(g_next, u_in, u, x_prev)
        d = torch.stack([u[:, 2] * torch.cos(u[:, 3]), u[:, 2] * torch.sin(u[:, 3])], -1)
        d = d.to(m.dtype)[:, :, None, None]  # B x 2 x 1 x 1, metres
        return torch.cat(
            [
                m[:, 0:1] * d[:, 0:1] + m[:, 1:2] * d[:, 1:2],
                m[:, 2:3] * d[:, 0:1] + m[:, 3:4] * d[:, 1:2],
            ],
            dim=1,
        )

    @staticmethod
    def pixel_grid(size: int = IMAGE_SIZE) -> torch.Tensor:
        """Every pixel's centre (column, row; at .5), 1 x 2 x size x size float32."""
        pixel = torch.arange(size, dtype=torch.float32, device="cpu") + 0.5
        cols, rows = pixel[None, :].expand(size, size), pixel[:, None].expand(size, size)
        return torch.stack([cols, rows], 0)[None]

    @staticmethod
    def sample(image: torch.Tensor, at: torch.Tensor) -> torch.Tensor:
        """`image` (B x C x 50 x 50) sampled bilinearly at pixel coordinates `at` (B x 2 x 50 x
        50, column and row; pixel centres at .5), zero outside the image."""
        grid = (at / IMAGE_SIZE * 2 - 1).permute(0, 2, 3, 1)  # grid_sample's [-1, 1]
        return nn.functional.grid_sample(
            image, grid, mode="bilinear", padding_mode="zeros", align_corners=False
        )

    def forward(
        self, g_next: torch.Tensor, u_in: torch.Tensor, u: torch.Tensor, x_prev: torch.Tensor
    ) -> torch.Tensor:
        """g_next: B x p, u_in: the action as the networks see it, u: B x 4 canonical,
        x_prev: B x 1 x 50 x 50 probabilities -> B x 1 x 50 x 50 probabilities."""
        return self.move(x_prev, self.flow(g_next, u_in, u, x_prev))

    def move(self, image: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
        """`image` moved along `flow` (B x 2 x 50 x 50 pixels): pixel p takes it at p - flow(p)."""
        return self.sample(image, self.pixels - flow)


class GraspCrop(nn.Module):
    """A correction to `DragWarp`'s M near the grasp, from x(t) at full resolution (`crop`).

    The rope's motion changes fastest near the grasp, and a field on a 13 grid (4 px cells)
    sees the 1-2 px rope there only averaged: taking the true motion within 10 px of the grasp
    (and a learnt field elsewhere) moves x(t) to IoU 0.598 one step ahead, against 0.380 for
    the learnt field everywhere (both cut at 0.5; `studies/drag_field/field_study.py`,
    docs/models.md). Here a `side` x `side` patch of x(t) centred on the grasp is sampled at
    full resolution (bilinearly, zero outside the image), with planes of each pixel's offset
    from the grasp and of the drag (l, cos and sin theta); four 3x3 convs (dilations 1, 2, 4,
    8: 31 px across), the context vector added after the second, compute a correction to M at
    each patch pixel. It is weighted by a taper that is 1 up to TAPER px from the patch's edge
    and falls linearly to 0 there, so that the field stays continuous, and read at every
    image pixel by its offset from the grasp. The last 1x1 conv starts at zero: an untrained
    correction adds nothing. With a 32 px patch and 8 channels, at the dynamics' constant rate,
    its training loss stalled from the sixth epoch and it predicted no better than the grid
    field alone (docs/models.md, "`lld-warp`: a second seed, and a full-resolution field")."""

    TAPER = 4.0
    IN_PLANES = 6

    def __init__(self, side: int, channels: int, context: int) -> None:
        super().__init__()
        self.side = side
        offset = torch.arange(side, dtype=torch.float32, device="cpu") - side / 2 + 0.5
        cols, rows = offset[None, :].expand(side, side), offset[:, None].expand(side, side)
        self.register_buffer("offsets", torch.stack([cols, rows], 0)[None], False)  # 1x2xSxS
        ramp = ((side / 2 - offset.abs()) / self.TAPER).clamp(max=1.0)
        self.register_buffer("taper", (ramp[:, None] * ramp[None, :])[None, None], False)
        c = channels
        self.first = nn.Sequential(
            nn.Conv2d(self.IN_PLANES, c, 3, 1, 1), nn.ReLU(), nn.Conv2d(c, c, 3, 1, 2, 2)
        )
        self.context = nn.Linear(context, c)
        self.second = nn.Sequential(
            nn.ReLU(), nn.Conv2d(c, c, 3, 1, 4, 4), nn.ReLU(), nn.Conv2d(c, c, 3, 1, 8, 8)
        )
        self.out = nn.Sequential(nn.ReLU(), nn.Conv2d(c, 4, 1))
        nn.init.zeros_(self.out[-1].weight)
        nn.init.zeros_(self.out[-1].bias)
        self.to(memory_format=NHWC)

    def forward(
        self, x: torch.Tensor, pixels: torch.Tensor, u: torch.Tensor, context: torch.Tensor
    ) -> torch.Tensor:
        """x: B x 1 x 50 x 50, pixels: 1 x 2 x 50 x 50 (`DragWarp.pixel_grid`), u: B x 4
        canonical, context: B x hidden -> the correction to M, B x 4 x 50 x 50 (SCALE units;
        zero beyond the patch)."""
        b, side = x.shape[0], self.side
        grasp = u[:, :2, None, None].to(x.dtype)
        patch = DragWarp.sample(x, grasp + self.offsets)  # B x 1 x S x S
        planes = torch.cat(
            [
                patch,
                (self.offsets / side).expand(b, -1, -1, -1),
                drag_planes(u, x.dtype).expand(b, 3, side, side),
            ],
            1,
        )
        h = self.first(planes.contiguous(memory_format=NHWC))
        h = self.second(h + self.context(context)[:, :, None, None])
        m = self.out(h) * self.taper  # B x 4 x S x S
        at = (pixels - grasp + side / 2) / side * 2 - 1  # the patch's [-1, 1] at every pixel
        return nn.functional.grid_sample(
            m, at.permute(0, 2, 3, 1), mode="bilinear", padding_mode="zeros", align_corners=False
        )


class FieldUNet(nn.Module):
    """`DragWarp`'s matrices M at every pixel from x(t) (`unet_channels`).

    Input planes, averaged down to 25 x 25 (2 px cells): x(t), each cell's offset from the grasp
    and its distance from it, and its place in the image. Three levels (25, 13, 7 cells; c, 2c
    and 4c channels, two 3x3 convs each) see about the whole image; the context vector (the
    predicted latent state and the action) is added at the lowest level; skip connections
    bring the finer levels back, and the 25 x 25 output is upsampled bilinearly to 50 (the
    rope's true motion fitted on a 25 grid moves x(t) to IoU 0.684 against 0.688 at full
    resolution, `studies/drag_field/field_study.py`). The last 1x1 conv starts at zero, so an
    untrained field copies x(t). What it adds to the grid field: it sees where the rope is,
    cell by cell, so that it can tell the rope the drag pulls from rope beside it. In 8
    epochs it did no better than the grid field (docs/models.md, "`lld-warp`: where the
    field errs")."""

    IN_PLANES = 6

    def __init__(self, channels: int, context: int) -> None:
        super().__init__()
        c = channels

        def block(c_in: int, c_out: int) -> nn.Sequential:
            first, second = nn.Conv2d(c_in, c_out, 3, 1, 1), nn.Conv2d(c_out, c_out, 3, 1, 1)
            return nn.Sequential(first, nn.ReLU(), second, nn.ReLU())

        self.down1 = block(self.IN_PLANES, c)
        self.down2 = block(c, 2 * c)
        self.bottom = block(2 * c, 4 * c)
        self.context = nn.Linear(context, 4 * c)
        self.bottom_after = block(4 * c, 4 * c)
        self.up2 = block(4 * c + 2 * c, 2 * c)
        self.up1 = block(2 * c + c, c)
        self.out = nn.Conv2d(c, 4, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)
        self.to(memory_format=NHWC)  # 1.4-1.9 times faster a training step on a CPU than NCHW

    def forward(
        self, x: torch.Tensor, pixels: torch.Tensor, u: torch.Tensor, context: torch.Tensor
    ) -> torch.Tensor:
        """x: B x 1 x 50 x 50, pixels: 1 x 2 x 50 x 50 (`DragWarp.pixel_grid`), u: B x 4
        canonical, context: B x hidden -> M, B x 4 x 50 x 50 (in DragWarp.SCALE units)."""
        b, size = x.shape[0], x.shape[-1]
        rel = (pixels - u[:, :2, None, None]) / size  # B x 2 x H x W
        where = (pixels / size - 0.5).expand(b, -1, -1, -1)
        planes = torch.cat([x, rel, rel.norm(dim=1, keepdim=True), where], 1)
        planes = nn.functional.avg_pool2d(planes, 2, ceil_mode=True)
        f1 = self.down1(planes.contiguous(memory_format=NHWC))  # 25
        f2 = self.down2(nn.functional.max_pool2d(f1, 2, ceil_mode=True))  # 13
        f3 = self.bottom(nn.functional.max_pool2d(f2, 2, ceil_mode=True))  # 7
        f3 = self.bottom_after(f3 + self.context(context)[:, :, None, None])
        up = nn.functional.interpolate(f3, size=f2.shape[-2:], mode="bilinear")
        f2 = self.up2(torch.cat([up, f2], 1))
        up = nn.functional.interpolate(f2, size=f1.shape[-2:], mode="bilinear")
        m = self.out(self.up1(torch.cat([up, f1], 1)))
        return nn.functional.interpolate(m, size=(size, size), mode="bilinear")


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
