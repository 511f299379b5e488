"""`lld-warp` (beyond the paper): `lld` whose next mask is x(t) moved along a field linear in
the drag, computed from the predicted latent state and the action.

Its room: the model (`model.py`), its networks (`networks.py`: the field and what it sees),
its losses (`losses.py`: the blurred prediction term and the term of the rope's true motion),
its registration with the keys it sets on top of the shared presets. Its config section is
`ModelConfig.lld_warp` (`ropedyn.config.WarpConfig`); its extra training target, the rope's
true motion, is the data's (`RopeWindows.keyed_motion`, `ropedyn.data.flow`).
"""

from ropedyn.config import ModelConfig
from ropedyn.models.base import LatentDynamicsModel
from ropedyn.models.lld_warp.model import LocallyLinearWarpModel
from ropedyn.models.lld_warp.networks import DragWarp
from ropedyn.models.registry import register_model

WARP_PRESETS = {
    # with the context detached the latent states plan as `lld`'s do; the rope's true motion
    # as a teacher and a field that sees x(t) give the best one-step prediction of the
    # studies (docs/studies/lld-warp-teacher.md, docs/studies/lld-warp-field.md)
    "default": {
        "model_config.lld_warp.detach_context": True,
        "model_config.lld_warp.flow_weight": 20.0,
        "model_config.lld_warp.mask_channels": 32,
    },
}


@register_model("lld-warp", presets=WARP_PRESETS)
def _build_lld_warp(config: ModelConfig) -> LatentDynamicsModel:
    return LocallyLinearWarpModel(config)


__all__ = ["DragWarp", "LocallyLinearWarpModel"]
