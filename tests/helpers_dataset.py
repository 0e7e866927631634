"""Shared helpers of the data-set tests: a tiny procedural data set built in a temporary folder.

Other tests reuse it::

    from helpers_dataset import make_tiny_dataset
    cfg, summary = make_tiny_dataset(tmp_path / "data", categories=("chair", "lamp"), per_category=2)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from core.configs import apply_overrides
from pipelines.dataset import DatasetConfig, make_dataset
from render.groundtruth import GroundTruthConfig
from render.renderer import RenderSettings
from render.viewpoints import ViewpointConfig


def tiny_config(categories: tuple[str, ...] = ("chair", "lamp"), per_category: int = 2, views: int = 3,
                res: int = 32, **overrides: Any) -> DatasetConfig:
    """A fast DatasetConfig: few views, small images, 2 spp, 4k ground-truth points per file.

    ``overrides``: DatasetConfig fields, or dotted keys (``**{"render.views.kind": "r2n2"}``)."""
    cfg = DatasetConfig(
        categories=tuple(categories), per_category=per_category,
        render=RenderSettings(width=res, height=res, spp=2, views=ViewpointConfig(kind="sphere", count=views, distance=2.2)),
        ground_truth=GroundTruthConfig(n_uniform=4096, n_training=4096, n_pointcloud=4096),
    )
    return apply_overrides(cfg, overrides)


def make_tiny_dataset(root: str | Path, categories: tuple[str, ...] = ("chair", "lamp"), per_category: int = 2,
                      views: int = 3, res: int = 32, workers: int = 1, **overrides: Any) -> tuple[DatasetConfig, dict]:
    """Build a tiny procedural data set at ``root``; returns its config and make_dataset's summary."""
    cfg = tiny_config(categories, per_category, views, res, **overrides)
    return cfg, make_dataset(cfg, root, workers=workers, progress=False)
