"""Viewpoint samplers: ranges, statistics, reproducibility, explicit poses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from render import cameras
from core.errors import InputError
from render.viewpoints import (
    R2N2_DISTANCE_RATIO, R2N2_DISTANCE_SCALE, ViewpointConfig, from_spherical, load_poses, sample_viewpoints,
)


def test_sphere_is_uniform():
    v = sample_viewpoints(ViewpointConfig(kind="sphere", count=20000, distance=1.5), seed=0)
    assert v.T.shape == (20000, 3, 4)
    np.testing.assert_allclose(v.distance, 1.5)
    dirs = cameras.spherical_to_position(v.azimuth_deg, v.elevation_deg, 1.0)
    np.testing.assert_allclose(dirs.mean(axis=0), 0.0, atol=0.03)  # mean of a uniform sphere: 0
    np.testing.assert_allclose(np.cov(dirs.T), np.eye(3) / 3.0, atol=0.02)  # covariance I/3
    assert v.azimuth_deg.min() >= 0.0 and v.azimuth_deg.max() < 360.0


def test_cameras_look_at_origin_from_their_position():
    v = sample_viewpoints(ViewpointConfig(kind="sphere", count=50, distance=2.0), seed=1)
    for k in range(50):
        T = v.T[k]
        np.testing.assert_allclose(T[:2, 3], 0.0, atol=1e-9)  # origin on the optical axis
        np.testing.assert_allclose(T[2, 3], 2.0, atol=1e-9)
        expected = cameras.spherical_to_position(v.azimuth_deg[k], v.elevation_deg[k], v.distance[k])
        np.testing.assert_allclose(cameras.camera_center(T), expected, atol=1e-9)


def test_ring():
    v = sample_viewpoints(ViewpointConfig(kind="ring", count=8, elevation_deg=20.0, distance=3.0), seed=0)
    np.testing.assert_allclose(v.elevation_deg, 20.0)
    np.testing.assert_allclose(v.azimuth_deg, np.arange(8) * 45.0)
    shifted = sample_viewpoints(ViewpointConfig(kind="ring", count=8, random_start=True), seed=4)
    np.testing.assert_allclose(np.diff(shifted.azimuth_deg) % 360.0, 45.0)
    assert shifted.azimuth_deg[0] != 0.0


def test_r2n2_ranges():
    v = sample_viewpoints(ViewpointConfig(kind="r2n2", count=5000, r2n2_framing="fixed"), seed=3)
    lo, hi = (r * R2N2_DISTANCE_SCALE * 3.0 ** 0.5 for r in R2N2_DISTANCE_RATIO)
    assert 25.0 <= v.elevation_deg.min() < 25.1 and 29.9 < v.elevation_deg.max() <= 30.0
    assert lo <= v.distance.min() < lo + 0.01 and hi - 0.01 < v.distance.max() <= hi
    assert v.azimuth_deg.min() < 1.0 and v.azimuth_deg.max() > 359.0
    assert abs(np.mean(v.elevation_deg) - 27.5) < 0.1  # uniform in degrees, as Choy et al.


def test_band_is_uniform_on_the_band():
    v = sample_viewpoints(ViewpointConfig(kind="band", count=20000, elevation_range=(-10.0, 40.0)), seed=5)
    assert v.elevation_deg.min() >= -10.0 and v.elevation_deg.max() <= 40.0
    s = np.sin(np.radians(v.elevation_deg))  # uniform area on the sphere: sin(elevation) is uniform
    lo, hi = np.sin(np.radians(-10.0)), np.sin(np.radians(40.0))
    assert abs(s.mean() - (lo + hi) / 2) < 0.01 and abs(s.var() - (hi - lo) ** 2 / 12) < 0.01
    with pytest.raises(InputError, match="elevation_range"):
        sample_viewpoints(ViewpointConfig(kind="band", elevation_range=(50.0, 10.0)), seed=0)


@pytest.mark.parametrize("kind", ["sphere", "band", "r2n2", "ring"])
def test_reproducible_by_seed(kind):
    cfg = ViewpointConfig(kind=kind, count=10, random_start=True)
    a, b, c = (sample_viewpoints(cfg, s, object_diagonal=1.3) for s in (7, 7, 8))
    np.testing.assert_array_equal(a.T, b.T)
    assert not np.allclose(a.T, c.T)


def test_poses_file(tmp_path):
    path = tmp_path / "poses.json"
    path.write_text(json.dumps([{"azimuth_deg": 90.0, "elevation_deg": 10.0, "distance": 2.0},
                                {"azimuth_deg": 200.0, "elevation_deg": -5.0, "distance": 1.5}]))
    v = sample_viewpoints(ViewpointConfig(kind="poses", poses_file=str(path)), seed=0)
    np.testing.assert_allclose(v.azimuth_deg, [90.0, 200.0])
    path2 = tmp_path / "poses_T.json"
    path2.write_text(json.dumps({"views": [{"T": t.tolist()} for t in v.T]}))
    v2 = load_poses(path2)
    np.testing.assert_allclose(v2.T, v.T)
    np.testing.assert_allclose(np.c_[v2.azimuth_deg, v2.elevation_deg, v2.distance],
                               np.c_[v.azimuth_deg, v.elevation_deg, v.distance], atol=1e-9)


def test_bad_poses_and_config(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("[{\"azimuth_deg\": 1}]")
    with pytest.raises(InputError, match="bad.json"):
        load_poses(bad)
    with pytest.raises(InputError, match="cannot read poses"):
        load_poses(tmp_path / "missing.json")
    with pytest.raises(InputError, match="poses_file"):
        sample_viewpoints(ViewpointConfig(kind="poses"), seed=0)
    with pytest.raises(InputError, match="count"):
        sample_viewpoints(ViewpointConfig(count=0), seed=0)
    with pytest.raises(ValueError, match="positive"):
        from_spherical([0.0], [0.0], [-1.0])


def test_r2n2_object_framing_scales_the_fixed_draws_by_the_diagonal():
    fixed = sample_viewpoints(ViewpointConfig(kind="r2n2", count=200, r2n2_framing="fixed"), seed=3)
    framed = sample_viewpoints(ViewpointConfig(kind="r2n2", count=200), seed=3, object_diagonal=1.2)
    np.testing.assert_allclose(framed.azimuth_deg, fixed.azimuth_deg)
    np.testing.assert_allclose(framed.distance, fixed.distance * 1.2 / 3.0 ** 0.5)
    floor = sample_viewpoints(ViewpointConfig(kind="r2n2", count=200), seed=3, object_diagonal=1.2, fit_distance=1.5)
    np.testing.assert_allclose(floor.distance, np.maximum(framed.distance, 1.5))
    with pytest.raises(ValueError, match="diagonal"):
        sample_viewpoints(ViewpointConfig(kind="r2n2"), seed=0)
