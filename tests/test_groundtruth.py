"""Occupancy ground truth: OccNet's file format, analytic shapes, winding number vs exact tests."""

from __future__ import annotations

import igl
import numpy as np
import pytest
import trimesh

from core.errors import InputError
from render.groundtruth import (
    GROUND_TRUTH_FILES, GroundTruthConfig, compute_ground_truth, ground_truth_normalized, normalization,
    normalize_mesh, read_points, occupancy, sample_near_surface, sample_surface, sample_uniform, winding_numbers,
    write_ground_truth,
)
from render.shapes import generate

SMALL = GroundTruthConfig(n_uniform=2001, n_training=3003, n_pointcloud=1005)


def test_files_have_occnet_keys_dtypes_shapes(tmp_path):
    mesh = trimesh.creation.box(extents=(2.0, 1.0, 0.5))
    mesh.apply_translation((3.0, -1.0, 0.5))
    gt = compute_ground_truth(mesh, SMALL, np.random.default_rng(0))
    write_ground_truth(tmp_path, gt)
    for name, n in (("points.npz", SMALL.n_uniform), ("points_surface.npz", SMALL.n_training)):
        with np.load(tmp_path / name) as f:
            assert set(f.files) == {"points", "occupancies", "loc", "scale"}
            assert f["points"].dtype == np.float16 and f["points"].shape == (n, 3)
            assert f["occupancies"].dtype == np.uint8 and f["occupancies"].shape == ((n + 7) // 8,)
            assert f["loc"].dtype == np.float32 and f["loc"].shape == (3,)
            assert f["scale"].dtype == np.float32 and f["scale"].shape == ()
            np.testing.assert_allclose(f["loc"], (3.0, -1.0, 0.5))
            assert f["scale"] == 2.0
            # im2mesh's PointsField: np.unpackbits(occupancies)[:N]
            occ = np.unpackbits(f["occupancies"])[: f["points"].shape[0]]
            labels = gt.occupancies if name == "points.npz" else gt.training_occupancies
            np.testing.assert_array_equal(occ.astype(bool), labels)
    with np.load(tmp_path / "pointcloud.npz") as f:
        assert set(f.files) == {"points", "normals", "loc", "scale"}
        assert f["points"].dtype == np.float16 and f["points"].shape == (SMALL.n_pointcloud, 3)
        assert f["normals"].dtype == np.float16 and f["normals"].shape == (SMALL.n_pointcloud, 3)
    data = read_points(tmp_path / "points.npz")
    assert np.abs(data["points"]).max() <= 0.55
    np.testing.assert_array_equal(data["occupancies"], gt.occupancies)


def test_reader_returns_the_normalization(tmp_path):
    gt = compute_ground_truth(generate("chair", 0), SMALL, np.random.default_rng(1))
    write_ground_truth(tmp_path, gt)
    data = read_points(tmp_path / "points.npz")
    np.testing.assert_array_equal(data["occupancies"], gt.occupancies)
    np.testing.assert_allclose(data["loc"], gt.loc)


def test_sphere_and_box_occupancy_match_analytic():
    rng = np.random.default_rng(2)
    points = sample_uniform(20000, 0.1, rng).astype(np.float64)
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.4)
    inside = occupancy(sphere.vertices, sphere.faces, points)
    r = np.linalg.norm(points, axis=1)
    far = np.abs(r - 0.4) > 2e-3  # beyond the facets' deviation from the true sphere
    np.testing.assert_array_equal(inside[far], r[far] < 0.4)
    half = np.array([0.4, 0.25, 0.15])
    box = trimesh.creation.box(extents=2 * half)
    inside = occupancy(box.vertices, box.faces, points)
    np.testing.assert_array_equal(inside, (np.abs(points) < half).all(axis=1))
    # occupancy fraction of the stored uniform points = box volume / cube volume
    gt = compute_ground_truth(box, GroundTruthConfig(n_uniform=20000, n_training=10, n_pointcloud=10), rng)
    expected = np.prod(2 * half / 0.8) / 1.1 ** 3  # normalized: largest edge 0.8 -> 1
    assert abs(gt.occupancies.mean() - expected) < 4 * np.sqrt(expected * (1 - expected) / 20000)


@pytest.mark.parametrize("category", ["chair", "car", "lamp", "vessel"])
def test_fast_winding_number_agrees_with_exact_containment(category):
    mesh = generate(category, 3)
    assert mesh.is_watertight
    loc, scale = normalization(mesh)
    v = (mesh.vertices - loc) / scale
    points = sample_uniform(20000, 0.1, np.random.default_rng(3)).astype(np.float64)
    fast = occupancy(v, mesh.faces, points)
    exact = igl.winding_number(v, np.asarray(mesh.faces, np.int64), points) > 0.5  # naive O(N F)
    assert (fast == exact).mean() >= 0.999
    rays = trimesh.Trimesh(v, mesh.faces).contains(points[:4000])  # ray-parity containment
    assert (fast[:4000] == rays).mean() >= 0.995


def test_surface_points_lie_on_mesh_with_outward_normals():
    mesh = generate("table", 4)
    loc, scale = normalization(mesh)
    v = (mesh.vertices - loc) / scale
    points, normals = sample_surface(v, mesh.faces, 500, np.random.default_rng(4))
    _, distance, _ = trimesh.proximity.closest_point(trimesh.Trimesh(v, mesh.faces), points)
    assert distance.max() < 1e-4
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    outside = occupancy(v, mesh.faces, points + 1e-3 * normals)
    inside = occupancy(v, mesh.faces, points - 1e-3 * normals)
    assert (~outside).mean() > 0.97 and inside.mean() > 0.97


def test_near_surface_points_spread_by_sigma():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.4)
    sigma = 0.01
    points = sample_near_surface(sphere.vertices, sphere.faces, 20000, sigma, np.random.default_rng(5))
    distance = np.abs(np.linalg.norm(points, axis=1) - 0.4)
    assert abs(distance.mean() / (sigma * np.sqrt(2 / np.pi)) - 1) < 0.05  # half-normal mean


def test_non_watertight_input_gets_sane_labels():
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    top = box.face_normals[:, 2] > 0.5
    open_box = trimesh.Trimesh(box.vertices, box.faces[~top], process=False)  # lid removed
    assert not open_box.is_watertight
    rng = np.random.default_rng(6)
    lower = rng.uniform(-0.45, 0.45, (2000, 3)) * [1, 1, 0.5] - [0, 0, 0.2]
    assert occupancy(open_box.vertices, open_box.faces, lower).all()
    outer = rng.uniform(-1, 1, (4000, 3))
    outer = outer[np.abs(outer).max(axis=1) > 0.55]
    assert not occupancy(open_box.vertices, open_box.faces, outer).any()
    # two overlapping, never united boxes (a ShapeNet-style soup): the overlap stays inside
    other = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    other.apply_translation((0.5, 0, 0))
    soup = trimesh.util.concatenate([box, other])
    q = np.array([[0.25, 0, 0], [-0.25, 0, 0], [0.75, 0, 0], [1.2, 0, 0]])
    np.testing.assert_array_equal(occupancy(soup.vertices, soup.faces, q), [True, True, True, False])
    assert winding_numbers(soup.vertices, soup.faces, q[:1])[0] == pytest.approx(2.0, abs=1e-6)


def test_deterministic_for_a_seed_and_config_checked():
    mesh = generate("lamp", 2)
    a = compute_ground_truth(mesh, SMALL, np.random.default_rng(7))
    b = compute_ground_truth(mesh, SMALL, np.random.default_rng(7))
    np.testing.assert_array_equal(a.training_points, b.training_points)
    np.testing.assert_array_equal(a.occupancies, b.occupancies)
    with pytest.raises(InputError, match="n_uniform"):
        GroundTruthConfig(n_uniform=0)
    with pytest.raises(InputError, match="surface_fraction"):
        GroundTruthConfig(surface_fraction=1.5)


def test_bad_input_raises():
    with pytest.raises(InputError, match="NaN"):
        occupancy(np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), np.array([[0, 1, 2]]), np.zeros((1, 3)))
    with pytest.raises(InputError, match=r"points must be \(N, 3\)"):
        occupancy(np.eye(3), np.array([[0, 1, 2]]), np.zeros((4, 2)))
    with pytest.raises(InputError, match="faces"):
        winding_numbers(np.eye(3), np.zeros((0, 3), int), np.zeros((1, 3)))
    with pytest.raises(InputError, match="zero surface area"):
        sample_surface(np.zeros((3, 3)), np.array([[0, 1, 2]]), 10, np.random.default_rng(0))


def _open_mesh() -> trimesh.Trimesh:
    """A lamp with a band of faces removed: an open surface whose winding numbers vary continuously."""
    mesh = generate("lamp", 1).subdivide()
    keep = np.abs(mesh.triangles_center[:, 1] - np.median(mesh.triangles_center[:, 1])) > 0.02 * mesh.scale
    return trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)


@pytest.mark.parametrize("name", ["chair", "car", "airplane", "open lamp"])
def test_files_are_those_of_the_code_before_issue_42(tmp_path, name):
    """One winding-number call for both point sets, queries in Morton order: the files hold the
    arrays of the reference path (one call per set, given order), bit for bit."""
    mesh = _open_mesh() if name == "open lamp" else generate(name, 3)
    assert (name == "open lamp") != mesh.is_watertight
    config = GroundTruthConfig(n_uniform=20_000, n_training=20_000, n_pointcloud=5_000)
    unit, loc, scale = normalize_mesh(mesh)
    arrays = {}
    for reference in (False, True):
        gt = ground_truth_normalized(unit.vertices, unit.faces, loc, scale, config, np.random.default_rng([4, 1]),
                                     reference=reference)
        write_ground_truth(tmp_path / str(reference), gt)
        for file in GROUND_TRUTH_FILES:
            with np.load(tmp_path / str(reference) / file) as data:
                arrays[reference, file] = {key: data[key] for key in data.files}
    for file in GROUND_TRUTH_FILES:
        new, old = arrays[False, file], arrays[True, file]
        assert new.keys() == old.keys()
        for key in new:
            assert new[key].dtype == old[key].dtype, (file, key)
            np.testing.assert_array_equal(new[key], old[key], err_msg=f"{file}: {key}")
    with np.load(tmp_path / "False" / "points.npz") as data:
        inside = np.unpackbits(data["occupancies"])[: config.n_uniform].mean()
    assert 0.001 < inside < 0.6  # labels that can differ: neither all inside nor all outside


def test_winding_numbers_in_spatial_order_are_those_of_the_given_order():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.4)
    points = sample_uniform(5000, 0.1, np.random.default_rng(8)).astype(np.float64)
    given = winding_numbers(sphere.vertices, sphere.faces, points, spatial=False)
    np.testing.assert_array_equal(winding_numbers(sphere.vertices, sphere.faces, points), given)
    r = np.linalg.norm(points, axis=1)
    assert (given[r < 0.39] > 0.5).all() and (given[r > 0.41] < 0.5).all()
