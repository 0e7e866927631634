import math

import numpy as np
import pytest
import trimesh

from helpers_eval import box_mesh, ground_truth_of, icosphere, inside_box, inside_sphere, write_ground_truth
from recon.extraction import empty_mesh
from recon.metrics import (
    WORST_DISTANCE,
    GroundTruth,
    MetricsConfig,
    evaluate_mesh,
    fscore_column,
    iou,
    load_ground_truth,
    mesh_occupancy,
    nearest_neighbors,
    nearest_neighbors_brute,
    nearest_neighbors_scipy,
    point_cloud_metrics,
)
from recon.nearest import surface_tree
from render.groundtruth import spatial_order
from core.errors import InputError

FEW = MetricsConfig(n_surface_points=20_000)


def _spacing(area: float, n: int) -> float:
    """Typical distance from a surface point to the nearest of n samples on a surface of ``area``."""
    return 0.5 * math.sqrt(area / n)


def test_identical_meshes_are_perfect_up_to_the_sampling():
    """The prediction's surface samples are drawn independently of the ground truth's (seed 0
    against 1): each nearest-neighbour distance is then that of a Poisson process of density
    n / area on the surface, mean 0.5 sqrt(area / n), mean square area / (pi n), and
    P(d <= t) = 1 - exp(-pi t² n / area) (so F@1% is 0.983 here, not 1)."""
    mesh = icosphere(0.35, subdivisions=4)
    n = FEW.n_surface_points
    # ground truth occupancy as render/groundtruth decides it: the winding number of the same mesh
    truth = ground_truth_of(mesh, lambda p: mesh_occupancy(mesh, p), n_surface=n, seed=1)
    m = evaluate_mesh(mesh, truth, MetricsConfig(n_surface_points=n, seed=0))
    assert m.iou == 1.0 and not m.empty
    density = n / mesh.area
    assert m.accuracy == pytest.approx(_spacing(mesh.area, n), rel=0.03)  # measured 0.2%
    assert m.completeness == pytest.approx(_spacing(mesh.area, n), rel=0.03)
    assert m.chamfer_l1 == pytest.approx(_spacing(mesh.area, n), rel=0.03)
    assert m.chamfer_l2 == pytest.approx(1 / (math.pi * density), rel=0.05)  # measured 0.1%
    for t, f in m.fscore.items():
        assert f == pytest.approx(1 - math.exp(-math.pi * t * t * density), abs=0.005), t
    assert m.normal_consistency == pytest.approx(1.0, abs=1e-3)  # a neighbour across an edge: 0.9996
    # the same mesh moved by s along x: a point of the sphere at cos(angle to x) = c lies
    # |sqrt(r² + 2 r s c + s²) - r| from the sphere, and c is uniform on [-1, 1]
    r, s = 0.35, 0.04
    c = np.linspace(-1, 1, 200_001)
    expected = float(np.abs(np.sqrt(r * r + 2 * r * s * c + s * s) - r).mean())  # 0.0200: s / 2
    moved = evaluate_mesh(mesh.copy().apply_translation([s, 0, 0]), truth, MetricsConfig(n_surface_points=n, seed=0))
    tol = _spacing(mesh.area, n)  # the sampling's own distance, at most (added in quadrature, less)
    assert moved.accuracy == pytest.approx(expected, abs=tol)
    assert moved.completeness == pytest.approx(expected, abs=tol)
    assert moved.chamfer_l1 == pytest.approx(expected, abs=tol) and moved.chamfer_l1 > 3 * m.chamfer_l1


def test_concentric_spheres_analytic_iou_and_chamfer():
    r_pred, r_gt = 0.25, 0.3
    gt = icosphere(r_gt)
    truth = ground_truth_of(gt, inside_sphere(r_gt), n_points=40_000)
    m = evaluate_mesh(icosphere(r_pred), truth, FEW)
    assert m.iou == pytest.approx((r_pred / r_gt) ** 3, abs=0.02)
    tol = _spacing(4 * math.pi * r_gt**2, 20_000) + 1e-3  # nn-sample bias + icosphere facets
    gap = r_gt - r_pred
    assert m.accuracy == pytest.approx(gap, abs=tol)
    assert m.completeness == pytest.approx(gap, abs=tol)
    assert m.chamfer_l1 == pytest.approx(gap, abs=tol)
    assert m.chamfer_l2 == pytest.approx(gap**2, abs=2 * gap * tol)
    assert m.normal_consistency == pytest.approx(1.0, abs=2e-3)
    assert m.fscore[0.01] == 0.0 and m.fscore[0.02] == 0.0  # gap 0.05 > every threshold


def test_translated_cube_analytic_iou_and_chamfer():
    side, shift = 0.5, 0.1
    h = side / 2
    truth = ground_truth_of(box_mesh(side), inside_box(side), n_points=40_000, n_surface=50_000)
    m = evaluate_mesh(box_mesh(side, (shift, 0, 0)), truth, MetricsConfig(n_surface_points=50_000))
    assert m.iou == pytest.approx((side - shift) / (side + shift), abs=0.02)
    # Exact mean distance from the shifted cube's surface to the cube's surface (per face group):
    # +x face: shift; -x face (inside): E[min(shift, u, v)], u, v ~ U[0, h]; 4 sides: shift/side
    # of each lies outside with mean distance shift/2.
    inner = (h / 3) * (1 - (1 - shift / h) ** 3)
    expected = (side**2 * shift + side**2 * inner + 4 * side * shift * shift / 2) / (6 * side**2)
    tol = _spacing(6 * side**2, 50_000)
    assert m.accuracy == pytest.approx(expected, abs=tol)
    assert m.completeness == pytest.approx(expected, abs=tol)  # symmetric
    assert m.chamfer_l1 == pytest.approx(expected, abs=tol)


def test_empty_prediction_gets_worst_case_values():
    truth = ground_truth_of(icosphere(0.3, 3), inside_sphere(0.3), n_points=1000, n_surface=1000)
    m = evaluate_mesh(empty_mesh(), truth, FEW)
    assert m.empty and m.iou == 0.0
    assert m.chamfer_l1 == WORST_DISTANCE and m.accuracy == WORST_DISTANCE and m.chamfer_l2 == 3.0
    assert m.normal_consistency == -1.0 and set(m.fscore.values()) == {0.0}
    assert evaluate_mesh(None, truth, FEW).empty
    row = m.as_row()
    assert row["empty"] == 1.0 and row[fscore_column(0.01)] == 0.0


def test_kdtree_equals_brute_force():
    rng = np.random.default_rng(0)
    query, reference = rng.normal(size=(300, 3)), rng.normal(size=(500, 3))
    d_slow, i_slow = nearest_neighbors_brute(query, reference, chunk=64)
    for search in (nearest_neighbors, nearest_neighbors_scipy, lambda q, r: nearest_neighbors(q, surface_tree(r))):
        d_fast, i_fast = search(query, reference)
        np.testing.assert_array_equal(d_fast, d_slow)  # bit for bit: sqrt(dx² + dy² + dz²) in float64
        np.testing.assert_array_equal(i_fast, i_slow)
    # float32 inputs are searched in float64, as the reference does
    d32, _ = nearest_neighbors(query.astype(np.float32), reference.astype(np.float32))
    np.testing.assert_array_equal(d32, nearest_neighbors_scipy(query.astype(np.float32), reference.astype(np.float32))[0])
    assert nearest_neighbors(np.zeros((0, 3)), reference)[0].shape == (0,)
    # one reference point; a leaf's worth plus one; queries far outside the points' box
    for m in (1, 33):
        far = 100 * rng.normal(size=(50, 3))
        d_one, i_one = nearest_neighbors(far, reference[:m])
        np.testing.assert_array_equal(d_one, nearest_neighbors_brute(far, reference[:m])[0])
        assert i_one.max() < m
    with pytest.raises(ValueError, match=r"\(M, 3\)"):
        surface_tree(np.zeros((4, 2)))


def test_nearest_neighbors_on_degenerate_reference_sets():
    """Leaves whose best-fit plane is arbitrary (identical, collinear points), axis-aligned planes
    and a grid full of ties: distances still those of brute force, indices at those distances."""
    rng = np.random.default_rng(5)
    grid = np.stack(np.meshgrid(*[np.linspace(0, 1, 9)] * 3, indexing="ij"), -1).reshape(-1, 3)
    references = [np.zeros((100, 3)) + 0.3, np.outer(rng.random(200), [1, 2, 3]), grid,
                  np.c_[rng.random((300, 2)), np.zeros(300)],
                  np.r_[1e-6 * rng.normal(size=(100, 3)), 1e3 + rng.normal(size=(100, 3))]]
    queries = np.r_[rng.normal(size=(300, 3)), grid[::5] + 1e-3, 1e-4 * rng.normal(size=(50, 3))]
    for reference in references:
        d, i = nearest_neighbors(queries, reference)
        d_slow, _ = nearest_neighbors_brute(queries, reference)
        np.testing.assert_array_equal(d, d_slow)
        np.testing.assert_array_equal(np.sqrt(((queries - reference[i]) ** 2).sum(-1)), d_slow)


def test_spatial_order_is_a_permutation_along_a_z_curve():
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.5, 0.5, size=(5000, 3))
    order = spatial_order(points)
    np.testing.assert_array_equal(np.sort(order), np.arange(len(points)))
    # consecutive points in the order are close (a random order: ~0.66 apart on average)
    steps = np.linalg.norm(np.diff(points[order], axis=0), axis=1)
    assert np.median(steps) < 0.1
    # the 8 octants of the bounding box come one after the other (the curve's first level: the top
    # bits of the 10-bit cells of x, y, z, which are set from 512/1023 of the box on)
    lo, hi = points.min(axis=0), points.max(axis=0)
    octant = (points[order] >= lo + (hi - lo) * 512 / 1023) @ np.array([1, 2, 4])
    assert (np.diff(octant) != 0).sum() == 7
    assert spatial_order(np.zeros((0, 3))).shape == (0,)
    np.testing.assert_array_equal(spatial_order(np.ones((3, 3))), [0, 1, 2])  # a zero-size box: kept in order


def _blob(radius: float, noise: float, cells: int = 48, seed: int = 0):
    """Marching cubes of a sphere's distance plus smoothed noise (a poor prediction's kind of mesh)."""
    from scipy.ndimage import gaussian_filter
    from skimage.measure import marching_cubes

    axis = np.linspace(-0.55, 0.55, cells + 1)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    field = radius - np.sqrt(x**2 + y**2 + z**2)
    if noise:
        bumps = gaussian_filter(np.random.default_rng(seed).standard_normal(field.shape), 1.5)
        field += noise * bumps / bumps.std()
    vertices, faces, _, _ = marching_cubes(field, 0.0, spacing=(axis[1] - axis[0],) * 3)
    return trimesh.Trimesh(vertices - 0.55, faces, process=False)


def test_fast_metrics_equal_the_reference_implementation():
    """Today's path (:mod:`recon.nearest`, the ground truth's tree reused, winding numbers in
    Morton order) gives the
    values of the code before issue 42 (scipy KD-trees per call, queries in the given order), to
    the last bit, on good, poor, tiny and empty predictions. The ground truth is rounded to
    float16 as ``pointcloud.npz`` stores it, so it holds duplicate points (ties)."""
    gt_mesh = box_mesh(0.5, offset=(0.05, 0.0, 0.0))
    truth = ground_truth_of(gt_mesh, inside_box(0.5, (0.05, 0.0, 0.0)), n_points=20_000, n_surface=20_000)
    truth = GroundTruth(truth.points.astype(np.float16).astype(np.float32), truth.occupancies,
                        truth.surface_points.astype(np.float16).astype(np.float32),
                        truth.surface_normals.astype(np.float16).astype(np.float32))
    assert len(np.unique(truth.surface_points, axis=0)) < len(truth.surface_points)  # ties exist
    tiny = icosphere(0.03, 1)
    tiny.apply_translation((0.3, 0.3, 0.3))
    predictions = {
        "good": box_mesh(0.48, offset=(0.05, 0.01, 0.0)).subdivide().subdivide(),
        "enclosing sphere": _blob(0.45, 0.0),
        "noisy blob": _blob(0.4, 0.03),
        "tiny": tiny,
        "empty": empty_mesh(),
    }
    config = MetricsConfig(n_surface_points=20_000)
    for name, mesh in predictions.items():
        fast, reference = evaluate_mesh(mesh, truth, config), evaluate_mesh(mesh, truth, config, reference=True)
        assert fast == reference, name
        assert fast.empty == reference.empty == (name == "empty")
    assert truth.surface_tree() is truth.surface_tree()  # built once, for every prediction
    # the same values with a fresh truth (a tree built for this prediction alone)
    fresh = GroundTruth(truth.points, truth.occupancies, truth.surface_points, truth.surface_normals)
    assert evaluate_mesh(predictions["noisy blob"], fresh, config) == evaluate_mesh(predictions["noisy blob"], truth, config)


def test_kdtree_equals_brute_force_inside_an_enclosing_surface():
    # the build options' hard case: queries inside a sphere, almost equidistant from its points.
    rng = np.random.default_rng(1)
    sphere = rng.normal(size=(2000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    query = 0.05 * rng.normal(size=(400, 3))
    d_fast, i_fast = nearest_neighbors(query, sphere)
    d_slow, _ = nearest_neighbors_brute(query, sphere, chunk=64)
    np.testing.assert_allclose(d_fast, d_slow, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(query - sphere[i_fast], axis=1), d_slow, rtol=1e-12)


def test_fscore_known_values():
    # gt: 4 points; pred: 2 points at 0.005 from gt[0..1], 2 points far away
    gt = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    pred = np.array([[0.005, 0, 0], [1.005, 0, 0], [5, 5, 5], [6, 6, 6]], float)
    normals = np.tile([0.0, 0.0, 2.0], (4, 1))  # not unit: normalized inside
    out = point_cloud_metrics(pred, normals, gt, normals, thresholds=(0.01,))
    p, r = 0.5, 0.5
    assert out[fscore_column(0.01)] == pytest.approx(2 * p * r / (p + r))
    assert out["normal_consistency"] == pytest.approx(1.0)
    far = [np.linalg.norm(gt - q, axis=1).min() for q in pred[2:]]
    assert out["accuracy"] == pytest.approx((0.005 + 0.005 + sum(far)) / 4)
    assert out["completeness"] == pytest.approx((0.005 + 0.005 + 2 * math.sqrt(1 + 0.005**2)) / 4)


def test_iou_and_occupancy():
    assert iou(np.array([1, 1, 0, 0], bool), np.array([1, 0, 1, 0], bool)) == pytest.approx(1 / 3)
    assert iou(np.zeros(3, bool), np.zeros(3, bool)) == 1.0
    with pytest.raises(ValueError, match="equal shapes"):
        iou(np.zeros(3, bool), np.zeros(4, bool))
    occ = mesh_occupancy(box_mesh(0.5), np.array([[0, 0, 0], [0.3, 0, 0], [0.24, 0.24, 0.24]]))
    np.testing.assert_array_equal(occ, [True, False, True])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        mesh_occupancy(box_mesh(0.5), np.zeros((2, 2)))


def test_load_ground_truth_round_trip(tmp_path):
    truth = ground_truth_of(icosphere(0.3, 3), inside_sphere(0.3), n_points=1001, n_surface=500)
    write_ground_truth(tmp_path / "obj", truth)
    loaded = load_ground_truth(tmp_path / "obj")
    np.testing.assert_array_equal(loaded.occupancies, truth.occupancies)
    np.testing.assert_allclose(loaded.points, truth.points, atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(loaded.surface_normals, axis=1), 1.0, atol=1e-6)
    with pytest.raises(InputError, match="missing point file"):
        load_ground_truth(tmp_path / "nothing")
    (tmp_path / "obj" / "pointcloud.npz").unlink()
    with pytest.raises(InputError, match="missing ground-truth file"):
        load_ground_truth(tmp_path / "obj")


def test_metric_columns_are_listed_once():
    from recon.metrics import HEADLINE_FSCORE, MESH_METRIC_COLUMNS, metric_columns, worst_case_metrics
    from recon.tables import METRIC_GROUPS

    thresholds = (0.02, 0.01)  # unsorted: the headline is still the first one's
    row = worst_case_metrics(thresholds).as_row()
    assert set(row) - {"empty"} == set(metric_columns(thresholds))
    assert metric_columns(thresholds)[len(MESH_METRIC_COLUMNS)] == HEADLINE_FSCORE
    assert row[HEADLINE_FSCORE] == row["fscore@0.02"]
    assert {g.key for g in METRIC_GROUPS} <= set(MESH_METRIC_COLUMNS)  # tables show a subset, by these names


def test_pose_errors_known_answers():
    from recon.metrics import POSE_COLUMNS, pose_errors
    from render.cameras import look_at
    from render.inverse.poses import correct

    d, f = 2.0, 100.0
    K = np.array([[f, 0, 32], [0, f, 32], [0, 0, 1.0]])
    T = look_at(np.array([0.0, 0.0, d]))[None]
    points = np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [-0.1, 0.0, 0.0], [0.0, -0.1, 0.0]])  # in the plane z_cam = d
    shifted = correct(T[0], np.zeros(3), np.array([0.02, 0.0, 0.0]))[None]  # 1% of d sideways
    errors = pose_errors(shifted, T, K, points)
    assert errors.rotation_deg == pytest.approx(0.0, abs=1e-9)
    assert errors.centre == pytest.approx(0.01)
    assert errors.pixels == pytest.approx(f * 0.02 / d)  # every point moves f * dx / z pixels
    assert set(errors.columns("_after")) | set(errors.columns()) == set(POSE_COLUMNS)
    # a turn about the object with the sideways move that keeps its centre in place: degrees of
    # rotation and per cent of centre error, but small objects barely move in the image
    turned = correct(T[0], np.array([0.0, np.radians(3.0), 0.0]), np.zeros(3))[None]
    weak = pose_errors(turned, T, K, points * 0.5)
    assert weak.rotation_deg == pytest.approx(3.0, rel=1e-3) and weak.centre > 0.05
    assert weak.pixels < 0.4  # against f * sin(3 deg) = 5.2 px for a turn about the camera centre
    with pytest.raises(ValueError, match=r"expected two \(V, 3, 4\)"):
        pose_errors(T[0], T)
