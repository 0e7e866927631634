"""Read training data: our object folders (docs/conventions.md) and OccNet's preprocessed ShapeNet.

OccNet's folders are read as they are: ``img_choy2016/000.jpg … 023.jpg`` (137×137) with
``img_choy2016/cameras.npz`` holding ``world_mat_k`` (3×4, original mesh → camera) and
``camera_mat_k`` (3×3). ``camera_mat`` is a *pixel* K for the 137×137 image (im2mesh's
``fix_K_camera`` maps it to [-1, 1] by ``2u/137 - 1``, our pixel-edge convention), and the
normalized-frame extrinsics follow im2mesh's ``fix_Rt_camera``: ``R' = R * scale``,
``t' = t + R @ loc`` with ``loc``/``scale`` of ``points.npz``. Our own folders store the same two
keys in ``img/cameras.npz`` and the normalized cameras in ``cameras.json``.

Samples use OccNet's field names: ``inputs`` (V, 3, H, W) float in [0, 1],
``inputs.camera_mat`` (V, 3, 3) pixel K, ``inputs.world_mat`` (V, 3, 4) normalized-frame T,
``points`` (N, 3), ``points.occ`` (N,) float {0, 1}; validation items ``points_iou`` and
``points_iou.occ``.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image

from core.configs import config_id
from core.errors import InputError
from recon.config import DataConfig
from render import cameras, layout
from render.groundtruth import read_points

IMAGE_FOLDERS = ("img", "img_choy2016")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


# ------------------------------------------------------------------------------------------
# One object folder
# ------------------------------------------------------------------------------------------


def find_image_folder(object_dir: Path, image_folder: str = "auto") -> Path:
    """The object's image folder: ``image_folder`` itself, or for 'auto' the first of img, img_choy2016."""
    object_dir = Path(object_dir)
    names = IMAGE_FOLDERS if image_folder == "auto" else (image_folder,)
    for name in names:
        if (object_dir / name).is_dir():
            return object_dir / name
    raise InputError(f"no image folder ({' or '.join(names)})", object_dir)


def list_view_files(folder: Path) -> list[Path]:
    """Image files of a view folder, sorted by name (000, 001, …)."""
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith("."))
    if not files:
        raise InputError("no images", folder)
    return files


def read_cameras(object_dir: Path, folder: Path, image_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Pixel K (n, 3, 3) at the stored image size and normalized-frame T (n, 3, 4) of every view.

    ``cameras.json`` (our layout) is used when present, otherwise ``<folder>/cameras.npz`` with
    ``loc``/``scale`` from points.npz (OccNet's layout).
    """
    n = len(list_view_files(folder))
    js = object_dir / "cameras.json"
    if folder.name == "img" and js.is_file():
        try:
            meta = json.loads(js.read_text())
            K = np.array([v["K"] for v in meta["views"]], np.float64)
            T = np.array([v["T"] for v in meta["views"]], np.float64)
        except Exception as exc:  # noqa: BLE001
            raise InputError(f"corrupted camera file: {exc}", js) from None
    else:
        npz = folder / "cameras.npz"
        try:
            with np.load(npz) as f:
                world = np.stack([f[f"world_mat_{k}"] for k in range(n)]).astype(np.float64)
                K = np.stack([f[f"camera_mat_{k}"] for k in range(n)]).astype(np.float64)
        except FileNotFoundError:
            raise InputError("missing camera file", npz) from None
        except Exception as exc:  # noqa: BLE001
            raise InputError(f"corrupted camera file: {exc}", npz) from None
        pts = read_points(object_dir / "points.npz")
        T = cameras.normalized_from_world_mat(world, pts["loc"], float(pts["scale"]))
    if K.shape != (n, 3, 3) or T.shape != (n, 3, 4):
        raise InputError(f"expected cameras for {n} views, got K {K.shape} and T {T.shape}", object_dir)
    if not np.isfinite(K).all() or not np.isfinite(T).all():
        raise InputError("non-finite camera values", object_dir)
    if (T[:, 2, 3] <= 0).any():
        raise InputError("the object centre lies behind a camera (not an OpenCV world→camera matrix?)", object_dir)
    return K, T


def read_image(path: Path, size: int) -> np.ndarray:
    """RGB uint8 (size, size, 3); RGBA is composited over white; resized with antialiasing."""
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode in ("RGBA", "LA") or (im.mode == "P" and "transparency" in im.info):
                rgba = im.convert("RGBA")
                white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
                im = Image.alpha_composite(white, rgba)
            im = im.convert("RGB")
            if im.size != (size, size):
                im = im.resize((size, size), Image.Resampling.BILINEAR, reducing_gap=None)
            return np.asarray(im, np.uint8)
    except FileNotFoundError:
        raise InputError("missing image", path) from None
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"corrupted image: {exc}", path) from None


@dataclass(frozen=True)
class StoredViews:
    """Every stored view of one object, its cameras read once: pick inputs with :meth:`select`."""

    object_dir: Path
    """The object folder."""
    folder: Path
    """Its image folder (``img`` or ``img_choy2016``)."""
    files: tuple[Path, ...]
    """The V image files, in view order."""
    K: np.ndarray
    """(V, 3, 3) pixel intrinsics at the stored image size."""
    T: np.ndarray
    """(V, 3, 4) world (normalized object frame) → camera."""
    size: tuple[int, int]
    """Stored image size (W, H)."""

    def __len__(self) -> int:
        return len(self.files)

    def select(self, view_ids: list[int] | tuple[int, ...], image_size: int) -> dict[str, torch.Tensor]:
        """Views ``view_ids`` resized to ``image_size`` (K follows): ``images`` (V, 3, H, W) float32 in
        [0, 1], ``K`` (V, 3, 3) pixel intrinsics at ``image_size``, ``T`` (V, 3, 4)."""
        ids = list(view_ids)
        bad = [v for v in ids if not 0 <= v < len(self.files)]
        if bad:
            raise InputError(f"no views {bad}; the object has {len(self.files)}", self.folder)
        images = np.stack([read_image(self.files[v], image_size) for v in ids])
        return {
            "images": torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255.0,
            "K": torch.from_numpy(cameras.resize_intrinsics(self.K[ids], self.size, (image_size, image_size))).float(),
            "T": torch.from_numpy(self.T[ids]).float(),
        }


def read_stored_views(object_dir: str | Path, image_folder: str = "img") -> StoredViews:
    """The image files and cameras of every stored view of an object (``image_folder``: img,
    img_choy2016 or auto)."""
    object_dir = Path(object_dir)
    folder = find_image_folder(object_dir, image_folder)
    files = list_view_files(folder)
    try:
        with Image.open(files[0]) as im:
            size = im.size
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"corrupted image: {exc}", files[0]) from None
    K, T = read_cameras(object_dir, folder, size)
    return StoredViews(object_dir, folder, tuple(files), K, T, size)


def load_views(
    object_dir: str | Path, view_ids: list[int] | tuple[int, ...], image_size: int, image_folder: str = "img"
) -> dict[str, torch.Tensor]:
    """Posed views ``view_ids`` of one object, resized to ``image_size``: see :meth:`StoredViews.select`."""
    return read_stored_views(object_dir, image_folder).select(view_ids, image_size)


# ------------------------------------------------------------------------------------------
# Data sets
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ObjectRecord:
    """One object: its category folder, model id and folder."""

    category: str
    model_id: str
    path: Path


def resolve_categories(root: Path, wanted: tuple[str, ...]) -> list[str]:
    """Category folders for ``wanted`` (folder names, or names from metadata.yaml); all if empty."""
    if not root.is_dir():
        raise InputError("no such data set folder", root)
    folders = sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    names = {name: folder for folder, aliases in layout.read_metadata(root).items() for name in aliases}
    if not wanted:
        if not folders:
            raise InputError("data set has no category folders", root)
        return folders
    out = []
    for cat in wanted:
        folder = cat if cat in folders else names.get(cat)
        if folder is None or folder not in folders:
            raise InputError(f"category {cat!r} not in the data set (has: {', '.join(folders) or 'none'})", root)
        out.append(folder)
    return out


def list_objects(root: str | Path, categories: tuple[str, ...], split: str) -> list[ObjectRecord]:
    """Objects of ``split`` (``<category>/<split>.lst``) in the given categories, in file order."""
    root = Path(root)
    records = []
    for cat in resolve_categories(root, categories):
        lst = root / cat / f"{split}.lst"  # one of layout.SPLITS, or a split file of the user's
        if not lst.is_file():
            raise InputError(f"no {split}.lst split file", lst)
        for model_id in layout.read_split(lst):
            path = root / cat / model_id
            if not path.is_dir():
                raise InputError(f"object {model_id!r} listed in {lst.name} has no folder", path)
            records.append(ObjectRecord(cat, model_id, path))
    return records


def dataset_id(root: str | Path, records: list[ObjectRecord]) -> str:
    """The data set's content id (dataset.json 'id') joined with a hash of the objects used."""
    root = Path(root)
    meta = layout.read_dataset_meta(root)
    base = str(meta.get("id") or meta.get("content_id") or root.name)
    return f"{base}:{config_id([[r.category, r.model_id] for r in records], 8)}"


@dataclass
class LoadedObject:
    """One object in memory: images uint8 (n, H, W, 3) at the training size, K (n, 3, 3), T (n, 3, 4),
    uniform points (M, 3) float16 + bool occupancies, and optional surface points."""

    images: np.ndarray
    K: np.ndarray
    T: np.ndarray
    points: np.ndarray
    occupancies: np.ndarray
    surface_points: np.ndarray | None
    surface_occupancies: np.ndarray | None


def load_object(record: ObjectRecord, cfg: DataConfig) -> LoadedObject:
    """Read and check every file of an object the training needs (InputError names a bad file)."""
    folder = find_image_folder(record.path, cfg.image_folder)
    files = list_view_files(folder)
    with Image.open(files[0]) as im:
        stored = im.size
    K, T = read_cameras(record.path, folder, stored)
    pts = read_points(record.path / "points.npz")
    surface = read_points(record.path / "points_surface.npz") if cfg.surface_fraction > 0 else None
    return LoadedObject(
        images=np.stack([read_image(f, cfg.image_size) for f in files]),
        K=cameras.resize_intrinsics(K, stored, (cfg.image_size, cfg.image_size)).astype(np.float32), T=T.astype(np.float32),
        points=pts["points"], occupancies=pts["occupancies"],
        surface_points=None if surface is None else surface["points"],
        surface_occupancies=None if surface is None else surface["occupancies"],
    )


def _views(obj: LoadedObject, ids: np.ndarray) -> dict[str, torch.Tensor]:
    return {
        "inputs": torch.from_numpy(obj.images[ids]).permute(0, 3, 1, 2).float() / 255.0,
        "inputs.camera_mat": torch.from_numpy(obj.K[ids]),
        "inputs.world_mat": torch.from_numpy(obj.T[ids]),
    }


def _points(points: np.ndarray, occ: np.ndarray, ids: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.from_numpy(points[ids].astype(np.float32)), torch.from_numpy(occ[ids].astype(np.float32))


class OccupancyDataset:
    """Objects of one split, all held in memory; random view/point subsets drawn per request.

    ``sample(i, rng)`` draws ``num_views`` distinct views and ``num_points`` points;
    ``validation_item(i)`` gives fixed views and a fixed point subset (same every call).
    """

    def __init__(self, records: list[ObjectRecord], cfg: DataConfig, progress: bool = False):
        if not records:
            raise InputError("no objects to load", cfg.root or None)
        from tqdm import tqdm

        self.records, self.cfg = records, cfg
        self.objects = [load_object(r, cfg) for r in tqdm(records, desc="loading objects", disable=not progress, leave=False)]
        few = [r.model_id for r, o in zip(records, self.objects) if len(o.images) < cfg.num_views]
        if few:
            raise InputError(f"objects with fewer than data.num_views={cfg.num_views} views: {few[:3]}", cfg.root or None)

    def __len__(self) -> int:
        return len(self.objects)

    def sample(self, index: int, rng: np.random.Generator) -> dict[str, Any]:
        obj, cfg = self.objects[index], self.cfg
        views = rng.choice(len(obj.images), size=cfg.num_views, replace=False)
        n_surface = int(round(cfg.num_points * cfg.surface_fraction)) if obj.surface_points is not None else 0
        p, o = _points(obj.points, obj.occupancies, rng.integers(0, len(obj.points), cfg.num_points - n_surface))
        if n_surface:
            ps, os_ = _points(obj.surface_points, obj.surface_occupancies, rng.integers(0, len(obj.surface_points), n_surface))
            p, o = torch.cat([p, ps]), torch.cat([o, os_])
        return {**_views(obj, views), "points": p, "points.occ": o, "idx": index}

    def validation_item(self, index: int, num_views: int | None = None) -> dict[str, Any]:
        obj, cfg = self.objects[index], self.cfg
        n_views = min(num_views or cfg.num_views, len(obj.images))
        views = np.unique(np.linspace(0, len(obj.images) - 1, n_views).round().astype(int))
        rng = np.random.default_rng(zlib.crc32(self.records[index].model_id.encode()))
        ids = rng.choice(len(obj.points), size=min(cfg.val_points, len(obj.points)), replace=False)
        p, o = _points(obj.points, obj.occupancies, ids)
        return {**_views(obj, views), "points_iou": p, "points_iou.occ": o, "idx": index}


def collate(items: list[dict[str, Any]]) -> dict[str, torch.Tensor]:
    """Stack samples field by field."""
    return {k: torch.stack([torch.as_tensor(it[k]) for it in items]) for k in items[0]}


def training_batch(dataset: OccupancyDataset, indices: np.ndarray, rng: np.random.Generator,
                   color_jitter: tuple[float, float, float, float]) -> dict[str, torch.Tensor]:
    """The objects ``indices`` of ``dataset`` sampled with ``rng`` (views, points), stacked, then
    colour-jittered (torch's global RNG): one training batch, as the trainer makes it."""
    batch = collate([dataset.sample(int(i), rng) for i in indices])
    batch["inputs"] = color_jiggle(batch["inputs"], color_jitter)
    return batch


def color_jiggle(images: torch.Tensor, strengths: tuple[float, float, float, float]) -> torch.Tensor:
    """kornia ColorJiggle with independent parameters per view: (B, V, 3, H, W) → same shape.

    Uses torch's global RNG (the trainer seeds it per step).
    """
    if not any(strengths):
        return images
    from kornia.augmentation import ColorJiggle

    b, c, s, h = strengths
    aug = ColorJiggle(brightness=b, contrast=c, saturation=s, hue=h, p=1.0)
    flat = images.flatten(0, 1)
    return aug(flat).reshape(images.shape).clamp(0.0, 1.0)
