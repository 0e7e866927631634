"""Differentiable rendering inside the evaluation: reprojection scores and "<model> + refine" columns.

For every prediction :func:`recon.evaluate.evaluate_object` makes, this module

* **scores** the predicted mesh against the input views it was predicted from (the chosen views'
  ``mask/`` and ``depth/`` files, with the cameras the model was given): the columns
  ``reproj_iou`` and ``reproj_depth`` (:mod:`render.inverse.score`), no ground truth involved;
* **refines** it (:mod:`render.inverse.refine`) on exactly those views for each configured variant and
  adds a row per variant, labelled ``<run>+refine-<variant>`` (:func:`recon.records.refined_label`),
  with OccNet's metrics of the refined mesh, its reprojection score, and what the guard decided
  (:class:`recon.records.RefineOutcome`).

Variants (``[evaluation.refine] variants``) are the evidence names of
:mod:`render.inverse.evidence`, each read of exactly the model's input views:

* ``rgb``: the images only (masks derived from them, the photometric term);
* ``sil``: the exact silhouettes (``mask/``);
* ``sil+depth``: silhouettes and the exact depth (RGB-D inputs);
* ``sil+depth-noisy``: silhouettes and the depth with the sensor noise model, seeded by the
  object like the view choice;
* any of them with ``+poses``: correcting the input cameras too (view 0 is the reference frame);
  with ``camera noise`` regimes (``all+noise:DEG:FRACTION``) the rows report the cameras' rotation
  error before and after.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from core.errors import InputError
from recon.metrics import REPROJECTION_COLUMNS, MeshMetrics, PoseErrors, pose_errors
from recon.records import EvaluationRow, RefineOutcome, Status, refined_label
from render.inverse.evidence import Evidence, configure
from render.inverse.refine import RefineConfig

logger = logging.getLogger(__name__)

@dataclass(frozen=True)
class RefineEvaluation:
    """Refinement of every prediction during evaluation (``[evaluation.refine]``)."""

    variants: tuple[str, ...] = ()
    """Refinement variants, each a column "<model>+refine-<variant>": rgb, sil, sil+depth,
    sil+depth-noisy, each optionally +poses (render/inverse/evidence.py); empty: no refinement."""
    settings: RefineConfig = field(default_factory=RefineConfig)
    """The refinement's settings (its use_depth, poses.enabled and photometric.enabled are set by each variant)."""
    views: tuple[int, ...] = ()
    """The input-view counts (of ``evaluation.views``) whose predictions are refined; empty: every one.
    The demo refines only its 5-view predictions, to stay short."""

    def __post_init__(self) -> None:
        if any(v < 1 for v in self.views):
            raise InputError(f"refine.views must be view counts >= 1, got {list(self.views)}")
        for name in self.variants:
            try:
                Evidence.parse(name)
            except InputError as exc:
                raise InputError(f"refinement variant: {exc.message}") from None
        if len(set(self.variants)) != len(self.variants):
            raise InputError("refine.variants lists a variant twice")


def variant_config(settings: RefineConfig, variant: str) -> RefineConfig:
    """``settings`` with the depth, pose and photometric switches of ``variant``."""
    return configure(settings, Evidence.parse(variant))


class Scorer:
    """One differentiable renderer for a whole evaluation (made on first use, reused per object)."""

    def __init__(self, variant: str = ""):
        self._variant = variant
        self._renderer = None
        self.unavailable: str | None = None

    @property
    def renderer(self):
        if self._renderer is None and self.unavailable is None:
            from render.inverse.diffrender import DiffRenderer

            try:
                self._renderer = DiffRenderer(self._variant)
            except InputError as exc:
                self.unavailable = exc.message
                logger.warning("reprojection scores and refinement are off: %s", exc.message)
        return self._renderer


def observed_views(object_dir: Path, view_ids: list[int], T: np.ndarray, variant: str | None = None, seed: int = 0):
    """The chosen views with the cameras ``T`` the model was given, read as ``variant`` says (None:
    the exact masks and depth, what reprojection scores compare with); ``seed``: of the depth noise."""
    from render.inverse.observations import read_object_views

    evidence = None if variant is None else Evidence.parse(variant)
    return read_object_views(object_dir, view_ids, evidence=evidence, seed=seed).with_cameras(T)


def reprojection_columns(scorer: Scorer, mesh, views) -> dict[str, float]:
    """``reproj_iou`` / ``reproj_depth`` of a predicted trimesh (None: failed) on ``views``."""
    from render.inverse.score import score_mesh

    renderer = scorer.renderer
    if renderer is None or views is None:
        return dict.fromkeys(REPROJECTION_COLUMNS, float("nan"))
    vertices = np.zeros((0, 3)) if mesh is None else np.asarray(mesh.vertices)
    faces = np.zeros((0, 3), np.int64) if mesh is None else np.asarray(mesh.faces)
    score = score_mesh(renderer, vertices, faces, views)
    return {"reproj_iou": score.mask_iou, "reproj_depth": score.depth_mae}


#: The input views of one prediction as a refinement variant reads them (None: there are none).
ViewsOf = Callable[[str], Any]


def refine_rows(scorer: Scorer, base: EvaluationRow, mesh, views_of: ViewsOf, T_true: np.ndarray | None,
                config: RefineEvaluation, evaluate: Callable[[Any], MeshMetrics],
                surface_points: np.ndarray | None = None) -> list[tuple[EvaluationRow, Any]]:
    """One (row, refined trimesh or None) per variant of ``config``; ``views_of(variant)`` reads the
    prediction's input views as the variant says, ``evaluate(mesh)`` gives OccNet's metrics of a mesh
    (:func:`recon.metrics.evaluate_mesh` against the ground truth); none for a view count that
    ``config.views`` leaves out."""
    if config.views and base.cell.views not in config.views:
        return []
    return [refine_row(scorer, base, mesh, views_of, T_true, config.settings, variant, evaluate, surface_points)
            for variant in config.variants]


def refine_row(scorer: Scorer, base: EvaluationRow, mesh, views_of: ViewsOf, T_true: np.ndarray | None,
               settings: RefineConfig, variant: str, evaluate: Callable[[Any], MeshMetrics],
               surface_points: np.ndarray | None = None) -> tuple[EvaluationRow, Any]:
    """The row of one refinement variant of ``base``'s prediction ``mesh`` on its input views
    (``views_of(variant)``); a variant whose evidence cannot be read is a row that says why.

    Pose variants record their cameras' errors against ``T_true`` (V, 3, 4), the pixel error with
    the ground-truth ``surface_points`` (N, 3) projected through ``views.K``."""
    import trimesh

    from render.inverse.refine import refine_mesh

    label = refined_label(base.run, variant)
    status, reason = base.status, base.reason
    accepted, why = False, ""
    reprojection = {"reproj_iou": base.reproj_iou, "reproj_depth": base.reproj_depth}
    pose_refined: PoseErrors | None = None
    refined = mesh
    start = time.perf_counter()
    if scorer.renderer is None:
        status, reason = Status.FAILED, f"no refinement: {scorer.unavailable}"
    elif mesh is None or len(mesh.faces) == 0:
        why = "nothing to refine (empty or failed prediction)"
    else:
        try:
            views = views_of(variant)
            if views is None:
                raise InputError("no input views to refine against")
            result = refine_mesh(mesh.vertices, mesh.faces, views, variant_config(settings, variant),
                                 renderer=scorer.renderer)
            refined = trimesh.Trimesh(result.vertices, result.faces, vertex_colors=result.colors, process=False)
            kept = result.after if result.accepted else result.before
            accepted, why = result.accepted, result.reason
            reprojection = {"reproj_iou": kept.mask_iou, "reproj_depth": kept.depth_mae}
            if T_true is not None and Evidence.parse(variant).poses:  # pose variants, noisy or exact cameras
                pose_refined = pose_errors(result.T, T_true, views.K, surface_points)
        except (InputError, RuntimeError, ValueError) as exc:
            logger.warning("%s: refinement failed: %s", label, exc)
            why = f"failed: {str(exc).splitlines()[0]}"
    seconds = round(time.perf_counter() - start, 3)
    start = time.perf_counter()
    metrics = evaluate(refined)
    row = dataclasses.replace(
        base, run=label, status=status, reason=reason, metrics=metrics,
        faces=0 if refined is None else len(refined.faces), **reprojection,
        refine=RefineOutcome(accepted, why, seconds), pose_refined=pose_refined,
        metrics_s=round(time.perf_counter() - start, 4),  # the refined mesh's, not the base's
    )
    return row, refined


def spearman(x: list[float], y: list[float]) -> float:
    """Spearman rank correlation of paired values (NaN pairs dropped; NaN with fewer than 3 pairs)."""
    pairs = [(a, b) for a, b in zip(x, y) if not (math.isnan(a) or math.isnan(b))]
    if len(pairs) < 3:
        return float("nan")
    from scipy.stats import spearmanr

    value = spearmanr([p[0] for p in pairs], [p[1] for p in pairs]).statistic
    return float(value) if value == value else float("nan")
