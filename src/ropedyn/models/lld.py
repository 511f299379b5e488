"""Locally linear latent dynamics (Zhang et al., ICRA 2021) and its two ablations.

    g = phi_e(x)                 state encoder            x: B x 1 x 50 x 50 -> g: B x p
    a = vphi_e(u)                action encoder           u: B x 4 -> a: B x q
    g' = K(t) g + L(t) a         dynamics (dynamics.py)
    x' = sigmoid(phi_d(g'))      state decoder            g': B x p -> x': B x 1 x 50 x 50

`lld-skip` (beyond the paper) draws the next mask from g' and the mask now (x(t)); `lld-warp`
(beyond the paper) moves x(t) along a field computed from g' and the action.
`lld` uses the dynamics form the config names ('image': the paper's, K and L from the image;
'latent': ours, low rank from g). `global` swaps in constant K and L. `lld-noact` drops the
action autoencoder: a is the 4-vector the action networks see (normalised u), so L is p x 4.
"""

from __future__ import annotations

import torch

from ropedyn.actions import check_action_tensor as check_actions
from ropedyn.config import ModelConfig
from ropedyn.masks import check_masks
from ropedyn.models.base import MODES, LatentDynamicsModel
from ropedyn.models.dynamics import DYNAMICS
from ropedyn.models.losses import blurred_error, motion_error
from ropedyn.models.networks import (
    ActionDecoder,
    ActionEncoder,
    DragWarp,
    MaskRefiner,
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


class LocallyLinearWarpModel(LocallyLinearModel):
    """`lld` whose next mask is the mask now, moved along a field linear in the drag.

    The autoencoders and the dynamics are `lld`'s, trained the same way (the plain decoder's
    image loss of g(t+1) keeps the predicted state decodable); a `DragWarp`, trained with the
    dynamics, moves x(t) along a field computed from the predicted latent state and the action.
    Beyond the paper (its decoder sees only g): most of the rope does not move in one action and
    the rest moves smoothly, so moving the pixels keeps the rope as sharp as the mask it starts
    from, which an 80-number latent redraws only roughly. Reconstruction (decode(encode(x)))
    is the plain decoder's."""

    decoder_sees_previous_mask = True
    DYNAMICS_PARTS = ("dynamics", "warp")
    EPS = 0.01
    """Probabilities are squeezed into [EPS, 1 - EPS] before their logits are taken (an affine
    map, not a clamp: a clamp would pass no gradient from the 0 and 1 of a binary x(t)). With
    1e-4 the summed BCE's pull on a confident wrong pixel (1 / EPS) drowned the blurred term,
    and a field started at zero learned to smear a line instead of moving it."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__(config)
        w = config.lld_warp
        in_dim = action_input_dim(config.theta_as_trig)
        self.warp = DragWarp(
            config.latent_state,
            in_dim,
            w.hidden,
            w.grid,
            w.mask_channels,
            w.unet_channels,
            w.crop,
            w.crop_channels,
        )

    @property
    def uses_motion_targets(self) -> bool:  # type: ignore[override]
        return self.config.lld_warp.flow_weight > 0

    def _predict_logits(
        self, g_next: torch.Tensor, x_prev: torch.Tensor, u: torch.Tensor
    ) -> torch.Tensor:
        return self._predict_step(g_next, x_prev, u)[0]

    def _predict_step(
        self, g_next: torch.Tensor, x_prev: torch.Tensor, u: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The next mask's logits and the field that moved x(t) (B x 2 x 50 x 50 pixels)."""
        flow = self.warp.flow(self._context_state(g_next), self.action_input(u), u, x_prev)
        return torch.logit(self._squeeze(self.warp.move(x_prev, flow))), flow

    def field(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """The field that `step` moves x (B x 1 x 50 x 50) along for actions u (B x 4):
        B x 2 x 50 x 50 pixels (column, row); pixel p of the prediction takes x at p - field(p)."""
        x = check_masks(x, "x", 1)
        g_next = self.transition(self._encode(x), u, x)
        return self._predict_step(g_next, x, u)[1]

    def _context_state(self, g_next: torch.Tensor) -> torch.Tensor:
        """The predicted latent state as the field sees it (`lld_warp.detach_context`)."""
        return g_next.detach() if self.config.lld_warp.detach_context else g_next

    def _squeeze(self, moved: torch.Tensor) -> torch.Tensor:
        return self.EPS + (1 - 2 * self.EPS) * moved

    def rollout(self, x0: torch.Tensor, u: torch.Tensor, mode: str = "image") -> torch.Tensor:
        """As `LatentDynamicsModel.rollout`, but over several steps the fields are composed
        and x(0) itself is sampled once per step, at where each pixel's rope came from.

        Moving each step's own soft prediction again resamples it bilinearly every step,
        which blurs a thin rope a little each time (ten steps ahead, image mode: 2.6% of the
        held-out predictions came out empty; docs/models.md, "`lld-warp`"). The first step is
        `step` exactly. 'image' encodes each step's prediction again for the next latent
        state and field; 'latent' carries the latent state forward (the field still sees the
        last predicted mask)."""
        x0 = check_masks(x0, "x0", 1)
        u = check_actions(u, "u", 2)
        if mode not in MODES:
            raise ValueError(f"mode={mode!r}: must be one of {', '.join(MODES)}")
        u_in = self.action_input(u)
        g, x, out = self._encode(x0), x0, []
        back = torch.zeros(x0.shape[0], 2, *x0.shape[-2:], dtype=x0.dtype, device=x0.device)
        for t in range(u.shape[1]):
            if mode == "image" and t > 0:
                g = self._encode(x)
            g = self._transition(g, self._encode_action(u_in[:, t]), u_in[:, t], x)
            flow = self.warp.flow(self._context_state(g), u_in[:, t], u[:, t], x)
            # pixel p came from q = p - flow(p) one step back, and q from q + back(q) in x(0)
            back = self.warp.move(back, flow) - flow
            x = self._squeeze(self.warp.move(x0, -back))
            out.append(x)
        return torch.stack(out, dim=1)

    def _extra_prediction_terms(
        self,
        logits: torch.Tensor,
        x_next: torch.Tensor,
        extras: list,
        motion: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        w, terms = self.config.lld_warp, {}
        if w.smooth_weight > 0:
            error = blurred_error(torch.sigmoid(logits), x_next, w.smooth_sigma)
            terms["pred_smooth"] = w.smooth_weight * error
        if motion is not None and w.flow_weight > 0:
            flows = torch.stack(extras, dim=1)  # B x k x 2 x 50 x 50
            terms["pred_motion"] = w.flow_weight * motion_error(flows, motion, x_next)
        return terms


@register_model("lld")
def _build_lld(config: ModelConfig) -> LatentDynamicsModel:
    return LocallyLinearModel(config)


@register_model("global")
def _build_global(config: ModelConfig) -> LatentDynamicsModel:
    return LocallyLinearModel(config, dynamics="global")


@register_model("lld-noact")
def _build_lld_noact(config: ModelConfig) -> LatentDynamicsModel:
    return LocallyLinearModel(config, action_autoencoder=False)


@register_model("lld-skip")
def _build_lld_skip(config: ModelConfig) -> LatentDynamicsModel:
    return LocallyLinearSkipModel(config)


@register_model("lld-warp")
def _build_lld_warp(config: ModelConfig) -> LatentDynamicsModel:
    return LocallyLinearWarpModel(config)
