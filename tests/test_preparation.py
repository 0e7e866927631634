"""The start mesh: a coarse one remeshed up to the vertex budget, a fine one simplified to it,
remeshing keeps it oriented outwards, and a coarse start refines better for it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from helpers_refine import five_cameras, procedural, renderer, voxel_iou
from render.inverse.preparation import (COARSE_FRACTION, budget_edge, prepare_start_mesh, remesh,
                                        subdivide_to_budget, upsample_to_budget)
from render.inverse.refine import RefineConfig, refine_mesh


def _mesh(vertices, faces) -> trimesh.Trimesh:
    return trimesh.Trimesh(vertices, faces, process=False)


def _distance_to(surface: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    return np.abs(trimesh.proximity.signed_distance(surface, points))


def test_budget_edge_is_the_equilateral_edge_for_the_area():
    cube = trimesh.creation.box()  # area 6
    h = budget_edge(cube.vertices, cube.faces, 1000)
    assert h == pytest.approx(np.sqrt(2 * 6 / (np.sqrt(3) * 1000)))
    assert budget_edge(cube.vertices * 2, cube.faces, 1000) == pytest.approx(2 * h)  # edge scales with size


def test_a_coarse_convex_hull_is_remeshed_up_to_the_budget_on_its_surface():
    hull = procedural("bench", 0).convex_hull
    assert len(hull.vertices) < 100
    vertices, faces = prepare_start_mesh(hull.vertices, hull.faces, RefineConfig(vertex_budget=1500))
    prepared = _mesh(vertices, faces)
    assert 0.8 * 1500 <= len(vertices) <= 1.25 * 1500
    assert prepared.is_watertight and prepared.volume > 0  # closed and oriented outwards
    assert _distance_to(hull, vertices).max() < 1e-3  # the same surface, only finer
    assert prepared.volume == pytest.approx(hull.volume, rel=0.02)
    edges = np.linalg.norm(np.diff(vertices[prepared.edges_unique], axis=1)[:, 0], axis=1)
    assert edges.max() < 3 * budget_edge(hull.vertices, hull.faces, 1500)  # no sliver of the hull is left


def test_a_fine_mesh_is_still_simplified_and_one_near_the_budget_kept():
    fine = trimesh.creation.icosphere(5, radius=0.3)  # 10242 vertices
    vertices, _ = prepare_start_mesh(fine.vertices, fine.faces, RefineConfig(vertex_budget=2000))
    assert 1800 <= len(vertices) <= 2050
    near = trimesh.creation.icosphere(3, radius=0.3)  # 642 vertices: above COARSE_FRACTION of 5000
    assert len(near.vertices) > COARSE_FRACTION * 5000
    vertices, faces = prepare_start_mesh(near.vertices, near.faces, RefineConfig(vertex_budget=5000))
    assert len(vertices) == len(near.vertices)


def test_remeshing_keeps_the_orientation_outwards():
    inward = trimesh.creation.icosphere(2, radius=0.3)
    inward.invert()
    assert inward.volume < 0
    vertices, faces = remesh(inward.vertices, inward.faces, 0.03)
    assert len(vertices) > 2 * len(inward.vertices) and _mesh(vertices, faces).volume > 0
    hull = procedural("lamp", 0).convex_hull
    hull.invert()
    vertices, faces = prepare_start_mesh(hull.vertices, hull.faces, RefineConfig(vertex_budget=1000))
    assert len(vertices) > 500 and _mesh(vertices, faces).volume > 0


def test_a_mesh_gpytoolbox_cannot_remesh_is_subdivided_up_or_kept():
    a, b = trimesh.creation.box(extents=(0.2, 0.2, 0.2)), trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    b.apply_translation((0.2, 0.2, 0.0))
    touching = trimesh.util.concatenate([a, b])  # two boxes sharing an edge: non-manifold
    touching.merge_vertices()
    vertices, faces = upsample_to_budget(touching.vertices, touching.faces, 400)
    assert 100 <= len(vertices) <= 600 and len(faces) == 16 * len(touching.faces)  # two rounds of subdivision
    assert _distance_to(touching, vertices).max() < 1e-9  # subdivision does not move the surface
    kept, kept_faces = remesh(touching.vertices, touching.faces, 0.02)
    assert len(kept) == len(touching.vertices) and len(kept_faces) == len(touching.faces)
    once = subdivide_to_budget(touching.vertices, touching.faces, 100)
    assert len(once[1]) == 4 * len(touching.faces)


def test_a_coarse_convex_hull_refines_better_with_the_new_defaults():
    """The hull of a bench (a seat on legs: far from convex), 5 views at 32 px with depth: with the
    defaults (remeshed up to the budget, remeshing as it moves) against the hull as it is, never
    remeshed (the behaviour before)."""
    target = procedural("bench", 0)
    hull = target.convex_hull
    K, T = five_cameras(32)
    views = renderer().observe(target.vertices, target.faces, K, T, (32, 32))
    schedule = dict(iterations=30, depth_start=10, vertex_budget=1000)
    adapted = refine_mesh(hull.vertices, hull.faces, views, RefineConfig(**schedule), renderer())
    kept = refine_mesh(hull.vertices, hull.faces, views,
                       RefineConfig(**{**schedule, "vertex_budget": len(hull.vertices)}, remesh_every=0), renderer())
    iou = {name: voxel_iou(_mesh(r.vertices, r.faces), target, n=30000) for name, r in
           (("adapted", adapted), ("kept", kept))}
    start = voxel_iou(hull, target, n=30000)
    print(f"bench hull: IoU {start:.3f}; kept {iou['kept']:.3f} ({kept.seconds:.1f} s), adapted "
          f"{iou['adapted']:.3f} ({adapted.seconds:.1f} s, {adapted.prepared_vertices} vertices)")
    assert adapted.accepted and adapted.prepared_vertices > 800
    assert iou["adapted"] > iou["kept"] + 0.05 and iou["adapted"] > start + 0.1


def test_remeshing_without_an_edge_keeps_the_vertex_count_as_the_area_changes():
    sphere = trimesh.creation.icosphere(4, radius=0.2)  # 2562 vertices
    vertices, faces = remesh(sphere.vertices * 1.8, sphere.faces)  # 3.2x the area
    assert 0.8 * 2562 <= len(vertices) <= 1.25 * 2562
    longer, _ = remesh(sphere.vertices * 1.8, sphere.faces, 2 * budget_edge(sphere.vertices * 1.8, sphere.faces, 2562))
    assert len(longer) < 0.4 * 2562  # a given edge is kept to
