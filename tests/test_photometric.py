"""The photometric term: its gradients, albedo recovery, a concave bowl, and bad input.

Targets are rendered by our forward renderer (:mod:`render.renderer`: ``path`` integrator, studio
lighting, box filter, 8-bit sRGB over white) and read back as :class:`ObservedViews` with exact
masks, as a data set gives them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from core.errors import InputError
from helpers_refine import five_cameras, renderer, voxel_iou
from render.inverse import photometric as photometric_module
from render.inverse.photometric import PhotometricConfig, PhotometricTerm, transfer_albedo
from render.inverse.refine import RefineConfig, refine_mesh
from render.meshes import PreparedMesh, linear_to_srgb, srgb_to_linear
from render.renderer import RenderConfig, Renderer
from render.viewpoints import Viewpoints

SIZE = 32
GREY = srgb_to_linear(np.array([0.7, 0.7, 0.7])).astype(np.float32)


def rendered_views(mesh: trimesh.Trimesh, colors: np.ndarray | None = None, size: int = SIZE):
    """Five views of ``mesh`` (per-vertex linear ``colors``, grey by default) rendered by our renderer:
    :class:`ObservedViews` with the images (linear), exact masks, the white background and "studio"."""
    K, T = five_cameras(size)
    vertices = np.asarray(mesh.vertices, np.float32)
    faces = np.asarray(mesh.faces, np.uint32)
    colors = np.broadcast_to(GREY, vertices.shape) if colors is None else colors
    prepared = PreparedMesh(vertices, faces, np.ascontiguousarray(colors, np.float32), np.zeros(3), 1.0, "<test>")
    zeros = np.zeros(len(T))
    result = Renderer(RenderConfig(width=size, height=size, spp=16, scene="studio")).render(
        prepared, views=Viewpoints(T, zeros, zeros, zeros), K=K)
    views = renderer().observe(vertices, faces, K, T, (size, size)).without_depth()
    return dataclasses.replace(views, rgb=srgb_to_linear(result.rgb / 255.0).astype(np.float32),
                               background=srgb_to_linear(np.ones(3)).astype(np.float32), lighting="studio")


def bowl(radius: float = 0.4, depth: float = 0.25, wall: float = 0.04) -> trimesh.Trimesh:
    """A closed bowl (a lathed hemispherical shell, opening up +y): its cavity no silhouette sees."""
    t = np.linspace(0, np.pi / 2, 16)
    outer = np.stack([radius * np.sin(t), -depth * np.cos(t)], 1)
    inner = np.stack([(radius - wall) * np.sin(t), -(depth - wall) * np.cos(t)], 1)[::-1]
    profile = np.concatenate([outer, inner]) + [0.0, depth / 2]
    mesh = trimesh.creation.revolve(profile, sections=32)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # z up -> y up
    mesh.merge_vertices()
    trimesh.repair.fix_normals(mesh)
    return mesh


# ---------------------------------------------------------------------------------------------
# Gradients against finite differences
# ---------------------------------------------------------------------------------------------


def _term(mesh: trimesh.Trimesh, spp: int) -> tuple[PhotometricTerm, object]:
    """A photometric term of one view of ``mesh`` against its own render with another albedo."""
    views = rendered_views(mesh, np.full((len(mesh.vertices), 3), 0.3, np.float32)).subset([0])
    r = renderer()
    r.set_views(views.K, views.T, views.size)
    r.set_mesh(mesh.vertices, mesh.faces)
    config = PhotometricConfig(enabled=True, spp=spp, sppi=spp, sppc=spp, loss="charbonnier", eps=0.05)
    term = PhotometricTerm(r, views, config)
    term.set_shape(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32),
                   np.full((len(mesh.vertices), 3), 0.6, np.float32))
    return term, r


def _loss(term: PhotometricTerm, r, positions: np.ndarray, grad: bool, seed: int = 7):
    """The photometric loss of view 0 at ``positions`` (V, 3); with ``grad`` also d/d positions."""
    mi, dr = r.mi, r.dr
    flat = mi.Float(np.ascontiguousarray(positions, np.float32).ravel())
    if grad:
        dr.enable_grad(flat)
    points = dr.unravel(mi.Point3f, flat)
    r.set_vertices(points)
    coverage = r.silhouette(0, term.config.spp, seed)
    loss = term.loss(0, points, coverage, shape=True, detail=True, seed=seed)
    if not grad:
        return float(loss.array[0])
    dr.backward(loss)
    return float(loss.array[0]), np.asarray(dr.grad(flat), np.float64).reshape(-1, 3)


def test_the_gradient_wrt_a_vertex_displacement_matches_finite_differences():
    """Tolerance 20 % of the directional derivative, both averaged over 4 seeds: the AD estimate
    (interior samples through the vertex normals, boundary samples at the edges) and the central
    finite difference (h = 0.01, the same seed on both sides) are Monte Carlo estimates at 64 spp;
    per seed they spread by ~10 % (AD) and ~30 % (FD: pixel samples crossing an edge jump).  A
    sign error, a missing boundary or shading term, or a factor 2 fails."""
    mesh = trimesh.creation.icosphere(2, radius=0.3)
    term, r = _term(mesh, spp=64)
    base = np.asarray(mesh.vertices, np.float32)
    direction = np.stack([np.sin(5 * base[:, 1]), 0.5 * np.ones(len(base)), np.cos(4 * base[:, 0])], 1)
    direction = (direction / np.abs(direction).max()).astype(np.float32)  # smooth: moves normals and edges
    h, seeds = 1e-2, range(4)
    analytic = np.mean([(_loss(term, r, base, True, seed)[1] * direction).sum() for seed in seeds])
    numeric = np.mean([(_loss(term, r, base + h * direction, False, seed) -
                        _loss(term, r, base - h * direction, False, seed)) / (2 * h) for seed in seeds])
    assert abs(numeric) > 1e-2  # the displacement changes the image
    assert analytic == pytest.approx(numeric, rel=0.2)


def test_the_gradient_wrt_the_albedo_matches_finite_differences():
    """The primal is linear in the albedo for fixed samples (same seed), so its finite difference is
    exact up to O(h²); the AD derivative is the projective integrator's own estimate from ``sppi``
    interior samples (other samples than the primal's), 64 spp: measured spread ~2 %, tolerance 6 %."""
    mesh = trimesh.creation.icosphere(2, radius=0.3)
    term, r = _term(mesh, spp=64)
    mi, dr = r.mi, r.dr
    vertices = np.asarray(mesh.vertices, np.float32)
    r.set_vertices(vertices)
    coverage = r.silhouette(0, 64, 3)
    points = dr.unravel(mi.Point3f, mi.Float(vertices.ravel()))
    loss = term.loss(0, points, coverage, shape=False, detail=True, seed=3)
    dr.backward(loss)
    assert not np.asarray(dr.grad(term.albedo.opt["base"])).any()  # the one colour is frozen once the detail is free
    grad_detail = np.asarray(dr.grad(term.albedo.opt["detail"]), np.float64).reshape(-1, 3)

    def loss_at(albedo: np.ndarray) -> float:
        term.albedo = photometric_module.Albedo(mi, dr, albedo, mesh.faces, 0.01)
        return float(term.loss(0, points, coverage, shape=False, detail=True, seed=3).array[0])

    rng = np.random.default_rng(0)
    direction = rng.uniform(-1, 1, (len(vertices), 3)).astype(np.float32)
    h = 1e-2
    numeric = (loss_at(0.6 + h * direction) - loss_at(0.6 - h * direction)) / (2 * h)
    assert abs(numeric) > 1e-4
    assert float((grad_detail * direction).sum()) == pytest.approx(numeric, rel=0.06)


# ---------------------------------------------------------------------------------------------
# Albedo recovery, the bowl
# ---------------------------------------------------------------------------------------------


def checker_cube() -> tuple[trimesh.Trimesh, np.ndarray]:
    """A subdivided cube (side 0.5) with a red/blue checker of per-vertex linear colours."""
    mesh = trimesh.creation.box((0.5, 0.5, 0.5))
    for _ in range(2):
        mesh = mesh.subdivide()
    cells = np.floor((mesh.vertices + 0.25) / 0.25 + 1e-6).astype(int).sum(axis=1) % 2
    colors = np.where(cells[:, None] == 1, [0.6, 0.1, 0.1], [0.1, 0.2, 0.6]).astype(np.float32)
    return mesh, colors


def test_a_checker_albedo_is_recovered_with_the_shape_known():
    mesh, truth = checker_cube()
    views = rendered_views(mesh, truth)
    photometric = PhotometricConfig(enabled=True, albedo_iterations=1000, detail_after=0, albedo_smoothness=0.0,
                                    albedo_lr=0.01, spp=4, sppi=4, sppc=1)
    config = RefineConfig(iterations=30, resolution=SIZE, use_depth=False, lr=1e-6, photometric=photometric,
                          vertex_budget=len(mesh.vertices), remesh_every=0)  # the known shape, its own vertices
    result = refine_mesh(mesh.vertices, mesh.faces, views, config, renderer())
    assert result.colors is not None and result.colors.shape == (len(mesh.vertices), 3)
    assert result.colors.dtype == np.float32 and result.colors.min() >= 0 and result.colors.max() <= 1
    seen = mesh.vertices[:, 1] > -0.249  # the views look from above: the bottom face is never seen
    srgb_truth = linear_to_srgb(truth)
    error = np.abs(result.colors - srgb_truth)[seen].mean()
    uniform_error = np.abs(srgb_truth[seen].mean(axis=0) - srgb_truth[seen]).mean()
    assert error < 0.65 * uniform_error  # the checker, not one colour (measured: 0.51)
    assert result.photometric_after < 0.75 * result.photometric_before  # measured: 0.65


def hull_start(mesh: trimesh.Trimesh, vertices: int = 300) -> trimesh.Trimesh:
    """The convex hull of ``mesh`` subdivided to at least ``vertices`` vertices (a start without the cavity)."""
    v, f = mesh.convex_hull.vertices, mesh.convex_hull.faces
    while len(v) < vertices:
        v, f = trimesh.remesh.subdivide(v, f)
    return trimesh.Trimesh(v, f)


@pytest.mark.xfail(strict=True, reason="not reached (issue 41): the hull's lid gets a depth gradient only "
                   "through occlusion and interreflection, too weak a step under uniform Adam and Large Steps; "
                   "measured at 64², 60 iterations: 3D IoU 0.310 -> 0.308 (rgb) vs 0.310 (sil); see "
                   "render/inverse/photometric.py")
def test_the_photometric_term_carves_the_bowl_that_silhouettes_cannot():
    target = bowl()
    views = rendered_views(target)
    start = hull_start(target)
    silhouettes = RefineConfig(iterations=10, resolution=SIZE, use_depth=False, vertex_budget=len(start.vertices))
    rgb = dataclasses.replace(silhouettes, photometric=PhotometricConfig(enabled=True, albedo_iterations=5))
    ious = {}
    for name, config in (("sil", silhouettes), ("rgb", rgb)):
        result = refine_mesh(start.vertices, start.faces, views, config, renderer())
        ious[name] = voxel_iou(trimesh.Trimesh(result.vertices, result.faces, process=False), target)
    assert ious["rgb"] > ious["sil"] + 0.02, ious


# ---------------------------------------------------------------------------------------------
# Bad input, the NaN stop, remeshing
# ---------------------------------------------------------------------------------------------


def test_refining_photometrically_without_images_is_one_line():
    mesh = trimesh.creation.icosphere(1, radius=0.3)
    K, T = five_cameras(SIZE)
    views = renderer().observe(mesh.vertices, mesh.faces, K, T, (SIZE, SIZE))
    config = RefineConfig(iterations=1, photometric=PhotometricConfig(enabled=True))
    with pytest.raises(InputError, match="photometric term needs the views' images") as error:
        refine_mesh(mesh.vertices, mesh.faces, views, config, renderer())
    assert "\n" not in str(error.value)


def test_views_without_recorded_lighting_are_lit_uniformly_unless_recorded_lighting_is_asked():
    mesh = trimesh.creation.icosphere(1, radius=0.3)
    views = dataclasses.replace(rendered_views(mesh), lighting=None)
    config = RefineConfig(iterations=1, resolution=SIZE, vertex_budget=400,
                          photometric=PhotometricConfig(enabled=True, lighting="recorded"))
    with pytest.raises(InputError, match="photometric.lighting uniform or auto"):
        refine_mesh(mesh.vertices, mesh.faces, views, config, renderer())
    for lighting in ("uniform", "auto"):  # auto: the recorded lighting when there is one, else uniform
        chosen = dataclasses.replace(config, photometric=PhotometricConfig(enabled=True, lighting=lighting))
        assert refine_mesh(mesh.vertices, mesh.faces, views, chosen, renderer()).colors is not None


def test_an_albedo_going_nan_stops_and_keeps_the_input(monkeypatch):
    mesh = trimesh.creation.icosphere(2, radius=0.3)
    views = rendered_views(mesh)
    start = trimesh.creation.icosphere(2, radius=0.25)

    def poisoned(self) -> None:
        self.opt["detail"] = self.mi.Float(np.full(3 * self.count, np.nan, np.float32))

    monkeypatch.setattr(photometric_module.Albedo, "step", poisoned)
    config = RefineConfig(iterations=5, resolution=SIZE, vertex_budget=400, photometric=PhotometricConfig(enabled=True))
    result = refine_mesh(start.vertices, start.faces, views, config, renderer())
    assert not result.accepted and result.reason == "NaN at iteration 1"
    np.testing.assert_array_equal(result.vertices, np.asarray(start.vertices, np.float32))
    assert result.colors is None


def test_remeshing_carries_the_albedo_to_the_new_vertices():
    old = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    albedo = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    new = np.array([[0.9, 0.1, 0], [0.1, 0.1, 0], [0.1, 0.8, 0], [0.8, 0.0, 0]], np.float32)
    np.testing.assert_array_equal(transfer_albedo(old, albedo, new), albedo[[1, 0, 2, 1]])
    mesh = trimesh.creation.icosphere(2, radius=0.3)
    views = rendered_views(mesh)
    config = RefineConfig(iterations=4, resolution=SIZE, remesh_every=2, remesh_edge=0.08, vertex_budget=400,
                          photometric=PhotometricConfig(enabled=True))
    result = refine_mesh(mesh.vertices, mesh.faces, views, config, renderer())
    assert result.colors is not None and len(result.colors) == len(result.vertices)
