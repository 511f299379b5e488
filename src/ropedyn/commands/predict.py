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

from ropedyn.commands import options
from ropedyn.data.windows import SPLITS
from ropedyn.errors import CommandError
from ropedyn.evaluation.rollouts import MODES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add = parser.add_argument
    add("--run", required=True, help="run folder written by `ropedyn train`")
    add("--data", required=True, help="HDF5 dataset file")
    add("--index", type=int, required=True, help="window index within the split (0..N-1)")
    add("--steps", type=int, default=10, help="prediction steps k (default: 10)")
    options.add_out(parser, "PNG file to write")
    add("--mode", choices=MODES, default="image", help="rollout mode (default: image, the paper's)")
    add("--split", choices=SPLITS, default="test", help="split of the data file (default: test)")
    options.add_checkpoint(parser)
    options.add_device(parser)
    options.add_threads(parser)


def run(args: argparse.Namespace) -> int:
    from ropedyn.data.format import load_dataset
    from ropedyn.evaluation.figures import draw_rollout
    from ropedyn.evaluation.metrics import iou
    from ropedyn.evaluation.rollouts import predict_windows

    options.check_outside_package(Path(args.out))

    options.set_threads(args.threads)
    model = options.load_checked_run(args.run, args.checkpoint, args.device)[0]
    windows = options.open_windows(load_dataset(args.data), args.steps, args.split, args.data)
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
