"""Users' images and masks, read one way by every command that takes them (score, refine, reconstruct).

PIL opens far more kinds of files than ``np.asarray(image.convert(...))`` reads correctly; this
module is the one reader of the images and masks users give us:

* **orientation**: the EXIF orientation is applied (``PIL.ImageOps.exif_transpose``), so a phone
  photo stored sideways with orientation 6 is read upright, as every viewer shows it;
* **bit depth**: greyscale of more than 8 bits is scaled by its range: 16-bit (``I;16``, and 32-bit
  ``I`` holding 16-bit values, as PNG stores them) by 65535; floating point (``F``) must lie in
  [0, 1] already;
* **modes**: paletted (``P``/``PA``, transparency included), ``LA``, ``RGBA``/``RGBa``, ``CMYK``
  (through its ICC profile to sRGB when it has one) and the rest become RGB plus, where the file
  has one, alpha; an alpha channel that is opaque everywhere counts as none (it says nothing about
  the object);
* **masks**: object where the mask is bright: 0/255 (8-bit), 0/65535 (16-bit), soft masks in
  between, and masks stored as 0/1 (integer images whose largest value is 1) alike; colour masks
  are read by their luminance. A mask with no object pixels is read (a view may miss the object)
  but warned about, naming the view: it is more often an inverted or mis-scaled file;
* **keying**: without masks or alpha, :class:`MaskKeying` takes the object as the pixels that differ
  from a background colour by more than a tolerance; its default suits JPEG photos.

Values are float32 in [0, 1], rows top first. An unreadable or missing file is an
:class:`InputError` naming it.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.configs import field_docs, require
from core.errors import InputError

log = logging.getLogger(__name__)

#: Said when an image is its cameras' size turned by 90 degrees.
TURNED_HINT = ("its size is the cameras' turned by 90 degrees: images are read upright (their EXIF orientation "
               "applied), so give cameras of the upright images")

#: Largest value of the 16-bit greyscale images PNG and TIFF store (and of 32-bit ``I`` images that hold them).
MAX_16BIT = 65535


@dataclass(frozen=True)
class MaskKeying:
    """Masks of images without alpha or mask files: the pixels that differ from the background colour."""

    background: tuple[float, float, float] | None = None
    """The colour behind the object, R,G,B in [0, 1] (``--mask-background``); None: no keying."""
    tolerance: float = 0.2
    """Largest difference (in [0, 1], the largest over R, G and B) of a background pixel from the background
    colour (``--mask-background-tolerance``). 0.2 keyed quality-90 JPEGs of our renders best (mean mask IoU
    against the exact masks 0.94-0.96 at 64-256 px, where 0.02 gave 0.74-0.91): it is above JPEG's noise
    and counts an antialiased edge pixel as object when about half of it is. Objects with parts of
    nearly the background's colour need a smaller one."""

    def __post_init__(self) -> None:
        require(0.0 <= self.tolerance < 1.0, f"--mask-background-tolerance must be in [0, 1), got {self.tolerance}")
        if self.background is not None:
            require(len(self.background) == 3 and all(0.0 <= c <= 1.0 for c in self.background),
                    f"--mask-background must be R,G,B in [0, 1], got {self.background}")

    def mask(self, rgb: np.ndarray) -> np.ndarray | None:
        """The object mask (H, W) float32 {0, 1} of ``rgb`` (H, W, 3); None without a background colour."""
        if self.background is None:
            return None
        difference = np.abs(rgb - np.asarray(self.background, np.float32)).max(axis=-1)
        return (difference > self.tolerance).astype(np.float32)


def parse_colour(text: str | None, flag: str) -> np.ndarray | None:
    """The colour ``"R,G,B"`` (each in [0, 1]) given with ``flag``, as (3,) float64; None for None."""
    if text is None:
        return None
    try:
        colour = np.array([float(c) for c in text.split(",")], np.float64)
    except ValueError:
        colour = np.zeros(0)
    if colour.shape != (3,) or not ((0 <= colour) & (colour <= 1)).all():
        raise InputError(f"{flag} must be R,G,B in [0, 1], got {text!r}")
    return colour


def add_keying_arguments(parser: argparse.ArgumentParser, background_help: str) -> None:
    """``--mask-background R,G,B`` and ``--mask-background-tolerance T``: the fields of :class:`MaskKeying`."""
    parser.add_argument("--mask-background", metavar="R,G,B", help=background_help)
    parser.add_argument("--mask-background-tolerance", type=float, metavar="T", default=MaskKeying.tolerance,
                        help=f"{field_docs(MaskKeying)['tolerance']} (default: {MaskKeying.tolerance:g})")


def keying_from_args(args: argparse.Namespace) -> MaskKeying:
    """The :class:`MaskKeying` of the flags :func:`add_keying_arguments` added."""
    colour = parse_colour(args.mask_background, "--mask-background")
    return MaskKeying(None if colour is None else tuple(float(c) for c in colour), args.mask_background_tolerance)


def open_image(path: str | Path):
    """The image at ``path`` as a loaded PIL image, upright (its EXIF orientation applied)."""
    from PIL import Image, ImageOps

    path = Path(path)
    try:
        with Image.open(path) as im:
            im.load()
            return ImageOps.exif_transpose(im)
    except FileNotFoundError:
        raise InputError("no such image", path) from None
    except IsADirectoryError:
        raise InputError("is a folder, not an image", path) from None
    except Exception as exc:  # noqa: BLE001 - PIL raises many kinds
        raise InputError(f"unreadable image: {exc}", path) from None


def _deep_grey(im, path: Path) -> tuple[np.ndarray, bool] | None:
    """(values (H, W) float32 as stored, whether they are integers) of a greyscale image of more than
    8 bits (``I;16*``, ``I``, ``F``); None for other modes. InputError for values outside the range
    the module docstring gives."""
    if im.mode.startswith("I;16"):
        return np.asarray(im).astype(np.float32), True
    if im.mode == "I":
        values = np.asarray(im)
        if values.size and (values.min() < 0 or values.max() > MAX_16BIT):
            raise InputError(f"32-bit greyscale image with values outside 0..{MAX_16BIT}: save it with 8 or 16 bits",
                             path)
        return values.astype(np.float32), True
    if im.mode == "F":
        values = np.asarray(im, np.float32)
        if not np.isfinite(values).all() or (values.size and (values.min() < 0 or values.max() > 1)):
            raise InputError("floating-point image with values outside [0, 1]", path)
        return values, False
    return None


def _to_srgb(im):
    """RGB of a CMYK image: through its ICC profile to sRGB when it has one, else PIL's conversion."""
    profile = im.info.get("icc_profile")
    if profile:
        import io

        from PIL import ImageCms

        try:
            source = ImageCms.ImageCmsProfile(io.BytesIO(profile))
            return ImageCms.profileToProfile(im, source, ImageCms.createProfile("sRGB"), outputMode="RGB")
        except Exception:  # noqa: BLE001 - a broken profile: fall back to the plain conversion
            log.debug("ICC conversion failed; converting CMYK naively", exc_info=True)
    return im.convert("RGB")


def read_rgb(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """``(rgb (H, W, 3) float32 in [0, 1], alpha (H, W) float32 in [0, 1] or None)`` of a user's image."""
    path = Path(path)
    im = open_image(path)
    grey = _deep_grey(im, path)
    if grey is not None:
        values, integers = grey
        values = values / MAX_16BIT if integers else values
        return np.repeat(values[..., None], 3, axis=-1), None
    if im.mode == "CMYK":
        return np.asarray(_to_srgb(im), np.float32) / 255.0, None
    has_alpha = "A" in im.mode or "a" in im.mode or (im.mode == "P" and "transparency" in im.info)
    if not has_alpha:
        return np.asarray(im.convert("RGB"), np.float32) / 255.0, None
    rgba = np.asarray(im.convert("RGBA"), np.float32) / 255.0
    alpha = np.ascontiguousarray(rgba[..., 3])
    return np.ascontiguousarray(rgba[..., :3]), (None if alpha.min() >= 1.0 else alpha)


def read_mask(path: str | Path, view: str) -> np.ndarray:
    """The object mask (H, W) float32 in [0, 1] of a mask file (see the module docstring); warns when it
    is empty, naming ``view``."""
    path = Path(path)
    im = open_image(path)
    grey = _deep_grey(im, path)
    if grey is not None:
        values, integers = grey
        scale = MAX_16BIT if integers else 1.0
    else:
        values = np.asarray((_to_srgb(im) if im.mode == "CMYK" else im).convert("L"), np.float32)
        integers, scale = True, 255.0
    if integers and values.size and values.max() == 1:  # stored as 0/1
        scale = 1.0
    mask = values / scale
    warn_if_empty(mask, view, path)
    return mask


def warn_if_empty(mask: np.ndarray, view: str, path: str | Path) -> None:
    """Warn (naming ``view`` and ``path``) when ``mask`` has no object pixel (none above 0.5)."""
    if not (mask > 0.5).any():
        log.warning("%s: the mask of %s is empty (no object pixels): is it inverted, or the wrong file?", path, view)
