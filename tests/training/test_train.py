"""End-to-end tiny training runs: run folder layout, resume, errors, the CLI."""

from __future__ import annotations

import csv
import json

import pytest
import torch

from ropedyn.cli import main
from ropedyn.config import RunConfig, TrainConfig, get_preset
from ropedyn.models import build_model
from ropedyn.training import CheckpointError, load_run, read_run_config, train
from ropedyn.training.run import init_autoencoder


def weights(run_dir, which="last"):
    return load_run(run_dir, which)[0].state_dict()


def test_run_folder_layout_and_history(tmp_path, rope_file, tiny_config) -> None:
    config = tiny_config.with_overrides({"train.tensorboard": True})
    history = train(config, rope_file, tmp_path / "run")
    run = tmp_path / "run"
    assert [(r["stage"], r["epoch"]) for r in history] == [
        ("autoencoder", 1), ("autoencoder", 2), ("dynamics", 1), ("dynamics", 2)
    ]  # fmt: skip
    assert read_run_config(run) == config
    assert json.loads((run / "config.json").read_text())["data"] == str(rope_file)
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert len(rows) == 4 and rows[0]["val_state"] and not rows[0]["val_pred"]
    assert any((run / "tb").iterdir())
    model, cfg = load_run(run, "best")
    assert cfg == config and not model.training
    assert {"train_total", "val_total", "samples_per_s"} <= set(history[-1])


def test_resumed_run_is_bit_identical(tmp_path, rope_file, tiny_config) -> None:
    train(tiny_config, rope_file, tmp_path / "full")
    for stop_after in (1, 3):  # inside the autoencoder stage, inside the dynamics stage
        run = tmp_path / f"cut{stop_after}"
        history = train(tiny_config, rope_file, run, max_epochs_this_call=stop_after)
        assert len(history) == stop_after
        history = train(tiny_config, rope_file, run)  # the same call again resumes
        assert len(history) == 4
        for which in ("last", "best"):
            full, resumed = weights(tmp_path / "full", which), weights(run, which)
            assert all(torch.equal(full[k], resumed[k]) for k in full), (stop_after, which)
        assert len(list(csv.DictReader(open(run / "metrics.csv")))) == 4


def test_a_run_cut_inside_an_epoch_resumes_at_its_batch(
    tmp_path, rope_file, tiny_config, monkeypatch
) -> None:
    """With `checkpoint_minutes` near 0, last.pt is written after every batch but an epoch's
    last; a run stopped right after such a write (as a kill would stop it) resumes at that
    batch and ends as an unbroken run: the same weights, bit for bit, and the same losses."""
    from ropedyn.training.checkpoint import load_checkpoint
    from ropedyn.training.trainer import Trainer

    def losses(run):
        rows = list(csv.DictReader(open(run / "metrics.csv")))
        return [{k: v for k, v in r.items() if k not in ("seconds", "samples_per_s")} for r in rows]

    train(tiny_config, rope_file, tmp_path / "full")
    config = tiny_config.with_overrides({"train.checkpoint_minutes": 1e-9})
    original = Trainer._save_in_epoch
    cuts = {  # the first in-epoch write; one inside the second dynamics epoch (its latent
        # cache, and a best epoch before it whose weights must go forward, not the current)
        "autoencoder": lambda trainer, stage: True,
        "dynamics": lambda trainer, stage: stage == "dynamics" and trainer.epoch == 1,
    }
    for name, cut in cuts.items():
        run, saves = tmp_path / name, []

        def stop(self, progress, seconds, saves=saves, cut=cut):
            original(self, progress, seconds)
            saves.append((self.stages[self.stage_index][0], progress["next"]))
            if cut(self, saves[-1][0]):
                raise KeyboardInterrupt

        monkeypatch.setattr(Trainer, "_save_in_epoch", stop)
        with pytest.raises(KeyboardInterrupt):
            train(config, rope_file, run)
        state = load_checkpoint(run / "checkpoints" / "last.pt")
        assert (state["stage"], state["in_epoch"]["next"]) == saves[-1]
        assert state["in_epoch"]["next"] > 0 and state["in_epoch"]["seconds"] > 0
        if name == "dynamics":  # the best epoch's weights, not the ones moved on since
            assert state["best_epoch"] == 1
            best = load_checkpoint(run / "checkpoints" / "best.pt")["model"]
            assert all(torch.equal(best[k], state["best_model"][k]) for k in best)
            assert not all(torch.equal(best[k], state["model"][k]) for k in best)
        monkeypatch.setattr(Trainer, "_save_in_epoch", original)
        history = train(config, rope_file, run)  # the same call again resumes mid-epoch
        assert len(history) == 4
        for which in ("last", "best"):
            full, resumed = weights(tmp_path / "full", which), weights(run, which)
            assert all(torch.equal(full[k], resumed[k]) for k in full), (name, which)
        assert losses(run) == losses(tmp_path / "full")
        assert load_checkpoint(run / "checkpoints" / "last.pt")["in_epoch"] is None
        assert saves[-1][0] == name


def test_resume_refuses_another_config(tmp_path, rope_file, tiny_config) -> None:
    run = tmp_path / "run"
    train(tiny_config, rope_file, run, max_epochs_this_call=1)
    other = tiny_config.with_overrides({"train.lr": 0.01})
    with pytest.raises(CheckpointError, match=r"train.lr: 0.001 != 0.01.*force_new=True"):
        train(other, rope_file, run)
    # runtime fields may change between calls
    train(tiny_config.with_overrides({"train.progress": True}), rope_file, run)
    history = train(other, rope_file, run, force_new=True)
    assert len(history) == 4 and read_run_config(run) == other


def test_joint_order_and_early_stopping(tmp_path, rope_file, tiny_config) -> None:
    config = tiny_config.with_overrides({"train.order": "joint", "model": "global"})
    history = train(config, rope_file, tmp_path / "joint")
    assert [r["stage"] for r in history] == ["joint", "joint"]
    assert all(
        r[f"val_{t}"] is not None for r in history for t in ("state", "action", "dyn", "pred")
    )
    # improving means by half each epoch: the autoencoder stage must stop early
    patient = tiny_config.with_overrides(
        {"train.patience": 1, "train.min_delta": 0.5, "train.epochs_autoencoder": 50}
    )
    history = train(patient, rope_file, tmp_path / "patient")
    ae = [r for r in history if r["stage"] == "autoencoder"]
    assert len(ae) < 50
    lowest = float("inf")  # "best" marks each new lowest validation total: its weights are kept
    for r in ae:
        assert r["best"] == int(r["val_total"] < lowest)
        lowest = min(lowest, r["val_total"])
    assert [r["stage"] for r in history[len(ae) :]] == ["dynamics", "dynamics"]


def test_cli_train_and_errors(tmp_path, rope_file, capsys) -> None:
    out = tmp_path / "cli"
    args = ["train", "--data", str(rope_file), "--out", str(out), "--preset", "tiny"]
    args += ["--model", "lld-noact", "--epochs", "1", "--threads", "1", "--image-loss", "mse"]
    assert main(args) == 0
    assert "dynamics: 1 epochs" in capsys.readouterr().out
    cfg = read_run_config(out)
    assert cfg.model == "lld-noact" and cfg.model_config.image_loss == "mse"
    assert main(args + ["--lr", "0.5"]) == 2
    assert "another config" in capsys.readouterr().err
    missing = ["train", "--data", str(tmp_path / "none.h5"), "--out", str(out)]
    assert main(missing) == 2
    assert "data file not found" in capsys.readouterr().err
    (out / "checkpoints" / "last.pt").write_bytes(b"garbage")
    assert main(args) == 2
    assert "not a readable checkpoint" in capsys.readouterr().err


def test_stage_goes_on_while_any_term_improves(rope_file, tiny_config) -> None:
    """A noisy, heavily weighted term must not stop a stage whose other term still falls."""
    from ropedyn.data import RopeWindows, load_dataset
    from ropedyn.models import build_model
    from ropedyn.training.trainer import Trainer

    data = load_dataset(rope_file)
    windows = RopeWindows(data, k=1, split="train")
    model = build_model(tiny_config.model, tiny_config.model_config)
    trainer = Trainer(model, tiny_config, windows, windows)
    # the total gets worse (the action term jumps) while the state term still improves
    assert trainer._improved({"total": 10.0, "state": 5.0, "action": 0.010})
    assert trainer._improved({"total": 12.0, "state": 4.0, "action": 0.018})
    assert not trainer._improved({"total": 11.0, "state": 4.0, "action": 0.015})
    assert trainer.best_terms == {"total": 10.0, "state": 4.0, "action": 0.010}


def test_weights_of_the_lowest_validation_total_go_forward(
    rope_file, tiny_config, monkeypatch
) -> None:
    """An epoch that betters only a minor term keeps the stage going, but does not replace
    the weights of the epoch with the lowest validation total."""
    from ropedyn.data import RopeWindows, load_dataset
    from ropedyn.models import build_model
    from ropedyn.training.trainer import Trainer

    config = tiny_config.with_overrides({"train.epochs_autoencoder": 3, "train.patience": 1})
    windows = RopeWindows(load_dataset(rope_file), k=1, split="train")
    torch.manual_seed(0)
    trainer = Trainer(build_model("lld", config.model_config), config, windows, windows)
    scripted = iter(
        [
            {"total": 10.0, "state": 9.0, "action": 0.010},
            {"total": 8.0, "state": 7.0, "action": 0.010},
            {"total": 12.0, "state": 11.0, "action": 0.001},  # better action, worse state
        ]
    )
    real_pass, encoders = trainer._pass, []

    def scripted_pass(dataset, stage, train, desc=""):
        if train or stage != "autoencoder":
            return real_pass(dataset, stage, train, desc)
        encoders.append({k: v.clone() for k, v in trainer.model.state_encoder.state_dict().items()})
        return next(scripted)

    monkeypatch.setattr(trainer, "_pass", scripted_pass)
    trainer.fit()
    ae = [r for r in trainer.history if r["stage"] == "autoencoder"]
    assert [r["best"] for r in ae] == [1, 1, 0] and len(ae) == 3  # epoch 3 kept it going
    kept = trainer.model.state_encoder.state_dict()
    assert all(torch.equal(kept[k], encoders[1][k]) for k in kept)  # epoch 2's weights
    assert not all(torch.equal(kept[k], encoders[2][k]) for k in kept)


def test_init_autoencoder_shares_one_trained_autoencoder(tmp_path, rope_file, tiny_config) -> None:
    train(tiny_config, rope_file, tmp_path / "ae")
    donor = weights(tmp_path / "ae", "best")
    for model in ("lld-skip", "global", "lld-warp"):
        config = tiny_config.with_overrides(
            {"model": model, "train.init_autoencoder": str(tmp_path / "ae")}
        )
        history = train(config, rope_file, tmp_path / model)
        assert [r["stage"] for r in history] == ["dynamics", "dynamics"]  # no autoencoder stage
        mine = weights(tmp_path / model, "best")
        parts = ("state_encoder.", "state_decoder.", "action_encoder.", "action_decoder.")
        shared = [k for k in donor if k.startswith(parts)]
        assert shared and all(torch.equal(mine[k], donor[k]) for k in shared)
        # the dynamics did train: they left their "nothing moves" start (L0 = 0)
        dyn = [k for k in mine if k.startswith("dynamics.")]
        assert any(mine[k].abs().sum() > 0 for k in dyn if k.endswith(("l0", "l")))
        if model == "lld-warp":  # its field left its zero start: it no longer only copies
            assert any(mine[k].abs().sum() > 0 for k in mine if k.startswith("warp.field.3"))


def test_init_autoencoder_from_the_shipped_weights(tmp_path, rope_file) -> None:
    from ropedyn import pretrained

    config = get_preset("default").with_overrides(
        {
            "model": "lld-warp",
            "train.init_autoencoder": "pretrained:default",
            "train.device": "cpu",
            "train.num_threads": 1,
        }
    )
    model = build_model(config.model, config.model_config)
    init_autoencoder(model, config, "pretrained:default")
    shipped = pretrained.load("default")[0].state_dict()
    mine = model.state_dict()
    shared = [k for k in shipped if k.startswith(("state_encoder.", "state_decoder."))]
    assert shared and all(torch.equal(mine[k], shipped[k]) for k in shared)
    tiny = get_preset("tiny").with_overrides({"train.init_autoencoder": "pretrained:default"})
    with pytest.raises(ValueError, match="other autoencoders"):
        train(tiny, rope_file, tmp_path / "tiny")
    with pytest.raises(ValueError, match="no pretrained weights named 'nope'"):
        init_autoencoder(model, config, "pretrained:nope")


def test_warp_learns_its_field_from_the_simulated_motion(
    tmp_path, rope_file, tiny_config, short_ropes
):
    sim = short_ropes
    config = tiny_config.with_overrides(
        {"model": "lld-warp", "model_config.lld_warp.flow_weight": 1.0}
    )
    history = train(config, sim, tmp_path / "warp")
    dyn = [r for r in history if r["stage"] == "dynamics"]
    assert all(r["train_pred_motion"] > 0 and r["val_pred_motion"] > 0 for r in dyn)
    assert dyn[-1]["train_pred_motion"] < dyn[0]["train_pred_motion"]
    rows = list(csv.DictReader(open(tmp_path / "warp" / "metrics.csv")))
    assert rows[-1]["val_pred_motion"] and not rows[0]["val_pred_motion"]  # dynamics only
    # a file without centrelines cannot teach the field its motion: refused, named, before
    # the autoencoder stage spends its time
    with pytest.raises(ValueError, match="flow_weight > 0 .* simulated file"):
        train(config, rope_file, tmp_path / "synthetic")
    assert not (tmp_path / "synthetic" / "metrics.csv").exists()


def test_init_autoencoder_refuses_other_networks(tmp_path, rope_file, tiny_config) -> None:
    train(tiny_config, rope_file, tmp_path / "ae", max_epochs_this_call=1)
    wider = tiny_config.with_overrides(
        {"model_config.latent_state": 24, "train.init_autoencoder": str(tmp_path / "ae")}
    )
    with pytest.raises(ValueError, match=r"latent_state: 16 there, 24 here"):
        train(wider, rope_file, tmp_path / "wider")
    finer = tiny_config.with_overrides(
        {"model_config.decoder_start": 9, "train.init_autoencoder": str(tmp_path / "ae")}
    )
    with pytest.raises(ValueError, match=r"decoder_start: 3 there, 9 here"):
        train(finer, rope_file, tmp_path / "finer")
    missing = tiny_config.with_overrides({"train.init_autoencoder": str(tmp_path / "nothing")})
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(missing, rope_file, tmp_path / "missing")
    e2c = tiny_config.with_overrides(
        {"model": "e2c", "train.init_autoencoder": str(tmp_path / "ae")}
    )
    with pytest.raises(ValueError, match="state_encoder does not fit"):
        train(e2c, rope_file, tmp_path / "e2c")


def test_e2c_starts_from_another_models_linear_autoencoder(
    tmp_path, rope_file, tiny_config
) -> None:
    linear = tiny_config.with_overrides({"model_config.latent_activation": "none"})
    train(linear, rope_file, tmp_path / "ae")
    donor = load_run(tmp_path / "ae", "best")[0]
    config = linear.with_overrides(
        {"model": "e2c", "train.order": "joint", "train.init_autoencoder": str(tmp_path / "ae")}
    )
    e2c = build_model("e2c", config.model_config)
    init_autoencoder(e2c, config, tmp_path / "ae")
    x = (torch.rand(5, 1, 50, 50) > 0.9).float()
    mean, logvar = e2c.posterior(x)
    torch.testing.assert_close(mean, donor.encode(x))  # its mean is the donor's latent
    assert torch.equal(logvar, torch.zeros_like(logvar))  # unit variance on every frame
    torch.testing.assert_close(e2c.decode(mean), donor.decode(mean))
    history = train(config, rope_file, tmp_path / "e2c")  # and E2C's own training goes on
    assert [r["stage"] for r in history] == ["joint"] * 2


def test_dynamics_stage_has_its_own_learning_rate(tmp_path, rope_file, tiny_config) -> None:
    config = tiny_config.with_overrides({"train.lr_dynamics": 1e-4})
    history = train(config, rope_file, tmp_path / "run")
    assert [r["lr"] for r in history] == [1e-3, 1e-3, 1e-4, 1e-4]


def test_cosine_schedule_sets_each_epochs_rate_and_resumes(
    tmp_path, rope_file, tiny_config
) -> None:
    config = tiny_config.with_overrides(
        {
            "train.epochs_autoencoder": 3,
            "train.lr_dynamics": 1e-4,
            "train.lr_schedule": "cosine",
            "train.lr_final": 0.1,
        }
    )
    history = train(config, rope_file, tmp_path / "full")
    lrs = [r["lr"] for r in history]
    # 3 autoencoder epochs: 1, the middle of the half cosine (0.55), the floor; 2 dynamics
    assert lrs == pytest.approx([1e-3, 5.5e-4, 1e-4, 1e-4, 1e-5])
    cut = tmp_path / "cut"
    train(config, rope_file, cut, max_epochs_this_call=2)
    assert [r["lr"] for r in train(config, rope_file, cut)] == lrs  # the rates do not restart
    full, resumed = weights(tmp_path / "full"), weights(cut)
    assert all(torch.equal(full[k], resumed[k]) for k in full)
    own = config.with_overrides({"train.lr_schedule_dynamics": "constant"})
    lrs = [r["lr"] for r in train(own, rope_file, tmp_path / "own")]
    assert lrs == pytest.approx([1e-3, 5.5e-4, 1e-4, 1e-4, 1e-4])  # the dynamics stage's own
    with pytest.raises(ValueError, match="lr_schedule"):
        TrainConfig(lr_schedule="step")
    with pytest.raises(ValueError, match="lr_schedule_dynamics"):
        TrainConfig(lr_schedule_dynamics="cos")
    with pytest.raises(ValueError, match="lr_final"):
        TrainConfig(lr_final=0.0)
    saved = config.to_dict()
    for key in ("lr_schedule", "lr_final", "lr_schedule_dynamics"):
        del saved["train"][key]  # as a run from before them wrote its config
    assert RunConfig.from_dict(saved).train.lr_schedule == "constant"  # what it trained with


def test_train_threads_default_to_the_free_cores_and_the_run_records_them(
    tmp_path, rope_file, monkeypatch, capsys
) -> None:
    from ropedyn import threads

    assert TrainConfig().num_threads == "auto"
    assert {get_preset(name).train.num_threads for name in ("paper", "default")} == {"auto"}
    monkeypatch.setattr(threads, "available_cores", lambda: 2)
    monkeypatch.setattr(threads, "machine_load", lambda: 1.3)  # another process holds a core
    torch.set_num_threads(2)  # torch's default on a 2-core machine: the cliff beside a busy one
    argv = ["train", "--data", str(rope_file), "--out", str(tmp_path / "run"), "--preset", "tiny"]
    assert main([*argv, "--epochs", "1", "--device", "cpu", "--threads", "auto"]) == 0
    assert torch.get_num_threads() == 1
    assert read_run_config(tmp_path / "run").train.num_threads == 1  # the count it ran with
    assert "threads: 1 (auto: 2 cores, one-minute load 1.30)" in capsys.readouterr().err


@pytest.mark.slow
def test_finetune_stage_trains_every_part_from_the_two_stages(
    tmp_path, rope_file, tiny_config
) -> None:
    two = tiny_config.with_overrides({"train.lr_dynamics": 1e-4})
    two_history = train(two, rope_file, tmp_path / "two")
    config = two.with_overrides({"train.epochs_finetune": 2, "train.lr_finetune": 5e-5})
    history = train(config, rope_file, tmp_path / "ft")
    assert [r["stage"] for r in history] == ["autoencoder"] * 2 + ["dynamics"] * 2 + ["joint"] * 2
    assert [r["lr"] for r in history] == [1e-3, 1e-3, 1e-4, 1e-4, 5e-5, 5e-5]
    joint = history[-1]
    assert all(joint[f"val_{t}"] is not None for t in ("state", "action", "dyn", "pred"))
    # the first two stages are the two-stage run's; the third moves the encoder and decoder too
    assert [r["val_total"] for r in history[:4]] == [r["val_total"] for r in two_history]
    before, after = weights(tmp_path / "two", "best"), weights(tmp_path / "ft", "best")
    for part in ("state_encoder.", "state_decoder.", "dynamics."):
        assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith(part))
    # resumed inside the fine-tuning stage: the same weights as the unbroken run
    cut = tmp_path / "cut"
    train(config, rope_file, cut, max_epochs_this_call=5)
    assert len(train(config, rope_file, cut)) == 6
    unbroken, resumed = weights(tmp_path / "ft"), weights(cut)
    assert all(torch.equal(unbroken[k], resumed[k]) for k in unbroken)
    # without lr_finetune the stage takes the dynamics stage's rate; `joint` order ignores it
    plain = two.with_overrides({"train.epochs_finetune": 1})
    assert train(plain, rope_file, tmp_path / "plain")[-1]["lr"] == 1e-4
    joint_order = tiny_config.with_overrides(
        {"train.order": "joint", "train.epochs_finetune": 3, "model": "global"}
    )
    assert [r["stage"] for r in train(joint_order, rope_file, tmp_path / "j")] == ["joint"] * 2
    with pytest.raises(ValueError, match="epochs_finetune"):
        TrainConfig(epochs_finetune=-1)
    with pytest.raises(ValueError, match="lr_finetune"):
        TrainConfig(lr_finetune=-1e-3)
    saved = config.to_dict()
    for key in ("epochs_finetune", "lr_finetune"):
        del saved["train"][key]  # as a run from before them wrote its config
    assert RunConfig.from_dict(saved).train.epochs_finetune == 0
