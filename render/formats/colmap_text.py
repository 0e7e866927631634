"""A COLMAP text model of a render: ``sparse/0/{cameras,images,points3D}.txt``.

COLMAP's ``images.txt`` pose is world-to-camera in the OpenCV camera frame, as our ``T``, with the
rotation as the quaternion ``QW QX QY QZ`` (``render.cameras.quaternion_from_rotation``); its pixel
centres are at ``i + 0.5`` as ours, so ``K`` is written as it is (PINHOLE: fx, fy, cx, cy). One
camera when every view shares ``K``, else one per view. Image names are relative to ``img/`` (the
image folder to give COLMAP-based tools). ``points3D.txt`` holds the depth maps' surface samples
(:mod:`render.formats.points`) with their tracks; cameras, poses and points are written as Python's
``repr`` (the shortest text of the same float64), so a reader gets our values back exactly; the
observations' pixel coordinates to 1e-6 px.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.atomic import write_text
from render import cameras, layout
from render.formats.points import SurfacePoints

#: The model's folder inside an object folder (COLMAP's ``sparse/0`` layout).
MODEL_DIR = "sparse/0"


def _num(x: float) -> str:
    return repr(float(x))  # the shortest text that reads back as the same float64


def camera_ids(K: np.ndarray) -> list[int]:
    """COLMAP camera id of each view: 1 for all when every K is equal, else 1..N."""
    shared = bool(np.all(K == K[0]))
    return [1] * len(K) if shared else list(range(1, len(K) + 1))


def write_model(folder: Path, K: np.ndarray, T: np.ndarray, size: tuple[int, int], points: SurfacePoints) -> Path:
    """Write the text model of cameras ``K`` (N, 3, 3), ``T`` (N, 3, 4) at ``size`` (W, H) and
    ``points`` into ``folder/sparse/0``; returns that folder."""
    w, h = size
    model = Path(folder) / MODEL_DIR
    model.mkdir(parents=True, exist_ok=True)
    ids = camera_ids(K)
    lines = ["# Camera list with one line of data per camera:", "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
             f"# Number of cameras: {len(set(ids))}"]
    for k in sorted({ids[k]: k for k in range(len(K))}.values()):
        fx, fy, cx, cy = K[k][0, 0], K[k][1, 1], K[k][0, 2], K[k][1, 2]
        lines.append(f"{ids[k]} PINHOLE {int(w)} {int(h)} {_num(fx)} {_num(fy)} {_num(cx)} {_num(cy)}")
    write_text(model / "cameras.txt", "\n".join(lines) + "\n")

    point_ids = np.arange(1, len(points.xyz) + 1)  # POINT3D_ID of point p is p + 1
    index_in_view = np.cumsum(points.seen, axis=0) - 1  # POINT2D_IDX of point p in view k where seen
    lines = ["# Image list with two lines of data per image:",
             "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
             "#   POINTS2D[] as (X, Y, POINT3D_ID)",
             f"# Number of images: {len(T)}, mean observations per image: {points.seen.sum() / max(len(T), 1):.1f}"]
    for k in range(len(T)):
        q = cameras.quaternion_from_rotation(T[k][:, :3])
        pose = " ".join(_num(v) for v in (*q, *T[k][:, 3]))
        lines.append(f"{k + 1} {pose} {ids[k]} {layout.view_name(k)}.png")
        rows = np.nonzero(points.seen[:, k])[0]
        # observations to 1e-6 px ("%.6f" formats 4x faster than repr, which the poses keep)
        lines.append(" ".join(["%.6f %.6f %d"] * len(rows)) % tuple(
            np.column_stack([points.uv[rows, k], point_ids[rows]]).ravel().tolist()))
    write_text(model / "images.txt", "\n".join(lines) + "\n")

    lines = ["# 3D point list with one line of data per point:",
             "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
             f"# Number of points: {len(points.xyz)}"]
    obs_point, obs_view = np.nonzero(points.seen)  # by point, then view
    pairs = np.column_stack([obs_view + 1, index_in_view[obs_point, obs_view]]).ravel().tolist()
    elements = ("%d %d\n" * len(obs_point) % tuple(pairs)).split("\n")  # "IMAGE_ID POINT2D_IDX" per observation
    ends = np.cumsum(points.seen.sum(axis=1)).tolist()
    xyz, rgb = points.xyz.tolist(), points.rgb.tolist()
    start = 0
    for p, end in enumerate(ends):
        (x, y, z), (r, g, b) = xyz[p], rgb[p]
        lines.append(f"{p + 1} {x!r} {y!r} {z!r} {r} {g} {b} 0 {' '.join(elements[start:end])}")
        start = end
    write_text(model / "points3D.txt", "\n".join(lines) + "\n")
    return model
