"""`load_run`, where every command gets its model: devices, non-finite weights, config.json."""

from __future__ import annotations

import json
import warnings

import pytest
import torch

from ropedyn.cli import main
from ropedyn.errors import Note
from ropedyn.models import build_model
from ropedyn.training import CheckpointError, load_run, read_run_config
from ropedyn.training.checkpoint import save_checkpoint
from ropedyn.training.run import resolve_device


@pytest.fixture
def run_dir(tmp_path, tiny_config):
    """A run folder as `train` leaves it: checkpoints/best.pt and config.json (no training)."""
    torch.manual_seed(0)
    model = build_model(tiny_config.model, tiny_config.model_config)
    run = tmp_path / "run"
    payload = {"config": tiny_config.to_dict(), "model": model.state_dict()}
    save_checkpoint(run / "checkpoints" / "best.pt", payload)
    config = {**tiny_config.to_dict(), "data": "rope.h5", "data_bytes": 1, "data_sha256": "ab"}
    (run / "config.json").write_text(json.dumps(config))
    return run


def loaded_without_notes(run, *args):
    with warnings.catch_warnings():
        warnings.simplefilter("error", Note)
        return load_run(run, *args)


def test_unknown_or_unavailable_devices_are_named(run_dir, rope_file, tmp_path, capsys) -> None:
    with pytest.raises(ValueError, match=r"device='tpu' is not a torch device \(use cpu, cuda"):
        load_run(run_dir, "best", "tpu")
    with pytest.raises(ValueError, match="device='meta' holds no weights"):
        load_run(run_dir, "best", "meta")
    if not torch.cuda.is_available():
        for name in ("cuda", "cuda:1"):
            with pytest.raises(ValueError, match=f"device='{name}' was asked for, but .* no CUDA"):
                load_run(run_dir, "best", name)
    else:
        count = torch.cuda.device_count()
        with pytest.raises(ValueError, match=f"this machine has {count} CUDA device"):
            resolve_device(f"cuda:{count}")
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device(torch.device("cpu")) == torch.device("cpu")
    assert load_run(run_dir, "best", torch.device("cpu"))[1].preset == "tiny"
    argv = ["plan", "--runs", str(run_dir), "--data", str(rope_file), "--out", str(tmp_path / "p")]
    assert main([*argv, "--device", "tpu", "--trials", "1", "--goal-steps"]) == 2
    err = capsys.readouterr().err
    assert "device='tpu' is not a torch device" in err and "best.pt" not in err
    assert not (tmp_path / "p").exists()


def test_non_finite_weights_are_refused(run_dir, tiny_config, tmp_path, capsys) -> None:
    best = run_dir / "checkpoints" / "best.pt"
    model, _ = loaded_without_notes(run_dir)
    for poison in (float("nan"), float("inf")):
        state = model.state_dict()
        name = next(iter(state))
        state[name] = torch.full_like(state[name], poison)
        save_checkpoint(best, {"config": tiny_config.to_dict(), "model": state})
        with pytest.raises(CheckpointError, match=r"best.pt: 1 of \d+ weight tensors hold NaN "):
            load_run(run_dir)
    nan = {k: torch.full_like(v, float("nan")) for k, v in model.state_dict().items()}
    save_checkpoint(best, {"config": tiny_config.to_dict(), "model": nan})
    argv = ["predict", "--run", str(run_dir), "--data", "x.h5", "--index", "0"]
    assert main([*argv, "--out", str(tmp_path / "p.png"), "--device", "cpu"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "weight tensors hold NaN or infinite values" in err


def test_a_config_json_that_disagrees_is_a_note(run_dir, rope_file, tmp_path, capsys) -> None:
    path = run_dir / "config.json"
    recorded = json.loads(path.read_text())
    recorded["train"]["num_threads"] = 7  # runtime fields may differ: no note
    recorded["data"] = "moved/rope.h5"  # so may the data file's keys
    path.write_text(json.dumps(recorded))
    loaded_without_notes(run_dir)
    recorded["train"]["lr"] = 0.5
    recorded["model_config"]["latent_state"] = 99
    path.write_text(json.dumps(recorded))
    with pytest.warns(Note, match=r"config.json disagrees with the config inside .*best.pt"):
        model, config = load_run(run_dir)
    assert config.train.lr != 0.5 and config.model_config.latent_state == 16  # the checkpoint's
    with pytest.warns(Note, match=r"model_config.latent_state: 99 != 16; train.lr: 0.5 != "):
        load_run(run_dir)
    path.write_text("{not json")
    with pytest.warns(Note, match=r"config.json cannot be read \(.*\); using the config inside"):
        load_run(run_dir)
    path.unlink()
    loaded_without_notes(run_dir)  # nothing to disagree with
    recorded["model_config"]["latent_state"] = 16
    path.write_text(json.dumps(recorded))
    argv = ["plan", "--runs", str(run_dir), "--data", str(rope_file), "--out", str(tmp_path / "p")]
    argv += ["--trials", "1", "--goal-steps", "--population", "8", "--elites", "2"]
    assert main([*argv, "--random-draws", "1", "--max-iterations", "1"]) == 0
    err = capsys.readouterr().err
    assert f"ropedyn plan: note: {path} disagrees with the config inside" in err
    assert "train.lr: 0.5 != 0.001" in err and err.count("note:") == 1


def test_read_run_config_names_the_file(run_dir) -> None:
    path = run_dir / "config.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match=f"{path} is not valid JSON"):
        read_run_config(run_dir)
    path.write_text(json.dumps({"model": "lld", "unknown_section": {}}))
    with pytest.raises(ValueError, match=f"^{path}: .*unknown_section"):
        read_run_config(run_dir)
    path.write_text("[1, 2]")
    with pytest.raises(ValueError, match=f"{path} holds list, not a config object"):
        read_run_config(run_dir)


@pytest.mark.parametrize("run_dir", [None, 123, b"runs/lld", ["runs/lld"]])
def test_a_run_dir_that_is_no_path_is_a_type_error_naming_it(run_dir) -> None:
    """`load_run(None)` and `load_run(123)` once failed inside pathlib."""
    with pytest.raises(TypeError, match=r"run_dir must be a run folder's path or 'pretrained:"):
        load_run(run_dir)
