"""The in-memory rope dataset and its HDF5 file format (docs/dataset-format.md).

`RopeData` validates itself on construction, so every dataset the rest of the project sees has
consistent shapes, binary masks, in-bounds valid actions and well-formed episode boundaries.
`save_dataset` writes atomically; `load_dataset` turns every kind of bad file into a
`DatasetError` (or `FileNotFoundError`) that names the file and the problem.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ropedyn.actions import ACTION_DIM, IMAGE_SIZE, actions_in_bounds, validate_actions
from ropedyn.atomic import atomic_path

FORMAT_NAME = "ropedyn-dataset"
FORMAT_VERSION = 1
MASK_CHUNK_FRAMES = 256  # 256 x 50 x 50 bytes = 640 kB per chunk: small reads stay cheap
REQUIRED_DATASETS = ("masks", "actions", "valid", "episode_starts")
MAX_METRES = 100.0
"""The largest centreline coordinate accepted (m): the table scene spans about one metre."""


class DatasetError(ValueError):
    """A dataset (in memory or on disk) that breaks the format."""


def describe_bad_action(u: np.ndarray, name: str) -> str:
    """The `validate_actions` message for one action row (4,) known to be out of bounds."""
    try:
        validate_actions(u, name=name)
    except ValueError as err:
        return str(err).replace(" at index ()", "")  # a single row has no index worth printing
    return f"{name} is within bounds"


def _check_binary(name: str, a: np.ndarray) -> None:
    ok = a.max(initial=0) <= 1 if a.dtype == np.uint8 else bool(((a == 0) | (a == 1)).all())
    if not ok:
        idx = tuple(int(i) for i in np.argwhere((a != 0) & (a != 1))[0])
        raise DatasetError(f"{name} must be 0 or 1, found {a[idx].item()!r} at index {idx}")


def _jsonable(value: Any, name: str) -> Any:
    """Round-trip through JSON so the in-memory value equals what a reload gives back."""

    def default(o: Any) -> Any:  # numpy scalars and arrays from generator code
        if isinstance(o, np.generic | np.ndarray):
            return o.tolist()
        raise TypeError(f"{type(o).__name__} is not JSON serialisable")

    try:
        return json.loads(json.dumps(value, default=default))
    except (TypeError, ValueError) as err:
        raise DatasetError(f"{name} must be JSON serialisable: {err}") from err


@dataclass(eq=False)
class RopeData:
    """A rope dataset: F frames in E episodes, validated on construction.

    masks: (F, 50, 50) uint8, 0/1. actions: (F, 4) float32 (x, y, l, theta); row i leads from
    frame i to i + 1. valid: (F,) bool, False at each episode's last frame. episode_starts: (E,)
    int64. centrelines: (F, V, 3) float32 metres or None. sim_states: (F, S) float64 or None.
    """

    masks: np.ndarray
    actions: np.ndarray
    valid: np.ndarray
    episode_starts: np.ndarray
    centrelines: np.ndarray | None = None
    sim_states: np.ndarray | None = None
    source: str = "simulation"
    seed: int = -1
    settings: dict = field(default_factory=dict)
    camera: dict | None = None

    def __post_init__(self) -> None:
        masks = np.asarray(self.masks)
        if masks.ndim != 3 or masks.shape[1:] != (IMAGE_SIZE, IMAGE_SIZE):
            raise DatasetError(f"masks must have shape (F, 50, 50), got {masks.shape}")
        n = masks.shape[0]
        if n == 0:
            raise DatasetError("masks is empty: a dataset needs at least one frame")
        _check_binary("masks", masks)
        self.masks = masks.astype(np.uint8, copy=False)

        actions = np.asarray(self.actions)
        if actions.shape != (n, ACTION_DIM):
            raise DatasetError(f"actions must have shape ({n}, 4), got {actions.shape}")
        self.actions = actions.astype(np.float32, copy=False)
        finite = np.isfinite(self.actions).all(axis=1)
        if not finite.all():
            i = int(np.flatnonzero(~finite)[0])
            raise DatasetError(f"actions row {i} is not finite: {self.actions[i].tolist()}")

        valid = np.asarray(self.valid)
        if valid.shape != (n,):
            raise DatasetError(f"valid must have shape ({n},) for {n} frames, got {valid.shape}")
        _check_binary("valid", valid)
        self.valid = valid.astype(bool, copy=False)
        self.episode_starts = self._checked_starts(np.asarray(self.episode_starts), n)
        last = np.append(self.episode_starts[1:], n) - 1
        if self.valid[last].any():
            i = int(last[self.valid[last]][0])
            raise DatasetError(f"valid[{i}] is True but frame {i} is an episode's last frame")
        # Bounds hold for valid rows only, checked on the float32 values actually stored.
        bad = self.valid & ~actions_in_bounds(self.actions)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DatasetError(describe_bad_action(self.actions[i], f"actions row {i} (valid)"))

        self.centrelines = self._optional("centrelines", self.centrelines, n, 3, np.float32)
        self.sim_states = self._optional("sim_states", self.sim_states, n, 2, np.float64)
        if not isinstance(self.source, str) or not self.source:
            raise DatasetError(f"source must be a non-empty string, got {self.source!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise DatasetError(f"seed must be an integer (-1 for none), got {self.seed!r}")
        self.seed = int(self.seed)
        if not isinstance(self.settings, dict):
            raise DatasetError(f"settings must be a dict, got {type(self.settings).__name__}")
        self.settings = _jsonable(self.settings, "settings")
        if self.camera is not None and not isinstance(self.camera, dict):
            raise DatasetError(f"camera must be a dict or None, got {type(self.camera).__name__}")
        self.camera = _jsonable(self.camera, "camera")

    @staticmethod
    def _checked_starts(starts: np.ndarray, n: int) -> np.ndarray:
        if starts.ndim != 1 or starts.size == 0:
            raise DatasetError(f"episode_starts must be a non-empty 1-D array, got {starts.shape}")
        as_int = starts.astype(np.int64)
        if not (as_int == starts).all():
            raise DatasetError(f"episode_starts must hold integers, got {starts.tolist()[:10]}")
        if as_int[0] != 0:
            raise DatasetError(f"episode_starts must start at 0, got {int(as_int[0])}")
        steps = np.diff(as_int)
        if (steps <= 0).any():
            i = int(np.flatnonzero(steps <= 0)[0]) + 1
            raise DatasetError(
                f"episode_starts must be strictly increasing: episode_starts[{i}]="
                f"{int(as_int[i])} follows {int(as_int[i - 1])}"
            )
        if as_int[-1] >= n:
            raise DatasetError(f"episode_starts[-1]={int(as_int[-1])} is not below {n} frames")
        return as_int

    @staticmethod
    def _optional(name: str, a: Any, n: int, ndim: int, dtype: type) -> np.ndarray | None:
        if a is None:
            return None
        a = np.asarray(a)
        if a.ndim != ndim or a.shape[0] != n or (ndim == 3 and a.shape[2] != 3):
            want = f"({n}, V, 3)" if ndim == 3 else f"({n}, S)"
            raise DatasetError(f"{name} must have shape {want}, got {a.shape}")
        a = a.astype(dtype, copy=False)
        limit = MAX_METRES if name == "centrelines" else np.inf
        bad = ~(np.isfinite(a) & (np.abs(a) <= limit)).reshape(n, -1).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            what = (
                f"NaN, infinite or beyond {MAX_METRES:g} m" if limit < np.inf else "NaN or infinite"
            )
            raise DatasetError(
                f"{name} row {i} holds values that are {what} ({int(bad.sum())} rows do): "
                "a simulated file's states are finite, and the scene is about a metre across"
            )
        return a

    @property
    def n_frames(self) -> int:
        return int(self.masks.shape[0])

    @property
    def n_episodes(self) -> int:
        return int(self.episode_starts.shape[0])

    def episode_lengths(self) -> np.ndarray:
        """Frames per episode, (E,) int64."""
        return np.diff(np.append(self.episode_starts, self.n_frames))

    def episode_of_frame(self) -> np.ndarray:
        """Episode index of every frame, (F,) int64."""
        return np.repeat(np.arange(self.n_episodes, dtype=np.int64), self.episode_lengths())

    def transition_mask(self) -> np.ndarray:
        """(F,) bool: frame i has a transition to i + 1 in the same episode."""
        mask = np.ones(self.n_frames, dtype=bool)
        mask[np.append(self.episode_starts[1:], self.n_frames) - 1] = False
        return mask

    def valid_transitions(self) -> np.ndarray:
        """Frame indices i whose transition i -> i + 1 is valid, (N,) int64."""
        return np.flatnonzero(self.valid)

    def first_episodes(self, n: int) -> RopeData:
        """The dataset of its first n episodes, everything else kept. A simulated file's
        episodes depend only on (seed, index), so this is the file that simulating fewer
        episodes with the same seed writes: learning curves over data size use it."""
        integer = isinstance(n, int | np.integer) and not isinstance(n, bool)
        if not integer or not 1 <= n <= self.n_episodes:
            raise DatasetError(
                f"first_episodes: n must be an integer in [1, {self.n_episodes}] (the file's "
                f"episodes), got {n!r}"
            )
        end = int(self.episode_starts[n]) if n < self.n_episodes else self.n_frames

        def cut(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[:end]

        return replace(
            self,
            masks=self.masks[:end],
            actions=self.actions[:end],
            valid=self.valid[:end],
            episode_starts=self.episode_starts[:n],
            centrelines=cut(self.centrelines),
            sim_states=cut(self.sim_states),
        )

    @classmethod
    def concat(cls, parts: list[RopeData], **overrides: Any) -> RopeData:
        """Join datasets episode-wise, e.g. from parallel workers.

        source and camera must agree across parts; seed is kept when all agree (else -1);
        settings are the first part's when all agree, else {"parts": [each part's settings]}.
        `overrides` (source=, seed=, settings=, camera=) replace any of these.
        """
        if not parts:
            raise DatasetError("concat needs at least one dataset")
        first = parts[0]
        for name in ("source", "camera"):
            if name not in overrides and any(
                getattr(p, name) != getattr(first, name) for p in parts
            ):
                raise DatasetError(f"concat: parts disagree on {name}")
        same_settings = all(p.settings == first.settings for p in parts)
        meta = {
            "source": first.source,
            "camera": first.camera,
            "seed": first.seed if all(p.seed == first.seed for p in parts) else -1,
            "settings": first.settings if same_settings else {"parts": [p.settings for p in parts]},
            **overrides,
        }
        arrays = {}
        for name in ("masks", "actions", "valid", "centrelines", "sim_states"):
            values = [getattr(p, name) for p in parts]
            if any((v is None) != (values[0] is None) for v in values):
                raise DatasetError(f"concat: some parts have {name} and others do not")
            arrays[name] = None if values[0] is None else np.concatenate(values)
        offsets = np.cumsum([0] + [p.n_frames for p in parts[:-1]])
        starts = np.concatenate([p.episode_starts + o for p, o in zip(parts, offsets, strict=True)])
        return cls(**arrays, episode_starts=starts, **meta)


def save_dataset(path: str | Path, data: RopeData, compression: str | None = "gzip") -> Path:
    """Write `data` to `path` atomically: a temporary file in the same folder, then a rename.

    A failure at any point (a full disk included: OSError(ENOSPC) naming `path`) leaves
    `path` as it was (absent or the old file) and no temporary file behind. compression:
    "gzip", "lzf" or None. Returns the path written.
    """
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"{path} is a folder; a dataset is written to a file")
    path.parent.mkdir(parents=True, exist_ok=True)
    opts = {"compression": compression}
    if compression == "gzip":
        opts["compression_opts"] = 4  # level 4: near level 9's size on masks, much faster
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT_NAME
            f.attrs["format_version"] = np.int64(FORMAT_VERSION)
            f.attrs["source"] = data.source
            f.attrs["seed"] = np.int64(data.seed)
            f.attrs["settings"] = json.dumps(data.settings, sort_keys=True)
            f.attrs["camera"] = json.dumps(data.camera, sort_keys=True)
            chunk = (min(MASK_CHUNK_FRAMES, data.n_frames), IMAGE_SIZE, IMAGE_SIZE)
            f.create_dataset("masks", data=data.masks, chunks=chunk, **opts)
            f.create_dataset("actions", data=data.actions, **opts)
            f.create_dataset("valid", data=data.valid.astype(np.uint8), **opts)
            f.create_dataset("episode_starts", data=data.episode_starts)
            for name in ("centrelines", "sim_states"):
                if getattr(data, name) is not None:
                    f.create_dataset(name, data=getattr(data, name), **opts)
        with open(tmp, "rb+") as fh:  # on disk before the rename makes the file visible
            os.fsync(fh.fileno())
    return path


@contextmanager
def _reading(path: Path) -> Iterator[h5py.File]:
    """Open a dataset file, check its format attributes and required datasets, yield it.

    Any HDF5 read failure inside the block (a bad header, a truncated chunk) becomes a
    DatasetError naming the file.
    """
    if not path.exists():
        raise FileNotFoundError(f"dataset file not found: {path}")
    if not path.is_file():
        raise DatasetError(f"{path} is not a file")
    try:
        with h5py.File(path, "r") as f:
            fmt = _text(f.attrs.get("format"))
            if fmt != FORMAT_NAME:
                raise DatasetError(f"{path} is not a {FORMAT_NAME} file: 'format' is {fmt!r}")
            version = f.attrs.get("format_version")
            if not isinstance(version, int | np.integer) or int(version) != FORMAT_VERSION:
                found = "no format_version" if version is None else f"format_version {version}"
                raise DatasetError(
                    f"{path} has {found}; this ropedyn reads only format_version {FORMAT_VERSION}"
                )
            for name in REQUIRED_DATASETS:
                if not isinstance(f.get(name), h5py.Dataset):
                    raise DatasetError(f"{path} has no '{name}' dataset")
            for name in (*REQUIRED_DATASETS, *OPTIONAL_DATASETS):
                _check_stored_here(path, f, name)
            _check_layout(path, f)
            yield f
    except OSError as err:
        msg = f"{path} is not a readable HDF5 file (corrupt or truncated?): {err}"
        raise DatasetError(msg) from err


OPTIONAL_DATASETS = ("centrelines", "sim_states")


def _check_stored_here(path: Path, f: h5py.File, name: str) -> None:
    """A dataset must be stored in the file itself: HDF5 soft and external links, external
    raw storage and virtual datasets would read other files (or devices) on this machine."""
    link = f.get(name, getlink=True)
    if link is None:
        return
    if not isinstance(link, h5py.HardLink):
        kind = "an external link" if isinstance(link, h5py.ExternalLink) else "a soft link"
        raise DatasetError(f"{path}: '{name}' is {kind}; datasets must be stored in the file")
    ds = f[name]
    if not isinstance(ds, h5py.Dataset):
        raise DatasetError(f"{path}: '{name}' is not a dataset")
    if ds.external:
        raise DatasetError(f"{path}: '{name}' is stored in another file ({ds.external[0][0]!r})")
    if ds.is_virtual:
        raise DatasetError(f"{path}: '{name}' is a virtual dataset of other files")


RANKS = {
    "masks": 3,
    "actions": 2,
    "valid": 1,
    "episode_starts": 1,
    "centrelines": 3,
    "sim_states": 2,
}
"""Each dataset's number of dimensions."""
MAX_COMPRESSION = 1100
"""The most a dataset may unpack to per stored byte under gzip (deflate's limit is about 1032)
or lzf; more means chunks the file declares but does not hold."""
PLAIN_FILTERS = {"gzip", "lzf", "shuffle", "fletcher32", None}


def _check_layout(path: Path, f: h5py.File) -> None:
    """Every dataset's rank, element type and length checked from the file's metadata, and
    what it declares checked against what the file stores and the memory this machine has,
    before anything is read (a small file can declare terabytes of unwritten chunks)."""
    from ropedyn.machine import available_memory

    frames = None
    declared = 0
    for name, rank in RANKS.items():
        ds = f.get(name)
        if ds is None:
            continue
        if ds.ndim != rank:
            raise DatasetError(
                f"{path}: '{name}' must have {rank} dimensions, got shape {ds.shape}"
            )
        if ds.dtype.kind not in "biuf":
            raise DatasetError(f"{path}: '{name}' must hold numbers, got dtype {ds.dtype}")
        if name == "masks":
            frames = ds.shape[0]
        elif name != "episode_starts" and ds.shape[0] != frames:
            raise DatasetError(
                f"{path}: '{name}' has {ds.shape[0]} rows for {frames} frames of masks"
            )
        bound = ds.size * ds.dtype.itemsize
        declared += bound
        stored = ds.id.get_storage_size()
        filters = {ds.compression, "shuffle" if ds.shuffle else None}
        if ds.fletcher32:
            filters.add("fletcher32")
        if ds.size and filters <= PLAIN_FILTERS and bound > MAX_COMPRESSION * max(stored, 1) + 4096:
            raise DatasetError(
                f"{path}: '{name}' declares {_size(bound)} but the file stores {_size(stored)} of "
                "it (chunks declared and never written: a truncated or forged file)"
            )
    free = available_memory()
    if free is not None and declared > free:
        raise DatasetError(
            f"{path} declares {_size(declared)} of data, more than the {_size(free)} of memory "
            "available here"
        )


def _size(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} bytes"


def _int_attr(path: Path, f: h5py.File, name: str, default: int) -> int:
    value = f.attrs.get(name, default)
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise DatasetError(f"{path}: attribute '{name}' must be an integer, got {value!r}")
    return int(value)


def _text(value: Any) -> str | None:
    return value.decode() if isinstance(value, bytes) else (None if value is None else str(value))


def _meta(path: Path, f: h5py.File) -> dict[str, Any]:
    """The source, seed, settings and camera attributes, JSON decoded."""
    out: dict[str, Any] = {
        "source": _text(f.attrs.get("source", "")),
        "seed": _int_attr(path, f, "seed", -1),
    }
    for name in ("settings", "camera"):
        try:
            out[name] = json.loads(_text(f.attrs.get(name, "null")))
        except ValueError as err:
            raise DatasetError(f"{path}: attribute '{name}' is not valid JSON: {err}") from err
    if not isinstance(out["settings"], dict):
        raise DatasetError(f"{path}: attribute 'settings' must hold a JSON object")
    return out


def read_attrs(path: str | Path) -> dict[str, Any]:
    """A cheap summary of a dataset file without reading masks, centrelines or states.

    Keys: format, format_version, source, seed, settings, camera, n_frames, n_episodes,
    centreline_vertices (None when absent), sim_state_size (None when absent), compression.
    """
    path = Path(path)
    with _reading(path) as f:
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            **_meta(path, f),
            "n_frames": int(f["masks"].shape[0]),
            "n_episodes": int(f["episode_starts"].shape[0]),
            "centreline_vertices": f["centrelines"].shape[1] if "centrelines" in f else None,
            "sim_state_size": f["sim_states"].shape[1] if "sim_states" in f else None,
            "compression": f["masks"].compression,
        }


def load_dataset(path: str | Path) -> RopeData:
    """Read and validate a whole dataset file (20k frames are about 50 MB of masks)."""
    path = Path(path)
    with _reading(path) as f:
        names = REQUIRED_DATASETS + tuple(n for n in ("centrelines", "sim_states") if n in f)
        arrays = {name: f[name][()] for name in names}
        meta = _meta(path, f)
    try:
        return RopeData(**arrays, **meta)
    except DatasetError as err:
        raise DatasetError(f"{path}: {err}") from err
