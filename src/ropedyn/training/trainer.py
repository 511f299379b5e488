"""The training loop: stages, per-epoch validation, early stopping, checkpoints, resume.

Two-stage training (the paper's order; docs/design.md, The method) runs the "autoencoder"
stage (state and action losses), keeps its best validation weights, freezes them and runs the
"dynamics" stage (dynamics and prediction losses). Joint training runs one "joint" stage with
all four losses.
A stage ends after its maximum epochs or `patience` epochs without validation improvement, where
an epoch improves when any of the stage's loss terms improves on its best validation value by
the relative `min_delta`. (Watching the weighted total alone lets the action term, weighted
450 and noisy around its plateau, end the autoencoder stage while the state loss is still
falling.) The weights that go forward, and checkpoints/best.pt, are those of the epoch with the
lowest validation total of the stage, the loss it minimises: the last improving epoch may have
bettered only the action term while the state loss rose (docs/studies/training-speed.md).

All randomness of a run after initialisation (shuffling, augmentation) comes from one
np.random.Generator whose state is checkpointed every epoch, so an interrupted run continues
exactly as if it had not stopped.

Under torchrun (`ropedyn.distributed.torch_ddp`) every rank runs this same loop with the same
generator, so all ranks draw the same permutation and the same augmentation; each takes its
contiguous slice of every global batch of `batch_size` windows, and DistributedDataParallel
averages the gradients. The losses are sums over the batch, so a rank's loss is multiplied by
the world size before backward: the gradient is then the single-process gradient of the whole
global batch. The one term that is no sum, "dyn" (the L2 norm of the whole batch's latent
residual, `ropedyn.models.losses.dynamics_loss`), is put together from the ranks' squared norms
every step (`Trainer._global_dyn`). Epoch sums are summed over ranks, so metrics are those of
one process (up to the order of float additions).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from ropedyn.config import RunConfig, TrainConfig
from ropedyn.distributed import torch_ddp
from ropedyn.models import LatentDynamicsModel
from ropedyn.training.checkpoint import save_checkpoint
from ropedyn.training.latents import LatentCache
from ropedyn.training.metrics import MetricsLog


class TrainingError(RuntimeError):
    """Training cannot go on (a loss became NaN or infinite)."""


class LossForward(torch.nn.Module):
    """`model.loss` as forward(): DistributedDataParallel syncs gradients of what forward()
    computed, and the models train through loss(), not forward()."""

    def __init__(self, model: LatentDynamicsModel) -> None:
        super().__init__()
        self.model = model

    def forward(self, *args: Any) -> dict[str, torch.Tensor]:
        """`model_loss`'s arguments after the model: masks, actions, stage, latents, targets."""
        return model_loss(self.model, *args)


def model_loss(
    model: LatentDynamicsModel,
    masks: torch.Tensor,
    actions: torch.Tensor,
    stage: str,
    latents: torch.Tensor | None = None,
    targets: dict[str, torch.Tensor] | None = None,
) -> dict[str, torch.Tensor]:
    """`model.loss`, passing cached latents and extra targets only when given (models that
    take none keep their own signature)."""
    extra: dict[str, Any] = {}
    if latents is not None:
        extra["latents"] = latents
    if targets:
        extra["targets"] = targets
    return model.loss(masks, actions, stage, **extra)


def wanted_targets(model: LatentDynamicsModel, dataset: Any, stage: str) -> tuple[str, ...]:
    """The extra targets the model's loss uses in `stage` (`targets_for`) that the dataset
    can give (a model that cannot do without one refuses the file in `check_data`)."""
    has = getattr(dataset, "has_target", None)
    targets_for = getattr(model, "targets_for", None)
    names = targets_for(stage) if targets_for is not None else ()
    return tuple(name for name in names if has is not None and has(name))


def shard(n: int, rank: int, world: int) -> slice:
    """Rank `rank`'s contiguous part of n items split over `world` ranks (sizes differ by at
    most one; the parts cover the items once)."""
    return slice(n * rank // world, n * (rank + 1) // world)


def stage_plan(train: TrainConfig) -> list[tuple[str, int]]:
    """(stage, maximum epochs) in order."""
    if train.order == "joint":
        return [("joint", train.epochs_joint)]
    stages = [("dynamics", train.epochs_dynamics)]
    if not train.init_autoencoder:  # else the autoencoders come trained from another run
        stages.insert(0, ("autoencoder", train.epochs_autoencoder))
    if train.epochs_finetune:  # every part together, from the two stages' result
        stages.append(("joint", train.epochs_finetune))
    return stages


class Trainer:
    """Runs the stages of `config.train` on `model`, validating after every epoch.

    train_set, val_set: RopeWindows (anything with __len__, set_epoch and
    batch(indices, rng) -> (masks B x (k+1) x 1 x 50 x 50, actions B x k x 4)).
    With run_dir, writes checkpoints/last.pt every epoch, checkpoints/best.pt on improvement,
    metrics.csv and tb/. In a torchrun process group only rank 0 is given a run_dir."""

    def __init__(
        self,
        model: LatentDynamicsModel,
        config: RunConfig,
        train_set: Any,
        val_set: Any,
        device: torch.device | str = "cpu",
        run_dir: str | Path | None = None,
        cache_latents: bool = True,
    ) -> None:
        self.model, self.config, self.cfg = model, config, config.train
        # the dynamics stage keeps the frozen encoder's latents by frame (training.latents);
        # False encodes every batch again (the same run up to float rounding)
        self.cache_latents = cache_latents
        self.caches: dict[str, LatentCache] = {}
        self.train_set, self.val_set = train_set, val_set
        self.device = torch.device(device)
        self.run_dir = None if run_dir is None else Path(run_dir)
        # a stage that would train nothing (a model whose perception needs no training) is left
        # out rather than run with an empty optimiser
        self.stages = [s for s in stage_plan(self.cfg) if model.trainable_parameters(s[0])]
        self.rng = np.random.default_rng([self.cfg.seed, 1])  # [seed, 0] is left for data
        self.stage_index, self.epoch, self.bad_epochs, self.best_epoch = 0, 0, 0, 0
        self.best_val, self.best_state, self.stopped_early = float("inf"), None, False
        self.best_terms: dict[str, float] = {}  # best validation value of each loss term
        self.optimizer: torch.optim.Optimizer | None = None
        self.rank, self.world = torch_ddp.rank(), torch_ddp.world_size()
        self.ddp: torch.nn.Module | None = None  # the stage's DDP wrapper (world > 1)
        self.history: list[dict[str, Any]] = []
        self.log = None if self.run_dir is None else MetricsLog(self.run_dir, self.cfg.tensorboard)
        # a training pass cut short by an in-epoch checkpoint: its order, the next position,
        # the loss sums so far and its seconds (`_pass`); None at an epoch's boundary
        self.in_epoch: dict[str, Any] | None = None
        self._saved_at = time.monotonic()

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
            # the best weights only when they are not the current ones (the paper's are 460 MB);
            # inside an epoch the current ones have moved on from the best epoch's
            "best_model": (
                None if self._best_is_current() and self.in_epoch is None else self.best_state
            ),
            "bad_epochs": self.bad_epochs,
            "stopped_early": self.stopped_early,
            "rng": rng,
            "history": self.history,
            "in_epoch": self.in_epoch,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.stage_index, self.epoch = state["stage_index"], state["epoch"]
        self.best_val, self.bad_epochs = state["best_val"], state["bad_epochs"]
        self.best_terms = dict(state.get("best_terms", {}))
        self.best_epoch, self.stopped_early = state["best_epoch"], state["stopped_early"]
        self.best_state = state["best_model"]
        if self.best_state is None and self._best_is_current():
            self.best_state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        self.history = list(state["history"])
        self.in_epoch = state.get("in_epoch")  # None: saved at an epoch's end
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
        self.caches = {}  # a new stage may have changed the encoder
        if self.world > 1:
            # DDP registers the parameters that require grad when it is built: a new stage,
            # which changes them, needs a new wrapper. The old one goes first (its hooks too).
            from torch.nn.parallel import DistributedDataParallel

            self.ddp = None
            ids = [self.device.index] if self.device.type == "cuda" else None
            # every model's loss uses all of its stage's trainable parameters, so the default
            # find_unused_parameters=False holds
            self.ddp = DistributedDataParallel(LossForward(self.model), device_ids=ids)

    def stage_lr(self, stage: str) -> float:
        """The learning rate of a stage: `lr_dynamics` for the dynamics stage when set; the
        two-stage order's joint fine-tuning `lr_finetune`, else `lr_dynamics`, else `lr`."""
        cfg = self.cfg
        if stage == "joint" and cfg.order == "two-stage":
            return cfg.lr_finetune or cfg.lr_dynamics or cfg.lr
        if stage == "dynamics" and cfg.lr_dynamics > 0:
            return cfg.lr_dynamics
        return cfg.lr

    def epoch_lr(self, stage: str, epoch: int, max_epochs: int) -> float:
        """The rate of 0-based `epoch` of a stage: its `stage_lr`, or under a "cosine"
        schedule (`lr_schedule`; `lr_schedule_dynamics` for the dynamics stage when set) that
        times a half cosine from 1 at the first epoch to `lr_final` at the last. A function of
        the epoch alone, so a resumed run sets the rates an unbroken one did."""
        lr = self.stage_lr(stage)
        schedule = self.cfg.lr_schedule
        if stage == "dynamics" and self.cfg.lr_schedule_dynamics:
            schedule = self.cfg.lr_schedule_dynamics
        if schedule == "constant" or max_epochs <= 1:
            return lr
        final = self.cfg.lr_final
        progress = min(epoch, max_epochs - 1) / (max_epochs - 1)
        return lr * (final + (1.0 - final) * 0.5 * (1.0 + math.cos(math.pi * progress)))

    def _finish_stage(self) -> None:
        if self.best_state is not None:  # the stage's best validation weights go forward
            self.model.load_state_dict(self.best_state)
        self.stage_index += 1
        self.epoch, self.bad_epochs, self.best_epoch, self.stopped_early = 0, 0, 0, False
        self.best_val, self.best_state, self.optimizer = float("inf"), None, None
        self.best_terms, self.ddp, self.caches = {}, None, {}
        self._save("last.pt", self.state_dict())

    def _epoch(self) -> None:
        stage, max_epochs = self.stages[self.stage_index]
        start = time.perf_counter()
        if self.in_epoch is not None:  # resumed inside this epoch: its earlier time counts
            start -= self.in_epoch["seconds"]
        lr = self.epoch_lr(stage, self.epoch, max_epochs)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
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
            self.bad_epochs = 0
        else:
            self.bad_epochs += 1
            self.stopped_early = 0 < self.cfg.patience <= self.bad_epochs
        best = val["total"] < self.best_val  # these weights go forward (module docstring)
        if best:
            self.best_val, self.best_epoch = val["total"], self.epoch
            self.best_state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        row = {
            "global_epoch": len(self.history) + 1,
            "stage": stage,
            "epoch": self.epoch,
            **{f"train_{k}": v for k, v in train.items()},
            **{f"val_{k}": v for k, v in val.items()},
            "best": int(best),
            "lr": lr,
            "seconds": round(seconds, 3),
            "samples_per_s": round(len(self.train_set) / seconds, 1),
        }
        self.history.append(row)
        if best:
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
        """One pass over dataset; returns each loss term per window (batch sums / N).

        A training pass writes an in-epoch checkpoint (`_save_in_epoch`) when
        `checkpoint_minutes` have passed since the last one, and a resumed one goes on from
        where that checkpoint was written: the same order, generator state and sums."""
        self.model.train(train)
        n, bs = len(dataset), self.cfg.batch_size
        sums: dict[str, torch.Tensor] = {}
        first, before = 0, 0.0
        if train and self.in_epoch is not None:
            order, first = self.in_epoch["order"].numpy(), self.in_epoch["next"]
            before = self.in_epoch["seconds"]
            if self.rank == 0:  # the ranks' sums add up: the part done counts once
                sums = {k: v.to(self.device) for k, v in self.in_epoch["sums"].items()}
            self.in_epoch = None
        else:
            order = self.rng.permutation(n) if train else np.arange(n)
        started = time.perf_counter() - before
        show = self.cfg.progress and train and sys.stderr.isatty() and self.rank == 0
        bar = tqdm(total=n, initial=first, desc=desc, unit="win", leave=False, disable=not show)
        cache = self._latent_cache(dataset, stage, "train" if train else "val")
        target_names = wanted_targets(self.model, dataset, stage)
        with torch.set_grad_enabled(train):
            for i in range(first, n, bs):
                indices = order[i : i + bs]
                masks, actions, keys, weight = self._local_batch(
                    dataset, indices, train, cache, bool(target_names)
                )
                masks, actions = masks.to(self.device), actions.to(self.device)
                latents = None if cache is None else cache.encode(self.model, masks, keys)
                targets = {
                    name: dataset.keyed_target(name, keys).to(self.device) for name in target_names
                }
                if train and self.ddp is not None:
                    terms = self.ddp(masks, actions, stage, latents, targets)
                else:
                    terms = model_loss(self.model, masks, actions, stage, latents, targets)
                if weight != 1:
                    terms = {k: v * weight for k, v in terms.items()}
                if self.world > 1 and "dyn" in terms:
                    terms = self._global_dyn(terms, train)
                if train:
                    self.optimizer.zero_grad(set_to_none=True)
                    # DDP averages the ranks' gradients; the losses are sums: scaled back up
                    loss = terms["total"] if self.world == 1 else terms["total"] * self.world
                    loss.backward()
                    self.optimizer.step()
                for k, v in terms.items():  # summed as tensors: no device sync per batch
                    sums[k] = sums.get(k, 0.0) + v.detach()
                bar.update(len(indices))
                if show and (i // bs) % 20 == 0:
                    bar.set_postfix(loss=f"{terms['total'].item() / len(masks):.4g}")
                if train and i + bs < n and self._in_epoch_checkpoint_due():
                    progress = {"order": order, "next": i + bs, "sums": sums}
                    self._save_in_epoch(progress, time.perf_counter() - started)
        bar.close()
        if self.world > 1:
            return {k: v / n for k, v in torch_ddp.all_reduce_sum(sums, self.device).items()}
        return {k: float(v) / n for k, v in sums.items()}

    def _global_dyn(self, terms: dict[str, torch.Tensor], train: bool) -> dict[str, torch.Tensor]:
        """Terms of this rank's slice with "dyn" made the global batch's norm.

        dyn = ||r|| over the whole batch, so the ranks' norms do not add up: the global norm
        N = sqrt(sum of the ranks' squared norms) is gathered, the gradient through the local
        norm n_r is scaled by n_r / N (then the ranks' gradients add up to that of N), and the
        returned "dyn" (N on rank 0, 0 elsewhere) and "total" are the shares that add up to
        the single-process values."""
        local = terms["dyn"]
        norm = math.sqrt(torch_ddp.all_reduce_sum({"sq": local.detach() ** 2}, self.device)["sq"])
        if train and local.requires_grad:
            scale = local.detach() / norm if norm > 0 else torch.zeros_like(local)
            local.register_hook(lambda grad: grad * scale)
        share = torch.tensor(norm if self.rank == 0 else 0.0, device=local.device)
        # a constant offset: the value becomes this rank's share, the gradient stays
        offset = self.model.config.w_dyn * (share - local.detach())
        return {**terms, "dyn": share, "total": terms["total"] + offset}

    def _latent_cache(self, dataset: Any, stage: str, name: str) -> LatentCache | None:
        """The stage's cache of latents for `dataset` (made and filled at first use, so its
        time counts in the epoch's), where one is valid:
        the dynamics stage (the encoder frozen) of a model that takes cached latents, over a
        dataset that keys its masks (`RopeWindows.keyed_batch`); else None."""
        usable = (
            self.cache_latents
            and stage == "dynamics"
            and self.model.accepts_cached_latents
            and hasattr(dataset, "keyed_batch")
        )
        if not usable:
            return None
        if name not in self.caches:
            self.caches[name] = LatentCache(dataset.n_keys)
            self.caches[name].fill(self.model, dataset, self.device)
        return self.caches[name]

    def _local_batch(
        self,
        dataset: Any,
        indices: np.ndarray,
        train: bool,
        cache: LatentCache | None = None,
        keyed: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor, np.ndarray | None, float]:
        """This rank's windows of the global batch `indices`, their mask keys (with a cache or
        `keyed`, else None) and the weight of their loss.

        A training batch is built whole on every rank, then sliced: augmentation draws from
        the shared generator in window order, so every rank consumes it alike and the
        windows are those one process would see (building 64 small windows costs little
        beside the model). Validation is not augmented: only the rank's own windows are read.
        A rank whose slice is empty (a last batch smaller than the world) runs one window
        with weight 0, as the models refuse empty batches and DDP needs every rank's
        backward."""
        rng = self.rng if train else None

        def fetch(chosen: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, np.ndarray | None]:
            if cache is None and not keyed:
                return (*dataset.batch(chosen, rng), None)
            return dataset.keyed_batch(chosen, rng)

        if self.world == 1:
            return (*fetch(indices), 1.0)
        part = shard(len(indices), self.rank, self.world)
        empty = part.start == part.stop
        if train:
            masks, actions, keys = fetch(indices)
            part = slice(0, 1) if empty else part
            masks, actions = masks[part], actions[part]
            keys = None if keys is None else keys[part]
        else:
            masks, actions, keys = fetch(indices[:1] if empty else indices[part])
        return masks, actions, keys, 0.0 if empty else 1.0

    def _in_epoch_checkpoint_due(self) -> bool:
        """Whether `checkpoint_minutes` have passed since the last checkpoint; never in a
        process group (each rank's loss sums differ) or without a run folder."""
        minutes = self.cfg.checkpoint_minutes
        if minutes <= 0 or self.run_dir is None or self.world > 1:
            return False
        return time.monotonic() - self._saved_at >= 60.0 * minutes

    def _save_in_epoch(self, progress: dict[str, Any], seconds: float) -> None:
        """checkpoints/last.pt in the middle of a training pass: the trainer's state as after
        the batch just done, with the pass's order, next position, sums and seconds."""
        self.in_epoch = {
            "order": torch.from_numpy(np.asarray(progress["order"], dtype=np.int64)),
            "next": int(progress["next"]),
            "sums": {k: v.detach().cpu().clone() for k, v in progress["sums"].items()},
            "seconds": float(seconds),
        }
        try:
            self._save("last.pt", self.state_dict())
        finally:
            self.in_epoch = None

    def _save(self, name: str, payload: dict[str, Any]) -> None:
        if self.run_dir is not None:
            save_checkpoint(self.run_dir / "checkpoints" / name, payload)
            self._saved_at = time.monotonic()
