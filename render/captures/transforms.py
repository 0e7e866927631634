"""nerfstudio ``transforms.json`` and NeRF-synthetic ``transforms_{train,val,test}.json``.

Both list ``frames`` with a ``file_path`` (relative to the JSON file's folder; NeRF-synthetic's has
no extension: ``.png`` is added) and a ``transform_matrix`` (4x4 camera -> world, OpenGL axes:
x right, y up, z backwards; render/cameras.py :func:`~render.cameras.opencv_from_opengl`).
Intrinsics, per frame first, else at the top level: ``fl_x`` / ``fl_y`` / ``cx`` / ``cy`` (pixels;
``fl_y`` defaults to ``fl_x``, the principal point to the image centre), else ``camera_angle_x``
(NeRF-synthetic: horizontal field of view in radians, square pixels; ``camera_angle_y`` for fy);
distortion ``k1``, ``k2``, ``k3``, ``p1``, ``p2``; the size ``w`` / ``h``, else the image's.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from core.documents import read_list_document
from core.errors import InputError
from render import cameras
from render.captures.capture import SUPPORTED_MODELS, Capture, Lens, check_images_exist
from render.images import open_image

_DISTORTION = ("k1", "k2", "k3", "p1", "p2")


def _number(entry: dict, key: str, where: str, path: Path) -> float | None:
    value = entry.get(key)
    if value is None:
        return None
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {key} must be a number, got {value!r}", path) from None
    if not math.isfinite(value):
        raise InputError(f"{where}: {key} must be finite, got {value!r}", path)
    return value


def _lens(doc: dict, frame: dict, k: int, image: Path, path: Path) -> Lens:
    """The lens of frame ``k``: its own keys, else the document's (module docstring)."""
    where = f"frame {k}"

    def get(key: str) -> float | None:
        own = _number(frame, key, where, path)
        return own if own is not None else _number(doc, key, "the top level", path)

    width, height = get("w"), get("h")
    if width is None or height is None:
        with open_image(image) as im:
            width, height = im.size
    fx, fy = get("fl_x"), get("fl_y")
    if fx is None:
        angle_x = get("camera_angle_x")
        if angle_x is None:
            raise InputError(f"{where} has no intrinsics: give fl_x (and fl_y, cx, cy) or camera_angle_x, per frame "
                             "or at the top level", path)
        fx = 0.5 * width / math.tan(0.5 * angle_x)
        angle_y = get("camera_angle_y")
        fy = fx if angle_y is None else 0.5 * height / math.tan(0.5 * angle_y)
    fy = fx if fy is None else fy
    cx, cy = get("cx"), get("cy")
    model = str(frame.get("camera_model") or doc.get("camera_model") or "OPENCV")
    if model not in SUPPORTED_MODELS:
        raise InputError(f"{where} has the camera model {model}, which is not supported (supported: "
                         f"{', '.join(SUPPORTED_MODELS)})", path)
    lens = Lens(model=model, width=int(width), height=int(height), fx=fx, fy=fy,
                cx=0.5 * width if cx is None else cx, cy=0.5 * height if cy is None else cy,
                **{key: get(key) or 0.0 for key in _DISTORTION})
    problem = lens.problem()
    if problem:
        raise InputError(f"{where}: {problem}", path)
    return lens


def _image_path(path: Path, file_path: str, synthetic: bool) -> Path:
    """The image of a frame's ``file_path``: NeRF-synthetic's carries no extension (``.png`` added)."""
    image = path.parent / file_path
    if synthetic and not image.suffix:
        image = image.with_name(image.name + ".png")
    elif not image.suffix and not image.is_file() and image.with_name(image.name + ".png").is_file():
        image = image.with_name(image.name + ".png")
    return image


def read_transforms(path: str | Path, flavour: str = "nerfstudio") -> Capture:
    """The frames of a nerfstudio (``flavour`` "nerfstudio") or NeRF-synthetic ("nerf-synthetic")
    transforms file."""
    path = Path(path)
    doc = read_list_document(path, "frames", "no such transforms file")
    synthetic = flavour == "nerf-synthetic"
    names, images, poses = [], [], []
    for k, frame in enumerate(doc["frames"]):
        if not isinstance(frame, dict) or not isinstance(frame.get("file_path"), str):
            raise InputError(f"frame {k} has no 'file_path'", path)
        try:
            pose = np.asarray(frame["transform_matrix"], float)
        except (KeyError, TypeError, ValueError):
            raise InputError(f"frame {k} has no numeric 'transform_matrix'", path) from None
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise InputError(f"frame {k}: transform_matrix must be a finite 4x4 matrix, got shape {pose.shape}", path)
        problem = cameras.rotation_problem(pose[:3])
        if problem:
            raise InputError(f"frame {k}: transform_matrix: {problem.replace('of T ', '')}", path)
        names.append(frame["file_path"])
        images.append(_image_path(path, frame["file_path"], synthetic))
        poses.append(cameras.opencv_from_opengl(pose))
    check_images_exist(images, names, path, path.parent)
    lenses = [_lens(doc, frame, k, image, path) for k, (frame, image) in enumerate(zip(doc["frames"], images))]
    notes = []
    if doc.get("applied_transform") is not None:
        notes.append("the capture frame is the file's (after its applied_transform)")
    return Capture(flavour, path, names, images, lenses, np.stack(poses), None, notes)
