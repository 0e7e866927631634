"""The differentiable renderer: conventions, shapes, bad input, and gradients against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from helpers_refine import SIZE, blob, five_cameras, observe, procedural, renderer
from render import cameras
from core.errors import InputError
from render.inverse.score import score_mesh


def test_scalar_and_unknown_variants_are_refused_in_one_line():
    from render.inverse.diffrender import ad_module

    with pytest.raises(InputError, match="autodiff variant") as info:
        ad_module("scalar_rgb")
    assert "\n" not in str(info.value)


def test_silhouette_shape_range_and_agreement_with_the_pixel_centre_mask():
    K, T = five_cameras()
    mesh = blob()
    r = renderer()
    r.set_mesh(mesh.vertices, mesh.faces)
    r.set_views(K, T, (SIZE, SIZE))
    coverage = np.asarray(r.silhouette(0, spp=16))
    mask, depth = r.cast(0)
    assert coverage.shape == (SIZE, SIZE) and mask.shape == (SIZE, SIZE) and depth.dtype == np.float32
    assert coverage.min() >= 0 and coverage.max() <= 1 + 1e-6
    # Interior pixels are fully covered, far background is empty; edges agree on average.
    assert (coverage[mask] > 0.5).mean() > 0.95 and (coverage[~mask] < 0.5).mean() > 0.95
    assert abs(coverage.sum() - mask.sum()) < 0.05 * mask.sum()
    # Cast depth unprojects onto the surface, and the point projects back to its pixel centre
    # (docs/conventions.md: pixel centres at i + 0.5, z-depth along the optical axis).
    points = cameras.unproject_depth(depth, K[0], T[0])[mask]
    _, distance, _ = trimesh.proximity.closest_point(mesh, points)
    assert distance.max() < 1e-3
    uv, z = cameras.project(points, K[0], T[0])
    rows, cols = np.nonzero(mask)
    assert np.abs(uv - np.stack([cols + 0.5, rows + 0.5], axis=1)).max() < 1e-3
    assert np.abs(z - depth[mask]).max() < 1e-4


def test_ground_truth_mesh_scores_one_on_its_own_renders():
    from render.inverse.observations import ObservedViews
    from render.renderer import RenderConfig, Renderer
    from render.viewpoints import ViewpointConfig, sample_viewpoints

    mesh = procedural("sofa", 2)
    config = RenderConfig(width=SIZE, height=SIZE, spp=4, views=ViewpointConfig(kind="sphere", count=6, distance=2.0))
    result = Renderer(config).render(mesh, views=sample_viewpoints(config.views, 0))
    views = ObservedViews(result.K, result.T, result.mask.astype(np.float32), result.depth, tuple("abcdef"))
    score = score_mesh(renderer(), mesh.vertices, mesh.faces, views)
    assert score.mask_iou >= 0.99 and score.depth_mae < 1e-3
    assert len(score.views) == 6


def test_non_square_pixels_are_an_input_error():
    K, T = five_cameras()
    K = K.copy()
    K[:, 1, 1] *= 1.1
    with pytest.raises(InputError, match="square pixels"):
        renderer().set_views(K, T, (SIZE, SIZE))


def _displaced(mesh: trimesh.Trimesh, direction: np.ndarray, h: float) -> np.ndarray:
    return (mesh.vertices + h * direction).astype(np.float32)


def test_silhouette_gradient_matches_finite_differences():
    """d(loss)/dh of the silhouette MSE for a vertex displacement h * direction.

    Tolerance 15%: the boundary term is a Monte Carlo estimate (256 spp, one view at 32 px) and the
    finite difference (h = 0.01, central, the same seeds on both sides) carries the primal image's
    sampling noise; both estimate the same derivative of the expected coverage.
    """
    import drjit as dr

    r = renderer()
    mi = r.mi
    K, T = five_cameras(32)
    target = observe(blob(), K[:1], T[:1], 32).masks[0]
    start = trimesh.creation.icosphere(3, radius=0.25)
    direction = np.asarray(start.vertex_normals) * np.array([1.0, 0.5, 0.2])  # a non-uniform inflation
    r.set_mesh(start.vertices, start.faces)
    r.set_views(K[:1], T[:1], (32, 32))
    goal = mi.TensorXf(target)

    def loss(h):
        return dr.mean(dr.square(r.silhouette(0, spp=256, seed=7) - goal), axis=None)

    h = mi.Float(0.0)
    dr.enable_grad(h)
    base = mi.Point3f(*(mi.Float(np.ascontiguousarray(start.vertices[:, i], np.float32)) for i in range(3)))
    move = mi.Vector3f(*(mi.Float(np.ascontiguousarray(direction[:, i], np.float32)) for i in range(3)))
    r.set_vertices(base + h * move)
    value = loss(h)
    dr.backward(value)
    analytic = float(dr.grad(h)[0])

    values = []
    for step in (0.01, -0.01):
        r.set_vertices(_displaced(start, direction, step))
        values.append(float(np.asarray(loss(None)).ravel()[0]))
    numeric = (values[0] - values[1]) / 0.02
    assert abs(analytic) > 1e-4
    assert analytic == pytest.approx(numeric, rel=0.15)


def test_depth_gradient_matches_finite_differences_inside_the_silhouette():
    """Per-pixel d(z)/dh for a rigid move of the mesh: exact ray-triangle derivatives.

    Tolerance: |error| < 1e-2 + 2% for the 90% of pixels hit on both sides of h = ±1e-4; the rest
    are grazing pixels at the silhouette, where z is not differentiable (the loss truncates them).
    """
    import drjit as dr

    r = renderer()
    mi = r.mi
    K, T = five_cameras()
    mesh = blob()
    r.set_mesh(mesh.vertices, mesh.faces)
    r.set_views(K[:1], T[:1], (SIZE, SIZE))
    direction = np.array([0.3, -0.5, 0.8])
    base = mi.Point3f(*(mi.Float(np.ascontiguousarray(mesh.vertices[:, i], np.float32)) for i in range(3)))
    h = mi.Float(0.0)
    dr.enable_grad(h)
    r.set_vertices(base + h * mi.Vector3f(*map(float, direction)))
    z, hit = r.depth(0)
    dr.forward_from(h)
    analytic = np.asarray(dr.grad(z)).copy()

    depths, hits = [], []
    for step in (1e-4, -1e-4):
        r.set_vertices(_displaced(mesh, direction, step))
        mask, depth = r.cast(0)
        depths.append(depth.ravel())
        hits.append(mask.ravel())
    both = hits[0] & hits[1]
    numeric = (depths[0] - depths[1]) / 2e-4
    error = np.abs(analytic[both] - numeric[both])
    assert both.sum() > 500
    assert np.quantile(error / (1e-2 + 0.02 * np.abs(numeric[both])), 0.9) < 1.0
