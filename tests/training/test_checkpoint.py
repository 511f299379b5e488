"""Checkpoints round-trip exactly and refuse anything that is not one of ours."""

from __future__ import annotations

import collections
import os

import pytest
import torch

from ropedyn.models import build_model
from ropedyn.training.checkpoint import (
    FORMAT_VERSION,
    CheckpointError,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)


class Foreign:
    """An arbitrary object: unpickling it would run code, so loading must refuse it."""


class RunsACommand:
    """Unpickled, this would call os.system: the classic malicious checkpoint."""

    def __reduce__(self):
        return (os.system, ("echo this must never run",))


def test_save_load_round_trip_is_exact(tmp_path, tiny_config) -> None:
    torch.manual_seed(0)
    model = build_model(tiny_config.model, tiny_config.model_config)
    path = save_checkpoint(
        tmp_path / "m.pt", {"config": tiny_config.to_dict(), "model": model.state_dict()}
    )
    assert not list(tmp_path.glob(".*tmp*"))  # the temporary file was renamed away
    loaded, config = model_from_checkpoint(path)
    assert config == tiny_config
    for (ka, va), (kb, vb) in zip(
        model.state_dict().items(), loaded.state_dict().items(), strict=True
    ):
        assert ka == kb and torch.equal(va, vb)
    x, u = torch.rand(2, 1, 50, 50), torch.tensor([[25.0, 25.0, 0.1, 1.0]] * 2)
    assert torch.equal(model.eval().step(x, u), loaded.step(x, u))


def test_missing_and_corrupt_files(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        load_checkpoint(tmp_path / "nothing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00not a checkpoint at all")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(bad)


def test_foreign_checkpoints_are_refused(tmp_path, tiny_config) -> None:
    plain = tmp_path / "plain.pt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, plain)
    with pytest.raises(CheckpointError, match="not a ropedyn checkpoint"):
        load_checkpoint(plain)
    pickled = tmp_path / "pickled.pt"
    torch.save({"kind": "ropedyn-checkpoint", "obj": Foreign()}, pickled)
    with pytest.raises(CheckpointError, match="other than tensors and primitives"):
        load_checkpoint(pickled)


def test_a_checkpoint_that_would_run_code_is_refused_as_unsafe(tmp_path, capfd) -> None:
    evil = tmp_path / "evil.pt"
    torch.save({"kind": "ropedyn-checkpoint", "model": RunsACommand()}, evil)
    with pytest.raises(CheckpointError, match=r"\(posix.system\); refused as unsafe") as caught:
        load_checkpoint(evil)
    assert "corrupt" not in str(caught.value)
    assert "must never run" not in capfd.readouterr().out


def test_other_format_version_and_mismatched_weights(tmp_path, tiny_config) -> None:
    model = build_model(tiny_config.model, tiny_config.model_config)
    future = tmp_path / "future.pt"
    torch.save({"kind": "ropedyn-checkpoint", "format_version": FORMAT_VERSION + 1}, future)
    with pytest.raises(CheckpointError, match=f"format_version {FORMAT_VERSION + 1}"):
        load_checkpoint(future)
    other = tiny_config.with_overrides({"model_config.latent_state": 6})
    wrong = save_checkpoint(
        tmp_path / "wrong.pt", {"config": other.to_dict(), "model": model.state_dict()}
    )
    with pytest.raises(CheckpointError, match="weights do not fit the lld model its config"):
        model_from_checkpoint(wrong)
    broken = save_checkpoint(
        tmp_path / "broken.pt", {"config": {"model": "lld"}, "model": collections.OrderedDict()}
    )
    with pytest.raises(CheckpointError, match="its config is not valid"):
        model_from_checkpoint(broken)


def test_a_checkpoint_from_before_a_config_key_existed_resumes(tmp_path) -> None:
    """A run saved before ModelConfig had `e2c` resumes: the key takes the values it ran with."""
    from ropedyn.config import get_preset
    from ropedyn.training.checkpoint import check_same_config

    config = get_preset("tiny")
    old = config.to_dict()
    del old["model_config"]["e2c"]
    check_same_config({"config": old}, config, tmp_path / "last.pt")  # no error
    changed = config.with_overrides({"model_config.e2c.w_kl_trans": 0.5})
    with pytest.raises(Exception, match="model_config.e2c.w_kl_trans"):
        check_same_config({"config": old}, changed, tmp_path / "last.pt")


@pytest.mark.parametrize(
    "weights, message",
    [
        ("lld", r"'model' entry is a str, not a dict of weight tensors"),
        ([1, 2], r"'model' entry is a list"),
        ({"w": 1.0}, r"holds 'w': float; weights must be tensors"),
        ({"w": torch.eye(3).to_sparse()}, r"weight 'w' is a torch.sparse_coo tensor, not dense"),
    ],
)
def test_weights_that_are_not_a_state_dict_are_named(tmp_path, tiny_config, weights, message):
    """A checkpoint whose "model" was a string or a list once gave an AttributeError, a sparse
    tensor a NotImplementedError."""
    path = save_checkpoint(tmp_path / "odd.pt", {"config": tiny_config.to_dict(), "model": weights})
    with pytest.raises(CheckpointError, match=message):
        model_from_checkpoint(path)


def test_a_small_file_naming_a_huge_model_is_refused_before_building(
    tmp_path, tiny_config, monkeypatch
):
    """A 94 KB best.pt whose config said latent_state=300 on the paper preset built 764 M
    parameters (3.2 GB, 13 s) before it was refused; its config is now compared with its
    weights on the meta device first."""
    from ropedyn.config import get_preset
    from ropedyn.training import checkpoint

    small = build_model(tiny_config.model, tiny_config.model_config)
    huge = get_preset("paper").with_overrides({"model_config.latent_state": 300})
    path = save_checkpoint(
        tmp_path / "best.pt", {"config": huge.to_dict(), "model": small.state_dict()}
    )
    built = []
    monkeypatch.setattr(checkpoint, "build_model", lambda *a: built.append(a))
    with pytest.raises(CheckpointError, match="do not fit the lld model its config describes"):
        model_from_checkpoint(path)
    assert built == []
