"""Locally linear latent dynamics (Zhang et al., ICRA 2021) and its two ablations.

    g = phi_e(x)                 state encoder            x: B x 1 x 50 x 50 -> g: B x p
    a = vphi_e(u)                action encoder           u: B x 4 -> a: B x q
    g' = K(t) g + L(t) a         dynamics (dynamics.py)
    x' = sigmoid(phi_d(g'))      state decoder            g': B x p -> x': B x 1 x 50 x 50

The models beyond the paper built on it live in their own rooms: `lld-skip`
(`ropedyn.models.lld_skip`) and `lld-warp` (`ropedyn.models.lld_warp`).
`lld` uses the dynamics form the config names ('image': the paper's, K and L from the image;
'latent': ours, low rank from g). `global` swaps in constant K and L. `lld-noact` drops the
action autoencoder: a is the 4-vector the action networks see (normalised u), so L is p x 4.
"""

from __future__ import annotations

import torch

from ropedyn.config import ModelConfig
from ropedyn.models.base import LatentDynamicsModel
from ropedyn.models.dynamics import DYNAMICS
from ropedyn.models.networks import (
    ActionDecoder,
    ActionEncoder,
    StateDecoder,
    StateEncoder,
    action_input_dim,
)
from ropedyn.models.registry import register_model


class LocallyLinearModel(LatentDynamicsModel):
    """State autoencoder + optional action autoencoder + a dynamics module."""

    def __init__(
        self, config: ModelConfig, dynamics: str | None = None, action_autoencoder: bool = True
    ) -> None:
        super().__init__(config)
        self.dynamics_kind = dynamics or config.dynamics
        if self.dynamics_kind not in DYNAMICS:
            raise ValueError(
                f"dynamics={self.dynamics_kind!r}: must be one of {', '.join(DYNAMICS)}"
            )
        p = config.latent_state
        self.state_encoder = StateEncoder(
            config.encoder_channels, p, config.latent_activation, config.encoder_coords
        )
        self.state_decoder = StateDecoder(
            config.decoder_channels, p, config.decoder_refine, config.decoder_start
        )
        self.has_action_autoencoder = action_autoencoder
        if action_autoencoder:
            q = config.latent_action
            in_dim = action_input_dim(config.theta_as_trig)
            self.action_encoder = ActionEncoder(config.action_hidden, q, in_dim)
            self.action_decoder = ActionDecoder(config.action_hidden, q)
        else:
            q = action_input_dim(config.theta_as_trig)
        self.latent_action = q
        self.dynamics = DYNAMICS[self.dynamics_kind](config, q)
        self.supports_latent_rollout = not self.dynamics.needs_image

    def _encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.state_encoder(x)

    def _decode_logits(self, g: torch.Tensor) -> torch.Tensor:
        return self.state_decoder(g)

    def _encode_action(self, u_in: torch.Tensor) -> torch.Tensor:
        return self.action_encoder(u_in) if self.has_action_autoencoder else u_in

    def _decode_action(self, a: torch.Tensor) -> torch.Tensor:
        if self.has_action_autoencoder:
            return self.action_decoder(a)
        return self.action_from_input(a)  # a is the (normalised) action itself

    def _transition(
        self, g: torch.Tensor, a: torch.Tensor, u_in: torch.Tensor, x: torch.Tensor | None
    ) -> torch.Tensor:
        return self.dynamics(g, a, u_in, x)

    def matrices(
        self, g: torch.Tensor, u: torch.Tensor, x: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """K(t) (B x p x p) and L(t) (B x p x q) at latent state g (B x p), action u (B x 4)."""
        u_in = self.action_input(u)
        return self.dynamics.matrices(g, self._encode_action(u_in), u_in, x)


@register_model("lld")
def _build_lld(config: ModelConfig) -> LatentDynamicsModel:
    return LocallyLinearModel(config)


@register_model("global")
def _build_global(config: ModelConfig) -> LatentDynamicsModel:
    return LocallyLinearModel(config, dynamics="global")


@register_model("lld-noact")
def _build_lld_noact(config: ModelConfig) -> LatentDynamicsModel:
    return LocallyLinearModel(config, action_autoencoder=False)
