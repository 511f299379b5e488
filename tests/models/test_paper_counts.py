"""The `paper` preset's parameter counts equal what the paper's architecture implies.

The architecture: docs/design.md, Architecture.
"""

from __future__ import annotations

import torch

from ropedyn.config import get_preset
from ropedyn.models import build_model
from ropedyn.models.summary import parameter_counts


def conv(c_in: int, c_out: int, k: int = 3) -> int:
    return c_in * c_out * k * k + c_out


def fc(n_in: int, n_out: int) -> int:
    return n_in * n_out + n_out


def paper_counts() -> dict[str, int]:
    """Hand arithmetic from the architecture (docs/design.md, Architecture)."""
    encoder = conv(1, 32) + conv(32, 64) + conv(64, 128) + 2 * conv(128, 128) + fc(1152, 80)
    decoder = (
        fc(80, 1152)
        + 2 * conv(128, 128)  # transConv3x3 128->128, twice
        + conv(128, 64)
        + conv(64, 32)
        + conv(32, 1, k=2)
    )
    action_encoder = fc(4, 80) + fc(80, 80)
    action_decoder = fc(80, 80) + fc(80, 4)
    branch = (
        conv(1, 32)
        + conv(32, 64)
        + conv(64, 128)
        + conv(128, 256)
        + conv(256, 512)
        + 2 * conv(512, 512)
    )
    k_head = fc(2048, 6400) + fc(6400, 6400)
    action_branch = fc(4, 80) + fc(80, 80)
    l_head = fc(2048 + 80, 6400) + fc(6400, 6400)
    return {
        "state_encoder": encoder,
        "state_decoder": decoder,
        "action_encoder": action_encoder,
        "action_decoder": action_decoder,
        "dynamics": branch + k_head + action_branch + l_head,
    }


def test_paper_parameter_counts_match_the_table() -> None:
    with torch.device("meta"):  # counts without allocating 460 MB
        model = build_model("lld", get_preset("paper").model_config)
    counts = parameter_counts(model)
    expected = paper_counts()
    assert expected["dynamics"] == 114_966_496  # the figure docs/design.md, Architecture gives
    for part, n in expected.items():
        assert counts[part] == n, part
    assert counts["total"] == sum(expected.values())


def test_paper_globally_linear_has_constant_matrices_only() -> None:
    with torch.device("meta"):
        model = build_model("global", get_preset("paper").model_config)
    assert parameter_counts(model)["dynamics"] == 80 * 80 + 80 * 80
