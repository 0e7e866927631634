"""NeRF-synthetic (Blender) cameras: ``transforms_{train,val,test}.json`` beside RGBA images.

The layout the NeRF-synthetic readers take (3DGS, nvdiffrec, instant-ngp's and nerfstudio's Blender
loaders): per split a JSON file with ``camera_angle_x`` (the horizontal field of view in radians)
and ``frames``, each with ``file_path`` relative to the JSON file's folder and WITHOUT its
extension (readers add ``.png``) and ``transform_matrix``, the OpenGL camera-to-world pose
(camera x right, y up, z backwards; ``render.cameras.opengl_camera_to_world``). ``w``, ``h`` are
written too, and ``fl_x``, ``fl_y``, ``cx``, ``cy`` (pixels, centres at i + 0.5): at the top when
every view shares ``K``, else in every frame (readers that know only ``camera_angle_x`` assume
fx = fy and a centred principal point).

Views go to splits by index (:func:`split_views`): view k is in test when k % 8 == 0, in val
when k % 8 == 4, in train otherwise; a split that this leaves empty (fewer than 8 views) gets
every view.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.atomic import write_json
from render import cameras

#: Every HOLDOUT-th view (from view 0) is a test view, every HOLDOUT-th from HOLDOUT // 2 a val view.
HOLDOUT = 8


def split_views(n: int) -> dict[str, list[int]]:
    """View indices of each split of ``n`` views (module docstring)."""
    splits = {
        "train": [k for k in range(n) if k % HOLDOUT not in (0, HOLDOUT // 2)],
        "val": [k for k in range(n) if k % HOLDOUT == HOLDOUT // 2],
        "test": [k for k in range(n) if k % HOLDOUT == 0],
    }
    return {name: views or list(range(n)) for name, views in splits.items()}


def _intrinsics(K: np.ndarray) -> dict[str, float]:
    return {"fl_x": float(K[0, 0]), "fl_y": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2])}


def split_docs(K: np.ndarray, T: np.ndarray, size: tuple[int, int], stems: list[str]) -> dict[str, dict]:
    """``{split: transforms doc}`` of cameras ``K`` (N, 3, 3), ``T`` (N, 3, 4) at ``size`` (W, H),
    view k's RGBA image at ``stems[k] + ".png"``."""
    w, h = int(size[0]), int(size[1])
    shared = bool(np.all(K == K[0]))
    angle_x = float(2.0 * np.arctan(0.5 * w / K[0][0, 0]))
    docs = {}
    for split, views in split_views(len(K)).items():
        doc: dict = {"camera_angle_x": angle_x, "w": w, "h": h}
        if shared:
            doc.update(_intrinsics(K[0]))
        frames = []
        for k in views:
            frame: dict = {"file_path": stems[k]}
            if not shared:
                frame.update(camera_angle_x=float(2.0 * np.arctan(0.5 * w / K[k][0, 0])), w=w, h=h, **_intrinsics(K[k]))
            frame["transform_matrix"] = cameras.opengl_camera_to_world(T[k]).tolist()
            frames.append(frame)
        doc["frames"] = frames
        docs[split] = doc
    return docs


def write(folder: Path, K: np.ndarray, T: np.ndarray, size: tuple[int, int], stems: list[str]) -> list[Path]:
    """Write ``folder/transforms_{train,val,test}.json`` (:func:`split_docs`); returns their paths."""
    paths = []
    for split, doc in split_docs(K, T, size, stems).items():
        paths.append(Path(folder) / f"transforms_{split}.json")
        write_json(paths[-1], doc)
    return paths
