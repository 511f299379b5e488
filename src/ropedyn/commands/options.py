"""Flags that several commands share, each defined once, and the checks that go with them.

--runs RUN_DIR ... [--names NAME ...]   trained run folders (evaluate, plan)
--checkpoint {best,last}                which checkpoint of a run (predict, evaluate, plan)
--device DEVICE                         auto (CUDA when available, else CPU), cpu, cuda, ...
--threads auto|N                        torch CPU threads (docs/reliability.md, "Threads")
--seed N                                the one seed of a command
--out PATH                              what a command writes
--set KEY=VALUE ...                     any config field (train, simulate, plan), `set_values`
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ropedyn.config import DEFAULT_THREADS
from ropedyn.errors import CommandError, SettingError
from ropedyn.threads import check_threads as threads_ok
from ropedyn.threads import parse_threads
from ropedyn.threads import set_threads as apply_threads

CHECKPOINTS = ("best", "last")


def add_runs(parser: argparse.ArgumentParser, required: bool = True, help: str = "") -> None:
    """--runs (one or more run folders) and --names (one name per run)."""
    add = parser.add_argument
    add(
        "--runs",
        nargs="+",
        required=required,
        default=[],
        metavar="RUN_DIR",
        help=help or "trained run folders, in the order to report them",
    )
    add("--names", nargs="+", help="one name per run (default: the run folders' names)")


def add_checkpoint(parser: argparse.ArgumentParser, *aliases: str) -> None:
    """--checkpoint {best,last} (args.checkpoint), also spelled as each of `aliases`."""
    parser.add_argument(
        "--checkpoint",
        *aliases,
        dest="checkpoint",
        choices=CHECKPOINTS,
        default="best",
        help="checkpoint to load (default: best)",
    )


def add_device(parser: argparse.ArgumentParser) -> None:
    """--device; checked by `ropedyn.training.resolve_device` where it is used."""
    parser.add_argument(
        "--device",
        default="auto",
        help="torch device: auto (CUDA when available, else CPU), cpu, cuda or cuda:N "
        "(default: auto)",
    )


def add_threads(
    parser: argparse.ArgumentParser, default: int | str | None = DEFAULT_THREADS
) -> None:
    """--threads; `default` None leaves the count to the config preset."""
    shown = "the preset's" if default is None else default
    parser.add_argument(
        "--threads",
        type=_threads,
        default=default,
        help="torch CPU threads: auto (the cores the machine's load leaves free, at least one), "
        f"a count, or 0 for torch's default of one per core (default: {shown})",
    )


def _threads(text: str) -> int | str:
    try:
        return parse_threads(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err).removeprefix("threads ")) from None


def add_seed(parser: argparse.ArgumentParser, default: int | None = 0, help: str = "") -> None:
    """--seed; `default` None leaves the seed to the config preset."""
    shown = "the preset's" if default is None else str(default)
    text = f"{help} (default: {shown})" if help else f"random seed (default: {shown})"
    parser.add_argument("--seed", type=int, default=default, help=text)


def add_out(parser: argparse.ArgumentParser, help: str, default: Path | None = None) -> None:
    """--out PATH, required unless it has a default."""
    parser.add_argument("--out", type=Path, required=default is None, default=default, help=help)


def set_threads(threads: int | str) -> int:
    """Apply --threads (`ropedyn.threads.set_threads`); a bad count is a CommandError."""
    check_threads(threads)
    return apply_threads(threads)


def check_threads(threads: int | str) -> None:
    try:
        threads_ok(threads)
    except ValueError as err:
        raise CommandError("--" + str(err)) from None


def check_out_folder(out: Path, run_folder: bool = False) -> None:
    """--out must be a folder or not exist yet, outside the installed package; unless the
    command writes a run folder (`run_folder`), not a trained run's folder (results written
    there would replace the run's own metrics.csv)."""
    out = Path(out)
    check_outside_package(out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {out} is a file, not a folder")
    if not run_folder and (out / "checkpoints").is_dir() and (out / "config.json").is_file():
        raise CommandError(
            f"--out {out} is a trained run's folder (it holds checkpoints/ and config.json); "
            "give this command a folder of its own"
        )


def check_outside_package(out: Path) -> None:
    """A CommandError when `out` lies inside the installed ropedyn package, whose files an
    upgrade replaces (and whose shipped weights a write could corrupt)."""
    import ropedyn

    package = Path(ropedyn.__file__).resolve().parent
    try:
        Path(out).resolve().relative_to(package)
    except ValueError:
        return
    raise CommandError(
        f"--out {out} lies inside the installed ropedyn package ({package}); write elsewhere"
    )


def check_run(run: str | Path, checkpoint: str) -> Path | str:
    """The run folder as a Path (or a 'pretrained:NAME' spec as it is); a CommandError when
    it or its checkpoint is missing, or no shipped weights have that name."""
    from ropedyn import pretrained

    if pretrained.is_pretrained(run):
        name = str(run)[len(pretrained.PREFIX) :]
        if name not in pretrained.names():
            raise CommandError(
                f"{run}: no pretrained weights named {name!r}; shipped: "
                + ", ".join(f"pretrained:{n}" for n in pretrained.names())
            )
        return str(run)
    run = Path(run)
    if not run.is_dir():
        raise CommandError(f"run folder not found: {run}")
    if not (run / "checkpoints" / f"{checkpoint}.pt").is_file():
        raise CommandError(
            f"run folder {run} has no checkpoints/{checkpoint}.pt (not trained yet?)"
        )
    return run


def load_checked_run(run: str | Path, checkpoint: str, device: str) -> tuple[Any, Any]:
    """`ropedyn.training.load_run` (model in eval mode, config) after `check_run`."""
    from ropedyn.training.run import load_run

    return load_run(check_run(run, checkpoint), checkpoint, device)


def open_windows(data: Any, steps: int, split: str, path: str | Path) -> Any:
    """The split's `RopeWindows` of --steps transitions; a CommandError when there are none."""
    from ropedyn.data.windows import RopeWindows

    if steps < 1:
        raise CommandError(f"--steps must be at least 1, got {steps}")
    try:
        return RopeWindows(data, k=steps, split=split, augment=False)
    except ValueError as err:
        raise CommandError(
            f"{path}: {err}; try fewer --steps or another --split (e.g. 'all')"
        ) from None


def add_set(parser: argparse.ArgumentParser, what: str) -> None:
    """--set KEY=VALUE, repeatable: any field of `what`, beside the named flags."""
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"set any field of {what} (repeatable); VALUE is JSON when it parses as JSON "
        "(numbers, true/false, [lists]), else a string",
    )


def set_values(items: list[str], prefix: str = "") -> dict[str, Any]:
    """'--set' items -> {key: value}. A key may carry `prefix` (e.g. "sim."), which is removed;
    a value is read as JSON when it parses (1e-3, true, [8, 16]), else kept as a string."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise CommandError(f"--set {item!r}: expected KEY=VALUE, e.g. train.lr=1e-3")
        if prefix and key.startswith(prefix):
            key = key[len(prefix) :]
        out[key] = parse_value(raw)
    return out


def parse_value(raw: str) -> Any:
    """A command-line value: JSON when it parses (1e-3, true, [8, 16], "text"), else the
    text itself."""
    import json

    try:
        return json.loads(raw)
    except ValueError:
        return raw


def in_flags(err: Exception, flags: dict[str, str]) -> CommandError:
    """The library error `err` as a CommandError whose hints name the command's flags: each
    keyword argument of `flags` (e.g. "force_new=True") becomes its flag ("--force-new")."""
    message = str(err)
    for keyword, flag in flags.items():
        message = message.replace(keyword, flag)
    return CommandError(message)


def check_workers(workers: int, ray: str | None = None) -> None:
    """--workers as a CommandError: at least 1, and for processes on this machine (no --ray, or
    a local Ray cluster) at most `threads.max_workers()`."""
    from ropedyn.threads import check_workers as check

    if ray not in (None, "local"):
        if workers < 1:
            raise CommandError(f"--workers must be at least 1, got {workers}")
        return
    try:
        check(workers, "--workers")
    except ValueError as err:
        raise CommandError(str(err)) from None


def as_flag(err: SettingError) -> CommandError:
    """A settings field's error said of the flag that sets it (field goal_steps: --goal-steps)."""
    return CommandError(f"--{err.field.replace('_', '-')}{err.text}")


def add_ray(parser: argparse.ArgumentParser, what: str) -> None:
    """--ray [ADDRESS]: alone, a local Ray cluster ('local'); with an address, that cluster."""
    parser.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help=f"{what} as Ray tasks: alone, on a local cluster of --workers CPUs; with ADDRESS "
        "(auto, HOST:6379, ray://HOST:10001), on that cluster (needs pip install "
        '"ropedyn[distributed]")',
    )


def check_ray(address: str | None) -> None:
    """With --ray: a CommandError now, before anything runs, when Ray is not installed."""
    if address is None:
        return
    from ropedyn.distributed.ray_cluster import RayNotInstalled, require_ray

    try:
        require_ray()
    except RayNotInstalled as err:
        raise CommandError(str(err)) from err
