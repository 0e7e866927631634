"""Occupancy and surface ground truth in OccNet's format (``points.npz``, ``pointcloud.npz``).

A mesh is normalized the OccNet way (``loc`` = bounding-box centre, ``scale`` = largest edge,
``x_normalized = (x - loc) / scale``); every sample lives in that normalized frame.

* ``points.npz``: ``n_uniform`` points uniform in the padded cube ``[-0.55, 0.55]^3``, float16,
  ``occupancies`` = ``np.packbits`` of the inside/outside booleans, ``loc`` float32 (3,),
  ``scale`` float32 ().  OccNet's ``PointsField`` reads it with
  ``np.unpackbits(occupancies)[:len(points)]``.
* ``points_surface.npz``: same keys; a mix of uniform and near-surface points (surface samples
  plus Gaussian noise of std ``surface_sigma``) for training, because uniform points alone put
  few samples where the decision boundary is.
* ``pointcloud.npz``: ``points`` and ``normals`` float16 (N, 3) on the surface, ``loc``, ``scale``.

Inside/outside is the generalized winding number (libigl's fast winding number) above
``winding_threshold`` (0.5), so meshes with holes or inconsistent parts still get sane labels.
Labels are computed on the float16-rounded points that are stored, so file and labels agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from core.atomic import write_npz
from core.checks import check_shape
from core.errors import InputError
from render.meshes import occnet_normalization

#: Longest triangle edge (normalized units) of the copy of a mesh that the winding number is taken on.
WINDING_MAX_EDGE = 0.1
#: Bits per axis of the Morton (Z-order) code that :func:`spatial_order` sorts points by.
MORTON_BITS = 10
#: Files written by :func:`write_ground_truth`, in an object folder.
GROUND_TRUTH_FILES = ("points.npz", "points_surface.npz", "pointcloud.npz")


@dataclass(frozen=True)
class GroundTruthConfig:
    """How many points of which kind the ground-truth files of one object hold."""

    n_uniform: int = 100_000
    """Points in points.npz, uniform in the padded cube (OccNet: 100k)."""
    padding: float = 0.1
    """Padding of the sampling cube: [-(1 + padding)/2, (1 + padding)/2]^3 (OccNet: 0.1)."""
    n_training: int = 100_000
    """Points in points_surface.npz (uniform and near-surface together)."""
    surface_fraction: float = 0.5
    """Fraction of the points_surface.npz points drawn near the surface; the rest are uniform."""
    surface_sigma: float = 0.01
    """Standard deviation of the Gaussian offset of near-surface points, normalized units."""
    n_pointcloud: int = 100_000
    """Surface points (with normals) in pointcloud.npz (OccNet: 100k)."""
    winding_threshold: float = 0.5
    """A point is inside when its generalized winding number exceeds this."""

    def __post_init__(self) -> None:
        for name in ("n_uniform", "n_training", "n_pointcloud"):
            if getattr(self, name) < 1:
                raise InputError(f"ground_truth.{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.surface_fraction <= 1.0:
            raise InputError(f"ground_truth.surface_fraction must be in [0, 1], got {self.surface_fraction}")
        if self.surface_sigma <= 0 or self.padding < 0:
            raise InputError("ground_truth.surface_sigma must be > 0 and ground_truth.padding >= 0")


@dataclass
class GroundTruth:
    """Ground-truth arrays of one object, in the normalized frame (see module docstring)."""

    points: np.ndarray
    """(N, 3) float16 uniform points."""
    occupancies: np.ndarray
    """(N,) bool inside labels of ``points``."""
    training_points: np.ndarray
    """(M, 3) float16 mixed uniform / near-surface points."""
    training_occupancies: np.ndarray
    """(M,) bool inside labels of ``training_points``."""
    surface_points: np.ndarray
    """(K, 3) float16 surface samples."""
    surface_normals: np.ndarray
    """(K, 3) float16 unit outward normals of ``surface_points``."""
    loc: np.ndarray
    """(3,) float32 bounding-box centre of the original mesh."""
    scale: np.float32
    """Largest bounding-box edge of the original mesh."""


def _check_mesh(vertices: np.ndarray, faces: np.ndarray) -> None:
    """InputError for a mesh the ground truth cannot use: wrong shapes, no faces, non-finite vertices."""
    check_shape("vertices", vertices, "V 3", error=InputError)
    check_shape("faces", faces, "F 3", error=InputError)
    if len(faces) == 0:
        raise InputError("the mesh has no faces")
    if not np.isfinite(vertices).all():
        raise InputError("mesh has NaN or infinite vertices")


def normalization(mesh: trimesh.Trimesh) -> tuple[np.ndarray, float]:
    """OccNet's ``(loc (3,), scale)``: bounding-box centre and largest bounding-box edge."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    _check_mesh(vertices, np.asarray(mesh.faces))
    loc, scale = occnet_normalization(vertices)
    if scale <= 0:
        raise InputError("mesh is a single point (zero bounding box)")
    return loc, scale


def normalize_mesh(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, np.ndarray, float]:
    """A copy of ``mesh`` in the unit cube ``[-0.5, 0.5]^3``, with its ``loc`` and ``scale``."""
    loc, scale = normalization(mesh)
    out = mesh.copy()
    out.vertices = (np.asarray(mesh.vertices, dtype=np.float64) - loc) / scale
    return out, loc, scale


def spatial_order(points: np.ndarray, bits: int = MORTON_BITS) -> np.ndarray:
    """Permutation (N,) that sorts points (N, 3) along a Morton (Z-order) curve of their bounding box.

    Consecutive queries in this order walk the same branches of a KD-tree (or of the winding
    number's tree), which keeps them in the cache: the answers are those of any order."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    lo, hi = points.min(axis=0), points.max(axis=0)
    cells = np.clip((points - lo) / np.where(hi > lo, hi - lo, 1.0) * (2**bits - 1), 0, 2**bits - 1).astype(np.uint64)
    code = np.zeros(len(points), dtype=np.uint64)
    for axis in range(3):  # bit b of axis a goes to bit 3 b + a of the code
        code |= _spread_bits(np.ascontiguousarray(cells[:, axis])) << np.uint64(axis)
    return np.argsort(code, kind="stable")


def _spread_bits(values: np.ndarray) -> np.ndarray:
    """Bits 0..20 of ``values`` (uint64) moved to bits 0, 3, 6, ... (two zero bits between each)."""
    x = values & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x


def winding_numbers(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, spatial: bool = True) -> np.ndarray:
    """Generalized winding number (N,) of ``points`` (N, 3) w.r.t. a mesh (V, 3), (F, 3).

    ``spatial``: query the points in :func:`spatial_order` (the same numbers as in the given order,
    which ``spatial=False`` keeps: the code before issue 42, the baseline of tests and benchmarks)."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    points = np.ascontiguousarray(points, dtype=np.float64)
    _check_mesh(vertices, faces)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got {points.shape}")
    if len(points) == 0:
        return np.zeros(0)
    import igl

    if not spatial:
        return igl.fast_winding_number(vertices, faces, points)
    order = spatial_order(points)  # neighbouring queries one after the other: fewer cache misses
    out = np.empty(len(points))
    out[order] = igl.fast_winding_number(vertices, faces, np.ascontiguousarray(points[order]))
    return out


def occupancy(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, threshold: float = 0.5,
              spatial: bool = True) -> np.ndarray:
    """Inside labels (N,) bool: winding number of ``points`` (N, 3) above ``threshold`` (``spatial``:
    as :func:`winding_numbers`)."""
    return winding_numbers(vertices, faces, points, spatial) > threshold


def sample_uniform(n: int, padding: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` points (n, 3) float32 uniform in ``[-(1 + padding)/2, (1 + padding)/2]^3``."""
    return ((rng.random((n, 3)) - 0.5) * (1.0 + padding)).astype(np.float32)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` area-uniform points (n, 3) on a mesh (V, 3), (F, 3) and their face normals (n, 3)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    _check_mesh(vertices, faces)
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1)
    if not area.sum() > 0:
        raise InputError("mesh has zero surface area")
    face = rng.choice(len(faces), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1  # fold the unit square onto the triangle
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[face]
    points = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    normals = cross[face] / area[face][:, None]
    return points, normals


def sample_near_surface(vertices: np.ndarray, faces: np.ndarray, n: int, sigma: float,
                        rng: np.random.Generator) -> np.ndarray:
    """``n`` points (n, 3): surface samples moved by isotropic Gaussian noise of std ``sigma``."""
    points, _ = sample_surface(vertices, faces, n, rng)
    return points + rng.normal(0.0, sigma, points.shape)


def ground_truth_normalized(vertices: np.ndarray, faces: np.ndarray, loc: np.ndarray, scale: float,
                            config: GroundTruthConfig, rng: np.random.Generator,
                            reference: bool = False) -> GroundTruth:
    """Ground truth of a mesh already in the normalized frame ((V, 3), (F, 3)); ``loc``/``scale`` recorded.

    Both point sets are labelled by one winding-number call (one tree of the mesh), queries in
    :func:`spatial_order`. ``reference=True`` runs the code before issue 42 instead (one call per
    point set, queries in the given order): the same arrays, the baseline of the tests and of
    ``benchmarks/bench_dataset.py``."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    _check_mesh(v, f)
    t = config.winding_threshold
    # Midpoint subdivision leaves the surface (and so every winding number) unchanged, but the fast
    # winding number's far-field expansion is several times faster on small triangles.
    wv, wf = trimesh.remesh.subdivide_to_size(v, f, max_edge=WINDING_MAX_EDGE)
    uniform = sample_uniform(config.n_uniform, config.padding, rng).astype(np.float16)
    n_near = int(round(config.surface_fraction * config.n_training))
    near = sample_near_surface(v, f, n_near, config.surface_sigma, rng)
    far = sample_uniform(config.n_training - n_near, config.padding, rng)
    training = np.concatenate([near, far]).astype(np.float16)
    training = training[rng.permutation(len(training))]
    surface, normals = sample_surface(v, f, config.n_pointcloud, rng)
    if reference:
        inside = occupancy(wv, wf, uniform.astype(np.float64), t, spatial=False)
        training_inside = occupancy(wv, wf, training.astype(np.float64), t, spatial=False)
    else:
        labels = occupancy(wv, wf, np.concatenate([uniform, training]).astype(np.float64), t)
        inside, training_inside = labels[: len(uniform)], labels[len(uniform):]
    return GroundTruth(
        points=uniform, occupancies=inside,
        training_points=training, training_occupancies=training_inside,
        surface_points=surface.astype(np.float16), surface_normals=normals.astype(np.float16),
        loc=np.asarray(loc, dtype=np.float32).reshape(3), scale=np.float32(scale),
    )


def compute_ground_truth(mesh: trimesh.Trimesh, config: GroundTruthConfig, rng: np.random.Generator) -> GroundTruth:
    """All ground truth of ``mesh`` (original coordinates), normalized the OccNet way first."""
    unit, loc, scale = normalize_mesh(mesh)
    return ground_truth_normalized(unit.vertices, unit.faces, loc, scale, config, rng)


def write_ground_truth(folder: str | Path, gt: GroundTruth) -> None:
    """Write ``points.npz``, ``points_surface.npz`` and ``pointcloud.npz`` into ``folder`` atomically."""
    folder = Path(folder)
    common = {"loc": gt.loc, "scale": gt.scale}
    write_npz(folder / "points.npz", points=gt.points, occupancies=np.packbits(gt.occupancies), **common)
    write_npz(folder / "points_surface.npz", points=gt.training_points,
              occupancies=np.packbits(gt.training_occupancies), **common)
    write_npz(folder / "pointcloud.npz", points=gt.surface_points, normals=gt.surface_normals, **common)


def read_points(path: str | Path) -> dict[str, np.ndarray]:
    """``points`` float16/32 (N, 3), ``occupancies`` packed uint8 (unpacked here to bool (N,)),
    ``loc`` (3,), ``scale`` ()."""
    path = Path(path)
    try:
        with np.load(path) as f:
            points = np.asarray(f["points"])
            packed = np.asarray(f["occupancies"])
            loc = np.asarray(f["loc"], np.float64) if "loc" in f else np.zeros(3)
            scale = float(f["scale"]) if "scale" in f else 1.0
    except FileNotFoundError:
        raise InputError("missing point file", path) from None
    except Exception as exc:  # noqa: BLE001 - corrupt archive, missing key
        raise InputError(f"corrupted point file: {exc}", path) from None
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got {points.shape}", path)
    if not np.isfinite(points).all() or not np.isfinite(loc).all() or not np.isfinite(scale) or scale <= 0:
        raise InputError("non-finite point coordinates or normalization (NaN/inf): regenerate this object", path)
    n = points.shape[0]
    if packed.dtype == np.uint8 and packed.size == (n + 7) // 8 and packed.size != n:
        occ = np.unpackbits(packed)[:n].astype(bool)  # np.packbits'd, as OccNet stores them
    else:
        occ = packed.reshape(-1).astype(bool)
    if occ.shape != (n,):
        raise InputError(f"occupancies do not match {n} points", path)
    return {"points": points, "occupancies": occ, "loc": loc, "scale": np.float64(scale)}
