"""`centreline`: a model whose state is the rope's own centreline on the table.

Behind the one interface (`LatentDynamicsModel`): the "latent state" g is the centreline, V
points (x, y) in metres flattened to 2V numbers; `encode` is the perception (mask -> g),
`transition` the rope dynamics ((g, u) -> next g), `decode` the drawing (g -> mask, the
simulator's rasterisation). So training, evaluation in both modes, planning and the pipelines
take it as they take `lld`.

Training (the shared trainer's stages): 'autoencoder' trains the perception against the file's
centrelines ("state": mean vertex error in mm, the better of the two orderings); 'dynamics'
rolls the dynamics along each window from its first true centreline, with a little noise, on
its own predictions ("pred": mean vertex error in mm over the steps). On a file without
centrelines the dynamics learn from the perceived ones instead, and the perception cannot be
learned (the classical one needs no training).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from ropedyn.actions import check_action_tensor
from ropedyn.config import ModelConfig
from ropedyn.masks import check_masks
from ropedyn.models.base import MODES, STAGES, LatentDynamicsModel, check_windows
from ropedyn.models.centreline.drawing import Drawer, Mover
from ropedyn.models.centreline.dynamics import RopeDynamics
from ropedyn.models.centreline.geometry import (
    TablePlane,
    align_to,
    camera_mismatch,
    camera_of,
    resample,
    vertex_distances,
)
from ropedyn.models.centreline.perception import Perception

MM = 1000.0
"""Loss units: millimetres."""
TARGETS = ("centrelines",)


class CentrelineModel(LatentDynamicsModel):
    """Perception, rope dynamics and drawing (module docstring)."""

    has_action_autoencoder = False
    accepts_cached_latents = False
    """True only on a file without centrelines (`check_data`): the dynamics then learn from
    the frozen perception's centrelines, which the trainer keeps by frame."""
    AUTOENCODER_PARTS = ("perception",)
    DYNAMICS_PARTS = ("dynamics",)
    extra_targets = TARGETS

    def __init__(self, config: ModelConfig) -> None:
        super().__init__(config)
        cfg = self.centreline_config = config.centreline
        self.n_vertices = cfg.n_vertices
        self.latent_state = 2 * cfg.n_vertices
        self.camera = camera_of(cfg)
        self.plane = TablePlane(self.camera, cfg.rope_radius)
        self.perception = Perception(cfg, self.plane)
        self.dynamics = RopeDynamics(cfg)
        self.drawer = Drawer(self.camera, cfg)
        self.mover = Mover(self.plane)
        self.decoder_sees_previous_mask = cfg.drawing == "move"

    # -- the interface's hooks ------------------------------------------------------------
    def action_input(self, u: Tensor) -> Tensor:
        return u  # the dynamics take the action in its own units

    def action_from_input(self, u_in: Tensor) -> Tensor:
        return u_in

    def _encode(self, x: Tensor) -> Tensor:
        return self.perception(x).flatten(1)

    def _decode_logits(self, g: Tensor) -> Tensor:
        return self.drawer.logits(self.lines(g))

    def _encode_action(self, u_in: Tensor) -> Tensor:
        return u_in

    def _decode_action(self, a: Tensor) -> Tensor:
        return a

    def _transition(self, g: Tensor, a: Tensor, u_in: Tensor, x: Tensor | None) -> Tensor:
        return self.predict_lines(self.lines(g), a).flatten(1)

    def _predict_logits(self, g_next: Tensor, x_prev: Tensor, u: Tensor) -> Tensor:
        if not self.decoder_sees_previous_mask:
            return self._decode_logits(g_next)
        moved = self.mover(x_prev, self.perception(x_prev), self.lines(g_next))
        return torch.logit(moved.clamp(1e-6, 1 - 1e-6))

    def rollout(self, x0: Tensor, u: Tensor, mode: str = "image") -> Tensor:
        """As every model rolls out (`LatentDynamicsModel.rollout`); with drawing 'move', each
        mask is the previous one moved along the centreline's predicted motion, and the
        latent mode carries the centreline the previous mask was moved with."""
        if not self.decoder_sees_previous_mask:
            return super().rollout(x0, u, mode)
        if mode not in MODES:
            raise ValueError(f"mode={mode!r}: must be one of {', '.join(MODES)}")
        x = check_masks(x0, "x0", 1)
        u = check_action_tensor(u, "u", 2)
        lines, out = self.perception(x), []
        for t in range(u.shape[1]):
            if mode == "image" and t > 0:
                lines = self.perception(x)  # perceived again from the predicted mask
            moved = self.predict_lines(lines, u[:, t])
            x = self.mover(x, lines, moved)
            out.append(x)
            lines = moved
        return torch.stack(out, dim=1)

    # -- centrelines ----------------------------------------------------------------------
    def lines(self, g: Tensor) -> Tensor:
        """Latent states (B, 2V) -> centrelines (B, V, 2)."""
        return g.view(g.shape[0], self.n_vertices, 2)

    def perceive(self, x: Tensor) -> Tensor:
        """Masks (B, 1, 50, 50) -> centrelines (B, V, 2), metres."""
        return self.lines(self.encode(x))

    def predict_lines(self, lines: Tensor, u: Tensor) -> Tensor:
        """Next centrelines (B, V, 2) after canonical actions u (B, 4)."""
        grasp = self.plane.to_table(u[:, :2])
        return self.dynamics(lines, grasp, u[:, 2], u[:, 3])

    def draw(self, lines: Tensor) -> Tensor:
        """Binary masks (B, 1, 50, 50) of centrelines (B, V, 2), as the simulator draws."""
        return self.drawer.masks(lines)

    def check_data(self, data: Any) -> None:
        """A file taken with another camera than the model's cannot be perceived or drawn
        with it (its camera is `model_config.centreline`'s)."""
        self.accepts_cached_latents = data.centrelines is None
        if data.camera is None:
            return  # an imported folder records none: the masks are taken as the model's
        try:
            problem = camera_mismatch(self.camera, data.camera)
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"the data file's camera cannot be read: {err}") from None
        if problem is not None:
            raise ValueError(
                f"the data file's camera is not the centreline model's ({problem}); set "
                "model_config.centreline's camera_tilt_deg, camera_distance and "
                "camera_fovy_deg to the file's"
            )

    def latent_distance(self, g: Tensor, goal: Tensor) -> Tensor:
        """Mean vertex distance (N,), metres, of latent states (N, 2V) to a goal's (2V or
        1 x 2V), in the better of the goal's two orderings: the planner's 'latent' cost."""
        goal = goal.reshape(1, self.n_vertices, 2).expand(g.shape[0], -1, -1)
        return vertex_distances(self.lines(g), goal)

    def file_centrelines(self, centrelines: Tensor) -> Tensor:
        """A file's centrelines (..., V', 3), metres -> (..., V, 2): the table coordinates,
        resampled along the arc when the file has another number of vertices."""
        xy = centrelines[..., :2]
        if xy.shape[-2] == self.n_vertices:
            return xy
        lead = xy.shape[:-2]
        flat = resample(xy.reshape(-1, xy.shape[-2], 2), self.n_vertices)
        return flat.view(*lead, self.n_vertices, 2)

    # -- training -------------------------------------------------------------------------
    def loss(
        self,
        masks: Tensor,
        actions: Tensor,
        stage: str = "joint",
        latents: Tensor | None = None,
        targets: dict[str, Tensor] | None = None,
    ) -> dict[str, Tensor]:
        """'state' (perception) and 'pred' (dynamics) terms, mm, summed over the batch; see
        the module docstring. targets["centrelines"]: B x (k+1) x V' x 3, metres, NaN for a
        window whose frames have none."""
        if stage not in STAGES:
            raise ValueError(f"stage={stage!r}: must be one of {', '.join(STAGES)}")
        unknown = sorted(set(targets or {}) - set(TARGETS))
        if unknown:
            raise ValueError(f"the centreline model takes no target {unknown[0]!r}")
        masks, actions = check_windows(masks, actions)
        b, k1 = masks.shape[:2]
        if latents is not None and (
            stage != "dynamics" or latents.shape != (b, k1, 2 * self.n_vertices)
        ):
            raise ValueError(
                f"latents are the perceived centrelines of the dynamics stage's windows, "
                f"{(b, k1, 2 * self.n_vertices)}; got {tuple(latents.shape)} in stage {stage!r}"
            )
        truth = None
        if targets is not None and targets.get("centrelines") is not None:
            given = targets["centrelines"]
            if given.shape[:2] != (b, k1) or given.shape[-1] != 3:
                raise ValueError(
                    f"centrelines must have shape {(b, k1)} x V x 3 for these windows, got "
                    f"{tuple(given.shape)}"
                )
            truth = self.file_centrelines(given.to(masks.dtype))
        known = (
            None if truth is None else torch.isfinite(truth).flatten(1).all(dim=1)
        )  # B: windows with centrelines
        terms: dict[str, Tensor] = {}
        if stage in ("autoencoder", "joint"):
            if truth is None or not known.any():
                raise ValueError(
                    "training the centreline model's perception needs the file's centrelines "
                    "(a simulated file); on masks alone use model_config.centreline.perception="
                    "classical, or start from a trained one (train.init_autoencoder)"
                )
            seen = self.perception(masks[known, 0])
            terms["state"] = MM * vertex_distances(seen, truth[known, 0]).sum()
        if stage in ("dynamics", "joint"):
            terms["pred"] = self._rollout_error(masks, actions, truth, known, latents)
        terms["total"] = sum(terms.values())
        return terms

    def _rollout_error(
        self,
        masks: Tensor,
        actions: Tensor,
        truth: Tensor | None,
        known: Tensor | None,
        latents: Tensor | None = None,
    ) -> Tensor:
        """Summed over windows, the mean over steps of the mean vertex error (mm) of the
        dynamics rolled along each window on their own predictions. latents: the perceived
        centrelines of the windows' masks (B x (k+1) x 2V), kept by the trainer."""
        b, k1 = masks.shape[:2]
        if truth is None or not known.all():
            with torch.no_grad():  # what the frozen perception sees stands in for the truth
                if latents is not None:
                    seen = latents.detach().view(b, k1, self.n_vertices, 2).clone()
                else:
                    seen = self.perception(masks.flatten(0, 1)).view(b, k1, self.n_vertices, 2)
            for t in range(1, k1):  # one ordering along the window, as the file's is
                seen[:, t] = align_to(seen[:, t - 1], seen[:, t])
            truth = seen if truth is None else torch.where(known[:, None, None, None], truth, seen)
        lines = truth[:, 0]
        noise = self.centreline_config.input_noise
        if self.training and noise > 0:
            lines = lines + noise * torch.randn_like(lines)
        errors = []
        for t in range(k1 - 1):
            lines = self.predict_lines(lines, actions[:, t])
            errors.append(vertex_distances(lines, truth[:, t + 1]))
        return MM * torch.stack(errors, dim=1).mean(dim=1).sum()

    def module_groups(self) -> dict[str, torch.nn.Module]:
        return {"perception": self.perception, "dynamics": self.dynamics}
