"""Data sets in OccNet's layout: objects → posed renders + occupancy ground truth + splits.

``make_dataset(cfg, root)`` builds ``ROOT/<category>/<model_id>/`` for every object of the
config (procedural generators, ShapeNetCore v1/v2, or a folder of meshes), each written
atomically (renders, ``points.npz``, ``points_surface.npz``, ``pointcloud.npz``), so a killed run
resumes object by object.  It then writes ``<category>/{train,val,test}.lst``, ``metadata.yaml``
and ``dataset.json`` (the config and its content id).  A bad object is named, skipped and listed
in ``ROOT/failures.json``.  ``check_dataset`` verifies a built data set; ``dataset_info``
summarizes one.  See docs/conventions.md, "Object folders and data sets".
"""

from __future__ import annotations

import logging
import time
import zlib
from dataclasses import dataclass, field, fields, replace
from functools import partial
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np
import yaml

from core.atomic import atomic_dir, output_lock, write_text
from core.batch import Bar, BatchResult, Executor, ObjectRecord, Outcome, Work, as_executor, run_batch
from core.configs import apply_overrides, config_id, require, to_dict
from core.errors import InputError
from core.outputs import claim_root
from render import layout
from render.groundtruth import GROUND_TRUTH_FILES, GroundTruthConfig, ground_truth_normalized, write_ground_truth
from render.layout import DATASET_FILE, METADATA_FILE, SPLITS
from render.meshes import MESH_SUFFIXES
from render.renderer import RenderConfig, Renderer, RenderSettings, object_seed
from render.shapes import CATEGORIES, SYNSETS, generate
from render.viewpoints import ViewpointConfig
from render.writer import write_render_outputs

log = logging.getLogger(__name__)


#: Most objects per category (ShapeNet's largest category holds fewer than 10,000 models).
MAX_PER_CATEGORY = 100_000


@dataclass(frozen=True)
class DatasetConfig:
    """Which objects a data set holds and how each is rendered and sampled."""

    source: Literal["procedural", "shapenet", "meshes"] = "procedural"
    """Objects: the procedural generators, a ShapeNetCore v1/v2 folder, or a folder of meshes (one category)."""
    path: str = ""
    """ShapeNetCore root (source=shapenet) or mesh folder (source=meshes); unused for procedural."""
    categories: tuple[str, ...] = ("all",)
    """Category names or ShapeNet synset ids; 'all' = the 13 categories (ignored for source=meshes)."""
    per_category: int = 40
    """Objects per category: procedural seeds first_seed.., else the first N model ids (0 = all found)."""
    first_seed: int = 0
    """Seed of the first procedural object of each category."""
    render: RenderSettings = field(default_factory=lambda: RenderSettings(views=ViewpointConfig(kind="r2n2")))
    """How each object is rendered: image size, samples, pixel filter, lighting, colours and the
    viewpoint sampler (``render.views``: kind, count, distance, r2n2 framing, ...); every setting
    of ``3d43d render`` but the seed and where it runs. Default: 24 r2n2 views at 64x64."""
    seed: int = 0
    """Base seed of viewpoints, render noise (the renderer's seed), ground-truth sampling and splits."""
    splits: tuple[float, float, float] = (0.7, 0.1, 0.2)
    """Fractions of each category's objects in train, val, test."""
    ground_truth: GroundTruthConfig = field(default_factory=GroundTruthConfig)
    """Point counts and near-surface sampling of the ground-truth files."""
    formats: tuple[str, ...] = ()
    """Files for other tools written into each object folder, as ``3d43d render --formats``
    (docs/render.md, "Formats for other tools"); none by default."""

    def __post_init__(self) -> None:
        """InputError naming the setting when no data set can be built with these values (the
        render settings check their own; :func:`require_source` checks the source itself)."""
        require(0 <= self.per_category <= MAX_PER_CATEGORY,
                f"per_category must be in 0..{MAX_PER_CATEGORY} (0: every model found; no ShapeNet category holds "
                f"10,000), got {self.per_category}: the objects are listed before the first is built")
        r = self.render
        require(r.views.count >= 1 and min(r.width, r.height) >= 8,
                f"need render.views.count >= 1 and render.width, render.height >= 8; "
                f"got {r.views.count}, {r.width}x{r.height}")
        require(r.views.kind != "poses", "render.views.kind = poses renders the same poses for every object; a data "
                "set needs a sampler (sphere, ring, r2n2, band)")
        require(min(self.splits) >= 0 and abs(sum(self.splits) - 1.0) <= 1e-6,
                f"splits must be three fractions >= 0 summing to 1, got {self.splits}")
        from render.formats import format_problem

        problem = format_problem(self.formats)
        require(problem is None, problem or "")


@dataclass(frozen=True)
class ObjectTask:
    """One object to build."""

    category: str
    """Category folder: category name (procedural, meshes) or synset id (ShapeNet)."""
    model_id: str
    """Model folder name."""
    name: str
    """Readable category name (metadata.yaml)."""
    seed: int | None = None
    """Procedural seed, or None for a mesh file."""
    path: str | None = None
    """Mesh file, or None for a procedural object."""

    @property
    def source(self) -> str:
        return self.path if self.path is not None else f"procedural:{self.name}:{self.seed}"


#: bumped whenever the code changes what a config builds (shapes, renderer, samplers, ground
#: truth), so cached data sets of an older generator are not mistaken for current ones.
#: 2: r2n2 distances relative to the sqrt(3) diagonal; NaN-free renders.
#: 3: r2n2 distances relative to each object's diagonal by default (``r2n2_framing``).
#: 4: box pixel filter (renders repeat bit for bit); the render settings nested (``render``).
GENERATOR_VERSION = 4


#: settings that decide whether an object fails, never what a built object holds: not in the id.
OUTPUT_NEUTRAL = ("render.strict_materials",)


def dataset_id(cfg: DatasetConfig) -> str:
    """Content id of a data set: the config plus :data:`GENERATOR_VERSION`; equal ids, equal data."""
    settings = to_dict(cfg)
    if not settings["formats"]:  # no formats: the id data sets had before there were any
        del settings["formats"]
    for dotted in OUTPUT_NEUTRAL:
        *parents, key = dotted.split(".")
        table = settings
        for parent in parents:
            table = table[parent]
        table.pop(key)
    return config_id({"config": settings, "generator": GENERATOR_VERSION})


#: where generator 4 keeps the render settings that generators <= 3 wrote flat into dataset.json
FLAT_RENDER_KEYS = {"views": "views.count", "sampler": "views.kind", "distance": "views.distance",
                    "r2n2_framing": "views.r2n2_framing", "elevation_deg": "views.elevation_deg",
                    "elevation_range": "views.elevation_range", "spp": "spp", "fov_deg": "fov_deg", "scene": "scene",
                    "strict_materials": "strict_materials"}


def stored_config(data: dict[str, Any], where: str | Path = DATASET_FILE) -> DatasetConfig:
    """The DatasetConfig of a ``dataset.json`` "config": generator 4's nested form, or the flat one
    of generators <= 3 (``resolution``, ``views``, ``sampler`` ...; their colour pass used
    Mitsuba's Gaussian filter, and generator 2 knew only the constant r2n2 framing)."""
    data = dict(data)
    if "render" not in data:
        render: dict[str, Any] = {"pixel_filter": "gaussian", "views.r2n2_framing": "fixed"}
        if "resolution" in data:
            render["width"] = render["height"] = data.pop("resolution")
        for flat, nested in FLAT_RENDER_KEYS.items():
            if flat in data:
                render[nested] = data.pop(flat)
        data["render"] = render
    try:
        return apply_overrides(DatasetConfig(), data)
    except InputError as exc:
        raise InputError(f"unreadable data-set config: {exc.message}", where) from None


def render_config(cfg: DatasetConfig, threads: int = 0) -> RenderConfig:
    """The renderer config of ``cfg``: its render settings, its seed, its formats, ``threads`` Dr.Jit threads."""
    return RenderConfig(**{f.name: getattr(cfg.render, f.name) for f in fields(RenderSettings)},
                        seed=cfg.seed, threads=threads, formats=cfg.formats)


def require_source(cfg: DatasetConfig) -> None:
    """InputError when the objects of ``cfg`` cannot be listed: a procedural data set needs a count
    per category (0 = all found is for files), a ShapeNet or mesh source its folder. Checked where
    the objects are listed, not when the config is made: a data set's stored config stays readable
    after its source folder moved, and ``--per_category 0 --meshes DIR`` sets the source last."""
    if cfg.per_category == 0 and cfg.source == "procedural":
        raise InputError("per_category must be >= 1 for procedural data (0 = all found only for files), got 0")
    if cfg.source != "procedural" and not (cfg.path and Path(cfg.path).is_dir()):
        raise InputError(f"source={cfg.source} needs path to be a folder", cfg.path or "<empty path>")


def _category_names(cfg: DatasetConfig) -> list[str]:
    if tuple(c.lower() for c in cfg.categories) == ("all",):
        return list(CATEGORIES)
    by_synset = {v: k for k, v in SYNSETS.items()}
    names = []
    for c in cfg.categories:
        name = by_synset.get(c, c)
        if name not in CATEGORIES:
            raise InputError(f"unknown category {c!r}; choose from all, {', '.join(CATEGORIES)} (or their synset ids)")
        names.append(name)
    return names


def _shapenet_models(synset_dir: Path) -> list[tuple[str, Path]]:
    models = []
    for model in sorted(p for p in synset_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for candidate in (model / "model.obj", model / "models" / "model_normalized.obj"):  # v1, v2
            if candidate.is_file():
                models.append((model.name, candidate))
                break
    return models


def list_tasks(cfg: DatasetConfig) -> list[ObjectTask]:
    """Every object of ``cfg``, in category then model order."""
    require_source(cfg)
    n = cfg.per_category
    if cfg.source == "procedural":
        return [ObjectTask(name, f"{name}-{seed:05d}", name, seed=seed)
                for name in _category_names(cfg) for seed in range(cfg.first_seed, cfg.first_seed + n)]
    root = Path(cfg.path)
    if cfg.source == "meshes":
        category = root.resolve().name or "meshes"
        files = sorted(p for p in root.rglob("*") if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
        seen: dict[str, Path] = {}
        for p in files:
            if p.stem in seen:
                raise InputError(f"two meshes share the model id {p.stem!r}: {seen[p.stem]}", p)
            seen[p.stem] = p
        if not files:
            raise InputError(f"no mesh files ({', '.join(MESH_SUFFIXES)}) in this folder or below", root)
        tasks = [ObjectTask(category, p.stem, category, path=str(p)) for p in files]
        return tasks[:n] if n else tasks
    tasks = []
    explicit = tuple(c.lower() for c in cfg.categories) != ("all",)
    for name in _category_names(cfg):
        synset_dir = root / SYNSETS[name]
        if not synset_dir.is_dir():
            if explicit:
                raise InputError(f"no folder for {name} (synset {SYNSETS[name]})", synset_dir)
            log.warning("ShapeNet folder %s (%s) not found; skipped", synset_dir, name)
            continue
        models = _shapenet_models(synset_dir)
        tasks += [ObjectTask(SYNSETS[name], mid, name, path=str(p)) for mid, p in (models[:n] if n else models)]
    if not tasks:
        raise InputError("no ShapeNet models found (<synset>/<id>/model.obj or models/model_normalized.obj)", root)
    return tasks


def split_of(tasks: list[ObjectTask], cfg: DatasetConfig) -> dict[tuple[str, str], str]:
    """Split name of every (category, model_id): a seeded shuffle of each category, cut by ``cfg.splits``."""
    out = {}
    for category in sorted({t.category for t in tasks}):
        ids = sorted(t.model_id for t in tasks if t.category == category)
        order = np.random.default_rng([cfg.seed, zlib.crc32(category.encode())]).permutation(len(ids))
        n = len(ids)
        counts = [int(round(f * n)) for f in cfg.splits[1:]]
        counts = [max(c, 1) if f > 0 and n >= 3 else c for c, f in zip(counts, cfg.splits[1:])]
        n_val, n_test = counts
        n_train = max(n - n_val - n_test, 0)
        names = ["train"] * n_train + ["val"] * n_val + ["test"] * (n - n_train - n_val)
        for rank, index in enumerate(order):
            out[(category, ids[index])] = names[rank]
    return out


def object_complete(folder: Path) -> bool:
    """An object folder with every render output and ground-truth file."""
    return layout.is_complete(folder, required=GROUND_TRUTH_FILES)


def build_object(cfg: DatasetConfig, root: Path, renderer: Renderer, task: ObjectTask,
                 progress: Callable[[int], None] | None = None) -> Outcome[ObjectTask]:
    """Build one object folder atomically; bad input becomes an Outcome with an error. The payload:
    seconds per stage (shape, ground_truth, render, write)."""
    seed = object_seed(cfg.seed, task.category, task.model_id)
    if object_complete(layout.object_dir(root, task.category, task.model_id)):  # e.g. a retried task
        return Outcome(task, payload={})
    try:
        t0 = time.perf_counter()
        mesh = generate(task.name, task.seed) if task.seed is not None else task.path
        prepared = renderer.prepare(mesh, source=task.source)  # the viewer and figures find the mesh again by it
        t1 = time.perf_counter()
        gt = ground_truth_normalized(prepared.vertices, prepared.faces, prepared.loc, prepared.scale,
                                     cfg.ground_truth, np.random.default_rng([seed, 1]))
        t2 = time.perf_counter()
        result = renderer.render(prepared, seed=seed)
        t3 = time.perf_counter()
        timings = {"shape": t1 - t0, "ground_truth": t2 - t1, "render": t3 - t2}
        with atomic_dir(layout.object_dir(root, task.category, task.model_id)) as tmp:
            write_render_outputs(result, tmp, cfg.formats)
            write_ground_truth(tmp, gt)
        timings["write"] = time.perf_counter() - t3
    except InputError as exc:
        return Outcome(task, str(exc) if exc.path else f"{task.source}: {exc}")
    except Exception as exc:  # a broken object must not end a run over thousands
        return Outcome(task, f"{task.source}: {type(exc).__name__}: {exc}".splitlines()[0])
    return Outcome(task, None, prepared.warnings, payload=timings)


def new_renderer(cfg: DatasetConfig, threads: int = 0) -> Renderer:
    """A Renderer for ``cfg`` (every object goes through the same scene update, see
    :class:`render.renderer.Renderer`, so renders do not depend on object order or workers)."""
    return Renderer(render_config(cfg, threads))


def make_dataset(cfg: DatasetConfig, root: str | Path, workers: int = 1, progress: bool = True,
                 executor: Executor | str = "local", ray_address: str | None = None) -> dict[str, Any]:
    """Build (or resume) the data set of ``cfg`` at ``root``; returns a summary with counts and seconds per stage.

    ``executor``: an :class:`~core.batch.Executor`, or its kind: ``local`` (``workers`` processes
    here) or ``ray`` (``workers`` Ray actors; a local Ray instance, or the cluster at
    ``ray_address``, e.g. ``auto``)."""
    root = Path(root)
    executor = as_executor(executor, workers, ray_address)
    tasks = list_tasks(cfg)
    executor.check_address()  # an unreachable Ray cluster fails before dataset.json is written
    with output_lock(root, "dataset make"):
        ident = _claim_root(cfg, root)
        batch = build_objects(cfg, root, tasks, executor, progress)
        _write_splits(root, tasks, cfg)
        return _summary(root, tasks, ident, batch)


def _claim_root(cfg: DatasetConfig, root: Path) -> str:
    """Write ``dataset.json`` of ``cfg`` at ``root``; its id. InputError, naming the settings that
    differ, when ``root`` holds another data set."""
    ident = dataset_id(cfg)
    claim_root(root, DATASET_FILE, {"id": ident, "generator": GENERATOR_VERSION, "config": to_dict(cfg)}, "data set")
    return ident


def build_objects(cfg: DatasetConfig, root: Path, tasks: list[ObjectTask], executor: Executor = Executor(),
                  progress: bool = True) -> BatchResult[ObjectTask]:
    """Build the objects of ``tasks`` not complete yet at ``root`` (the caller holds its lock)."""
    work = Work(init=partial(new_renderer, cfg), run=partial(build_object, cfg, root), describe=lambda t: t.source)
    return run_batch(tasks, work, executor, bar=Bar(desc="dataset", enabled=progress),
                     complete=lambda t: object_complete(layout.object_dir(root, t.category, t.model_id)),
                     temporaries=[root / t.category for t in tasks], record=ObjectRecord(root))


def _summary(root: Path, tasks: list[ObjectTask], ident: str, batch: BatchResult[ObjectTask]) -> dict[str, Any]:
    """Counts and seconds per stage (summed over the objects built) of a :func:`make_dataset` call."""
    totals = {"shape": 0.0, "ground_truth": 0.0, "render": 0.0, "write": 0.0}
    for outcome in batch.done:
        for stage, seconds in (outcome.payload or {}).items():
            totals[stage] += seconds
    complete = sum(object_complete(layout.object_dir(root, t.category, t.model_id)) for t in tasks)
    return {"root": str(root), "id": ident, "objects": complete, "built": len(batch.done), "skipped": batch.skipped,
            "failed": len(batch.failed), "warned": len(batch.warned), "seconds": totals,
            **({"ray_nodes": batch.ray_nodes} if batch.ray_nodes else {})}


def _write_splits(root: Path, tasks: list[ObjectTask], cfg: DatasetConfig) -> None:
    """``<category>/{train,val,test}.lst`` of the complete objects and ``metadata.yaml``."""
    splits = split_of(tasks, cfg)
    names: dict[str, str] = {}
    for category in sorted({t.category for t in tasks}):
        ids = [t.model_id for t in tasks if t.category == category
               and object_complete(layout.object_dir(root, category, t.model_id))]
        names[category] = next(t.name for t in tasks if t.category == category)
        for split in SPLITS:
            lines = [m for m in ids if splits[(category, m)] == split]
            write_text(root / category / f"{split}.lst", "".join(f"{m}\n" for m in lines))
    write_text(root / METADATA_FILE, yaml.safe_dump({c: {"id": c, "name": n} for c, n in names.items()}, sort_keys=True))


def with_source(cfg: DatasetConfig, shapenet: str | None, meshes: str | None) -> DatasetConfig:
    """``cfg`` with ``--shapenet PATH`` or ``--meshes DIR`` applied."""
    if shapenet and meshes:
        raise InputError("give --shapenet or --meshes, not both")
    if shapenet:
        return replace(cfg, source="shapenet", path=str(shapenet))
    if meshes:
        return replace(cfg, source="meshes", path=str(meshes))
    return cfg
