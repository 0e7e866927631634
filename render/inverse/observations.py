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

What is read is the ``evidence`` (:class:`render.inverse.evidence.Evidence`; None: the masks and,
where present, the depth, as above). With ``evidence.masks == "images"`` only the images are read
(``img/kkk.png`` of an object folder, the ``file`` of each view of a camera file) and the masks are
derived from them (:mod:`render.inverse.masks`: alpha, else ``--mask-background``, else the
background recorded with our renders, else the image border), so an object folder without
``mask/`` and ``depth/`` works; with ``evidence.photometric`` the images are read as well (linear
RGB in ``ObservedViews.rgb``, with the background and the lighting recorded at the data set or
render root); ``evidence.depth`` "none" reads no depth, "exact" the stored depth (an InputError
when there is none), "noisy" the stored depth through :mod:`render.inverse.depth_noise`, seeded by
``seed``.

Bad input raises :class:`InputError` naming the file: missing masks (with how to give them), a
camera/image count mismatch, images of another size than the cameras say, non-finite or wrongly
shaped cameras, a camera that does not see the object region, missing depth that the evidence
needs, an image whose background cannot be told (no alpha, no masks, a border of several colours).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core.checks import check_shape
from core.documents import read_list_document
from core.errors import InputError
from render import cameras, layout
from render.images import TURNED_HINT, MaskKeying, read_mask, read_rgb, warn_if_empty
from render.inverse import masks as derived_masks
from render.meshes import srgb_to_linear

if TYPE_CHECKING:
    from render.inverse.evidence import Evidence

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
    """Where ``masks`` came from: "files" (mask files, or today's alpha/keying of ``read_views``
    without evidence), else derived from the images (:mod:`render.inverse.masks`): "alpha",
    "background" (a known background colour) or "border" (a background estimated on the image
    border); views of several sources name them all, joined by "+" ("alpha+border")."""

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


@dataclass(frozen=True)
class _Images:
    """The images of N views as the evidence needs them."""

    rgb: np.ndarray
    """(N, H, W, 3) float32 linear RGB."""
    background: np.ndarray | None
    """(3,) float32 linear background; None: unknown or transparent."""
    masks: np.ndarray | None
    """(N, H, W) derived coverage; None when the masks come from files."""
    mask_source: str
    """Where the masks came from (:attr:`ObservedViews.mask_source`)."""
    lighting: str | None
    """The recorded scene template; None: no record (photos)."""


def _reads(evidence: "Evidence | None", depth: bool) -> tuple[bool, bool, str]:
    """(derive masks from the images, read the images, depth: "none", "present" (today: when every
    view has it), "exact" or "noisy") of ``evidence`` and the ``depth`` flag."""
    if evidence is None:
        return False, False, "present" if depth else "none"
    derive = evidence.masks == "images"
    return derive, derive or evidence.photometric, evidence.depth if depth else "none"


def _check_image_size(image: np.ndarray, size: tuple[int, int] | None, view: int, path: Path, said_by: str) -> None:
    """InputError unless ``image`` (H, W, ...) is ``size`` (W, H) (None: anything)."""
    if size is not None and (image.shape[1], image.shape[0]) != tuple(size):
        turned = f" ({TURNED_HINT})" if (image.shape[0], image.shape[1]) == tuple(size) else ""
        raise InputError(f"view {view}: the image is {image.shape[1]}x{image.shape[0]}, {said_by} says "
                         f"{size[0]}x{size[1]}{turned}", path)


def _check_principal_points(K: np.ndarray, size: tuple[int, int], paths: list[Path]) -> None:
    """InputError when a camera's principal point lies outside its image of ``size`` (W, H): the image
    is then of another size than its K was made for (a camera file without ``image_size``)."""
    for k, (K_k, path) in enumerate(zip(K, paths)):
        cx, cy = K_k[0, 2], K_k[1, 2]
        if not (0 <= cx <= size[0] and 0 <= cy <= size[1]):
            raise InputError(f"view {k}: the camera's principal point ({cx:g}, {cy:g}) lies outside the "
                             f"{size[0]}x{size[1]} image: the image is not of the size its K is for (give "
                             "image_size, or images of that size)", path)


def _background_of(rgb: np.ndarray, alpha: np.ndarray | None, given: np.ndarray | None) -> np.ndarray | None:
    """The sRGB background behind an image: None with alpha, else ``given``, else its border's colour
    when that is uniform (else None: the masks come from files, nothing needs it)."""
    if alpha is not None:
        return None
    if given is not None:
        return given
    try:
        return derived_masks.border_background(rgb)[0]
    except InputError:
        return None


def read_images(paths: list[Path], size: tuple[int, int] | None, said_by: str, derive: bool,
                keying: MaskKeying | None, record: derived_masks.RenderRecord | None,
                views: list[int] | None = None) -> _Images:
    """The images at ``paths`` (of the views numbered ``views``; None: 0, 1, ...), each of ``size``
    (W, H; None: all of one size), as
    linear RGB; with ``derive`` their masks too (:func:`render.inverse.masks.derive_mask`) over the
    ``keying`` colour, else the recorded background, else the border's (soft coverage: the keying's
    tolerance is not used)."""
    given = None
    if keying is not None and keying.background is not None:
        given = np.asarray(keying.background, np.float32)
    elif record is not None and record.background is not None:
        given = np.asarray(record.background, np.float32)
    rgbs, coverages, sources, backgrounds = [], [], [], []
    for k, path in zip(views or range(len(paths)), paths):
        rgb, alpha = read_rgb(path)
        _check_image_size(rgb, size, k, path, said_by)
        size = size or (rgb.shape[1], rgb.shape[0])
        rgbs.append(srgb_to_linear(rgb).astype(np.float32))
        if derive:
            derived = derived_masks.derive_mask(rgb, alpha, given, where=path, lossy=derived_masks.is_lossy(path))
            warn_if_empty(derived.coverage, f"view {k}", path)
            coverages.append(derived.coverage)
            sources.append(derived.source)
            backgrounds.append(derived.background)
        else:
            backgrounds.append(_background_of(rgb, alpha, given))
    known = [b for b in backgrounds if b is not None]
    background = None if not known else srgb_to_linear(np.median(np.stack(known), axis=0)).astype(np.float32)
    return _Images(np.stack(rgbs), background, np.stack(coverages) if derive else None,
                   "+".join(sorted(set(sources))) if derive else "files", None if record is None else record.scene)


def depth_as(depths: list[np.ndarray], n: int, mode: str, K: np.ndarray, seed: int, where: Path,
                  hint: str) -> np.ndarray | None:
    """The views' depth as ``mode`` asks ("none", "present", "exact", "noisy"): None unless all ``n``
    views have one; InputError for "exact"/"noisy" without (``hint``: where it would be)."""
    if mode == "none" or len(depths) != n:
        if mode in ("exact", "noisy") and len(depths) != n:
            raise InputError(f"{n - len(depths)} of {n} views have no depth ({hint}): choose inputs without "
                             "depth (sil, rgb)", where)
        return None
    depth = np.stack(depths)
    if mode == "noisy":
        from render.inverse.depth_noise import DepthNoiseModel, noisy_depth

        depth = noisy_depth(depth, K, DepthNoiseModel(), np.random.default_rng(seed))
    return depth


def read_object_views(folder: str | Path, view_ids: list[int] | None = None, depth: bool = True,
                      evidence: "Evidence | None" = None, seed: int = 0,
                      keying: MaskKeying | None = None) -> ObservedViews:
    """Views of an object folder: ``cameras.json``, ``mask/kkk.png`` and ``depth/kkk.npz`` (if present);
    with ``evidence``, what it reads (module docstring; ``keying``: the background colour the masks
    are derived over, ``--mask-background``; ``seed``: of the depth noise)."""
    folder = Path(folder)
    meta_path = folder / "cameras.json"
    if not meta_path.is_file():
        raise InputError("no cameras.json: not an object folder written by 3d43d render / dataset make", folder)
    K, T, size = _cameras_from_json(meta_path)
    ids = list(range(len(K))) if view_ids is None else list(view_ids)
    if any(not 0 <= v < len(K) for v in ids):
        raise InputError(f"views {ids} asked, the object has {len(K)}", meta_path)
    derive, with_images, depth_mode = _reads(evidence, depth)
    paths = [layout.view_paths(folder, v) for v in ids]
    images = None
    if with_images:
        images = read_images([p["img"] for p in paths], size, "cameras.json image_size", derive, keying,
                             derived_masks.render_record(folder), ids)
    if derive:
        masks = images.masks
    else:
        image_size = None if images is None else (images.rgb.shape[2], images.rgb.shape[1])
        masks = np.stack(_read_mask_files(paths, ids, folder, image_size))
    depths = [read_depth(p["depth"], masks.shape[1:]) for p in paths if depth_mode != "none" and p["depth"].is_file()]
    depth_maps = depth_as(depths, len(ids), depth_mode, K[ids], seed, folder, "depth/kkk.npz")
    views = ObservedViews(K[ids], T[ids], masks, depth_maps, tuple(layout.view_name(v) for v in ids),
                          **_image_fields(images))
    check_cameras(views.K, views.T, views.size, meta_path)
    return views


def _read_mask_files(paths: list[dict[str, Path]], ids: list[int], folder: Path,
                     size: tuple[int, int] | None) -> list[np.ndarray]:
    """The exact masks ``mask/kkk.png`` of views ``ids`` (``size``: the images', to match; None: any)."""
    masks = []
    for v, view_paths in zip(ids, paths):
        if not view_paths["mask"].is_file():
            raise InputError(f"no mask file for view {v} ({MASK_HINT})", view_paths["mask"])
        masks.append(read_mask(view_paths["mask"], f"view {v}"))
        if size is not None and (masks[-1].shape[1], masks[-1].shape[0]) != tuple(size):
            raise InputError(f"view {v}: the mask is {masks[-1].shape[1]}x{masks[-1].shape[0]}, its image "
                             f"{size[0]}x{size[1]}", view_paths["mask"])
    sizes = {m.shape for m in masks}
    if len(sizes) != 1:
        raise InputError(f"masks of different sizes {sorted(sizes)}", folder / "mask")
    return masks


def _image_fields(images: _Images | None) -> dict:
    """The ObservedViews fields of the images read (none when none were)."""
    if images is None:
        return {}
    return {"rgb": images.rgb, "background": images.background, "mask_source": images.mask_source,
            "lighting": images.lighting}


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
    meta = read_list_document(path, "views", "no such camera file")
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
                      keying: MaskKeying | None = None, depth: bool = True,
                      evidence: "Evidence | None" = None, seed: int = 0) -> ObservedViews:
    """Views of a camera file whose views name their images (``file``), masks as the module says;
    with ``evidence``, what it reads (module docstring; ``seed``: of the depth noise)."""
    path = Path(path)
    K, T, size = _cameras_from_json(path)
    _, entries = read_camera_json(path)
    derive, with_images, depth_mode = _reads(evidence, depth)
    if derive and masks is not None:
        raise InputError("--masks are mask files, and these inputs derive the masks from the images: leave out "
                         "--masks, or choose inputs that read mask files (sil)", path)
    if masks is not None and len(masks) != len(entries):
        raise InputError(f"{len(entries)} cameras but {len(masks)} masks", path)
    images = None
    if with_images:
        missing = [k for k, entry in enumerate(entries) if not entry.get("file")]
        if missing:
            raise InputError(f"view {missing[0]} has no 'file': these inputs read the images", path)
        record = derived_masks.render_record(path.parent) or derived_masks.render_record(
            (path.parent / str(entries[0]["file"])).parent)
        image_paths = [path.parent / str(e["file"]) for e in entries]
        images = read_images(image_paths, size, "image_size", derive, keying, record)
        if size is None:
            _check_principal_points(K, (images.rgb.shape[2], images.rgb.shape[1]), image_paths)
    if derive:
        mask_list = list(images.masks)
    else:
        mask_list = [_camera_view_mask(path, entry, k, None if masks is None else masks[k], keying, size)
                     for k, entry in enumerate(entries)]
        if images is not None:
            for k, mask in enumerate(mask_list):
                _check_image_size(images.rgb[k], (mask.shape[1], mask.shape[0]), k, path, "its mask")
    if len({m.shape for m in mask_list}) != 1:
        raise InputError("views of different image sizes are not supported; resize them to one size", path)
    depths = [read_depth(path.parent / str(e["depth_path"]), mask_list[0].shape)
              for e in entries if depth_mode != "none" and e.get("depth_path")]
    if depths and len(depths) != len(entries):
        raise InputError("some views give 'depth_path' and some do not: give depth for all or none", path)
    names = tuple(Path(str(e.get("file") or e.get("mask_path"))).name for e in entries)
    depth_maps = depth_as(depths, len(entries), depth_mode, K, seed, path, "'depth_path' per view")
    views = ObservedViews(K, T, np.stack(mask_list), depth_maps, names, **_image_fields(images))
    check_cameras(views.K, views.T, views.size, path)
    return views


def _camera_view_mask(path: Path, entry: dict, k: int, mask_file: str | Path | None, keying: MaskKeying | None,
                      size: tuple[int, int] | None) -> np.ndarray:
    """The mask of view ``k`` of a camera file: ``mask_file``, its ``mask_path``, or its image's alpha or
    keying (today's order, module docstring); of the document's ``size`` (W, H) when it gives one."""
    if mask_file is not None:
        mask = read_mask(Path(mask_file), f"view {k}")
    elif entry.get("mask_path"):
        mask = read_mask(path.parent / str(entry["mask_path"]), f"view {k}")
    else:
        if not entry.get("file"):
            raise InputError(f"view {k} has neither 'file' nor 'mask_path' ({MASK_HINT})", path)
        image_path = path.parent / str(entry["file"])
        mask = image_mask(image_path, f"view {k}", keying)
        if mask is None:
            raise InputError(f"no mask for view {k}: the image has no alpha channel (or an opaque one) "
                             f"({MASK_HINT})", image_path)
    if size is not None and (mask.shape[1], mask.shape[0]) != size:
        turned = f" ({TURNED_HINT})" if mask.shape == size else ""
        raise InputError(f"view {k}: mask/image is {mask.shape[1]}x{mask.shape[0]}, image_size says "
                         f"{size[0]}x{size[1]}{turned}", path)
    return mask


def read_views(source: str | Path, masks: list[str | Path] | None = None, keying: MaskKeying | None = None,
               depth: bool = True, evidence: "Evidence | None" = None, seed: int = 0) -> ObservedViews:
    """An object folder or a camera file (``*.json``), see :func:`read_object_views` / :func:`read_camera_views`."""
    source = Path(source)
    if source.is_dir():
        if masks is not None:
            raise InputError("--masks goes with a camera file, not an object folder (which has mask/)", source)
        return read_object_views(source, depth=depth, evidence=evidence, seed=seed, keying=keying)
    if source.suffix.lower() == ".json":
        return read_camera_views(source, masks, keying, depth, evidence, seed)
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
