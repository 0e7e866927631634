"""What an importer reads: :class:`Lens` (a camera's intrinsics and distortion), :class:`Capture`
(views in the capture's own frame), and the masks given beside the images.

Frames: every :class:`Capture` holds OpenCV world-to-camera ``T`` in the capture's frame (the
conversions are in render/cameras.py, "capture formats"); pixel centres at ``i + 0.5``
(COLMAP's and nerfstudio's convention as well as ours, docs/conventions.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.errors import InputError

#: Lens models the importers undistort (COLMAP's names; nerfstudio's ``camera_model`` uses the same).
SUPPORTED_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")
#: Mask file suffixes tried for an image ``name.ext``: ``name.png`` then ``name.ext.png`` (COLMAP's).
MASK_SUFFIX = ".png"


@dataclass(frozen=True)
class Lens:
    """Pixel intrinsics and OpenCV distortion of one camera (all zero: a pinhole)."""

    model: str
    """The model it was read as (one of :data:`SUPPORTED_MODELS`)."""
    width: int
    """Image width in pixels."""
    height: int
    """Image height in pixels."""
    fx: float
    """Focal length along x, pixels."""
    fy: float
    """Focal length along y, pixels."""
    cx: float
    """Principal point x, pixels (pixel centres at i + 0.5)."""
    cy: float
    """Principal point y, pixels."""
    k1: float = 0.0
    """Radial distortion, r^2 coefficient."""
    k2: float = 0.0
    """Radial distortion, r^4 coefficient."""
    k3: float = 0.0
    """Radial distortion, r^6 coefficient (nerfstudio's OPENCV; COLMAP's OPENCV has none)."""
    p1: float = 0.0
    """Tangential distortion p1."""
    p2: float = 0.0
    """Tangential distortion p2."""

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distorted(self) -> bool:
        return any(v != 0.0 for v in (self.k1, self.k2, self.k3, self.p1, self.p2))

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height

    def problem(self) -> str | None:
        """What is wrong with it (non-finite, focal lengths <= 0, an empty image), or None."""
        values = (self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.k3, self.p1, self.p2)
        if not all(np.isfinite(values)):
            return "non-finite intrinsics"
        if not (self.fx > 0 and self.fy > 0):
            return f"focal lengths must be > 0 pixels, got fx = {self.fx:g}, fy = {self.fy:g}"
        if not (self.width > 0 and self.height > 0):
            return f"image size must be > 0, got {self.width}x{self.height}"
        return None


def lens_from_params(model: str, width: int, height: int, params: list[float], where: str | Path,
                     camera: str) -> Lens:
    """A :class:`Lens` of COLMAP model ``model`` with its ``params`` in COLMAP's order; InputError
    naming ``camera`` for another model or a wrong number of parameters."""
    layouts = {
        "SIMPLE_PINHOLE": ("f", "cx", "cy"),
        "PINHOLE": ("fx", "fy", "cx", "cy"),
        "SIMPLE_RADIAL": ("f", "cx", "cy", "k1"),
        "RADIAL": ("f", "cx", "cy", "k1", "k2"),
        "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
    }
    if model not in layouts:
        raise InputError(f"{camera} has the camera model {model}, which is not supported "
                         f"(supported: {', '.join(SUPPORTED_MODELS)}; undistort it first, e.g. colmap image_undistorter)",
                         where)
    names = layouts[model]
    if len(params) != len(names):
        raise InputError(f"{camera}: model {model} takes {len(names)} parameters ({', '.join(names)}), got {len(params)}",
                         where)
    values = dict(zip(names, (float(p) for p in params)))
    if "f" in values:
        values["fx"] = values["fy"] = values.pop("f")
    lens = Lens(model=model, width=int(width), height=int(height), **values)
    problem = lens.problem()
    if problem:
        raise InputError(f"{camera}: {problem}", where)
    return lens


@dataclass
class Capture:
    """N posed views read from a capture format, in the capture's frame."""

    format: str
    """The format read: "colmap", "nerfstudio" or "nerf-synthetic"."""
    source: Path
    """The model folder or transforms file read."""
    names: list[str]
    """Each view's image name as the capture gives it (relative to the image folder)."""
    images: list[Path]
    """Each view's image file."""
    lenses: list[Lens]
    """Each view's intrinsics and distortion."""
    T: np.ndarray
    """(N, 3, 4) OpenCV world-to-camera extrinsics in the capture's frame."""
    points: np.ndarray | None = None
    """(M, 3) sparse scene points in the capture's frame (COLMAP's points3D), or None."""
    notes: list[str] = field(default_factory=list)
    """What the reader decided that the summary should say."""

    def __len__(self) -> int:
        return len(self.names)


def check_images_exist(images: list[Path], names: list[str], where: str | Path, folder: str | Path) -> None:
    """InputError naming the images that are not there (the first ten and how many in all)."""
    missing = [name for name, path in zip(names, images) if not path.is_file()]
    if missing:
        shown = ", ".join(missing[:10]) + (f" and {len(missing) - 10} more" if len(missing) > 10 else "")
        raise InputError(f"{len(missing)} of {len(images)} images named by {Path(where).name} are missing from "
                         f"{folder}: {shown}", where)


def mask_files(names: list[str], masks: Path) -> list[Path]:
    """The mask of each image name in the folder ``masks`` (``a/b.jpg`` -> ``a/b.png``, else
    ``a/b.jpg.png``, else the same without the image's folders: ``b.png``, ``b.jpg.png``); InputError
    naming the images without one."""
    if not masks.is_dir():
        raise InputError("no such mask folder", masks)
    found, missing = [], []
    for name in names:
        base = Path(name).name
        candidates = [masks / Path(name).with_suffix(MASK_SUFFIX), masks / (name + MASK_SUFFIX),
                      masks / Path(base).with_suffix(MASK_SUFFIX), masks / (base + MASK_SUFFIX)]
        path = next((c for c in candidates if c.is_file()), None)
        if path is None:
            missing.append(name)
        found.append(path)
    if missing:
        shown = ", ".join(missing[:10]) + (f" and {len(missing) - 10} more" if len(missing) > 10 else "")
        raise InputError(f"no mask for {len(missing)} of {len(names)} images (want <name>.png, 255 = object): {shown}",
                         masks)
    return found
