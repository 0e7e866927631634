"""Shared helpers of the render tests: small meshes on disk, small configs, geometric checks."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import trimesh

from render.renderer import RenderConfig
from render.viewpoints import ViewpointConfig


def small_config(**overrides) -> RenderConfig:
    """A fast render config (48x40 px, 4 spp, 3 views on the sphere)."""
    views = overrides.pop("views", ViewpointConfig(kind="sphere", count=3, distance=2.2))
    return replace(RenderConfig(width=48, height=40, spp=4, fov_deg=45.0, views=views), **overrides)  # checked again


def lumpy_mesh() -> trimesh.Trimesh:
    """A non-convex test object, off the origin and not unit-sized (so loc/scale matter)."""
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.8)
    box = trimesh.creation.box(extents=(1.6, 0.5, 0.5))
    box.apply_translation((0.4, 0.6, 0.0))
    mesh = trimesh.util.concatenate([ball, box])
    mesh.apply_scale((3.0, 2.0, 2.5))
    mesh.apply_translation((10.0, -4.0, 2.0))
    return mesh


def coloured_boxes() -> trimesh.Trimesh:
    """A table-like union of four boxes, one face colour per box (like procedural parts)."""
    parts = []
    layout = [((1, .1, 1), (0, 0, 0)), ((.1, 1, .1), (.4, -.5, .4)), ((.1, 1, .1), (-.4, -.5, .4)), ((1, 1, .1), (0, .5, -.45))]
    for i, (extents, offset) in enumerate(layout):
        box = trimesh.creation.box(extents=extents)
        box.apply_translation(offset)
        box.visual.face_colors = [50 * i, 200, 100, 255]
        parts.append(box)
    return trimesh.util.concatenate(parts)


def write_meshes(folder: Path) -> dict[str, Path]:
    """Write a few valid meshes in different formats into ``folder``; returns name -> path."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = {
        "box": folder / "box.obj",
        "ball": folder / "ball.ply",
        "lumpy": folder / "lumpy.stl",
    }
    trimesh.creation.box(extents=(1.0, 2.0, 0.5)).export(paths["box"])
    trimesh.creation.icosphere(subdivisions=2).export(paths["ball"])
    lumpy_mesh().export(paths["lumpy"])
    return paths


def write_nan_obj(path: Path) -> Path:
    """An OBJ whose third vertex is NaN."""
    path.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    return path


def mask_hits(mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N,) bool: a projected point ``uv`` (N, 2) is covered by the mask (H, W).

    The mask is sampled at pixel centres, so a point inside the silhouette whose own pixel centre
    lies just outside it counts as covered when one of the 4 pixel centres around it is covered
    (the bilinear footprint of the point).
    """
    h, w = mask.shape
    i0 = np.floor(uv[:, 0] - 0.5).astype(int)
    j0 = np.floor(uv[:, 1] - 0.5).astype(int)
    hit = np.zeros(len(uv), bool)
    for di in (0, 1):
        for dj in (0, 1):
            i, j = i0 + di, j0 + dj
            ok = (i >= 0) & (i < w) & (j >= 0) & (j < h)
            hit[ok] |= mask[j[ok], i[ok]]
    return hit


def distance_to_surface(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(N,) distance of ``points`` (N, 3) to the surface of ``mesh``."""
    _, dist, _ = trimesh.proximity.closest_point(mesh, points)
    return dist


def assert_images_close(a: np.ndarray, b: np.ndarray, name: str = "") -> None:
    """8-bit images equal up to 1/255 in under 1% of the pixels (Mitsuba's film adds samples with
    atomic float additions whose order varies between runs)."""
    a, b = np.asarray(a).astype(int), np.asarray(b).astype(int)
    assert a.shape == b.shape, name
    assert np.abs(a - b).max() <= 1, name
    assert (a != b).any(axis=-1).mean() < 0.01, name


def assert_same_renders(root_a: Path, root_b: Path) -> None:
    """Two output trees hold the same files with the same content.

    Colour images are compared with :func:`assert_images_close`; everything else (masks, depth,
    normals, cameras) must be byte-identical.
    """
    from PIL import Image

    files_a = sorted(p.relative_to(root_a).as_posix() for p in root_a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(root_b).as_posix() for p in root_b.rglob("*") if p.is_file())
    assert files_a == files_b
    for name in files_a:
        a, b = (root / name for root in (root_a, root_b))
        if "/img/" in f"/{name}" and name.endswith(".png"):
            assert_images_close(np.asarray(Image.open(a)), np.asarray(Image.open(b)), name)
        else:
            assert a.read_bytes() == b.read_bytes(), name
