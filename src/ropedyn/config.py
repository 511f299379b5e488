"""Typed run configuration: model, training, and the named presets.

Defaults are the paper's values (Zhang et al. ICRA 2021; docs/design.md, The method and
Architecture); each field says where its value comes from. `paper` reproduces the reference
design exactly, `default` is this project's fast CPU design (docs/models.md), `tiny` is for
tests.
A config round-trips through JSON with `to_dict` / `from_dict`; `with_overrides` applies the
command line's `section.field=value` changes and validates again. Configs of older versions
are read through `ropedyn.migrations`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any

from ropedyn import migrations
from ropedyn.threads import MAX_THREADS, check_threads

IMAGE_LOSSES = ("bce", "mse")
LATENT_ACTIVATIONS = ("relu", "none")
ACTION_LOSS_UNITS = ("canonical", "normalized")
PRED_ROLLOUTS = ("one-step", "latent")
DYNAMICS_KINDS = ("image", "latent")
ORDERS = ("two-stage", "joint")
DEVICES = ("auto", "cpu", "cuda")
LR_SCHEDULES = ("constant", "cosine")
DECODER_STARTS = (3, 5, 9, 15, 27)
"""Sides the state decoder's FC may write: those of the maps entering its transposed convs
(models.networks.DECODER_TCONVS)."""
DEFAULT_THREADS: int | str = "auto"
"""torch CPU threads of every command unless told otherwise: the free cores, decided when the
work starts (`ropedyn.threads.auto_threads`), so that an idle machine's cores all work and a
busy one's threads do not spin against another process (docs/reliability.md, "Threads")."""
PRESET_NAMES = ("paper", "default", "tiny")
BUILTIN_MODELS = (
    "lld",
    "global",
    "lld-noact",
    "lld-skip",
    "lld-warp",
    "e2c",
    "e2c++",
    "centreline",
)
"""The models of `ropedyn.models`, in registration order. Listed here so that building and
checking a config needs no torch; `ropedyn.models.registry.register_model` adds any further
name through `declare_model`."""
_KNOWN_MODELS: list[str] = list(BUILTIN_MODELS)
_MODEL_PRESETS: dict[tuple[str, str], dict[str, Any]] = {}
"""(model, preset) -> the config keys a model family sets on top of a shared preset."""


def declare_model(name: str, presets: dict[str, dict[str, Any]] | None = None) -> None:
    """Make `name` a valid RunConfig.model (the model registry calls this when registering),
    with the keys its family changes in each named preset (`preset_for`)."""
    if name not in _KNOWN_MODELS:
        _KNOWN_MODELS.append(name)
    for preset, overrides in (presets or {}).items():
        if preset not in PRESET_NAMES:
            raise ValueError(f"model {name!r}: unknown preset {preset!r} in its presets")
        _MODEL_PRESETS[name, preset] = dict(overrides)


def preset_for(preset: str, model: str) -> RunConfig:
    """The named preset for `model`: the shared preset, `model` set, and the keys its family
    registered for that preset applied (none for the paper's models)."""
    overrides = {"model": model, **_MODEL_PRESETS.get((model, preset), {})}
    return get_preset(preset).with_overrides(overrides)


def for_model(config: RunConfig, model: str) -> RunConfig:
    """`config` turned to another model: that model's preset (`preset_for`, its family's keys
    included), with every key `config` sets beyond its own model's preset kept."""
    own = flat_keys(preset_for(config.preset, config.model).to_dict())
    changed = {
        key: value
        for key, value in flat_keys(config.to_dict()).items()
        if key != "model" and own.get(key) != value
    }
    return preset_for(config.preset, model).with_overrides(changed)


def flat_keys(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A `to_dict()` tree as {dotted key: value}, the keys `with_overrides` and `--set` take."""
    out: dict[str, Any] = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(flat_keys(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def known_models() -> tuple[str, ...]:
    """The names a RunConfig accepts: the built-in models and any registered since."""
    return tuple(_KNOWN_MODELS)


# Fields that describe where and how visibly a run executes, not what it computes: a resumed
# run may change them without counting as a different run.
RUNTIME_FIELDS = (
    "train.device",
    "train.progress",
    "train.num_threads",
    "train.tensorboard",
    "train.checkpoint_minutes",
)
# Paths read only when a run starts: the autoencoders that `init_autoencoder` names are copied
# into the run's first checkpoint, so a resumed run may find them elsewhere (a moved folder);
# only whether one is given changes what the run computes.
START_PATH_FIELDS = ("train.init_autoencoder",)


def _fail(owner: str, name: str, value: Any, why: str) -> None:
    raise ValueError(f"{owner}.{name}={value!r}: {why}")


def _number(value: Any) -> bool:
    """An int or a finite float, not a bool (NaN would pass every `value <= 0` check)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return isinstance(value, int) or math.isfinite(value)


def _integer(value: Any) -> bool:
    """An int, not a bool (True is an int to Python, and 3.0 is not one here)."""
    return isinstance(value, int) and not isinstance(value, bool)


_SIMPLE_TYPES = {
    "int": "an integer",
    "float": "a number",
    "bool": "true or false",
    "str": "a string",
}


def _check_types(owner: str, obj: Any) -> None:
    """Every field annotated int, float, bool or str holds one (an int is a float; a float is
    never an int; a bool is neither; ranges and finiteness are the classes' own checks):
    `--set model_config.latent_state=16.5` fails here, naming the key, not inside torch."""
    for f in dataclasses.fields(obj):
        kind, value = f.type, getattr(obj, f.name)
        if kind not in _SIMPLE_TYPES:
            continue
        ok = {
            "int": _integer(value),
            "float": isinstance(value, (int, float)) and not isinstance(value, bool),
            "bool": isinstance(value, bool),
            "str": isinstance(value, str),
        }[kind]
        if not ok:
            _fail(owner, f.name, value, f"must be {_SIMPLE_TYPES[kind]}")


def _positive(owner: str, obj: Any, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if not _number(value) or value <= 0:
            _fail(owner, name, value, "must be a positive number")


def _non_negative(owner: str, obj: Any, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if not _number(value) or value < 0:
            _fail(owner, name, value, "must be a number >= 0")


def _choice(owner: str, obj: Any, name: str, options: tuple[str, ...]) -> None:
    if getattr(obj, name) not in options:
        _fail(owner, name, getattr(obj, name), f"must be one of {', '.join(options)}")


@dataclass(frozen=True)
class E2CConfig:
    """The E2C and E2C++ baselines' own settings (models/e2c.py), saved with every run."""

    transition_hidden: int = 100
    """Width of the transition MLP's two hidden ReLU layers (ours: small beside p = 80; not
    the 6400-wide heads of head_hidden, which would give E2C a 40M-parameter transition)."""
    w_kl_prior: float = 1.0
    """Weight of KL(q(z | x) || N(0, I)): 1, the variational bound itself."""
    w_kl_trans: float = 0.25
    """lambda, weight of KL(Q_pred || q(z | x')); the paper fixes none: 0.25, the value a common
    public E2C re-implementation uses."""
    cov_jitter: float = 1e-6
    """Added to the diagonal of A Sigma A^T before its Cholesky factorisation."""

    def __post_init__(self) -> None:
        _check_types("model_config.e2c", self)
        owner = "model_config.e2c"
        if not _integer(self.transition_hidden):
            _fail(owner, "transition_hidden", self.transition_hidden, "must be an integer")
        _positive(owner, self, ("transition_hidden", "cov_jitter"))
        _non_negative(owner, self, ("w_kl_prior", "w_kl_trans"))


@dataclass(frozen=True)
class ImageDynamicsConfig:
    """The paper's dynamics network, K and L from the image (`ModelConfig.dynamics` 'image')."""

    channels: tuple[int, ...] = (32, 64, 128, 256, 512, 512, 512)
    """Widths of the dynamics image branch's seven 3x3 convs (the paper's)."""
    action_hidden: int = 80
    """Width of the dynamics model's own action branch (the paper's: FC 4->80->80)."""

    def __post_init__(self) -> None:
        _check_types("model_config.image_dynamics", self)
        owner = "model_config.image_dynamics"
        _positive(owner, self, ("action_hidden",))
        value = tuple(self.channels)
        if len(value) != 7 or not all(isinstance(c, int) and c > 0 for c in value):
            _fail(owner, "channels", value, "must be 7 positive integers")
        object.__setattr__(self, "channels", value)  # lists from JSON become tuples


@dataclass(frozen=True)
class LatentDynamicsConfig:
    """This project's low-rank dynamics from the latent state (`ModelConfig.dynamics` 'latent')."""

    rank: int = 8
    """Rank of the state-dependent corrections U V^T and P Q^T."""

    def __post_init__(self) -> None:
        _check_types("model_config.latent_dynamics", self)
        _positive("model_config.latent_dynamics", self, ("rank",))


@dataclass(frozen=True)
class SkipConfig:
    """`lld-skip`: its decoder also sees x(t) through a full-resolution refiner."""

    refiner_channels: int = 16
    """Width of the refiner."""

    def __post_init__(self) -> None:
        _check_types("model_config.lld_skip", self)
        _positive("model_config.lld_skip", self, ("refiner_channels",))


@dataclass(frozen=True)
class WarpConfig:
    """`lld-warp`: its next mask is the mask now, moved along a field linear in the drag."""

    hidden: int = 64
    """Width of the field's networks (its context MLP and its per-location MLP)."""
    grid: int = 13
    """Side of the grid on which the field is computed (about 4 px apart), then bilinearly
    upsampled to 50; a finer grid costs markedly more per training step."""
    mask_channels: int = 0
    """Width of the convs through which each place of the field also sees x(t) around it
    (0: the field sees only where it is relative to the grasp, and the context vector)."""
    unet_channels: int = 0
    """Base width c of a U-Net that computes the field from x(t) at every 2 x 2 px cell
    (channels c, 2c, 4c on 25, 13 and 7 cells; `FieldUNet`) instead of the grid's MLP; 0: the
    grid field. `grid` and `mask_channels` then do not apply."""
    crop: int = 0
    """Side (pixels, even) of a patch around the grasp in which a conv net on x(t) at full
    resolution adds to the field (`GraspCrop`), where the rope moves the most and the grid's
    4 px cells see it only averaged; 0: none. It predicted no better than the grid field
    alone, so the `default` preset leaves it off (docs/studies/lld-warp-crop.md)."""
    crop_channels: int = 8
    """Width of that net's convs."""
    smooth_sigma: float = 3.0
    """Blur (pixels) of the coarse prediction term: the predicted and true masks are compared
    blurred as well as sharp, so that a rope a few pixels off still learns which way to move."""
    smooth_weight: float = 3000.0
    """Weight of that term (summed squared error of the blurred masks) beside the sharp image
    loss, both times lambda_3; 0 drops it. Without it a field started at zero did not learn to
    move a line by 1-5 px (tests/models/test_warp.py)."""
    detach_context: bool = False
    """Whether the field's context sees the predicted latent state without passing gradient
    back to the dynamics: then the dynamics learn only from their own terms (dyn and the plain
    decoder's pred_decoder), as `lld`'s do, and the warp's image loss trains the field alone."""
    flow_weight: float = 0.0
    """Weight of a term that compares the field with the rope's true motion (simulated data:
    at every pixel of the rope at t+1, the displacement from t of the nearest centreline point,
    `ropedyn.data.flow`), summed squared error in pixels, times lambda_3; 0: none. Windows
    without centrelines (an imported file, shifted masks) add nothing to it."""

    def __post_init__(self) -> None:
        _check_types("model_config.lld_warp", self)
        if not isinstance(self.detach_context, bool):
            _fail("model_config.lld_warp", "detach_context", self.detach_context, "must be a bool")
        for name in ("hidden", "grid", "crop_channels"):
            value = getattr(self, name)
            if not _integer(value) or value < 1:
                _fail("model_config.lld_warp", name, value, "must be a positive integer")
        if self.grid > 50:
            _fail("model_config.lld_warp", "grid", self.grid, "must be at most the mask's 50")
        m = self.mask_channels
        if not _integer(m) or m < 0:
            _fail("model_config.lld_warp", "mask_channels", m, "must be an integer >= 0")
        c = self.unet_channels
        if not _integer(c) or c < 0:
            _fail("model_config.lld_warp", "unet_channels", c, "must be an integer >= 0")
        if c and m:
            _fail(
                "model_config.lld_warp",
                "unet_channels",
                c,
                "a U-Net field sees x(t) itself: set mask_channels to 0 with it",
            )
        crop = self.crop
        if not _integer(crop) or crop < 0 or crop % 2 or crop > 50:
            _fail("model_config.lld_warp", "crop", crop, "must be an even integer in 0..50")
        _positive("model_config.lld_warp", self, ("smooth_sigma",))
        _non_negative("model_config.lld_warp", self, ("smooth_weight", "flow_weight"))


CENTRELINE_PERCEPTIONS = ("learned", "classical")
CENTRELINE_NETWORKS = ("conv", "transformer", "mlp")
CENTRELINE_DRAWINGS = ("redraw", "move")


@dataclass(frozen=True)
class CentrelineConfig:
    """`centreline`: a model whose state is the rope's centreline on the table
    (`ropedyn.models.centreline`). The camera and drawing settings are the simulator's."""

    n_vertices: int = 21
    """V, points of the centreline (the simulator's 20 capsules have 21)."""
    perception: str = "classical"
    """Mask -> centreline: 'learned' (a conv net trained on simulated centrelines) or
    'classical' (the mask's pixels back-projected, ordered along the rope, resampled)."""
    perception_channels: tuple[int, ...] = (16, 32, 64)
    """Widths of the learned perception's three stages of two 3x3 convs (the second strided)."""
    perception_hidden: int = 256
    """Width of its FC layer."""
    drawing: str = "redraw"
    """How a predicted centreline becomes the next mask: 'redraw' it as the simulator draws
    (the perception's error is in every prediction), or 'move' x(t)'s own pixels along the
    predicted motion of its centreline (unmoved parts stay exactly as they were)."""
    network: str = "transformer"
    """The dynamics network along the rope: 'transformer' (attention over the vertices),
    'conv' (dilated 1-D convs with a pooled global feature) or 'mlp' (the flattened rope)."""
    hidden: int = 64
    """Width of the dynamics network."""
    layers: int = 4
    """Blocks (conv, transformer) or hidden layers (mlp) of the dynamics network."""
    input_noise: float = 0.003
    """Std (m) of the noise added to the first centreline of each training window, so that
    the dynamics learn from states as uncertain as perceived ones."""
    rope_length: float = 0.6
    """Length (m) of the rope; the classical perception extends its ends to it."""
    rope_radius: float = 0.006
    """Height (m) of the rope's axis above the table: where masks are back-projected."""
    mask_halfwidth: float = 0.009
    """Drawing: a sub-pixel is covered within this distance (m) of the centreline."""
    supersample: int = 4
    """Drawing: sub-pixels per pixel side."""
    coverage_threshold: float = 0.3
    """Drawing: a pixel is rope when more than this fraction of it is covered."""
    camera_tilt_deg: float = 30.0
    camera_distance: float = 1.1
    camera_fovy_deg: float = 44.0
    """The camera the masks were taken with (the simulator's defaults)."""

    def __post_init__(self) -> None:
        _check_types("model_config.centreline", self)
        owner = "model_config.centreline"
        _choice(owner, self, "perception", CENTRELINE_PERCEPTIONS)
        _choice(owner, self, "network", CENTRELINE_NETWORKS)
        _choice(owner, self, "drawing", CENTRELINE_DRAWINGS)
        for name in ("n_vertices", "perception_hidden", "hidden", "layers", "supersample"):
            value = getattr(self, name)
            if not _integer(value) or value < 1:
                _fail(owner, name, value, "must be a positive integer")
        if self.n_vertices < 3:
            _fail(owner, "n_vertices", self.n_vertices, "must be at least 3")
        if self.network == "transformer" and self.hidden % 4:
            _fail(owner, "hidden", self.hidden, "must be a multiple of 4 (the transformer's heads)")
        value = tuple(self.perception_channels)
        if len(value) != 3 or not all(_integer(c) and c > 0 for c in value):
            _fail(owner, "perception_channels", value, "must be 3 positive integers")
        object.__setattr__(self, "perception_channels", value)
        _non_negative(owner, self, ("input_noise",))
        _positive(
            owner,
            self,
            ("rope_length", "rope_radius", "mask_halfwidth", "camera_distance"),
        )
        if not 0 < self.coverage_threshold < 1:
            _fail(owner, "coverage_threshold", self.coverage_threshold, "must lie in (0, 1)")
        if not _number(self.camera_tilt_deg) or not 0 <= self.camera_tilt_deg < 80:
            _fail(owner, "camera_tilt_deg", self.camera_tilt_deg, "must lie in [0, 80)")
        if not _number(self.camera_fovy_deg) or not 1 <= self.camera_fovy_deg <= 120:
            _fail(owner, "camera_fovy_deg", self.camera_fovy_deg, "must lie in [1, 120]")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and loss of a latent dynamics model (docs/design.md, Architecture)."""

    latent_state: int = 80
    """p, size of the latent state g (the paper: 80; its ablation: below 50 fails)."""
    latent_action: int = 80
    """q, size of the latent action a (the paper: 80; below 10 fails)."""
    latent_activation: str = "relu"
    """Activation of the state encoder's last FC layer: 'relu' (the paper's 'FC 1152->80 ReLU');
    'none', a linear latent (ours: with ReLU most latent units are zero on every frame;
    docs/studies/copy-baseline.md)."""
    encoder_channels: tuple[int, ...] = (32, 64, 128, 128, 128)
    """Widths of the state encoder's five 3x3 convs (the paper's); the pooling pattern is fixed."""
    decoder_channels: tuple[int, ...] = (128, 128, 128, 64, 32)
    """State decoder: channels of the reshaped 3x3 map, then of its four transposed convs."""
    encoder_coords: bool = False
    """Give the state encoder two more input planes, each pixel's column and row scaled to
    [-1, 1] ("CoordConv", Liu et al. 2018; ours). Max-pooling keeps how strongly a feature
    fires, not where inside its window: with the coordinates as inputs, where the rope lies
    can travel through the pools as a value."""
    decoder_refine: int = 0
    """0: the decoder's last transposed conv draws the mask (the paper's). n > 0: it outputs n
    channels instead, and a ReLU and one 3x3 conv at 50 x 50 draw the mask from them (ours)."""
    decoder_start: int = 3
    """Side of the map that the state decoder's FC layer writes: 3 (the paper's: 80 -> 1152, reshape
    128 x 3 x 3), or 5, 9, 15, 27, where a larger map enters the transposed convs further on
    (the widths of the maps before it go unused). The FC then places the rope on a finer grid
    itself, instead of leaving it to the upsampling convs (ours; the `default` preset keeps
    the paper's 3: docs/studies/decoder-start.md)."""
    action_hidden: int = 80
    """Hidden width of the action encoder and decoder MLPs (the paper: FC 4->80->80, 80->80->4)."""
    dynamics: str = "image"
    """'image': K, L from the image through a conv branch (the paper's); 'latent':
    K(g) = K0 + U(g) V^T and L(g, a) = L0 + P(g, a) Q^T, low rank, from the latent (ours)."""
    head_hidden: int = 6400
    """Hidden width of the K and L heads (the paper: 6400); of the trunks for 'latent' dynamics."""
    head_output_relu: bool = True
    """The K and L heads end in ReLU, so K, L >= 0 (the paper's 'FC 6400->6400 ReLU, reshape')."""
    normalize_action_input: bool = True
    """Feed (u - ACTION_LOW) / ACTION_SCALE, in [0, 1], to the action networks instead of raw
    units (ours: keeps l, metres, from vanishing beside x, y, pixels)."""
    theta_as_trig: bool = False
    """Feed theta to the action networks as (cos theta, sin theta) instead of one number, so
    that directions just above 0 and just below 2 pi look alike (ours; the paper feeds u)."""
    action_loss_units: str = "canonical"
    """'canonical': L_action in the action's own units (the reference code's: pixels, metres,
    radians, so an error of the whole l range costs as much as 0.14 px of x); 'normalized':
    each component divided by its range, theta's error wrapped to [-pi, pi] (ours)."""
    pred_rollout: str = "one-step"
    """How the dynamics stage predicts along a training window of k transitions: 'one-step'
    from every true x(t) (the paper's); 'latent': from x(0) only, each step from the model's
    own previous latent state, as latent rollouts run at test time (ours)."""
    image_loss: str = "bce"
    """'bce': summed binary cross-entropy (the reference code's); 'mse': summed squared
    error (as the paper writes L_state and L_pred)."""
    dice_weight: float = 0.0
    """Weight of a soft Dice loss per mask added to every image term (ours; 0: the paper's
    image loss alone). Summed BCE lets an uncertain prediction fade below 0.5 everywhere."""
    pos_weight: float = 1.0
    """How many times a rope pixel's term counts in every image loss, a background pixel's
    once (ours; 1: the reference code's plain sum). The masks are about 97% background."""
    w_action: float = 450.0
    """lambda_1, weight of L_action (the paper: 450)."""
    w_dyn: float = 900.0
    """lambda_2, weight of L_dyn, the L2 norm of the batch's latent residual (the paper: 900)."""
    w_pred: float = 10.0
    """lambda_3, weight of L_pred, the image loss of the predicted next mask (the paper: 10)."""
    image_dynamics: ImageDynamicsConfig = field(default_factory=ImageDynamicsConfig)
    """Settings of 'image' dynamics only (the paper's)."""
    latent_dynamics: LatentDynamicsConfig = field(default_factory=LatentDynamicsConfig)
    """Settings of 'latent' dynamics only."""
    lld_skip: SkipConfig = field(default_factory=SkipConfig)
    """Settings of the `lld-skip` model only."""
    lld_warp: WarpConfig = field(default_factory=WarpConfig)
    """Settings of the `lld-warp` model only."""
    e2c: E2CConfig = field(default_factory=E2CConfig)
    """Settings of the E2C / E2C++ baselines only; the other models ignore them."""
    centreline: CentrelineConfig = field(default_factory=CentrelineConfig)
    """Settings of the `centreline` model only."""

    def __post_init__(self) -> None:
        _check_types("model_config", self)
        owner = "model_config"
        _positive(owner, self, ("latent_state", "latent_action", "action_hidden", "head_hidden"))
        if not isinstance(self.encoder_coords, bool):
            _fail(owner, "encoder_coords", self.encoder_coords, "must be true or false")
        if not _integer(self.decoder_refine):
            _fail(owner, "decoder_refine", self.decoder_refine, "must be an integer")
        _non_negative(owner, self, ("decoder_refine",))
        start = self.decoder_start
        if not _integer(start) or start not in DECODER_STARTS:
            _fail(owner, "decoder_start", self.decoder_start, f"must be one of {DECODER_STARTS}")
        for name, n in (("encoder_channels", 5), ("decoder_channels", 5)):
            value = tuple(getattr(self, name))
            if len(value) != n or not all(isinstance(c, int) and c > 0 for c in value):
                _fail(owner, name, value, f"must be {n} positive integers")
            object.__setattr__(self, name, value)  # lists from JSON become tuples
        _choice(owner, self, "dynamics", DYNAMICS_KINDS)
        _choice(owner, self, "image_loss", IMAGE_LOSSES)
        _choice(owner, self, "latent_activation", LATENT_ACTIVATIONS)
        _choice(owner, self, "action_loss_units", ACTION_LOSS_UNITS)
        _choice(owner, self, "pred_rollout", PRED_ROLLOUTS)
        _non_negative(owner, self, ("w_action", "w_dyn", "w_pred", "dice_weight"))
        _positive(owner, self, ("pos_weight",))


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation schedule (the paper's training order and hyperparameters, docs/design.md)."""

    order: str = "two-stage"
    """'two-stage': autoencoders, then dynamics with them frozen (paper's choice); 'joint'."""
    epochs_autoencoder: int = 500
    """Maximum epochs of the autoencoder stage (the paper: 500)."""
    epochs_dynamics: int = 500
    """Maximum epochs of the dynamics stage (the paper: 500)."""
    epochs_joint: int = 500
    """Maximum epochs of joint training (ablation; the paper gives no number, ours)."""
    epochs_finetune: int = 0
    """Two-stage order only: epochs of a third stage that trains every part jointly (all four
    losses) from the two stages' result, so that the decoder learns to draw the predicted
    states and the encoder to make them predictable (ours; off in every preset, as it
    blurred the masks: docs/studies/dynamics-rate.md). 0: none."""
    lr_finetune: float = 0.0
    """Adam learning rate of the fine-tuning stage; 0: `lr_dynamics` (or `lr` when that is 0)."""
    patience: int = 0
    """Stop a stage after this many epochs without validation improvement; 0 runs every epoch
    (the reference schedule). The best validation weights are kept either way."""
    min_delta: float = 0.0
    """Relative improvement of the validation loss that counts as improving."""
    batch_size: int = 32
    """Windows per batch (the paper: 32)."""
    lr: float = 1e-3
    """Adam learning rate (the paper: 1e-3)."""
    lr_dynamics: float = 0.0
    """Adam learning rate of the two-stage dynamics stage; 0: `lr` (the paper uses one)."""
    lr_schedule: str = "constant"
    """'constant' (the paper's) or 'cosine': each stage's rate falls from its starting value
    along a half cosine to `lr_final` times it at the stage's maximum epochs, set per epoch."""
    lr_final: float = 0.05
    """Last rate of a 'cosine' schedule as a fraction of the stage's starting rate."""
    lr_schedule_dynamics: str = ""
    """The schedule of the two-stage dynamics stage; "": `lr_schedule`."""
    window: int = 1
    """Transitions per training sample; each is a one-step prediction from the true mask."""
    augment: bool = True
    """Random translations and flips of training windows, as the paper's (docs/design.md, Data)."""
    augment_shift: int = 10
    """Largest translation in pixels on each axis (the paper: +-10); 0: none."""
    augment_vflip: bool = True
    """Vertical flips as well as horizontal ones (the paper: both). Under this project's oblique
    camera only the horizontal flip is exact (docs/studies/copy-baseline.md)."""
    augment_world: int = 0
    """Rigid copies per training episode (`ropedyn.data.rigid`): each episode turned and moved on
    the table and re-drawn through the camera, exact under this camera where image shifts are
    not; made once when training starts. Needs a simulated file (centrelines). 0: none."""
    seed: int = 0
    """The one seed of a run: initialisation, shuffling and augmentation."""
    init_autoencoder: str = ""
    """A run folder (its checkpoints/best.pt) or checkpoint file whose state and action
    autoencoders this run starts from; two-stage training then skips the autoencoder stage, so
    several dynamics models can share one trained autoencoder. "" trains its own."""
    device: str = "auto"
    """'auto' picks CUDA when available, else CPU."""
    num_threads: int | str = DEFAULT_THREADS
    """torch CPU threads: 'auto' (the free cores when the run starts, `ropedyn.threads`), a
    count, or 0 for torch's default (one per core)."""
    progress: bool = True
    """Show a progress bar (only on a terminal)."""
    tensorboard: bool = True
    """Write TensorBoard scalars to RUN_DIR/tb."""
    checkpoint_minutes: float = 10.0
    """Also write checkpoints/last.pt inside an epoch once this many minutes have passed since
    the last one, so that an interrupted run resumes at that batch, not at the epoch's start
    (an epoch of `lld-warp` on 20,000 transitions takes 16-20 minutes on one CPU thread).
    0: only at the end of each epoch. Single-process runs only."""

    def __post_init__(self) -> None:
        _check_types("train", self)
        owner = "train"
        _choice(owner, self, "order", ORDERS)
        _choice(owner, self, "device", DEVICES)
        _choice(owner, self, "lr_schedule", LR_SCHEDULES)
        _choice(owner, self, "lr_schedule_dynamics", ("", *LR_SCHEDULES))
        _positive(owner, self, ("batch_size", "lr", "window"))
        for name in (
            "epochs_autoencoder",
            "epochs_dynamics",
            "epochs_joint",
            "epochs_finetune",
            "patience",
            "augment_shift",
            "augment_world",
        ):
            value = getattr(self, name)
            if not _integer(value) or value < 0:
                _fail(owner, name, value, "must be an integer >= 0")
        try:
            check_threads(self.num_threads)
        except ValueError:
            _fail(owner, "num_threads", self.num_threads, f"must be 'auto' or 0..{MAX_THREADS}")
        _non_negative(owner, self, ("checkpoint_minutes",))
        if not 0.0 <= self.min_delta < 1.0:
            _fail(owner, "min_delta", self.min_delta, "must lie in [0, 1)")
        _non_negative(owner, self, ("lr_dynamics", "lr_finetune"))
        if not 0.0 < self.lr_final <= 1.0:
            _fail(owner, "lr_final", self.lr_final, "must lie in (0, 1]")
        if not isinstance(self.init_autoencoder, str):
            _fail(owner, "init_autoencoder", self.init_autoencoder, "must be a path string")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            _fail(owner, "seed", self.seed, "must be an integer")


@dataclass(frozen=True)
class RunConfig:
    """Everything a training run needs besides the data file and the run folder."""

    model: str = "lld"
    """Registry name (`known_models()`; ropedyn.models.registry.MODEL_NAMES once imported)."""
    preset: str = "paper"
    """The preset this config started from; recorded for the reader."""
    model_config: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self) -> None:
        _check_types("run", self)
        if self.model not in _KNOWN_MODELS:
            _fail("run", "model", self.model, f"must be one of {', '.join(_KNOWN_MODELS)}")
        _choice("run", self, "preset", PRESET_NAMES)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-compatible dict (tuples become lists)."""
        return _to_plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        """Inverse of to_dict; unknown or missing keys are errors naming the key."""
        return _from_dict(cls, d, "run")

    def with_overrides(self, overrides: dict[str, Any]) -> RunConfig:
        """Copy with 'section.field' (or top-level 'model') keys replaced, then validated."""
        d = self.to_dict()
        for key, value in overrides.items():
            key = migrations.moved_key(key)  # a key under its name before a move
            *path, leaf = key.split(".")
            node = d
            for part in path:
                if not isinstance(node.get(part), dict):
                    raise ValueError(f"unknown config key {key!r}")
                node = node[part]
            if leaf not in node:
                raise ValueError(f"unknown config key {key!r}")
            node[leaf] = value
        return RunConfig.from_dict(d)


def _to_plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_plain(v) for v in value]
    return value


def _from_dict(cls: type, d: dict[str, Any], owner: str) -> Any:
    if not isinstance(d, dict):
        raise ValueError(f"{owner} must be a mapping, got {type(d).__name__}")
    if cls is ModelConfig:
        d = migrations.move_into_sections(d, lambda: dataclasses.asdict(ModelConfig()))
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise ValueError(f"{owner}: unknown key(s) {', '.join(unknown)}")
    missing = sorted(set(known) - set(d) - set(migrations.may_lack(cls.__name__)))
    if missing:
        raise ValueError(f"{owner}: missing key(s) {', '.join(missing)}")
    kwargs = {}
    for name, value in d.items():
        if (cls, name) in _NESTED:
            value = _from_dict(
                _NESTED[cls, name], value, name if cls is RunConfig else f"{owner}.{name}"
            )
        kwargs[name] = value
    return cls(**kwargs)


_NESTED = {
    (RunConfig, "model_config"): ModelConfig,
    (RunConfig, "train"): TrainConfig,
    (ModelConfig, "e2c"): E2CConfig,
    (ModelConfig, "image_dynamics"): ImageDynamicsConfig,
    (ModelConfig, "latent_dynamics"): LatentDynamicsConfig,
    (ModelConfig, "lld_skip"): SkipConfig,
    (ModelConfig, "lld_warp"): WarpConfig,
    (ModelConfig, "centreline"): CentrelineConfig,
}


def config_differences(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two to_dict() results, runtime fields excluded
    and start paths (START_PATH_FIELDS) compared by whether they are given."""
    out = []
    for key in sorted(set(a) | set(b)):
        name = f"{prefix}{key}"
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_differences(va, vb, f"{name}.")
        elif name in START_PATH_FIELDS:
            if bool(va) != bool(vb):
                out.append(f"{name}: {va!r} != {vb!r}")
        elif va != vb and name not in RUNTIME_FIELDS:
            out.append(f"{name}: {va!r} != {vb!r}")
    return out


def get_preset(name: str) -> RunConfig:
    """The named preset: 'paper' (the paper's design), 'default' (fast on a CPU), 'tiny' (tests)."""
    if name == "paper":
        return RunConfig(preset="paper")
    if name == "default":
        # Fast on a CPU; the table: docs/models.md, "Presets"; which study chose each value:
        # docs/studies/index.md, "What decided the current defaults".
        model = ModelConfig(
            encoder_channels=(16, 32, 64, 64, 64),
            decoder_channels=(64, 64, 32, 32, 16),
            dynamics="latent",
            head_hidden=128,
            latent_dynamics=LatentDynamicsConfig(rank=8),
            head_output_relu=False,  # K = K0 + U V^T needs signed entries
            latent_activation="none",
            theta_as_trig=True,
            action_loss_units="normalized",
            pred_rollout="latent",
        )
        train = TrainConfig(
            # with 4 rigid copies an epoch is five passes over the file's training episodes,
            # so these few epochs reconstruct better than many more without copies
            # (docs/studies/default-second-seed.md)
            epochs_autoencoder=14,
            epochs_dynamics=16,
            epochs_joint=50,
            patience=4,
            min_delta=1e-3,
            batch_size=64,
            lr=2e-3,
            # a lower rate for the dynamics stage: a linear latent's units are large, and at
            # the shared rate Adam's first steps on K0 sent three-step latent rollouts off the
            # decoder's range (docs/studies/copy-baseline.md); the value itself:
            # docs/studies/dynamics-rate.md
            lr_dynamics=6e-4,
            window=3,
            augment_shift=0,
            augment_vflip=False,
            augment_world=4,
        )
        return RunConfig(preset="default", model_config=model, train=train)
    if name == "tiny":
        model = ModelConfig(
            latent_state=16,  # 8 often ends with every latent unit dead (ReLU) and a blank decoder
            latent_action=8,
            encoder_channels=(8, 8, 16, 16, 16),  # half as wide learnt shapes far slower
            decoder_channels=(16, 16, 16, 8, 8),
            action_hidden=8,
            dynamics="latent",
            image_dynamics=ImageDynamicsConfig((4, 4, 4, 4, 4, 4, 4), action_hidden=8),
            head_hidden=16,
            latent_dynamics=LatentDynamicsConfig(rank=2),
            head_output_relu=False,
        )
        train = TrainConfig(
            epochs_autoencoder=2,
            epochs_dynamics=2,
            epochs_joint=2,
            batch_size=8,
            augment=False,
            progress=False,
            tensorboard=False,
            num_threads=1,  # a tiny model's epochs are too short for a second thread to pay
        )
        return RunConfig(preset="tiny", model_config=model, train=train)
    raise ValueError(f"preset={name!r}: must be one of {', '.join(PRESET_NAMES)}")
