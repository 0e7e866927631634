"""Surface samples of a render, for COLMAP's points3D.txt and nerfstudio's ply_file_path.

The points are the rendered depth maps' own: every object pixel of every view unprojected at its
pixel centre (``render.cameras.unproject_depth``), a deterministic subset of at most
:data:`MAX_POINTS` kept (drawn with the object's seed), coloured by the image at that pixel. Each
point is observed by the view it came from and by every other view whose depth at the point's
projection agrees within :data:`DEPTH_AGREEMENT` (its COLMAP track).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from render import cameras

#: Most surface points per object.
MAX_POINTS = 20_000
#: Relative z-depth difference under which a view sees a point (beyond it the point is occluded there).
DEPTH_AGREEMENT = 0.02


@dataclass(frozen=True)
class SurfacePoints:
    """Surface samples in the normalized object frame and the views that observe them."""

    xyz: np.ndarray
    """(P, 3) float64 positions."""
    rgb: np.ndarray
    """(P, 3) uint8 sRGB colours."""
    seen: np.ndarray
    """(P, N) bool: view k observes point p."""
    uv: np.ndarray
    """(P, N, 2) float64 pixel coordinates of point p in view k (pixel centres at i + 0.5)."""


def surface_points(result, max_points: int = MAX_POINTS) -> SurfacePoints:
    """The surface samples of ``result`` (a :class:`render.renderer.RenderResult`), module docstring."""
    n = len(result.K)
    h, w = result.depth.shape[1:]
    xyz, rgb, origin = [], [], []
    for k in range(n):
        rows, cols = np.nonzero(result.mask[k])
        world = cameras.unproject_depth(result.depth[k], result.K[k], result.T[k])
        xyz.append(world[rows, cols])
        rgb.append(result.rgb[k][rows, cols, :3])
        origin.append(np.full(len(rows), k))
    xyz, rgb, origin = np.concatenate(xyz), np.concatenate(rgb), np.concatenate(origin)
    if len(xyz) > max_points:
        keep = np.sort(np.random.default_rng([int(result.seed) & 0xFFFFFFFF, 3]).choice(len(xyz), max_points, replace=False))
        xyz, rgb, origin = xyz[keep], rgb[keep], origin[keep]
    seen = np.zeros((len(xyz), n), bool)
    uv = np.zeros((len(xyz), n, 2))
    for k in range(n):
        cam = xyz @ result.T[k][:, :3].T + result.T[k][:, 3]
        z = cam[:, 2]
        proj = cam @ result.K[k].T
        uv[:, k] = proj[:, :2] / np.where(z > 0, z, 1.0)[:, None]
        col, row = np.floor(uv[:, k, 0]).astype(int), np.floor(uv[:, k, 1]).astype(int)
        inside = (z > 0) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
        col, row = np.clip(col, 0, w - 1), np.clip(row, 0, h - 1)
        depth = result.depth[k][row, col]
        seen[:, k] = inside & result.mask[k][row, col] & (np.abs(depth - z) <= DEPTH_AGREEMENT * z)
    seen[np.arange(len(xyz)), origin] = True  # its own view, whatever rounding says
    return SurfacePoints(xyz=xyz, rgb=rgb, seen=seen, uv=uv)
