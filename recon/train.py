"""Training loop shared by every model: Adam, BCE with logits, validation IoU, checkpoints, resume.

Reproducibility: every step seeds its own generators from ``(train.seed, step)`` (object order
from ``(seed, epoch)``, view/point choice and colour jitter from ``(seed, step)``), so a run
resumed from a checkpoint replays exactly the steps an uninterrupted run would take; no random
state has to be carried in the checkpoint. On CPU the same seed gives the same parameters.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from core.allocator import keep_freed_memory
from core.atomic import output_lock, write_json, write_text
from core.configs import to_dict
from core.devices import resolve_device
from core.errors import InputError
from recon import runs
from recon.config import DataConfig, ExperimentConfig, TrainConfig, uses_only_group_norm
from recon.data import ObjectRecord, OccupancyDataset, collate, dataset_id, list_objects, training_batch
from recon.distributed import Distributed, global_batch_norm
from recon.models import build_model

log = logging.getLogger(__name__)

#: config sections/keys a resumed run may change (they do not change what a step computes).
RESUMABLE_CHANGES = ("train.max_steps", "train.epochs", "train.val_every", "train.checkpoint_every",
                     "train.log_every", "train.device", "train.tensorboard", "data.root")


def occupancy_loss(logits: torch.Tensor, occupancies: torch.Tensor) -> torch.Tensor:
    """BCE with logits summed over points and averaged over the batch (OccNet): (B, N), (B, N) → ()."""
    return F.binary_cross_entropy_with_logits(logits.float(), occupancies, reduction="none").sum(-1).mean()


def iou(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """IoU of boolean occupancies per object: (B, N), (B, N) → (B,); 1 when both are empty."""
    inter = (predicted & target).sum(-1).float()
    union = (predicted | target).sum(-1).float()
    return torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(union))


def flatten(cfg: Any, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in to_dict(cfg).items() if not isinstance(cfg, dict) else cfg.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def config_differences(a: ExperimentConfig, b: ExperimentConfig) -> list[str]:
    fa, fb = flatten(a), flatten(b)
    return [k for k in fa if fa[k] != fb[k]]


def reshape_optimizer_state(optimizer: torch.optim.Optimizer) -> None:
    """Give every per-parameter state tensor (Adam's moments) its parameter's shape where only the
    shape differs: a checkpoint written when the decoder's layers were ``Conv1d`` (weights
    (out, in, 1)) resumes with today's ``Linear`` layers (out, in), as its model does."""
    for group in optimizer.param_groups:
        for param in group["params"]:
            for key, value in optimizer.state.get(param, {}).items():
                if isinstance(value, torch.Tensor) and value.shape != param.shape and value.numel() == param.numel():
                    optimizer.state[param][key] = value.reshape(param.shape)


@dataclass
class RunState:
    step: int = 0
    best_iou: float = -1.0
    best_step: int = -1


def split_records(cfg: DataConfig) -> tuple[list[ObjectRecord], list[ObjectRecord]]:
    """The training objects and the validation objects (the first ``val_objects`` of the split)."""
    train = list_objects(cfg.root, cfg.categories, cfg.train_split)
    val = list_objects(cfg.root, cfg.categories, cfg.val_split)[: cfg.val_objects] if cfg.val_objects else []
    return train, val


def build_datasets(cfg: DataConfig, train: list[ObjectRecord], val: list[ObjectRecord],
                   progress: bool = True) -> tuple[OccupancyDataset, OccupancyDataset | None]:
    """The training data set and the validation one (None without validation objects), loaded."""
    return OccupancyDataset(train, cfg, progress=progress), OccupancyDataset(val, cfg, progress=progress) if val else None


def build_optimizer(cfg: TrainConfig, model: nn.Module) -> torch.optim.Optimizer:
    """Adam over every parameter (PyTorch's default settings); :meth:`Trainer.learning_rate` sets each step's rate.

    The fused implementation (one kernel over all parameters instead of ~10 small ops per tensor:
    ~0.1 s of a 1.1 s CPU step of the ``cpu`` preset) where torch has it for the parameters'
    device and dtype; it computes the same update (``tests/test_training.py`` compares both)."""
    params = list(model.parameters())
    fused = all(p.dtype in (torch.float32, torch.float64) and p.device.type in ("cpu", "cuda") for p in params)
    return torch.optim.Adam(params, lr=cfg.lr, fused=fused or None)


def resumable_changes(cfg: TrainConfig) -> tuple[str, ...]:
    """The config keys a run may change when it resumes: :data:`RESUMABLE_CHANGES`, except the
    length of training under a cosine schedule (it sets every step's rate)."""
    return tuple(k for k in RESUMABLE_CHANGES
                 if cfg.lr_schedule == "constant" or k not in ("train.max_steps", "train.epochs"))


class Trainer:
    """Trains ``cfg`` into ``run_dir``. Every input check happens in ``__init__``, before any work.

    Built in steps as OccNet's trainer is, from small factories: the checkpoint to resume (if
    any), where it runs, the objects, the model and optimizer (:func:`recon.models.build_model`,
    :func:`build_optimizer`, or the checkpoint's), the data (:func:`build_datasets`), the length
    of training, and the DDP wrapper under torchrun.
    """

    def __init__(self, cfg: ExperimentConfig, run_dir: str | Path, resume: bool = False, progress: bool = True):
        self.run_dir = Path(run_dir)
        self._lock = contextlib.ExitStack()
        keep_freed_memory()  # no page faults for each step's activations (core/allocator.py)
        try:
            existed = self.run_dir.is_dir()
            if existed:  # a folder that holds something is locked before it is read
                self._hold_lock()
            self._build(cfg, resume, progress)
            if not existed:  # a new folder is made only once every check passed
                self._hold_lock()
                self._check_fresh_folder()  # another training may have begun in it meanwhile
        except BaseException:
            self.release()
            raise

    def _hold_lock(self) -> None:
        """Hold the run folder's output lock until :meth:`release` (the end of :meth:`run`): a
        second training into the same folder stops at once, naming this one, instead of mixing its
        checkpoints with this one's. Under torchrun only rank 0 takes it (the ranks of one world
        would refuse each other)."""
        if Distributed.from_env().is_main:  # re-entrant: a second call only deepens it
            self._lock.enter_context(output_lock(self.run_dir, "train"))

    def release(self) -> None:
        """Give the run folder's lock back (done by :meth:`run`; for a Trainer that never runs)."""
        self._lock.close()

    def _build(self, cfg: ExperimentConfig, resume: bool, progress: bool) -> None:
        resume_state = self._checkpoint_to_resume(cfg) if resume else self._check_fresh_folder()
        if not cfg.data.root:
            raise InputError("no data set given (--data ROOT)")
        self.cfg = cfg
        self.dist, self.device = self._placement(cfg.train)
        self.progress = progress and self.dist.is_main
        train_records, val_records = split_records(cfg.data)
        self.dataset_id = dataset_id(cfg.data.root, train_records)
        if resume_state is not None and resume_state["dataset_id"] != self.dataset_id:
            raise InputError(f"incompatible checkpoint: trained on data set {resume_state['dataset_id']}, "
                             f"now {self.dataset_id}", self.last_checkpoint)
        self.categories = sorted({r.category for r in train_records})
        # The model comes before the data are loaded: a bad encoder-weights file fails at once.
        torch.manual_seed(cfg.train.seed)
        if resume_state is None:
            self._start_new()
        else:
            self._start_from(resume_state)
        self.train_set, self.val_set = build_datasets(cfg.data, train_records, val_records, progress)
        self.steps_per_epoch, self.total_steps = self._training_length()
        self.autocast = (torch.autocast("cuda", dtype=torch.bfloat16)
                         if self.device.type == "cuda" and cfg.train.mixed_precision else contextlib.nullcontext())
        self.network = self._network()

    # -- construction steps --------------------------------------------------------------------
    @property
    def last_checkpoint(self) -> Path:
        return runs.checkpoint_path(self.run_dir, "last")

    def _check_fresh_folder(self) -> None:
        if self.last_checkpoint.exists():
            raise InputError("run folder already holds a checkpoint; pass --resume or another --out", self.run_dir)

    def _checkpoint_to_resume(self, cfg: ExperimentConfig) -> dict[str, Any]:
        """The 'last' checkpoint, when ``cfg`` differs from its config only where a resumed run may."""
        last = self.last_checkpoint
        state = runs.read_checkpoint(last)
        allowed = resumable_changes(cfg.train)
        changed = [k for k in config_differences(runs.checkpoint_config(state, last), cfg) if k not in allowed]
        if changed:
            raise InputError(f"incompatible checkpoint: the run was trained with other {', '.join(changed)}", last)
        return state

    @staticmethod
    def _placement(cfg: TrainConfig) -> tuple[Distributed, torch.device]:
        """The torchrun world (one process outside torchrun) and this process's device."""
        dist = Distributed.from_env()
        device = resolve_device(cfg.device, "train.device")
        if dist.enabled and device.type == "cuda":
            device = torch.device("cuda", dist.local_rank)  # one GPU per local rank
        if dist.enabled:
            dist.shard(cfg.batch_size)  # the batch must split evenly, checked before any work
        return dist, device

    def _start_new(self) -> None:
        self.state, self.metrics = RunState(), []
        self.model = build_model(self.cfg.model).to(self.device)
        self.optimizer = build_optimizer(self.cfg.train, self.model)

    def _start_from(self, checkpoint: dict[str, Any]) -> None:
        """The model, optimizer, counters and metric lines of the checkpoint this run resumes."""
        last = self.last_checkpoint
        self.model = runs.model_from_state(self.cfg, checkpoint, last).to(self.device)
        self.optimizer = build_optimizer(self.cfg.train, self.model)
        try:
            self.optimizer.load_state_dict(checkpoint["optimizer"])
        except (KeyError, ValueError) as exc:
            raise InputError(f"incompatible checkpoint optimizer state: {exc}", last) from None
        reshape_optimizer_state(self.optimizer)
        self.state = RunState(int(checkpoint["step"]), float(checkpoint["best_iou"]), int(checkpoint["best_step"]))
        path = runs.metrics_path(self.run_dir)
        lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []
        self.metrics = [m for m in lines if m["step"] <= self.state.step]

    def _training_length(self) -> tuple[int, int]:
        """(steps per epoch, total steps). Every batch is full (drop-last): a last batch of one
        object would give OccNet's batch norms a single image. A data set smaller than a batch is
        one batch per epoch."""
        d, t = self.cfg.data, self.cfg.train
        steps_per_epoch = max(1, len(self.train_set) // t.batch_size)
        if min(len(self.train_set), t.batch_size) * d.num_views < 2 and not uses_only_group_norm(self.cfg.model):
            raise InputError(f"training needs at least 2 images per step, but the split has "
                             f"{len(self.train_set)} object(s) and data.num_views is {d.num_views}", d.root)
        limit = t.epochs * steps_per_epoch
        return steps_per_epoch, min(limit, t.max_steps) if t.max_steps else limit

    def _network(self) -> nn.Module:
        """What the steps call: the model, or its DDP wrapper under torchrun (global batch norms
        first with ``train.sync_batch_norm``)."""
        if not self.dist.enabled:
            return self.model
        self.dist.start(self.device)
        if self.cfg.train.sync_batch_norm:
            self.model = global_batch_norm(self.model, self.device)
        return DistributedDataParallel(self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None)

    # -- one step ----------------------------------------------------------------------------
    @property
    def objects_per_step(self) -> int:
        """Objects in one step's (global) batch: the batch size, or every object of a smaller split."""
        return min(len(self.train_set), self.cfg.train.batch_size)

    def batch_indices(self, step: int) -> np.ndarray:
        epoch, offset = divmod(step, self.steps_per_epoch)
        order = np.random.default_rng([self.cfg.train.seed, epoch]).permutation(len(self.train_set))
        bs = self.cfg.train.batch_size
        return order[offset * bs: (offset + 1) * bs]

    def make_batch(self, step: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.cfg.train.seed, step, 1])
        torch.manual_seed(self.cfg.train.seed * 1_000_003 + step)
        batch = training_batch(self.train_set, self.batch_indices(step), rng, self.cfg.data.color_jitter)
        if self.dist.enabled:  # every rank draws the same global batch and keeps its own slice
            part = self.dist.shard(len(batch["inputs"]))
            batch = {k: v[part] for k, v in batch.items()}
        return {k: v.to(self.device) for k, v in batch.items()}

    def train_step(self, step: int) -> float:
        self.model.train()
        batch = self.make_batch(step)
        with self.autocast:
            logits = self.network(batch["inputs"], batch["inputs.camera_mat"], batch["inputs.world_mat"], batch["points"])
        loss = occupancy_loss(logits, batch["points.occ"])
        value = self.dist.mean(loss)  # the global batch's loss (the mean of the ranks' equal slices)
        if not math.isfinite(value):  # stop before the weights are touched: the checkpoints stay good
            last = runs.checkpoint_path(self.run_dir, "last")
            kept = f"the last good checkpoint {last} is kept" if last.is_file() else "no checkpoint was written yet"
            raise InputError(f"non-finite training loss at step {step + 1}: training stopped, {kept} "
                             "(lower --train.lr or check the data)", self.run_dir)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()  # under DDP: gradients averaged over the ranks' equal slices
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate(step)
        self.optimizer.step()
        return value

    def learning_rate(self, step: int) -> float:
        """The learning rate of step ``step`` (0-based) of ``total_steps``: a function of the step
        alone, so a resumed run continues the schedule exactly."""
        t = self.cfg.train
        if t.lr_schedule == "cosine":
            return t.lr * 0.5 * (1.0 + math.cos(math.pi * step / self.total_steps))
        return t.lr

    @torch.no_grad()
    def validate(self) -> float:
        """Mean IoU over the validation objects (fixed views and points)."""
        assert self.val_set is not None
        self.model.eval()
        scores = []
        bs = max(1, self.cfg.train.batch_size)
        for start in range(0, len(self.val_set), bs):
            batch = collate([self.val_set.validation_item(i) for i in range(start, min(start + bs, len(self.val_set)))])
            batch = {k: v.to(self.device) for k, v in batch.items()}
            with self.autocast:
                logits = self.model(batch["inputs"], batch["inputs.camera_mat"], batch["inputs.world_mat"], batch["points_iou"])
            pred = torch.sigmoid(logits.float()) >= self.cfg.train.iou_threshold
            scores.append(iou(pred, batch["points_iou.occ"] > 0.5))
        self.model.train()
        return float(torch.cat(scores).mean())

    # -- bookkeeping -------------------------------------------------------------------------
    def checkpoint_state(self, optimizer: bool = True) -> dict[str, Any]:
        """What a checkpoint holds; the optimizer state (twice the model's size with Adam) only
        where training resumes from it (``last``), not in ``best``."""
        state = {
            "model": self.model.state_dict(),
            "step": self.state.step, "config": json.dumps(to_dict(self.cfg)), "dataset_id": self.dataset_id,
            "categories": self.categories, "best_iou": self.state.best_iou, "best_step": self.state.best_step,
            "total_steps": self.total_steps,  # a checkpoint of an unfinished run says how far it got
            # the training data relative to the run folder (batch-norm recomputation finds it there)
            "data_root": os.path.relpath(Path(self.cfg.data.root).resolve(), self.run_dir.resolve()),
        }
        if optimizer:
            state["optimizer"] = self.optimizer.state_dict()
        return state

    def save(self, which: str, optimizer: bool = True) -> None:
        """Write checkpoint ``which`` (rank 0 only under torchrun)."""
        if self.dist.is_main:
            runs.save_checkpoint(runs.checkpoint_path(self.run_dir, which), self.checkpoint_state(optimizer))

    def record(self, entry: dict[str, Any], writer: Any) -> None:
        self.metrics.append(entry)
        if not self.dist.is_main:
            return
        write_text(runs.metrics_path(self.run_dir), "".join(json.dumps(m) + "\n" for m in self.metrics))
        if writer is not None:
            for k, v in entry.items():
                if k not in ("step", "split") and isinstance(v, (int, float)):
                    writer.add_scalar(f"{entry['split']}/{k}", v, entry["step"])

    def tensorboard(self) -> Any:
        if not self.cfg.train.tensorboard or not self.dist.is_main:
            return None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            return None
        return SummaryWriter(str(self.run_dir / "tensorboard"))

    def run(self) -> dict[str, Any]:
        """Train to ``total_steps``; returns (and writes) the summary. The run folder's lock is
        given back at the end, whether training finished or stopped."""
        try:
            return self._train()
        finally:
            self.release()

    def _train(self) -> dict[str, Any]:
        t = self.cfg.train
        if self.dist.is_main:
            runs.save_config(self.run_dir, self.cfg)
            # summary.json says the training finished: gone while a session runs (recon.runs.note_unfinished)
            (self.run_dir / "summary.json").unlink(missing_ok=True)
        writer = self.tensorboard()
        bar = tqdm(total=self.total_steps, initial=self.state.step, desc=f"train {self.cfg.model.name}",
                   disable=not self.progress, dynamic_ncols=True)
        start_time, start_step = time.perf_counter(), self.state.step
        window_time, window_loss, window_n = time.perf_counter(), 0.0, 0
        while self.state.step < self.total_steps:
            loss = self.train_step(self.state.step)
            self.state.step += 1
            step = self.state.step
            window_loss, window_n = window_loss + loss, window_n + 1
            bar.update(1)
            if step % t.log_every == 0 or step == self.total_steps:
                elapsed = time.perf_counter() - window_time
                rate = window_n * self.objects_per_step / max(elapsed, 1e-9)
                self.record({"step": step, "split": "train", "loss": window_loss / window_n,
                             "objects_per_s": rate, "epoch": (step - 1) // self.steps_per_epoch,
                             "lr": self.learning_rate(step - 1)}, writer)
                bar.set_postfix(loss=f"{window_loss / window_n:.2f}", obj_s=f"{rate:.1f}")
                window_time, window_loss, window_n = time.perf_counter(), 0.0, 0
            if self.val_set is not None and (step % t.val_every == 0 or step == self.total_steps):
                score = self.validate()
                self.record({"step": step, "split": "val", "iou": score}, writer)
                if score > self.state.best_iou:
                    self.state.best_iou, self.state.best_step = score, step
                    self.save("best", optimizer=False)
            if step % t.checkpoint_every == 0 or step == self.total_steps:
                self.save("last")
        bar.close()
        if writer is not None:
            writer.close()
        if self.val_set is None and self.state.step > 0:  # no validation: the last state is the best
            self.save("best", optimizer=False)
        summary = {
            "model": self.cfg.model.name, "steps": self.state.step, "dataset_id": self.dataset_id,
            "train_objects": len(self.train_set), "val_objects": len(self.val_set) if self.val_set else 0,
            "best_iou": self.state.best_iou, "best_step": self.state.best_step,
            "seconds": round(time.perf_counter() - start_time, 2), "steps_this_session": self.state.step - start_step,
            "device": str(self.device), "processes": self.dist.world_size,
        }
        if self.dist.is_main:
            write_json(self.run_dir / "summary.json", summary)
        self.dist.stop()
        return summary


def train(cfg: ExperimentConfig, run_dir: str | Path, resume: bool = False, progress: bool = True) -> dict[str, Any]:
    """Check inputs, then train; see :class:`Trainer`."""
    return Trainer(cfg, run_dir, resume=resume, progress=progress).run()

