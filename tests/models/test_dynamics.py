"""The dynamics forms compute g' = K g + L a, with the K and L they report."""

from __future__ import annotations

import torch

from ropedyn.models import build_model

from .conftest import TINY, TINY_IMAGE, random_actions, random_masks


def test_transition_equals_k_g_plus_l_a(model_case) -> None:
    name, cfg = model_case
    torch.manual_seed(0)
    model = build_model(name, cfg)
    for p in model.dynamics.parameters():  # leave the zero-initialised start point
        p.data.add_(0.1 * torch.randn_like(p))
    x, u = random_masks(5), random_actions(5)
    g = model.encode(x)
    k, l_ = model.matrices(g, u, x)
    a = model.encode_action(u)
    expected = (k @ g.unsqueeze(-1) + l_ @ a.unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(model.transition(g, u, x), expected, rtol=1e-4, atol=1e-5)


def test_latent_dynamics_start_as_identity_plus_global_control() -> None:
    model = build_model("lld", TINY)
    g, u = torch.rand(3, TINY.latent_state), random_actions(3)
    k, _ = model.matrices(g, u)
    torch.testing.assert_close(k, torch.eye(TINY.latent_state).expand(3, -1, -1))


def test_global_matrices_do_not_depend_on_the_state() -> None:
    model = build_model("global", TINY)
    g, u = torch.rand(4, TINY.latent_state), random_actions(4)
    k, l_ = model.matrices(g, u)
    assert torch.equal(k[0], k[3]) and torch.equal(l_[0], l_[3])


def test_rollout_modes_agree_with_step_and_transition(model_case) -> None:
    name, cfg = model_case
    model = build_model(name, cfg)
    x, us = random_masks(2), random_actions(2, 3)
    image = model.rollout(x, us, mode="image")
    torch.testing.assert_close(image[:, 0], model.step(x, us[:, 0]))
    x1 = model.step(x, us[:, 0])
    torch.testing.assert_close(image[:, 1], model.step(x1, us[:, 1]))
    latent = model.rollout(x, us, mode="latent")
    torch.testing.assert_close(latent[:, 0], image[:, 0])
    g = model.encode(x)
    for t in range(3):  # latent mode carries g forward without re-encoding
        x_t = x if t == 0 else model.decode(g)
        g = model.transition(g, us[:, t], x_t)
        torch.testing.assert_close(latent[:, t], model.decode(g))


def test_supports_latent_rollout_flag(model_case) -> None:
    name, cfg = model_case
    model = build_model(name, cfg)
    assert model.supports_latent_rollout == (cfg.dynamics != "image" or name == "global")


def test_image_dynamics_run_their_image_branch_once_for_candidates_of_one_mask() -> None:
    # A planner scores N actions from one mask as x.expand(N, ...): K and the image features
    # come from that one mask, so the conv branch runs on a batch of one and the states
    # are those of N real copies.
    torch.manual_seed(0)
    model = build_model("lld", TINY_IMAGE)
    for p in model.dynamics.parameters():
        p.data.add_(0.1 * torch.randn_like(p))
    batches: list[int] = []
    model.dynamics.features.register_forward_hook(lambda _m, args, _o: batches.append(len(args[0])))
    x, u = random_masks(1), random_actions(6, 1)
    g0 = model.encode(x).expand(6, -1)
    shared = model.latent_rollout(g0, u, x.expand(6, -1, -1, -1))
    assert batches == [1]
    copies = model.latent_rollout(g0, u, x.expand(6, -1, -1, -1).contiguous())
    assert batches == [1, 6]
    torch.testing.assert_close(shared, copies, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(shared[0], shared[1])  # the actions still tell them apart
