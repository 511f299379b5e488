"""The `centreline` family: a model of the rope's own state (its centreline on the table).

Perception (mask -> centreline), rope dynamics along the centreline and drawing (centreline ->
mask) behind the shared `LatentDynamicsModel` interface; `CentrelineModel` is the model, and
its settings are `ModelConfig.centreline` (`ropedyn.config.CentrelineConfig`).
"""

from ropedyn.config import ModelConfig
from ropedyn.models.centreline.model import CentrelineModel
from ropedyn.models.registry import register_model

PRESETS = {
    # the family's training on top of the shared presets: its windows are rolled on the
    # model's own predictions, its perception is a small regression net, and only the exact
    # mirror of the image augments it (shifts of an oblique view are not rigid motions)
    "default": {
        "train.window": 4,
        "train.epochs_autoencoder": 20,
        "train.epochs_dynamics": 12,
        "train.lr": 2e-3,
        "train.lr_dynamics": 2e-3,
        "train.lr_schedule": "cosine",
        "train.batch_size": 64,
        "train.patience": 0,
        "train.augment": True,
        "train.augment_shift": 0,
        "train.augment_vflip": False,
        "train.augment_world": 0,
    },
    "tiny": {
        "model_config.centreline.perception_channels": [4, 8, 8],
        "model_config.centreline.perception_hidden": 16,
        "model_config.centreline.hidden": 16,
        "model_config.centreline.layers": 2,
        "train.window": 2,
    },
}


@register_model("centreline", presets=PRESETS)
def _build_centreline(config: ModelConfig) -> CentrelineModel:
    return CentrelineModel(config)


__all__ = ["CentrelineModel"]
