"""``3d43d dataset check`` and ``info``: verify a built data set and summarize it.

:func:`check_dataset` reports problems per object (missing files, wrong keys/dtypes/shapes, NaN,
implausible occupancy, invalid cameras: rotation not orthonormal, object behind a camera or
projecting outside the image; objects ``failures.json`` lists as failed) and per data-set file
(missing files, split lists naming absent objects, categories without objects);
:func:`dataset_info` counts objects per category and split and reports image size, views and
disk size.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from core.errors import InputError
from render import layout
from render.groundtruth import GROUND_TRUTH_FILES
from render.layout import DATASET_FILE, FAILURES_FILE, METADATA_FILE, SPLITS

#: Plausible fraction of inside points among the uniform points of points.npz.
OCCUPANCY_RANGE = (1e-4, 0.8)




def _load_npz(path: Path, spec: dict[str, tuple[Any, tuple]]) -> tuple[dict[str, np.ndarray], list[str]]:
    """Arrays of ``path`` checked against ``spec``: key -> (dtype, shape with -1 for any)."""
    try:
        with np.load(path) as f:
            arrays = {k: np.asarray(f[k]) for k in f.files}
    except Exception as exc:  # noqa: BLE001 - any unreadable archive is a problem to report
        return {}, [f"{path.name}: unreadable ({type(exc).__name__}: {exc})".splitlines()[0]]
    problems = []
    for key, (dtype, shape) in spec.items():
        if key not in arrays:
            problems.append(f"{path.name}: missing key {key!r}")
            continue
        a = arrays[key]
        if a.dtype != dtype or len(a.shape) != len(shape) or any(s not in (-1, t) for s, t in zip(shape, a.shape)):
            problems.append(f"{path.name}: {key} is {a.dtype}{list(a.shape)}, expected {np.dtype(dtype)}{list(shape)}")
        elif a.dtype.kind == "f" and not np.isfinite(a).all():
            problems.append(f"{path.name}: {key} has NaN/inf")
    return arrays, problems


def check_object(folder: Path, views: int | None = None, image_size: tuple[int, int] | None = None) -> list[str]:
    """Problems of one object folder (empty when it is valid)."""
    folder = Path(folder)
    n_views = layout.num_views(folder)
    if n_views is None:
        return ["cameras.json missing or unreadable"]
    problems = [f"missing {p.relative_to(folder)}" for p in layout.render_files(folder, n_views) if not p.is_file()]
    problems += [f"missing {name}" for name in GROUND_TRUTH_FILES if not (folder / name).is_file()]
    if views is not None and n_views != views:
        problems.append(f"{n_views} views, expected {views}")
    if problems:
        return problems
    xyz = ("float16", (-1, 3))
    scalars = {"loc": ("float32", (3,)), "scale": ("float32", ())}
    points, p1 = _load_npz(folder / "points.npz", {"points": xyz, "occupancies": ("uint8", (-1,)), **scalars})
    surface, p2 = _load_npz(folder / "points_surface.npz", {"points": xyz, "occupancies": ("uint8", (-1,)), **scalars})
    cloud, p3 = _load_npz(folder / "pointcloud.npz", {"points": xyz, "normals": xyz, **scalars})
    problems += p1 + p2 + p3
    if problems:
        return problems
    for name, arrays in (("points.npz", points), ("points_surface.npz", surface)):
        n = len(arrays["points"])
        if arrays["occupancies"].shape != ((n + 7) // 8,):
            problems.append(f"{name}: {arrays['occupancies'].size} packed bytes for {n} points")
        if np.abs(arrays["points"]).max() > 0.55 + 1e-3 and name == "points.npz":
            problems.append(f"{name}: points outside [-0.55, 0.55]^3")
    frac = np.unpackbits(points["occupancies"])[: len(points["points"])].mean()
    if not OCCUPANCY_RANGE[0] <= frac <= OCCUPANCY_RANGE[1]:
        problems.append(f"points.npz: occupancy fraction {frac:.4g} outside the plausible {OCCUPANCY_RANGE}")
    if np.abs(cloud["points"].astype(np.float32)).max() > 0.5 + 1e-3:
        problems.append("pointcloud.npz: surface points outside the unit cube")
    if np.abs(np.linalg.norm(cloud["normals"].astype(np.float32), axis=1) - 1).max() > 1e-2:
        problems.append("pointcloud.npz: normals are not unit length")
    meta = json.loads((folder / "cameras.json").read_text())
    if not np.allclose(meta["loc"], points["loc"], atol=1e-4 * max(1.0, float(points["scale"]))) or \
            not np.isclose(meta["scale"], points["scale"], rtol=1e-5):
        problems.append("loc/scale of cameras.json and points.npz differ")
    width, height = meta["image_size"]
    if image_size is not None and (width, height) != tuple(image_size):
        problems.append(f"image size {width}x{height}, expected {image_size[0]}x{image_size[1]}")
    problems += _check_cameras(meta["views"], cloud["points"].astype(np.float64)[::50], width, height)
    problems += _check_occnet_cameras(folder / "img" / "cameras.npz", meta, points)
    problems += _check_view_files(folder, n_views, width, height)
    return problems


def _check_occnet_cameras(path: Path, meta: dict, points: dict[str, np.ndarray]) -> list[str]:
    """``img/cameras.npz`` (OccNet's keys) must hold every view and agree with ``cameras.json``."""
    from render.cameras import normalized_from_world_mat

    n = len(meta["views"])
    spec = {f"world_mat_{k}": ("float32", (3, 4)) for k in range(n)}
    spec.update({f"camera_mat_{k}": ("float32", (3, 3)) for k in range(n)})
    arrays, problems = _load_npz(path, spec)
    if problems:
        return [f"img/{p}" for p in problems[:3]] + ([f"img/{path.name}: {len(problems) - 3} more problems"]
                                                   if len(problems) > 3 else [])
    loc, scale = points["loc"].astype(np.float64), float(points["scale"])
    for k, view in enumerate(meta["views"]):
        T = normalized_from_world_mat(arrays[f"world_mat_{k}"], loc, scale)
        if not np.allclose(T, view["T"], atol=1e-3) or not np.allclose(arrays[f"camera_mat_{k}"], view["K"], rtol=1e-4):
            problems.append(f"img/{path.name}: view {k} disagrees with cameras.json")
            break
    return problems


def _check_cameras(views: list[dict], probe: np.ndarray, width: int, height: int) -> list[str]:
    problems = []
    for k, view in enumerate(views):
        K, T = np.asarray(view["K"], float), np.asarray(view["T"], float)
        if K.shape != (3, 3) or T.shape != (3, 4) or not (np.isfinite(K).all() and np.isfinite(T).all()):
            problems.append(f"view {k}: K or T malformed")
            continue
        R = T[:, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            problems.append(f"view {k}: rotation is not orthonormal (det {np.linalg.det(R):.4f})")
            continue
        cam = probe @ R.T + T[:, 3]
        if (cam[:, 2] <= 0).any():
            problems.append(f"view {k}: object behind the camera")
            continue
        uv = cam @ K.T
        uv = uv[:, :2] / uv[:, 2:]
        if (uv < 0).any() or (uv[:, 0] > width).any() or (uv[:, 1] > height).any():
            problems.append(f"view {k}: object projects outside the image")
    return problems


def _check_view_files(folder: Path, n_views: int, width: int, height: int) -> list[str]:
    from PIL import Image

    problems = []
    for k in range(n_views):
        paths = layout.view_paths(folder, k)
        try:
            for kind in ("img", "mask"):
                with Image.open(paths[kind]) as im:
                    if im.size != (width, height):
                        problems.append(f"{paths[kind].relative_to(folder)}: size {im.size}, expected {(width, height)}")
                    if kind == "mask" and not np.asarray(im).any():
                        problems.append(f"{paths[kind].relative_to(folder)}: empty mask")
        except Exception as exc:  # noqa: BLE001
            problems.append(f"view {k}: unreadable image ({type(exc).__name__})")
        problems += [p for _, p in (_load_npz(paths["depth"], {"depth": ("float32", (height, width))}),
                                    _load_npz(paths["normal"], {"normal": ("float16", (height, width, 3))}))
                     for p in p]
    return problems


def _dataset_meta(root: Path) -> dict[str, Any]:
    return layout.read_dataset_meta(root)


def _expected_views_and_size(root: Path) -> tuple[int | None, tuple[int, int] | None]:
    """Views per object and (width, height) the data set's config asks for (None, None without one)."""
    from pipelines.dataset import stored_config

    config = _dataset_meta(root).get("config")
    if not config:
        return None, None
    render = stored_config(config, root / DATASET_FILE).render
    return render.views.count, (render.width, render.height)


def check_dataset(root: str | Path, progress: bool = True) -> dict[str, list[str]]:
    """Problems per object (``category/model_id``) and per data-set file (key ``ROOT``); empty lists omitted."""
    from tqdm import tqdm

    root = Path(root)
    if not root.is_dir():
        raise InputError("no such data set folder", root)
    views, size = _expected_views_and_size(root)
    report: dict[str, list[str]] = {}
    top = [f"missing {name}" for name in (DATASET_FILE, METADATA_FILE) if not (root / name).is_file()]
    objects = layout.list_objects(root)
    listed = {p.parent.name for p in root.glob("*/*.lst")}
    try:
        listed |= set(layout.read_metadata(root))
    except InputError as exc:
        top.append(f"{METADATA_FILE}: {exc.message}")
    for category in sorted(listed - {c for c, _, _ in objects}):
        top.append(f"category {category} has no objects")
    for category in sorted({c for c, _, _ in objects}):
        for split in SPLITS:
            lst = root / category / f"{split}.lst"
            if not lst.is_file():
                top.append(f"missing {category}/{split}.lst")
                continue
            for model_id in layout.read_split(lst):
                if not (root / category / model_id).is_dir():
                    top.append(f"{category}/{split}.lst lists {model_id}, which has no folder")
    failed, unreadable = _recorded_failures(root)
    top += unreadable
    if top:
        report["ROOT"] = top
    for category, model_id, folder in tqdm(objects, unit="object", desc="check", disable=not progress):
        problems = check_object(folder, views, size)
        if problems:
            report[f"{category}/{model_id}"] = problems
    for key, error in failed:
        report.setdefault(key, []).append(f"failed to build ({FAILURES_FILE}): {error}")
    return report


def _recorded_failures(root: Path) -> tuple[list[tuple[str, str]], list[str]]:
    """(``category/model_id``, error) of every object ``failures.json`` lists as failed, and the
    data-set problem of a ``failures.json`` that cannot be read (none when it is absent)."""
    path = root / FAILURES_FILE
    if not path.is_file():
        return [], []
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))
        return [(f"{e['category']}/{e['model_id']}", str(e.get("error", "no error recorded"))) for e in entries], []
    except (ValueError, UnicodeDecodeError, TypeError, KeyError):
        return [], [f"{FAILURES_FILE}: unreadable"]


def dataset_info(root: str | Path) -> dict[str, Any]:
    """Counts per category and split, image size, views, disk size and id of a data set."""
    root = Path(root)
    if not root.is_dir():
        raise InputError("no such data set folder", root)
    meta = _dataset_meta(root)
    names = layout.category_names(root)
    objects = layout.list_objects(root)
    categories = {}
    for category in sorted({c for c, _, _ in objects} | set(names)):
        row = {"name": names.get(category, category), "objects": sum(c == category for c, _, _ in objects)}
        for split in SPLITS:
            lst = root / category / f"{split}.lst"
            row[split] = len(layout.read_split(lst)) if lst.is_file() else 0
        categories[category] = row
    if not meta and not objects:
        raise InputError(f"not a data set: no {DATASET_FILE} and no object folders (make one with 3d43d dataset make)", root)
    first = next((f for _, _, f in objects if (f / "cameras.json").is_file()), None)
    cams = json.loads((first / "cameras.json").read_text()) if first else {}
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    coverage = np.asarray(layout.mask_coverage([f for _, _, f in objects]))
    config = meta.get("config", {})
    return {"id": meta.get("id"), "categories": categories, "objects": len(objects),
            "image_size": cams.get("image_size"), "views": len(cams.get("views", [])) or None, "disk_bytes": size,
            "coverage": {"median": float(np.median(coverage)), "p10": float(np.percentile(coverage, 10)),
                         "views": int(coverage.size)} if coverage.size else None,
            "framing": _framing(meta, cams),
            "incomplete": _incompleteness(root, config, len(objects))}


def _framing(meta: dict[str, Any], cams: dict[str, Any]) -> str | None:
    """How the r2n2 sampler framed the objects: per-object diagonal or the constant, or None."""
    sampler = cams.get("sampler") or {}
    if sampler.get("kind") != "r2n2":
        return None
    if sampler.get("r2n2_framing", "fixed") == "fixed":  # generator 2 knew only the constant
        return f"r2n2 distances relative to the constant diagonal {sampler.get('r2n2_diagonal', 3 ** 0.5):.3f}"
    return "r2n2 distances relative to each object's bounding-box diagonal"


def _incompleteness(root: Path, config: dict[str, Any], found: int) -> str | None:
    """Why a data set is not finished (objects missing, metadata missing), or None."""
    missing = [name for name in (DATASET_FILE, METADATA_FILE) if not (root / name).is_file()]
    if missing:
        return f"{' and '.join(missing)} missing"
    if config.get("source", "procedural") == "procedural":
        from pipelines.dataset import _category_names, stored_config

        expected = len(_category_names(stored_config(config, root / DATASET_FILE))) * int(config.get("per_category", 0))
        failed = len(json.loads((root / "failures.json").read_text())) if (root / "failures.json").is_file() else 0
        if found + failed < expected:
            return f"{found} of {expected} objects" + (f" ({failed} failed)" if failed else "")
    return None


def format_info(info: dict[str, Any]) -> str:
    """:func:`dataset_info` as a table."""
    lines = [f"{'category':<12} {'name':<12} {'objects':>7} {'train':>6} {'val':>5} {'test':>5}"]
    for category, row in info["categories"].items():
        lines.append(f"{category:<12} {row['name']:<12} {row['objects']:>7} {row['train']:>6} {row['val']:>5} {row['test']:>5}")
    size = info["image_size"]
    lines.append(f"{info['objects']} objects, {info['views']} views at {size[0]}x{size[1]}" if size else
                 f"{info['objects']} objects")
    coverage = info.get("coverage")
    if coverage:
        lines.append(f"coverage: the object covers a median {100 * coverage['median']:.1f}% of the image "
                     f"(10th percentile {100 * coverage['p10']:.1f}%) over {coverage['views']} views")
    if info.get("framing"):
        lines.append(f"framing: {info['framing']}")
    lines.append(f"disk {info['disk_bytes'] / 2**20:.1f} MiB, id {info['id']}")
    return "\n".join(lines)
