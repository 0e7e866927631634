"""Viewpoint samplers: seedable, and recorded with every rendered object.

One typed config (:class:`ViewpointConfig`) with a ``kind``:

* ``sphere``: directions uniform on the unit sphere, at ``distance``;
* ``ring``: ``count`` azimuths evenly spaced (from a seeded random start when ``random_start``)
  at the fixed elevation ``elevation_deg``;
* ``r2n2``: the 3D-R2N2 scheme (Choy et al. 2016): azimuth U[0, 360), elevation U[25, 30] deg,
  distance U[0.65, 0.95] x 1.75 x D. Choy et al.'s distances are relative to ShapeNet's
  normalization (bounding-box diagonal 1). Ours makes the largest *edge* 1, so by default
  (``r2n2_framing = "object"``) D is each object's own bounding-box diagonal, which frames every
  object as R2N2 frames ShapeNet's, and a draw nearer than the distance at which the bounding
  sphere (diameter D) fits in the image is moved out to it (at 49.13 deg: ratios below 0.687
  of R2N2's 0.65-0.95, about 12% of the draws); ``"fixed"`` uses the constant ``r2n2_diagonal`` (sqrt(3), the
  largest possible diagonal, generator 2) for every object, which leaves most objects small;
* ``band``: directions uniform on the sphere between elevations ``elevation_range`` (lo, hi)
  (held-out-viewpoint studies);
* ``poses``: an explicit list read from the JSON file ``poses_file``: a list of objects, each
  either ``{"azimuth_deg", "elevation_deg", "distance"}`` or ``{"T": 3x4 OpenCV world-to-camera}``.

Cameras look at the origin with up = +y (see docs/conventions.md).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from core.configs import require
from core.errors import InputError
from render import cameras

#: 3D-R2N2 ranges (Choy et al. 2016).
R2N2_ELEVATION_DEG = (25.0, 30.0)
R2N2_DISTANCE_RATIO = (0.65, 0.95)
R2N2_DISTANCE_SCALE = 1.75
#: Most views of one object: a sampler draws all of an object's poses at once (a million take
#: 0.1 GiB); what rendering them takes is bounded by render.renderer.RenderSettings.
MAX_VIEWS = 1_000_000


@dataclass
class ViewpointConfig:
    """How the views of an object are chosen."""

    kind: Literal["sphere", "ring", "r2n2", "band", "poses"] = "sphere"
    """Sampler: sphere (uniform), ring (fixed elevation), r2n2 (Choy et al.), band (elevation range), poses (JSON file)."""
    count: int = 24
    """Views rendered per object (ignored by kind=poses, which renders every pose of the file)."""
    distance: float = 2.0
    """Camera distance from the origin, normalized units (sphere, ring, band)."""
    elevation_deg: float = 30.0
    """Elevation of the ring, degrees (kind=ring)."""
    random_start: bool = False
    """Start the ring at a seeded random azimuth instead of 0 (kind=ring)."""
    elevation_range: tuple[float, float] = (-10.0, 40.0)
    """Elevation band (lo, hi) in degrees (kind=band)."""
    r2n2_framing: Literal["object", "fixed"] = "object"
    """What the r2n2 distances are relative to: "object" = each object's bounding-box diagonal (as
    R2N2 on ShapeNet's diagonal-1 objects), "fixed" = the constant ``r2n2_diagonal`` for all."""
    r2n2_diagonal: float = 3.0 ** 0.5
    """The constant diagonal of ``r2n2_framing = "fixed"`` (sqrt(3): the largest diagonal of our
    unit-largest-edge objects, so no view crops any object)."""
    poses_file: str = ""
    """JSON file of explicit poses (kind=poses)."""

    def views_per_object(self) -> int:
        """Views every object gets: ``count``, or every pose of ``poses_file`` (kind=poses)."""
        return len(load_poses(self.poses_file)) if self.kind == "poses" else self.count

    def __post_init__(self) -> None:
        """InputError, before any object, for sampler settings no object can use."""
        require(self.kind == "poses" or self.count >= 1, f"views.count must be >= 1, got {self.count}")
        require(self.kind == "poses" or self.count <= MAX_VIEWS,
                f"views.count must be <= {MAX_VIEWS:,d}, got {self.count:,d}: the sampler draws every pose of an "
                "object at once")
        lo, hi = self.elevation_range
        require(self.kind != "band" or -90.0 <= lo <= hi <= 90.0,
                f"views.elevation_range must satisfy -90 <= lo <= hi <= 90, got {(lo, hi)}")
        require(self.kind not in ("sphere", "ring", "band") or self.distance > 0.5,
                f"views.distance {self.distance:g} puts the camera inside every object (normalized "
                "objects reach 0.5 from the origin): use a distance above ~1")
        require(self.kind != "poses" or bool(self.poses_file), "views.kind=poses needs views.poses_file")
        require(self.r2n2_framing in ("object", "fixed"),
                f"views.r2n2_framing must be 'object' or 'fixed', got {self.r2n2_framing!r}")
        require(not (self.kind == "r2n2" and self.r2n2_framing == "fixed") or self.r2n2_diagonal > 0,
                f"views.r2n2_diagonal must be > 0, got {self.r2n2_diagonal}")


@dataclass(frozen=True)
class Viewpoints:
    """A set of N camera poses (OpenCV, normalized frame) and how they were made."""

    T: np.ndarray
    """(N, 3, 4) world-to-camera extrinsics."""
    azimuth_deg: np.ndarray
    """(N,) azimuths, degrees in [0, 360)."""
    elevation_deg: np.ndarray
    """(N,) elevations, degrees."""
    distance: np.ndarray
    """(N,) distances of the camera centre from the origin."""

    def __len__(self) -> int:
        return len(self.T)


def from_spherical(azimuth_deg: np.ndarray, elevation_deg: np.ndarray, distance: np.ndarray) -> Viewpoints:
    """Viewpoints looking at the origin (up = +y) from spherical coordinates (N,) each."""
    az = np.asarray(azimuth_deg, float) % 360.0
    el, d = np.asarray(elevation_deg, float), np.broadcast_to(np.asarray(distance, float), az.shape).copy()
    if not az.shape == el.shape == d.shape or az.ndim != 1:
        raise ValueError(f"azimuth, elevation, distance must be (N,) each, got {az.shape}, {el.shape}, {d.shape}")
    if np.any(d <= 0):
        raise ValueError("camera distances must be positive")
    eyes = cameras.spherical_to_position(az, el, d)
    T = cameras.look_at_batch(eyes)
    return Viewpoints(T=T, azimuth_deg=az, elevation_deg=el, distance=d)


def from_extrinsics(T: np.ndarray) -> Viewpoints:
    """Viewpoints of explicit extrinsics ``T`` (N, 3, 4); spherical coordinates of their centres."""
    T = np.asarray(T, float)
    if T.ndim != 3 or T.shape[1:] != (3, 4):
        raise ValueError(f"T must have shape (N, 3, 4), got {T.shape}")
    centres = np.stack([cameras.camera_center(t) for t in T]) if len(T) else np.zeros((0, 3))
    az, el, d = cameras.position_to_spherical(centres)
    return Viewpoints(T=T, azimuth_deg=az, elevation_deg=el, distance=d)


def _uniform_elevation(rng: np.random.Generator, n: int, lo_deg: float, hi_deg: float) -> np.ndarray:
    """Elevations whose directions are uniform on the sphere band [lo, hi] (uniform in sin)."""
    s = rng.uniform(np.sin(np.radians(lo_deg)), np.sin(np.radians(hi_deg)), n)
    return np.degrees(np.arcsin(s))


def load_poses(path: str | Path) -> Viewpoints:
    """Explicit poses from a JSON file (see module docstring); bad files raise InputError."""
    path = Path(path)
    try:
        entries = json.loads(path.read_text())
    except IsADirectoryError:
        raise InputError("views.poses_file is a folder, not a JSON file of poses", path) from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read poses: {exc}", path) from None
    if isinstance(entries, dict):
        entries = entries.get("views", entries.get("poses"))
    if not isinstance(entries, list) or not entries:
        raise InputError("poses file must hold a non-empty list of poses", path)
    if not all(isinstance(e, dict) for e in entries):
        raise InputError("each pose must be an object with T or azimuth_deg/elevation_deg/distance", path)
    if all("T" in e for e in entries):
        try:
            T = np.asarray([e["T"] for e in entries], float)
        except (ValueError, TypeError):
            raise InputError("every T must be a 3x4 matrix of numbers (a ragged or non-numeric T was found)", path) from None
        if T.ndim != 3 or T.shape[1:] != (3, 4):
            raise InputError(f"each T must be 3x4, got {T.shape[1:]}", path)
        for k, pose in enumerate(T):
            problem = cameras.rotation_problem(pose)
            if problem:
                raise InputError(f"pose {k}: {problem}", path)
        return from_extrinsics(T)
    try:
        values = [[float(e[key]) for e in entries] for key in ("azimuth_deg", "elevation_deg", "distance")]
        views = from_spherical(*values)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"each pose needs numeric T or azimuth_deg/elevation_deg/distance ({exc})", path) from None
    if not all(np.isfinite(v).all() for v in values):
        raise InputError("non-finite azimuth, elevation or distance", path)
    return views


def r2n2_unit(config: ViewpointConfig, object_diagonal: float | None) -> float:
    """The length the r2n2 distances are relative to: the object's diagonal or the constant."""
    if config.r2n2_framing == "fixed":
        return config.r2n2_diagonal
    if object_diagonal is None or not np.isfinite(object_diagonal) or object_diagonal <= 0:
        raise ValueError(f"r2n2 framing 'object' needs the object's bounding-box diagonal > 0, got {object_diagonal}")
    return float(object_diagonal)


def sample_viewpoints(
    config: ViewpointConfig, seed: int, object_diagonal: float | None = None, fit_distance: float = 0.0,
) -> Viewpoints:
    """The viewpoints of ``config`` (checked when it was made), reproducible given ``seed``.

    Args:
        object_diagonal: bounding-box diagonal of the normalized object (needed by the r2n2
            sampler with ``r2n2_framing = "object"``; ignored otherwise).
        fit_distance: with ``r2n2_framing = "object"``, the distance from which the object's
            bounding sphere fits in the image (:func:`render.cameras.fit_distance`); nearer r2n2
            draws are moved out to it, so no view crops the object.
    """
    n = config.count
    rng = np.random.default_rng(seed)
    if config.kind == "sphere":
        return from_spherical(rng.uniform(0.0, 360.0, n), _uniform_elevation(rng, n, -90.0, 90.0), config.distance)
    if config.kind == "band":
        lo, hi = config.elevation_range
        return from_spherical(rng.uniform(0.0, 360.0, n), _uniform_elevation(rng, n, lo, hi), config.distance)
    if config.kind == "ring":
        start = rng.uniform(0.0, 360.0) if config.random_start else 0.0
        return from_spherical(start + np.arange(n) * 360.0 / n, np.full(n, config.elevation_deg), config.distance)
    if config.kind == "r2n2":
        az = rng.uniform(0.0, 360.0, n)
        el = rng.uniform(*R2N2_ELEVATION_DEG, n)
        d = rng.uniform(*R2N2_DISTANCE_RATIO, n) * R2N2_DISTANCE_SCALE * r2n2_unit(config, object_diagonal)
        if config.r2n2_framing == "object":
            d = np.maximum(d, fit_distance)
        return from_spherical(az, el, d)
    if config.kind == "poses":
        return load_poses(config.poses_file)
    raise InputError(f"unknown viewpoint sampler {config.kind!r}")
