"""Dynamics modules: g(t+1) = K(t) g(t) + L(t) a(t) in three forms (docs/design.md, The method).

Each takes the latent state g (B x p), the latent action a (B x q), the normalised action
u_n (B x 4, in [0, 1]) and, when `needs_image`, the current mask x (B x 1 x 50 x 50), and
returns g(t+1) (B x p). `matrices` returns K (B x p x p) and L (B x p x q) themselves, for
analysis; `forward` may use a cheaper factored product with the same result.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ropedyn.config import ModelConfig
from ropedyn.models.networks import ImageFeatures, action_input_dim, mlp


def shares_one_image(x: torch.Tensor) -> bool:
    """True when the batch x (B x ...) is one image repeated as a view (`expand`: stride 0)."""
    return x.shape[0] > 1 and x.stride(0) == 0


class ImageDynamics(nn.Module):
    """The paper's dynamics model: K = psi_s(x), L = psi_c(x, u), full p x p and p x q
    matrices from a conv branch on the image and a small MLP on the action.

    Paper sizes: 114,966,496 parameters, nearly all in the two 6400 x 6400 layers."""

    needs_image = True

    def __init__(self, cfg: ModelConfig, q: int) -> None:
        super().__init__()
        self.p, self.q = cfg.latent_state, q
        self.features = ImageFeatures(cfg.image_dynamics.channels)
        f, h, ha = self.features.out_features, cfg.head_hidden, cfg.image_dynamics.action_hidden
        self.k_head = mlp((f, h, self.p * self.p), final_relu=cfg.head_output_relu)
        self.action_branch = mlp((action_input_dim(cfg.theta_as_trig), ha, ha), final_relu=True)
        self.l_head = mlp((f + ha, h, self.p * q), final_relu=cfg.head_output_relu)

    def matrices(
        self, g: torch.Tensor, a: torch.Tensor, u_n: torch.Tensor, x: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if x is None:
            raise ValueError("image dynamics need the current mask x to compute K and L")
        if shares_one_image(x):
            # A planner's N candidates from one mask (`expand`, stride 0): K depends on the
            # image only, so the conv branch and K's head run once, not N times.
            f = self.features(x[:1])  # 1 x 2048 with paper widths
            k = self.k_head(f).view(1, self.p, self.p).expand(x.shape[0], -1, -1)
            f = f.expand(x.shape[0], -1)
        else:
            f = self.features(x)  # B x 2048 with paper widths
            k = self.k_head(f).view(-1, self.p, self.p)
        l_ = self.l_head(torch.cat([f, self.action_branch(u_n)], dim=1)).view(-1, self.p, self.q)
        return k, l_

    def forward(
        self, g: torch.Tensor, a: torch.Tensor, u_n: torch.Tensor, x: torch.Tensor | None
    ) -> torch.Tensor:
        k, l_ = self.matrices(g, a, u_n, x)
        return (k @ g.unsqueeze(-1) + l_ @ a.unsqueeze(-1)).squeeze(-1)


class LatentDynamics(nn.Module):
    """Ours (the `default` preset): K and L from the latent state, low rank around a learned
    globally linear model, so that rollouts never leave latent space:

        K(g)    = K0 + U(h) V^T          h   = relu(W_s g)             U: p x r from h
        L(g, a) = L0 + P(h, a) Q^T       h_c = relu(W_c [h, a, u_n])   P: p x r from h_c

    The control trunk sees the action as the networks see it (u_n) beside its latent code a,
    as the paper's psi_c(x, u) sees u: the action autoencoder's reconstruction loss alone
    does not make a carry what the motion needs (docs/studies/copy-baseline.md).

    K0 starts at the identity and L0, U, P at zero, so training starts from "nothing moves"
    (a random L0 sends three-step latent rollouts far off the decoder's range, where the
    prediction loss explodes; docs/studies/copy-baseline.md) and the state-dependent part grows
    only as far as the data asks. The product K g costs p^2 + 2pr instead of building K; a
    step costs about 2 H (p + q + 2 p r) multiply-adds."""

    needs_image = False

    def __init__(self, cfg: ModelConfig, q: int) -> None:
        super().__init__()
        p, r, h = cfg.latent_state, cfg.latent_dynamics.rank, cfg.head_hidden
        self.p, self.q, self.r = p, q, r
        self.k0 = nn.Parameter(identity(p))
        self.l0 = nn.Parameter(torch.zeros(p, q))
        self.v = nn.Parameter(torch.randn(p, r, device="cpu") / math.sqrt(p))  # cpu: see identity
        self.qf = nn.Parameter(torch.randn(q, r, device="cpu") / math.sqrt(q))
        self.state_trunk = mlp((p, h), final_relu=True)
        self.control_trunk = mlp((h + q + action_input_dim(cfg.theta_as_trig), h), final_relu=True)
        self.u_head = nn.Linear(h, p * r)
        self.p_head = nn.Linear(h, p * r)
        for head in (self.u_head, self.p_head):
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)

    def _factors(
        self, g: torch.Tensor, a: torch.Tensor, u_n: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.state_trunk(g)
        hc = self.control_trunk(torch.cat([h, a, u_n], dim=1))
        return self.u_head(h).view(-1, self.p, self.r), self.p_head(hc).view(-1, self.p, self.r)

    def matrices(
        self, g: torch.Tensor, a: torch.Tensor, u_n: torch.Tensor, x: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        u, p = self._factors(g, a, u_n)
        return self.k0 + u @ self.v.T, self.l0 + p @ self.qf.T

    def forward(
        self, g: torch.Tensor, a: torch.Tensor, u_n: torch.Tensor, x: torch.Tensor | None = None
    ) -> torch.Tensor:
        u, p = self._factors(g, a, u_n)
        kg = g @ self.k0.T + (u @ (g @ self.v).unsqueeze(-1)).squeeze(-1)
        la = a @ self.l0.T + (p @ (a @ self.qf).unsqueeze(-1)).squeeze(-1)
        return kg + la


class GlobalDynamics(nn.Module):
    """The globally linear ablation (the paper's): constant learned K (p x p) and L (p x q).

    K starts at the identity and L at zero (ours; the paper does not say): "nothing moves"."""

    needs_image = False

    def __init__(self, cfg: ModelConfig, q: int) -> None:
        super().__init__()
        p = cfg.latent_state
        self.k = nn.Parameter(identity(p))
        self.l = nn.Parameter(torch.zeros(p, q))

    def matrices(
        self, g: torch.Tensor, a: torch.Tensor, u_n: torch.Tensor, x: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        b = g.shape[0]
        return self.k.expand(b, -1, -1), self.l.expand(b, -1, -1)

    def forward(
        self, g: torch.Tensor, a: torch.Tensor, u_n: torch.Tensor, x: torch.Tensor | None = None
    ) -> torch.Tensor:
        return g @ self.k.T + a @ self.l.T


def identity(p: int) -> torch.Tensor:
    """The p x p identity on the current device. Not `torch.eye`, and small tensors computed
    with device="cpu" elsewhere in the constructors: on the meta device, where
    `registry.parameter_count` builds models to count them, such ops run through torch's
    Python decompositions, whose first use imports its compiler stack (seconds per process);
    zeros and a filled diagonal cost nothing."""
    out = torch.zeros(p, p)
    out.diagonal().fill_(1.0)
    return out


DYNAMICS = {"image": ImageDynamics, "latent": LatentDynamics, "global": GlobalDynamics}
