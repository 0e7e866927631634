"""A :class:`~render.captures.capture.Capture` written as an object folder of our layout
(docs/conventions.md, "Object folders"; docs/captures.md):

``img/kkk.png`` (the images resampled to square-pixel pinhole cameras, RGBA when they carry
alpha), ``mask/kkk.png`` (0/255, when there are masks), ``cameras.json`` (OpenCV, normalized
frame; each view's ``source`` names the capture's image), ``transforms.json`` (nerfstudio, the
same cameras) and ``normalization.json`` (render/captures/normalization.py). Written atomically
(``core.atomic.atomic_dir``): a failed import leaves nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.atomic import atomic_dir, write_json
from core.errors import InputError
from render import cameras, layout
from render.captures.capture import Capture, mask_files
from render.captures.normalization import NORMALIZATION_FILE, Normalization, NormalizationConfig, choose_normalization
from render.captures.undistort import resample, resampling
from render.images import TURNED_HINT, read_mask, read_rgb
from render.inverse.observations import check_cameras


@dataclass(frozen=True)
class Imported:
    """What an import wrote."""

    folder: Path
    """The object folder."""
    views: int
    """Views written."""
    size: tuple[int, int]
    """(W, H) of the written images."""
    mask_source: str
    """"files" (--masks), "alpha" (the images'), or "none"."""
    resampled: int
    """Views resampled (distortion, or fx != fy)."""
    normalization: Normalization
    """The similarity chosen."""
    notes: tuple[str, ...]
    """The reader's notes."""

    def summary(self) -> str:
        lines = [f"imported {self.views} views into {self.folder} ({self.size[0]}x{self.size[1]} px, masks: "
                 f"{self.mask_source}, {self.resampled} resampled to square-pixel pinhole cameras)",
                 f"normalization: {self.normalization.how}"]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


def _to_uint8(values: np.ndarray) -> np.ndarray:
    return np.clip(np.round(values * 255.0), 0, 255).astype(np.uint8)


def import_capture(capture: Capture, out: str | Path, masks: str | Path | None = None,
                   cfg: NormalizationConfig | None = None, progress: bool = True) -> Imported:
    """Write ``capture`` as the object folder ``out`` (module docstring); masks from the folder
    ``masks`` (PNGs named like the images, 255 = object), else the images' alpha, else none."""
    from PIL import Image
    from tqdm import tqdm

    cfg = cfg or NormalizationConfig()
    out = Path(out)
    plans = [resampling(lens) for lens in capture.lenses]
    sizes = sorted({plan.size for plan in plans})
    if len(sizes) != 1:
        raise InputError(f"the views resample to images of different sizes {sizes}: one object folder holds views "
                         "of one size (import the cameras separately)", capture.source)
    size = sizes[0]
    mask_paths = mask_files(capture.names, Path(masks)) if masks is not None else None
    K = np.stack([plan.K for plan in plans])
    kept_masks, alphas = [], []
    with atomic_dir(out) as tmp:
        for kind in ("img", "mask"):
            (tmp / kind).mkdir()
        for k, (image, plan, lens) in enumerate(tqdm(list(zip(capture.images, plans, capture.lenses)), desc="import",
                                                     unit="view", disable=not progress)):
            rgb, alpha = read_rgb(image)
            if (rgb.shape[1], rgb.shape[0]) != lens.size:
                turned = f" ({TURNED_HINT})" if (rgb.shape[0], rgb.shape[1]) == lens.size else ""
                raise InputError(f"the image is {rgb.shape[1]}x{rgb.shape[0]}, its camera says "
                                 f"{lens.width}x{lens.height}{turned}", image)
            mask = None
            if mask_paths is not None:
                mask = read_mask(mask_paths[k], capture.names[k])
                if mask.shape != rgb.shape[:2]:
                    raise InputError(f"the mask is {mask.shape[1]}x{mask.shape[0]}, its image {capture.names[k]} "
                                     f"{rgb.shape[1]}x{rgb.shape[0]}", mask_paths[k])
            elif alpha is not None:
                mask = alpha
            alphas.append(alpha is not None)
            pixels = rgb if alpha is None else np.concatenate([rgb, alpha[..., None]], axis=-1)
            paths = layout.view_paths(tmp, k)
            Image.fromarray(_to_uint8(resample(pixels, plan))).save(paths["img"], compress_level=1)
            if mask is not None:
                binary = resample(mask.astype(np.float32), plan) >= 0.5
                Image.fromarray(binary.astype(np.uint8) * 255).save(paths["mask"], compress_level=1)
                kept_masks.append(binary)
        if mask_paths is None and any(alphas) and not all(alphas):
            missing = [capture.names[k] for k, a in enumerate(alphas) if not a][:10]
            raise InputError(f"some images have alpha and some do not ({', '.join(missing)}): give --masks",
                             capture.images[0].parent)
        has_masks = len(kept_masks) == len(capture)
        if not has_masks:
            (tmp / "mask").rmdir()
        normalization = choose_normalization(capture.T, cfg, K, np.stack(kept_masks) if has_masks else None,
                                             capture.points)
        T = cameras.extrinsics_through(capture.T, normalization.capture_to_normalized)
        check_cameras(K, T, size, capture.source)
        write_json(tmp / "transforms.json", _transforms(K, T, size, len(capture), has_masks))
        write_json(tmp / NORMALIZATION_FILE, {"format": capture.format, "source": str(capture.source),
                                              **normalization.as_dict()})
        write_json(tmp / "cameras.json", {
            "frame": "opencv", "coordinates": "normalized", "image_size": list(size),
            "source": f"{capture.format}:{capture.source}", "normalization": NORMALIZATION_FILE,
            "views": [{"file": f"img/{layout.view_name(k)}.png", "source": capture.names[k], "K": K[k].tolist(),
                       "T": T[k].tolist()} for k in range(len(capture))],
        })
    mask_source = "files" if mask_paths is not None else "alpha" if has_masks else "none"
    return Imported(out, len(capture), size, mask_source, sum(not p.identity for p in plans), normalization,
                    tuple(capture.notes))


def _transforms(K: np.ndarray, T: np.ndarray, size: tuple[int, int], n: int, masks: bool) -> dict:
    """nerfstudio's ``transforms.json`` of the imported views (render/writer.py's layout)."""
    from render.writer import transforms_doc

    doc = transforms_doc(K, T, size, [f"img/{layout.view_name(k)}.png" for k in range(n)])
    if not masks:
        for frame in doc["frames"]:
            frame.pop("mask_path", None)
    return doc
