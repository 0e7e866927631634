"""Shared helpers for the extraction / metrics / evaluation tests: analytic fields and meshes,
ground truth written in the conventions.md layout, and a stand-in model with the model interface.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import trimesh

from recon.metrics import GroundTruth, sample_surface


def sphere_field(radius: float = 0.3, center=(0.0, 0.0, 0.0), sharpness: float = 50.0):
    """Field: logits = sharpness * (radius - |x - center|) (positive inside)."""
    c = torch.tensor(center, dtype=torch.float32)

    def field(points: torch.Tensor) -> torch.Tensor:
        return sharpness * (radius - (points - c).norm(dim=-1))

    return field


def torus_field(major: float = 0.3, minor: float = 0.1, sharpness: float = 50.0):
    """Field of a torus around +y (a genus-1 shape with a thin part)."""

    def field(points: torch.Tensor) -> torch.Tensor:
        ring = torch.sqrt(points[:, 0] ** 2 + points[:, 2] ** 2) - major
        return sharpness * (minor - torch.sqrt(ring**2 + points[:, 1] ** 2))

    return field


def box_field(half: float = 0.25, offset=(0.0, 0.0, 0.0), sharpness: float = 50.0):
    """Field of an axis-aligned cube (Chebyshev distance)."""
    o = torch.tensor(offset, dtype=torch.float32)

    def field(points: torch.Tensor) -> torch.Tensor:
        return sharpness * (half - (points - o).abs().max(dim=-1).values)

    return field


def icosphere(radius: float, subdivisions: int = 5) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)


def box_mesh(side: float, offset=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=(side, side, side))
    mesh.apply_translation(offset)
    return mesh


def inside_sphere(radius: float):
    return lambda p: np.linalg.norm(p, axis=1) < radius


def inside_box(side: float, offset=(0.0, 0.0, 0.0)):
    return lambda p: np.abs(p - np.asarray(offset)).max(axis=1) < side / 2


def ground_truth_of(
    mesh: trimesh.Trimesh, inside, n_points: int = 20_000, n_surface: int = 20_000, seed: int = 1
) -> GroundTruth:
    """Ground truth of a closed mesh: uniform points in the padded cube with their analytic
    occupancy ``inside(points (N, 3)) -> (N,) bool``, and surface samples with normals."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.55, 0.55, size=(n_points, 3)).astype(np.float32)
    occupancies = inside(points)
    surface, normals = sample_surface(mesh, n_surface, seed=seed)
    return GroundTruth(points, occupancies, surface.astype(np.float32), normals.astype(np.float32))


def write_ground_truth(object_dir: Path, truth: GroundTruth) -> None:
    """Write ``points.npz`` / ``pointcloud.npz`` as conventions.md describes."""
    object_dir.mkdir(parents=True, exist_ok=True)
    common = dict(loc=np.zeros(3, np.float32), scale=np.float32(1.0))
    np.savez(object_dir / "points.npz", points=truth.points.astype(np.float16),
             occupancies=np.packbits(truth.occupancies), **common)
    np.savez(object_dir / "pointcloud.npz", points=truth.surface_points.astype(np.float16),
             normals=truth.surface_normals.astype(np.float16), **common)


class SphereModel(torch.nn.Module):
    """Stand-in for a trained model (the model interface of recon/): predicts a sphere whose
    radius grows with the mean image brightness, so the views matter; ``empty`` predicts nothing.
    """

    def __init__(self, empty: bool = False):
        super().__init__()
        self.sharpness = torch.nn.Parameter(torch.tensor(50.0))
        self.empty = empty

    def encode(self, images: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
        """images (B, V, 3, H, W), K (B, V, 3, 3), T (B, V, 3, 4) -> radius (B,)."""
        return 0.2 + 0.1 * images.mean(dim=(1, 2, 3, 4))

    def decode(self, code: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """points (B, N, 3) -> logits (B, N)."""
        logits = self.sharpness * (code[:, None] - points.norm(dim=-1))
        return logits - 1e3 if self.empty else logits

    def forward(self, images, K, T, points):
        return self.decode(self.encode(images, K, T), points)
