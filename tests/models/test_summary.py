"""`ropedyn model-summary`: parameter counts per part and FLOPs of one prediction."""

from __future__ import annotations

from ropedyn.cli import main
from ropedyn.config import get_preset
from ropedyn.models import build_model
from ropedyn.models.summary import parameter_counts, step_flops

from .conftest import TINY


def test_counts_and_flops_of_a_tiny_model() -> None:
    model = build_model("lld", TINY)
    counts = parameter_counts(model)
    assert counts["total"] == sum(v for k, v in counts.items() if k != "total")
    flops = step_flops(model)
    # one latent step is a few small matrix products; the image step adds both conv stacks
    assert 0 < flops["latent step"] < flops["decode"] < flops["image step"]
    p, q, r, h = TINY.latent_state, TINY.latent_action, TINY.latent_dynamics.rank, TINY.head_hidden
    macs = p * p + p * r + p * r + q * p + q * r + p * r  # K0 g, V^T g, U(.), L0 a, Q^T a, P(.)
    macs += p * h + (h + q + 4) * h + 2 * h * p * r  # trunks (the control one sees u too), heads
    macs += 4 * TINY.action_hidden + TINY.action_hidden * q  # action encoder
    assert flops["latent step"] == 2 * macs


def test_cli_prints_a_table(capsys) -> None:
    assert main(["model-summary", "--preset", "tiny", "--model", "global"]) == 0
    out = capsys.readouterr().out
    for word in ("state_encoder", "dynamics", "total", "image step", "latent step"):
        assert word in out


def test_a_model_too_large_is_refused_before_allocating(capsys) -> None:
    from ropedyn.models.registry import MAX_PARAMETERS, parameter_count

    paper = get_preset("paper").with_overrides({"model_config.latent_state": 1_000_000})
    assert parameter_count("lld", paper.model_config) > 1e15
    # a 4 TB model: refused from its count on the meta device, in well under a second
    assert main(["model-summary", "--preset", "paper", "--latent-state", "1000000"]) == 2
    err = capsys.readouterr().err
    assert "latent_state=1000000" in err and f"at most {MAX_PARAMETERS:,}" in err
    assert parameter_count("lld", TINY) == parameter_counts(build_model("lld", TINY))["total"]
