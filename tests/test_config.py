"""RunConfig: presets, JSON round trip, validation errors that name field and value."""

from __future__ import annotations

import dataclasses
import json

import pytest

from ropedyn.config import ModelConfig, RunConfig, TrainConfig, config_differences, get_preset


@pytest.mark.parametrize("name", ["paper", "default", "tiny"])
def test_presets_round_trip_through_json(name: str) -> None:
    config = get_preset(name)
    again = RunConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config


def test_paper_preset_has_the_paper_values() -> None:
    cfg = get_preset("paper")
    m, t = cfg.model_config, cfg.train
    assert (m.latent_state, m.latent_action) == (80, 80)
    assert (m.w_action, m.w_dyn, m.w_pred) == (450, 900, 10)
    assert m.image_loss == "bce" and m.dynamics == "image" and m.head_hidden == 6400
    assert (t.lr, t.batch_size, t.epochs_autoencoder, t.epochs_dynamics) == (1e-3, 32, 500, 500)
    assert t.order == "two-stage"


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: ModelConfig(latent_state=0), r"model_config.latent_state=0: must be a positive"),
        (
            lambda: ModelConfig(image_loss="l1"),
            r"model_config.image_loss='l1': must be one of bce, mse",
        ),
        (lambda: ModelConfig(encoder_channels=(8, 8)), r"model_config.encoder_channels=\(8, 8\)"),
        (lambda: ModelConfig(w_dyn=-1.0), r"model_config.w_dyn=-1.0: must be a number >= 0"),
        (lambda: TrainConfig(order="both"), r"train.order='both': must be one of two-stage, joint"),
        (lambda: TrainConfig(lr=0.0), r"train.lr=0.0: must be a positive number"),
        (lambda: TrainConfig(device="tpu"), r"train.device='tpu'"),
        (lambda: RunConfig(model="e3c"), r"run.model='e3c': must be one of"),
    ],
)
def test_validation_names_field_and_value(build, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build()


def test_overrides_and_their_errors() -> None:
    cfg = get_preset("tiny").with_overrides({"train.lr": 0.01, "model": "global"})
    assert cfg.train.lr == 0.01 and cfg.model == "global"
    with pytest.raises(ValueError, match="unknown config key 'train.learning_rate'"):
        cfg.with_overrides({"train.learning_rate": 0.1})
    with pytest.raises(ValueError, match="train.batch_size=-3"):
        cfg.with_overrides({"train.batch_size": -3})
    d = cfg.to_dict()
    d["train"]["colour"] = "red"
    with pytest.raises(ValueError, match="train: unknown key"):
        RunConfig.from_dict(d)


def test_config_differences_ignore_runtime_fields() -> None:
    a = get_preset("tiny")
    b = a.with_overrides({"train.device": "cpu", "train.progress": True, "train.num_threads": 2})
    assert config_differences(a.to_dict(), b.to_dict()) == []
    c = a.with_overrides({"train.seed": 5})
    assert config_differences(a.to_dict(), c.to_dict()) == ["train.seed: 0 != 5"]


def test_config_needs_no_torch() -> None:
    """Building and checking every preset imports neither torch nor MuJoCo."""
    import subprocess
    import sys

    code = (
        "import sys, ropedyn.config as c\n"
        "for name in c.PRESET_NAMES: c.get_preset(name)\n"
        "c.RunConfig(model='e2c++')\n"
        "assert 'torch' not in sys.modules and 'mujoco' not in sys.modules, 'heavy import'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_builtin_model_names_match_the_registry() -> None:
    from ropedyn.config import BUILTIN_MODELS, known_models
    from ropedyn.models import MODEL_NAMES

    assert tuple(MODEL_NAMES) == BUILTIN_MODELS
    assert set(known_models()) >= set(MODEL_NAMES)


def test_e2c_settings_are_config_and_old_configs_get_the_old_values() -> None:
    from ropedyn.config import E2CConfig

    config = get_preset("default").with_overrides({"model_config.e2c.w_kl_trans": 0.5})
    d = config.to_dict()
    assert d["model_config"]["e2c"]["w_kl_trans"] == 0.5
    assert RunConfig.from_dict(json.loads(json.dumps(d))) == config
    # a config saved before E2C's settings were fields has no "e2c": the values it ran with
    del d["model_config"]["e2c"]
    assert RunConfig.from_dict(d).model_config.e2c == E2CConfig()
    with pytest.raises(ValueError, match="w_kl_trans"):
        E2CConfig(w_kl_trans=-1.0)
    with pytest.raises(ValueError, match="model_config.e2c: unknown key"):
        bad = config.to_dict()
        bad["model_config"]["e2c"]["nope"] = 1
        RunConfig.from_dict(bad)


def test_e2c_model_uses_its_config() -> None:
    from ropedyn.config import E2CConfig
    from ropedyn.models import build_model

    base = get_preset("tiny").model_config
    cfg = dataclasses.replace(base, e2c=E2CConfig(transition_hidden=7, w_kl_trans=0.5))
    model = build_model("e2c++", cfg)
    assert model.w_kl_trans == 0.5 and model.transition_hidden == 7
    assert any(p.shape[0] == 7 for p in model.dynamics.parameters())


def test_config_differences_compare_start_paths_by_whether_given() -> None:
    """A run started from runs/ae resumes after its folder moved; one with and one without
    init_autoencoder are different runs."""
    a = get_preset("tiny").with_overrides({"train.init_autoencoder": "/old/runs/ae"})
    moved = a.with_overrides({"train.init_autoencoder": "/new/runs/ae"})
    assert config_differences(a.to_dict(), moved.to_dict()) == []
    none = a.with_overrides({"train.init_autoencoder": ""})
    assert config_differences(a.to_dict(), none.to_dict()) == [
        "train.init_autoencoder: '/old/runs/ae' != ''"
    ]


FAMILY_SECTIONS = ("lld_skip", "lld_warp", "centreline", "e2c")
"""ModelConfig's sections that belong to one model family each."""


@pytest.mark.parametrize("name", ["paper", "default", "tiny"])
def test_shared_presets_hold_no_family_settings(name: str) -> None:
    """Each family's defaults live beside it (its registered presets), not in the presets
    every model shares."""
    shared = get_preset(name).model_config
    for section in FAMILY_SECTIONS:
        assert getattr(shared, section) == getattr(ModelConfig(), section), section


def test_a_family_preset_applies_for_its_model_only_and_follows_a_model_change() -> None:
    import ropedyn.models  # noqa: F401  (registers the families and their presets)
    from ropedyn.config import for_model, preset_for

    warp = preset_for("default", "lld-warp").model_config.lld_warp
    assert (warp.detach_context, warp.flow_weight, warp.mask_channels) == (True, 20.0, 32)
    base = preset_for("default", "lld").with_overrides(
        {"train.seed": 3, "model_config.latent_state": 40}
    )
    turned = for_model(base, "lld-warp")  # a sweep whose grid varies the model
    assert turned.model == "lld-warp" and turned.model_config.lld_warp == warp
    assert (turned.train.seed, turned.model_config.latent_state) == (3, 40)  # what base set
    back = for_model(turned, "lld")
    assert back == base
