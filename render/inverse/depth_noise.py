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
* **missing pixels**: at **depth discontinuities** (the projector's pattern is shadowed or smeared
  at occluding edges: both sides of a jump, the silhouette included, lose their returns), at
  **grazing angles** (no return beyond ``grazing_deg``; normals estimated from the depth map itself,
  by finite differences of the back-projected points), and **random holes** (speckle dropout).

Units. Our depth maps are in normalized units: objects fit the unit cube and are seen from about 2
units. ``metres_per_unit`` (0.5) maps them to a tabletop capture: a 50 cm object seen from 1 m, the
range the model was measured at; depth is converted to metres, noised and quantized there, and
converted back. Lateral noise (about a pixel at the sensor's resolution) is not modelled.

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
    default scale) is an occluding edge: the pixels on both sides of it are missing."""
    edge_band_px: int = 1
    """Pixels within this distance of an occluding edge (the silhouette included) are missing."""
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


def incidence_angles(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) angle (radians) between the surface normal, estimated from ``depth`` (H, W) itself, and
    the viewing ray, for intrinsics ``K`` (3, 3); NaN where a neighbour needed is missing (0)."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    z = np.where(depth > 0, depth, np.nan).astype(np.float64)
    points = rays * z[..., None]
    du = np.full_like(points, np.nan)
    dv = np.full_like(points, np.nan)
    du[:, 1:-1] = points[:, 2:] - points[:, :-2]
    dv[1:-1] = points[2:] - points[:-2]
    normal = np.cross(du, dv)
    cosine = np.abs(np.einsum("hwc,hwc->hw", normal, rays)) / (np.linalg.norm(normal, axis=-1) * np.linalg.norm(rays, axis=-1))
    return np.arccos(np.clip(cosine, 0.0, 1.0))


def occluding_edges(depth: np.ndarray, jump: float, band: int) -> np.ndarray:
    """(H, W) bool: pixels within ``band`` of a jump larger than ``jump`` between 4-neighbours of
    ``depth`` (H, W), a jump to or from missing (0) included."""
    from scipy.ndimage import binary_dilation

    known = depth > 0
    edge = np.zeros(depth.shape, bool)
    for axis in (0, 1):
        a, b = np.moveaxis(depth, axis, 0), np.moveaxis(known, axis, 0)
        step = (np.abs(a[1:] - a[:-1]) > jump) | (b[1:] != b[:-1])
        here = np.moveaxis(edge, axis, 0)
        here[1:] |= step
        here[:-1] |= step
    if band == 0:
        return np.zeros(depth.shape, bool)
    if band > 1:
        edge = binary_dilation(edge, iterations=band - 1)
    return edge & known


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
        missing = ~known | holes | (theta > grazing) | occluding_edges(exact, model.discontinuity_units, model.edge_band_px)
        out[k] = np.where(missing, 0.0, measured)
    return out
