"""Batch-norm statistics recomputed with the weights fixed ("precise BN", Wu & Johnson 2021).

A network with batch norms is evaluated with running averages that PyTorch keeps during training
with momentum 0.1, i.e. mostly over the last ~10 batches, each drawn while the weights still
moved. At the ``cpu`` preset's batch of 8 objects that average is noisy: the seen-category
validation IoU of one 3D43D run went 0.473 → 0.332 between two checkpoints 250 steps apart, and
0.332 → 0.476 when only the statistics of the second were recomputed (docs/evaluation.md).
:func:`recompute_batch_norm` replaces them by the plain average over many batches under the final
weights; :func:`training_batches` draws those batches from a run's own training data as its
trainer draws them (views, points, colour jitter), seeded apart from the training steps' choices;
:func:`training_data_root` finds that data set (relative to the run folder, where the trainer
records it) and checks its id against the one the run trained on.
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
from recon.data import OccupancyDataset, dataset_id, list_objects, training_batch

Batch = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]
"""(images (B, V, 3, H, W), K (B, V, 3, 3), T (B, V, 3, 4), points (B, N, 3)): a model's inputs."""

logger = logging.getLogger(__name__)

#: the last entropy word of the batch-norm batches' numpy seed [seed, 0, 7]: training uses [seed, epoch]
#: and [seed, step, 1], so objects, views and points are drawn apart from every training step. The
#: colour jitter's torch seed (seed · 1000003 + 7) is training step 7's: those jitter draws coincide.
BATCH_NORM_STREAM = 7

_NEEDED = "the training data of this run are needed to recompute its batch-norm statistics"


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


def training_data_root(cfg, info: dict, run_dir: Path) -> Path:
    """The run's training data set, checked against the data-set id its checkpoint recorded:
    first where the trainer recorded it relative to the run folder (``info["data_root"]``, see
    :func:`recon.runs.load_model`), then ``data.root`` of its config (as typed when it was
    trained: an absolute path, or one relative to the current folder). InputError when none of
    them holds the data set the run trained on, naming what was found instead."""
    d = cfg.data
    candidates = ([Path(run_dir) / info["data_root"]] if info.get("data_root") else []) + [Path(d.root)]
    wrong, missing, seen = [], [], set()
    for root in candidates:
        if root.resolve() in seen:  # the recorded path and data.root may name one folder
            continue
        seen.add(root.resolve())
        try:
            found = dataset_id(root, list_objects(root, d.categories, d.train_split))
        except InputError as exc:
            missing.append(exc)
            continue
        if found == info.get("dataset_id"):
            return root
        wrong.append(f"{root} holds {found}")
    if wrong:
        raise InputError(f"the batch-norm statistics must be recomputed on the run's training data set "
                         f"{info.get('dataset_id')}, but {'; '.join(wrong)}", candidates[0])
    raise InputError(f"{_NEEDED}: {missing[0].message}", missing[0].path)


def training_batches(cfg, count: int, device: torch.device | str = "cpu", root: Path | None = None) -> Iterator[Batch]:
    """``count`` batches of ``cfg.train.batch_size`` objects of the run's training split
    (``cfg``: its :class:`recon.config.ExperimentConfig`), drawn as its trainer draws them: random
    objects, ``data.num_views`` views and ``data.num_points`` points each, colour jitter; seeded by
    ``train.seed`` (see :data:`BATCH_NORM_STREAM`; the same batches on every call).

    ``root``: the data set (default ``data.root``; :func:`training_data_root` finds and checks it).
    Raises InputError when the run's training data set is gone.
    """
    d = cfg.data
    root = Path(d.root) if root is None else root
    try:
        records = list_objects(root, d.categories, d.train_split)
    except InputError as exc:
        raise InputError(f"{_NEEDED}: {exc.message}", root) from None
    dataset = OccupancyDataset(records, d)
    size = min(cfg.train.batch_size, len(dataset))
    rng = np.random.default_rng([cfg.train.seed, 0, BATCH_NORM_STREAM])
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.train.seed * 1_000_003 + BATCH_NORM_STREAM)
        for _ in range(count):
            batch = training_batch(dataset, rng.choice(len(dataset), size=size, replace=False), rng, d.color_jitter)
            batch = {k: v.to(device) for k, v in batch.items()}
            yield batch["inputs"], batch["inputs.camera_mat"], batch["inputs.world_mat"], batch["points"]


def recompute_and_save(model: nn.Module, cfg, count: int, path: Path, device: torch.device | str = "cpu",
                       run: tuple[Path, dict] | None = None) -> Path | None:
    """Recompute ``model``'s batch-norm statistics over ``count`` :func:`training_batches` of its
    run config ``cfg`` (in place) and write them to ``path`` (for worker processes, atomically).
    ``run``: (run folder, :func:`recon.runs.load_model`'s info), to find and check the training
    data (:func:`training_data_root`); without it ``data.root`` is used as it is.
    Returns ``path``, or None for a model without batch norms (nothing to do)."""
    if not batch_norms(model):
        return None
    root = training_data_root(cfg, run[1], run[0]) if run is not None else Path(cfg.data.root)
    n = recompute_batch_norm(model, training_batches(cfg, count, device, root))
    logger.info("%s: batch-norm statistics recomputed over %d training batches of %s%s", cfg.model.name, n, root,
                f" (data set {run[1].get('dataset_id')}, the run's)" if run is not None else "")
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
