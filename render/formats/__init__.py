"""Files other tools read, written beside an object folder's own (``3d43d render --formats``,
``dataset make --formats``); docs/render.md, "Formats for other tools", describes each one and
docs/conventions.md, "Capture formats (written)", their frames.

This module only names and checks the formats (no heavy imports: the CLI checks ``--formats``
before Mitsuba is loaded); :func:`render.writer.write_render_outputs` writes them, each with its
module here.
"""

from __future__ import annotations

#: Every format name, what it writes (relative to the object folder), for ``--help`` and errors.
FORMATS = {
    "nerf-synthetic": "transforms_{train,val,test}.json + RGBA images (3DGS, nvdiffrec, instant-ngp's Blender loader)",
    "nerfstudio": "transforms.json with RGBA images and depth_file_path (16-bit PNG, thousandths of a unit)",
    "nerfstudio-mask": "nerfstudio, plus our masks as its mask_path (an ignore-mask: black pixels never train)",
    "nerfstudio-ply": "nerfstudio, plus ply_file_path points.ply (surface samples, for splatting's initial points)",
    "colmap": "a COLMAP text model sparse/0/{cameras,images,points3D}.txt of our exact poses (images in img/)",
    "exr": "depth/kkk.exr (z-depth), normal/kkk.exr (world frame), normal_camera/kkk.exr (OpenCV camera frame)",
}
#: What ``3d43d render`` writes when ``--formats`` is not given (``dataset make`` writes none by default).
DEFAULT_FORMATS = ("nerf-synthetic",)
#: Formats whose images are RGBA with a transparent background (the renderer then keeps them).
NEEDS_RGBA = frozenset({"nerf-synthetic", "nerfstudio", "nerfstudio-mask", "nerfstudio-ply"})


def format_problem(names: tuple[str, ...] | list[str]) -> str | None:
    """Why ``names`` is not a list of formats (one line naming the known ones), or None."""
    unknown = [n for n in names if n not in FORMATS]
    if unknown:
        return (f"unknown format{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} in formats "
                f"(known: {', '.join(FORMATS)}; none: an empty list)")
    twice = sorted({n for n in names if list(names).count(n) > 1})
    if twice:
        return f"formats names {', '.join(map(repr, twice))} twice"
    return None


def needs_rgba(names: tuple[str, ...] | list[str]) -> bool:
    """True when one of the formats ``names`` writes RGBA images."""
    return any(n in NEEDS_RGBA for n in names)


def nerfstudio_options(names: tuple[str, ...] | list[str]) -> dict[str, bool] | None:
    """``{"mask": ..., "ply": ...}`` when a nerfstudio format is among ``names``, else None."""
    if not any(n.startswith("nerfstudio") for n in names):
        return None
    return {"mask": "nerfstudio-mask" in names, "ply": "nerfstudio-ply" in names}
