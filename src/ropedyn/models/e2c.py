"""The baselines E2C (Watter et al. 2015) and E2C++ (docs/design.md, The method), one interface.

    q(z | x) = N(mu, diag sigma^2)     Gaussian encoder: our conv stack, one FC layer to 2p
    v, r, o, B = h(z)                  transition MLP; A = I + v r^T (p x p), B (p x 4)
    z' = A z + B u + o                 u: the 4-vector the action networks see (no action AE)
    x' = sigmoid(phi_d(z'))            our state decoder

The linearisation is taken at the mean, so the predicted posterior of x' under u is
Q_pred = N(A mu + B u + o, A Sigma A^T), and A z + B u + o with z ~ q(z | x) is a sample of it.
E2C's loss per transition x -> x' (every term summed over the batch, as ours):

    recon       -log p(x | z),    z ~ q(z | x)           (the bound)
    recon_next  -log p(x' | z'),  z' ~ Q_pred            (the bound)
    kl_prior    KL(q(z | x) || N(0, I))                  (the bound)
    kl_trans    KL(Q_pred || q(z | x')), weight w_kl_trans

E2C++ adds our state term (decode(mu) vs x) and prediction term (decode(mean of Q_pred) vs x',
weight w_pred). Prediction, rollouts and planning are deterministic: `encode` returns mu and
the transition maps means.
"""

from __future__ import annotations

import torch
from torch import nn

from ropedyn.actions import ACTION_DIM
from ropedyn.config import ModelConfig
from ropedyn.models.base import (
    MASK_SHAPE,
    STAGES,
    LatentDynamicsModel,
    check_masks,
    check_windows,
)
from ropedyn.models.networks import (
    NHWC,
    STATE_POOLS,
    CoordinatePlanes,
    StateDecoder,
    StateEncoder,
    action_input_dim,
    conv_features,
    conv_stack,
    mlp,
)
from ropedyn.models.registry import register_model

LOGVAR_BOUND = 10.0
"""|log sigma^2| stays below this (smoothly): the KL terms divide by sigma^2."""


class GaussianStateEncoder(nn.Module):
    """q(z | x): masks B x 1 x 50 x 50 -> mean and log-variance, B x p each.

    The conv stack of our StateEncoder (docs/design.md, Architecture; widths from the preset),
    then FC -> 2p with no ReLU: a Gaussian's mean must be free to go negative (our g ends in
    ReLU)."""

    def __init__(self, channels: tuple[int, ...], latent: int, coords: bool = False) -> None:
        super().__init__()
        self.coords = CoordinatePlanes() if coords else None
        self.convs, side = conv_stack(channels, STATE_POOLS, 3 if coords else 1)
        self.convs.to(memory_format=NHWC)
        self.fc = nn.Linear(channels[-1] * side * side, 2 * latent)  # paper: 1152 -> 160

    @torch.no_grad()
    def init_from_point_encoder(self, encoder: nn.Module) -> None:
        """Start from a trained StateEncoder (a linear latent): its convs, its FC as the mean,
        and log sigma^2 = 0 on every frame (a unit variance: small beside the spread of a
        trained linear latent, docs/studies/e2c-fairness.md), so that E2C and the other models
        can start from one autoencoder. Raises ValueError when the encoder is not the same
        network."""
        if not isinstance(encoder, StateEncoder) or encoder.activation != "none":
            raise ValueError("E2C's encoder starts only from a state encoder with a linear latent")
        if (encoder.coords is None) != (self.coords is None):
            raise ValueError("encoder_coords differs between the two encoders")
        p = encoder.fc.out_features
        if self.fc.out_features != 2 * p or self.fc.in_features != encoder.fc.in_features:
            raise ValueError(f"latent sizes differ: {self.fc.out_features // 2} here, {p} there")
        self.convs.load_state_dict(encoder.convs.state_dict())  # checked first: all or nothing
        self.fc.weight[:p] = encoder.fc.weight
        self.fc.bias[:p] = encoder.fc.bias
        self.fc.weight[p:] = 0.0
        self.fc.bias[p:] = 0.0

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, raw = self.fc(conv_features(self.convs, self.coords, x)).chunk(2, dim=1)
        # tanh rather than a clamp: bounded, yet never a dead gradient
        return mean, LOGVAR_BOUND * torch.tanh(raw / LOGVAR_BOUND)


class E2CTransition(nn.Module):
    """h(z): latent B x p -> v, r, o (B x p each) and B (B x p x m), E2C's transition network."""

    def __init__(self, latent: int, hidden: int, action_dim: int = ACTION_DIM) -> None:
        super().__init__()
        self.p, self.m = latent, action_dim
        self.trunk = mlp((latent, hidden, hidden), final_relu=True)
        self.head = nn.Linear(hidden, 3 * latent + latent * action_dim)
        with torch.no_grad():
            # Start near A = I: at default scale r.v over 80 dimensions is O(1), so
            # det A = 1 + r.v could start near zero. Not zero: v = r = 0 is a saddle of v r^T.
            self.head.weight.mul_(0.1)
            self.head.bias.mul_(0.1)

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, ...]:
        p = self.p
        v, r, o, b = self.head(self.trunk(z)).split([p, p, p, p * self.m], dim=1)
        return v, r, o, b.view(-1, p, self.m)


def transition_matrix(v: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """A = I + v r^T, B x p x p, from v, r (B x p each)."""
    eye = torch.eye(v.shape[-1], dtype=v.dtype, device=v.device)
    return eye + v.unsqueeze(-1) * r.unsqueeze(-2)


def linear_step(
    z: torch.Tensor,
    a: torch.Tensor,
    v: torch.Tensor,
    r: torch.Tensor,
    o: torch.Tensor,
    b: torch.Tensor,
) -> torch.Tensor:
    """A z + B a + o with A = I + v r^T, without forming A: z + v (r . z) + B a + o.

    z, v, r, o: B x p; a: B x m; b: B x p x m."""
    return z + v * (r * z).sum(-1, keepdim=True) + (b @ a.unsqueeze(-1)).squeeze(-1) + o


def predicted_covariance(
    v: torch.Tensor, r: torch.Tensor, var: torch.Tensor, jitter: float = 0.0
) -> torch.Tensor:
    """A diag(var) A^T + jitter I, B x p x p: the covariance of A z for z ~ N(., diag(var))."""
    a = transition_matrix(v, r)
    cov = (a * var.unsqueeze(-2)) @ a.transpose(-1, -2)
    return cov + jitter * torch.eye(v.shape[-1], dtype=cov.dtype, device=cov.device)


def kl_standard_normal(mean: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, diag exp(logvar)) || N(0, I)) per row, B: inputs B x p."""
    return 0.5 * (logvar.exp() + mean.square() - 1.0 - logvar).sum(-1)


def gaussian_kl(
    mean_q: torch.Tensor, cov_q: torch.Tensor, mean_p: torch.Tensor, cov_p: torch.Tensor
) -> torch.Tensor:
    """KL(N(mean_q, cov_q) || N(mean_p, cov_p)) per row, B; means B x p.

    Each covariance is either diagonal, given as its variances (B x p), or full (B x p x p,
    positive definite, factorised by Cholesky). Exact: no jitter is added here."""
    p = mean_q.shape[-1]
    diff = (mean_p - mean_q).unsqueeze(-1)  # B x p x 1
    q_full, p_full = cov_q.ndim == mean_q.ndim + 1, cov_p.ndim == mean_p.ndim + 1
    if p_full:
        chol_p = torch.linalg.cholesky(cov_p)
        logdet_p = 2 * chol_p.diagonal(dim1=-2, dim2=-1).log().sum(-1)
        maha = torch.linalg.solve_triangular(chol_p, diff, upper=False).square().sum((-2, -1))
        if q_full:  # tr(cov_p^-1 cov_q)
            trace = torch.cholesky_solve(cov_q, chol_p).diagonal(dim1=-2, dim2=-1).sum(-1)
        else:
            trace = (torch.cholesky_inverse(chol_p).diagonal(dim1=-2, dim2=-1) * cov_q).sum(-1)
    else:
        logdet_p = cov_p.log().sum(-1)
        maha = (diff.squeeze(-1).square() / cov_p).sum(-1)
        var_q = cov_q.diagonal(dim1=-2, dim2=-1) if q_full else cov_q
        trace = (var_q / cov_p).sum(-1)
    if q_full:
        logdet_q = 2 * torch.linalg.cholesky(cov_q).diagonal(dim1=-2, dim2=-1).log().sum(-1)
    else:
        logdet_q = cov_q.log().sum(-1)
    return 0.5 * (trace + maha - p + logdet_p - logdet_q)


class E2CModel(LatentDynamicsModel):
    """E2C (plus_plus False) or E2C++ (True): Gaussian encoder, our decoder, A = I + v r^T."""

    has_action_autoencoder = False
    supports_latent_rollout = True
    accepts_cached_latents = False  # a sampling encoder: no latent is fixed
    AUTOENCODER_PARTS = ("state_encoder", "state_decoder")
    DYNAMICS_PARTS = ("dynamics",)

    # Its own settings (transition width, KL weights, jitter) are `config.e2c`
    # (ropedyn.config.E2CConfig), so they are saved with the run.

    def __init__(self, config: ModelConfig, plus_plus: bool = False) -> None:
        super().__init__(config)
        p = config.latent_state
        self.plus_plus = plus_plus
        # E2C feeds the action itself (as the networks see it, 4 or 5 numbers) into B u
        self.latent_action = action_input_dim(config.theta_as_trig)
        self.state_encoder = GaussianStateEncoder(config.encoder_channels, p, config.encoder_coords)
        self.state_decoder = StateDecoder(
            config.decoder_channels, p, config.decoder_refine, config.decoder_start
        )
        e2c = config.e2c
        self.transition_hidden = e2c.transition_hidden
        self.w_kl_prior, self.w_kl_trans, self.cov_jitter = (
            e2c.w_kl_prior,
            e2c.w_kl_trans,
            e2c.cov_jitter,
        )
        self.dynamics = E2CTransition(p, self.transition_hidden, self.latent_action)
        # Noise of the reparameterisation trick, on the model's device; None: torch's global
        # RNG (which the trainer seeds and checkpoints, so runs and resumes stay reproducible).
        self.generator: torch.Generator | None = None

    # -- hooks ----------------------------------------------------------------------------
    def _encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.state_encoder(x)[0]

    def _decode_logits(self, g: torch.Tensor) -> torch.Tensor:
        return self.state_decoder(g)

    def _encode_action(self, u_in: torch.Tensor) -> torch.Tensor:
        return u_in

    def _decode_action(self, a: torch.Tensor) -> torch.Tensor:
        return self.action_from_input(a)  # a is the (normalised) action itself

    def _transition(
        self, g: torch.Tensor, a: torch.Tensor, u_in: torch.Tensor, x: torch.Tensor | None
    ) -> torch.Tensor:
        return linear_step(g, a, *self.dynamics(g))  # the mean: A mu + B u + o

    # -- E2C's own ------------------------------------------------------------------------
    def posterior(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(z | x): masks B x 1 x 50 x 50 -> mean and log-variance, B x p each."""
        return self.state_encoder(check_masks(x, "x", 1))

    def linearisation(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """A (B x p x p), B (B x p x 4) and o (B x p) at latent states g, B x p."""
        v, r, o, b = self.dynamics(g)
        return transition_matrix(v, r), b, o

    def _sample(self, mean: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
        noise = torch.randn(
            mean.shape, generator=self.generator, device=mean.device, dtype=mean.dtype
        )
        return mean + (0.5 * logvar).exp() * noise

    def loss(
        self, masks: torch.Tensor, actions: torch.Tensor, stage: str = "joint"
    ) -> dict[str, torch.Tensor]:
        """Loss terms (module docstring) of windows: masks B x (k+1) x 1 x 50 x 50, actions
        B x k x 4. 'joint' (E2C's own training): all terms. 'autoencoder': the VAE terms (recon,
        kl_prior; E2C++ also state). 'dynamics': the transition terms (recon_next, kl_trans;
        E2C++ also pred), the encoder run without a graph. Returns them and their weighted
        'total'."""
        if stage not in STAGES:
            raise ValueError(f"stage={stage!r}: must be one of {', '.join(STAGES)}")
        masks, actions = check_windows(masks, actions)
        b, k1 = masks.shape[:2]
        k, p = k1 - 1, self.latent_state
        a = self.action_input(actions.reshape(b * k, ACTION_DIM))
        x_now = masks[:, :k].reshape(b * k, *MASK_SHAPE)
        if stage == "autoencoder":
            mean, logvar = self.state_encoder(x_now)
        else:
            with torch.set_grad_enabled(stage == "joint" and torch.is_grad_enabled()):
                mean_all, logvar_all = self.state_encoder(masks.reshape(b * k1, *MASK_SHAPE))
            mean_all, logvar_all = mean_all.view(b, k1, p), logvar_all.view(b, k1, p)
            mean, logvar = mean_all[:, :k].reshape(-1, p), logvar_all[:, :k].reshape(-1, p)
        z = self._sample(mean, logvar)
        terms: dict[str, torch.Tensor] = {}
        if stage in ("autoencoder", "joint"):
            terms["recon"] = self._image_loss(self._decode_logits(z), x_now)
            terms["kl_prior"] = kl_standard_normal(mean, logvar).sum()
            if self.plus_plus:
                terms["state"] = self._image_loss(self._decode_logits(mean), x_now)
        if stage in ("dynamics", "joint"):
            x_next = masks[:, 1:].reshape(b * k, *MASK_SHAPE)
            v, r, o, bu = self.dynamics(mean)
            z_next = linear_step(z, a, v, r, o, bu)  # a sample of Q_pred
            terms["recon_next"] = self._image_loss(self._decode_logits(z_next), x_next)
            mean_pred = linear_step(mean, a, v, r, o, bu)
            # float64: the KL divides by variances that may span e^-10 .. 1
            cov_pred = predicted_covariance(
                v.double(), r.double(), logvar.double().exp(), self.cov_jitter
            )
            var_next = logvar_all[:, 1:].reshape(-1, p).double().exp()
            mean_next = mean_all[:, 1:].reshape(-1, p).double()
            kl = gaussian_kl(mean_pred.double(), cov_pred, mean_next, var_next)
            terms["kl_trans"] = kl.sum().to(mean.dtype)
            if self.plus_plus:
                terms["pred"] = self._image_loss(self._decode_logits(mean_pred), x_next)
        weights = {
            "recon": 1.0,
            "recon_next": 1.0,
            "kl_prior": self.w_kl_prior,
            "kl_trans": self.w_kl_trans,
            "state": 1.0,
            "pred": self.config.w_pred,
        }
        terms["total"] = sum(weights[name] * value for name, value in terms.items())
        return terms


@register_model("e2c")
def _build_e2c(config: ModelConfig) -> LatentDynamicsModel:
    return E2CModel(config)


@register_model("e2c++")
def _build_e2c_pp(config: ModelConfig) -> LatentDynamicsModel:
    return E2CModel(config, plus_plus=True)
