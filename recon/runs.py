"""Run folders: resolved config, checkpoints and metrics of one training run; loading a model.

Layout of ``runs/NAME/``::

    config.toml            the resolved ExperimentConfig (every field)
    metrics.jsonl          one JSON object per line: {"step", "split": "train"|"val", ...}
    checkpoints/last.pt    latest state (model, optimizer, step, config, data-set id, best IoU,
                           total steps, the data set's path relative to the run folder)
    checkpoints/best.pt    the state with the best validation IoU so far
    summary.json           written at the end of training (removed while a session trains)
    tensorboard/           only when the tensorboard package is installed
    .3d43d.lock            held by the training that writes into the folder (core.atomic.output_lock)

Checkpoints hold only tensors and plain values and are read with ``weights_only=True``.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import logging
from pathlib import Path
from typing import Any

import tomli_w
import torch
import torch.nn as nn

from core.atomic import atomic_path, write_text
from core.configs import load_toml, to_dict
from core.errors import InputError
from recon.config import ADDED_DEFAULTS, ExperimentConfig, config_from_dict
from recon.models import build_model

log = logging.getLogger(__name__)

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
    """Atomically ``torch.save`` a dict of tensors / state dicts / plain values.

    A write that fails (a full disk: torch's ``PytorchStreamWriter failed writing file``, or an
    OSError) is an InputError naming the file; the previous checkpoint at ``path`` is untouched,
    as the new one is written under a temporary name."""
    try:
        with atomic_path(path, suffix=".pt") as tmp:
            torch.save(state, tmp)
    except OSError as exc:
        reason = "the disk is full" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        raise InputError(f"cannot write the checkpoint: {reason}; {_kept(path)}", path) from None
    except RuntimeError as exc:
        if "PytorchStreamWriter" not in str(exc) and "inline_container" not in str(exc):
            raise
        raise InputError(f"cannot write the checkpoint, most likely the disk is full (torch: "
                         f"{_torch_reason(exc)}); {_kept(path)}", path) from None


def _kept(path: Path) -> str:
    return "the previous checkpoint is kept" if path.is_file() else "no earlier checkpoint was written"


def _torch_reason(exc: RuntimeError) -> str:
    """The readable part of a torch writer error (its first line without the enforce location)."""
    first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return first.split("] ", 1)[-1].strip(" .") or first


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
    """The training config a checkpoint records. Keys it lacks (written by older code) take
    today's defaults, said once per checkpoint; a config that is not a JSON table is an InputError."""
    try:
        data = json.loads(state["config"])
    except (TypeError, ValueError):
        data = None
    if not isinstance(data, dict):
        raise InputError("corrupt checkpoint: its 'config' is not a JSON table of settings", path)
    try:
        cfg = config_from_dict(data)
    except InputError as exc:
        raise InputError(f"incompatible checkpoint config: {exc.message}", path) from None
    _note_defaults(path, cfg, _absent_keys(to_dict(ExperimentConfig()), data))
    return cfg


def _absent_keys(defaults: dict[str, Any], data: dict[str, Any], prefix: str = "") -> list[str]:
    """Dotted keys of ``defaults`` (a config as a dict) that ``data`` lacks."""
    absent = []
    for key, value in defaults.items():
        if key not in data:
            absent.append(prefix + key)
        elif isinstance(value, dict) and isinstance(data[key], dict):
            absent += _absent_keys(value, data[key], f"{prefix}{key}.")
    return absent


#: (checkpoint, note) pairs said in this process: each provenance note once.
_SAID: set[tuple[str, str]] = set()


def _say_once(path: Path, note: str) -> None:
    key = (str(Path(path).resolve()), note)
    if key not in _SAID:
        _SAID.add(key)
        log.warning("%s: %s", path, note)


def _note_defaults(path: Path, cfg: ExperimentConfig, absent: list[str]) -> None:
    """Say which settings a checkpoint's config lacked and took today's defaults for (those of
    :data:`recon.config.ADDED_DEFAULTS` are left out: their defaults are what older code did)."""
    absent = [k for k in absent if k not in ADDED_DEFAULTS]
    if absent:
        from recon.train import flatten  # recon.train imports this module

        flat = flatten(cfg)
        filled = ", ".join(f"{k} = {flat[k]!r}" if k in flat else k for k in absent)
        _say_once(path, f"its config has no {', '.join(absent)} (written by older code): today's defaults "
                        f"are used ({filled})")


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
    ``best_step``, ``train_views``, ``checkpoint`` (the file) and ``data_root`` (the training data
    set relative to the run folder, as the trainer recorded it; None for older checkpoints).

    Provenance: a checkpoint whose model is not the one the run's ``config.toml`` names is an
    InputError (:func:`check_run_config`); a run whose training did not finish
    (:func:`note_unfinished`) and settings an older checkpoint lacks (:func:`checkpoint_config`)
    are warnings, said once.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError("no such run folder", run_dir)
    path = checkpoint_path(run_dir, which)
    state = read_checkpoint(path)
    cfg = checkpoint_config(state, path)
    check_run_config(run_dir, cfg, path)
    model = model_from_state(cfg, state, path).to(device).eval()
    note_unfinished(run_dir, state, path)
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
        "data_root": state.get("data_root"),
    }
    return model, cfg, info


def check_run_config(run_dir: Path, cfg: ExperimentConfig, path: Path) -> None:
    """InputError when the run's ``config.toml`` names another model than checkpoint ``path``
    (two trainings went into one folder): the checkpoint would be evaluated under a wrong label."""
    if not config_path(run_dir).is_file():
        return
    recorded = read_config(run_dir).model
    if recorded != cfg.model:
        if recorded.name != cfg.model.name:
            what = f"is of model {cfg.model.name!r} but the run's config.toml says {recorded.name!r}"
        else:
            differ = [f.name for f in dataclasses.fields(recorded) if getattr(recorded, f.name) != getattr(cfg.model, f.name)]
            what = f"and the run's config.toml differ in model.{', model.'.join(differ)}"
        raise InputError(f"the checkpoint {what}: two trainings went into this folder (train again into a new one)", path)


def note_unfinished(run_dir: Path, state: dict[str, Any], path: Path) -> None:
    """Warn (once) when the run's training did not finish: no ``summary.json`` (the trainer
    removes it when a session starts and writes it at the end), or one older than the checkpoint."""
    summary = Path(run_dir) / "summary.json"
    try:
        finished = int(json.loads(summary.read_text())["steps"]) if summary.is_file() else None
    except (ValueError, KeyError, TypeError, OSError):
        finished = None
    step = int(state["step"])
    if finished is not None and finished >= step:
        return
    total = state.get("total_steps")
    of = f" of {int(total)}" if total else ""
    _say_once(path, f"the training of this run did not finish (this checkpoint is of step {step}{of}, and "
                    f"{'summary.json is older' if finished is not None else 'there is no summary.json'}): "
                    f"these are results of an interrupted run; resume it with 3d43d train --out {run_dir} --resume")
