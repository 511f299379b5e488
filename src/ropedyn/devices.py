"""Which torch device a name means on this machine (`resolve_device`).

A ground-floor module: training, evaluation, planning, the shipped weights and the DDP helpers
all choose devices through it, and it imports nothing of ropedyn.
"""

from __future__ import annotations

import torch


def resolve_device(name: str | torch.device) -> torch.device:
    """'auto' -> CUDA when available, else CPU; any other name must be a device this machine
    has. An unknown name ('tpu') or an unavailable device ('cuda' without CUDA, 'cuda:3' with
    one GPU, 'mps' off a Mac) is a ValueError naming the device, before any file is read."""
    text = str(name)
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(text)
    except (RuntimeError, ValueError):  # torch lists every device type it knows: too long
        raise ValueError(
            f"device={text!r} is not a torch device (use cpu, cuda, cuda:N or auto)"
        ) from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device={text!r} was asked for, but this torch build sees no CUDA device"
            )
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise ValueError(f"device={text!r}: this machine has {count} CUDA device(s)")
    elif device.type == "meta":
        raise ValueError("device='meta' holds no weights; use cpu, cuda, cuda:N or auto")
    elif device.type != "cpu":
        try:
            torch.empty(1, device=device)
        except Exception as err:  # torch raises RuntimeError, AssertionError, ... by backend
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise ValueError(f"device={text!r} is not available here: {first}") from None
    return device
