"""How well a run's autoencoder reproduces the true frames, and how many latent units it uses.

The reconstruction of a mask x is decode(encode(x)), without any dynamics: an upper bound on
what the model's predictions can look like, and the first thing to check when they are poor.
Scores are the per-step metrics' own (`ropedyn.evaluation.metrics`): IoU and Chamfer distance of
the masks binarised at 0.5, and the BCE as a mean over the 2500 pixels (`pixel_bce`).

A latent unit (one of the p components of g = encode(x)) is live when its value varies over the
frames: population std > LIVE_STD. A unit that is constant everywhere, such as a ReLU output
that is 0 on every frame, carries no information about the mask.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ropedyn.data.windows import RopeWindows
from ropedyn.evaluation.metrics import chamfer_px, iou, pixel_bce
from ropedyn.evaluation.rollouts import eval_mode, module_device
from ropedyn.masks import MASK_SHAPE
from ropedyn.models.base import LatentDynamicsModel

LIVE_STD = 1e-6
"""A latent unit is live when its std over the evaluated frames exceeds this."""
RECONSTRUCTION_METRICS = ("iou", "chamfer_px", "bce")


def window_frames(windows: RopeWindows, indices: np.ndarray) -> np.ndarray:
    """Sorted distinct frame indices (into windows.data) of x(0..k) of the windows `indices`."""
    indices = np.asarray(indices, dtype=np.int64)
    if indices.ndim != 1:
        raise ValueError(f"indices must be one-dimensional, got shape {indices.shape}")
    return np.unique(windows.starts[indices][:, None] + np.arange(windows.k + 1))


def reconstruct(
    model: LatentDynamicsModel,
    masks: torch.Tensor,
    batch_size: int = 256,
    threshold: float = 0.5,
    cuts: Sequence[float] = (),
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Per-frame scores of decode(encode(x)) against x, and the latent states encode(x); a
    reconstructed pixel is rope above `threshold` (the run's, `ropedyn.evaluation.calibration`).
    cuts: more thresholds at which to score IoU in the same pass, as scores["iou_by_cut"],
    N x len(cuts) (absent when cuts is empty), so that choosing a cut decodes the frames once.

    masks: N x 1 x 50 x 50 true (binary) masks, of any dtype (each chunk of batch_size frames
    is made float and moved to the model's device on its own, so uint8 masks stay small).
    Runs under torch.no_grad in eval mode (restored afterwards). Returns ({"iou", "chamfer_px",
    "bce"} -> N float tensors, latents N x p float32), both on the CPU."""
    if not isinstance(masks, torch.Tensor):
        raise TypeError(f"masks must be a torch.Tensor, got {type(masks).__name__}")
    if masks.ndim != 4 or tuple(masks.shape[1:]) != MASK_SHAPE:
        raise ValueError(f"masks must have shape N x 1 x 50 x 50, got {tuple(masks.shape)}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be at least 1, got {batch_size}")
    cuts = tuple(float(c) for c in cuts)
    if not all(0.0 < c < 1.0 for c in cuts):
        raise ValueError(f"cuts must lie strictly between 0 and 1, got {cuts}")
    device = module_device(model)
    names = (*RECONSTRUCTION_METRICS, "iou_by_cut") if cuts else RECONSTRUCTION_METRICS
    parts: dict[str, list[torch.Tensor]] = {name: [] for name in names}
    latents = []
    with eval_mode(model):
        for lo in range(0, masks.shape[0], batch_size):
            x = masks[lo : lo + batch_size].to(device=device, dtype=torch.float32)
            g = model.encode(x)
            if g.ndim != 2 or g.shape[0] != x.shape[0]:
                raise ValueError(
                    f"encode of {x.shape[0]} masks must return {x.shape[0]} x p, got "
                    f"{tuple(g.shape)}"
                )
            recon = model.decode(g).cpu()
            x = x.cpu()
            parts["iou"].append(iou(recon, x, threshold))
            parts["chamfer_px"].append(chamfer_px(recon, x, threshold))
            parts["bce"].append(pixel_bce(recon, x))
            if cuts:
                parts["iou_by_cut"].append(torch.stack([iou(recon, x, c) for c in cuts], dim=1))
            latents.append(g.float().cpu())
    empty = {"iou_by_cut": torch.zeros(0, len(cuts))}
    scores = {
        name: torch.cat(v) if v else empty.get(name, torch.zeros(0)) for name, v in parts.items()
    }
    return scores, torch.cat(latents) if latents else torch.zeros(0, 0)


def live_units(latents: torch.Tensor, tol: float = LIVE_STD) -> dict[str, int]:
    """{"total": p, "live": units whose population std over the N rows exceeds tol}.

    latents: N x p, N >= 1 (with N = 1 every unit is constant, so none is live)."""
    if latents.ndim != 2 or latents.shape[0] < 1:
        raise ValueError(f"latents must have shape N x p with N >= 1, got {tuple(latents.shape)}")
    std = latents.double().std(dim=0, correction=0)
    return {"total": int(latents.shape[1]), "live": int((std > tol).sum())}


def reconstruction_summary(
    model: LatentDynamicsModel,
    windows: RopeWindows,
    indices: np.ndarray,
    batch_size: int = 256,
    threshold: float = 0.5,
) -> dict[str, dict[str, float | int]]:
    """The run entry's "reconstruction" and "latent_units" of the windows `indices`.

    Every distinct frame x(0..k) of those windows is reconstructed once (`window_frames`).
    Returns {"reconstruction": {"iou", "chamfer_px", "bce": means over the frames, "n_frames"},
    "latent_units": {"total", "live"}}."""
    frames = window_frames(windows, indices)
    if len(frames) == 0:
        raise ValueError("reconstruction needs at least one window, got no indices")
    masks = torch.from_numpy(np.ascontiguousarray(windows.data.masks[frames]))[:, None]
    scores, latents = reconstruct(model, masks, batch_size, threshold)
    summary: dict[str, float | int] = {
        name: float(scores[name].double().mean()) for name in RECONSTRUCTION_METRICS
    }
    summary["n_frames"] = int(len(frames))
    return {"reconstruction": summary, "latent_units": live_units(latents)}
