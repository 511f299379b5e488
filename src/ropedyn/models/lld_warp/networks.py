"""The networks of `lld-warp`: the field that moves x(t) (`DragWarp`), the window of x(t)
around the grasp it may see (`GraspCrop`) and its U-Net (`FieldUNet`)."""

from __future__ import annotations

import torch
from torch import nn

from ropedyn.actions import IMAGE_SIZE
from ropedyn.models.networks import NHWC, drag_planes, mlp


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
    sees the 1-2 px rope there only averaged: taking the true motion near the grasp (and a
    learnt field elsewhere) moves x(t) far closer to x(t + 1) than the learnt field everywhere
    does (`studies/drag_field/field_study.py`, docs/studies/lld-warp-field.md). Here a
    `side` x `side` patch of x(t) centred on the grasp is sampled at full resolution
    (bilinearly, zero outside the image), with planes of each pixel's offset from the grasp
    and of the drag (l, cos and sin theta); four 3x3 convs (dilations 1, 2, 4, 8: 31 px
    across), the context vector added after the second, compute a correction to M at each
    patch pixel. It is weighted by a taper that is 1 up to TAPER px from the patch's edge
    and falls linearly to 0 there, so that the field stays continuous, and read at every
    image pixel by its offset from the grasp. The last 1x1 conv starts at zero: an untrained
    correction adds nothing. It predicted no better than the grid field alone, so the
    `default` preset leaves it off (docs/studies/lld-warp-crop.md)."""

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
    rope's true motion fitted on a 25 grid moves x(t) almost as well as at full resolution,
    `studies/drag_field/field_study.py`). The last 1x1 conv starts at zero, so an untrained
    field copies x(t). What it adds to the grid field: it sees where the rope is, cell by
    cell, so that it can tell the rope the drag pulls from rope beside it. It did no better
    than the grid field, so the `default` preset leaves it off
    (docs/studies/lld-warp-field.md)."""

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
        self.to(memory_format=NHWC)  # a faster training step on a CPU than NCHW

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
