"""OccNet's mesh metrics (Mescheder et al. 2019, ``im2mesh/eval.py``) and the F-score.

All lengths are in normalized object units (the object fits the unit cube, conventions.md).

* **IoU** on the uniform points of ``points.npz``: predicted occupancy = inside the predicted
  mesh by the generalized winding number (``w > 0.5``, as ``render/groundtruth.py``).
* **Accuracy** = mean distance from points sampled on the prediction to the nearest ground-truth
  surface point; **completeness** = the other way; **Chamfer-L1** = ½ (accuracy + completeness);
  **Chamfer-L2** = ½ (mean squared accuracy + mean squared completeness). Nearest neighbours by a
  tree with oriented leaf bounds (:mod:`recon.nearest`, exact; :func:`nearest_neighbors`).
* **Normal consistency** = ½ (mean |n_pred · n_gt(nn)| + mean |n_gt · n_pred(nn)|), unit normals.
* **F-score@τ** (Tatarchenko et al. 2019, as ConvONet): precision = share of predicted points
  within τ of the ground truth, recall = share of ground-truth points within τ of the prediction,
  F = 2PR / (P + R) (0 when P + R = 0).
* An empty prediction gets im2mesh's worst case: accuracy = completeness = √3 (the diagonal of
  the unit cube), squared ones 3, normal consistency -1, IoU 0, F-score 0.

Tables report Chamfer-L1 in OccNet's unit, one tenth of the object's largest bounding-box edge;
for normalized objects that is ``CHAMFER_L1_TABLE_SCALE * chamfer_l1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from core.checks import check_shape
from core.errors import InputError
from recon import nearest
from recon.nearest import SurfaceTree, surface_tree
from render.cameras import camera_center, project
from render.groundtruth import occupancy, read_points
from render.groundtruth import sample_surface as sample_mesh_surface
from render.inverse.poses import centre_error, rotation_error_deg

#: Chamfer-L1 in OccNet's table unit (1/10 of the max bounding-box edge = 0.1 normalized units)
CHAMFER_L1_TABLE_SCALE = 10.0

#: How :func:`nearest_neighbors_scipy` (the metrics' nearest neighbours up to issue 42, kept as the
#: reference of identical values) builds its scipy KD-trees: sliding-midpoint splits
#: (``balanced_tree=False``) and boxes that are not shrunk to their points (``compact_nodes=False``).
#: Same answers as scipy's default (median splits, compact boxes), but robust to the case that
#: dominates a study's evaluation: ground-truth points queried against the surface of a blob
#: that encloses them (a poor prediction), where many predicted points are almost equidistant from
#: each query. There scipy's default was ~2.4x slower on OccNet's CPU-scale predictions and 4-7x on a
#: sphere around an object (``benchmarks/bench_extraction.py``, measured beside a running study).
KDTREE_OPTIONS: dict[str, bool] = {"balanced_tree": False, "compact_nodes": False}

#: im2mesh's EMPTY_PCL_DICT / EMPTY_PCL_DICT_NORMALS, and IoU 0, for an empty prediction
WORST_DISTANCE = math.sqrt(3.0)
WORST_SQUARED_DISTANCE = 3.0
WORST_NORMAL_CONSISTENCY = -1.0


@dataclass(frozen=True)
class MetricsConfig:
    n_surface_points: int = 100_000
    """Points sampled on the predicted mesh for Chamfer, normals and F-score (OccNet: 100k)."""
    fscore_thresholds: tuple[float, ...] = (0.01, 0.015, 0.02)
    """F-score distance thresholds, in normalized units (0.01 = 1% of the unit cube). The first is
    *the* F-score (the ``fscore`` column of every row, the tables and the study reports)."""
    seed: int = 0
    """Seed of the surface sampling on the predicted mesh."""


@dataclass
class MeshMetrics:
    iou: float
    """Volumetric IoU on the uniform points."""
    chamfer_l1: float
    """½ (accuracy + completeness), normalized units."""
    chamfer_l2: float
    """½ (accuracy² + completeness²) means, normalized units squared."""
    accuracy: float
    """Mean distance prediction -> ground truth."""
    completeness: float
    """Mean distance ground truth -> prediction."""
    normal_consistency: float
    """½ (mean |n_pred · n_gt| both ways)."""
    fscore: dict[float, float] = field(default_factory=dict)
    """F-score per threshold, in the order of ``MetricsConfig.fscore_thresholds`` (the first is the headline)."""
    empty: bool = field(default=False, compare=False)
    """True when the prediction had no faces and worst-case values were used (not compared: a
    row's status says it, :class:`recon.records.EvaluationRow`)."""

    def as_row(self) -> dict[str, float]:
        """Flat columns for a CSV row (F-scores as ``fscore@<τ>``, and ``fscore``: the first threshold's)."""
        row: dict[str, float] = {column: getattr(self, column) for column in MESH_METRIC_COLUMNS}
        row.update({fscore_column(t): v for t, v in self.fscore.items()})
        if self.fscore:
            row[HEADLINE_FSCORE] = next(iter(self.fscore.values()))
        row["empty"] = float(self.empty)
        return row


#: Column of the headline F-score: the one at the first of ``MetricsConfig.fscore_thresholds``.
HEADLINE_FSCORE = "fscore"

# The metric columns of a per-object evaluation row, listed once (evaluation, study records and
# tables read these names):
#: OccNet's mesh metrics (the fields of :class:`MeshMetrics`), before the F-scores
MESH_METRIC_COLUMNS = ("iou", "chamfer_l1", "chamfer_l2", "accuracy", "completeness", "normal_consistency")
#: how well a prediction explains its input views (:mod:`recon.refinement`; NaN where not computed)
REPROJECTION_COLUMNS = ("reproj_iou", "reproj_depth")
#: errors of the given camera poses against the true ones, means over the views: rotation (degrees),
#: camera-centre distance as a fraction of the centre's distance to the origin (the noise regimes'
#: FRACTION) and the reprojection error in pixels of the input views (ground-truth surface points
#: projected with the given and with the true camera); before (noisy-pose regimes) and after pose
#: refinement (every regime)
POSE_COLUMNS = ("pose_error_deg", "centre_error", "pose_error_px",
                "pose_error_after_deg", "centre_error_after", "pose_error_px_after")

#: ground-truth surface points the pixel reprojection error projects (an even subset of them)
POSE_ERROR_POINTS = 2000

#: seconds one object took in its evaluation worker, wall clock under whatever else ran: the
#: prediction (with mesh extraction), the metrics, one refinement (refined rows only)
TIMING_COLUMNS = ("predict_s", "metrics_s", "refine_s")


@dataclass(frozen=True)
class PoseErrors:
    """Errors of cameras against the true ones, means over the views (:func:`pose_errors`)."""

    rotation_deg: float
    """Angle of the relative rotation (degrees)."""
    centre: float
    """Camera-centre distance as a fraction of the true centre's distance to the origin."""
    pixels: float
    """Mean distance (pixels) between surface points projected with the cameras and with the true
    ones; NaN without points."""

    def columns(self, suffix: str = "") -> dict[str, float]:
        """The :data:`POSE_COLUMNS` entries, ``suffix`` ``""`` (as given) or ``"_after"``."""
        return {f"pose_error{suffix}_deg": self.rotation_deg, f"centre_error{suffix}": self.centre,
                f"pose_error_px{suffix}": self.pixels}


def pose_errors(T_given, T_true, K=None, points=None) -> PoseErrors:
    """Errors of the cameras ``T_given`` (V, 3, 4) against ``T_true`` (V, 3, 4).

    Rotation and centre errors are independent of the object; the pixel error projects ``points``
    (N, 3) (ground-truth surface samples, normalized frame) with intrinsics ``K`` (V, 3, 3). It is
    the one that says how well the cameras explain the images: a turn of the camera about the
    object together with a sideways move changes the image of a small object far less than either
    alone (weak perspective), so two cameras degrees apart can agree to a fraction of a pixel.
    """
    T_given, T_true = np.asarray(T_given, np.float64), np.asarray(T_true, np.float64)
    if T_given.shape != T_true.shape or T_given.ndim != 3 or T_given.shape[1:] != (3, 4):
        raise ValueError(f"pose_errors: expected two (V, 3, 4) camera arrays of one shape, got {T_given.shape} and {T_true.shape}")
    rotation = [rotation_error_deg(a, b) for a, b in zip(T_given, T_true)]
    centre = [centre_error(a, b) / float(np.linalg.norm(camera_center(b))) for a, b in zip(T_given, T_true)]
    pixels = float("nan")
    if K is not None and points is not None and len(points):
        K = np.broadcast_to(np.asarray(K, np.float64), (len(T_true), 3, 3))
        points = np.asarray(points, np.float64)
        points = points[np.linspace(0, len(points) - 1, min(len(points), POSE_ERROR_POINTS)).astype(int)]
        pixels = float(np.mean([np.linalg.norm(project(points, k, a)[0] - project(points, k, b)[0], axis=1).mean()
                                for k, a, b in zip(K, T_given, T_true)]))
    return PoseErrors(float(np.mean(rotation)), float(np.mean(centre)), pixels)


def metric_columns(thresholds: tuple[float, ...]) -> tuple[str, ...]:
    """The mesh metric columns for F-score ``thresholds``: :data:`MESH_METRIC_COLUMNS`, the
    headline F-score, then ``fscore@<τ>`` per threshold."""
    return MESH_METRIC_COLUMNS + (HEADLINE_FSCORE,) + tuple(fscore_column(t) for t in thresholds)


def fscore_column(threshold: float) -> str:
    """CSV column name of the F-score at ``threshold`` (``fscore@0.01``)."""
    return f"fscore@{threshold:g}"


@dataclass
class GroundTruth:
    points: np.ndarray
    """(N, 3) float32 uniform points in the padded cube (``points.npz``)."""
    occupancies: np.ndarray
    """(N,) bool occupancy of ``points``."""
    surface_points: np.ndarray
    """(M, 3) float32 surface samples (``pointcloud.npz``)."""
    surface_normals: np.ndarray
    """(M, 3) float32 unit normals of ``surface_points``."""
    _tree: SurfaceTree | None = field(default=None, init=False, repr=False, compare=False)
    """Search tree of ``surface_points``, built on first use (:meth:`surface_tree`) and kept for
    every prediction scored against this ground truth."""

    def surface_tree(self) -> SurfaceTree:
        """The search tree (:func:`recon.nearest.surface_tree`) of ``surface_points``, built once."""
        if self._tree is None:
            self._tree = surface_tree(self.surface_points)
        return self._tree


# ---------------------------------------------------------------------------------------------
# Primitives
# ---------------------------------------------------------------------------------------------


def nearest_neighbors(query_points: np.ndarray, reference: np.ndarray | SurfaceTree) -> tuple[np.ndarray, np.ndarray]:
    """Exact nearest neighbour of each query point (N, 3) in reference (M, 3) -> (dist (N,), idx (N,)).

    ``reference`` may be a tree of :func:`recon.nearest.surface_tree` (built once, queried for many
    predictions). Distances are bit for bit those of :func:`nearest_neighbors_scipy` and of a
    brute-force search (float64, ``sqrt(dx² + dy² + dz²)``); of reference points at exactly the same
    distance (duplicates) either may be returned."""
    query_points = check_shape("query", np.asarray(query_points), "N 3")
    tree = reference if isinstance(reference, SurfaceTree) else surface_tree(reference)
    return nearest.query(tree, query_points)


def nearest_neighbors_scipy(query: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`nearest_neighbors` as it was up to issue 42: a scipy ``cKDTree`` (:data:`KDTREE_OPTIONS`)
    per call, queries in the given order. The reference that the tests and ``bench_metrics.py``
    compare the fast path with."""
    query = check_shape("query", np.asarray(query), "N 3")
    reference = check_shape("reference", np.asarray(reference), "M 3")
    dist, idx = cKDTree(reference, **KDTREE_OPTIONS).query(query, k=1, workers=-1)
    return dist, idx


def nearest_neighbors_brute(
    query: np.ndarray, reference: np.ndarray, chunk: int = 1024
) -> tuple[np.ndarray, np.ndarray]:
    """Brute-force version of :func:`nearest_neighbors` (all pairwise distances, in chunks)."""
    query = check_shape("query", np.asarray(query, np.float64), "N 3")
    reference = check_shape("reference", np.asarray(reference, np.float64), "M 3")
    dist = np.empty(len(query))
    idx = np.empty(len(query), dtype=np.int64)
    for start in range(0, len(query), chunk):
        d2 = ((query[start : start + chunk, None, :] - reference[None]) ** 2).sum(-1)
        best = d2.argmin(axis=1)
        idx[start : start + chunk] = best
        dist[start : start + chunk] = np.sqrt(d2[np.arange(len(best)), best])
    return dist, idx


def unit_vectors(vectors: np.ndarray) -> np.ndarray:
    """Rows of (N, 3) scaled to unit length (zero rows stay zero)."""
    norm = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return vectors / np.where(norm > 0, norm, 1.0)


def mesh_occupancy(mesh: trimesh.Trimesh, points: np.ndarray, spatial: bool = True) -> np.ndarray:
    """Inside test (N,) bool of points (N, 3): the ground truth's own rule
    (:func:`render.groundtruth.occupancy`, generalized winding number > 0.5); ``spatial``: as there."""
    points = check_shape("points", np.asarray(points), "N 3")
    if len(mesh.faces) == 0:
        return np.zeros(len(points), dtype=bool)
    return occupancy(mesh.vertices, mesh.faces, points, spatial=spatial)


def iou(occupancy_pred: np.ndarray, occupancy_gt: np.ndarray) -> float:
    """|pred ∧ gt| / |pred ∨ gt| of two (N,) bool arrays; 1 when both are empty."""
    occupancy_pred, occupancy_gt = np.asarray(occupancy_pred, bool), np.asarray(occupancy_gt, bool)
    if occupancy_pred.shape != occupancy_gt.shape:
        raise ValueError(f"occupancies must have equal shapes, got {occupancy_pred.shape} and {occupancy_gt.shape}")
    union = np.logical_or(occupancy_pred, occupancy_gt).sum()
    if union == 0:
        return 1.0
    return float(np.logical_and(occupancy_pred, occupancy_gt).sum() / union)


def sample_surface(mesh: trimesh.Trimesh, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform surface samples of ``mesh`` -> points (count, 3), unit face normals (count, 3),
    drawn as the ground truth's ``pointcloud.npz`` (:func:`render.groundtruth.sample_surface`)."""
    points, normals = sample_mesh_surface(mesh.vertices, mesh.faces, count, np.random.default_rng(seed))
    return points, unit_vectors(normals)


# ---------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------


def point_cloud_metrics(
    pred_points: np.ndarray,
    pred_normals: np.ndarray,
    gt_points: np.ndarray,
    gt_normals: np.ndarray,
    thresholds: tuple[float, ...] = (0.01, 0.015, 0.02),
    gt_tree: SurfaceTree | None = None,
    reference: bool = False,
) -> dict[str, float]:
    """Accuracy, completeness, Chamfer-L1/L2, normal consistency, F-scores of two oriented clouds.

    Args:
        pred_points, pred_normals: (N, 3) predicted surface samples and normals.
        gt_points, gt_normals: (M, 3) ground-truth samples and normals.
        thresholds: F-score distances.
        gt_tree: search tree of ``gt_points``, when one is at hand (:meth:`GroundTruth.surface_tree`).
        reference: search with :func:`nearest_neighbors_scipy` (the code before issue 42, the
            reference of identical values) instead of :func:`nearest_neighbors`; ``gt_tree`` unused.

    Returns keys ``accuracy, completeness, chamfer_l1, chamfer_l2, normal_consistency`` and
    ``fscore@<τ>``. Normals are normalized here; their sign does not matter.
    """
    check_shape("pred_normals", np.asarray(pred_normals), "N 3")
    check_shape("gt_normals", np.asarray(gt_normals), "M 3")
    if len(pred_points) != len(pred_normals) or len(gt_points) != len(gt_normals):
        raise ValueError("points and normals must have the same length")
    if len(pred_points) == 0 or len(gt_points) == 0:
        raise ValueError("point_cloud_metrics needs non-empty point clouds")
    pred_normals, gt_normals = unit_vectors(pred_normals), unit_vectors(gt_normals)
    if reference:
        dist_acc, idx_acc = nearest_neighbors_scipy(pred_points, gt_points)
        dist_comp, idx_comp = nearest_neighbors_scipy(gt_points, pred_points)
    else:
        dist_acc, idx_acc = nearest_neighbors(pred_points, gt_tree if gt_tree is not None else gt_points)
        dist_comp, idx_comp = nearest_neighbors(gt_points, pred_points)
    normals_acc = np.abs((pred_normals * gt_normals[idx_acc]).sum(-1)).mean()
    normals_comp = np.abs((gt_normals * pred_normals[idx_comp]).sum(-1)).mean()
    out = {
        "accuracy": float(dist_acc.mean()),
        "completeness": float(dist_comp.mean()),
        "chamfer_l1": float(0.5 * (dist_acc.mean() + dist_comp.mean())),
        "chamfer_l2": float(0.5 * ((dist_acc**2).mean() + (dist_comp**2).mean())),
        "normal_consistency": float(0.5 * (normals_acc + normals_comp)),
    }
    for t in thresholds:
        precision, recall = (dist_acc <= t).mean(), (dist_comp <= t).mean()
        out[fscore_column(t)] = float(2 * precision * recall / (precision + recall)) if precision + recall > 0 else 0.0
    return out


def worst_case_metrics(thresholds: tuple[float, ...]) -> MeshMetrics:
    """im2mesh's values for an empty prediction (never drop it from a mean)."""
    return MeshMetrics(
        iou=0.0, chamfer_l1=WORST_DISTANCE, chamfer_l2=WORST_SQUARED_DISTANCE,
        accuracy=WORST_DISTANCE, completeness=WORST_DISTANCE,
        normal_consistency=WORST_NORMAL_CONSISTENCY, fscore={t: 0.0 for t in thresholds}, empty=True,
    )


def evaluate_mesh(mesh: trimesh.Trimesh | None, truth: GroundTruth, config: MetricsConfig | None = None,
                  reference: bool = False) -> MeshMetrics:
    """All OccNet metrics of a predicted mesh (normalized frame) against ``truth``.

    ``mesh`` None or without faces counts as an empty prediction (:func:`worst_case_metrics`).
    The ground truth's KD-tree is built once per ``truth`` (:meth:`GroundTruth.surface_tree`).
    ``reference=True`` runs the code before issue 42 instead (scipy KD-trees built per call, queries
    and winding numbers in the given order): the same values, the baseline of the tests and of
    ``benchmarks/bench_metrics.py``.
    """
    config = config or MetricsConfig()
    if mesh is None or len(mesh.faces) == 0 or not np.isfinite(mesh.vertices).all() or mesh.area <= 0:
        return worst_case_metrics(config.fscore_thresholds)
    occupancy = mesh_occupancy(mesh, truth.points, spatial=not reference)
    points, normals = sample_surface(mesh, config.n_surface_points, seed=config.seed)
    cloud = point_cloud_metrics(points, normals, truth.surface_points, truth.surface_normals, config.fscore_thresholds,
                                gt_tree=None if reference else truth.surface_tree(), reference=reference)
    return MeshMetrics(
        iou=iou(occupancy, truth.occupancies),
        chamfer_l1=cloud["chamfer_l1"], chamfer_l2=cloud["chamfer_l2"],
        accuracy=cloud["accuracy"], completeness=cloud["completeness"],
        normal_consistency=cloud["normal_consistency"],
        fscore={t: cloud[fscore_column(t)] for t in config.fscore_thresholds},
    )


def load_ground_truth(object_dir: str | Path) -> GroundTruth:
    """Read ``points.npz`` (via :func:`render.groundtruth.read_points`) and ``pointcloud.npz`` of an object."""
    object_dir = Path(object_dir)
    uniform = read_points(object_dir / "points.npz")
    path = object_dir / "pointcloud.npz"
    if not path.is_file():
        raise InputError("missing ground-truth file", path)
    try:
        with np.load(path) as data:
            surface, normals = np.asarray(data["points"], np.float32), np.asarray(data["normals"], np.float32)
    except Exception as exc:  # noqa: BLE001 - corrupt archive, missing key
        raise InputError(f"corrupted point cloud file: {exc}", path) from None
    if surface.ndim != 2 or surface.shape[1] != 3 or normals.shape != surface.shape:
        raise InputError(f"points and normals must both be (N, 3), got {surface.shape} and {normals.shape}", path)
    if not (np.isfinite(surface).all() and np.isfinite(normals).all()):
        raise InputError("non-finite points or normals (NaN/inf): regenerate this object", path)
    return GroundTruth(
        points=np.asarray(uniform["points"], np.float32), occupancies=uniform["occupancies"],
        surface_points=surface, surface_normals=unit_vectors(normals),
    )
