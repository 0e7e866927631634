"""Lenses resampled to a square-pixel pinhole camera (what Mitsuba's perspective sensor renders).

The target camera of a :class:`~render.captures.capture.Lens` keeps its field of view and takes
``f = max(fx, fy)``: the image is ``W' = round(W f / fx)`` by ``H' = round(H f / fy)`` pixels with
the principal point scaled the same way, so no direction loses resolution. Each target pixel centre
``(u', v')`` looks along ``x = (u' - cx') / f``, ``y = (v' - cy') / f``; the source is sampled
where the lens puts that ray (render/cameras.py :func:`~render.cameras.distort_normalized`), which
is exact up to the bilinear interpolation of the source pixels. Target pixels whose ray falls
outside the source image get 0 (black, transparent, not object).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from render import cameras
from render.captures.capture import Lens


@dataclass(frozen=True)
class Resampling:
    """Where each pixel of the pinhole image is read in the source image."""

    K: np.ndarray
    """(3, 3) square-pixel pinhole intrinsics of the target image."""
    size: tuple[int, int]
    """(W, H) of the target image."""
    rows: np.ndarray | None
    """(H, W) source row (array index: v - 0.5) of each target pixel; None: the identity."""
    cols: np.ndarray | None
    """(H, W) source column (u - 0.5) of each target pixel; None: the identity."""

    @property
    def identity(self) -> bool:
        return self.rows is None


def pinhole_target(lens: Lens) -> tuple[np.ndarray, tuple[int, int]]:
    """The square-pixel pinhole K (3, 3) and size (W, H) a lens is resampled to (module docstring)."""
    focal = max(lens.fx, lens.fy)
    sx, sy = focal / lens.fx, focal / lens.fy
    size = (max(1, int(round(lens.width * sx))), max(1, int(round(lens.height * sy))))
    K = np.array([[focal, 0.0, lens.cx * sx], [0.0, focal, lens.cy * sy], [0.0, 0.0, 1.0]])
    return K, size


def resampling(lens: Lens) -> Resampling:
    """The resampling of ``lens`` to its pinhole target (identity when it already is one)."""
    K, size = pinhole_target(lens)
    if not lens.distorted and lens.fx == lens.fy:
        return Resampling(lens.K, lens.size, None, None)
    rays = cameras.pixel_rays(K, *size)
    xd, yd = cameras.distort_normalized(rays[..., 0], rays[..., 1], lens.k1, lens.k2, lens.k3, lens.p1, lens.p2)
    u, v = lens.fx * xd + lens.cx, lens.fy * yd + lens.cy
    return Resampling(K, size, v - 0.5, u - 0.5)


def resample(image: np.ndarray, plan: Resampling) -> np.ndarray:
    """``image`` (H, W) or (H, W, C) float read through ``plan`` (bilinear; 0 outside the source)."""
    if plan.identity:
        return image
    from scipy.ndimage import map_coordinates

    height, width = image.shape[:2]
    inside = (plan.rows >= -0.5) & (plan.rows <= height - 0.5) & (plan.cols >= -0.5) & (plan.cols <= width - 0.5)
    coords = np.stack([plan.rows, plan.cols])
    channels = image[..., None] if image.ndim == 2 else image
    out = np.stack([map_coordinates(channels[..., c].astype(np.float64), coords, order=1, mode="nearest")
                    for c in range(channels.shape[2])], axis=-1)
    out[~inside] = 0.0
    return (out[..., 0] if image.ndim == 2 else out).astype(np.float32)
