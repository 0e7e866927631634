"""The similarity from a capture's frame to the normalized object frame, and ``normalization.json``.

``x_normalized = M @ [x_capture, 1]`` with ``M = capture_to_normalized = [s R | -s R c]``:

* ``R``, the up rotation: the smallest rotation taking the capture's "up" to +y; up is the mean of
  the cameras' image-up directions (nerfstudio's ``orientation_method="up"``), or ``--up x,y,z``;
* ``c``, the centre, and ``s``, the scale (1 / the largest edge): of the bounding box, in the
  rotated frame, of the visual hull of the masks (a grid carved with every mask, refined twice
  around what survives), else of the sparse points (their 2nd to 98th percentile on each axis),
  or given: ``--center x,y,z`` (capture frame), ``--scale s`` (normalized units per capture
  unit), ``--bbox x0,y0,z0,x1,y1,z1`` (a capture-frame box: its middle and 1 / its largest edge).

The object then sits in the unit cube at the origin, +y up, as docs/conventions.md wants.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.configs import require
from core.errors import InputError
from render import cameras

#: The file an imported object folder carries.
NORMALIZATION_FILE = "normalization.json"
#: Sparse points kept for the box: this percentile range on each axis (outliers left out).
POINT_PERCENTILES = (2.0, 98.0)


@dataclass
class NormalizationConfig:
    """How the capture's frame is mapped to the normalized object frame (all automatic by default)."""

    up: tuple[float, float, float] | None = None
    """The capture-frame direction that becomes +y; None: the mean camera up."""
    center: tuple[float, float, float] | None = None
    """The capture-frame point that becomes the origin; None: the centre of the visual hull's (or the
    sparse points') bounding box."""
    scale: float | None = None
    """Normalized units per capture unit; None: 1 / the largest edge of that bounding box."""
    bbox: tuple[float, float, float, float, float, float] | None = None
    """x0,y0,z0,x1,y1,z1: a capture-frame box around the object that gives the centre (its middle)
    and the scale (1 / its largest edge) instead."""
    grid: int = 64
    """Voxels per axis of each carving pass of the visual hull."""
    mask_side: int = 256
    """The masks are carved with at this larger side at most (max-pooled: a block is object when any pixel is)."""

    def __post_init__(self) -> None:
        require(self.grid >= 8, f"grid must be >= 8, got {self.grid}")
        require(self.mask_side >= 16, f"mask_side must be >= 16, got {self.mask_side}")
        require(self.scale is None or self.scale > 0, f"scale must be > 0, got {self.scale}")
        require(self.up is None or float(np.linalg.norm(self.up)) > 0, "up must not be the zero vector")
        if self.bbox is not None:
            low, high = np.asarray(self.bbox[:3]), np.asarray(self.bbox[3:])
            require(bool((high > low).all()), f"bbox must be x0,y0,z0,x1,y1,z1 with x1 > x0 ..., got {list(self.bbox)}")
            require(self.center is None and self.scale is None, "give --bbox, or --center / --scale, not both")


@dataclass(frozen=True)
class Normalization:
    """The chosen similarity and how it was chosen."""

    capture_to_normalized: np.ndarray
    """(4, 4) ``[s R | t]``: ``x_normalized = M @ [x_capture, 1]``."""
    up: np.ndarray
    """(3,) the capture-frame direction made +y."""
    centre: np.ndarray
    """(3,) the capture-frame point made the origin."""
    how: str
    """One line for the summary: where the centre, scale and up came from."""

    @property
    def normalized_to_capture(self) -> np.ndarray:
        return cameras.similarity_inverse(self.capture_to_normalized)

    @property
    def scale(self) -> float:
        return cameras.similarity_parts(self.capture_to_normalized)[0]

    def as_dict(self) -> dict:
        scale, R, t = cameras.similarity_parts(self.capture_to_normalized)
        return {
            "capture_to_normalized": self.capture_to_normalized.tolist(),
            "normalized_to_capture": self.normalized_to_capture.tolist(),
            "scale": scale, "rotation": R.tolist(), "translation": t.tolist(),
            "convention": "x_normalized = capture_to_normalized @ [x_capture, 1] = scale * rotation @ x_capture + "
                          "translation (4x4 row-major)",
            "up_capture": self.up.tolist(), "centre_capture": self.centre.tolist(), "how": self.how,
        }


def read_normalization(path: str | Path) -> Normalization:
    """A ``normalization.json``; InputError when malformed or not a similarity."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        M = np.asarray(doc["capture_to_normalized"], float)
        cameras.similarity_parts(M)
    except FileNotFoundError:
        raise InputError("no such normalization file", path) from None
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"not a normalization file (want capture_to_normalized, a 4x4 similarity): {exc}", path) from None
    return Normalization(M, np.asarray(doc.get("up_capture", [0, 1, 0]), float),
                         np.asarray(doc.get("centre_capture", [0, 0, 0]), float), str(doc.get("how", "")))


def mean_up(T: np.ndarray) -> np.ndarray:
    """The unit mean of the cameras' image-up directions (capture frame); InputError when they cancel out."""
    up = cameras.camera_up(T).mean(axis=0)
    if np.linalg.norm(up) < 1e-3:
        raise InputError("the cameras' up directions cancel out (no mean up): give --up x,y,z")
    return up / np.linalg.norm(up)


def pooled_masks(masks: np.ndarray, K: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """Masks (N, H, W) bool max-pooled by the integer factor that brings the larger side to ``side``
    at most, and their K (N, 3, 3) (crops the last H % f rows and W % f columns)."""
    n, height, width = masks.shape
    factor = int(np.ceil(max(height, width) / side))
    if factor <= 1:
        return masks, K
    h, w = height // factor, width // factor
    pooled = masks[:, : h * factor, : w * factor].reshape(n, h, factor, w, factor).any(axis=(2, 4))
    return pooled, np.einsum("ij,njk->nik", np.diag([1.0 / factor, 1.0 / factor, 1.0]), K)


def _inside_all(points: np.ndarray, K: np.ndarray, T: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """(M,) bool: the capture-frame ``points`` (M, 3) project in front of every camera into its mask."""
    keep = np.ones(len(points), bool)
    height, width = masks.shape[1:]
    for K_k, T_k, mask in zip(K, T, masks):
        idx = np.flatnonzero(keep)
        if not len(idx):
            break
        P = K_k @ T_k  # 3x4 projection: one product per point
        pix = points[idx] @ P[:, :3].T + P[:, 3]
        front = pix[:, 2] > 1e-9  # K's last row is [0, 0, 1]: the third coordinate is the z-depth
        with np.errstate(divide="ignore", invalid="ignore"):
            i = np.floor(pix[:, 0] / pix[:, 2])
            j = np.floor(pix[:, 1] / pix[:, 2])
        ok = front & (i >= 0) & (i < width) & (j >= 0) & (j < height)
        i, j = np.where(ok, i, 0).astype(np.int64), np.where(ok, j, 0).astype(np.int64)
        hit = np.zeros(len(idx), bool)
        hit[ok] = mask[j[ok], i[ok]]
        keep[idx[~hit]] = False
    return keep


def look_centre(T: np.ndarray) -> np.ndarray:
    """The point nearest to every camera's optical axis (least squares), capture frame."""
    centres = cameras.camera_center(T)
    axes = T[:, 2, :3]  # the optical axis (+z) of each camera, in the world
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for c, d in zip(centres, axes):
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
    return np.linalg.lstsq(A, b, rcond=1e-6)[0]


def visual_hull_box(K: np.ndarray, T: np.ndarray, masks: np.ndarray, R: np.ndarray, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """(low (3,), high (3,)) of the visual hull of ``masks`` (N, h, w) bool seen by K (N, 3, 3), T
    (N, 3, 4) (capture frame), as a box in the rotated frame ``x_r = R x_capture``; InputError when
    the hull is empty. A ``grid``^3 lattice around the point the cameras look at (half-width the
    median camera distance, doubled while the hull touches it) is carved, then twice more a lattice
    around the box that survived."""
    centre = R @ look_centre(T)
    half = np.full(3, float(np.median(np.linalg.norm(cameras.camera_center(T) - R.T @ centre, axis=1))))
    low, high = centre - half, centre + half
    for attempt in range(4):
        box = _carve(K, T, masks, R, low, high, grid)
        if box is None:
            raise InputError(f"the masks do not overlap: no point in front of the cameras projects into all {len(masks)} "
                             "masks (the visual hull is empty), so the object's centre and size cannot be found; check "
                             "that each mask belongs to its image and camera, or give --bbox")
        step = (high - low) / (grid - 1)
        touches = (box[0] <= low + 0.5 * step).any() or (box[1] >= high - 0.5 * step).any()
        if not touches:
            break
        low, high = centre - 2 ** (attempt + 1) * half, centre + 2 ** (attempt + 1) * half
    for _ in range(2):
        step = (high - low) / (grid - 1)
        low, high = box[0] - 2 * step, box[1] + 2 * step
        box = _carve(K, T, masks, R, low, high, grid) or box
    step = (high - low) / (grid - 1)
    return box[0] - 0.5 * step, box[1] + 0.5 * step


def _carve(K, T, masks, R, low, high, grid) -> tuple[np.ndarray, np.ndarray] | None:
    """The box of the lattice points of ``[low, high]`` (rotated frame) inside every mask, or None."""
    axes = [np.linspace(low[d], high[d], grid) for d in range(3)]
    lattice = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    keep = _inside_all(lattice @ R, K, T, masks)  # x_capture = R^T x_r
    if not keep.any():
        return None
    kept = lattice[keep]
    return kept.min(axis=0), kept.max(axis=0)


def choose_normalization(T: np.ndarray, cfg: NormalizationConfig, K: np.ndarray | None = None,
                         masks: np.ndarray | None = None, points: np.ndarray | None = None) -> Normalization:
    """The normalization of cameras T (N, 3, 4) (capture frame) by ``cfg``: from the masks (N, H, W)
    bool with their K (N, 3, 3), else the sparse ``points`` (M, 3), else what ``cfg`` gives."""
    if cfg.up is not None:
        up, up_how = np.asarray(cfg.up, float) / np.linalg.norm(cfg.up), f"up {_vector(cfg.up)} (given)"
    else:
        up = mean_up(T)
        up_how = f"up {_vector(up)} (the mean camera up)"
    R = cameras.rotation_between(up, np.array([0.0, 1.0, 0.0]))
    if cfg.bbox is not None:
        low, high = np.asarray(cfg.bbox[:3], float), np.asarray(cfg.bbox[3:], float)
        centre, scale = 0.5 * (low + high), 1.0 / float((high - low).max())
        how = "centre and scale from the given --bbox"
    else:
        box, box_how = None, ""
        if cfg.center is None or cfg.scale is None:
            if masks is not None:
                pooled, K_pooled = pooled_masks(masks, K, cfg.mask_side)
                for k, mask in enumerate(pooled):
                    if not mask.any():
                        raise InputError(f"the mask of view {k} is empty: the visual hull would be empty (no object "
                                         "seen); check the masks, or give --bbox")
                box = visual_hull_box(K_pooled, T, pooled, R, cfg.grid)
                box_how = f"the visual hull of {len(masks)} masks ({cfg.grid}^3 grid)"
            elif points is not None and len(points) >= 4:
                rotated = points @ R.T
                box = tuple(np.percentile(rotated, POINT_PERCENTILES, axis=0))
                box_how = f"{len(points):,d} sparse points ({POINT_PERCENTILES[0]:g}-{POINT_PERCENTILES[1]:g} percentile box)"
            else:
                raise InputError("cannot normalize this capture: no masks (give --masks, or images with alpha) and no "
                                 "sparse points; or give --bbox, or --center and --scale")
        centre = np.asarray(cfg.center, float) if cfg.center is not None else R.T @ (0.5 * (box[0] + box[1]))
        scale = float(cfg.scale) if cfg.scale is not None else 1.0 / float((box[1] - box[0]).max())
        how = (f"centre {'given' if cfg.center is not None else 'from ' + box_how}, "
               f"scale {'given' if cfg.scale is not None else 'from ' + box_how}")
        if cfg.center is not None and cfg.scale is not None:
            how = "centre and scale given"
        elif cfg.center is None and cfg.scale is None:
            how = f"centre and scale from {box_how}"
    M = cameras.similarity_matrix(scale, R, -scale * R @ centre)
    return Normalization(M, up, centre, f"{how}; {up_how}; scale {scale:.4g}, centre {_vector(centre)}")


def _vector(v) -> str:
    return "(" + ", ".join(f"{float(x):.3g}" for x in v) + ")"
