"""The `lld-warp` model: `lld`'s autoencoders and dynamics, x(t) moved to predict x(t+1)."""

from __future__ import annotations

from typing import Any

import torch

from ropedyn.actions import check_action_tensor as check_actions
from ropedyn.config import ModelConfig
from ropedyn.masks import check_masks
from ropedyn.models.base import MODES
from ropedyn.models.lld import LocallyLinearModel
from ropedyn.models.lld_warp.losses import blurred_error, motion_error
from ropedyn.models.lld_warp.networks import DragWarp
from ropedyn.models.networks import action_input_dim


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
    a much smaller EPS the summed BCE's pull on a confident wrong pixel (1 / EPS) drowns the
    blurred term, and a field started at zero learns to smear a line instead of moving it."""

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
    def extra_targets(self) -> tuple[str, ...]:  # type: ignore[override]
        """'motion', the rope's true motion, when the field learns from it (flow_weight > 0)."""
        return ("motion",) if self.config.lld_warp.flow_weight > 0 else ()

    def targets_for(self, stage: str) -> tuple[str, ...]:
        return () if stage == "autoencoder" else self.extra_targets  # the field is dynamics'

    def check_data(self, data: Any) -> None:
        """The true motion comes from a simulated file's centrelines and camera."""
        from ropedyn.data.flow import has_centrelines

        if self.extra_targets and not has_centrelines(data):
            raise ValueError(
                "lld_warp.flow_weight > 0 learns the field from the rope's true motion, which "
                "needs a simulated file (centrelines and camera); for this data set "
                "model_config.lld_warp.flow_weight to 0"
            )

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
        which blurs a thin rope a little each time, until some predictions ten steps ahead
        are empty (docs/studies/lld-warp.md). The first step is `step` exactly. 'image'
        encodes each step's prediction again for the next latent state and field; 'latent'
        carries the latent state forward (the field still sees the last predicted mask)."""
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
        targets: dict[str, torch.Tensor],
    ) -> dict[str, torch.Tensor]:
        w, terms = self.config.lld_warp, {}
        motion = targets.get("motion")
        if w.smooth_weight > 0:
            error = blurred_error(torch.sigmoid(logits), x_next, w.smooth_sigma)
            terms["pred_smooth"] = w.smooth_weight * error
        if motion is not None and w.flow_weight > 0:
            flows = torch.stack(extras, dim=1)  # B x k x 2 x 50 x 50
            terms["pred_motion"] = w.flow_weight * motion_error(flows, motion, x_next)
        return terms
