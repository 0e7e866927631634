"""Evaluate trained runs with OccNet's metrics: runs × objects × view counts × viewpoint regimes.

For every cell the views are drawn by :func:`choose_views`, seeded by the object, the view count
and the regime only, so every model sees the same inputs. :func:`evaluate_object` does one run on
one object, per cell in named steps: predict (views, cameras, mesh), score (OccNet's metrics), the
reprojection score, the refinement rows, the saved meshes. Each (run, object) is written to
``DIR/objects/<run>/<category>/<model_id>.json`` as soon as it is done, so an interrupted
evaluation resumes object by object. The outputs of one call:

* ``objects.csv``: one row per run × object × cell (view count and regime,
  :class:`recon.records.Cell`): a :class:`recon.records.EvaluationRow` (all metrics, view ids,
  status ok / empty / failed, timings);
* ``table.md``: per view count and regime, a paper-style table (categories as rows, metric groups
  as columns with the runs side by side, the class mean last, Chamfer-L1 in OccNet's unit);
* ``summary.json``: the evaluation config, every run's config and data-set ids, per-category and
  mean metrics, and the number of empty / failed predictions.

Viewpoint regimes (``viewpoints``) and camera noise: :mod:`recon.views`. The data readers
(:mod:`recon.data`, :mod:`recon.predict`: trimesh and the ground-truth stack) are imported where
an object is evaluated, so that ``3d43d evaluate --help``, which reads :class:`EvaluationConfig`,
does not load them.

With ``reprojection`` every prediction is also scored against its input views (``reproj_iou``,
``reproj_depth``), and ``refine.variants`` add a refined row per prediction
(:mod:`recon.refinement`). With ``save_meshes`` each mesh goes to
``DIR/meshes/<run>/<category>/<model_id>/<cell>.ply`` (cell: :attr:`recon.records.Cell.name`, ``5v-all``).

:mod:`recon.runs`, :mod:`recon.data` and :mod:`recon.batchnorm` (the models, torchvision, the
ground-truth readers) are imported inside the functions that use them, not with this module:
``3d43d evaluate --help`` imports it for :class:`EvaluationConfig`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import torch

from core.atomic import atomic_path, output_lock, write_json, write_text
from core.batch import Bar, Executor, Outcome, Work, as_executor, run_batch
from core.configs import config_id, to_dict
from core.devices import resolve_device
from core.errors import InputError
from recon.config import MODEL_DISPLAY_NAMES
from recon.extraction import ExtractionConfig
from recon.metrics import (
    CHAMFER_L1_TABLE_SCALE,
    REPROJECTION_COLUMNS,
    MetricsConfig,
    PoseErrors,
    evaluate_mesh,
    load_ground_truth,
    metric_columns,
    pose_errors,
    worst_case_metrics,
)
from recon.records import Cell, EvaluationRow, Status, label_folder, refines
from recon.records import saved_mesh_path as _mesh_path
from recon.refinement import RefineEvaluation, Scorer, observed_views, refine_rows, reprojection_columns
from recon.tables import markdown_tables, rows_to_csv
from recon.views import camera_noise, choose_views, noise_seed, parse_regime
from render import layout

if TYPE_CHECKING:
    from recon.data import ObjectRecord

logger = logging.getLogger(__name__)

#: run_dir, which, device -> (model, config, info), as recon.runs.load_model
ModelLoader = Callable[..., tuple[torch.nn.Module, Any, dict[str, Any]]]


@dataclass(frozen=True)
class EvaluationConfig:
    split: str = "test"
    """Split file (<category>/<split>.lst) of the objects to evaluate."""
    categories: tuple[str, ...] = ()
    """Category folders or metadata.yaml names; empty: all."""
    max_objects: int = 0
    """Evaluate at most this many objects per category, the first of the split (0: all)."""
    views: tuple[int, ...] = (1, 2, 3, 5)
    """Numbers of input views per prediction, one grid row each (chosen from the views the data
    set rendered, its ``render.views.count``)."""
    viewpoints: tuple[str, ...] = ("all",)
    """Viewpoint regimes: 'all', 'elevation:LO:HI', 'within:DEG' (see recon/evaluate.py)."""
    seed: int = 0
    """Seed of the view choice (shared by every model)."""
    checkpoint: str = "best"
    """Checkpoint of each run: 'best' (validation IoU) or 'last'."""
    batch_norm_batches: int = 0
    """0: each checkpoint's batch-norm statistics as training left them (PyTorch's running average,
    mostly of the last ~10 batches); N > 0: first recompute them as the average over N batches of
    the run's own training data under the checkpoint's weights (recon/batchnorm.py; needs that
    data set). At small batches the running average is noisy enough to move IoU by 0.1."""
    device: str = "auto"
    """Torch device; 'auto': CUDA when available, else CPU."""
    save_meshes: bool = False
    """Also write every predicted mesh (PLY) under DIR/meshes/."""
    extraction: ExtractionConfig = field(default_factory=ExtractionConfig)
    """Mesh extraction."""
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    """Metric settings."""
    reprojection: bool = True
    """Score each prediction against its input views (reproj_iou, reproj_depth); needs an autodiff
    Mitsuba variant (llvm_ad_rgb), else the columns are NaN with a warning."""
    refine: RefineEvaluation = field(default_factory=RefineEvaluation)
    """Render-and-compare refinement of every prediction: a "<run>+refine-<variant>" row each."""

    def __post_init__(self) -> None:
        if not self.views or min(self.views) < 1:
            raise InputError(f"views must be positive counts, got {self.views}")
        if self.batch_norm_batches < 0:
            raise InputError(f"batch_norm_batches must be >= 0, got {self.batch_norm_batches}")
        for spec in self.viewpoints:
            parse_regime(spec)


# ---------------------------------------------------------------------------------------------
# The loop
# ---------------------------------------------------------------------------------------------


@dataclass
class RunHandle:
    label: str
    """Column name of the run: its model's display name, with the folder name when two runs share
    a model (``3D43D (run-a)``), made unique."""
    run_dir: Path
    """The run folder."""
    model: torch.nn.Module
    """The loaded model."""
    config: Any
    """Its resolved training config."""
    info: dict[str, Any]
    """recon.runs.load_model's info (dataset_id, step, image_size, ...)."""


def run_labels(run_dirs: list[Path], models: list[str]) -> list[str]:
    """Column labels of runs of ``models`` (model names): the display name ("3D43D"); with the run
    folder's name when several runs share a model ("3D43D (run-a)"); "-2", "-3" for the same folder twice."""
    labels: list[str] = []
    for run_dir, model in zip(run_dirs, models):
        base = MODEL_DISPLAY_NAMES.get(model, model)
        if models.count(model) > 1:
            base = f"{base} ({Path(run_dir).resolve().name or 'run'})"
        label, k = base, 2
        while label in labels:
            label, k = f"{base}-{k}", k + 1
        labels.append(label)
    return labels


def evaluation_cells(config: EvaluationConfig) -> list[Cell]:
    """The grid of an evaluation: every view count under every viewpoint regime, in row order."""
    return [Cell(count, regime) for count in config.views for regime in config.viewpoints]


@dataclass
class _Prediction:
    """One prediction of a cell, before it is scored."""

    mesh: Any = None
    """The predicted trimesh (None: the prediction failed)."""
    queries: int = 0
    """Occupancy queries of its extraction."""
    view_ids: tuple[int, ...] = ()
    """The chosen input views."""
    T_true: np.ndarray | None = None
    """Their true cameras (V, 3, 4)."""
    T_given: np.ndarray | None = None
    """The cameras the model was given (noisy in noise regimes)."""
    pose_given: PoseErrors | None = None
    """Errors of the given cameras (only where they differ from the true ones)."""
    failure: str = ""
    """Why the prediction failed (empty: it did not)."""
    seconds: float = 0.0
    """Wall time of the view choice, the prediction and the extraction."""


def evaluate_object(run: RunHandle, record, config: EvaluationConfig, out: Path, device: torch.device,
                    scorer: Scorer | None = None) -> list[EvaluationRow]:
    """All rows of one run on one object: per cell (:func:`evaluation_cells`), the prediction's
    row and one per refinement variant."""
    from recon.data import read_stored_views

    try:
        truth = load_ground_truth(record.path)
        stored = read_stored_views(record.path, run.config.data.image_folder)  # cameras read once for every cell
    except InputError as exc:  # a broken object is named, counted as failed, and the evaluation goes on
        logger.warning("%s/%s: skipped: %s", record.category, record.model_id, exc)
        return failed_rows(run.label, record, config, str(exc).splitlines()[0])
    scorer = scorer or Scorer()
    rows: list[EvaluationRow] = []
    for cell in evaluation_cells(config):
        prediction = _predict(run, record, stored, truth, cell, config, device)
        row = _scored_row(run.label, record, cell, prediction, truth, config.metrics)
        if _scoring(config):
            observed = _observed_views(record, prediction, config)
            row = dataclasses.replace(row, **reprojection_columns(scorer, prediction.mesh, observed))
        cell_rows = [(row, prediction.mesh)] + refine_rows(
            scorer, row, prediction.mesh, partial(_observed_views, record, prediction, config), prediction.T_true,
            config.refine,
            partial(evaluate_mesh, truth=truth, config=config.metrics), truth.surface_points)
        for cell_row, mesh in cell_rows:
            _save_mesh(out, cell_row, mesh, config)
            rows.append(cell_row)
    return rows


def _scoring(config: EvaluationConfig) -> bool:
    """Whether predictions are rendered against their input views (scores or refinement)."""
    return config.reprojection or bool(config.refine.variants)


def _predict(run: RunHandle, record, stored, truth, cell: Cell, config: EvaluationConfig,
             device: torch.device) -> _Prediction:
    """Choose the cell's views, perturb their cameras as its regime says, predict and extract the mesh."""
    from recon.predict import predict_stored

    key = f"{record.category}/{record.model_id}"
    found = _Prediction()
    start = time.perf_counter()
    try:
        ids = choose_views(stored.T, cell.views, cell.viewpoints, config.seed, key)
        found.view_ids = tuple(int(i) for i in ids)
        found.T_true = stored.T[ids]
        found.T_given = camera_noise(found.T_true, cell.viewpoints, config.seed, key)
        result, _ = predict_stored(run.model, stored, ids, int(run.info["image_size"]), config.extraction,
                                   device, T_given=found.T_given)
        found.mesh, found.queries = result.mesh, result.n_queries
        if not np.array_equal(found.T_given, found.T_true):
            found.pose_given = pose_errors(found.T_given, found.T_true, stored.K[ids], truth.surface_points)
    except (InputError, RuntimeError, ValueError) as exc:
        logger.warning("%s %s, %d views, %s: prediction failed: %s", run.label, key, cell.views, cell.viewpoints, exc)
        found.mesh, found.queries, found.pose_given = None, 0, None
        found.failure = str(exc).splitlines()[0]
    found.seconds = round(time.perf_counter() - start, 4)
    return found


def _scored_row(label: str, record, cell: Cell, prediction: _Prediction, truth, metrics_config: MetricsConfig
                ) -> EvaluationRow:
    """The row of a prediction with OccNet's metrics (worst case for a failed or empty one)."""
    start = time.perf_counter()
    metrics = evaluate_mesh(prediction.mesh, truth, metrics_config)
    status = Status.FAILED if prediction.failure else (Status.EMPTY if metrics.empty else Status.OK)
    return EvaluationRow(
        run=label, category=record.category, model_id=record.model_id, cell=cell, metrics=metrics,
        status=status, reason=prediction.failure, view_ids=prediction.view_ids, pose_given=prediction.pose_given,
        faces=0 if prediction.mesh is None else len(prediction.mesh.faces), queries=prediction.queries,
        predict_s=prediction.seconds, metrics_s=round(time.perf_counter() - start, 4),
    )


def _observed_views(record, prediction: _Prediction, config: EvaluationConfig, variant: str | None = None):
    """The chosen views with the given cameras: their exact masks and depth for the reprojection
    score (``variant`` None), or as a refinement ``variant`` reads them, its depth noise seeded by
    the object like the view choice (None: no views chosen, or a data set without masks: then no
    score; a refinement's reading errors are its row's reason)."""
    if prediction.T_true is None or prediction.T_given is None:
        return None
    key = f"{record.category}/{record.model_id}"
    seed = noise_seed(config.seed, key, len(prediction.view_ids))
    if variant is not None:
        return observed_views(record.path, list(prediction.view_ids), prediction.T_given, variant, seed)
    try:
        return observed_views(record.path, list(prediction.view_ids), prediction.T_given)
    except InputError as exc:  # e.g. a data set without masks: no score
        logger.warning("%s/%s: no reprojection score: %s", record.category, record.model_id, exc)
        return None


def _save_mesh(out: Path, row: EvaluationRow, mesh, config: EvaluationConfig) -> None:
    """With ``save_meshes``, write a row's mesh (one with faces) to :func:`_mesh_path`."""
    if mesh is not None and config.save_meshes and len(mesh.faces):
        with atomic_path(_mesh_path(out, row)) as tmp:
            mesh.export(tmp)


def check_view_counts(records: list, config: EvaluationConfig, image_folder: str) -> None:
    """InputError before any work when an object has fewer stored views than the largest view count."""
    from recon.data import find_image_folder, list_view_files

    wanted = max(config.views)
    for record in records:
        have = len(list_view_files(find_image_folder(record.path, image_folder)))
        if have < wanted:
            raise InputError(f"--views asks for up to {wanted} input views, this object has {have}", record.path)


def failed_rows(label: str, record, config: EvaluationConfig, reason: str) -> list[EvaluationRow]:
    """Rows of an object that cannot be evaluated at all (broken ground truth or cameras): worst-case metrics."""
    worst = worst_case_metrics(config.metrics.fscore_thresholds)
    return [EvaluationRow(run=label, category=record.category, model_id=record.model_id, cell=cell, metrics=worst,
                          status=Status.FAILED, reason=reason)
            for cell in evaluation_cells(config)]


def _file_digest(path: str | None) -> str | None:
    """SHA-256 of a file's content (None when there is no such file)."""
    if path is None or not Path(path).is_file():
        return None
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _run_fingerprint(config: EvaluationConfig, run: RunHandle) -> str:
    """Id of what a run's rows depend on besides the object: the settings and the checkpoint's content."""
    settings = to_dict(dataclasses.replace(config, save_meshes=False, device="auto", categories=(), max_objects=0))
    checkpoint = run.info.get("checkpoint")
    return config_id({"evaluation": settings, "checkpoint": checkpoint, "step": run.info.get("step"),
                      "weights": _file_digest(checkpoint)})


def _object_files(object_dir: Path) -> list[tuple[str, int, int]]:
    """(path in the object folder, size, mtime in ns) of every file of an object (cameras, images,
    masks, depth, point files): what its evaluation reads, cheap to compare (no file is read)."""
    found = []
    for path in sorted(Path(object_dir).rglob("*")):
        if path.is_file() and not any(part.startswith(".") for part in path.relative_to(object_dir).parts):
            stat = path.stat()
            found.append((path.relative_to(object_dir).as_posix(), stat.st_size, stat.st_mtime_ns))
    return found


def _fingerprint(run_fingerprint: str, data_id: str, object_dir: Path) -> str:
    """Id of what one object's rows depend on: the run's settings and checkpoint
    (:func:`_run_fingerprint`), the data set's id and the object's files, so that rows are reused
    only for the same object of the same data (another data set with the same object ids, or an
    object rendered again, is evaluated again)."""
    return config_id({"run": run_fingerprint, "dataset": data_id, "files": _object_files(object_dir)})


def _cached_rows(path: Path, fingerprint: str, config: EvaluationConfig, out: Path) -> list[EvaluationRow] | None:
    """The stored rows of an object evaluated before with the same settings, else None."""
    if not path.is_file():
        return None
    try:
        stored = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None
    if stored.get("fingerprint") != fingerprint:
        return None
    rows = [EvaluationRow.from_dict(r) for r in stored["rows"]]
    if config.save_meshes and any(r.faces and not _mesh_path(out, r).is_file() for r in rows):
        return None
    return rows


def load_runs(run_dirs: list[Path], config: EvaluationConfig, device: torch.device, load_model: ModelLoader | None) -> list[RunHandle]:
    """Load every run's model (``recon.runs.load_model`` unless a loader is given)."""
    if load_model is None:
        from recon.runs import load_model  # lazy: see the module's last paragraph
    loaded = [load_model(run_dir, which=config.checkpoint, device=device) for run_dir in run_dirs]
    labels = run_labels(run_dirs, [cfg.model.name for _, cfg, _ in loaded])
    return [RunHandle(label, Path(run_dir), *run) for label, run_dir, run in zip(labels, run_dirs, loaded)]


def _evaluation_state(run_dirs: list[Path], config: EvaluationConfig, load_model: ModelLoader | None,
                      threads: int = 0, batch_norm_files: tuple[Path | None, ...] = ()) -> tuple:
    """What a worker process or Ray actor holds for many objects: the loaded runs (with the
    batch-norm statistics the driver recomputed, when it did), the device and a scorer.
    ``threads`` > 0 sets PyTorch's intra-op threads (local workers share the machine's cores)."""
    if threads > 0:
        torch.set_num_threads(threads)
    logging.getLogger("recon.runs").setLevel(logging.ERROR)  # the driver said its provenance notes once
    device = resolve_device(config.device, "evaluation.device")
    runs = load_runs(run_dirs, config, device, load_model)
    for run, path in zip(runs, batch_norm_files):
        if path is not None:
            from recon.batchnorm import load_statistics

            load_statistics(run.model, path, device)
    return runs, device, Scorer(config.refine.settings.variant)


#: One evaluation item: (index of the run, the object).
Item = tuple[int, "ObjectRecord"]


def _evaluate_item(config: EvaluationConfig, out: Path, state: tuple, item: Item, progress) -> Outcome[Item]:
    """One (run, object): its rows as the payload (the driver writes the cache)."""
    runs, device, scorer = state
    run_index, record = item
    return Outcome(item, payload=evaluate_object(runs[run_index], record, config, out, device, scorer))


def select_objects(data_root: Path, config: EvaluationConfig) -> list[ObjectRecord]:
    """The objects of the split and categories, at most ``max_objects`` per category (the first);
    InputError when there are none or one has fewer views than the largest view count."""
    from recon.data import list_objects

    records = list_objects(data_root, config.categories, config.split)
    if config.max_objects > 0:
        taken: dict[str, int] = {}
        kept = []
        for record in records:
            taken[record.category] = taken.get(record.category, 0) + 1
            if taken[record.category] <= config.max_objects:
                kept.append(record)
        records = kept
    if not records:
        raise InputError(f"no objects in split {config.split!r}", data_root)
    check_view_counts(records, config, image_folder="auto")
    return records


@dataclass
class _Evaluation:
    """One :func:`evaluate_runs` call: the runs, objects and where their rows are cached."""

    runs: list[RunHandle]
    """The loaded runs (in this process)."""
    records: list[ObjectRecord]
    """The selected objects."""
    config: EvaluationConfig
    """The evaluation settings."""
    out: Path
    """The output folder (``objects/`` holds the cache)."""
    data_id: str
    """The evaluated data set's id (:func:`recon.data.dataset_id` of no objects: its dataset.json id)."""
    fingerprints: list[str] = field(init=False)
    """Per run: what its rows depend on besides the object (:func:`_run_fingerprint`)."""
    rows: dict[tuple[int, str, str], list[EvaluationRow]] = field(default_factory=dict, init=False)
    """(run index, category, model id) -> rows, from the cache or just evaluated."""
    _object_fingerprints: dict[tuple[int, str], str] = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        self.fingerprints = [_run_fingerprint(self.config, run) for run in self.runs]

    def cache_path(self, run: int, record: ObjectRecord) -> Path:
        return self.out / "objects" / label_folder(self.runs[run].label) / record.category / f"{record.model_id}.json"

    def fingerprint(self, run: int, record: ObjectRecord) -> str:
        """What the rows of ``run`` on ``record`` depend on (:func:`_fingerprint`), as the object
        was when this evaluation began (found once)."""
        key = (run, str(record.path))
        if key not in self._object_fingerprints:
            self._object_fingerprints[key] = _fingerprint(self.fingerprints[run], self.data_id, record.path)
        return self._object_fingerprints[key]

    def pending(self) -> list[Item]:
        """The (run, object) pairs without cached rows of the same settings; the others' rows are kept."""
        todo = []
        for r in range(len(self.runs)):
            for record in self.records:
                cached = _cached_rows(self.cache_path(r, record), self.fingerprint(r, record), self.config, self.out)
                if cached is None:
                    todo.append((r, record))
                else:
                    self.rows[(r, record.category, record.model_id)] = cached
        return todo

    def store(self, outcome: Outcome[Item]) -> None:
        """Cache an item's rows (worst-case rows when its worker died) as soon as it is done."""
        r, record = outcome.item
        rows = outcome.payload if outcome.error is None else failed_rows(self.runs[r].label, record, self.config,
                                                                          outcome.error)
        write_json(self.cache_path(r, record), {"fingerprint": self.fingerprint(r, record),
                                                 "rows": [row.to_dict() for row in rows]})
        self.rows[(r, record.category, record.model_id)] = rows

    def describe(self, item: Item) -> str:
        return f"{self.runs[item[0]].label} {item[1].category}/{item[1].model_id}"

    def all_rows(self) -> list[EvaluationRow]:
        return [row for r in range(len(self.runs)) for record in self.records
                for row in self.rows[(r, record.category, record.model_id)]]


def _batch_norm_files(runs: list[RunHandle], config: EvaluationConfig, out: Path, device: torch.device) -> tuple:
    """Recompute each run's batch-norm statistics (when asked) in place and save them for the workers."""
    if not config.batch_norm_batches:
        return ()
    from recon.batchnorm import recompute_and_save

    return tuple(recompute_and_save(run.model, run.config, config.batch_norm_batches,
                                    out / "batch-norm" / f"{label_folder(run.label)}.pt", device,
                                    run=(run.run_dir, run.info)) for run in runs)


def _dispatch(evaluation: _Evaluation, todo: list[Item], run_dirs: list[Path], load_model: ModelLoader | None,
              device: torch.device, executor: Executor, progress: bool) -> None:
    """Evaluate the pending items with ``executor`` (on a GPU, local work stays in this process)."""
    config, out = evaluation.config, evaluation.out
    if executor.kind == "local" and device.type != "cpu":
        executor = dataclasses.replace(executor, workers=1)
    bn_files = _batch_norm_files(evaluation.runs, config, out, device) if todo else ()
    work = Work(init=partial(_evaluation_state, run_dirs, config, load_model, batch_norm_files=bn_files),
                run=partial(_evaluate_item, config, out), describe=evaluation.describe, process="evaluation worker",
                state=(evaluation.runs, device, Scorer(config.refine.settings.variant)), cores=torch.get_num_threads())
    run_batch(todo, work, executor, bar=Bar(desc="evaluate", enabled=progress), on_outcome=evaluation.store)


def _write_outputs(evaluation: _Evaluation, data_root: Path, reused: int) -> dict[str, Any]:
    """objects.csv, table.md and summary.json of every row; returns the summary."""
    from recon.data import dataset_id

    rows = evaluation.all_rows()
    names = layout.category_names(data_root)
    summary = summarize(rows, evaluation.runs, evaluation.config, dataset_id(data_root, evaluation.records), names)
    summary["reused_objects"] = reused
    write_text(evaluation.out / "objects.csv", rows_to_csv(rows))
    write_text(evaluation.out / "table.md", markdown_tables(summary, evaluation.config, names))
    write_json(evaluation.out / "summary.json", summary)
    return summary


def evaluate_runs(
    run_dirs: list[str | Path], data_root: str | Path, out: str | Path, config: EvaluationConfig | None = None,
    load_model: ModelLoader | None = None, progress: bool = True, executor: Executor | str = "local",
    workers: int = 1, ray_address: str | None = None,
) -> dict[str, Any]:
    """Evaluate runs on a data set split and write objects.csv, table.md and summary.json into ``out``.

    Steps: select the objects, find the (run, object) pairs not cached yet, evaluate them through
    :func:`core.batch.run_batch` (each cached as soon as it is done), write the outputs.
    ``executor`` (an :class:`~core.batch.Executor`, or its kind with ``workers`` and ``ray_address``):
    ``local`` with ``workers`` > 1 evaluates the pairs in that many spawned processes on the CPU,
    the machine's PyTorch threads split between them (per object, much of the work (MISE's
    bookkeeping, marching cubes, surface sampling) runs on one core, so two processes of one
    thread do more than one of two); on a GPU, or with one object, in this process. ``ray``
    evaluates them on ``workers`` Ray actors (each loads the runs once; the meshes they save go
    into ``out``, which every node must see). Either way a worker that dies fails only the object
    it held (worst-case rows, status ``failed``). Returns the summary (as written to summary.json).
    """
    from recon.data import dataset_id

    config = config or EvaluationConfig()
    executor = as_executor(executor, workers, ray_address)
    out, data_root = Path(out), Path(data_root)
    if not run_dirs:
        raise InputError("give at least one run folder (--run runs/NAME)")
    run_dirs = [Path(r) for r in run_dirs]
    records = select_objects(data_root, config)
    device = resolve_device(config.device, "evaluation.device")
    evaluation = _Evaluation(load_runs(run_dirs, config, device, load_model), records, config, out,
                             dataset_id(data_root, []))
    with output_lock(out, "evaluate"):  # a second evaluation into ``out`` stops, naming this one
        todo = evaluation.pending()
        reused = len(evaluation.rows)
        _dispatch(evaluation, todo, run_dirs, load_model, device, executor, progress)
        return _write_outputs(evaluation, data_root, reused)


# ---------------------------------------------------------------------------------------------
# Aggregation and tables
# ---------------------------------------------------------------------------------------------



def _mean(values: list[float]) -> float:
    """Mean of the finite values (NaN when none)."""
    finite = [float(v) for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def summarize(rows: list[EvaluationRow], runs: list[RunHandle], config: EvaluationConfig, data_id: str,
              names: dict[str, str]) -> dict[str, Any]:
    """Per run and cell: per-category means, the class mean (OccNet's), empty / failed counts."""
    columns = metric_columns(config.metrics.fscore_thresholds)
    if _scoring(config):
        columns += REPROJECTION_COLUMNS
    results: dict[str, Any] = {}
    for label in row_labels(rows, runs):
        results[label] = {cell.summary_key: _cell_summary([r for r in rows if r.run == label and r.cell == cell],
                                                          columns, names)
                          for cell in evaluation_cells(config)}
    return {
        "dataset_id": data_id,
        "evaluation": to_dict(config),
        "worst_case_for_empty": worst_case_metrics(config.metrics.fscore_thresholds).as_row(),
        "chamfer_l1_table_scale": CHAMFER_L1_TABLE_SCALE,
        "runs": {
            run.label: {"run_dir": str(run.run_dir), "info": run.info, "config": to_dict(run.config)} for run in runs
        },
        "results": results,
    }


def _cell_summary(cell_rows: list[EvaluationRow], columns: tuple[str, ...], names: dict[str, str]) -> dict[str, Any]:
    """One run's rows of one cell: per-category means of ``columns``, their class mean, the counts."""
    categories = sorted({r.category for r in cell_rows}, key=lambda c: names.get(c, c))
    per_category = {
        c: {m: _mean([r.value(m) for r in cell_rows if r.category == c]) for m in columns} for c in categories
    }
    return {
        "per_category": per_category,
        "mean": {m: _mean([per_category[c][m] for c in categories]) for m in columns},
        "objects": len(cell_rows),
        "empty": sum(r.status is Status.EMPTY for r in cell_rows),
        "failed": sum(r.status is Status.FAILED for r in cell_rows),
    }


def row_labels(rows: list[EvaluationRow], runs: list[RunHandle]) -> list[str]:
    """Column labels in order: each run, followed by its refinement variants."""
    labels = []
    for run in runs:
        labels.append(run.label)
        labels += sorted({r.run for r in rows if refines(r.run, run.label)})
    return labels
