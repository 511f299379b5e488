"""Training with PyTorch DistributedDataParallel: the process group of a `torchrun` launch.

    torchrun --standalone --nproc-per-node 2 -m ropedyn train --data rope.h5 --out runs/lld

torchrun starts one process per rank and tells each, through its environment, who it is
(RANK, LOCAL_RANK, WORLD_SIZE) and where to meet (MASTER_ADDR, MASTER_PORT). `launched()`
reads that environment, `process_group()` joins the group for the length of a `train` call
(gloo on the CPU, NCCL on CUDA with one GPU per process, cuda:LOCAL_RANK) and leaves it
again. The helpers below answer "rank 0, world size 1" when no group exists, so the
trainer calls them unconditionally and the single-process path stays what it was.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping
from typing import Any

import torch
import torch.distributed as dist

from ropedyn.errors import CommandError


class PeerError(CommandError):
    """Another rank failed (rank 0's checks of the run folder); this rank stops with it."""


def launched() -> bool:
    """Whether this process is one of several that torchrun started (WORLD_SIZE > 1).

    torchrun with one process sets WORLD_SIZE=1: that run is a plain single-process one."""
    try:
        return int(os.environ.get("WORLD_SIZE", "1")) > 1
    except ValueError:
        return False


def active() -> bool:
    """Whether a process group is initialised (with any world size)."""
    return dist.is_available() and dist.is_initialized()


def rank() -> int:
    """This process's global rank: the group's, else torchrun's RANK, else 0."""
    if active():
        return dist.get_rank()
    return int(os.environ.get("RANK", "0")) if launched() else 0


def world_size() -> int:
    """Processes in the group; 1 without one."""
    return dist.get_world_size() if active() else 1


def local_rank() -> int:
    """This process's rank on its node (torchrun's LOCAL_RANK): its GPU index."""
    return int(os.environ.get("LOCAL_RANK", "0")) if launched() else 0


def is_main() -> bool:
    """Rank 0, the one process that writes the run folder."""
    return rank() == 0


def rank_device(name: str | torch.device) -> torch.device:
    """The device of this rank for a run configured with device `name`.

    'cuda' (and 'auto' where CUDA exists) becomes cuda:LOCAL_RANK, one GPU per process; a
    fixed 'cuda:N' would put every rank on one GPU, which NCCL refuses, so it is a ValueError.
    Anything else is checked by `ropedyn.devices.resolve_device`."""
    from ropedyn.devices import resolve_device

    text = str(name)
    if text.startswith("cuda:") and launched():
        raise ValueError(
            f"device={text!r} under torchrun would put every process on one GPU; use "
            "device 'cuda' or 'auto' (each process takes cuda:LOCAL_RANK)"
        )
    device = resolve_device(text)
    if device.type == "cuda":
        device = torch.device("cuda", local_rank())
        torch.cuda.set_device(device)
    return device


@contextlib.contextmanager
def process_group(device_name: str | torch.device) -> Iterator[torch.device]:
    """Join torchrun's process group for the block; yields this rank's device.

    A group that already exists (the caller made it) is used as it is and left open. A block
    that ends normally waits for every rank before the group is destroyed: a rank destroying
    it while another is still in its last collective can leave that one hanging. One that
    raises leaves at once (no collective on an error path)."""
    device = rank_device(device_name)
    if active():
        yield device
        return
    backend = "nccl" if device.type == "cuda" else "gloo"
    dist.init_process_group(backend=backend, init_method="env://")
    try:
        yield device
        barrier()
    finally:
        teardown()


def teardown() -> None:
    """Leave the process group (no collective: safe on an error path)."""
    if active():
        dist.destroy_process_group()


def barrier() -> None:
    """Wait for every rank; nothing to wait for without a group."""
    if world_size() > 1:
        dist.barrier()


def broadcast_object(obj: Any, src: int = 0) -> Any:
    """`obj` of rank `src` on every rank (pickled); obj itself without a group."""
    if world_size() == 1:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=src)
    return box[0]


def all_reduce_sum(
    values: Mapping[str, float | torch.Tensor], device: torch.device | str = "cpu"
) -> dict[str, float]:
    """The sum over ranks of each value; every rank must pass the same keys.

    Gathered and summed in rank order (float64) rather than all-reduced, so that every rank
    gets bit-identical floats: the trainer's early-stopping decisions compare them, and ranks
    that decided differently would wait for each other forever. device: where the tensors
    meet (the rank's CUDA device under NCCL)."""
    keys = sorted(values)
    local = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=device)
    if world_size() > 1:
        parts = [torch.empty_like(local) for _ in range(world_size())]
        dist.all_gather(parts, local)
        local = torch.stack(parts).sum(dim=0)
    return dict(zip(keys, local.tolist(), strict=True))
