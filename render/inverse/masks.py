"""Object masks derived from the images themselves: soft coverage in [0, 1], not a hard threshold.

A refinement given only RGB images (``--inputs rgb``) takes its silhouettes from them, in order:

1. the image's **alpha channel** (straight alpha is coverage: our transparent renders store it so);
2. a **known background colour**: ``--mask-background R,G,B``, or the one recorded with our renders
   (``dataset.json`` "config" → "render" → "background", ``render.json`` "config" → "background";
   :func:`render_record`);
3. else a background **estimated from the image border** (:func:`border_background`); a border that
   is not one uniform colour is an :class:`InputError` saying what to pass instead.

Coverage from a known background (:func:`coverage_from_background`). Our colour pass is box
filtered, so a pixel is, in linear RGB, ``P = c F + (1 - c) B``: the fraction ``c`` of its samples
that hit the object, of colour ``F``, over the background ``B``.  Edge pixels lie on the segment
from ``B`` to ``F`` and ``c`` is their projection onto it, ``c = (P - B)·(F - B) / |F - B|²`` (all
three channels; a colour-blind distance would misjudge edges of coloured parts).  ``F`` is not known
at an edge pixel: it is taken from the object's pixels around it —

* the **support** is every pixel that differs from ``B`` by more than the background's noise (our
  renders: one 8-bit level; photos: a multiple of the border's spread; JPEG and WebP files: 20
  levels, above the ringing of their compression around edges, which the border does not show);
* the **interior** is the support eroded by one pixel (its 8 neighbours are in the support too):
  fully covered pixels, coverage 1; ``F`` of a pixel is the mean colour of the interior pixels in a
  5×5 window, else (thin parts, 1-2 pixels wide, have no interior) the support pixel of most contrast
  in that window (a weighted mean, weights ``|P - B|⁴``).

Bright faces. Under the studio light a top face can be as bright as a white background: 8-bit
clipping makes some of its pixels exactly the background colour (measured: up to 8.5 % of a
cabinet's object pixels, scattered as speckles by the path tracer's noise).  Colour cannot separate
those from the background, so space does: where the object around a pixel has less contrast to
``B`` than ``MaskConfig.faint`` (the colour evidence is weak), holes of the support up to
``MaskConfig.fill_radius`` pixels are closed (a binary closing) and count as covered; on a white
background (the only one clipping makes object pixels equal to) the faint support pixels there
count as covered too (coverage 1: a clipped colour cannot say how much), elsewhere (a dark part on
black) their edges keep the projection.  Next to
parts of clear contrast a background-coloured pixel stays background, so true gaps (between chair
legs) are kept.

Measured on a data set of our renders (13 procedural categories x 2 objects x 8 r2n2 views, 64²,
16 spp, studio light on white): mean IoU of ``coverage > 0.5`` against the exact pixel-centre masks
of ``mask/`` 0.959 (``MaskKeying`` at its default tolerance: 0.941; the true coverage of the same
renders, their alpha: 0.972, the ceiling at 64², where a pixel-wide part covers half a pixel whose
centre it misses); 0.976 against the true coverage. Per category (derived / keying / true coverage):
airplane 0.909/0.871/0.947, bench 0.952/0.957/0.961, cabinet 0.964/0.846/0.987, car 0.986/0.982/0.986,
chair 0.949/0.955/0.966, display 0.960/0.959/0.981, lamp 0.945/0.929/0.968, loudspeaker
0.960/0.890/0.978, rifle 0.928/0.938/0.941, sofa 0.985/0.983/0.985, table 0.963/0.966/0.971,
telephone 0.983/0.980/0.984, vessel 0.981/0.974/0.983.  What is left: white parts on white (airplane
tails, a cabinet's clipped top face near its far edge) and pixel-wide gaps between parts (chair slats).
The same renders as JPEG (every other view): 0.948 / 0.946 / 0.937 at quality 95 / 90 / 75 (the
keying: 0.929 / 0.928 / 0.925); a chair over a blue-grey background: 0.932 at 95, 0.879 at 75 (the
keying: 0.748 at 75).
Other backgrounds (13 categories x 1 object x 8 views): mid-grey 0.5 under the studio light 0.928,
black under the uniform light 0.951 (true coverage: 0.972; the keying: 0.763, 0.696): thin grey
legs on grey are the loss (bench 0.86).

No heavy imports (numpy and scipy.ndimage only).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.configs import require
from core.errors import InputError
from render.meshes import srgb_to_linear

#: What to pass when the masks cannot be derived, said by every such error.
DERIVE_HINT = "pass --masks, images with an alpha channel, or --mask-background R,G,B (the colour behind the object)"


@dataclass(frozen=True)
class MaskConfig:
    """How masks are derived from images without alpha (module docstring)."""

    noise_levels: float = 1.5
    """Smallest difference from the background, in 8-bit sRGB levels (largest over R, G, B), of a pixel
    in the object's support when the background is noise-free (our renders store it exactly; 1.5 is
    above the rounding of a colour to 8 bits)."""
    lossy_levels: float = 20.0
    """The support threshold (8-bit levels) of lossy-compressed images (JPEG, WebP), whose ringing
    around edges the border does not show: 20 keyed quality 75-95 JPEGs of our renders best (mean IoU
    against the exact masks 0.937-0.948, 12 levels: 0.855-0.951, the keying of ``--mask-background``:
    0.925-0.929)."""
    noise_sigmas: float = 4.0
    """The support threshold is at least this many robust standard deviations of the border's
    background pixels (photos: JPEG and sensor noise)."""
    faint: float = 30.0
    """Mean contrast (8-bit sRGB levels, largest channel) to the background of the object pixels
    around a pixel below which its colour does not tell object from background (bright faces on a
    white background) and holes there are filled by closing."""
    fill_radius: int = 1
    """Largest half-width (pixels) of the background-coloured holes closed inside faint object regions."""
    border_width: int = 2
    """Width in pixels of the image border a background is estimated from."""
    border_tolerance: float = 0.08
    """Largest difference (sRGB in [0, 1], largest channel) from the border's median colour of a
    pixel counted as that background."""
    border_fraction: float = 0.75
    """Smallest fraction of the border's pixels within ``border_tolerance`` of its median for the
    border to count as one uniform background (the object may touch the border elsewhere)."""

    def __post_init__(self) -> None:
        require(self.noise_levels > 0 and self.lossy_levels > 0 and self.noise_sigmas > 0,
                "noise_levels, lossy_levels and noise_sigmas must be > 0")
        require(self.faint >= 0, f"faint must be >= 0, got {self.faint}")
        require(0 <= self.fill_radius <= 16, f"fill_radius must be in 0..16, got {self.fill_radius}")
        require(self.border_width >= 1, f"border_width must be >= 1, got {self.border_width}")
        require(0 < self.border_tolerance < 1, f"border_tolerance must be in (0, 1), got {self.border_tolerance}")
        require(0.5 <= self.border_fraction <= 1, f"border_fraction must be in [0.5, 1], got {self.border_fraction}")


@dataclass(frozen=True)
class DerivedMask:
    """The mask derived from one image."""

    coverage: np.ndarray
    """(H, W) float32 in [0, 1]: the fraction of each pixel the object covers."""
    source: str
    """"alpha", "background" (a known background colour) or "border" (estimated from the image border)."""
    background: np.ndarray | None
    """(3,) sRGB in [0, 1] of the background used; None for alpha."""


# ---------------------------------------------------------------------------------------------
# Coverage over a known background
# ---------------------------------------------------------------------------------------------


def _window_mean(values: np.ndarray, weights: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(weighted mean of ``values`` (H, W, C) over size×size windows, summed weights (H, W))."""
    from scipy.ndimage import uniform_filter

    total = uniform_filter(weights, size, mode="constant")
    sums = np.stack([uniform_filter(values[..., c] * weights, size, mode="constant")
                     for c in range(values.shape[-1])], axis=-1)
    return sums / np.maximum(total, 1e-12)[..., None], total


def coverage_from_background(rgb: np.ndarray, background: np.ndarray, config: MaskConfig = MaskConfig(),
                             noise: float = 0.0, lossy: bool = False) -> np.ndarray:
    """Coverage (H, W) float32 in [0, 1] of an image ``rgb`` (H, W, 3) sRGB in [0, 1] over the
    background colour ``background`` (3,) sRGB; ``noise``: the robust standard deviation (sRGB,
    largest channel) of the background's pixels (0: exact); ``lossy``: a JPEG or WebP image (its
    support threshold is ``config.lossy_levels``). Method: module docstring."""
    from scipy.ndimage import binary_erosion

    rgb = np.asarray(rgb, np.float32)
    background = np.asarray(background, np.float32)
    contrast = np.abs(rgb - background).max(axis=-1) * 255.0  # 8-bit sRGB levels
    floor = config.lossy_levels if lossy else config.noise_levels
    support = contrast > max(floor, config.noise_sigmas * noise * 255.0)
    if not support.any():
        return np.zeros(contrast.shape, np.float32)
    filled, faint = _faint_holes_filled(support, contrast, config)
    interior = binary_erosion(filled, np.ones((3, 3), bool), border_value=0)
    linear, back = srgb_to_linear(rgb).astype(np.float32), srgb_to_linear(background).astype(np.float32)
    direction = _object_colour(linear, support, interior, contrast) - back
    along = (np.einsum("hwc,hwc->hw", linear - back, direction)
             / np.maximum(np.einsum("hwc,hwc->hw", direction, direction), 1e-12))
    coverage = np.where(support, np.clip(along, 0.0, 1.0), 0.0)
    coverage[interior | (filled & ~support)] = 1.0
    if background.min() >= 1.0 - 0.5 / 255:  # on white, faint pixels are clipped bright faces: all object
        coverage[filled & faint] = 1.0
    return coverage.astype(np.float32)


def _faint_holes_filled(support: np.ndarray, contrast: np.ndarray, config: MaskConfig) -> tuple[np.ndarray, np.ndarray]:
    """(``support`` (H, W) with its holes of up to ``fill_radius`` pixels closed where the object around
    has a mean ``contrast`` (H, W) below ``config.faint`` (bright faces on a bright background), those
    faint pixels (H, W))."""
    from scipy.ndimage import binary_closing

    radius = config.fill_radius
    if radius == 0 or config.faint == 0:
        return support, np.zeros_like(support)
    mean_contrast, count = _window_mean(contrast[..., None], support.astype(np.float32), 2 * radius + 1)
    faint = (count > 0) & (mean_contrast[..., 0] < config.faint)
    closed = binary_closing(np.pad(support, radius), np.ones((3, 3), bool), iterations=radius)[radius:-radius, radius:-radius]
    return support | (closed & faint), faint


def _object_colour(linear: np.ndarray, support: np.ndarray, interior: np.ndarray, contrast: np.ndarray) -> np.ndarray:
    """(H, W, 3) the object's linear colour ``F`` near each pixel: the mean of the ``interior`` pixels
    in its 5×5 window, else (thin parts) the support pixels there weighted by ``contrast``⁴."""
    colour, count = _window_mean(linear, interior.astype(np.float32), 5)
    strongest, _ = _window_mean(linear, (support * (contrast / 255.0) ** 4).astype(np.float32), 5)
    return np.where((count > 0)[..., None], colour, strongest)


# ---------------------------------------------------------------------------------------------
# The background: recorded, given, or from the border
# ---------------------------------------------------------------------------------------------


def border_pixels(rgb: np.ndarray, width: int) -> np.ndarray:
    """(M, 3) the pixels of the ``width``-pixel frame of ``rgb`` (H, W, 3)."""
    h, w = rgb.shape[:2]
    frame = np.zeros((h, w), bool)
    frame[:width], frame[-width:], frame[:, :width], frame[:, -width:] = True, True, True, True
    return rgb[frame]


def border_background(rgb: np.ndarray, config: MaskConfig = MaskConfig(),
                      where: str | Path | None = None) -> tuple[np.ndarray, float]:
    """(background (3,) sRGB, noise: robust std of its pixels) estimated from the border of ``rgb``
    (H, W, 3) sRGB: the border's median colour, when at least ``border_fraction`` of the border lies
    within ``border_tolerance`` of it; else InputError (one line, what to pass), naming ``where``."""
    pixels = border_pixels(np.asarray(rgb, np.float32), config.border_width)
    median = np.median(pixels, axis=0)
    distance = np.abs(pixels - median).max(axis=-1)
    near = distance <= config.border_tolerance
    if near.mean() < config.border_fraction:
        raise InputError(f"the image border is not one uniform background colour (only {near.mean():.0%} of it within "
                         f"{config.border_tolerance:g} of its median), so no mask can be derived: {DERIVE_HINT}", where)
    background = np.median(pixels[near], axis=0)
    noise = 1.4826 * float(np.median(np.abs(pixels[near] - background).max(axis=-1)))
    return background.astype(np.float32), noise


def derive_mask(rgb: np.ndarray, alpha: np.ndarray | None, background: np.ndarray | None = None,
                config: MaskConfig = MaskConfig(), where: str | Path | None = None, lossy: bool = False) -> DerivedMask:
    """The coverage of one image ``rgb`` (H, W, 3) sRGB in [0, 1] with its ``alpha`` (H, W) or None:
    alpha when there is one, else over ``background`` (3,) sRGB, else over the border's colour
    (:func:`border_background`; InputError naming ``where`` when it is not uniform); ``lossy``: the
    image was stored lossy-compressed (:func:`is_lossy`)."""
    if alpha is not None:
        return DerivedMask(np.clip(np.asarray(alpha, np.float32), 0, 1), "alpha", None)
    if background is not None:
        background = np.asarray(background, np.float32)
        pixels = border_pixels(np.asarray(rgb, np.float32), config.border_width)
        near = np.abs(pixels - background).max(axis=-1) <= config.border_tolerance
        noise = 1.4826 * float(np.median(np.abs(pixels[near] - background).max(axis=-1))) if near.any() else 0.0
        return DerivedMask(coverage_from_background(rgb, background, config, noise, lossy), "background", background)
    colour, noise = border_background(rgb, config, where)
    return DerivedMask(coverage_from_background(rgb, colour, config, noise, lossy), "border", colour)


#: PIL formats whose compression is lossy (ringing around edges).
LOSSY_FORMATS = ("JPEG", "MPO", "WEBP")


def is_lossy(path: str | Path) -> bool:
    """Whether the image file at ``path`` is stored in a lossy format (:data:`LOSSY_FORMATS`; its header
    only is read; the pixels are read by :func:`render.images.read_rgb`)."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            return im.format in LOSSY_FORMATS
    except Exception:  # noqa: BLE001 - read_rgb names the unreadable file
        return False


@dataclass(frozen=True)
class RenderRecord:
    """What a data set or render root records of how its images look (:func:`render_record`)."""

    background: tuple[float, float, float] | None
    """sRGB background colour behind the objects; None: transparent (RGBA images)."""
    scene: str
    """The lighting: the scene template (a name in scenes/ or a JSON path)."""


def render_record(folder: str | Path) -> RenderRecord | None:
    """The render settings recorded at the data set / render root at or above ``folder``
    (``dataset.json`` "config" → "render", or its flat form of generators <= 3; ``render.json``
    "config"), or None when there is none (photos)."""
    from core.outputs import ROOT_FILES, dataset_root_of
    from render.renderer import RenderSettings

    root = dataset_root_of(Path(folder))
    if root is None:
        return None
    for name in ROOT_FILES:
        path = root / name
        if not path.is_file():
            continue
        try:
            config = json.loads(path.read_text(encoding="utf-8")).get("config") or {}
        except (ValueError, UnicodeDecodeError, AttributeError):
            raise InputError("not valid JSON: its render settings (background, lighting) cannot be read", path) from None
        settings = config.get("render", config) if isinstance(config.get("render"), dict) else config
        defaults = RenderSettings()
        transparent = bool(settings.get("transparent", defaults.transparent))
        background = settings.get("background", list(defaults.background))
        return RenderRecord(None if transparent else tuple(float(c) for c in background),
                            str(settings.get("scene", defaults.scene)))
    return None
