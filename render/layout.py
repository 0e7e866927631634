"""Paths and names of object folders and data set roots (docs/conventions.md, "Object folders").

No heavy imports: this module is used by the CLI before Mitsuba is loaded.
"""

from __future__ import annotations

import json
from pathlib import Path

from core.batch import FAILURES_FILE, WARNINGS_FILE  # noqa: F401  (the batch runner writes them at a root)
from core.errors import InputError

#: Per-view file folders and suffixes of an object folder.
VIEW_FILES = {"img": ".png", "mask": ".png", "depth": ".npz", "normal": ".npz"}
#: Per-object camera files.
CAMERA_FILES = ("img/cameras.npz", "cameras.json", "transforms.json")
#: A data set root's config and content id (``{"id", "generator", "config"}``).
DATASET_FILE = "dataset.json"
#: A data set root's category names, as OccNet: ``{folder: {id: folder, name: "name[,alias...]"}}``.
METADATA_FILE = "metadata.yaml"
#: Split names; ``<category>/<split>.lst`` lists one model id per line.
SPLITS = ("train", "val", "test")


def view_name(index: int) -> str:
    """File stem of view ``index``: three digits (``000``)."""
    return f"{index:03d}"


def object_dir(root: str | Path, category: str, model_id: str) -> Path:
    """``<root>/<category>/<model_id>``."""
    return Path(root) / category / model_id


def view_paths(object_folder: str | Path, index: int) -> dict[str, Path]:
    """The files of view ``index``: ``{"img": .../img/000.png, "mask": ..., "depth": ..., "normal": ...}``."""
    folder = Path(object_folder)
    return {kind: folder / kind / f"{view_name(index)}{suffix}" for kind, suffix in VIEW_FILES.items()}


def render_files(object_folder: str | Path, num_views: int) -> list[Path]:
    """Every file the renderer writes into an object folder of ``num_views`` views."""
    folder = Path(object_folder)
    files = [folder / name for name in CAMERA_FILES]
    for k in range(num_views):
        files.extend(view_paths(folder, k).values())
    return files


def num_views(object_folder: str | Path) -> int | None:
    """Number of views listed in the object's ``cameras.json`` (None when missing or unreadable)."""
    try:
        return len(json.loads((Path(object_folder) / "cameras.json").read_text())["views"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def is_complete(object_folder: str | Path, required: tuple[str, ...] = ()) -> bool:
    """True when the object's render outputs (per its ``cameras.json``) and ``required`` extra files exist."""
    folder = Path(object_folder)
    n = num_views(folder)
    if n is None:
        return False
    return all(p.is_file() for p in render_files(folder, n)) and all((folder / r).is_file() for r in required)


def read_metadata(root: str | Path) -> dict[str, list[str]]:
    """Category folder -> its names (``metadata.yaml``, comma-separated; the first is the display
    name); empty when the file is absent; InputError when it is not valid YAML."""
    import yaml

    path = Path(root) / METADATA_FILE
    if not path.is_file():
        return {}
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"not valid YAML: {exc}", path) from None
    if not isinstance(data, dict):
        raise InputError("metadata.yaml must map category folders to {id, name}", path)
    out = {}
    for folder, info in data.items():
        names = [n.strip() for n in str((info or {}).get("name", "") if isinstance(info, dict) else "").split(",")]
        out[str(folder)] = [n for n in names if n] or [str(folder)]
    return out


def category_names(root: str | Path) -> dict[str, str]:
    """Category folder -> display name (the first name in ``metadata.yaml``)."""
    return {folder: names[0] for folder, names in read_metadata(root).items()}


def read_dataset_meta(root: str | Path) -> dict:
    """``dataset.json`` of a data set root (empty when absent); InputError when not valid JSON."""
    path = Path(root) / DATASET_FILE
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise InputError("not valid JSON", path) from None


def read_split(path: str | Path) -> list[str]:
    """Model ids of a split file (``<category>/<split>.lst``): one id per line, kept whole (ids may
    hold spaces); blank lines and surrounding whitespace ignored."""
    return [line.strip() for line in Path(path).read_text(encoding="utf-8").splitlines() if line.strip()]


def mask_coverage(object_folders: list[Path]) -> list[float]:
    """Fraction of the image the object covers, per view of each of ``object_folders`` (from mask/)."""
    import numpy as np
    from PIL import Image

    fractions = []
    for folder in object_folders:
        for k in range(num_views(folder) or 0):
            path = view_paths(folder, k)["mask"]
            if path.is_file():
                with Image.open(path) as image:
                    fractions.append(float((np.asarray(image) > 127).mean()))
    return fractions


def list_objects(root: str | Path) -> list[tuple[str, str, Path]]:
    """``(category, model_id, folder)`` of every object folder under ``root`` (temporaries skipped), sorted."""
    root = Path(root)
    found = []
    if not root.is_dir():
        return found
    for category in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for model in sorted(p for p in category.iterdir() if p.is_dir() and not p.name.startswith(".")):
            found.append((category.name, model.name, model))
    return found
