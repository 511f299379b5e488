"""Write a run folder's weights into the package as pretrained weights, with a manifest entry.

    python -m ropedyn.pretrained.export --run runs/lld --name default \
        --made-by "ropedyn train --data train20k.h5 --out runs/lld ..." --data train20k.h5

The weights go to src/ropedyn/pretrained/NAME.safetensors (tensors only) and manifest.json
gets NAME's entry: the file's sha256 and size, the run's config, the commands that made it,
the training data's settings (transitions, seed, simulator data version, MuJoCo) and sha256,
and the code version (ropedyn's version and the git commit the export ran at), and the run's
mask threshold (RUN/calibration.json, `ropedyn calibrate`) where it has one.
"""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
from pathlib import Path

from ropedyn import pretrained
from ropedyn.atomic import atomic_path, write_json_atomic


def main(argv: list[str] | None = None) -> int:
    from safetensors.torch import save_file

    from ropedyn import __version__
    from ropedyn.data.format import load_dataset
    from ropedyn.training.run import load_run

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True)
    p.add_argument("--name", required=True)
    p.add_argument("--which", default="best", choices=("best", "last"))
    p.add_argument("--data", required=True, help="the training data file")
    p.add_argument("--data-seed", type=int, required=True, help="the seed it was simulated with")
    p.add_argument("--made-by", action="append", required=True, help="a command that made it")
    p.add_argument("--note", default="")
    args = p.parse_args(argv)

    model, config = load_run(args.run, args.which, "cpu")
    folder = Path(str(pretrained._folder()))
    file = folder / f"{args.name}.safetensors"
    state = {k: v.detach().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(file) as tmp:
        save_file(state, str(tmp))
    data = load_dataset(args.data)
    settings = {k: v for k, v in data.settings.items() if k != "sim"}
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=folder
    ).stdout.strip()
    manifest_path = folder / pretrained.MANIFEST
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {"format": 1}
    manifest.setdefault("weights", {})[args.name] = {
        "file": file.name,
        "sha256": pretrained.sha256(file),
        "bytes": file.stat().st_size,
        "model": config.model,
        "preset": config.preset,
        "config": config.to_dict(),
        "made_by": args.made_by,
        "checkpoint": args.which,
        "data": {
            "file": Path(args.data).name,
            "sha256": pretrained.sha256(Path(args.data)),
            "seed": args.data_seed,
            **settings,
        },
        "code_version": {"ropedyn": __version__, "exported_at_commit": commit},
        "exported": datetime.date.today().isoformat(),
        "note": args.note,
    }
    from ropedyn.evaluation.calibration import FILE, read_calibration

    calibration = Path(args.run) / FILE  # its mask threshold travels with it
    if calibration.is_file():
        chosen = read_calibration(calibration)
        manifest["weights"][args.name]["calibration"] = {
            "threshold": chosen["threshold"],
            "split": chosen.get("split"),
            "data": Path(str(chosen.get("data", ""))).name,
            "iou_step1": max(chosen.get("iou_step1", [float("nan")])),
            "iou_step1_at_0.5": chosen.get("iou_step1_at_0.5"),
        }
    write_json_atomic(manifest_path, manifest)
    print(f"wrote {file} ({file.stat().st_size} bytes) and its entry in {manifest_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
