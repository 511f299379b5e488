"""Rope datasets: the HDF5 format, the reference importer, augmentation and training windows.

`RopeData` is the validated in-memory dataset; `save_dataset` / `load_dataset` read and write
the format of docs/dataset-format.md; `RopeWindows` serves k-step windows to training.
"""

from ropedyn.data.augment import (
    allowed_shifts,
    augment_batch,
    augment_window,
    flip_masks_horizontal,
    flip_masks_vertical,
    translate_masks,
)
from ropedyn.data.format import (
    FORMAT_NAME,
    FORMAT_VERSION,
    DatasetError,
    RopeData,
    actions_in_bounds,
    load_dataset,
    read_attrs,
    save_dataset,
)
from ropedyn.data.info import summarise
from ropedyn.data.reference import import_reference, write_reference_layout
from ropedyn.data.windows import RopeWindows, Split, split_episodes, split_frames, window_starts

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "DatasetError",
    "RopeData",
    "RopeWindows",
    "Split",
    "actions_in_bounds",
    "allowed_shifts",
    "augment_batch",
    "augment_window",
    "flip_masks_horizontal",
    "flip_masks_vertical",
    "import_reference",
    "load_dataset",
    "read_attrs",
    "save_dataset",
    "split_episodes",
    "split_frames",
    "summarise",
    "translate_masks",
    "window_starts",
    "write_reference_layout",
]
