"""Depth as a structured-light RGB-D sensor gives it: the noise model of the ``sil+depth-noisy`` variants.

The exact z-depth of our renders (``depth/kkk.npz``) is what no sensor measures. :func:`noisy_depth`
turns it into what a Kinect-type (structured light, first generation) camera would return, after
the two standard characterizations of that sensor:

* **axial noise** (Nguyen, Izadi & Lovell, "Modeling Kinect Sensor Noise for Improved 3D
  Reconstruction and Tracking", 3DIMPVT 2012, eq. 3): Gaussian, with
  ``sigma_z(z, theta) = 0.0012 + 0.0019 (z - 0.4)^2 + 0.0001 / sqrt(z) * theta^2 / (pi/2 - theta)^2``
  metres, ``z`` in metres, ``theta`` the angle between the surface normal and the viewing ray: it
  grows with the square of the distance, and steeply towards grazing angles;
* **quantization** (Khoshelham & Elberink, "Accuracy and Resolution of Kinect Depth Data for
  Indoor Mapping Applications", Sensors 12(2), 2012, eqs. 5-8): depth is computed from a disparity
  ``d = f b / z`` measured in steps of 1/8 pixel (f = 580 px, baseline b = 7.5 cm), so the depth
  resolution is ``dz = z^2 * step / (f b)``: 2.9 mm at 1 m, 7 cm at 5 m, as they measured;
* **missing pixels**: in the **projector's shadow** (a surface point that the projector, ``b`` to
  the side of the camera, cannot see behind a nearer one: the band beside an occluding edge of
  width ``f b (1/z_near - 1/z_far)`` pixels, on the side away from the projector; computed per image
  row from the exact depth); at **depth discontinuities** (the pattern smears across a jump: the
  pixels on both sides within ``edge_band_px`` *sensor* pixels, the silhouette included); at
  **grazing angles** (no return beyond ``grazing_deg``; normals estimated from the depth map itself,
  by one-sided finite differences of the back-projected points, towards the smoother neighbour);
  and **random holes** (speckle dropout).

Resolution. The sensor is taken at its own resolution (``focal_px``) and resampled to the views'
(nearest pixel, as our depth maps sample pixel centres): per-pixel sigma, quantization, grazing and
holes are unchanged by that; the edge band shrinks to ``edge_band_px * f / focal_px`` of our pixels
(``f`` the views' focal length), so a pixel beside a jump is missing with that probability (the
jump's position within the pixel is unknown), and the shadow is computed in our pixels directly.

Units. Our depth maps are in normalized units: objects fit the unit cube and are seen from about 2
units. ``metres_per_unit`` (0.5) maps them to a tabletop capture: a 50 cm object seen from 1 m, the
range the model was measured at; depth is converted to metres, noised and quantized there, and
converted back (the baseline too: 0.15 units). Lateral noise (about a pixel at the sensor's
resolution) is not modelled. On our 64² renders (a chair, car, lamp and table, 8 r2n2 views each)
the defaults leave 5-13 % of the object's pixels missing and a residual std of 0.004-0.006 units.

Applied only to the views given to a refinement (``read_views(..., evidence=...)`` with
``evidence.depth == "noisy"``), seeded like the view choice, never to the ground truth. 0 means
missing, as in every depth map of the project.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.checks import check_shape
from core.configs import require


@dataclass(frozen=True)
class DepthNoiseModel:
    """A structured-light depth sensor (module docstring); defaults: first-generation Kinect."""

    metres_per_unit: float = 0.5
    """Metres per normalized unit: 0.5 puts the unit-cube object 1 m from the sensor (2 units)."""
    sigma_base_m: float = 0.0012
    """Constant part of the axial noise sigma, metres (Nguyen et al. 2012)."""
    sigma_quadratic_m: float = 0.0019
    """Coefficient of ``(z - sigma_offset_m)^2`` in the axial sigma, metres per square metre."""
    sigma_offset_m: float = 0.4
    """Distance (metres) at which the quadratic part of the sigma vanishes (the sensor's near limit)."""
    sigma_angle_m: float = 0.0001
    """Coefficient of the angular term ``theta^2 / (pi/2 - theta)^2 / sqrt(z)`` of the sigma, metres."""
    focal_px: float = 580.0
    """The sensor's focal length in its own (IR camera) pixels, for the disparity quantization."""
    baseline_m: float = 0.075
    """Projector-camera baseline, metres."""
    disparity_step_px: float = 0.125
    """Disparity resolution in sensor pixels (Kinect: 1/8 px); 0: no quantization."""
    grazing_deg: float = 75.0
    """Surfaces seen at a larger angle between normal and viewing ray return nothing."""
    discontinuity_units: float = 0.05
    """A jump in depth larger than this between 4-neighbours (normalized units; 2.5 cm at the
    default scale) is an occluding edge."""
    edge_band_px: float = 1.0
    """Width, in the sensor's pixels, of the band on both sides of an occluding edge (the silhouette
    included) that returns nothing."""
    projector_side: int = 1
    """+1: the projector is on the camera's +x side (image right), -1: on its left; the shadow of an
    occluding edge falls on the other side."""
    dropout: float = 0.01
    """Probability that any other pixel is missing (random holes)."""

    def __post_init__(self) -> None:
        require(self.metres_per_unit > 0, f"metres_per_unit must be > 0, got {self.metres_per_unit}")
        require(min(self.sigma_base_m, self.sigma_quadratic_m, self.sigma_angle_m) >= 0, "noise sigmas must be >= 0")
        require(self.focal_px > 0 and self.baseline_m > 0, "focal_px and baseline_m must be > 0")
        require(self.disparity_step_px >= 0, f"disparity_step_px must be >= 0, got {self.disparity_step_px}")
        require(0 < self.grazing_deg <= 90, f"grazing_deg must be in (0, 90], got {self.grazing_deg}")
        require(self.discontinuity_units > 0, f"discontinuity_units must be > 0, got {self.discontinuity_units}")
        require(self.edge_band_px >= 0, f"edge_band_px must be >= 0, got {self.edge_band_px}")
        require(self.projector_side in (-1, 1), f"projector_side must be -1 or 1, got {self.projector_side}")
        require(0 <= self.dropout < 1, f"dropout must be in [0, 1), got {self.dropout}")

    def sigma_m(self, z_m: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Axial noise sigma (metres) at distance ``z_m`` (metres) and incidence angle ``theta`` (radians)."""
        z_m = np.maximum(np.asarray(z_m, np.float64), 1e-6)
        theta = np.clip(np.asarray(theta, np.float64), 0.0, np.pi / 2 - 1e-3)
        angular = self.sigma_angle_m / np.sqrt(z_m) * theta**2 / (np.pi / 2 - theta) ** 2
        return self.sigma_base_m + self.sigma_quadratic_m * (z_m - self.sigma_offset_m) ** 2 + angular

    def sigma(self, z: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Axial noise sigma in normalized units at z-depth ``z`` (units) and angle ``theta`` (radians)."""
        return self.sigma_m(np.asarray(z) * self.metres_per_unit, theta) / self.metres_per_unit

    def quantize(self, z: np.ndarray) -> np.ndarray:
        """z-depth (units) as the sensor reports it: through a disparity rounded to ``disparity_step_px``."""
        if self.disparity_step_px == 0:
            return np.asarray(z, np.float64)
        fb = self.focal_px * self.baseline_m
        z_m = np.maximum(np.asarray(z, np.float64) * self.metres_per_unit, 1e-6)
        steps = np.maximum(np.rint(fb / z_m / self.disparity_step_px), 1.0)
        return fb / (steps * self.disparity_step_px) / self.metres_per_unit

    def resolution(self, z: np.ndarray) -> np.ndarray:
        """Depth step (units) between consecutive disparities at z-depth ``z`` (units): ``z^2 step / (f b)``."""
        z_m = np.asarray(z, np.float64) * self.metres_per_unit
        return z_m**2 * self.disparity_step_px / (self.focal_px * self.baseline_m) / self.metres_per_unit


def _smoother_difference(points: np.ndarray, axis: int) -> np.ndarray:
    """(H, W, 3) one-sided difference of ``points`` along ``axis`` (0: rows, 1: columns), towards the
    neighbour of nearer depth, so that a jump on one side does not tilt the normal; NaN at the image
    border and where both neighbours are missing."""
    ahead, behind = np.full_like(points, np.nan), np.full_like(points, np.nan)
    forward = np.diff(points, axis=axis)
    if axis == 1:
        ahead[:, :-1], behind[:, 1:] = forward, forward
    else:
        ahead[:-1], behind[1:] = forward, forward
    jump_ahead = np.nan_to_num(np.abs(ahead[..., 2]), nan=np.inf)
    jump_behind = np.nan_to_num(np.abs(behind[..., 2]), nan=np.inf)
    return np.where((jump_ahead <= jump_behind)[..., None], ahead, behind)


def incidence_angles(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) angle (radians) between the surface normal, estimated from ``depth`` (H, W) itself (one-
    sided differences towards the smoother neighbour), and the viewing ray, for intrinsics ``K``
    (3, 3); NaN where no neighbour along a row or a column is known."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    z = np.where(depth > 0, depth, np.nan).astype(np.float64)
    points = rays * z[..., None]
    normal = np.cross(_smoother_difference(points, 1), _smoother_difference(points, 0))
    cosine = np.abs(np.einsum("hwc,hwc->hw", normal, rays)) / (np.linalg.norm(normal, axis=-1) * np.linalg.norm(rays, axis=-1))
    return np.arccos(np.clip(cosine, 0.0, 1.0))


def jump_distance(depth: np.ndarray, jump: float) -> np.ndarray:
    """(H, W) distance in pixels (4-neighbour steps; 1: next to it) of each known pixel of ``depth``
    (H, W) from the nearest jump larger than ``jump`` between 4-neighbours, a jump to or from missing
    (0) included; inf without jumps, 0 on missing pixels."""
    from scipy.ndimage import distance_transform_cdt

    known = depth > 0
    beside = np.zeros(depth.shape, bool)
    for axis in (0, 1):
        a, b = np.moveaxis(depth, axis, 0), np.moveaxis(known, axis, 0)
        step = (np.abs(a[1:] - a[:-1]) > jump) | (b[1:] != b[:-1])
        here = np.moveaxis(beside, axis, 0)
        here[1:] |= step
        here[:-1] |= step
    beside &= known
    if not beside.any():
        return np.where(known, np.inf, 0.0)
    return np.where(known, distance_transform_cdt(~beside, metric="taxicab") + 1.0, 0.0)


def projector_shadow(depth: np.ndarray, disparity_px: float, side: int = 1) -> np.ndarray:
    """(H, W) bool: known pixels of ``depth`` (H, W) that a projector on the camera's ``side`` (+1:
    +x) cannot see; ``disparity_px``: focal length (pixels) x baseline (depth units). A point at column
    ``u`` and depth ``z`` lies on the projector's ray ``u - disparity_px / z``; it is hidden when a
    point further towards the projector in its row lies on a ray beyond it (a nearer surface crosses
    the projector's line of sight to it). The shadow beside an edge from ``z_near`` to ``z_far`` is
    ``disparity_px (1/z_near - 1/z_far)`` pixels wide."""
    if side < 0:
        return projector_shadow(depth[:, ::-1], disparity_px, 1)[:, ::-1]
    known = depth > 0
    u = np.arange(depth.shape[1], dtype=np.float64) + 0.5
    ray = np.where(known, u[None] - disparity_px / np.where(known, depth, 1.0), np.inf)
    nearest_beyond = np.minimum.accumulate(ray[:, ::-1], axis=1)[:, ::-1]  # min over columns >= u
    beyond = np.concatenate([nearest_beyond[:, 1:], np.full((depth.shape[0], 1), np.inf)], axis=1)
    return known & (beyond < ray - 1e-9)


def noisy_depth(depth: np.ndarray, K: np.ndarray, model: DepthNoiseModel, rng: np.random.Generator) -> np.ndarray:
    """The z-depth maps ``depth`` (N, H, W) (normalized units, 0 = none) of views with intrinsics ``K``
    (N, 3, 3) as ``model``'s sensor returns them (module docstring): float32, 0 where missing.
    Deterministic for the state of ``rng``; ``depth`` is not modified."""
    sizes: dict[str, int] = {}
    check_shape("depth", depth, "N H W", sizes)
    check_shape("K", K, "N 3 3", sizes)
    out = np.zeros(depth.shape, np.float32)
    grazing = np.deg2rad(model.grazing_deg)
    for k, (exact, K_k) in enumerate(zip(np.asarray(depth, np.float64), np.asarray(K, np.float64))):
        known = exact > 0
        theta = incidence_angles(exact, K_k)
        noise = rng.standard_normal(exact.shape) * model.sigma(exact, np.nan_to_num(theta, nan=0.0))
        measured = model.quantize(np.maximum(exact + noise, 1e-6))
        holes = rng.random(exact.shape) < model.dropout
        band = model.edge_band_px * K_k[0, 0] / model.focal_px  # in our pixels
        smeared = rng.random(exact.shape) < np.clip(band - (jump_distance(exact, model.discontinuity_units) - 1), 0, 1)
        disparity = K_k[0, 0] * model.baseline_m / model.metres_per_unit  # our pixels x units
        shadow = projector_shadow(exact, disparity, model.projector_side)
        missing = ~known | holes | smeared | shadow | (theta > grazing)
        out[k] = np.where(missing, 0.0, measured)
    return out
