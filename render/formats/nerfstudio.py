"""nerfstudio's extras: 16-bit depth PNGs and a point cloud for ``ply_file_path``.

``depth_file_path`` images hold the z-depth (along the optical axis, as ``depth/kkk.npz``) in
thousandths of a unit as 16-bit grayscale PNG, nerfstudio's ``depth_unit_scale_factor = 1e-3``:
``depth = png * 1e-3``, exact to 5e-4; 0 is the background (no depth), and depths beyond
65.535 units are clipped there. The ``transforms.json`` itself is :func:`render.writer.transforms_doc`'s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.atomic import atomic_path

#: nerfstudio's ``depth_unit_scale_factor``: metres per PNG unit, here normalized units per PNG unit.
DEPTH_UNIT = 1e-3


def depth_to_png16(depth: np.ndarray) -> np.ndarray:
    """(H, W) uint16 thousandths of ``depth`` (H, W) (rounded, clipped to 0..65535)."""
    return np.clip(np.round(np.asarray(depth, np.float64) / DEPTH_UNIT), 0, 65535).astype(np.uint16)


def depth_from_png16(png: np.ndarray) -> np.ndarray:
    """float32 depth of a 16-bit depth image (the reader's side of :func:`depth_to_png16`)."""
    return (np.asarray(png, np.float64) * DEPTH_UNIT).astype(np.float32)


def write_depth_png(path: Path, depth: np.ndarray) -> None:
    """Write ``depth`` (H, W) as a 16-bit grayscale PNG (:func:`depth_to_png16`)."""
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(depth_to_png16(depth)).save(tmp, compress_level=1)


def write_ply(path: Path, xyz: np.ndarray, rgb: np.ndarray) -> None:
    """Binary little-endian PLY of points ``xyz`` (P, 3) with colours ``rgb`` (P, 3) uint8
    (float x, y, z; uchar red, green, blue: what nerfstudio's splatting reads as initial points)."""
    vertex = np.empty(len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                       ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    for i, axis in enumerate("xyz"):
        vertex[axis] = xyz[:, i]
    for i, channel in enumerate(("red", "green", "blue")):
        vertex[channel] = rgb[:, i]
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(xyz)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(header.encode("ascii"))
            f.write(vertex.tobytes())
