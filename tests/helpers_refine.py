"""Shared helpers of the differentiable-rendering tests: targets, views, voxel IoU."""

from __future__ import annotations

import functools

import numpy as np
import trimesh

from render import cameras
from render.inverse.observations import ObservedViews

SIZE = 64


def blob() -> trimesh.Trimesh:
    """A smooth, non-convex, non-symmetric closed surface inside the unit cube."""
    mesh = trimesh.creation.icosphere(4, radius=0.3)
    v = mesh.vertices.copy()
    v[:, 0] *= 1.3
    v[:, 1] *= 0.8
    v += 0.06 * np.sin(4 * v[:, [1, 2, 0]])
    return trimesh.Trimesh(v, mesh.faces)


def procedural(category: str, seed: int) -> trimesh.Trimesh:
    """A procedural shape, normalized (docs/conventions.md)."""
    import render.shapes as shapes
    from render.groundtruth import normalize_mesh

    return normalize_mesh(shapes.generate(category, seed))[0]


def chair() -> trimesh.Trimesh:
    """The procedural chair of seed 0 (distinct geometry: its poses are well defined)."""
    return procedural("chair", 0)


def five_cameras(size: int = SIZE, distance: float = 1.6) -> tuple[np.ndarray, np.ndarray]:
    """K (5, 3, 3), T (5, 3, 4): five views around the object at several elevations."""
    K = cameras.intrinsics_from_fov(49.13, size, size)
    eyes = cameras.spherical_to_position(np.array([0, 72, 144, 216, 288.0]), np.array([20, 35, 10, 25, 40.0]),
                                         np.full(5, distance))
    return np.repeat(K[None], 5, axis=0), cameras.look_at_batch(eyes)


@functools.cache
def renderer():
    """One DiffRenderer for the whole test session (scenes are reused, as the evaluation does)."""
    from render.inverse.diffrender import DiffRenderer

    return DiffRenderer()


def observe(mesh: trimesh.Trimesh, K: np.ndarray, T: np.ndarray, size: int = SIZE, depth: bool = True) -> ObservedViews:
    """The pixel-centre masks and depth of ``mesh`` in the given views (what a data set stores)."""
    views = renderer().observe(mesh.vertices, mesh.faces, K, T, (size, size))
    return views if depth else views.without_depth()


def voxel_iou(a: trimesh.Trimesh, b: trimesh.Trimesh, n: int = 60000) -> float:
    """IoU of the insides of two meshes on uniform points of the padded cube (winding numbers)."""
    from render.groundtruth import occupancy

    points = np.random.default_rng(0).uniform(-0.55, 0.55, (n, 3))
    oa = occupancy(np.asarray(a.vertices, float), np.asarray(a.faces), points)
    ob = occupancy(np.asarray(b.vertices, float), np.asarray(b.faces), points)
    return float((oa & ob).sum() / max((oa | ob).sum(), 1))


def chamfer_l1(a: trimesh.Trimesh, b: trimesh.Trimesh, n: int = 20000) -> float:
    """Symmetric mean surface distance (OccNet's Chamfer-L1, normalized units)."""
    from scipy.spatial import cKDTree

    pa = a.sample(n, seed=0) if "seed" in trimesh.Trimesh.sample.__code__.co_varnames else a.sample(n)
    pb = b.sample(n, seed=1) if "seed" in trimesh.Trimesh.sample.__code__.co_varnames else b.sample(n)
    return float(0.5 * (cKDTree(pb).query(pa)[0].mean() + cKDTree(pa).query(pb)[0].mean()))
