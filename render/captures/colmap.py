"""COLMAP sparse models (``cameras``, ``images``, ``points3D`` as ``.bin`` or ``.txt``) read through
pycolmap: each registered image's ``cam_from_world`` (world -> camera, OpenCV: our ``T`` as it is,
render/cameras.py :func:`~render.cameras.opencv_from_colmap`), its camera's model and parameters,
and the sparse points."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from core.errors import InputError
from render import cameras
from render.captures.capture import Capture, check_images_exist, lens_from_params


def read_colmap(sparse: str | Path, images: str | Path) -> Capture:
    """The registered images of the COLMAP model in ``sparse`` with their files in ``images``."""
    sparse, images = Path(sparse), Path(images)
    if not sparse.is_dir():
        raise InputError("no such COLMAP model folder (want cameras, images, points3D .bin or .txt)", sparse)
    if not images.is_dir():
        raise InputError("no such image folder", images)
    try:
        import pycolmap
    except ImportError:  # pragma: no cover - a dependency of the project
        raise InputError("reading COLMAP models needs pycolmap (pip install pycolmap)", sparse) from None
    try:
        model = pycolmap.Reconstruction(str(sparse))
    except (ValueError, RuntimeError) as exc:
        reason = re.sub(r"^\[[^\]]*\]\s*", "", str(exc).splitlines()[0] if str(exc) else "unreadable")
        raise InputError(f"not a COLMAP model: {reason}", sparse) from None
    registered = sorted((im for im in model.images.values() if im.has_pose), key=lambda im: im.name)
    if not registered:
        raise InputError("the COLMAP model has no registered image", sparse)
    lenses, cache = [], {}
    for image in registered:
        if image.camera_id not in cache:
            cam = model.cameras[image.camera_id]
            cache[image.camera_id] = lens_from_params(cam.model.name, cam.width, cam.height, list(cam.params), sparse,
                                                      f"camera {image.camera_id}")
        lenses.append(cache[image.camera_id])
    T = np.stack([cameras.opencv_from_colmap(_cam_from_world(im).matrix()) for im in registered])
    names = [im.name for im in registered]
    paths = [images / name for name in names]
    check_images_exist(paths, names, sparse, images)
    points = np.array([p.xyz for p in model.points3D.values()], float).reshape(-1, 3)
    notes = []
    if len(registered) < len(model.images):
        notes.append(f"{len(model.images) - len(registered)} unregistered images left out")
    return Capture("colmap", sparse, names, paths, lenses, T, points if len(points) else None, notes)


def _cam_from_world(image):
    """An image's ``cam_from_world`` Rigid3d: a method since pycolmap 3.12 (rigs and frames), a property before."""
    pose = image.cam_from_world
    return pose() if callable(pose) else pose
