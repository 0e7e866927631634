"""The reprojection score: how well a mesh explains posed views, without any ground truth.

Per view, the mesh is cast at the pixel centres (:meth:`render.inverse.diffrender.DiffRenderer.cast`, the
same sampling as the data sets' masks and depth) and compared with the evidence:

* ``mask_iou``: |rendered ∩ observed| / |rendered ∪ observed| of the binary masks (observed
  coverage > 0.5); 1 when both are empty;
* ``depth_mae``: mean |z_rendered - z_observed| over the pixels where both have depth
  (normalized units), NaN without depth or without such pixels.

The score of a mesh is the mean over views (depth over the views that have it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from render.inverse.observations import ObservedViews


@dataclass(frozen=True)
class ViewScore:
    """The score of one view."""

    name: str
    """The view's name (its file)."""
    mask_iou: float
    """Mask IoU at the pixel centres."""
    depth_mae: float
    """Mean absolute z-depth error where both have depth (NaN: none)."""


@dataclass(frozen=True)
class Score:
    """The reprojection score of a mesh over N views."""

    views: tuple[ViewScore, ...]
    """Per view."""

    @property
    def mask_iou(self) -> float:
        """Mean mask IoU over the views."""
        return float(np.mean([v.mask_iou for v in self.views])) if self.views else float("nan")

    @property
    def depth_mae(self) -> float:
        """Mean depth error over the views that have depth (NaN: none)."""
        values = [v.depth_mae for v in self.views if not math.isnan(v.depth_mae)]
        return float(np.mean(values)) if values else float("nan")

    def better_than(self, other: "Score", depth_weight: float = 1.0) -> bool:
        """Whether this score is strictly better: higher mask IoU minus ``depth_weight`` × depth MAE."""
        return self.objective(depth_weight) > other.objective(depth_weight)

    def objective(self, depth_weight: float = 1.0) -> float:
        """One number to compare scores by: mask IoU − ``depth_weight`` × depth MAE (when there is depth)."""
        depth = self.depth_mae
        return self.mask_iou - (0.0 if math.isnan(depth) else depth_weight * depth)

    def as_dict(self) -> dict:
        return {
            "mask_iou": self.mask_iou, "depth_mae": _json_float(self.depth_mae),
            "views": [{"name": v.name, "mask_iou": v.mask_iou, "depth_mae": _json_float(v.depth_mae)} for v in self.views],
        }


def format_value(x: float | None, digits: int = 4) -> str:
    """A score value for a table: ``digits`` decimals, "—" for none (no depth)."""
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def score_table(score: Score) -> str:
    """The per-view scores and their mean as a plain-text table (what ``3d43d score`` prints)."""
    rows = [f"{'view':<16} {'mask IoU':>9} {'depth MAE':>10}"]
    rows += [f"{v.name:<16} {v.mask_iou:>9.4f} {format_value(v.depth_mae):>10}" for v in score.views]
    rows.append(f"{'mean':<16} {score.mask_iou:>9.4f} {format_value(score.depth_mae):>10}")
    return "\n".join(rows)


def _json_float(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def compare_view(mask: np.ndarray, depth: np.ndarray, observed_mask: np.ndarray,
                 observed_depth: np.ndarray | None, name: str = "") -> ViewScore:
    """The score of one rendered view (mask (H, W) bool, depth (H, W)) against the observed one."""
    seen = observed_mask > 0.5
    union = np.logical_or(mask, seen).sum()
    iou = 1.0 if union == 0 else float(np.logical_and(mask, seen).sum() / union)
    mae = float("nan")
    if observed_depth is not None:
        both = mask & (observed_depth > 0)
        if both.any():
            mae = float(np.abs(depth[both] - observed_depth[both]).mean())
    return ViewScore(name=name, mask_iou=iou, depth_mae=mae)


def score_mesh(renderer, vertices: np.ndarray, faces: np.ndarray, views: ObservedViews) -> Score:
    """The reprojection score of the mesh (vertices (V, 3), faces (F, 3)) on ``views``.

    ``renderer``: a :class:`render.inverse.diffrender.DiffRenderer` (reused across objects).
    """
    if len(faces) == 0:
        empty = np.zeros(views.masks.shape[1:], bool)
        return Score(tuple(compare_view(empty, np.zeros(empty.shape, np.float32), views.masks[k],
                                        None if views.depth is None else views.depth[k], views.names[k])
                           for k in range(len(views))))
    renderer.set_mesh(vertices, faces)
    renderer.set_views(views.K, views.T, views.size)
    return score_current(renderer, views)


def score_current(renderer, views: ObservedViews) -> Score:
    """The score of the mesh and views already in ``renderer`` (after ``set_mesh`` / ``set_views``)."""
    out = []
    for k in range(len(views)):
        mask, depth = renderer.cast(k)
        out.append(compare_view(mask, depth, views.masks[k], None if views.depth is None else views.depth[k],
                                views.names[k]))
    return Score(tuple(out))
