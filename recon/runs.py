"""Run folders: resolved config, checkpoints and metrics of one training run; loading a model.

Layout of ``runs/NAME/``::

    config.toml            the resolved ExperimentConfig (every field)
    metrics.jsonl          one JSON object per line: {"step", "split": "train"|"val", ...}
    checkpoints/last.pt    latest state (model, optimizer, step, config, data-set id, best IoU)
    checkpoints/best.pt    the state with the best validation IoU so far
    summary.json           written at the end of training
    tensorboard/           only when the tensorboard package is installed

Checkpoints hold only tensors and plain values and are read with ``weights_only=True``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import tomli_w
import torch
import torch.nn as nn

from core.atomic import atomic_path, write_text
from core.configs import load_toml, to_dict
from core.errors import InputError
from recon.config import ExperimentConfig, config_from_dict
from recon.models import build_model

CHECKPOINTS = ("best", "last")


def config_path(run_dir: Path) -> Path:
    return Path(run_dir) / "config.toml"


def checkpoint_path(run_dir: Path, which: str) -> Path:
    if which not in CHECKPOINTS:
        raise InputError(f"checkpoint must be one of {', '.join(CHECKPOINTS)}, got {which!r}")
    return Path(run_dir) / "checkpoints" / f"{which}.pt"


def metrics_path(run_dir: Path) -> Path:
    return Path(run_dir) / "metrics.jsonl"


def save_config(run_dir: Path, cfg: ExperimentConfig) -> None:
    write_text(config_path(run_dir), tomli_w.dumps(to_dict(cfg)))


def read_config(run_dir: Path) -> ExperimentConfig:
    return config_from_dict(load_toml(config_path(run_dir)))


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Atomically ``torch.save`` a dict of tensors / state dicts / plain values."""
    with atomic_path(path, suffix=".pt") as tmp:
        torch.save(state, tmp)


def read_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint written by :func:`save_checkpoint`, read with ``weights_only=True``."""
    if not path.is_file():
        raise InputError("no such checkpoint", path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - truncated file, foreign pickle
        kind = "a truncated or corrupt file" if isinstance(exc, (EOFError, RuntimeError)) and "weights" not in str(exc) \
            else "it holds objects other than tensors, or is not a torch file"
        raise InputError(f"not a checkpoint written by 3d43d ({kind}); it was not loaded (read with "
                         "weights_only=True, which never runs code from the file)", path) from None
    missing = [k for k in ("model", "step", "config", "dataset_id") if k not in state]
    if missing:
        raise InputError(f"checkpoint lacks {missing}", path)
    return state


def checkpoint_config(state: dict[str, Any], path: Path) -> ExperimentConfig:
    try:
        return config_from_dict(json.loads(state["config"]))
    except InputError as exc:
        raise InputError(f"incompatible checkpoint config: {exc.message}", path) from None


def model_from_state(cfg: ExperimentConfig, state: dict[str, Any], path: Path) -> nn.Module:
    """Build the model of ``cfg`` (without re-reading encoder weights) and load ``state['model']``."""
    model = build_model(dataclasses.replace(cfg.model, encoder_weights=""))
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise InputError(f"checkpoint does not fit model {cfg.model.name!r}: {first}", path) from None
    return model


def load_model(run_dir: str | Path, which: str = "best", device: str | torch.device = "cpu"):
    """The trained model of a run, in eval mode.

    Returns ``(model, config, info)``; ``info`` has ``dataset_id``, ``step``, ``image_size`` (the
    square input size the model expects), ``model`` (its name), ``categories``, ``best_iou``,
    ``best_step``, ``train_views`` and ``checkpoint`` (the file).
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError("no such run folder", run_dir)
    path = checkpoint_path(run_dir, which)
    state = read_checkpoint(path)
    cfg = checkpoint_config(state, path)
    model = model_from_state(cfg, state, path).to(device).eval()
    info = {
        "dataset_id": state["dataset_id"],
        "step": int(state["step"]),
        "image_size": cfg.data.image_size,
        "model": cfg.model.name,
        "categories": list(state.get("categories", cfg.data.categories)),
        "best_iou": float(state.get("best_iou", float("nan"))),
        "best_step": int(state.get("best_step", -1)),
        "train_views": cfg.data.num_views,
        "checkpoint": str(path),
    }
    return model, cfg, info
