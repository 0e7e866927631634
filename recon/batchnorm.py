"""Batch-norm statistics recomputed with the weights fixed ("precise BN", Wu & Johnson 2021).

A network with batch norms is evaluated with running averages that PyTorch keeps during training
with momentum 0.1, i.e. mostly over the last ~10 batches, each drawn while the weights still
moved. At the ``cpu`` preset's batch of 8 objects that average is noisy: the seen-category
validation IoU of one 3D43D run went 0.473 → 0.332 between two checkpoints 250 steps apart, and
0.332 → 0.476 when only the statistics of the second were recomputed (docs/evaluation.md).
:func:`recompute_batch_norm` replaces them by the plain average over many batches under the final
weights; :func:`training_batches` draws those batches from a run's own training data as its
trainer draws them (views, points, colour jitter), seeded apart from the training steps' choices.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import torch
import torch.nn as nn

from core.atomic import atomic_path
from core.errors import InputError
from recon.data import OccupancyDataset, list_objects, training_batch

Batch = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]
"""(images (B, V, 3, H, W), K (B, V, 3, 3), T (B, V, 3, 4), points (B, N, 3)): a model's inputs."""

logger = logging.getLogger(__name__)

#: the last entropy word of the batch-norm batches' numpy seed [seed, 0, 7]: training uses [seed, epoch]
#: and [seed, step, 1], so objects, views and points are drawn apart from every training step. The
#: colour jitter's torch seed (seed · 1000003 + 7) is training step 7's: those jitter draws coincide.
BATCH_NORM_STREAM = 7


def batch_norms(model: nn.Module) -> list[nn.modules.batchnorm._BatchNorm]:
    """Every batch-norm layer of ``model`` that tracks running statistics."""
    return [m for m in model.modules()
            if isinstance(m, nn.modules.batchnorm._BatchNorm) and m.track_running_stats]


@torch.no_grad()
def recompute_batch_norm(model: nn.Module, batches: Iterable[Batch]) -> int:
    """Set every batch norm's running mean and variance to the average of its batch statistics
    over ``batches`` (forward passes in train mode, weights untouched, no gradients); the model
    returns to the mode it was in, the layers to their momentum. Returns the number of batches.

    Raises ValueError when ``batches`` is empty (the statistics would be reset to 0 and 1).
    """
    norms = batch_norms(model)
    if not norms:
        return 0
    was_training, momenta = model.training, [m.momentum for m in norms]
    saved = [(m.running_mean.clone(), m.running_var.clone(), m.num_batches_tracked.clone()) for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over the batches seen since the reset
    model.train()
    count = 0
    try:
        for images, K, T, points in batches:
            model(images, K, T, points)
            count += 1
    finally:
        for m, momentum in zip(norms, momenta):
            m.momentum = momentum
        model.train(was_training)
    if count == 0:
        for m, (mean, var, tracked) in zip(norms, saved):
            m.running_mean.copy_(mean), m.running_var.copy_(var), m.num_batches_tracked.copy_(tracked)
        raise ValueError("recompute_batch_norm needs at least one batch")
    return count


def training_batches(cfg, count: int, device: torch.device | str = "cpu") -> Iterator[Batch]:
    """``count`` batches of ``cfg.train.batch_size`` objects of the run's training split
    (``cfg``: its :class:`recon.config.ExperimentConfig`), drawn as its trainer draws them: random
    objects, ``data.num_views`` views and ``data.num_points`` points each, colour jitter; seeded by
    ``train.seed`` (see :data:`BATCH_NORM_STREAM`; the same batches on every call).

    Raises InputError when the run's training data set is gone.
    """
    d = cfg.data
    try:
        records = list_objects(d.root, d.categories, d.train_split)
    except InputError as exc:
        raise InputError(f"the training data of this run are needed to recompute its batch-norm statistics: "
                         f"{exc.message}", d.root) from None
    dataset = OccupancyDataset(records, d)
    size = min(cfg.train.batch_size, len(dataset))
    rng = np.random.default_rng([cfg.train.seed, 0, BATCH_NORM_STREAM])
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.train.seed * 1_000_003 + BATCH_NORM_STREAM)
        for _ in range(count):
            batch = training_batch(dataset, rng.choice(len(dataset), size=size, replace=False), rng, d.color_jitter)
            batch = {k: v.to(device) for k, v in batch.items()}
            yield batch["inputs"], batch["inputs.camera_mat"], batch["inputs.world_mat"], batch["points"]


def recompute_and_save(model: nn.Module, cfg, count: int, path: Path, device: torch.device | str = "cpu") -> Path | None:
    """Recompute ``model``'s batch-norm statistics over ``count`` :func:`training_batches` of its
    run config ``cfg`` (in place) and write them to ``path`` (for worker processes, atomically).
    Returns ``path``, or None for a model without batch norms (nothing to do)."""
    if not batch_norms(model):
        return None
    n = recompute_batch_norm(model, training_batches(cfg, count, device))
    logger.info("%s: batch-norm statistics recomputed over %d training batches", cfg.model.name, n)
    statistics = {k: v for k, v in model.state_dict().items()
                  if k.endswith(("running_mean", "running_var", "num_batches_tracked"))}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        torch.save(statistics, tmp)
    return path


def load_statistics(model: nn.Module, path: Path, device: torch.device | str = "cpu") -> None:
    """Put the statistics :func:`recompute_and_save` wrote into ``model`` (the same architecture)."""
    statistics = torch.load(path, map_location=device, weights_only=True)
    unexpected = model.load_state_dict(statistics, strict=False).unexpected_keys
    if unexpected:
        raise InputError(f"batch-norm statistics of another model (e.g. {unexpected[0]})", path)
