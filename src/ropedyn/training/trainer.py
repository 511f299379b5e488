"""The training loop: stages, per-epoch validation, early stopping, checkpoints, resume.

Two-stage training (SPEC 1, the paper's order) runs the "autoencoder" stage (state and action
losses), keeps its best validation weights, freezes them and runs the "dynamics" stage
(dynamics and prediction losses). Joint training runs one "joint" stage with all four losses.
A stage ends after its maximum epochs or `patience` epochs without validation improvement, where
an epoch improves when any of the stage's loss terms improves on its best validation value by
the relative `min_delta`; the weights of the last such epoch go forward. (Watching the weighted
total alone let the action term, weighted 450 and noisy around its plateau, end the autoencoder
stage while the state loss was still falling.)

All randomness of a run after initialisation (shuffling, augmentation) comes from one
np.random.Generator whose state is checkpointed every epoch, so an interrupted run continues
exactly as if it had not stopped.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from ropedyn.config import RunConfig, TrainConfig
from ropedyn.models import LatentDynamicsModel
from ropedyn.training.checkpoint import save_checkpoint
from ropedyn.training.metrics import MetricsLog


class TrainingError(RuntimeError):
    """Training cannot go on (a loss became NaN or infinite)."""


def stage_plan(train: TrainConfig) -> list[tuple[str, int]]:
    """(stage, maximum epochs) in order."""
    if train.order == "joint":
        return [("joint", train.epochs_joint)]
    if train.init_autoencoder:  # the autoencoders come trained from another run
        return [("dynamics", train.epochs_dynamics)]
    return [("autoencoder", train.epochs_autoencoder), ("dynamics", train.epochs_dynamics)]


class Trainer:
    """Runs the stages of `config.train` on `model`, validating after every epoch.

    train_set, val_set: RopeWindows (anything with __len__, set_epoch and
    batch(indices, rng) -> (masks B x (k+1) x 1 x 50 x 50, actions B x k x 4)).
    With run_dir, writes checkpoints/last.pt every epoch, checkpoints/best.pt on improvement,
    metrics.csv and tb/."""

    def __init__(
        self,
        model: LatentDynamicsModel,
        config: RunConfig,
        train_set: Any,
        val_set: Any,
        device: torch.device | str = "cpu",
        run_dir: str | Path | None = None,
    ) -> None:
        self.model, self.config, self.cfg = model, config, config.train
        self.train_set, self.val_set = train_set, val_set
        self.device = torch.device(device)
        self.run_dir = None if run_dir is None else Path(run_dir)
        self.stages = stage_plan(self.cfg)
        self.rng = np.random.default_rng([self.cfg.seed, 1])  # [seed, 0] is left for data
        self.stage_index, self.epoch, self.bad_epochs, self.best_epoch = 0, 0, 0, 0
        self.best_val, self.best_state, self.stopped_early = float("inf"), None, False
        self.best_terms: dict[str, float] = {}  # best validation value of each loss term
        self.optimizer: torch.optim.Optimizer | None = None
        self.history: list[dict[str, Any]] = []
        self.log = None if self.run_dir is None else MetricsLog(self.run_dir, self.cfg.tensorboard)

    @property
    def completed(self) -> bool:
        return self.stage_index >= len(self.stages)

    def _best_is_current(self) -> bool:
        return self.best_epoch > 0 and self.best_epoch == self.epoch

    # -- state ----------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue: tensors, containers and primitives only."""
        rng = {"numpy": self.rng.bit_generator.state, "torch": torch.get_rng_state()}
        if torch.cuda.is_available():
            rng["cuda"] = torch.cuda.get_rng_state_all()
        return {
            "config": self.config.to_dict(),
            "model": self.model.state_dict(),
            "optimizer": None if self.optimizer is None else self.optimizer.state_dict(),
            "stage_index": self.stage_index,
            "stage": self.stages[self.stage_index][0] if not self.completed else "done",
            "epoch": self.epoch,
            "best_val": self.best_val,
            "best_terms": dict(self.best_terms),
            "best_epoch": self.best_epoch,
            # the best weights only when they are not the current ones (the paper's are 460 MB)
            "best_model": None if self._best_is_current() else self.best_state,
            "bad_epochs": self.bad_epochs,
            "stopped_early": self.stopped_early,
            "rng": rng,
            "history": self.history,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.stage_index, self.epoch = state["stage_index"], state["epoch"]
        self.best_val, self.bad_epochs = state["best_val"], state["bad_epochs"]
        self.best_terms = dict(state.get("best_terms", {}))
        self.best_epoch, self.stopped_early = state["best_epoch"], state["stopped_early"]
        self.best_state = state["best_model"]
        if self._best_is_current():
            self.best_state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        self.history = list(state["history"])
        self.rng.bit_generator.state = state["rng"]["numpy"]
        torch.set_rng_state(state["rng"]["torch"])
        if "cuda" in state["rng"] and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["rng"]["cuda"])
        self.optimizer = None
        if state["optimizer"] is not None:
            self._start_stage()
            self.optimizer.load_state_dict(state["optimizer"])

    # -- loop -----------------------------------------------------------------------------
    def fit(self, max_epochs_this_call: int | None = None) -> list[dict[str, Any]]:
        """Train until every stage is done (or `max_epochs_this_call` epochs, for chunked
        runs and tests); returns the history, one dict per epoch (metrics.COLUMNS)."""
        if self.log is not None:
            self.log.reset(self.history)
        epochs_run = 0
        try:
            while not self.completed:
                _, max_epochs = self.stages[self.stage_index]
                if self.epoch >= max_epochs or self.stopped_early:
                    self._finish_stage()
                    continue
                if max_epochs_this_call is not None and epochs_run >= max_epochs_this_call:
                    break
                if self.optimizer is None:
                    self._start_stage()
                self._epoch()
                epochs_run += 1
        finally:
            if self.log is not None:
                self.log.close()
        return self.history

    def _start_stage(self) -> None:
        stage = self.stages[self.stage_index][0]
        params = self.model.trainable_parameters(stage)
        trainable = {id(p) for p in params}
        for p in self.model.parameters():  # frozen parts get no weight gradients at all
            p.requires_grad_(id(p) in trainable)
        self.optimizer = torch.optim.Adam(params, lr=self.stage_lr(stage))

    def stage_lr(self, stage: str) -> float:
        """The learning rate of a stage: `lr_dynamics` for the dynamics stage when set."""
        if stage == "dynamics" and self.cfg.lr_dynamics > 0:
            return self.cfg.lr_dynamics
        return self.cfg.lr

    def _finish_stage(self) -> None:
        if self.best_state is not None:  # the stage's best validation weights go forward
            self.model.load_state_dict(self.best_state)
        self.stage_index += 1
        self.epoch, self.bad_epochs, self.best_epoch, self.stopped_early = 0, 0, 0, False
        self.best_val, self.best_state, self.optimizer = float("inf"), None, None
        self.best_terms = {}
        self._save("last.pt", self.state_dict())

    def _epoch(self) -> None:
        stage, max_epochs = self.stages[self.stage_index]
        start = time.perf_counter()
        self.train_set.set_epoch(len(self.history))
        train = self._pass(
            self.train_set, stage, train=True, desc=f"{stage} {self.epoch + 1}/{max_epochs}"
        )
        val = self._pass(self.val_set, stage, train=False)
        seconds = time.perf_counter() - start
        if not np.isfinite(train["total"]):
            raise TrainingError(
                f"{stage} epoch {self.epoch + 1}: training loss is {train['total']}"
            )
        improved = self._improved(val)
        self.epoch += 1
        if improved:
            self.best_val, self.bad_epochs, self.best_epoch = val["total"], 0, self.epoch
            self.best_state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        else:
            self.bad_epochs += 1
            self.stopped_early = 0 < self.cfg.patience <= self.bad_epochs
        row = {
            "global_epoch": len(self.history) + 1,
            "stage": stage,
            "epoch": self.epoch,
            **{f"train_{k}": v for k, v in train.items()},
            **{f"val_{k}": v for k, v in val.items()},
            "best": int(improved),
            "lr": self.stage_lr(stage),
            "seconds": round(seconds, 3),
            "samples_per_s": round(len(self.train_set) / seconds, 1),
        }
        self.history.append(row)
        if improved:
            extra = {"stage": stage, "epoch": self.epoch, "val": val}
            self._save(
                "best.pt", {"config": self.config.to_dict(), "model": self.best_state, **extra}
            )
        self._save("last.pt", self.state_dict())
        if self.log is not None:
            self.log.append(row)

    def _improved(self, val: dict[str, float]) -> bool:
        """Whether any loss term beat its best validation value by the relative min_delta.

        Updates the per-term bests; the first epoch of a stage always improves."""
        improved = False
        for name, value in val.items():
            best = self.best_terms.get(name)
            if best is None or value < best - abs(best) * self.cfg.min_delta:
                self.best_terms[name] = value
                improved = True
        return improved

    def _pass(self, dataset: Any, stage: str, train: bool, desc: str = "") -> dict[str, float]:
        """One pass over dataset; returns each loss term per window (batch sums / N)."""
        self.model.train(train)
        n, bs = len(dataset), self.cfg.batch_size
        order = self.rng.permutation(n) if train else np.arange(n)
        sums: dict[str, torch.Tensor] = {}
        show = self.cfg.progress and train and sys.stderr.isatty()
        bar = tqdm(total=n, desc=desc, unit="win", leave=False, disable=not show)
        with torch.set_grad_enabled(train):
            for i in range(0, n, bs):
                masks, actions = dataset.batch(order[i : i + bs], self.rng if train else None)
                terms = self.model.loss(masks.to(self.device), actions.to(self.device), stage)
                if train:
                    self.optimizer.zero_grad(set_to_none=True)
                    terms["total"].backward()
                    self.optimizer.step()
                for k, v in terms.items():  # summed as tensors: no device sync per batch
                    sums[k] = sums.get(k, 0.0) + v.detach()
                bar.update(len(masks))
                if show and (i // bs) % 20 == 0:
                    bar.set_postfix(loss=f"{terms['total'].item() / len(masks):.4g}")
        bar.close()
        return {k: float(v) / n for k, v in sums.items()}

    def _save(self, name: str, payload: dict[str, Any]) -> None:
        if self.run_dir is not None:
            save_checkpoint(self.run_dir / "checkpoints" / name, payload)
