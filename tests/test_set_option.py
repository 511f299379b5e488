"""`--set KEY=VALUE`: any config field of train, simulate and plan, beside the named flags."""

import pytest

from ropedyn.cli import build_parser, main
from ropedyn.commands import options
from ropedyn.commands.train import config_from_args


def test_set_values_reads_json_or_strings() -> None:
    got = options.set_values(["train.lr=1e-3", "a=[8, 16]", "b=true", "c=cpu", "sim.d=2"], "sim.")
    assert got == {"train.lr": 1e-3, "a": [8, 16], "b": True, "c": "cpu", "d": 2}
    with pytest.raises(Exception, match="expected KEY=VALUE"):
        options.set_values(["nonsense"])


def test_train_set_overrides_any_field_and_wins_over_flags() -> None:
    argv = ["train", "--data", "x.h5", "--out", "r", "--seed", "3"]
    argv += ["--set", "train.seed=4", "--set", "train.lr=0.001", "--set", "model_config.rank=4"]
    argv += ["--set", "model_config.e2c.w_kl_trans=0.5"]
    config = config_from_args(build_parser("train").parse_args(argv))
    assert config.train.seed == 4 and config.train.lr == 0.001
    assert config.model_config.latent_dynamics.rank == 4
    assert config.model_config.e2c.w_kl_trans == 0.5


def test_bad_set_keys_are_one_line_errors(tmp_path, capsys) -> None:
    data = tmp_path / "x.h5"
    assert main(["train", "--data", str(data), "--out", str(tmp_path / "r"),
                 "--set", "train.nope=1"]) == 2  # fmt: skip
    assert "unknown config key 'train.nope'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    assert main(["simulate", "--out", str(tmp_path / "s.h5"), "--set", "nope=1"]) == 2
    assert "unknown SimConfig fields: nope" in capsys.readouterr().err
    assert main(["simulate", "--out", str(tmp_path / "s.h5"), "--set", "n_segments=-3"]) == 2
    assert "n_segments" in capsys.readouterr().err
    assert not (tmp_path / "s.h5").exists()


def test_simulate_set_reaches_the_simulator_config(tmp_path, monkeypatch) -> None:
    seen = {}

    def fake_collect(out, transitions, seed, workers, config, progress, ray_address=None):
        seen["config"] = config

    import importlib

    module = importlib.import_module("ropedyn.sim.collect")  # the package re-exports the name
    monkeypatch.setattr(module, "collect", fake_collect)
    argv = ["simulate", "--out", str(tmp_path / "s.h5"), "--transitions", "5"]
    assert main(argv + ["--set", "sim.p_off_rope=0.25", "--max-episode-actions", "7"]) == 0
    assert seen["config"].p_off_rope == 0.25 and seen["config"].max_episode_actions == 7


def test_train_shows_a_dozen_named_flags_and_every_config_key(capsys) -> None:
    """One way to set each setting: the named flags are what every run chooses; the config
    keys are listed with the preset's values and set with --set."""
    import re

    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    options_part = text.split("options:")[1].split("Every other setting")[0]
    named = sorted(set(re.findall(r"^  (--[a-z-]+)", options_part, re.MULTILINE)))
    assert len(named) <= 12, named
    assert "--lr-dynamics" not in named and "--set" in named
    assert "  train.lr_dynamics=0.0006" in text and "  model_config.latent_dynamics.rank=8" in text


def test_older_named_flags_still_work_with_a_note_naming_their_set() -> None:
    from ropedyn.errors import Note

    argv = ["train", "--data", "x.h5", "--out", "r", "--lr-dynamics", "3e-4", "--window", "4"]
    with pytest.warns(Note, match=r"--lr-dynamics is --set train.lr_dynamics=0.0003; --window is"):
        config = config_from_args(build_parser("train").parse_args(argv + ["--no-progress"]))
    assert config.train.lr_dynamics == 3e-4 and config.train.window == 4
    assert config.train.progress is False


def test_train_threads_default_to_the_presets_count() -> None:
    """`--threads` left out takes the preset's count: once the flag's own default (auto)
    overrode the `tiny` preset's one thread."""

    def threads(*flags: str):
        argv = ["train", "--data", "x.h5", "--out", "r", *flags]
        return config_from_args(build_parser("train").parse_args(argv)).train.num_threads

    assert threads() == "auto" and threads("--preset", "tiny") == 1
    assert threads("--preset", "tiny", "--threads", "2") == 2
