"""Posed views as evidence: cameras, object masks and (optional) depth, read from the user's files.

:class:`ObservedViews` is what the differentiable renderer compares a mesh against
(:mod:`render.inverse.score`, :mod:`render.inverse.refine`).  Two sources, both in our conventions
(docs/conventions.md):

* an **object folder** (``3d43d render`` / ``dataset make`` output): ``cameras.json``,
  ``mask/kkk.png`` and, when present, ``depth/kkk.npz``;
* a **camera file** (``cameras.json``) whose views name their images in ``file`` (relative to the
  file's folder); masks from, in order, the given mask files, a view's ``mask_path`` entry, the
  image's alpha channel, or pixels that differ from a given background colour.  A view may give
  its depth as ``depth_path`` (``.npz`` with key ``depth``, z-depth, 0 = none).

Images and masks are read by :mod:`render.images` (EXIF orientation, bit depths, 0/1 masks, keying).

Bad input raises :class:`InputError` naming the file: missing masks (with how to give them), a
camera/image count mismatch, non-finite or wrongly shaped cameras, a camera that does not see the
object region.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from core.checks import check_shape
from core.errors import InputError
from render import cameras, layout
from render.images import TURNED_HINT, MaskKeying, read_mask, read_rgb, warn_if_empty

#: How to give masks, said by every error about missing masks.
MASK_HINT = ("give masks with --masks M1.png ..., a 'mask_path' per view in the camera file, images with an "
             "alpha channel, or --mask-background R,G,B (the colour behind the object)")


@dataclass(frozen=True)
class ObservedViews:
    """N posed views of one object with masks and optional depth (OpenCV, normalized frame)."""

    K: np.ndarray
    """(N, 3, 3) pixel intrinsics at ``size``."""
    T: np.ndarray
    """(N, 3, 4) world-to-camera extrinsics."""
    masks: np.ndarray
    """(N, H, W) float32 in [0, 1]: object coverage (binary at pixel centres in our data sets)."""
    depth: np.ndarray | None
    """(N, H, W) float32 z-depth at pixel centres, 0 where unknown; None without depth."""
    names: tuple[str, ...]
    """A name per view (its image or mask file), for reports."""
    rgb: np.ndarray | None = None
    """(N, H, W, 3) float32 linear RGB in [0, 1] of the images (over their background; straight colour
    where the image has alpha); None when the images were not read."""
    background: np.ndarray | None = None
    """(3,) float32 linear RGB of the colour behind the object in ``rgb``; None: unknown or transparent."""
    lighting: str | None = None
    """The scene template the views were rendered with (a name in scenes/ or a JSON path, as
    ``render.scene.load_template`` takes); None: unknown (photos)."""
    mask_source: str = "files"
    """Where ``masks`` came from: "files" (mask files), "alpha", "background" (keyed from the known
    background colour) or "border" (keyed from a background estimated on the image border)."""

    def __post_init__(self) -> None:
        sizes: dict[str, int] = {}
        check_shape("K", self.K, "N 3 3", sizes)
        check_shape("T", self.T, "N 3 4", sizes)
        check_shape("masks", self.masks, "N H W", sizes)
        if self.depth is not None:
            check_shape("depth", self.depth, "N H W", sizes)
        if self.rgb is not None:
            check_shape("rgb", self.rgb, "N H W 3", sizes)
        if self.background is not None:
            check_shape("background", self.background, "3")
        if len(self.names) != sizes["N"]:
            raise ValueError(f"{len(self.names)} names for {sizes['N']} views")

    def __len__(self) -> int:
        return len(self.K)

    @property
    def size(self) -> tuple[int, int]:
        """(W, H)."""
        return int(self.masks.shape[2]), int(self.masks.shape[1])

    def subset(self, ids: list[int] | tuple[int, ...]) -> "ObservedViews":
        """The views ``ids`` (in that order)."""
        ids = list(ids)
        return replace(self, K=self.K[ids], T=self.T[ids], masks=self.masks[ids],
                       depth=None if self.depth is None else self.depth[ids], names=tuple(self.names[i] for i in ids),
                       rgb=None if self.rgb is None else self.rgb[ids])

    def with_cameras(self, T: np.ndarray) -> "ObservedViews":
        """The same evidence seen from other extrinsics ``T`` (N, 3, 4) (noisy or corrected poses)."""
        return replace(self, T=np.asarray(T, np.float64).reshape(self.T.shape))

    def without_depth(self) -> "ObservedViews":
        return replace(self, depth=None)

    def with_depth(self, depth: np.ndarray | None) -> "ObservedViews":
        """The same views with other depth maps ``depth`` (N, H, W) (noisy depth), or none."""
        return replace(self, depth=None if depth is None else np.asarray(depth, np.float32))

    def downsampled(self, max_side: int) -> "ObservedViews":
        """Views whose larger side is at most ``max_side``, by an integer factor ``f``.

        Masks and images (linear RGB) are averaged over f×f blocks (soft coverage; the box filter of
        our renders), depth is taken at the pixel nearest each block's centre, and ``K`` is scaled by
        1/f (the last W % f columns and H % f rows are cropped, which leaves K's origin in place).
        """
        width, height = self.size
        factor = int(np.ceil(max(width, height) / max_side)) if max_side > 0 else 1
        if factor <= 1:
            return self
        w, h = width // factor, height // factor

        def block_mean(images: np.ndarray) -> np.ndarray:
            cropped = images[:, : h * factor, : w * factor]
            blocks = cropped.reshape(len(self), h, factor, w, factor, *images.shape[3:])
            return blocks.mean(axis=(2, 4)).astype(np.float32)

        depth = None
        if self.depth is not None:
            centre = factor // 2
            depth = np.ascontiguousarray(self.depth[:, centre: h * factor: factor, centre: w * factor: factor])
        K = np.einsum("ij,njk->nik", np.diag([1.0 / factor, 1.0 / factor, 1.0]), self.K)
        return replace(self, K=K, masks=block_mean(self.masks), depth=depth,
                       rgb=None if self.rgb is None else block_mean(self.rgb))


# ---------------------------------------------------------------------------------------------
# Checks
# ---------------------------------------------------------------------------------------------


def check_cameras(K: np.ndarray, T: np.ndarray, size: tuple[int, int], where: str | Path | None) -> None:
    """InputError unless every camera is valid and sees the object region (:func:`render.cameras.pose_problem`)
    and has square pixels and no skew (Mitsuba's perspective sensor)."""
    for k, (K_k, T_k) in enumerate(zip(K, T)):
        check_camera_sees_object(K_k, T_k, size, f"view {k}", where)
        if abs(K_k[0, 0] - K_k[1, 1]) > 1e-6 * abs(K_k[0, 0]):
            raise InputError(f"view {k}: fx = {K_k[0, 0]:g} != fy = {K_k[1, 1]:g}; Mitsuba's perspective sensor "
                             "has square pixels (resample the image so that fx = fy)", where)
        if abs(K_k[0, 1]) > 1e-9 * abs(K_k[0, 0]):
            raise InputError(f"view {k}: K has skew {K_k[0, 1]:g}; Mitsuba's perspective sensor has none", where)


def check_camera_sees_object(K: np.ndarray, T: np.ndarray, size: tuple[int, int], name: str,
                             where: str | Path | None) -> None:
    """InputError naming ``name`` when the camera is not valid or does not see the unit cube at the origin."""
    problem = cameras.pose_problem(K, T, size, radius=0.5)
    if problem is not None:
        raise InputError(f"camera of {name}: {problem}", where)


# ---------------------------------------------------------------------------------------------
# Readers
# ---------------------------------------------------------------------------------------------


def read_depth(path: Path, shape: tuple[int, int]) -> np.ndarray:
    try:
        with np.load(path) as f:
            depth = np.asarray(f["depth"], np.float32)
    except FileNotFoundError:
        raise InputError("no such depth file", path) from None
    except Exception as exc:  # noqa: BLE001 - corrupt archive, missing key
        raise InputError(f"unreadable depth file (want .npz with key 'depth'): {exc}", path) from None
    if depth.ndim != 2:
        raise InputError(f"depth has shape {depth.shape}: want one z-depth per pixel, shape (H, W) = {shape}", path)
    if depth.shape != shape:
        raise InputError(f"depth is {depth.shape[1]}x{depth.shape[0]}, its image {shape[1]}x{shape[0]}", path)
    if not np.isfinite(depth).all() or (depth < 0).any():
        raise InputError("depth must be finite and >= 0 (0 = no depth)", path)
    return depth


def image_mask(path: Path, view: str, keying: MaskKeying | None) -> np.ndarray | None:
    """The object mask (H, W) of the image at ``path``: its alpha, else the pixels ``keying`` keys
    (:class:`render.images.MaskKeying`), else None; warns when it is empty, naming ``view``."""
    rgb, alpha = read_rgb(path)
    mask = alpha if alpha is not None else None if keying is None else keying.mask(rgb)
    if mask is not None:
        warn_if_empty(mask, view, path)
    return mask


def read_object_views(folder: str | Path, view_ids: list[int] | None = None, depth: bool = True) -> ObservedViews:
    """Views of an object folder: ``cameras.json``, ``mask/kkk.png`` and ``depth/kkk.npz`` (if present)."""
    folder = Path(folder)
    meta_path = folder / "cameras.json"
    if not meta_path.is_file():
        raise InputError("no cameras.json: not an object folder written by 3d43d render / dataset make", folder)
    K, T, _ = _cameras_from_json(meta_path)
    ids = list(range(len(K))) if view_ids is None else list(view_ids)
    if any(not 0 <= v < len(K) for v in ids):
        raise InputError(f"views {ids} asked, the object has {len(K)}", meta_path)
    masks, depths = [], []
    for v in ids:
        paths = layout.view_paths(folder, v)
        if not paths["mask"].is_file():
            raise InputError(f"no mask file for view {v} ({MASK_HINT})", paths["mask"])
        masks.append(read_mask(paths["mask"], f"view {v}"))
        if depth and paths["depth"].is_file():
            depths.append(read_depth(paths["depth"], masks[-1].shape))
    sizes = {m.shape for m in masks}
    if len(sizes) != 1:
        raise InputError(f"masks of different sizes {sorted(sizes)}", folder / "mask")
    views = ObservedViews(K[ids], T[ids], np.stack(masks), np.stack(depths) if len(depths) == len(ids) else None,
                          tuple(layout.view_name(v) for v in ids))
    check_cameras(views.K, views.T, views.size, meta_path)
    return views


def camera_matrix(view: dict, key: str, shape: tuple[int, int], where: str, path: Path) -> np.ndarray:
    try:
        value = np.asarray(view[key], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{where} has no numeric {key!r}", path) from None
    if value.shape != shape or not np.isfinite(value).all():
        raise InputError(f"{where}: {key} must be a finite {shape[0]}x{shape[1]} matrix, got shape {value.shape}", path)
    return value


def read_camera_json(path: Path) -> tuple[dict, list[dict]]:
    """A ``cameras.json`` (docs/conventions.md) as (document, views); InputError when malformed."""
    try:
        meta = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError("no such camera file", path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid JSON: {exc}", path) from None
    if not isinstance(meta, dict) or not isinstance(meta.get("views"), list) or not meta["views"]:
        raise InputError("expected an object with a non-empty 'views' list", path)
    for key, want in (("frame", "opencv"), ("coordinates", "normalized")):
        if meta.get(key, want) != want:
            raise InputError(f"{key} must be {want!r}, got {meta[key]!r}", path)
    if not all(isinstance(v, dict) for v in meta["views"]):
        raise InputError("every entry of 'views' must be an object", path)
    return meta, meta["views"]


def _cameras_from_json(path: Path) -> tuple[np.ndarray, np.ndarray, tuple[int, int] | None]:
    return camera_arrays(*read_camera_json(path), path)


def camera_arrays(meta: dict, views: list[dict], path: Path) -> tuple[np.ndarray, np.ndarray, tuple[int, int] | None]:
    """K (N, 3, 3), T (N, 3, 4) of camera-file ``views`` (in that order) and the document's image size (or None)."""
    K = np.stack([camera_matrix(v, "K", (3, 3), f"view {i}", path) for i, v in enumerate(views)])
    T = np.stack([camera_matrix(v, "T", (3, 4), f"view {i}", path) for i, v in enumerate(views)])
    size = meta.get("image_size")
    if size is not None and (not isinstance(size, list) or len(size) != 2 or min(size) <= 0):
        raise InputError(f"image_size must be [W, H], got {size!r}", path)
    return K, T, None if size is None else (int(size[0]), int(size[1]))


def read_camera_views(path: str | Path, masks: list[str | Path] | None = None,
                      keying: MaskKeying | None = None, depth: bool = True) -> ObservedViews:
    """Views of a camera file whose views name their images (``file``), masks as the module says."""
    path = Path(path)
    K, T, size = _cameras_from_json(path)
    _, entries = read_camera_json(path)
    if masks is not None and len(masks) != len(entries):
        raise InputError(f"{len(entries)} cameras but {len(masks)} masks", path)
    mask_list, depth_list, names = [], [], []
    for k, entry in enumerate(entries):
        image_path = path.parent / str(entry.get("file", ""))
        if masks is not None:
            mask = read_mask(Path(masks[k]), f"view {k}")
        elif entry.get("mask_path"):
            mask = read_mask(path.parent / str(entry["mask_path"]), f"view {k}")
        else:
            if not entry.get("file"):
                raise InputError(f"view {k} has neither 'file' nor 'mask_path' ({MASK_HINT})", path)
            mask = image_mask(image_path, f"view {k}", keying)
            if mask is None:
                raise InputError(f"no mask for view {k}: the image has no alpha channel (or an opaque one) "
                                 f"({MASK_HINT})", image_path)
        if size is not None and (mask.shape[1], mask.shape[0]) != size:
            turned = f" ({TURNED_HINT})" if mask.shape == size else ""
            raise InputError(f"view {k}: mask/image is {mask.shape[1]}x{mask.shape[0]}, image_size says "
                             f"{size[0]}x{size[1]}{turned}", path)
        mask_list.append(mask)
        names.append(Path(str(entry.get("file") or entry.get("mask_path"))).name)
        if depth and entry.get("depth_path"):
            depth_list.append(read_depth(path.parent / str(entry["depth_path"]), mask.shape))
    if len({m.shape for m in mask_list}) != 1:
        raise InputError("views of different image sizes are not supported; resize them to one size", path)
    if depth_list and len(depth_list) != len(entries):
        raise InputError("some views give 'depth_path' and some do not: give depth for all or none", path)
    views = ObservedViews(K, T, np.stack(mask_list), np.stack(depth_list) if depth_list else None, tuple(names))
    check_cameras(views.K, views.T, views.size, path)
    return views


def read_views(source: str | Path, masks: list[str | Path] | None = None, keying: MaskKeying | None = None,
               depth: bool = True) -> ObservedViews:
    """An object folder or a camera file (``*.json``), see :func:`read_object_views` / :func:`read_camera_views`."""
    source = Path(source)
    if source.is_dir():
        if masks is not None:
            raise InputError("--masks goes with a camera file, not an object folder (which has mask/)", source)
        return read_object_views(source, depth=depth)
    if source.suffix.lower() == ".json":
        return read_camera_views(source, masks, keying, depth)
    if not source.exists():
        raise InputError("no such object folder or camera file", source)
    raise InputError("--views must be an object folder or a cameras.json file", source)


def views_json(views: ObservedViews, source: dict | None = None) -> dict:
    """A ``cameras.json`` document of ``views`` (our format), keeping the other keys of ``source``."""
    doc = {k: v for k, v in (source or {}).items() if k != "views"}
    doc.update(frame="opencv", coordinates="normalized", image_size=list(views.size))
    old = (source or {}).get("views") or []
    if len(old) != len(views):
        old = [{"file": name} for name in views.names]
    doc["views"] = [{**entry, "K": views.K[k].tolist(), "T": views.T[k].tolist()} for k, entry in enumerate(old)]
    return doc
