"""The E2C and E2C++ baselines: shapes, the Gaussian KL, A = I + v r^T, loss terms, learning."""

from __future__ import annotations

import math

import pytest
import torch
from torch.distributions import MultivariateNormal, kl_divergence

from ropedyn.cli import main
from ropedyn.data.format import save_dataset
from ropedyn.models import build_model
from ropedyn.models.e2c import (
    E2CModel,
    gaussian_kl,
    kl_standard_normal,
    linear_step,
    predicted_covariance,
    transition_matrix,
)
from ropedyn.models.summary import summary_table
from ropedyn.training import load_run, read_run_config
from synthetic import make_rope_data

from .conftest import TINY, random_actions, random_masks
from .test_learning import fit, moving_blocks

NAMES = ("e2c", "e2c++")


def spd(b: int, p: int, seed: int) -> torch.Tensor:
    """Random symmetric positive definite matrices, b x p x p, float64."""
    g = torch.Generator().manual_seed(seed)
    m = torch.randn(b, p, p, generator=g, dtype=torch.float64)
    return m @ m.transpose(-1, -2) + 0.5 * torch.eye(p, dtype=torch.float64)


@pytest.mark.parametrize("name", NAMES)
def test_shapes_and_deterministic_prediction(name: str) -> None:
    torch.manual_seed(0)
    model = build_model(name, TINY).eval()
    assert isinstance(model, E2CModel) and model.supports_latent_rollout
    assert not model.has_action_autoencoder and model.latent_action == 4
    b, h, p = 3, 4, TINY.latent_state
    x, u, us = random_masks(b), random_actions(b), random_actions(b, h)
    g = model.encode(x)
    mean, logvar = model.posterior(x)
    assert g.shape == mean.shape == logvar.shape == (b, p)
    torch.testing.assert_close(g, mean)  # encode is the mean, not a sample
    assert torch.equal(model.encode(x), g)
    assert model.decode(g).shape == (b, 1, 50, 50)
    torch.testing.assert_close(model.decode_action(model.encode_action(u)), u)
    assert model.transition(g, u).shape == (b, p)
    assert model.step(x, u).shape == (b, 1, 50, 50)
    assert model.latent_rollout(g, us).shape == (b, h, p)
    for mode in ("image", "latent"):
        out = model.rollout(x, us, mode=mode)
        assert out.shape == (b, h, 1, 50, 50) and ((out >= 0) & (out <= 1)).all()
    one = [model.rollout(x, us[:, :1], mode=mode) for mode in ("image", "latent")]
    torch.testing.assert_close(one[0], one[1])
    torch.testing.assert_close(one[0][:, 0], model.step(x, us[:, 0]))
    a_mat, b_mat, o = model.linearisation(g)
    assert a_mat.shape == (b, p, p) and b_mat.shape == (b, p, 4) and o.shape == (b, p)
    assert set(model.module_groups()) == {"state_encoder", "state_decoder", "dynamics"}


def test_gaussian_kl_zero_for_identical_gaussians() -> None:
    g = torch.Generator().manual_seed(1)
    mean = torch.randn(4, 6, generator=g, dtype=torch.float64)
    var = torch.rand(4, 6, generator=g, dtype=torch.float64) + 0.1
    cov = spd(4, 6, seed=2)
    zero = torch.zeros(4, dtype=torch.float64)
    torch.testing.assert_close(gaussian_kl(mean, var, mean, var), zero, atol=1e-12, rtol=0)
    torch.testing.assert_close(gaussian_kl(mean, cov, mean, cov), zero, atol=1e-12, rtol=0)
    # a diagonal covariance given as a full matrix is the same Gaussian
    full = torch.diag_embed(var)
    torch.testing.assert_close(gaussian_kl(mean, full, mean, var), zero, atol=1e-12, rtol=0)
    torch.testing.assert_close(gaussian_kl(mean, var, mean, full), zero, atol=1e-12, rtol=0)


def test_gaussian_kl_hand_computed_1d_and_diagonal() -> None:
    d = torch.float64
    # KL(N(1, 2) || N(0, 1)) = log(1 / sqrt 2) + (2 + 1) / 2 - 1/2
    kl = gaussian_kl(torch.tensor([[1.0]], dtype=d), torch.tensor([[2.0]], dtype=d),
                     torch.zeros(1, 1, dtype=d), torch.ones(1, 1, dtype=d))  # fmt: skip
    assert kl.item() == pytest.approx(1.0 - 0.5 * math.log(2.0), abs=1e-12)
    # diagonal: a sum of 1-D terms, log(s_p / s_q) + (s_q^2 + (m_q - m_p)^2) / (2 s_p^2) - 1/2
    m_q, v_q = torch.tensor([[0.5, -1.0]], dtype=d), torch.tensor([[0.25, 4.0]], dtype=d)
    m_p, v_p = torch.tensor([[0.0, 1.0]], dtype=d), torch.tensor([[1.0, 2.0]], dtype=d)
    hand = sum(
        0.5 * math.log(vp / vq) + (vq + (mq - mp) ** 2) / (2 * vp) - 0.5
        for mq, vq, mp, vp in zip(m_q[0], v_q[0], m_p[0], v_p[0], strict=True)
    )
    assert gaussian_kl(m_q, v_q, m_p, v_p).item() == pytest.approx(float(hand), abs=1e-12)
    # the prior term's closed form agrees
    logvar = v_q.log()
    prior = gaussian_kl(m_q, v_q, torch.zeros_like(m_q), torch.ones_like(m_q))
    torch.testing.assert_close(kl_standard_normal(m_q, logvar), prior)


def test_gaussian_kl_matches_torch_for_full_covariances() -> None:
    g = torch.Generator().manual_seed(3)
    b, p = 5, 7
    m_q, m_p = (torch.randn(b, p, generator=g, dtype=torch.float64) for _ in range(2))
    c_q, c_p = spd(b, p, seed=4), spd(b, p, seed=5)
    var_p = torch.rand(b, p, generator=g, dtype=torch.float64) + 0.2
    want = kl_divergence(MultivariateNormal(m_q, c_q), MultivariateNormal(m_p, c_p))
    torch.testing.assert_close(gaussian_kl(m_q, c_q, m_p, c_p), want)
    # full against diagonal: E2C's KL(Q_pred || q(z | x'))
    want = kl_divergence(
        MultivariateNormal(m_q, c_q), MultivariateNormal(m_p, torch.diag_embed(var_p))
    )
    torch.testing.assert_close(gaussian_kl(m_q, c_q, m_p, var_p), want)


def test_transition_is_identity_plus_rank_one() -> None:
    g = torch.Generator().manual_seed(6)
    b, p = 3, 5
    z, v, r, o = (torch.randn(b, p, generator=g, dtype=torch.float64) for _ in range(4))
    bm = torch.randn(b, p, 4, generator=g, dtype=torch.float64)
    a = torch.rand(b, 4, generator=g, dtype=torch.float64)
    a_mat = transition_matrix(v, r)
    torch.testing.assert_close(
        a_mat - torch.eye(p, dtype=torch.float64), v[:, :, None] * r[:, None]
    )
    want = (a_mat @ z[..., None] + bm @ a[..., None]).squeeze(-1) + o
    torch.testing.assert_close(linear_step(z, a, v, r, o, bm), want)
    base = z + (bm @ a[..., None]).squeeze(-1) + o
    for v_, r_ in ((torch.zeros_like(v), r), (v, torch.zeros_like(r))):
        torch.testing.assert_close(linear_step(z, a, v_, r_, o, bm), base)
    var = torch.rand(b, p, generator=g, dtype=torch.float64)
    cov = predicted_covariance(v, r, var)
    torch.testing.assert_close(cov, a_mat @ torch.diag_embed(var) @ a_mat.transpose(1, 2))


def test_model_transition_with_v_zero_is_z_plus_bu_plus_o() -> None:
    torch.manual_seed(0)
    model = build_model("e2c", TINY)
    p = TINY.latent_state
    with torch.no_grad():  # the head's first p outputs are v
        model.dynamics.head.weight[:p] = 0
        model.dynamics.head.bias[:p] = 0
    g, u = torch.randn(3, p), random_actions(3)
    a_mat, b_mat, o = model.linearisation(g)
    torch.testing.assert_close(a_mat, torch.eye(p).expand(3, p, p))
    u_in = model.action_input(u)
    torch.testing.assert_close(model.transition(g, u), g + (b_mat @ u_in[..., None])[..., 0] + o)


def test_loss_terms_per_stage_and_weights() -> None:
    masks, actions = random_masks(2, 3), random_actions(2, 2)  # windows of k = 2
    vae, trans = {"recon", "kl_prior"}, {"recon_next", "kl_trans"}
    for name, extra_ae, extra_dyn in (("e2c", set(), set()), ("e2c++", {"state"}, {"pred"})):
        torch.manual_seed(0)
        model = build_model(name, TINY)
        expect = {
            "autoencoder": vae | extra_ae,
            "dynamics": trans | extra_dyn,
            "joint": vae | trans | extra_ae | extra_dyn,
        }
        for stage, keys in expect.items():
            terms = model.loss(masks, actions, stage)
            assert set(terms) == keys | {"total"}, (name, stage)
            assert all(v.ndim == 0 and torch.isfinite(v) for v in terms.values())
            assert terms["kl_prior" if "kl_prior" in terms else "kl_trans"] >= 0
            w = {"kl_trans": model.w_kl_trans, "pred": TINY.w_pred}
            total = sum(w.get(k, 1.0) * v for k, v in terms.items() if k != "total")
            torch.testing.assert_close(terms["total"], total)
    assert set(model.loss(masks, actions)) == set(terms)  # joint is the default stage


def test_dynamics_stage_leaves_the_encoder_alone() -> None:
    torch.manual_seed(0)
    model = build_model("e2c++", TINY)
    groups = model.module_groups()
    names = {n for n, _ in model.named_parameters()}
    dyn = {id(p) for p in model.trainable_parameters("dynamics")}
    ae = {id(p) for p in model.trainable_parameters("autoencoder")}
    assert dyn == {id(p) for p in groups["dynamics"].parameters()} and not dyn & ae
    assert len(dyn | ae) == len(names) == len(model.trainable_parameters("joint"))
    model.loss(random_masks(2, 2), random_actions(2, 1), "dynamics")["total"].backward()
    assert all(p.grad is None for p in groups["state_encoder"].parameters())
    assert all(p.grad is not None for p in groups["dynamics"].parameters())


def test_sampling_uses_the_generator() -> None:
    torch.manual_seed(0)
    model = build_model("e2c", TINY)
    masks, actions = random_masks(2, 2), random_actions(2, 1)

    def total(seed: int) -> float:
        model.generator = torch.Generator().manual_seed(seed)
        torch.manual_seed(123)  # the global RNG must not matter once a generator is set
        with torch.no_grad():
            return float(model.loss(masks, actions)["total"])

    assert total(1) == total(1) != total(2)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_tiny_e2c_fits_a_small_batch(name: str) -> None:
    torch.manual_seed(0)
    model = build_model(name, TINY)
    masks, u = moving_blocks(4)
    first, last = fit(model, "joint", masks, u, steps=100)
    assert last["total"] < 0.2 * first["total"]
    # better than the best constant image (a blank-ish blur): the latent carries shapes
    on = masks.mean()
    blank = -(on * on.log() + (1 - on) * (1 - on).log()) * masks[:, 0].numel()
    assert last["recon"] < 0.8 * blank and last["recon_next"] < 0.8 * blank
    assert 0 < last["kl_trans"] and 0 < last["kl_prior"]


def test_summary_and_train_cli(tmp_path, capsys) -> None:
    assert "dynamics" in summary_table("e2c", "tiny")
    data = tmp_path / "rope.h5"
    save_dataset(data, make_rope_data(n_episodes=10, steps=6, seed=3))
    out = tmp_path / "run"
    args = ["train", "--data", str(data), "--out", str(out), "--preset", "tiny"]
    assert main(args + ["--model", "e2c++", "--epochs", "1", "--threads", "1"]) == 0
    printed = capsys.readouterr().out
    assert "autoencoder: 1 epochs" in printed and "dynamics: 1 epochs" in printed
    assert "kl_trans" in printed and "pred" in printed
    model, config = load_run(out, "best")
    assert isinstance(model, E2CModel) and model.plus_plus and config.model == "e2c++"
    assert read_run_config(out).model == "e2c++"
    joint = ["--model", "e2c", "--epochs", "1", "--threads", "1", "--order", "joint"]
    assert main(args[:4] + [str(tmp_path / "joint")] + args[5:] + joint) == 0
    assert "joint: 1 epochs" in capsys.readouterr().out
