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


# ---------------------------------------------------------------------------------------------
# A tiny data set in the conventions.md layout and stand-in runs
# ---------------------------------------------------------------------------------------------


def sphere_cameras(count: int, size: int, distance: float = 2.0, seed: int = 0):
    """``count`` OpenCV cameras looking at the origin: azimuths evenly spaced, elevations 0..60 deg."""
    from render.cameras import intrinsics_from_fov, look_at, spherical_to_position

    azimuth = np.linspace(0, 360, count, endpoint=False)
    elevation = np.linspace(0, 60, count)
    eyes = spherical_to_position(azimuth, elevation, np.full(count, distance))
    K = intrinsics_from_fov(40.0, size, size)
    return [(K, look_at(eye), float(a), float(e)) for eye, a, e in zip(eyes, azimuth, elevation)]


def make_eval_dataset(root: Path, categories=("ball", "orb"), per_category: int = 2, views: int = 6,
                      size: int = 24, radius: float = 0.3, n_points: int = 4000,
                      splits: tuple[str, ...] = ("test",)) -> Path:
    """Objects that are all spheres of ``radius``; view k is a flat grey image of brightness
    0.7 + 0.3 k / (views - 1), so :class:`SphereModel` predicts a radius that depends on the views."""
    import json

    import yaml
    from PIL import Image

    root.mkdir(parents=True, exist_ok=True)
    (root / "metadata.yaml").write_text(yaml.safe_dump({c: {"id": c, "name": c.capitalize()} for c in categories}))
    (root / "dataset.json").write_text(json.dumps({"id": "tiny-spheres"}))
    sphere = icosphere(radius, subdivisions=3)
    for category in categories:
        ids = [f"{category}-{i:05d}" for i in range(per_category)]
        (root / category).mkdir(exist_ok=True)
        for split in splits:  # every split lists the same objects
            (root / category / f"{split}.lst").write_text("\n".join(ids) + "\n")
        for i, model_id in enumerate(ids):
            obj = root / category / model_id
            (obj / "img").mkdir(parents=True, exist_ok=True)
            cams = []
            for k, (K, T, az, el) in enumerate(sphere_cameras(views, size, seed=i)):
                value = int(255 * (0.7 + 0.3 * k / max(views - 1, 1)))
                Image.new("RGB", (size, size), (value,) * 3).save(obj / "img" / f"{k:03d}.png")
                cams.append({"file": f"img/{k:03d}.png", "K": K.tolist(), "T": T.tolist(),
                             "azimuth_deg": az, "elevation_deg": el, "distance": 2.0})
            (obj / "cameras.json").write_text(json.dumps({
                "frame": "opencv", "coordinates": "normalized", "image_size": [size, size],
                "loc": [0, 0, 0], "scale": 1.0, "views": cams}))
            write_ground_truth(obj, ground_truth_of(sphere, inside_sphere(radius), n_points, n_points, seed=i))
    return root


def stand_in_loader(models: dict[str, torch.nn.Module], image_size: int = 16, model_names: dict[str, str] | None = None):
    """A ``recon.runs.load_model`` stand-in: run folder name -> (model, ExperimentConfig, info);
    ``model_names``: run folder name -> the model name its config reports (default 3d43d)."""
    from recon.config import ExperimentConfig, ModelConfig

    def load_model(run_dir, which="best", device="cpu"):
        name = Path(run_dir).name
        info = {"dataset_id": "tiny-spheres:train", "step": 1, "image_size": image_size, "checkpoint": str(Path(run_dir) / f"{which}.pt")}
        config = ExperimentConfig(model=ModelConfig(name=(model_names or {}).get(name, "3d43d")))
        return models[name].to(device).eval(), config, info

    return load_model
