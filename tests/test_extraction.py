import numpy as np
import pytest
import torch

from helpers_eval import box_field, sphere_field, torus_field
from recon.extraction import (
    ExtractionConfig,
    dense_config,
    extract_mesh,
    grid_indices,
    grid_to_world,
    marching_cubes_grid,
    refine_mesh,
    surface_cells,
    upsample_grid,
    world_to_grid,
)
from recon.metrics import iou, mesh_occupancy
from core.errors import InputError


def test_grid_world_round_trip_and_corners():
    cells, padding = 128, 0.1
    idx = grid_indices(cells, stride=16)
    world = grid_to_world(idx, cells, padding)
    assert world.min() == pytest.approx(-0.55) and world.max() == pytest.approx(0.55)
    np.testing.assert_allclose(world_to_grid(world, cells, padding), idx, atol=1e-9)
    frac = np.random.default_rng(0).uniform(0, cells, size=(50, 3))
    np.testing.assert_allclose(world_to_grid(grid_to_world(frac, cells, padding), cells, padding), frac, atol=1e-9)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        grid_to_world(np.zeros((4, 2)), cells, padding)


def test_marching_cubes_vertices_lie_on_the_true_surface():
    # A plane-like field that is linear in the logits: marching cubes interpolates it exactly,
    # so the vertex positions check the grid -> world mapping to machine precision.
    cfg = ExtractionConfig(method="dense", resolution_0=8, upsampling_steps=1)
    plane_x = 0.1234

    def field(p: torch.Tensor) -> torch.Tensor:
        return 10.0 * (plane_x - p[:, 0])

    mesh = extract_mesh(field, cfg).mesh
    iso_x = plane_x - cfg.threshold_logit / 10.0  # where the probability equals the threshold
    on_plane = np.abs(mesh.vertices[:, 0] - iso_x) < 1e-6
    assert on_plane.sum() > 50
    # the rest of the closed surface is on the padded cube boundary (the padding layer)
    off = mesh.vertices[~on_plane]
    box = 0.55
    assert np.allclose(np.abs(off).max(axis=1), box, atol=box / cfg.cells + 1e-9)


def test_sphere_is_closed_outward_and_at_the_radius():
    cfg = ExtractionConfig(resolution_0=16, upsampling_steps=1)
    result = extract_mesh(sphere_field(0.3), cfg)
    mesh = result.mesh
    assert mesh.is_watertight
    assert mesh.volume > 0  # outward orientation
    radii = np.linalg.norm(mesh.vertices, axis=1)
    iso_radius = 0.3 - cfg.threshold_logit / 50.0  # sphere_field's sharpness is 50
    np.testing.assert_allclose(radii, iso_radius, atol=0.002)
    assert result.logits.shape == (cfg.cells + 1,) * 3


@pytest.mark.parametrize("field", [sphere_field(0.3, center=(0.05, -0.02, 0.01)), torus_field(), box_field(0.3, (0.02, 0, 0))],
                         ids=["sphere", "torus", "box"])
def test_mise_matches_dense_grid_with_fewer_queries(field):
    cfg = ExtractionConfig()  # 32 -> 128, OccNet's setting
    mise = extract_mesh(field, cfg)
    dense = extract_mesh(field, dense_config(cfg))
    points = np.random.default_rng(0).uniform(-0.55, 0.55, size=(20_000, 3))
    score = iou(mesh_occupancy(mise.mesh, points), mesh_occupancy(dense.mesh, points))
    ratio = dense.n_queries / mise.n_queries
    print(f"MISE vs dense: IoU {score:.5f}, queries {mise.n_queries} vs {dense.n_queries} (x{ratio:.1f} fewer)")
    assert score >= 0.99
    assert dense.n_queries == (cfg.cells + 1) ** 3
    assert ratio > 3


def test_no_surface_gives_empty_mesh():
    cfg = ExtractionConfig(resolution_0=8, upsampling_steps=2)
    result = extract_mesh(lambda p: torch.full((len(p),), -5.0), cfg)
    assert len(result.mesh.faces) == 0 and len(result.mesh.vertices) == 0
    assert result.n_queries == 9**3  # nothing to subdivide


def test_full_occupancy_is_closed_by_padding():
    cfg = ExtractionConfig(method="dense", resolution_0=8, upsampling_steps=0)
    mesh = extract_mesh(lambda p: torch.full((len(p),), 5.0), cfg).mesh
    assert mesh.is_watertight
    np.testing.assert_allclose(mesh.volume, 1.1**3, rtol=0.05)


def test_upsample_grid_is_exact_on_trilinear_functions():
    n = 4
    idx = grid_indices(n).astype(float)
    f = lambda q: 1.0 + 2 * q[:, 0] - q[:, 1] + 0.5 * q[:, 2] + 0.25 * q[:, 0] * q[:, 1] * q[:, 2]
    coarse = f(idx).reshape((n + 1,) * 3)
    fine_idx = grid_indices(2 * n).astype(float) / 2
    np.testing.assert_allclose(upsample_grid(coarse), f(fine_idx).reshape((2 * n + 1,) * 3), atol=1e-12)


def test_surface_cells_against_loop():
    grid = np.random.default_rng(3).normal(size=(6, 6, 6))
    fast = surface_cells(grid, 0.3)
    slow = np.zeros((5, 5, 5), dtype=bool)
    for i, j, k in np.ndindex(5, 5, 5):
        corners = grid[i : i + 2, j : j + 2, k : k + 2] > 0.3
        slow[i, j, k] = corners.any() and not corners.all()
    np.testing.assert_array_equal(fast, slow)


def test_refinement_moves_vertices_towards_the_iso_surface():
    cfg = ExtractionConfig(resolution_0=16, upsampling_steps=0)
    field = sphere_field(0.3, sharpness=20.0)
    mesh = extract_mesh(field, cfg).mesh
    noisy = mesh.copy()
    rng = np.random.default_rng(0)
    noisy.vertices = noisy.vertices * (1 + rng.uniform(-0.01, 0.01, size=(len(noisy.vertices), 1)))
    refined = refine_mesh(noisy, field, cfg.threshold, steps=60)
    level = 0.3 - cfg.threshold_logit / 20.0  # radius where p = threshold
    before = np.abs(np.linalg.norm(noisy.vertices, axis=1) - level).mean()
    after = np.abs(np.linalg.norm(refined.vertices, axis=1) - level).mean()
    assert after < 0.8 * before


def test_simplification_reduces_faces():
    cfg = ExtractionConfig(resolution_0=16, upsampling_steps=1, simplify_faces=500)
    mesh = extract_mesh(sphere_field(0.3), cfg).mesh
    assert 0 < len(mesh.faces) <= 600


def test_bad_config_and_bad_field():
    with pytest.raises(InputError, match="threshold"):
        ExtractionConfig(threshold=1.5)
    with pytest.raises(InputError, match="resolution_0"):
        ExtractionConfig(resolution_0=0)
    with pytest.raises(ValueError, match="shape"):
        extract_mesh(lambda p: torch.zeros(len(p), 1), ExtractionConfig(resolution_0=4, upsampling_steps=0))
    with pytest.raises(ValueError, match="cubic"):
        marching_cubes_grid(np.zeros((3, 4, 4)), 0.0, 0.1)
