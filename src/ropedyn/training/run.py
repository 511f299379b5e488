"""Run folders: `train` creates or resumes one, `load_run` reads a trained model back.

    RUN_DIR/config.json            the resolved RunConfig, plus the data file it was run on:
                                   "data" (its path), "data_bytes" and "data_sha256"
    RUN_DIR/checkpoints/last.pt    model, optimizer, stage, epoch, RNG states, history
    RUN_DIR/checkpoints/best.pt    model weights of the best validation epoch so far
    RUN_DIR/metrics.csv            one row per epoch
    RUN_DIR/tb/                    TensorBoard scalars
    RUN_DIR/.lock                  while a `train` call runs: its pid (`ropedyn.lock`)

Calling `train` again on a folder with last.pt continues the run where it stopped, provided
the config is the same (device, threads and display settings may differ) and so is the data
file: the same bytes (size and SHA-256), wherever it lies now. One process at a time trains in
a run folder. A call checks everything it can before it writes or removes a file of the run
folder: the data file, the device, the autoencoders of `init_autoencoder`, and the folder's
own checkpoint and data file; a folder with results but no last.pt is refused, not restarted.

Launched by torchrun with several processes (`ropedyn.distributed.torch_ddp`), `train` runs
distributed by itself: rank 0 holds the lock, makes those checks and alone writes the run
folder; the other ranks wait for its verdict, read the same last.pt when the run resumes, and
train their share of every batch. The run folder (for resuming) and the data file must lie at
the same paths on every node.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import shutil
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from ropedyn.atomic import file_sha256, remove_stale_temps, write_json_atomic
from ropedyn.config import RunConfig, TrainConfig, config_differences
from ropedyn.data.format import DatasetError, RopeData, load_dataset
from ropedyn.data.windows import RopeWindows, split_frames
from ropedyn.devices import resolve_device  # noqa: F401  (re-exported: the run API)
from ropedyn.distributed import torch_ddp
from ropedyn.errors import Note
from ropedyn.lock import LOCK_NAME, exclusive_lock
from ropedyn.models import LatentDynamicsModel, build_model
from ropedyn.threads import set_threads
from ropedyn.training.checkpoint import (
    CheckpointError,
    check_same_config,
    load_checkpoint,
    model_from_checkpoint,
)
from ropedyn.training.trainer import Trainer, stage_plan

RUN_FILES = ("config.json", "checkpoints", "metrics.csv", "tb", "calibration.json", "evaluate")
"""What a run writes into its folder, and `force_new` removes: its config, checkpoints and
logs, the mask threshold chosen for it (`ropedyn calibrate`) and a job graph's evaluation of
it; a kept threshold would cut the new run's predictions where the old run's were best."""
DATA_KEYS = ("data", "data_bytes", "data_sha256")
"""The keys of config.json that describe the data file rather than the config."""


class RunFolderError(ValueError):
    """A run folder that a call cannot use as asked: a file in its place, results without a
    checkpoint to resume from, or another data file than the run's."""


def train(
    config: RunConfig,
    data_path: str | Path,
    run_dir: str | Path,
    force_new: bool = False,
    max_epochs_this_call: int | None = None,
) -> list[dict[str, Any]]:
    """Train (or resume) a run; returns its history, one dict per epoch so far.

    force_new: discard an existing run in run_dir instead of resuming it (only once the new
    one is known to start). max_epochs_this_call: stop after this many epochs (>= 1; the run
    stays resumable). Raises LockedError while another process trains in run_dir."""
    data_path, run_dir = Path(data_path), Path(run_dir)
    if data_path.is_dir():
        raise DatasetError(f"data file {data_path} is a directory, not a dataset file")
    if not data_path.is_file():
        raise FileNotFoundError(f"data file not found: {data_path}")
    if run_dir.exists() and not run_dir.is_dir():
        raise RunFolderError(f"{run_dir} is a file, not a run folder")
    if max_epochs_this_call is not None and max_epochs_this_call < 1:
        raise ValueError(f"max_epochs_this_call must be at least 1, got {max_epochs_this_call}")
    if not any(epochs for _, epochs in stage_plan(config.train)):
        raise ValueError("every training stage has 0 epochs: there is nothing to train")
    if torch_ddp.launched():
        return _train_distributed(config, data_path, run_dir, force_new, max_epochs_this_call)
    with _locked_run_folder(run_dir):
        resume, data_file = _check_run_folder(config, data_path, run_dir, force_new)
        device = resolve_device(config.train.device)
        trainer = _build_trainer(config, data_path, run_dir, device, resume, force_new, data_file)
        return trainer.fit(max_epochs_this_call=max_epochs_this_call)


def _train_distributed(
    config: RunConfig,
    data_path: Path,
    run_dir: Path,
    force_new: bool,
    max_epochs_this_call: int | None,
) -> list[dict[str, Any]]:
    """`train` on one rank of a torchrun launch: rank 0 checks and writes, all ranks train.

    Rank 0's verdict on the run folder is broadcast before anyone reads last.pt, so a refused
    folder (locked, another config or data file) stops every rank with rank 0's message
    instead of leaving the others waiting."""
    with torch_ddp.process_group(config.train.device) as device:
        main = torch_ddp.is_main()
        with _locked_run_folder(run_dir) if main else contextlib.nullcontext():
            resume = data_file = None
            if main:
                try:
                    resume, data_file = _check_run_folder(config, data_path, run_dir, force_new)
                except Exception as err:
                    torch_ddp.broadcast_object(("error", str(err)))
                    raise
            verdict, detail = torch_ddp.broadcast_object(("ok", resume is not None))
            if verdict == "error":
                raise torch_ddp.PeerError(f"rank 0 stopped: {detail}")
            if not main and detail:  # rank 0 resumes: so does every rank, from the same file
                resume = load_checkpoint(run_dir / "checkpoints" / "last.pt")
            writer = run_dir if main else None
            trainer = _build_trainer(
                config, data_path, writer, device, resume, force_new, data_file
            )
            torch_ddp.barrier()  # all have read last.pt before rank 0 may write it again
            return trainer.fit(max_epochs_this_call=max_epochs_this_call)


def _check_run_folder(
    config: RunConfig, data_path: Path, run_dir: Path, force_new: bool
) -> tuple[dict | None, dict[str, Any]]:
    """(last.pt to resume or None, the data file's fingerprint), with the lock held."""
    for folder in (run_dir, run_dir / "checkpoints"):
        remove_stale_temps(folder)  # left by a killed process
    data_file = data_fingerprint(data_path)
    resume = None if force_new else _resume_state(config, run_dir, data_file)
    return resume, data_file


def _build_trainer(
    config: RunConfig,
    data_path: Path,
    run_dir: Path | None,
    device: torch.device,
    resume: dict | None,
    force_new: bool,
    data_file: dict[str, Any] | None,
) -> Trainer:
    """Model, data and Trainer of a run, resumed from `resume` when given.

    run_dir None: a rank other than 0, which writes nothing (data_file is then unused)."""
    set_threads(config.train.num_threads)  # 'auto': the free cores, decided now
    torch.manual_seed(config.train.seed)  # initialisation; the trainer owns later randomness
    model = build_model(config.model, config.model_config).to(device)
    if config.train.init_autoencoder and resume is None:
        init_autoencoder(model, config, config.train.init_autoencoder)
    data = load_dataset(data_path)
    model.check_data(data)  # a file this model cannot learn from: before any stage
    train_set, val_set = training_windows(data, config.train)

    if run_dir is not None:
        if force_new:  # the new run can start: only now does the old one go
            for name in RUN_FILES:  # only what a run writes; anything else in the folder stays
                path = run_dir / name
                shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
        run_config = {**config.to_dict(), **data_file}
        write_json_atomic(run_dir / "config.json", run_config)
    trainer = Trainer(model, config, train_set, val_set, device=device, run_dir=run_dir)
    if resume is not None:
        trainer.load_state_dict(resume)  # load_state_dict moves tensors to the model's device
    return trainer


@contextlib.contextmanager
def _locked_run_folder(run_dir: Path) -> Iterator[None]:
    """Create run_dir if needed and hold its lock; a folder this call created and left empty
    (it failed before writing anything) is removed again."""
    created = not run_dir.exists()
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        with exclusive_lock(run_dir / LOCK_NAME, f"run folder {run_dir}"):
            yield
    finally:
        if created:
            with contextlib.suppress(OSError):  # rmdir refuses a folder that is not empty
                run_dir.rmdir()


def _resume_state(config: RunConfig, run_dir: Path, data_file: dict[str, Any]) -> dict | None:
    """last.pt of run_dir when it continues this config on this data file; None for a new run.

    Raises CheckpointError for another config, RunFolderError for another data file or for
    results (best.pt, rows of metrics.csv) whose last.pt is missing."""
    last = run_dir / "checkpoints" / "last.pt"
    if not last.exists():
        found = _results(run_dir)
        if found:
            raise RunFolderError(
                f"{run_dir} holds the results of a run ({', '.join(found)}) but no "
                "checkpoints/last.pt to resume it from; pass force_new=True to "
                "discard them and start a new run there"
            )
        return None
    resume = load_checkpoint(last)
    try:
        check_same_config(resume, config, last)
    except CheckpointError as err:
        raise CheckpointError(
            f"{err}. Rerun with the original settings to resume, or pass force_new=True "
            f"to start a new run in {run_dir}"
        ) from None
    check_same_data(run_dir, data_file)
    return resume


def _results(run_dir: Path) -> list[str]:
    """The results of a run in run_dir: checkpoints/best.pt, metrics.csv with a row."""
    found = []
    if (run_dir / "checkpoints" / "best.pt").exists():
        found.append("checkpoints/best.pt")
    metrics = run_dir / "metrics.csv"
    if metrics.is_file():
        with open(metrics) as fh:
            fh.readline()  # the header
            if fh.readline().strip():
                found.append("metrics.csv")
    return found


def data_fingerprint(path: str | Path) -> dict[str, Any]:
    """{"data": path, "data_bytes": size, "data_sha256": hex digest} of a data file."""
    path = Path(path)
    return {"data": str(path), "data_bytes": path.stat().st_size, "data_sha256": file_sha256(path)}


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 of the installed package's source (every .py file, by path and bytes): results
    kept to be reused (planned trials, evaluations) are reused only by the code that made
    them, so that a changed metric or model is never answered from an older result."""
    import hashlib

    import ropedyn

    root = Path(ropedyn.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def checkpoint_fingerprint(run_dir: str | Path, which: str = "best") -> dict[str, Any]:
    """What names a run's weights without reading them: a shipped model's manifest entry (its
    SHA-256), a run folder's checkpoint by its resolved path, size and modification time.
    Results kept for a run (planned trials, evaluations) are reused only under the same one."""
    from ropedyn import pretrained

    if pretrained.is_pretrained(run_dir):
        name = str(run_dir)[len(pretrained.PREFIX) :]
        return {"run": str(run_dir), "pretrained": pretrained.entry(name)}
    file = Path(run_dir) / "checkpoints" / f"{which}.pt"
    found = file.stat()
    return {
        "run": str(run_dir),
        "file": str(file.resolve()),
        "bytes": found.st_size,
        "mtime_ns": found.st_mtime_ns,
    }


def check_same_data(run_dir: str | Path, data_file: dict[str, Any]) -> None:
    """Raise RunFolderError when `data_file` (a data_fingerprint) is not the data file that
    RUN_DIR/config.json names: the same bytes, wherever they lie now.

    A config.json from before runs recorded a digest is compared by path, and by content
    when its file still exists."""
    run_dir = Path(run_dir)
    path = run_dir / "config.json"
    try:
        recorded = json.loads(path.read_text())
    except FileNotFoundError:
        return  # nothing recorded to compare with
    except ValueError as err:
        message = f"{path} is not valid JSON ({err}); the run's data file cannot be checked"
        raise RunFolderError(message) from None
    old = {key: recorded.get(key) for key in DATA_KEYS}
    if old["data"] is None:
        return
    if old["data_sha256"] is None:
        if old["data"] == data_file["data"]:
            return
        if not Path(old["data"]).is_file():
            raise RunFolderError(
                f"{run_dir} was trained on {old['data']}, which is gone, so {data_file['data']} "
                "cannot be checked against it; resume with the original file, or pass "
                "force_new=True to start a new run"
            )
        old = data_fingerprint(old["data"])
    if any(old[key] != data_file[key] for key in ("data_bytes", "data_sha256")):
        raise RunFolderError(
            f"{run_dir} was trained on {old['data']} ({_describe(old)}), and {data_file['data']} "
            f"is another file ({_describe(data_file)}); resume with the original data file, or "
            "pass force_new=True to start a new run on this one"
        )


def _describe(data_file: dict[str, Any]) -> str:
    return f"{data_file['data_bytes']:,} bytes, sha256 {str(data_file['data_sha256'])[:12]}"


def training_windows(
    data: RopeData, train: TrainConfig, k: int | None = None
) -> tuple[RopeWindows, RopeWindows]:
    """The train split's windows, augmented as `train` says, and the val split's, plain.

    With `train.augment_world` N > 0 the training windows come from the train split's episodes
    and N rigid copies of each (`ropedyn.data.rigid`); validation stays the file's own episodes.
    A file that cannot be copied (an imported one, without centrelines; one split by frames)
    trains on its own training frames, with a `Note` that says why.

    k: transitions per window; None takes `train.window`."""
    k = train.window if k is None else k
    train_data, split = data, "train"
    copied = _with_rigid_copies(data, train) if train.augment_world else None
    if copied is not None:  # the train split's episodes and their copies, nothing else
        train_data, split = copied, "all"
    train_set = RopeWindows(
        train_data,
        k=k,
        split=split,
        augment=train.augment,
        seed=train.seed,
        max_shift=train.augment_shift,
        vflip=train.augment_vflip,
    )
    return train_set, RopeWindows(data, k=k, split="val", augment=False, seed=train.seed)


def _with_rigid_copies(data: RopeData, train: TrainConfig) -> RopeData | None:
    """The train split's episodes and their copies; None, with a Note, where there can be none."""
    from ropedyn.data.rigid import missing_for_copies, with_rigid_copies

    split = split_frames(data)
    why = missing_for_copies(data)
    if why is None and split.by != "episodes":
        why = (
            f"copies are made of whole training episodes and this file is split by frames "
            f"({split.describe('train')}): simulate more episodes"
        )
    if why is not None:
        warnings.warn(
            f"train.augment_world {train.augment_world}: no rigid copies, since {why}; training "
            "on the file's own training frames (set augment_world 0 to silence this)",
            Note,
            stacklevel=4,
        )
        return None
    return with_rigid_copies(data, split.episodes["train"], train.augment_world, train.seed)[0]


AUTOENCODER_FIELDS = (
    "latent_state",
    "latent_action",
    "latent_activation",
    "encoder_channels",
    "decoder_channels",
    "encoder_coords",
    "decoder_refine",
    "decoder_start",
    "action_hidden",
    "normalize_action_input",
    "theta_as_trig",
)
"""ModelConfig fields that must agree for one run's autoencoders to be another's."""


def init_autoencoder(model: LatentDynamicsModel, config: RunConfig, source: str | Path) -> None:
    """Load the state (and action) autoencoders of `source` (a run folder, a checkpoint file
    or 'pretrained:NAME', weights shipped in the package) into `model`. Raises ValueError
    naming what differs when they are not the same networks, FileNotFoundError /
    CheckpointError when the source is missing or unreadable."""
    from ropedyn import pretrained

    if pretrained.is_pretrained(source):
        path: str | Path = str(source)
        donor, donor_config = pretrained.load(str(source))
    else:
        path = Path(source)
        if path.is_dir():
            path = path / "checkpoints" / "best.pt"
        if not path.is_file():
            raise FileNotFoundError(f"init_autoencoder: no checkpoint at {path}")
        donor, donor_config = model_from_checkpoint(path)
    differ = [
        f"{name}: {getattr(donor_config.model_config, name)!r} there, "
        f"{getattr(config.model_config, name)!r} here"
        for name in AUTOENCODER_FIELDS
        if getattr(donor_config.model_config, name) != getattr(config.model_config, name)
    ]
    if differ:
        raise ValueError(f"init_autoencoder {path}: other autoencoders ({'; '.join(differ)})")
    mine, theirs = model.module_groups(), donor.module_groups()
    parts = [name for name in model.AUTOENCODER_PARTS if name in mine]
    missing = [name for name in parts if name not in theirs]
    if missing:
        raise ValueError(
            f"init_autoencoder {path}: its {donor_config.model} model has no {', '.join(missing)}"
        )
    for name in parts:
        try:
            if hasattr(mine[name], "init_from_point_encoder") and type(mine[name]) is not type(
                theirs[name]
            ):  # E2C's Gaussian encoder from another model's state encoder
                mine[name].init_from_point_encoder(theirs[name])
            else:
                mine[name].load_state_dict(theirs[name].state_dict())
        except (RuntimeError, ValueError) as err:
            raise ValueError(f"init_autoencoder {path}: {name} does not fit: {err}") from None


def load_run(
    run_dir: str | Path, which: str = "best", device: str | torch.device = "cpu"
) -> tuple[LatentDynamicsModel, RunConfig]:
    """The model of a run folder ('best' or 'last' checkpoint), in eval mode, and its config;
    run_dir 'pretrained:NAME' loads the weights shipped in the package (`ropedyn.pretrained`).

    The config is the checkpoint's own (the one its weights were trained with); a
    RUN_DIR/config.json that disagrees with it, or cannot be read, gives a `Note` warning.
    Raises ValueError for a device this machine lacks (`resolve_device`), CheckpointError
    for an unreadable checkpoint or one with NaN or infinite weights."""
    if isinstance(run_dir, bytes) or not isinstance(run_dir, (str, os.PathLike)):
        raise TypeError(
            f"run_dir must be a run folder's path or 'pretrained:NAME', got "
            f"{type(run_dir).__name__} {run_dir!r}"
        )
    if which not in ("best", "last"):
        raise ValueError(f"which={which!r}: must be 'best' or 'last'")
    from ropedyn import pretrained

    if pretrained.is_pretrained(run_dir):  # 'pretrained:NAME': weights shipped in the package
        return pretrained.load(str(run_dir), device)
    device = resolve_device(device)  # a bad device is named, not blamed on the checkpoint
    path = Path(run_dir) / "checkpoints" / f"{which}.pt"
    model, config = model_from_checkpoint(path, device)
    note = config_json_note(run_dir, config, path)
    if note is not None:
        warnings.warn(note, Note, stacklevel=2)
    return model, config


def config_json_note(run_dir: str | Path, config: RunConfig, checkpoint: str | Path) -> str | None:
    """Why RUN_DIR/config.json disagrees with `config` (the checkpoint's), or None.

    Runtime fields (device, threads, display) and the data file's keys are not compared; a
    missing config.json is not a disagreement."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        return None
    try:
        recorded = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        return f"{path} cannot be read ({err}); using the config inside {checkpoint}"
    if not isinstance(recorded, dict):
        return f"{path} holds no config object; using the config inside {checkpoint}"
    recorded = {k: v for k, v in recorded.items() if k not in DATA_KEYS}
    try:  # parsed, so that keys added since it was written take their defaults on both sides
        recorded = RunConfig.from_dict(recorded).to_dict()
    except (TypeError, ValueError):
        pass  # compared raw: the differences show what is wrong with it
    differ = config_differences(recorded, config.to_dict())
    if not differ:
        return None
    shown = "; ".join(differ[:5]) + ("; ..." if len(differ) > 5 else "")
    return (
        f"{path} disagrees with the config inside {checkpoint} ({shown}; config.json first); "
        "using the checkpoint's, which its weights were trained with"
    )


def read_run_config(run_dir: str | Path) -> RunConfig:
    """RunConfig from RUN_DIR/config.json."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"no config.json in run folder {run_dir}")
    try:
        d = json.loads(path.read_text())
    except ValueError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from None
    if not isinstance(d, dict):
        raise ValueError(f"{path} holds {type(d).__name__}, not a config object")
    for key in DATA_KEYS:
        d.pop(key, None)
    try:
        return RunConfig.from_dict(d)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{path}: {err}") from None
