"""Parameters of each part of a model and FLOPs of one prediction.

FLOPs are counted by torch.utils.flop_counter (2 per multiply-add of convolutions, transposed
convolutions and matrix products; activations and pooling are not counted), for one sample:

    image step   encode x, encode u, one transition, decode   (what `step` does)
    latent step  encode u, one transition                     (one step of a latent rollout)
    decode       decode one latent state
"""

from __future__ import annotations

from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode

from ropedyn.config import preset_for
from ropedyn.models.base import LatentDynamicsModel
from ropedyn.models.registry import build_model


def parameter_counts(model: LatentDynamicsModel) -> dict[str, int]:
    """Parameters per named part, plus 'total'."""
    counts = {
        name: sum(p.numel() for p in m.parameters()) for name, m in model.module_groups().items()
    }
    counts["total"] = sum(p.numel() for p in model.parameters())
    return counts


def _flops(fn: Any) -> int:
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def step_flops(model: LatentDynamicsModel) -> dict[str, int]:
    """FLOPs of one image step, one latent step and one decode, for a batch of one."""
    model = model.eval()
    x = torch.zeros(1, 1, 50, 50)
    u = torch.tensor([[25.0, 25.0, 0.08, 1.0]])
    g = model.encode(x)
    return {
        "image step": _flops(lambda: model.step(x, u)),
        "latent step": _flops(
            lambda: model.transition(g, u, None if model.supports_latent_rollout else x)
        ),
        "decode": _flops(lambda: model.decode(g)),
    }


def summary_table(name: str, preset: str, overrides: dict[str, Any] | None = None) -> str:
    """The printed summary of model `name` built from `preset` (with config overrides)."""
    config = preset_for(preset, name).with_overrides(overrides or {})
    model = build_model(name, config.model_config)
    lines = [f"model {name}, preset {preset}", f"{'part':<16}{'parameters':>16}"]
    for part, n in parameter_counts(model).items():
        lines.append(f"{part:<16}{n:>16,}")
    lines.append("")
    lines.append(f"{'one prediction':<16}{'FLOPs':>16}")
    for what, n in step_flops(model).items():
        lines.append(f"{what:<16}{n:>16,}")
    stays = model.supports_latent_rollout and not model.decoder_sees_previous_mask
    rollout = "stays in latent space" if stays else "decodes every step"
    lines.append(f"latent rollout: {rollout}")
    return "\n".join(lines)
