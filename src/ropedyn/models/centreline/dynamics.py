"""(centreline, action) -> next centreline, by a network along the rope.

The action is made physical first: the grasp pixel is back-projected onto the table and the drag
is the displacement l (cos theta, sin theta). The network then works in the drag's own frame
(the grasp at the origin, the drag along +x), so that what it learns holds wherever on the table
and in whichever direction the rope is dragged; it predicts every vertex's displacement, scaled
by l, and the result is turned back. The table has no preferred side and the rope no preferred
end: in evaluation the prediction is averaged over the mirror image of the drag frame and over
the reversed vertex order, so the model is exactly equivariant to both; in training each sample
sees one of the four at random (a quarter of the cost, the same symmetry taught).

Networks (`CentrelineConfig.network`), each B x V x F features -> B x V x 2:
- `conv`: dilated 1-D convolutions along the rope, each block adding a feature pooled over the
  whole rope (so every vertex knows where the grasp is on the rope);
- `transformer`: self-attention over the vertices, with a learned embedding of each index;
- `mlp`: the flattened rope through fully connected layers.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ropedyn.config import CentrelineConfig

POSITION_SCALE = 0.1
"""Metres per unit of the networks' position inputs."""
FEATURES = 8
"""Per vertex: position (2) and distance in the drag frame, drag length, tangent (2), how far
along the rope from its nearer end, and how near the grasp (a soft nearest-vertex weight)."""


class RopeConv(nn.Module):
    """A 3-tap convolution along the rope with dilation d (zero beyond the ends), as one
    matrix product of each vertex's and its two neighbours' features: it runs as fast under
    every CPU kernel choice (the planner's native kernels have no fast dilated conv)."""

    def __init__(self, width: int, dilation: int) -> None:
        super().__init__()
        self.d = dilation
        self.linear = nn.Linear(3 * width, width)

    def forward(self, h: Tensor) -> Tensor:  # B x V x H
        d = self.d
        pad = h.new_zeros(h.shape[0], d, h.shape[2])
        padded = torch.cat([pad, h, pad], dim=1)
        taps = torch.cat([padded[:, : -2 * d], h, padded[:, 2 * d :]], dim=-1)
        return self.linear(taps)


class ConvNet(nn.Module):
    def __init__(self, config: CentrelineConfig) -> None:
        super().__init__()
        h = config.hidden
        self.embed = nn.Linear(FEATURES, h)
        self.blocks = nn.ModuleList()
        self.globals = nn.ModuleList()
        for i in range(config.layers):
            conv = RopeConv(h, 2 ** (i % 3))
            self.blocks.append(nn.Sequential(nn.GELU(), conv, nn.GELU(), nn.Linear(h, h)))
            self.globals.append(nn.Linear(h, h))
        self.out = nn.Linear(h, 2)

    def forward(self, feats: Tensor) -> Tensor:
        h = self.embed(feats)  # B x V x H
        for block, pool in zip(self.blocks, self.globals, strict=True):
            h = h + block(h) + pool(h.amax(dim=1))[:, None, :]
        return self.out(h)


class TransformerNet(nn.Module):
    def __init__(self, config: CentrelineConfig) -> None:
        super().__init__()
        h = config.hidden
        self.embed = nn.Linear(FEATURES, h)
        self.index = nn.Parameter(torch.zeros(config.n_vertices, h))
        layer = nn.TransformerEncoderLayer(
            h, nhead=4, dim_feedforward=2 * h, dropout=0.0, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, config.layers, enable_nested_tensor=False)
        self.out = nn.Linear(h, 2)

    def forward(self, feats: Tensor) -> Tensor:
        return self.out(self.encoder(self.embed(feats) + self.index))


class MLPNet(nn.Module):
    def __init__(self, config: CentrelineConfig) -> None:
        super().__init__()
        v, h = config.n_vertices, 8 * config.hidden
        layers: list[nn.Module] = [nn.Flatten(), nn.Linear(v * FEATURES, h), nn.GELU()]
        for _ in range(config.layers - 1):
            layers += [nn.Linear(h, h), nn.GELU()]
        layers.append(nn.Linear(h, 2 * v))
        self.net = nn.Sequential(*layers)
        self.n_vertices = v

    def forward(self, feats: Tensor) -> Tensor:
        return self.net(feats).view(-1, self.n_vertices, 2)


NETWORKS = {"conv": ConvNet, "transformer": TransformerNet, "mlp": MLPNet}


class RopeDynamics(nn.Module):
    """Next centrelines (B, V, 2) from centrelines (B, V, 2), grasp points on the table (B, 2),
    drag lengths l (B,) and directions theta (B,), all in metres and radians.

    Training draws one element of the symmetry group (mirror across the drag, reversed vertex
    order) per sample; inference averages the first `copies` of the four symmetric copies (as
    is, mirrored, reversed, both), each costing one pass of the network."""

    copies: int = 4
    """Symmetric copies averaged at inference: 4 (all), 2 (as is and mirrored) or 1."""

    def __init__(self, config: CentrelineConfig) -> None:
        super().__init__()
        self.net = NETWORKS[config.network](config)
        v = config.n_vertices
        along = torch.arange(v, dtype=torch.float32, device="cpu")
        self.register_buffer(
            "end_distance", torch.minimum(along, v - 1 - along) / ((v - 1) / 2), False
        )
        self.spacing = config.rope_length / (v - 1)

    def forward(self, lines: Tensor, grasp: Tensor, length: Tensor, theta: Tensor) -> Tensor:
        c, s = torch.cos(theta), torch.sin(theta)
        rot = torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], dim=-2)  # B x 2 x 2
        local = (lines - grasp[:, None]) @ rot.transpose(1, 2)  # world -> drag frame
        mirror = torch.tensor([1.0, -1.0], device=lines.device, dtype=lines.dtype)
        if self.training:  # one random element of the symmetry group per sample
            flip = torch.rand(lines.shape[0], device=lines.device) < 0.5
            side = torch.where(torch.rand(lines.shape[0], device=lines.device) < 0.5, -1.0, 1.0)
            sign = torch.stack([torch.ones_like(side), side], -1)[:, None].to(lines.dtype)
            local = torch.where(flip[:, None, None], local.flip(1), local) * sign
            moved = self.net(self._features(local, length)) * length[:, None, None] * sign
            delta_local = torch.where(flip[:, None, None], moved.flip(1), moved)
            return lines + delta_local @ rot
        if self.copies not in (1, 2, 4):
            raise ValueError(f"copies must be 1, 2 or 4, got {self.copies}")
        b, n = lines.shape[0], self.copies
        # the average over the symmetric copies: as is, mirrored, reversed, both
        variants = [local, local * mirror, local.flip(1), local.flip(1) * mirror][:n]
        lengths = length.repeat(n)
        moved = self.net(self._features(torch.cat(variants), lengths)) * lengths[:, None, None]
        undo = (
            lambda p: p,
            lambda p: p * mirror,
            lambda p: p.flip(1),
            lambda p: (p * mirror).flip(1),
        )
        delta_local = sum(f(p) for f, p in zip(undo, moved.split(b), strict=False)) / n
        return lines + delta_local @ rot  # drag frame -> world

    def _features(self, local: Tensor, length: Tensor) -> Tensor:
        b, v, _ = local.shape
        dist = local.norm(dim=-1, keepdim=True)
        tangent = torch.zeros_like(local)
        tangent[:, 1:-1] = (local[:, 2:] - local[:, :-2]) / 2
        tangent[:, 0], tangent[:, -1] = local[:, 1] - local[:, 0], local[:, -1] - local[:, -2]
        tangent = tangent / self.spacing
        near = torch.softmax(-dist[..., 0] / 0.01, dim=1)[..., None]
        return torch.cat(
            [
                local / POSITION_SCALE,
                dist / POSITION_SCALE,
                (length / 0.15)[:, None, None].expand(b, v, 1),
                tangent,
                self.end_distance[None, :, None].expand(b, v, 1),
                near * v,
            ],
            dim=-1,
        )
