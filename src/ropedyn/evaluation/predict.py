"""`ropedyn predict`: draw one multi-step rollout of a trained run beside the ground truth.

    ropedyn predict --run runs/lld --data rope.h5 --index 0 --steps 10 --out rollout.png

--index I picks window I of the split: the windows are every run of --steps consecutive valid
transitions inside one episode of the split, in frame order (`ropedyn.data.windows`), numbered
0..N-1 (the message for an index out of range says N). The figure has two rows: the true masks
x(0..k), and x(0) followed by the predictions, each titled with its step's IoU.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ropedyn.cli import CommandError
from ropedyn.config import DEFAULT_THREADS, DEVICES, RunConfig
from ropedyn.data.format import RopeData
from ropedyn.data.windows import SPLITS, RopeWindows
from ropedyn.evaluation.rollouts import MODES
from ropedyn.models import LatentDynamicsModel


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add = parser.add_argument
    add("--run", required=True, help="run folder written by `ropedyn train`")
    add("--data", required=True, help="HDF5 dataset file")
    add("--index", type=int, required=True, help="window index within the split (0..N-1)")
    add("--steps", type=int, default=10, help="prediction steps k (default: 10)")
    add("--out", required=True, help="PNG file to write")
    add("--mode", choices=MODES, default="image", help="rollout mode (default: image, the paper's)")
    add("--split", choices=SPLITS, default="test", help="split of the data file (default: test)")
    add("--checkpoint", choices=("best", "last"), default="best", help="default: best")
    add("--device", choices=DEVICES, default="auto", help="auto: CUDA when available, else CPU")
    add_threads_argument(parser)


def add_threads_argument(parser: argparse.ArgumentParser) -> None:
    """--threads of `predict` and `evaluate` (docs/reliability.md, "Threads")."""
    parser.add_argument(
        "--threads",
        type=int,
        default=DEFAULT_THREADS,
        help=f"torch CPU threads (default {DEFAULT_THREADS}, safe on a busy machine; 0: torch's "
        "default, one per core)",
    )


def set_threads(threads: int) -> None:
    """Apply --threads (0 leaves torch's default); a negative count is a CommandError."""
    import torch

    if threads < 0:
        raise CommandError(f"--threads must be >= 0 (0: torch's default), got {threads}")
    if threads > 0:
        torch.set_num_threads(threads)


def open_windows(data: RopeData, steps: int, split: str, path: str | Path) -> RopeWindows:
    """The split's windows of `steps` transitions; a CommandError when there are none."""
    if steps < 1:
        raise CommandError(f"--steps must be at least 1, got {steps}")
    try:
        return RopeWindows(data, k=steps, split=split, augment=False)
    except ValueError as err:
        raise CommandError(
            f"{path}: {err}; try fewer --steps or another --split (e.g. 'all')"
        ) from None


def check_run(run: str | Path, checkpoint: str) -> Path:
    """The run folder as a Path; a CommandError when it or its checkpoint is missing."""
    run = Path(run)
    if not run.is_dir():
        raise CommandError(f"run folder not found: {run}")
    if not (run / "checkpoints" / f"{checkpoint}.pt").is_file():
        raise CommandError(
            f"run folder {run} has no checkpoints/{checkpoint}.pt (not trained yet?)"
        )
    return run


def load_model(
    run: str | Path, checkpoint: str, device: str
) -> tuple[LatentDynamicsModel, RunConfig]:
    """`load_run` (model in eval mode, config) after `check_run`."""
    from ropedyn.training.run import load_run, resolve_device

    return load_run(check_run(run, checkpoint), checkpoint, resolve_device(device))


def run(args: argparse.Namespace) -> int:
    from ropedyn.data.format import load_dataset
    from ropedyn.evaluation.figures import draw_rollout
    from ropedyn.evaluation.metrics import iou
    from ropedyn.evaluation.rollouts import predict_windows

    set_threads(args.threads)
    model = load_model(args.run, args.checkpoint, args.device)[0]
    windows = open_windows(load_dataset(args.data), args.steps, args.split, args.data)
    n = len(windows)
    if not 0 <= args.index < n:
        raise CommandError(
            f"--index {args.index} is out of range: split {args.split!r} of {args.data} has "
            f"{n} windows of {args.steps} transitions (indices 0..{n - 1})"
        )
    masks, actions = windows.batch([args.index])  # 1 x (k+1) x 1 x 50 x 50, 1 x k x 4
    pred = predict_windows(model, masks, actions, mode=args.mode)[0]  # k x 1 x 50 x 50
    ious = iou(pred, masks[0, 1:]).tolist()
    start = int(windows.starts[args.index])
    title = (
        f"{Path(args.run).resolve().name}: {args.split} window {args.index} (frames {start}.."
        f"{start + args.steps}), {args.mode} rollout"
    )
    out = draw_rollout(masks[0, :, 0].numpy(), pred[:, 0].numpy(), ious, args.out, title)
    print(f"wrote {out}: IoU at step 1 {ious[0]:.3f}, at step {args.steps} {ious[-1]:.3f}")
    return 0
