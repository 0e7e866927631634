"""Analytic data sets (ellipsoids) in our layout or OccNet's, for tests, benchmarks and smoke runs.

Images are ray cast with numpy through each pixel centre (docs/conventions.md), so cameras,
images and occupancies agree exactly; an independent check of the conventions.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

#: a made-up "original mesh frame" for world_mat: x_original = x_normalized * SCALE + LOC.
LOC = np.array([0.2, -0.1, 0.3])
SCALE = 2.5


def look_at(azimuth_deg: float, elevation_deg: float, distance: float) -> np.ndarray:
    """OpenCV world→camera T (3, 4) of a camera on the sphere looking at the origin, up +y."""
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    centre = distance * np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
    z = -centre / np.linalg.norm(centre)
    x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return np.concatenate([R, (-R @ centre)[:, None]], axis=1)


def intrinsics(size: int, fov_deg: float = 50.0) -> np.ndarray:
    f = (size / 2) / np.tan(np.radians(fov_deg) / 2)
    return np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])


def ellipsoid_occupancy(points: np.ndarray, centre: np.ndarray, radii: np.ndarray) -> np.ndarray:
    return (((points - centre) / radii) ** 2).sum(-1) < 1.0


def render_ellipsoid(K: np.ndarray, T: np.ndarray, size: int, centre, radii, colour) -> np.ndarray:
    """RGB uint8 (size, size, 3): Lambertian ellipsoid on white, one ray per pixel centre."""
    centre, radii = np.asarray(centre, float), np.asarray(radii, float)
    R, t = T[:, :3], T[:, 3]
    cam = -R.T @ t
    u, v = np.meshgrid(np.arange(size) + 0.5, np.arange(size) + 0.5)
    pix = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T
    d = pix @ R  # camera → world directions (R^T d_cam), as row vectors
    o = (cam - centre) / radii
    dd = d / radii
    a, b, c = (dd * dd).sum(-1), 2 * (dd * o).sum(-1), (o * o).sum() - 1.0
    disc = b * b - 4 * a * c
    hit = disc > 0
    s = (-b - np.sqrt(np.where(hit, disc, 0))) / (2 * a)
    hit &= s > 0
    p = cam + s[..., None] * d
    n = (p - centre) / radii**2
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    shade = 0.3 + 0.7 * np.clip(n @ np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5]), 0, 1)
    img = np.where(hit[..., None], shade[..., None] * np.asarray(colour, float), 1.0)
    return (img * 255).round().astype(np.uint8)


def write_object(
    folder: Path, centre, radii, colour=(0.8, 0.3, 0.2), size: int = 32, n_views: int = 6,
    n_points: int = 4096, seed: int = 0, occnet_layout: bool = False,
) -> None:
    """One object folder; ``occnet_layout`` writes img_choy2016/*.jpg + cameras.npz only."""
    rng = np.random.default_rng(seed)
    centre, radii = np.asarray(centre, float), np.asarray(radii, float)
    K = intrinsics(size)
    Ts = [look_at(az, el, 1.6) for az, el in zip(np.linspace(0, 360, n_views, endpoint=False) + 15,
                                                    np.tile([20.0, -10.0, 35.0], n_views)[:n_views])]
    img_dir = folder / ("img_choy2016" if occnet_layout else "img")
    img_dir.mkdir(parents=True, exist_ok=True)
    cams: dict[str, np.ndarray] = {}
    views = []
    for k, T in enumerate(Ts):
        img = render_ellipsoid(K, T, size, centre, radii, colour)
        name = f"{k:03d}.{'jpg' if occnet_layout else 'png'}"
        Image.fromarray(img).save(img_dir / name, quality=95)
        R_o = T[:, :3] / SCALE
        cams[f"world_mat_{k}"] = np.concatenate([R_o, (T[:, 3] - R_o @ LOC)[:, None]], 1).astype(np.float32)
        cams[f"camera_mat_{k}"] = K.astype(np.float32)
        views.append({"file": f"img/{name}", "K": K.tolist(), "T": T.tolist()})
    np.savez(img_dir / "cameras.npz", **cams)
    if not occnet_layout:
        (folder / "cameras.json").write_text(json.dumps({
            "frame": "opencv", "coordinates": "normalized", "image_size": [size, size],
            "loc": LOC.tolist(), "scale": SCALE, "views": views}))
    pts = rng.uniform(-0.55, 0.55, (n_points, 3))
    np.savez(folder / "points.npz", points=pts.astype(np.float16),
             occupancies=np.packbits(ellipsoid_occupancy(pts, centre, radii)),
             loc=LOC.astype(np.float32), scale=np.float32(SCALE))
    dirs = rng.normal(size=(n_points, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    near = centre + dirs * radii + rng.normal(scale=0.05, size=(n_points, 3))
    np.savez(folder / "points_surface.npz", points=near.astype(np.float16),
             occupancies=np.packbits(ellipsoid_occupancy(near, centre, radii)),
             loc=LOC.astype(np.float32), scale=np.float32(SCALE))


#: (centre, radii, colour) of the objects of each category.
SHAPES = {
    "ball": [((0.05, 0.0, -0.05), (0.3, 0.3, 0.3), (0.8, 0.3, 0.2)),
             ((-0.05, 0.05, 0.0), (0.25, 0.25, 0.25), (0.2, 0.6, 0.3))],
    "egg": [((0.0, 0.05, 0.05), (0.2, 0.4, 0.25), (0.2, 0.3, 0.8)),
            ((0.05, -0.05, 0.0), (0.35, 0.15, 0.2), (0.7, 0.7, 0.2))],
    "blob": [((0.02, -0.03, 0.04), (0.45, 0.32, 0.38), (0.3, 0.6, 0.8)),
             ((-0.03, 0.02, 0.0), (0.3, 0.42, 0.36), (0.8, 0.5, 0.3))],
}


def make_recon_dataset(
    root: Path, categories: tuple[str, ...] = ("ball", "egg"), size: int = 32, n_views: int = 6,
    n_points: int = 4096, occnet_layout: bool = False,
) -> Path:
    """A data set of 2 objects per category; train.lst/val.lst/test.lst all list both."""
    root = Path(root)
    meta = {}
    for ci, cat in enumerate(categories):
        ids = []
        for i, (centre, radii, colour) in enumerate(SHAPES[cat]):
            model_id = f"{cat}-{i:05d}"
            write_object(root / cat / model_id, centre, radii, colour, size, n_views, n_points,
                         seed=10 * ci + i, occnet_layout=occnet_layout)
            ids.append(model_id)
        for split in ("train", "val", "test"):
            (root / cat / f"{split}.lst").write_text("\n".join(ids) + "\n")
        meta[cat] = {"id": cat, "name": cat}
    import yaml

    (root / "metadata.yaml").write_text(yaml.safe_dump(meta))
    (root / "dataset.json").write_text(json.dumps({"id": "tiny-ellipsoids"}))
    return root
