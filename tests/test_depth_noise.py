"""Issue 41, "Realistic depth": the structured-light depth-noise model (render/inverse/depth_noise.py).

Statistics of the noisy depth against the exact one, on depth maps of known planes: residual std
per distance against the documented sigma(z), the disparity lattice, holes, missing pixels at
discontinuities and grazing angles, seeds.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.ndimage import binary_erosion

from core.errors import InputError
from render import cameras
from render.inverse.depth_noise import DepthNoiseModel, incidence_angles, noisy_depth

SIZE = 64
#: The model without missing pixels or quantization: its Gaussian part alone.
GAUSSIAN = DepthNoiseModel(disparity_step_px=0.0, dropout=0.0, edge_band_px=0)


def intrinsics(n: int = 1) -> np.ndarray:
    return np.repeat(cameras.intrinsics_from_fov(49.13, SIZE, SIZE)[None], n, axis=0)


def rays() -> np.ndarray:
    """(H, W, 3) pixel-centre rays (x/z, y/z, 1) of :func:`intrinsics`."""
    K = intrinsics()[0]
    u, v = np.meshgrid(np.arange(SIZE) + 0.5, np.arange(SIZE) + 0.5)
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


def plane(z: float, tilt_deg: float = 0.0) -> np.ndarray:
    """(H, W) z-depth of the plane Z - tan(tilt) X = z (through (0, 0, z), turned by ``tilt_deg``
    about the camera's y axis); 0 where the rays miss it (or meet it beyond 20 units)."""
    t = np.tan(np.deg2rad(tilt_deg))
    denominator = 1.0 - rays()[..., 0] * t
    depth = np.where(denominator > 0, z / np.maximum(denominator, 1e-9), 0.0)
    return np.where(depth < 20, depth, 0.0)


def true_incidence_deg(tilt_deg: float) -> np.ndarray:
    """(H, W) angle between the plane's normal (-tan(tilt), 0, 1) and each pixel's ray, degrees."""
    normal = np.array([-np.tan(np.deg2rad(tilt_deg)), 0.0, 1.0])
    r = rays()
    cosine = np.abs(r @ normal) / (np.linalg.norm(normal) * np.linalg.norm(r, axis=-1))
    return np.rad2deg(np.arccos(cosine))


def test_residual_std_per_distance_is_the_documented_sigma():
    distances = np.array([1.2, 2.0, 3.0, 5.0, 8.0])
    depth = np.stack([plane(z) for z in distances])
    noisy = noisy_depth(depth, intrinsics(len(distances)), GAUSSIAN, np.random.default_rng(0))
    for z, exact, measured in zip(distances, depth, noisy):
        residual = (measured - exact)[2:-2, 2:-2]
        want = GAUSSIAN.sigma(z, 0.0)
        assert abs(residual.std() / want - 1) < 0.06, (z, residual.std(), want)  # 3600 samples: 1.2 % std error
        assert abs(residual.mean()) < 4 * want / 60
    # quadratic in the distance (metres: 0.0012 + 0.0019 (z - 0.4)^2), in our units at 0.5 m / unit
    assert GAUSSIAN.sigma_m(1.0, 0.0) == pytest.approx(0.0012 + 0.0019 * 0.36)
    assert GAUSSIAN.sigma(2.0, 0.0) == pytest.approx((0.0012 + 0.0019 * 0.36) / 0.5)
    assert GAUSSIAN.sigma(8.0, 0.0) > 10 * GAUSSIAN.sigma(2.0, 0.0)


def test_sigma_grows_towards_grazing_angles():
    model = DepthNoiseModel()
    angles = np.deg2rad([0, 30, 60, 70])
    sigmas = model.sigma(2.0, angles)
    assert np.all(np.diff(sigmas) > 0) and sigmas[-1] > 1.5 * sigmas[0]
    # angles estimated from the depth map itself
    for tilt in (0.0, 30.0, 60.0):
        theta = np.rad2deg(incidence_angles(plane(2.0, tilt), intrinsics()[0]))
        assert np.allclose(theta[1:-1, 1:-1], true_incidence_deg(tilt)[1:-1, 1:-1], atol=0.05)


def test_depth_lies_on_the_disparity_lattice_with_the_documented_steps():
    model = replace(GAUSSIAN, disparity_step_px=0.125, sigma_base_m=0.0, sigma_quadratic_m=0.0, sigma_angle_m=0.0)
    depth = np.linspace(1.5, 3.0, SIZE * SIZE).reshape(1, SIZE, SIZE)  # dense: every level is hit
    noisy = noisy_depth(depth, intrinsics(), model, np.random.default_rng(0))[0].astype(np.float64)
    known = noisy > 0
    fb = model.focal_px * model.baseline_m
    disparity = fb / (noisy[known] * model.metres_per_unit) / model.disparity_step_px
    assert np.allclose(disparity, np.rint(disparity), atol=1e-3)  # whole steps of 1/8 px
    levels = np.unique(noisy[known].astype(np.float32)).astype(np.float64)
    steps = np.diff(levels)
    mids = 0.5 * (levels[1:] + levels[:-1])
    assert len(levels) > 100 and np.allclose(steps, model.resolution(mids), rtol=0.02)  # dz = z^2 step / (f b)
    assert np.abs(noisy[known] - depth[0][known]).max() <= 0.51 * model.resolution(depth[0][known]).max()
    assert model.resolution(2.0) * model.metres_per_unit == pytest.approx(0.0029, rel=0.02)  # 2.9 mm at 1 m


def test_random_holes_have_the_documented_rate():
    model = replace(GAUSSIAN, dropout=0.05)
    depth = np.stack([plane(2.0)] * 4)
    noisy = noisy_depth(depth, intrinsics(4), model, np.random.default_rng(1))
    missing = (noisy == 0).mean()
    n = depth.size
    assert abs(missing - 0.05) < 4 * np.sqrt(0.05 * 0.95 / n)


def step_scene() -> np.ndarray:
    """(H, W) a plane at z = 2 (columns 8-39) and one at z = 4 (columns 40-): a jump of 2 units;
    background (0) left of column 8."""
    depth = plane(2.0)
    depth[:, 40:] = 4.0
    depth[:, :8] = 0.0
    return depth


def test_pixels_beside_depth_discontinuities_and_the_silhouette_are_missing():
    focal = intrinsics()[0, 0, 0]
    native = replace(GAUSSIAN, focal_px=focal, edge_band_px=1.0)  # a sensor of the views' resolution
    noisy = noisy_depth(step_scene()[None], intrinsics(), native, np.random.default_rng(0))[0]
    assert (noisy[:, [8, 39, 40]] == 0).all()  # both sides of the jump, the silhouette's first pixel
    assert (noisy[:, :8] == 0).all()  # background stays missing
    assert (noisy[:, 9:39] > 0).all() and (noisy[:, 41:] > 0).all()  # projector on the right: no shadow
    wider = noisy_depth(step_scene()[None], intrinsics(), replace(native, edge_band_px=2.0), np.random.default_rng(0))[0]
    assert (wider[:, [9, 38, 41]] == 0).all() and (wider[:, 10:38] > 0).all()
    # a sensor of 4x the views' resolution: a band of 1 sensor pixel is a quarter of ours, so a
    # pixel beside a jump is missing with probability 1/4
    fine = replace(native, focal_px=4 * focal)
    noisy = noisy_depth(np.stack([step_scene()] * 8), intrinsics(8), fine, np.random.default_rng(0))
    beside = noisy[:, :, [8, 39, 40]]
    assert abs((beside == 0).mean() - 0.25) < 4 * np.sqrt(0.25 * 0.75 / beside.size)
    assert (noisy[:, :, 9:39] > 0).all()


@pytest.mark.parametrize("side", [1, -1])
def test_the_projector_shadow_falls_behind_the_nearer_surface_with_its_documented_width(side):
    model = replace(GAUSSIAN, projector_side=side)
    noisy = noisy_depth(step_scene()[None], intrinsics(), model, np.random.default_rng(0))[0]
    disparity = intrinsics()[0, 0, 0] * model.baseline_m / model.metres_per_unit
    width = disparity * (1 / 2.0 - 1 / 4.0)  # about 2.6 pixels
    shadowed = (noisy[:, 40:] == 0).sum(axis=1)
    if side == 1:  # the far surface lies on the projector's side of the edge: lit
        assert (shadowed == 0).all()
    else:
        assert (np.abs(shadowed - width) <= 1).all() and shadowed.mean() >= 2
        first = np.argmax(noisy[:, 40:] > 0, axis=1)
        assert (first == shadowed).all()  # the shadow is the band next to the edge
    assert (noisy[:, 8:40] > 0).all()  # the nearer surface is always lit


@pytest.mark.parametrize("tilt", [50.0, 70.0])
def test_grazing_surfaces_return_nothing(tilt):
    depth = plane(2.0, tilt)
    noisy = noisy_depth(depth[None], intrinsics(), replace(GAUSSIAN, discontinuity_units=100.0), np.random.default_rng(0))[0]
    theta = true_incidence_deg(tilt)
    inner = binary_erosion(depth > 0, np.ones((3, 3), bool), border_value=0)  # normals need the neighbours
    grazing, facing = inner & (theta > GAUSSIAN.grazing_deg + 0.2), inner & (theta < GAUSSIAN.grazing_deg - 0.2)
    assert (noisy[grazing] == 0).all() and (noisy[facing] > 0).all()
    assert facing.sum() > 1000 and (grazing.sum() > 100 or tilt < 60)


def test_seeded_reproducible_and_the_exact_depth_untouched():
    depth = np.stack([plane(2.0, 20.0), plane(3.0)])
    before = depth.copy()
    model = DepthNoiseModel()
    a = noisy_depth(depth, intrinsics(2), model, np.random.default_rng(7))
    b = noisy_depth(depth, intrinsics(2), model, np.random.default_rng(7))
    c = noisy_depth(depth, intrinsics(2), model, np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.array_equal(depth, before) and a.dtype == np.float32


def test_bad_settings_and_shapes_are_refused():
    with pytest.raises(InputError, match="dropout"):
        DepthNoiseModel(dropout=1.5)
    with pytest.raises(ValueError):
        noisy_depth(np.ones((2, 8, 8)), intrinsics(1), DepthNoiseModel(), np.random.default_rng(0))
