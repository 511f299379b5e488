"""What a planning study has finished so far, kept trial by trial so that a rerun resumes.

A model's one-step trials and goal episodes are independent of each other: each reseeds the
planner from the study's seed and the trial's index (`trials.trial_seed`) and restores the
simulator's exact state. So a study cut short can keep every finished trial and run only the
rest, and its result is the uninterrupted one's, bit for bit (timings aside).

    journal = Journal(OUT / FOLDER)
    scope = journal.scope("lld", key)          # key: everything the trials depend on
    row, prediction, simulated = scope.one_step(i, lambda: ...)   # kept, or computed and kept
    episode = scope.episode(k, i, lambda: ...)

Each finished trial is one .npz file (`np.load(allow_pickle=False)`: arrays and JSON text,
nothing unpickled), written atomically under a folder named by a digest of its scope's key:
the study's settings, the data file's SHA-256, the weights and the code, so a trial of other
settings, another model or other code is never taken for this one. `ropedyn plan` removes the
journal once its result set is published; the demo keeps it, so that a second call plans
only new models.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ropedyn.actions import IMAGE_SIZE
from ropedyn.atomic import json_sha256, read_npz, write_npz_atomic
from ropedyn.planning.closed_loop import Outcome
from ropedyn.planning.goals import Episode

FOLDER = ".trials"
"""The journal's folder in an output folder: OUT/.trials/."""

OneStepTrial = tuple[dict[str, Any], np.ndarray, np.ndarray | None]
"""A one-step trial's trials.csv row, its predicted mask (50 x 50) and its simulated mask."""
References = tuple[Outcome, list[Outcome], dict[str, float]]
"""A one-step trial's references: the true action's outcome, the random draws', no-op's."""


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as JSON's numbers, booleans and lists."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON")


def _text(value: Any) -> np.ndarray:
    return np.asarray(json.dumps(value, default=_plain, allow_nan=True))


def _read_text(array: np.ndarray) -> Any:
    return json.loads(str(array))


def planner_key(
    study: Any,
    data_sha256: str,
    run_dir: str | Path | None = None,
    which: str = "best",
    planner: str = "",
) -> dict[str, Any]:
    """What a planner's trials depend on: the code, the study's settings, the data file's
    SHA-256 and, for a model, its weights (`checkpoint_fingerprint`); without a run, the
    `planner` without weights that it is ("references", "oracle")."""
    import dataclasses

    from ropedyn.training.run import checkpoint_fingerprint, code_fingerprint

    key: dict[str, Any] = {
        "code": code_fingerprint(),
        "study": dataclasses.asdict(study),
        "data_sha256": data_sha256,
    }
    if run_dir is None:
        return {**key, "planner": planner}
    return {**key, "weights": checkpoint_fingerprint(run_dir, which)}


def study_scopes(
    journal: Journal, study: Any, data_sha256: str, runs: dict, which: str = "best"
) -> dict[str, Scope]:
    """Every planner's scope in a study (`protocol.run_study`'s journals): each model's (name
    -> its run folder or 'pretrained:NAME'), the references', and the oracle's when the study
    plans with it."""
    scopes = {
        n: journal.scope(n, planner_key(study, data_sha256, r, which)) for n, r in runs.items()
    }
    for name in ("references", *(("oracle",) if study.oracle else ())):
        scopes[name] = journal.scope(name, planner_key(study, data_sha256, planner=name))
    return scopes


class Journal:
    """The folder of a study's finished trials (created when a trial is first kept)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    def scope(self, name: str, key: dict[str, Any]) -> Scope:
        """The trials of one planner (a model, or the oracle) under everything in `key`. The
        folder is the key's digest alone: the same weights under another name (the demo's
        shipped `lld`, named `pretrained-lld` beside one trained there) plan the same trials."""
        return Scope(self.folder / json_sha256(key)[:24], name)

    def remove(self) -> None:
        """Forget every kept trial (after the study's results are written)."""
        shutil.rmtree(self.folder, ignore_errors=True)


class Scope:
    """One planner's kept trials; `kept` counts those found when it was opened."""

    def __init__(self, folder: Path, name: str = "") -> None:
        self.folder, self.name = folder, name
        self.kept = len(list(folder.glob("*.npz"))) if folder.is_dir() else 0

    def remove(self) -> None:
        """Forget this planner's kept trials (after its results are written)."""
        shutil.rmtree(self.folder, ignore_errors=True)

    def _load(self, name: str) -> dict[str, np.ndarray] | None:
        return read_npz(self.folder / f"{name}.npz")  # None: not kept, or damaged

    def _keep(self, name: str, arrays: dict[str, np.ndarray]) -> None:
        write_npz_atomic(self.folder / f"{name}.npz", arrays)

    def one_step(self, i: int, compute: Callable[[], OneStepTrial]) -> OneStepTrial:
        """One-step trial i: as kept, or `compute()`d and kept."""
        name = f"one-step-{i}"
        z = self._load(name)
        if z is not None:
            simulated = z["simulated"] if bool(z["has_simulated"]) else None
            return _read_text(z["row"]), z["prediction"], simulated
        row, prediction, simulated = compute()
        self._keep(
            name,
            {
                "row": _text(row),
                "prediction": np.asarray(prediction),
                "has_simulated": np.asarray(simulated is not None),
                "simulated": np.zeros(0) if simulated is None else np.asarray(simulated),
            },
        )
        return row, prediction, simulated

    def references(self, i: int, compute: Callable[[], References]) -> References:
        """One-step trial i's references (`trials.run_baselines`): as kept, or computed."""
        name = f"references-{i}"
        z = self._load(name)
        if z is not None:
            scores, starts = _read_text(z["scores"]), np.cumsum([0, *z["lengths"]])
            outcomes = [
                Outcome(z["masks"][j], **score, actions=z["actions"][starts[j] : starts[j + 1]])
                for j, score in enumerate(scores)
            ]
            return outcomes[0], outcomes[1:], _read_text(z["no_op"])
        truth, random, no_op = compute()
        outcomes = [truth, *random]
        fields = ("iou", "chamfer_px", "centreline_m", "valid")
        self._keep(
            name,
            {
                "masks": np.stack([o.mask for o in outcomes]),
                "actions": np.concatenate([np.asarray(o.actions) for o in outcomes]),
                "lengths": np.asarray([len(o.actions) for o in outcomes]),
                "scores": _text([{f: getattr(o, f) for f in fields} for o in outcomes]),
                "no_op": _text(no_op),
            },
        )
        return truth, random, no_op

    def episode(self, k: int, i: int, compute: Callable[[], Episode], kind: str = "") -> Episode:
        """Goal episode i at distance k (of the reference `kind`, for the references' scope):
        as kept, or `compute()`d and kept."""
        name = f"goal-{kind}{'-' if kind else ''}{k}-{i}"
        z = self._load(name)
        if z is not None:
            meta = _read_text(z["meta"])
            return Episode(
                meta["frame"],
                meta["k"],
                meta["start"],
                actions=list(z["actions"]),
                masks=list(z["masks"]),
                scores=meta["scores"],
                valid=meta["valid"],
                success_at=meta["success_at"],
            )
        episode = compute()
        meta = {
            "frame": episode.frame,
            "k": episode.k,
            "start": episode.start,
            "scores": episode.scores,
            "valid": episode.valid,
            "success_at": episode.success_at,
        }
        actions = np.asarray(episode.actions, dtype=np.float64).reshape(-1, 4)
        masks = np.asarray(episode.masks, dtype=np.uint8).reshape(-1, IMAGE_SIZE, IMAGE_SIZE)
        self._keep(name, {"meta": _text(meta), "actions": actions, "masks": masks})
        return episode
