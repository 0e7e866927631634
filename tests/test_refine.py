"""Render-and-compare refinement: convergence, depth, poses, the guard, and bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from helpers_refine import blob, chair, chamfer_l1, five_cameras, observe, renderer, voxel_iou
from render.inverse import poses
from core.errors import InputError
from render.inverse.observations import ObservedViews
from render.inverse.preparation import prepare_start_mesh
from render.inverse.refine import PoseConfig, RefineConfig, refine_mesh


@pytest.fixture(scope="module")
def blob_views():
    K, T = five_cameras()
    return observe(blob(), K, T)


@pytest.fixture(scope="module")
def refined(blob_views):
    """An icosphere refined onto the blob from 5 silhouettes, then from silhouettes + depth."""
    start = trimesh.creation.icosphere(3, radius=0.25)
    silhouettes = refine_mesh(start.vertices, start.faces, blob_views, RefineConfig(use_depth=False), renderer())
    with_depth = refine_mesh(start.vertices, start.faces, blob_views, RefineConfig(use_depth=True), renderer())
    return start, silhouettes, with_depth


def _mesh(result) -> trimesh.Trimesh:
    return trimesh.Trimesh(result.vertices, result.faces, process=False)


def test_icosphere_converges_to_the_blob_from_five_silhouettes(refined):
    start, silhouettes, _ = refined
    target = blob()
    assert voxel_iou(start, target) < 0.6
    assert silhouettes.accepted and silhouettes.reason == "improved"
    assert voxel_iou(_mesh(silhouettes), target) >= 0.95
    assert silhouettes.after.mask_iou > 0.98 > silhouettes.before.mask_iou
    assert silhouettes.losses[-1] < 0.25 * silhouettes.losses[0]


def test_depth_improves_chamfer_further(refined):
    _, silhouettes, with_depth = refined
    target = blob()
    assert with_depth.accepted
    assert chamfer_l1(_mesh(with_depth), target) < chamfer_l1(_mesh(silhouettes), target)
    assert with_depth.after.depth_mae < silhouettes.after.depth_mae


def test_a_two_degree_one_percent_pose_error_is_recovered_with_depth():
    K, T = five_cameras()
    mesh = chair()
    views = observe(mesh, K, T)
    noisy_T = T.copy()
    noisy_T[2] = poses.perturb(T[2], 2.0, 0.01, np.random.default_rng(1))
    assert poses.rotation_error_deg(noisy_T[2], T[2]) == pytest.approx(2.0)
    cfg = RefineConfig(iterations=0, poses=PoseConfig(enabled=True, iterations_before=80),
                       vertex_budget=len(mesh.vertices))  # the true shape, as it is
    result = refine_mesh(mesh.vertices, mesh.faces, views.with_cameras(noisy_T), cfg, renderer())
    assert result.accepted
    assert poses.rotation_error_deg(result.T[2], T[2]) < 0.5
    assert poses.centre_error(result.T[2], T[2]) < poses.centre_error(noisy_T[2], T[2])
    np.testing.assert_allclose(result.T[0], T[0])  # view 0 is the reference frame
    for k in (1, 3, 4):  # exact views stay (nearly) where they were
        assert poses.rotation_error_deg(result.T[k], T[k]) < 0.3


def test_a_diverging_pose_refinement_is_rolled_back():
    K, T = five_cameras()
    mesh = chair()
    views = observe(mesh, K, T)
    wild = PoseConfig(enabled=True, iterations_before=20, lr=0.5, max_rotation_step_deg=30.0, max_translation_step=0.5)
    result = refine_mesh(mesh.vertices, mesh.faces, views, RefineConfig(iterations=0, check_every=5, poses=wild,
                                                                        vertex_budget=len(mesh.vertices)), renderer())
    assert result.rollbacks >= 1
    # The exact start is the best state: the guard keeps the input cameras.
    assert not result.accepted and "did not improve" in result.reason
    np.testing.assert_allclose(result.T, T)


def test_the_guard_keeps_the_input_outside_the_cube_and_on_nan(blob_views, monkeypatch):
    from render.inverse import refine as refine_module

    start = trimesh.creation.icosphere(2, radius=0.25)
    # The vertices are projected into the cube after every step ...
    boxed = refine_mesh(start.vertices, start.faces, blob_views, RefineConfig(iterations=10, bound=0.2), renderer())
    assert np.abs(boxed.vertices).max() <= 0.2
    # ... and the guard still refuses a mesh that left it (here: with the projection switched off).
    monkeypatch.setattr(refine_module._Problem, "_keep_inside", lambda self: None)
    tight = refine_mesh(start.vertices, start.faces, blob_views, RefineConfig(iterations=10, bound=0.2), renderer())
    assert not tight.accepted and "padded cube" in tight.reason
    np.testing.assert_allclose(tight.vertices, start.vertices.astype(np.float32))

    monkeypatch.setattr(refine_module._Problem, "step", lambda self, *a: float("nan"))
    broken = refine_mesh(start.vertices, start.faces, blob_views, RefineConfig(iterations=10), renderer())
    assert not broken.accepted and broken.reason.startswith("NaN at iteration 1")
    np.testing.assert_allclose(broken.vertices, start.vertices.astype(np.float32))


def test_preparation_drops_fragments_simplifies_and_orients_outwards():
    big = trimesh.creation.icosphere(4, radius=0.3)
    fragment = trimesh.creation.box(extents=(0.01, 0.01, 0.01))
    fragment.apply_translation((0.45, 0.0, 0.0))
    mesh = trimesh.util.concatenate([big, fragment])
    mesh.invert()  # inward-facing: the emitter would render it black
    vertices, faces = prepare_start_mesh(mesh.vertices, mesh.faces, RefineConfig(vertex_budget=800))
    prepared = trimesh.Trimesh(vertices, faces)
    assert len(vertices) <= 850 and np.abs(vertices).max() < 0.31  # the fragment is gone
    assert prepared.volume > 0  # outward normals


def test_bad_input_is_one_clear_line(blob_views):
    start = trimesh.creation.icosphere(2, radius=0.25)
    with pytest.raises(InputError, match="empty"):
        refine_mesh(np.zeros((0, 3)), np.zeros((0, 3), int), blob_views, renderer=renderer())
    nan = start.vertices.copy()
    nan[0, 0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        refine_mesh(nan, start.faces, blob_views, renderer=renderer())
    with pytest.raises(InputError, match="at least 2 views"):
        refine_mesh(start.vertices, start.faces, blob_views.subset([0]),
                    RefineConfig(poses=PoseConfig(enabled=True)), renderer())
    with pytest.raises(InputError, match="iterations"):
        refine_mesh(start.vertices, start.faces, blob_views, RefineConfig(iterations=-1), renderer())
    away = blob_views.T.copy()
    away[1] = np.diag([-1.0, 1.0, -1.0]) @ away[1]  # half a turn: looks away from the object
    from render.inverse.observations import check_cameras

    with pytest.raises(InputError, match="behind"):
        check_cameras(blob_views.K, away, blob_views.size, "cams.json")


def test_downsampling_keeps_the_camera_model():
    K, T = five_cameras(128)
    views = observe(blob(), K, T, 128)
    small = views.downsampled(64)
    assert small.size == (64, 64)
    np.testing.assert_allclose(small.K[:, :2], views.K[:, :2] / 2)
    reference = observe(blob(), small.K, T, 64)
    assert np.abs(small.masks - reference.masks).mean() < 0.03  # area-averaged vs pixel-centre masks
    assert dataclasses.replace(views, depth=None).downsampled(64).depth is None
    assert isinstance(small, ObservedViews)


def test_remeshing_between_rounds_keeps_refining(blob_views):
    start = trimesh.creation.icosphere(3, radius=0.25)
    cfg = RefineConfig(iterations=30, remesh_every=15, remesh_edge=0.04, use_depth=False)
    result = refine_mesh(start.vertices, start.faces, blob_views, cfg, renderer())
    assert result.accepted and result.after.mask_iou > result.before.mask_iou + 0.2
    assert len(result.vertices) != result.prepared_vertices  # the remesher changed the connectivity
    assert trimesh.Trimesh(result.vertices, result.faces).is_watertight
