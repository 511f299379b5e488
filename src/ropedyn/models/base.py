"""The one interface every model implements: encode, decode, step, rollout, loss.

Training, prediction, evaluation and planning are written against `LatentDynamicsModel` only.
A subclass provides five unchecked hooks (`_encode`, `_decode_logits`, `_encode_action`,
`_decode_action`, `_transition`); the public methods check their inputs once and call them.
Models take actions in canonical units (x, y, l, theta) and, when the config says so, feed the
action networks (u - ACTION_LOW) / ACTION_SCALE, a per-component affine map to [0, 1].
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from ropedyn.actions import ACTION_DIM, ACTION_LOW, ACTION_SCALE
from ropedyn.actions import check_action_tensor as check_actions
from ropedyn.config import ModelConfig
from ropedyn.masks import MASK_SHAPE, check_masks
from ropedyn.models.losses import action_loss, dynamics_loss, image_loss

STAGES = ("autoencoder", "dynamics", "joint")
MODES = ("image", "latent")
"""Rollout modes of `LatentDynamicsModel.rollout`, the paper's ('image') first."""


def check_windows(masks: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Training windows: masks B x (k+1) x 1 x 50 x 50 and actions B x k x 4, k >= 1."""
    masks = check_masks(masks, "masks", 2)
    actions = check_actions(actions, "actions", 2)
    b, k1 = masks.shape[:2]
    if actions.shape[:2] != (b, k1 - 1) or k1 < 2:
        raise ValueError(
            f"masks B x (k+1) x 1 x 50 x 50 and actions B x k x 4 disagree: "
            f"{tuple(masks.shape)} and {tuple(actions.shape)}"
        )
    return masks, actions


class LatentDynamicsModel(nn.Module):
    """Base class. Shapes: masks B x 1 x 50 x 50 (probabilities or 0/1), latent states B x p,
    actions B x 4 (canonical), latent actions B x q; rollouts add a horizon axis H."""

    supports_latent_rollout = True
    """True when `_transition` needs no image, so latent rollouts never decode."""
    accepts_cached_latents = True
    """Whether `loss` takes `latents` in the dynamics stage (a deterministic frozen encoder)."""
    has_action_autoencoder = True
    AUTOENCODER_PARTS = ("state_encoder", "state_decoder", "action_encoder", "action_decoder")
    DYNAMICS_PARTS = ("dynamics",)

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.latent_state = config.latent_state
        low = torch.tensor(ACTION_LOW, dtype=torch.float32)
        self.register_buffer("action_low", low, persistent=False)
        scale = torch.tensor(ACTION_SCALE, dtype=torch.float32)
        self.register_buffer("action_scale", scale, persistent=False)

    # -- hooks: no input checks, B x ... tensors -----------------------------------------
    def _encode(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _image_loss(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """The configured image loss (kind, Dice weight, rope-pixel weight) of logits
        against target masks, summed (`losses.image_loss`)."""
        cfg = self.config
        return image_loss(logits, target, cfg.image_loss, cfg.dice_weight, cfg.pos_weight)

    def _decode_logits(self, g: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _encode_action(self, u_in: torch.Tensor) -> torch.Tensor:
        """u_in: the action as fed to the networks (see `action_input`) -> a, B x q."""
        raise NotImplementedError

    def _decode_action(self, a: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _transition(
        self, g: torch.Tensor, a: torch.Tensor, u_in: torch.Tensor, x: torch.Tensor | None
    ) -> torch.Tensor:
        raise NotImplementedError

    decoder_sees_previous_mask = False
    """True when the next mask is drawn from the predicted latent state and the previous mask
    (`_predict_logits` uses x(t)); such models roll out one step at a time in both modes."""

    def _predict_logits(
        self, g_next: torch.Tensor, x_prev: torch.Tensor, u: torch.Tensor
    ) -> torch.Tensor:
        """Logits of the predicted next mask from the predicted latent state g_next (B x p),
        the mask it was predicted from x_prev (B x 1 x 50 x 50) and the canonical action u
        (B x 4). Plain models decode g_next alone."""
        return self._decode_logits(g_next)

    # -- public, checked ------------------------------------------------------------------
    def action_input(self, u: torch.Tensor) -> torch.Tensor:
        """Canonical u (..., 4) -> what the action networks see: [0, 1] scaled or raw, and
        with `theta_as_trig` theta replaced by (cos theta, sin theta): (..., 5)."""
        v = (u - self.action_low) / self.action_scale if self.config.normalize_action_input else u
        if self.config.theta_as_trig:
            theta = u[..., 3:]
            v = torch.cat([v[..., :3], torch.cos(theta), torch.sin(theta)], dim=-1)
        return v

    def action_from_input(self, u_in: torch.Tensor) -> torch.Tensor:
        """The inverse of `action_input`: what the networks see -> canonical units."""
        if self.config.theta_as_trig:
            theta = torch.remainder(torch.atan2(u_in[..., 4:5], u_in[..., 3:4]), 2 * math.pi)
            xyl = u_in[..., :3]
            if self.config.normalize_action_input:
                xyl = xyl * self.action_scale[:3] + self.action_low[:3]
            return torch.cat([xyl, theta], dim=-1)
        if self.config.normalize_action_input:
            return u_in * self.action_scale + self.action_low
        return u_in

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Masks B x 1 x 50 x 50 -> latent states g, B x p."""
        return self._encode(check_masks(x, "x", 1))

    def check_latents(self, g: torch.Tensor, name: str = "g") -> torch.Tensor:
        """g must be a real tensor of latent states B x p with finite values; returns it."""
        if not isinstance(g, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(g).__name__}")
        if g.ndim != 2 or g.shape[1] != self.latent_state:
            raise ValueError(
                f"{name} must have shape B x {self.latent_state}, got {tuple(g.shape)}"
            )
        if not g.is_floating_point():
            raise TypeError(f"{name} must hold floating-point latent states, got {g.dtype}")
        if g.numel() and not bool(torch.isfinite(g).all()):
            idx = tuple(int(i) for i in (~torch.isfinite(g)).nonzero()[0])
            raise ValueError(f"{name} must be finite; {g[idx].item()} at index {idx}")
        return g

    def decode_logits(self, g: torch.Tensor) -> torch.Tensor:
        """Latent states B x p -> logits B x 1 x 50 x 50 (before the decoder's Sigmoid)."""
        return self._decode_logits(self.check_latents(g))

    def decode(self, g: torch.Tensor) -> torch.Tensor:
        """Latent states B x p -> mask probabilities B x 1 x 50 x 50."""
        return torch.sigmoid(self.decode_logits(g))

    def encode_action(self, u: torch.Tensor) -> torch.Tensor:
        """Canonical actions B x 4 -> latent actions a, B x q."""
        return self._encode_action(self.action_input(check_actions(u, "u", 1)))

    def decode_action(self, a: torch.Tensor) -> torch.Tensor:
        """Latent actions B x q -> canonical actions B x 4, within the action bounds."""
        return self._decode_action(a)

    def transition(
        self, g: torch.Tensor, u: torch.Tensor, x: torch.Tensor | None = None
    ) -> torch.Tensor:
        """One latent step g(t+1) = K(t) g(t) + L(t) a(t), with a = encode_action(u).

        g: B x p, u: B x 4 canonical, x: B x 1 x 50 x 50, the mask g came from; needed only
        when `supports_latent_rollout` is False (K and L computed from the image)."""
        u = check_actions(u, "u", 1)
        g = self.check_latents(g)
        if x is not None:
            x = check_masks(x, "x", 1)
        elif not self.supports_latent_rollout:
            raise ValueError(f"{type(self).__name__} needs the mask x to compute K and L")
        u_in = self.action_input(u)
        return self._transition(g, self._encode_action(u_in), u_in, x)

    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Next-mask probabilities B x 1 x 50 x 50 from masks B x 1 x 50 x 50, actions B x 4."""
        x = check_masks(x, "x", 1)
        g_next = self.transition(self._encode(x), u, x)
        return torch.sigmoid(self._predict_logits(g_next, x, u))

    def latent_rollout(
        self, g0: torch.Tensor, u: torch.Tensor, x0: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Latent states B x H x p after each of H actions (u: B x H x 4), never re-encoding.

        Models whose K and L need an image (`supports_latent_rollout` False) are given x0 for
        the first step and the decoded prediction for later ones; the latent state itself is
        carried forward, not re-encoded from that decoded mask."""
        u = check_actions(u, "u", 2)
        g0 = self.check_latents(g0, "g0")
        if g0.shape[0] != u.shape[0]:
            raise ValueError(f"g0 has {g0.shape[0]} states for {u.shape[0]} action sequences")
        if x0 is not None:
            x0 = check_masks(x0, "x0", 1)
        elif not self.supports_latent_rollout:
            x0 = self.decode(g0)
        b, horizon = u.shape[:2]
        u_in = self.action_input(u)
        a = self._encode_action(u_in.reshape(b * horizon, -1)).view(b, horizon, -1)
        g, x, out = g0, x0, []
        for t in range(horizon):
            g = self._transition(g, a[:, t], u_in[:, t], x)
            if not self.supports_latent_rollout:
                x = torch.sigmoid(self._decode_logits(g))
            out.append(g)
        return torch.stack(out, dim=1)

    def rollout(self, x0: torch.Tensor, u: torch.Tensor, mode: str = "image") -> torch.Tensor:
        """Predicted masks B x H x 1 x 50 x 50 from x0 (B x 1 x 50 x 50) and u (B x H x 4).

        'image' (the paper's multi-step prediction): decode each step and encode the predicted
        probabilities again for the next step, with the next true action. 'latent': encode
        x0 once, step in latent space (see `latent_rollout`) and decode every state at the end."""
        x0 = check_masks(x0, "x0", 1)
        u = check_actions(u, "u", 2)
        if mode == "latent" and self.decoder_sees_previous_mask:
            u_in = self.action_input(u)
            g, x, out = self._encode(x0), x0, []
            for t in range(u.shape[1]):
                g = self._transition(g, self._encode_action(u_in[:, t]), u_in[:, t], x)
                x = torch.sigmoid(self._predict_logits(g, x, u[:, t]))
                out.append(x)
            return torch.stack(out, dim=1)
        if mode == "latent":
            gs = self.latent_rollout(self._encode(x0), u, x0)
            b, horizon, p = gs.shape
            return self.decode(gs.reshape(b * horizon, p)).view(b, horizon, *MASK_SHAPE)
        if mode != "image":
            raise ValueError(f"mode={mode!r}: must be one of {', '.join(MODES)}")
        u_in = self.action_input(u)
        x, out = x0, []
        for t in range(u.shape[1]):
            a = self._encode_action(u_in[:, t])
            g_next = self._transition(self._encode(x), a, u_in[:, t], x)
            x = torch.sigmoid(self._predict_logits(g_next, x, u[:, t]))
            out.append(x)
        return torch.stack(out, dim=1)

    def check_data(self, data: Any) -> None:
        """Raise ValueError, naming what is wrong, for a dataset (`RopeData`) this model
        cannot be trained on; every mask file is fine for the image models."""

    def latent_distance(self, g: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """How far latent states g (N x p) are from a goal's (p or 1 x p), shape N: the
        planner's 'latent' cost. The squared Euclidean distance; a model whose states have a
        meaning of their own may measure them its own way."""
        return (g - goal.reshape(1, -1)).pow(2).sum(dim=-1)

    # -- training -------------------------------------------------------------------------
    def loss(
        self,
        masks: torch.Tensor,
        actions: torch.Tensor,
        stage: str = "joint",
        latents: torch.Tensor | None = None,
        targets: dict[str, torch.Tensor] | None = None,
    ) -> dict[str, torch.Tensor]:
        """Loss terms of windows: masks B x (k+1) x 1 x 50 x 50, actions B x k x 4.

        'autoencoder': state and action terms of each window's x(0) and u(0); 'dynamics': dyn
        and pred terms along the window (ModelConfig.pred_rollout), with the autoencoders run
        without a graph (frozen);
        'joint': all four. Returns the terms (summed over the batch) and their weighted 'total'.

        latents: the dynamics stage only, the frozen encoder's states of `masks`, B x (k+1) x p,
        as `ropedyn.training.latents.LatentCache` keeps them; they replace encoding the masks.

        targets: what the data gives beyond masks and actions, by name, for a model that
        declares them (`targets_for`), e.g. 'motion', the rope's true motion over each
        transition, B x k x 2 x 50 x 50 pixels (NaN where unknown; `RopeWindows.keyed_motion`),
        for a model that learns a field from it."""
        targets = dict(targets or {})
        unknown = sorted(set(targets) - set(self.extra_targets))
        if unknown:
            raise ValueError(f"{type(self).__name__} takes no target {unknown[0]!r}")
        if stage not in STAGES:
            raise ValueError(f"stage={stage!r}: must be one of {', '.join(STAGES)}")
        masks, actions = check_windows(masks, actions)
        b, k1 = masks.shape[:2]
        if latents is not None:
            if stage != "dynamics":
                raise ValueError(
                    f"latents are for the dynamics stage (a frozen encoder), not {stage!r}"
                )
            if tuple(latents.shape) != (b, k1, self.latent_state):
                raise ValueError(
                    f"latents must have shape {(b, k1, self.latent_state)} for these windows, "
                    f"got {tuple(latents.shape)}"
                )
        motion = targets.get("motion")
        if motion is not None:
            if tuple(motion.shape) != (b, k1 - 1, 2, *MASK_SHAPE[1:]):
                raise ValueError(
                    f"motion must have shape {(b, k1 - 1, 2, *MASK_SHAPE[1:])} for these "
                    f"windows, got {tuple(motion.shape)}"
                )
        k, cfg = k1 - 1, self.config
        u = actions.reshape(b * k, ACTION_DIM)
        u_in = self.action_input(u)
        x_now = masks[:, :k].reshape(b * k, *MASK_SHAPE)
        terms: dict[str, torch.Tensor] = {}
        if stage == "autoencoder":
            # each window's first frame and action only: windows start at every valid frame,
            # so an epoch sees each frame once whatever k is
            x_now, u, u_in = masks[:, 0], actions[:, 0], u_in.view(b, k, -1)[:, 0]
            g_now = self._encode(x_now)
            a = self._encode_action(u_in)
        else:
            with torch.set_grad_enabled(stage == "joint" and torch.is_grad_enabled()):
                if latents is None:
                    g_all = self._encode(masks.reshape(b * k1, *MASK_SHAPE)).view(b, k1, -1)
                else:
                    g_all = latents.detach()
                a = self._encode_action(u_in)
            g_now = g_all[:, :k].reshape(b * k, -1)
        if stage in ("autoencoder", "joint"):
            terms["state"] = self._image_loss(self._decode_logits(g_now), x_now)
            if self.has_action_autoencoder:
                terms["action"] = action_loss(self._decode_action(a), u, cfg.action_loss_units)
        if stage in ("dynamics", "joint"):
            terms.update(self._prediction_terms(masks, u.view(b, k, -1), u_in, a, g_all, targets))
        weights = {
            "state": 1.0,
            "action": cfg.w_action,
            "dyn": cfg.w_dyn,
            "pred": cfg.w_pred,
            "pred_decoder": cfg.w_pred,
            "pred_smooth": cfg.w_pred,
            "pred_motion": cfg.w_pred,
        }
        terms["total"] = sum(weights[name] * value for name, value in terms.items())
        return terms

    def _prediction_terms(
        self,
        masks: torch.Tensor,
        u: torch.Tensor,
        u_in: torch.Tensor,
        a: torch.Tensor,
        g_all: torch.Tensor,
        targets: dict[str, torch.Tensor] | None = None,
    ) -> dict[str, torch.Tensor]:
        """The dyn and pred terms of windows (masks B x (k+1) x 1 x 50 x 50, u B x k x 4, u_in
        and a flattened to (B k) x ..., g_all B x (k+1) x p, the encoded true masks; targets
        as `loss` takes them).

        'one-step': every step from the true g(t) and x(t); 'latent': from g(0), each step from
        the previous predicted state (and the previous predicted mask where the model needs
        one), as latent rollouts run. Models whose decoder sees x(t) also get 'pred_decoder',
        the plain decoder's image loss of the predicted state, so that it stays decodable."""
        b, k1 = masks.shape[:2]
        k = k1 - 1
        u_in, a = u_in.view(b, k, -1), a.view(b, k, -1)
        needs_x = not self.supports_latent_rollout or self.decoder_sees_previous_mask
        g_preds, logits, plain, extras = [], [], [], []
        g, x = g_all[:, 0], masks[:, 0]
        for t in range(k):
            if self.config.pred_rollout == "one-step":
                g, x = g_all[:, t], masks[:, t]
            g = self._transition(g, a[:, t], u_in[:, t], x if needs_x else None)
            if self.decoder_sees_previous_mask:
                plain.append(self._decode_logits(g))
            out, extra = self._predict_step(g, x, u[:, t])
            extras.append(extra)
            g_preds.append(g)
            logits.append(out)
            x = torch.sigmoid(out)
        x_next = masks[:, 1:]
        terms = {
            "dyn": dynamics_loss(torch.stack(g_preds, dim=1), g_all[:, 1:]),
            "pred": self._image_loss(torch.stack(logits, dim=1), x_next),
        }
        if plain:
            terms["pred_decoder"] = self._image_loss(torch.stack(plain, dim=1), x_next)
        terms.update(
            self._extra_prediction_terms(torch.stack(logits, dim=1), x_next, extras, targets or {})
        )
        return terms

    extra_targets: tuple[str, ...] = ()
    """Names of the targets beyond masks and actions that `loss` takes as `targets`
    (trainers read them from the dataset by mask key, `RopeWindows.keyed_target`, where the
    file has them); `check_data` refuses a file without one the model cannot do without."""

    def targets_for(self, stage: str) -> tuple[str, ...]:
        """The extra targets a stage's loss uses (a trainer reads only these)."""
        return self.extra_targets

    def _predict_step(
        self, g_next: torch.Tensor, x_prev: torch.Tensor, u: torch.Tensor
    ) -> tuple[torch.Tensor, Any]:
        """`_predict_logits` and what else the step computed that a loss term may use (for
        `_extra_prediction_terms`; None for most models)."""
        return self._predict_logits(g_next, x_prev, u), None

    def _extra_prediction_terms(
        self,
        logits: torch.Tensor,
        x_next: torch.Tensor,
        extras: list[Any],
        targets: dict[str, torch.Tensor],
    ) -> dict[str, torch.Tensor]:
        """Further terms of the predicted masks (logits B x k x 1 x 50 x 50) against the true
        ones, given each step's extra output of `_predict_step` and the loss's targets, each
        weighted by lambda_3 like 'pred'; none for most models."""
        return {}

    def module_groups(self) -> dict[str, nn.Module]:
        """The named parts of the model (state_encoder, ..., dynamics), for summaries."""
        return dict(self.named_children())

    def trainable_parameters(self, stage: str) -> list[nn.Parameter]:
        """Parameters a stage optimises: the autoencoders, the dynamics model, or all."""
        if stage not in STAGES:
            raise ValueError(f"stage={stage!r}: must be one of {', '.join(STAGES)}")
        if stage == "joint":
            return list(self.parameters())
        parts = self.AUTOENCODER_PARTS if stage == "autoencoder" else self.DYNAMICS_PARTS
        groups = self.module_groups()
        return [p for name in parts if name in groups for p in groups[name].parameters()]
