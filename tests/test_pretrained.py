"""The weights shipped in the package: manifest, integrity, loading, and that they beat `copy`."""

import json
import shutil

import pytest
import torch

from ropedyn import pretrained
from ropedyn.cli import main


def test_manifest_matches_the_files() -> None:
    from ropedyn.config import RunConfig
    from ropedyn.sim.collect import SIM_DATA_VERSION

    assert set(pretrained.names()) >= {"default", "global", "centreline"}
    for name in pretrained.names():
        e = pretrained.entry(name)
        file = pretrained.path(name)  # checks size and sha256
        assert file.stat().st_size == e["bytes"] and pretrained.sha256(file) == e["sha256"]
        config = RunConfig.from_dict(e["config"])
        assert config.model == e["model"] and e["made_by"] and e["data"]["sha256"]
        assert e["data"]["sim_data_version"] == SIM_DATA_VERSION
        assert e["code_version"]["ropedyn"]
    assert pretrained.entry("default")["model"] == "lld"
    with pytest.raises(ValueError, match="no pretrained weights named 'nope'"):
        pretrained.entry("nope")


def test_load_gives_a_finite_model_in_eval_mode() -> None:
    model, config = pretrained.load("default")
    assert config.preset == "default" and not model.training
    assert all(torch.isfinite(p).all() for p in model.parameters())
    again, _ = pretrained.load("pretrained:default")  # the run spec works too
    for a, b in zip(model.parameters(), again.parameters(), strict=True):
        assert torch.equal(a, b)


def test_a_changed_file_is_refused(tmp_path, monkeypatch) -> None:
    folder = tmp_path / "pretrained"
    shutil.copytree(pretrained._folder(), folder)
    data = bytearray((folder / "default.safetensors").read_bytes())
    data[-1] ^= 0xFF
    (folder / "default.safetensors").write_bytes(bytes(data))
    monkeypatch.setattr(pretrained, "_folder", lambda: folder)
    with pytest.raises(ValueError, match="does not match its manifest entry"):
        pretrained.load("default")


def test_shipped_weights_carry_their_mask_threshold(tmp_path, monkeypatch) -> None:
    from ropedyn.evaluation.calibration import CalibrationError, read_threshold

    chosen = pretrained.entry("default")["calibration"]
    assert chosen["split"] == "val" and chosen["iou_step1"] > chosen["iou_step1_at_0.5"]
    assert read_threshold("pretrained:default") == (
        chosen["threshold"],
        "pretrained:default (manifest)",
    )
    folder = tmp_path / "pretrained"
    shutil.copytree(pretrained._folder(), folder)
    monkeypatch.setattr(pretrained, "_folder", lambda: folder)
    manifest = json.loads((folder / pretrained.MANIFEST).read_text())
    del manifest["weights"]["default"]["calibration"]  # exported from a run without one
    manifest["weights"]["global"]["calibration"]["threshold"] = 1.5
    (folder / pretrained.MANIFEST).write_text(json.dumps(manifest))
    assert read_threshold("pretrained:default") == (0.5, "default")
    with pytest.raises(CalibrationError, match=r"pretrained:global \(manifest\).*\(0, 1\)"):
        read_threshold("pretrained:global")


@pytest.fixture(scope="module")
def held_out(held_out_ropes):
    """A small simulated file of a seed no shipped run was trained on (tests/fixtures/)."""
    return held_out_ropes


@pytest.mark.slow
def test_shipped_default_beats_copy_on_fresh_held_out_data(held_out, tmp_path) -> None:
    """Step 1 and step 3: Chamfer distance and centreline error below `copy`'s (README)."""
    argv = ["evaluate", "--runs", "pretrained:default", "--data", str(held_out), "--split"]
    argv += ["all", "--steps", "3", "--out", str(tmp_path / "e")]
    assert main(argv) == 0
    metrics = json.loads((tmp_path / "e" / "metrics.json").read_text())
    ours, copy = metrics["runs"]["pretrained:default"], metrics["baselines"]["copy"]
    assert metrics["data"]["n_windows"] >= 40
    threshold = pretrained.entry("default")["calibration"]["threshold"]
    assert ours["threshold"] == {"value": threshold, "source": "pretrained:default (manifest)"}
    for step in (0, 2):
        assert ours["chamfer_px"]["mean"][step] < copy["chamfer_px"]["mean"][step]
        assert ours["centreline_m_all"]["mean"][step] < copy["centreline_m_all"]["mean"][step]


def test_unknown_pretrained_names_are_one_line_errors(held_out, tmp_path, capsys) -> None:
    argv = ["evaluate", "--runs", "pretrained:nope", "--data", str(held_out), "--out"]
    assert main(argv + [str(tmp_path / "e")]) == 2
    assert "no pretrained weights named 'nope'; shipped: pretrained:default" in (
        capsys.readouterr().err
    )


def test_shipped_centreline_model_reads_draws_and_predicts_a_simulated_rope() -> None:
    """pretrained:centreline: its perception reads a drawn rope back, and a drag of its
    middle moves the predicted rope the way it was dragged."""
    import math

    from ropedyn.models.centreline import CentrelineModel
    from ropedyn.models.centreline.geometry import vertex_distances

    model, config = pretrained.load("centreline")
    assert isinstance(model, CentrelineModel) and config.model == "centreline"
    s = torch.linspace(-0.3, 0.3, 21)
    rope = torch.stack([s, 0.05 * torch.sin(4 * s)], dim=-1)[None]  # a gentle S on the table
    mask = model.draw(rope)
    with torch.no_grad():
        seen = model.perceive(mask)
        assert 1000 * vertex_distances(seen, rope).item() < 15
        grasp = model.plane.to_image(rope[:, 10])  # the middle vertex, in pixels
        u = torch.cat([grasp, torch.tensor([[0.1, math.pi / 2]])], dim=1)  # 10 cm towards +y
        moved = model.predict_lines(seen, u)
    middle = moved[0, 8:13].mean(0) - seen[0, 8:13].mean(0)
    assert 0.05 < middle[1].item() < 0.15 and abs(middle[0].item()) < 0.03
    ends = (moved[0, [0, -1]] - seen[0, [0, -1]]).norm(dim=-1)
    assert (ends < middle.norm()).all()  # the ends follow less than the grasped middle
