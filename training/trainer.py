"""The training loop: optimiser, schedule, AMP, steps, epochs, the validation hook and the log.

One :class:`Trainer` per process; under torchrun each rank trains on its part of the data
(see training.distributed) and rank 0 alone logs, validates and writes checkpoints.

A stop (Ctrl-C, SIGTERM; dedge_data.stops) waits for the step in flight to end, and a single
process then saves last.pt, so no finished step is lost: ``--resume`` continues from it (under
torchrun the ranks stop at different steps, so there the last periodic checkpoint is what counts).

Resuming restores the model, optimiser, grad scaler, schedule, the Python/NumPy/torch RNG states
and the position (epoch, step in the epoch, global step): the resumed run takes exactly the steps
the uninterrupted one would have. The file format and the random state live in
training.checkpoint, what a config builds in training.components, batching in training.batches.

A validation record (``"event": "val"`` in log.jsonl) holds the devkit metrics and, for the
variants with an edge head, ``"edge"``: the BSDS ODS-F / OIS-F / AP of the edge head against
the samples' edge labels (training.evaluate.edge_summary, docs/edge-eval.md), and ``"edges"``:
the same protocol figures in the depth-edge band and away from it (``all`` / ``edge`` / ``flat``),
the error by distance to the nearest depth edge and ``dbe_acc`` / ``dbe_comp`` (training.edge_scores).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from collections import deque
from contextlib import nullcontext
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, Subset
from tqdm import tqdm

from dedge_data import stops
from dedge_data.torch import DistributedEpochSampler
from training.batches import batch_to_device, default_collate_fn, epoch_loader
from training.checkpoint import (BEST_CHECKPOINT, CHECKPOINT_FORMAT, CHECKPOINT_VERSION,
                                 LAST_CHECKPOINT, check_resumable, load_checkpoint, plain,
                                 rng_state, save_atomic, seed_all, set_rng_state)
from training.components import build_datasets, build_model_for, model_config_for
from training.config import NONFINITE_SKIP, TrainConfig
from training.distributed import (DistInfo, ResumableEpochSampler, any_rank, barrier, cleanup_distributed,
                                  gather_metric_counts, mean_over_ranks, resolve_device,
                                  setup_distributed)
from training.edge_scores import EdgeScores
from training.evaluate import accumulate_dataset, edge_summary, has_edge_head, summarize
from training.losses import total_loss
from training.protocols import AUTO
from training.schedules import StepSchedule, build_schedule

logger = logging.getLogger(__name__)

LOG_FILE = "log.jsonl"
HISTORY_LENGTH = 10_000


def _unwrap(model: nn.Module) -> nn.Module:
    """The network itself, under torch.compile's and DDP's wrappers (checkpoints hold its keys)."""
    model = getattr(model, "_orig_mod", model)          # torch.compile's OptimizedModule
    if isinstance(model, nn.parallel.DistributedDataParallel):
        model = model.module
    return getattr(model, "_orig_mod", model)


def to_channels_last_2d(model: nn.Module) -> None:
    """NHWC weights for the 2-D convolutions (feature extractor, SPP, edge branch), in place.

    ``model.to(memory_format=torch.channels_last)`` refuses the 5-D weights of the 3-D part,
    which keeps its own layout; the images are made NHWC in ``train_step``, so the 2-D part
    runs NHWC throughout (faster convolutions on tensor-core GPUs).
    """
    for module in model.modules():
        if isinstance(module, (nn.Conv2d, nn.ConvTranspose2d)):
            module.to(memory_format=torch.channels_last)


def configure_backends(device: torch.device, deterministic: bool) -> bool:
    """cuDNN autotuning on CUDA unless ``deterministic``; returns the ``cudnn.benchmark`` setting.

    The training crops have one size, so cuDNN's per-shape search for the fastest convolution
    pays back after the first steps; its choice can differ from run to run, which a
    deterministic run cannot have.
    """
    torch.backends.cudnn.benchmark = device.type == "cuda" and not deterministic
    # both ways: a run's determinism follows its config, not an earlier run in the same process
    torch.use_deterministic_algorithms(deterministic, warn_only=True)
    return torch.backends.cudnn.benchmark


# --------------------------------------------------------------------------- step metric

def end_point_error(disp: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor,
                    max_disp: float) -> float:
    """The training step's EPE: mean |d - d*| over the pixels the disparity loss sees (valid, d*
    below the network's maximum disparity) of the training crops; logged as ``epe`` of a train
    record, labelled by that cap. Not a protocol figure: validation records carry those."""
    mask = valid.bool() & (gt < max_disp)
    if not mask.any():
        return float("nan")
    return float((disp.detach().float() - gt)[mask].abs().mean())


# --------------------------------------------------------------------------- trainer

class Trainer:
    """Trains one model on one process's share of the data.

    ``model``, ``train_data``, ``val_data`` and ``collate_fn`` default to what ``config``
    describes; tests and notebooks pass their own.
    """

    def __init__(self, config: TrainConfig, model: nn.Module | None = None,
                 train_data: Dataset | None = None, val_data: Dataset | None = None,
                 collate_fn: Callable | None = None, progress: bool = True) -> None:
        self.config = config
        self.device = resolve_device(config.device)
        self.dist: DistInfo = setup_distributed(self.device.type)
        if self.device.type == "cuda" and self.dist.enabled:
            self.device = torch.device("cuda", self.dist.local_rank)
        if config.batch_size % self.dist.world_size:
            raise ValueError(f"batch_size {config.batch_size} is not divisible by the "
                             f"{self.dist.world_size} ranks")
        self.rank_batch = config.batch_size // self.dist.world_size
        self.progress = progress and self.dist.is_main
        self.out_dir = Path(config.out_dir)
        seed_all(config.seed + self.dist.rank)
        configure_backends(self.device, config.deterministic)

        self.model = (model if model is not None else build_model_for(config)).to(self.device)
        if config.channels_last:
            to_channels_last_2d(self.model)
        self.variant = config.variant
        self.model_config = self._model_config_dict(model)
        multiple = int(getattr(self.model, "size_multiple", 16))
        self.collate_fn = collate_fn or default_collate_fn(multiple)
        data = build_datasets(config, train_data, val_data)   # less the config's exclusion lists
        self.train_data, self.val_data = data.train, data.val
        if self.dist.enabled:
            self.model = nn.parallel.DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None)
        if config.compile:           # after DDP, which then splits the graph at its buckets
            self.model = torch.compile(self.model)

        self.schedule: StepSchedule = build_schedule(config.schedule, config.lr)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=self.schedule.lr_at(0),
                                          betas=tuple(config.betas))
        self.use_amp = config.amp and self.device.type == "cuda"
        self.amp_dtype = getattr(torch, config.amp_dtype)
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.use_amp
                                           and self.amp_dtype == torch.float16)
        self.sampler = ResumableEpochSampler(len(self.train_data), self.dist.rank,
                                             self.dist.world_size, seed=config.seed,
                                             shuffle=config.shuffle)
        self.epoch = 0
        self.step_in_epoch = 0
        self.global_step = 0
        self.best_epe = math.inf
        # recent per-step records (bounded: a long run takes millions of steps)
        self.history: deque[dict] = deque(maxlen=HISTORY_LENGTH)
        self.first_loss: float | None = None
        self.skipped_steps = 0      # steps skipped together for a non-finite loss (nonfinite="skip")
        if (excluded := data.exclusions_record()) is not None:   # the lists and what they left out
            self._log(excluded)

    # ---- setup helpers
    def _model_config_dict(self, given: nn.Module | None) -> dict | None:
        cfg = getattr(_unwrap(self.model), "config", None)
        if cfg is None and given is None:
            cfg = model_config_for(self.config)
        return plain(dataclasses.asdict(cfg)) if dataclasses.is_dataclass(cfg) else None

    @property
    def steps_per_epoch(self) -> int:
        return -(-self.sampler.per_rank // self.rank_batch)

    @property
    def total_epochs(self) -> int:
        return self.config.resolved_epochs

    def _set_lr(self) -> float:
        lr = self.schedule.lr_at(self.epoch)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        return lr

    def _loader(self) -> DataLoader:
        self.sampler.set_epoch(self.epoch, skip=min(self.step_in_epoch * self.rank_batch,
                                                    self.sampler.per_rank))
        if hasattr(self.train_data, "set_epoch"):   # crops/augmentation drawn per (epoch, index)
            self.train_data.set_epoch(self.epoch)
        return epoch_loader(self.train_data, self.sampler, self.rank_batch, self.config.workers,
                            self.collate_fn, self.config.seed, self.epoch,
                            pin_memory=self.device.type == "cuda")

    # ---- one step
    def train_step(self, batch: dict) -> dict[str, float]:
        """Forward, loss, backward and an optimiser step; returns the logged scalars."""
        self.model.train()
        batch = batch_to_device(batch, self.device)
        left, right = batch["left"], batch["right"]
        if self.config.channels_last:
            left = left.contiguous(memory_format=torch.channels_last)
            right = right.contiguous(memory_format=torch.channels_last)
        autocast = (torch.autocast("cuda", dtype=self.amp_dtype) if self.use_amp else nullcontext())
        with autocast:
            outputs = self.model(left, right)
            loss, parts = total_loss(outputs, batch, a=self.config.resolved_edge_weight,
                                     gamma=self.config.smooth_gamma, max_disp=self.config.max_disp)
        # Every rank asks, before backward, whether any rank's loss is not finite, so they all
        # stop or all skip: one rank raising alone would leave the others waiting in DDP's
        # gradient all-reduce forever.
        if any_rank(not bool(torch.isfinite(loss)), self.dist):
            return self._nonfinite_step(float(loss.detach()))
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        grad_norm = None
        if self.config.grad_clip is not None:
            self.scaler.unscale_(self.optimizer)
            grad_norm = float(torch.nn.utils.clip_grad_norm_(self.model.parameters(),
                                                             self.config.grad_clip))
        self.scaler.step(self.optimizer)
        self.scaler.update()
        record = {"loss": float(loss.detach())}
        record.update({f"loss_{k}": float(v) for k, v in parts.items()})
        record["epe"] = end_point_error(outputs["disp"][-1], batch["disp"], batch["valid"],
                                        self.config.max_disp)
        if grad_norm is not None:
            record["grad_norm"] = grad_norm
        return record

    def _nonfinite_step(self, loss: float) -> dict[str, float]:
        """All ranks met a non-finite loss somewhere: stop (raise) or skip the step, together."""
        where = f"at global step {self.global_step}" + (f" (rank {self.dist.rank})" if self.dist.enabled else "")
        if self.config.nonfinite != NONFINITE_SKIP:
            raise FloatingPointError(
                f"non-finite loss on {'this rank' if not math.isfinite(loss) else 'another rank'} {where}: "
                f"this rank's loss is {loss}; all ranks stop (nonfinite: skip would skip the step)")
        logger.warning("non-finite loss %s: the step is skipped on every rank (this rank's loss %s)", where, loss)
        self.optimizer.zero_grad(set_to_none=True)
        self.skipped_steps += 1
        return {"loss": math.nan, "epe": math.nan, "skipped": 1.0}

    # ---- the loop
    def fit(self) -> dict[str, Any]:
        """Train until the configured epochs (or ``max_steps``) are done; returns a summary."""
        try:
            return self._fit()
        except stops.Stopped as stop:
            self._keep_finished_steps(stop)
            raise

    def _keep_finished_steps(self, stop: stops.Stopped) -> None:
        """On a stop between steps: save them (one process) and say how to go on."""
        path = self.out_dir / LAST_CHECKPOINT
        if self.dist.world_size == 1:
            self.save_checkpoint(LAST_CHECKPOINT)
            stop.complete = f"step {self.global_step} saved to {path}"
        elif not path.is_file():
            stop.hint = "no checkpoint was written yet: start the training again"
            return
        else:
            stop.complete = f"the last checkpoint is {path}"
        stop.hint = f"continue with --resume {path}"

    def _fit(self) -> dict[str, Any]:
        start_time = time.time()
        stopped_early = False
        while self.epoch < self.total_epochs:
            if self._reached_max_steps():
                stopped_early = True
                break
            if not self._run_epoch():          # max_steps stopped it part-way
                stopped_early = True
                self.save_checkpoint(LAST_CHECKPOINT)
                break
            self.epoch += 1
            self.step_in_epoch = 0
            val = self._maybe_validate()
            self.save_checkpoint(LAST_CHECKPOINT)
            if val is not None and val["EPE"] is not None and val["EPE"] < self.best_epe:
                self.best_epe = val["EPE"]
                self.save_checkpoint(BEST_CHECKPOINT)
        barrier(self.dist)   # (not on errors: a failing rank must not wait for the others)
        losses = [h["loss"] for h in self.history if "loss" in h]
        return {
            "epochs_done": self.epoch,
            "global_step": self.global_step,
            "stopped_at_max_steps": stopped_early,
            "first_loss": self.first_loss,
            "last_loss": losses[-1] if losses else None,
            "last_epe": next((h["epe"] for h in reversed(self.history) if "epe" in h), None),
            "best_val_epe": None if math.isinf(self.best_epe) else self.best_epe,
            "seconds": time.time() - start_time,
            "checkpoint": str(self.out_dir / LAST_CHECKPOINT),
            "skipped_steps": self.skipped_steps,
        }

    def _reached_max_steps(self) -> bool:
        return self.config.max_steps is not None and self.global_step >= self.config.max_steps

    def _run_epoch(self) -> bool:
        """One (rest of an) epoch; True when it ran to its end, False when max_steps cut it short."""
        lr = self._set_lr()
        loader = self._loader()
        bar = tqdm(total=self.steps_per_epoch, initial=self.step_in_epoch,
                   desc=f"epoch {self.epoch + 1}/{self.total_epochs}", disable=not self.progress,
                   leave=False)
        window_start, window_samples = time.time(), 0
        try:
            for batch in loader:
                with stops.deferred():   # a stop waits for the step and its count
                    record = self.train_step(batch)
                    self.step_in_epoch += 1
                    self.global_step += 1
                if self.first_loss is None and math.isfinite(record["loss"]):
                    self.first_loss = record["loss"]
                window_samples += int(batch["left"].shape[0]) * self.dist.world_size
                bar.update(1)
                bar.set_postfix(loss=f"{record['loss']:.3f}", epe=f"{record['epe']:.2f}")
                if self.global_step % self.config.log_every == 0 or self.step_in_epoch == 1:
                    elapsed = max(time.time() - window_start, 1e-9)
                    record = mean_over_ranks(record, self.dist)
                    record.update(event="train", epoch=self.epoch, step=self.step_in_epoch,
                                  global_step=self.global_step, lr=lr,
                                  samples_per_s=window_samples / elapsed)
                    window_start, window_samples = time.time(), 0
                    self._log(record)
                else:
                    self.history.append({"loss": record["loss"], "epe": record["epe"]})
                if self.config.checkpoint_every and self.global_step % self.config.checkpoint_every == 0:
                    self.save_checkpoint(LAST_CHECKPOINT)
                if self._reached_max_steps():
                    break
        finally:
            bar.close()
        return self.step_in_epoch >= self.steps_per_epoch

    def _maybe_validate(self) -> dict | None:
        """Score the validation set, each rank its share; rank 0 logs the merged metrics.

        Each sample is scored by its dataset's protocol (training.protocols; ``kitti`` for
        datasets the catalog does not know); the record holds that summary (``protocol``,
        ``max_disp``: the ground-truth cap, null for KITTI's devkit figures; the average blocks;
        ``headline``). Returns ``{"EPE": the headline's mean absolute error}`` for best.pt.
        """
        if self.val_data is None or not self.config.val_every or self.epoch % self.config.val_every:
            return None
        dataset = self.val_data
        if self.config.val_max_samples is not None:
            dataset = Subset(dataset, range(min(self.config.val_max_samples, len(dataset))))
        share = list(DistributedEpochSampler(len(dataset), num_replicas=self.dist.world_size,
                                             rank=self.dist.rank, shuffle=False))
        # the edge variants' edge head is scored too: BSDS ODS-F etc. (training.evaluate.edge_summary)
        edge_counts: list | None = [] if has_edge_head(_unwrap(self.model)) else None
        # the disparity near depth edges and away from them, and iBims-1's DBE (training.edge_scores)
        regions = EdgeScores()
        # each sample by its dataset's protocol (the devkit's, uncapped, for KITTI), read by the
        # training's worker count; positions keep the shares in the order of the whole set
        scores = accumulate_dataset(_unwrap(self.model), Subset(dataset, share), device=self.device,
                                    collate_fn=self.collate_fn, progress=self.progress,
                                    edge_counts=edge_counts, protocol=AUTO, edge_scores=regions,
                                    workers=self.config.workers, positions=share)
        gather_metric_counts(scores, self.dist)
        gather_metric_counts(regions, self.dist)
        if edge_counts is not None:
            edge_counts = _gather_lists(edge_counts, self.dist)
        if not self.dist.is_main:
            return None
        record = {"event": "val", "epoch": self.epoch, "global_step": self.global_step,
                  **summarize(scores, keep_per_image=False, edge_scores=regions)}
        if edge_counts:
            record["edge"] = edge_summary(edge_counts)
        self._log(record)
        return {"EPE": scores.headline_error()}

    def _log(self, record: dict) -> None:
        self.history.append(record)
        if not self.dist.is_main:
            return
        self.out_dir.mkdir(parents=True, exist_ok=True)
        with open(self.out_dir / LOG_FILE, "a") as handle:
            handle.write(json.dumps(_finite_or_none(record), allow_nan=False) + "\n")

    # ---- checkpoints
    def state_dict(self) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "variant": self.variant,
            "model_config": self.model_config,
            "config": self.config.to_dict(),
            "model": _unwrap(self.model).state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.schedule.state_dict(),
            "scaler": self.scaler.state_dict(),
            "rng": rng_state(),
            "position": {"epoch": self.epoch, "step_in_epoch": self.step_in_epoch,
                         "global_step": self.global_step, "world_size": self.dist.world_size,
                         "sampler_seed": self.sampler.seed, "sampler_length": self.sampler.length},
            "best_val_epe": None if math.isinf(self.best_epe) else self.best_epe,
        }

    def save_checkpoint(self, name: str = LAST_CHECKPOINT) -> Path | None:
        """Write a checkpoint into out_dir (rank 0 only); returns its path there."""
        path = self.out_dir / name
        if self.dist.is_main:
            save_atomic(self.state_dict(), path)
        return path

    def resume(self, path: str | Path) -> None:
        """Restore everything a checkpoint holds, so the next step is the one that was next."""
        # CPU first: RNG states must stay CPU tensors; the optimiser moves its state itself.
        payload = load_checkpoint(path, map_location="cpu")
        check_resumable(payload, path, self.variant, self.dist.world_size, self.sampler.length)
        if payload["scheduler"] != self.schedule.state_dict():
            logger.warning("%s: schedule %s differs from the configured %s; using the configured one",
                           path, payload["scheduler"], self.schedule.state_dict())
        _unwrap(self.model).load_state_dict(payload["model"])
        self.optimizer.load_state_dict(payload["optimizer"])
        self.scaler.load_state_dict(payload["scaler"])
        set_rng_state(payload["rng"])
        position = payload["position"]
        self.epoch = int(position["epoch"])
        self.step_in_epoch = int(position["step_in_epoch"])
        self.global_step = int(position["global_step"])
        self.best_epe = math.inf if payload["best_val_epe"] is None else payload["best_val_epe"]
        if self.step_in_epoch >= self.steps_per_epoch:
            self.epoch, self.step_in_epoch = self.epoch + 1, 0

    def init_weights(self, path: str | Path) -> None:
        """Start from another run's weights only (e.g. KITTI fine-tuning from SceneFlow)."""
        payload = load_checkpoint(path, map_location="cpu")
        _unwrap(self.model).load_state_dict(payload["model"])

    def close(self) -> None:
        cleanup_distributed()


def _gather_lists(items: list, info: DistInfo) -> list:
    """Every rank's ``items`` concatenated on rank 0 (rank order); other ranks keep their own."""
    if not info.enabled:
        return items
    gathered: list = [None] * info.world_size
    torch.distributed.all_gather_object(gathered, items)
    return [item for part in gathered for item in part] if info.is_main else items


def _finite_or_none(value: Any) -> Any:
    """JSON has no NaN: undefined values (e.g. EPE of a batch without valid pixels) become null."""
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def train(config: TrainConfig, resume: str | Path | None = None, init_weights: str | Path | None = None,
          progress: bool = True, **components: Any) -> dict[str, Any]:
    """Run a whole training described by ``config``; returns the summary dict of :meth:`Trainer.fit`.

    ``components`` (model, train_data, val_data, collate_fn) replace what the config would build.
    """
    trainer = Trainer(config, progress=progress, **components)
    try:
        if resume is not None:
            trainer.resume(resume)
        elif init_weights is not None:
            trainer.init_weights(init_weights)
        return trainer.fit()
    finally:
        trainer.close()
