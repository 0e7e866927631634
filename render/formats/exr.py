"""Depth and normals as 32-bit float OpenEXR, written with Mitsuba's ``mi.Bitmap`` (no other dependency).

* ``depth/kkk.exr``: one channel ``Y``, the z-depth along the optical axis (normalized units, 0 on
  background), bit for bit ``depth/kkk.npz``'s;
* ``normal/kkk.exr``: channels ``R, G, B`` = the x, y, z of the unit normal in the WORLD frame
  (the normalized object frame, +y up; ``normal/kkk.npz``'s, but float32), 0 on background;
* ``normal_camera/kkk.exr``: the same normals in the OpenCV CAMERA frame of the view (x right,
  y down, z forward: ``R n``, ``render.cameras.normals_to_camera``).

Standard channel names, so OpenCV, imageio and OpenEXR read them; each file's header states what
it holds (string attributes ``quantity``, ``frame``, ``channel_meaning``, ``background``), as
:func:`read_exr` returns them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.atomic import atomic_path

FRAME_WORLD = "world: the normalized object frame (object centred, largest bounding-box edge 1, +y up)"
FRAME_CAMERA = "camera: OpenCV camera frame of this view (x right, y down, z forward); n_camera = R n_world"


def _bitmap(array: np.ndarray, metadata: dict[str, str]):
    import mitsuba as mi

    array = np.ascontiguousarray(array, dtype=np.float32)
    fmt = mi.Bitmap.PixelFormat.Y if array.ndim == 2 else mi.Bitmap.PixelFormat.RGB
    bitmap = mi.Bitmap(array if array.ndim == 3 else array[..., None], fmt)
    props = bitmap.metadata()
    for key, value in metadata.items():
        props[key] = value
    return bitmap


def write_exr(path: Path, array: np.ndarray, metadata: dict[str, str]) -> None:
    """Write ``array`` (H, W) as channel Y or (H, W, 3) as R, G, B, float32, with string ``metadata``."""
    with atomic_path(path) as tmp:
        _bitmap(array, metadata).write(str(tmp))


def read_exr(path: str | Path) -> tuple[np.ndarray, dict[str, str], list[str]]:
    """(float32 array (H, W) or (H, W, C), the header's string attributes, channel names) of an EXR file."""
    import mitsuba as mi

    bitmap = mi.Bitmap(str(path))
    props = bitmap.metadata()
    metadata = {key: props[key] for key in props.keys() if isinstance(props[key], str)}
    struct = bitmap.struct_()
    channels = [struct[i].name for i in range(bitmap.channel_count())]
    array = np.array(bitmap, copy=True)
    return (array[..., 0] if array.ndim == 3 and array.shape[-1] == 1 else array), metadata, channels


def depth_metadata() -> dict[str, str]:
    return {"quantity": "z-depth along the optical axis, normalized units", "frame": "camera (OpenCV z axis)",
            "channel_meaning": "Y = depth", "background": "0"}


def normal_metadata(frame: str) -> dict[str, str]:
    return {"quantity": "unit surface normal facing the camera", "frame": frame,
            "channel_meaning": "R, G, B = x, y, z", "background": "0, 0, 0"}
