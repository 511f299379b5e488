"""Output shapes of every module and every public model method."""

from __future__ import annotations

import torch

from ropedyn.config import get_preset
from ropedyn.models import build_model
from ropedyn.models.networks import (
    ActionDecoder,
    ActionEncoder,
    ImageFeatures,
    StateDecoder,
    StateEncoder,
)

from .conftest import TINY, random_actions, random_masks

PAPER = get_preset("paper").model_config


def test_paper_state_autoencoder_shapes() -> None:
    x = random_masks(2)
    g = StateEncoder(PAPER.encoder_channels, 80)(x)
    assert g.shape == (2, 80) and (g >= 0).all()  # ends in ReLU
    assert StateDecoder(PAPER.decoder_channels, 80)(g).shape == (2, 1, 50, 50)


def test_paper_intermediate_sizes() -> None:
    # the paper's: flatten 1152 = 128 x 3 x 3 in the state encoder, 2048 = 512 x 2 x 2 in the branch
    enc = StateEncoder(PAPER.encoder_channels, 80)
    assert enc.convs(random_masks(1)).shape == (1, 128, 3, 3)
    assert ImageFeatures(PAPER.image_dynamics.channels).out_features == 2048


def test_decoder_outputs_exactly_50x50_for_other_widths() -> None:
    for channels in (TINY.decoder_channels, (16, 8, 8, 8, 4)):
        assert StateDecoder(channels, 7)(torch.rand(3, 7)).shape == (3, 1, 50, 50)


def test_action_autoencoder_shapes_and_bounds() -> None:
    a = ActionEncoder(80, 80)(torch.rand(5, 4))
    assert a.shape == (5, 80)
    u = ActionDecoder(80, 80)(torch.randn(5, 80) * 100)
    assert u.shape == (5, 4)
    low = torch.tensor([0.0, 0.0, 0.01, 0.0])
    high = torch.tensor([50.0, 50.0, 0.15, 2 * torch.pi])
    assert (u >= low).all() and (u <= high + 1e-6).all()


def test_model_methods_shapes(model_case) -> None:
    name, cfg = model_case
    model = build_model(name, cfg)
    b, h, p = 3, 4, cfg.latent_state
    x, u, us = random_masks(b), random_actions(b), random_actions(b, h)
    g = model.encode(x)
    assert g.shape == (b, p)
    assert model.decode(g).shape == (b, 1, 50, 50)
    assert model.decode_logits(g).shape == (b, 1, 50, 50)
    a = model.encode_action(u)
    assert a.shape == (b, model.latent_action)
    assert model.decode_action(a).shape == (b, 4)
    assert model.transition(g, u, x).shape == (b, p)
    assert model.step(x, u).shape == (b, 1, 50, 50)
    assert model.latent_rollout(g, us, x).shape == (b, h, p)
    for mode in ("image", "latent"):
        out = model.rollout(x, us, mode=mode)
        assert out.shape == (b, h, 1, 50, 50)
        assert ((out >= 0) & (out <= 1)).all()
    k, l_ = model.matrices(g, u, x)
    assert k.shape == (b, p, p) and l_.shape == (b, p, model.latent_action)


def test_loss_terms_per_stage(model_case) -> None:
    name, cfg = model_case
    model = build_model(name, cfg)
    masks, actions = random_masks(2, 3), random_actions(2, 2)  # windows of k = 2
    act = ["action"] if model.has_action_autoencoder else []
    expect = {
        "autoencoder": {"state", *act, "total"},
        "dynamics": {"dyn", "pred", "total"},
        "joint": {"state", *act, "dyn", "pred", "total"},
    }
    for stage, keys in expect.items():
        terms = model.loss(masks, actions, stage)
        assert set(terms) == keys
        assert all(v.ndim == 0 and torch.isfinite(v) for v in terms.values())


def test_lld_noact_has_no_action_autoencoder() -> None:
    model = build_model("lld-noact", TINY)
    assert "action_encoder" not in model.module_groups()
    u = random_actions(4)
    assert model.latent_action == 4
    torch.testing.assert_close(model.decode_action(model.encode_action(u)), u)
