"""ropedyn.models: latent dynamics models behind one interface, chosen by name.

from ropedyn.models import build_model
model = build_model("lld", get_preset("default").model_config)
x_next = model.step(x, u)                    # B x 1 x 50 x 50, B x 4 -> B x 1 x 50 x 50
xs = model.rollout(x0, us, mode="latent")    # B x H x 4 -> B x H x 1 x 50 x 50
"""

from ropedyn.models import lld  # noqa: F401  (registers lld, global, lld-noact)
from ropedyn.models.base import STAGES, LatentDynamicsModel
from ropedyn.models.lld import LocallyLinearModel
from ropedyn.models.registry import MODEL_NAMES, build_model, register_model

# isort: split
from ropedyn.models import lld_skip, lld_warp  # noqa: F401  (beyond the paper, in their rooms)

# isort: split
from ropedyn.models import e2c  # noqa: F401  (registers e2c, e2c++, after ours)

# isort: split
from ropedyn.models import centreline  # noqa: F401  (registers centreline, beyond the paper)

__all__ = [
    "MODEL_NAMES",
    "STAGES",
    "LatentDynamicsModel",
    "LocallyLinearModel",
    "build_model",
    "register_model",
]
