"""Run a study: data set → train each model → evaluate every grid cell → report.

:func:`plan_study` turns a :class:`StudyConfig` into cached :class:`~pipelines.stages.Stage`\\ s
(resolving every training config first, so a bad key fails before any work); :func:`run_study`
runs what is not cached yet and writes ``results.json`` and the report.  Folders::

    <cache>/datasets/<name>-<id>/      data sets, shared by every study with the same data config
    <cache>/train/<model>-<id>/run/    training runs, shared by every study with the same training
                                       config and data set (a refinement study reuses the models
                                       of the unseen-categories study)
    <cache>/evaluate/<model>-<cell>-<id>/   (cell: :attr:`recon.records.Cell.name`) one evaluation per model × grid cell, shared by every
                                       study that evaluates the same run on the same objects in the
                                       same way (a re-run of unseen-categories reuses the gap
                                       sweep's baseline evaluations)
    <out>/<study>/results.json, report.md, report.html, plots/, figures/

The data-set, training and evaluation stacks (Mitsuba, the models) are imported inside the
functions that run them, so planning a study (``--dry-run``, a sweep's checks) loads neither.

Studies run before evaluations moved into the cache kept them in ``<out>/<study>/evaluate/``;
moving those folders into ``<cache>/evaluate/`` lets the next run reuse them (ids are unchanged).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import logging
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.atomic import write_json
from core.configs import apply_overrides, to_dict
from core.errors import InputError
from pipelines.figures import qualitative_figures
from pipelines.provenance import code_commit, machine, stage_times
from pipelines.report import build_report
from pipelines.stages import Stage
from pipelines.study_config import ExecutorConfig, StudyConfig
from recon.metrics import HEADLINE_FSCORE, MESH_METRIC_COLUMNS, POSE_COLUMNS, REPROJECTION_COLUMNS, TIMING_COLUMNS, fscore_column
from recon.records import Cell, EvaluationRow, Status, refined_label
from recon.tables import read_csv_rows
from recon.views import NOISE_DRAWS, base_regime, choose_views, parse_regime
from render import layout

log = logging.getLogger(__name__)



@dataclass
class TrainPlan:
    model: str
    stage: Stage
    config: Any  # recon.config.ExperimentConfig (data.root filled in at run time)


@dataclass
class EvalPlan:
    model: str
    views: int
    viewpoints: str
    stage: Stage
    config: Any  # recon.evaluate.EvaluationConfig


@dataclass
class StudyPlan:
    cfg: StudyConfig
    folder: Path
    cache: Path
    dataset: Stage
    eval_dataset: Stage
    eval_dataset_config: Any  # pipelines.dataset.DatasetConfig: cfg.dataset with cfg.eval_dataset applied
    trains: dict[str, TrainPlan] = field(default_factory=dict)
    evals: list[EvalPlan] = field(default_factory=list)

    def stages(self) -> list[tuple[Stage, Path]]:
        out = [(self.dataset, self.cache)]
        if self.eval_dataset is not self.dataset:
            out.append((self.eval_dataset, self.cache))
        out += [(t.stage, self.cache) for t in self.trains.values()]
        out += [(e.stage, self.cache) for e in self.evals]
        return out


def _dataset_stage(dataset_cfg: Any) -> Stage:
    from pipelines.dataset import dataset_id

    return Stage("datasets", dataset_cfg.source, {"dataset_id": dataset_id(dataset_cfg)})


def plan_study(cfg: StudyConfig, out: str | Path, cache: str | Path) -> StudyPlan:
    """Resolve every stage and its id; raises InputError for any bad setting before work starts."""
    from recon.config import config_for_id, resolve_config

    dataset = _dataset_stage(cfg.dataset)
    eval_cfg = apply_overrides(cfg.dataset, cfg.eval_dataset, where="eval_dataset") if cfg.eval_dataset else cfg.dataset
    eval_dataset = _dataset_stage(eval_cfg) if cfg.eval_dataset else dataset
    check_plan_against_data(cfg, eval_cfg)
    plan = StudyPlan(cfg, Path(out) / cfg.name, Path(cache), dataset, eval_dataset, eval_cfg)
    for model in cfg.models:
        overrides = {**cfg.train, **cfg.model_overrides.get(model, {}), "data.categories": list(cfg.train_categories)}
        train_cfg = resolve_config(cfg.preset, model, overrides=overrides)
        stage = Stage("train", model, {"config": config_for_id(train_cfg), "dataset": dataset.id}, [dataset])
        plan.trains[model] = TrainPlan(model, stage, train_cfg)
    ev, scope = cfg.evaluation, cfg.scope
    for model, train in plan.trains.items():
        for views in ev.views:
            for viewpoints in ev.viewpoints:
                eval_cfg = dataclasses.replace(ev, views=(views,), viewpoints=(viewpoints,))
                cell = Cell(views, viewpoints).name
                inputs = {
                    "train": train.stage.id, "dataset": eval_dataset.id,
                    "evaluation": to_dict(dataclasses.replace(eval_cfg, device="auto", save_meshes=False)),
                    "categories": list(cfg.test_categories), "seen": scope.seen_categories,
                }
                if viewpoints != base_regime(viewpoints):  # a noise cell: its draws changed with NOISE_DRAWS
                    inputs["noise_draws"] = NOISE_DRAWS
                stage = Stage("evaluate", f"{model}-{cell}", inputs, [train.stage, eval_dataset])
                plan.evals.append(EvalPlan(model, views, viewpoints, stage, eval_cfg))
    return plan


def check_plan_against_data(cfg: StudyConfig, eval_cfg: Any) -> None:
    """InputError, before any work, for settings the data sets cannot satisfy (procedural data:
    the category lists are known up front; every source: the view counts)."""
    from pipelines.dataset import _category_names

    if cfg.dataset.source == "procedural":
        trained = set(_category_names(cfg.dataset))
        missing = [c for c in cfg.train_categories if c not in trained]
        if missing:
            raise InputError(f"train_categories {missing} are not in the data set's categories {sorted(trained)}")
        evaluated = set(_category_names(eval_cfg))
        missing = [c for c in cfg.test_categories if c not in evaluated]
        if missing:
            raise InputError(f"test_categories {missing} are not in the evaluation data set's categories {sorted(evaluated)}")
        unseen = evaluated - set(cfg.train_categories)
        if not unseen and not cfg.scope.seen_categories:
            raise InputError("the evaluation data set has only training categories: nothing unseen to evaluate "
                             "(set scope.seen_categories = true to evaluate them)")
    if max(cfg.evaluation.views) > eval_cfg.render.views.count:
        raise InputError(f"evaluation.views asks for {max(cfg.evaluation.views)} input views, the evaluation data set "
                         f"renders {eval_cfg.render.views.count} per object")
    short = regime_shortfalls(eval_cfg, cfg.evaluation) if eval_cfg.source == "procedural" else []
    if short:
        (model_id, regime, count), n_objects = short[0], len({s[0] for s in short if s[1:] == short[0][1:]})
        raise InputError(f"viewpoint regime {regime!r} needs {count} views, and {n_objects} evaluation object(s) "
                         f"(e.g. {model_id}) have fewer among the {eval_cfg.render.views.count} the evaluation data set "
                         "renders: render more views (eval_dataset render.views.count) or widen the regime")


def regime_shortfalls(data_cfg: Any, evaluation: Any) -> list[tuple[str, str, int]]:
    """``(model_id, regime, views)`` of every object of ``data_cfg`` that cannot supply that many
    views in that viewpoint regime (its prediction would fail), from the viewpoints its data set
    will render: sampled, not rendered, so this runs before any work."""
    if all(parse_regime(r).kind == "all" for r in evaluation.viewpoints) or data_cfg.render.views.kind == "poses":
        return []  # "all" needs only the count, checked above; explicit poses are the user's own
    from pipelines.dataset import list_tasks
    from render.renderer import object_seed
    from render.viewpoints import sample_viewpoints

    short = []
    for task in list_tasks(data_cfg):
        # the object's diagonal moves r2n2 cameras along their rays only: directions do not depend on it
        T = sample_viewpoints(data_cfg.render.views, object_seed(data_cfg.seed, task.category, task.model_id),
                              object_diagonal=1.0).T
        for regime in evaluation.viewpoints:
            for count in evaluation.views:
                try:
                    choose_views(T, count, regime, evaluation.seed, f"{task.category}/{task.model_id}")
                except InputError:
                    short.append((task.model_id, regime, count))
    return short


def describe_plan(plan: StudyPlan) -> str:
    """The plan as text, one stage a line, with what is cached."""
    lines = [f"study {plan.cfg.name!r} → {plan.folder}"]
    for stage, root in plan.stages():
        status = "cached" if stage.is_done(root) else "to do"
        lines.append(f"  [{status:>6}] {stage.kind:<9} {stage.name:<28} {stage.folder(root)}")
    done = sum(stage.is_done(root) for stage, root in plan.stages())
    lines.append(f"{done} of {len(plan.stages())} stages cached")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------


def _build_dataset(stage: Stage, dataset_cfg: Any, cache: Path, workers: int, progress: bool,
                   executor: ExecutorConfig = ExecutorConfig()) -> Path:
    from pipelines.dataset import make_dataset

    def body(folder: Path) -> dict[str, Any]:
        summary = make_dataset(dataset_cfg, folder / "data", progress=progress, executor=executor.executor(workers))
        if summary.get("failed"):
            raise InputError(f"{summary['failed']} objects failed; see {folder / 'data' / 'failures.json'}", folder)
        return {"root": str(folder / "data")}

    stage.run(cache, body)
    return stage.folder(cache) / "data"


def _train(plan: TrainPlan, root: Path, data_root: Path, progress: bool) -> Path:
    from recon import runs
    from recon.train import train

    cfg = apply_overrides(plan.config, {"data.root": str(data_root)})

    def body(folder: Path) -> dict[str, Any]:
        run_dir = folder / "run"
        resume = runs.checkpoint_path(run_dir, "last").is_file()
        log.info("training %s%s", plan.model, " (resuming)" if resume else "")
        summary = train(cfg, run_dir, resume=resume, progress=progress)
        return {"run_dir": str(run_dir), "summary": summary}

    plan.stage.run(root, body)
    return plan.stage.folder(root) / "run"


def _categories(cfg: StudyConfig, data_root: Path) -> tuple[list[str], set[str]]:
    """(category folders of ``data_root`` to evaluate, those of them seen in training).

    The evaluation data set may hold only unseen categories (a separate, cheaper rendering).
    """
    from recon.data import resolve_categories

    names = layout.category_names(data_root)
    folders = resolve_categories(data_root, ())
    seen = {f for f in folders if f in cfg.train_categories or names.get(f) in cfg.train_categories}
    unseen = (resolve_categories(data_root, cfg.test_categories) if cfg.test_categories
              else [c for c in folders if c not in seen])
    evaluated = unseen + (sorted(seen) if cfg.scope.seen_categories else [])
    if not evaluated:
        raise InputError("no categories to evaluate: every category is a training category", data_root)
    if cfg.scope.seen_categories and not seen:
        raise InputError("scope.seen_categories is set but the evaluation data set has no training category", data_root)
    return evaluated, seen


def _evaluate(plan: EvalPlan, root: Path, run_dir: Path, data_root: Path, categories: list[str],
              progress: bool, executor: ExecutorConfig = ExecutorConfig(), workers: int = 2) -> Path:
    from recon.evaluate import evaluate_runs

    cfg = dataclasses.replace(plan.config, categories=tuple(categories))

    def body(folder: Path) -> dict[str, Any]:
        summary = evaluate_runs([run_dir], data_root, folder, cfg, progress=progress,
                                executor=executor.executor(workers))
        return {"objects": sum(cell["objects"] for run in summary["results"].values() for cell in run.values())}

    plan.stage.run(root, body)
    return plan.stage.folder(root)


def collect_records(plan: StudyPlan, data_root: Path, seen: set[str]) -> list[dict[str, Any]]:
    """Per-object rows of every evaluation stage, as results.json records."""
    names = layout.category_names(data_root)
    headline_column = fscore_column(plan.cfg.evaluation.metrics.fscore_thresholds[0])
    records = []
    for ev in plan.evals:
        columns, rows = read_csv_rows(ev.stage.folder(plan.cache) / "objects.csv")
        numeric = [c for c in columns if c in _RECORD_METRICS or c.startswith(HEADLINE_FSCORE)]
        for row in rows:
            records.append(_record(ev.model, row, numeric, names, seen, headline_column))
    return records


#: The numeric columns of an evaluation row a study record keeps (with every ``fscore*`` column).
_RECORD_METRICS = frozenset(MESH_METRIC_COLUMNS + REPROJECTION_COLUMNS + POSE_COLUMNS + TIMING_COLUMNS)


def _record(model: str, row: EvaluationRow, numeric: list[str], names: dict[str, str], seen: set[str],
            headline_column: str) -> dict[str, Any]:
    """One results.json record of an evaluation row of ``model``'s run: every ``numeric`` column
    of its objects.csv (NaN where the row has none)."""
    values = row.to_dict()
    rec: dict[str, Any] = {
        "model": refined_label(model, row.variant) if row.variant else model,
        "category": names.get(row.category, row.category), "object": row.model_id, "seen": row.category in seen,
        "views": row.cell.views, "viewpoints": row.cell.viewpoints,
        "failed": row.status is not Status.OK, "status": row.status.value,
    }
    for key in numeric:
        rec[key] = _number(values.get(key))
    if HEADLINE_FSCORE not in rec:  # rows of older code: the same rule, the first threshold
        rec[HEADLINE_FSCORE] = rec.get(headline_column, float("nan"))
    if row.refine is not None:
        rec["refine_accepted"] = row.refine.accepted
        rec["refine_reason"] = row.refine.reason
    return rec


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


#: Where a study's previous report waits while it runs again: a run that fails before writing its
#: own results puts it back (:func:`_restore_old_report`); a new report removes it.
STALE = "stale"
REPORT_FILES = ("results.json", "report.md", "report.html")
#: Folders of a report: moved aside and restored with its files, so no old plot or figure stays
#: beside a new report, nor a new one beside a restored old report.
REPORT_FOLDERS = ("plots", "figures")


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def _set_aside_old_report(folder: Path) -> None:
    """Move the report in ``folder`` (its files and folders) into ``folder/stale/``. When ``stale/``
    is there already and no new results.json is (a run stopped before writing one), ``stale/``
    holds the last report and what lies beside it is that run's partial output: removed."""
    stale = folder / STALE
    present = [name for name in REPORT_FILES + REPORT_FOLDERS if (folder / name).exists()]
    if stale.exists() and not (folder / "results.json").is_file():
        for name in present:
            _remove(folder / name)
        return
    if not present:
        return
    _remove(stale)
    stale.mkdir(parents=True)
    for name in present:
        os.replace(folder / name, stale / name)
    log.info("the previous report of %s is in %s until this run finishes", folder.name, stale)


def _restore_old_report(folder: Path) -> None:
    """Put the report of ``stale/`` back (a run failed before writing its own results.json)."""
    stale = folder / STALE
    if not stale.is_dir() or (folder / "results.json").is_file():
        return
    for name in REPORT_FILES + REPORT_FOLDERS:
        _remove(folder / name)  # this run's figures, written before it failed
        if (stale / name).exists():
            os.replace(stale / name, folder / name)
    shutil.rmtree(stale, ignore_errors=True)
    log.warning("this run of %s failed before writing a report; the previous report is back in place", folder.name)


#: Stage kinds ``run_study(until=...)`` can stop after.
UNTIL_CHOICES = ("dataset", "train", "all")


def run_study(plan: StudyPlan, workers: int = 2, progress: bool = True, until: str = "all",
              command: str = "") -> dict[str, Any]:
    """Run every stage not yet cached, then write results.json and the report.

    ``until``: ``dataset`` or ``train`` stops after those stages (e.g. train on one machine, then
    evaluate on another from the same cache) and returns ``{"stopped_after": until, ...}``.
    """
    if until not in UNTIL_CHOICES:
        raise InputError(f"until must be one of {', '.join(UNTIL_CHOICES)}, got {until!r}")
    if until != "all":
        return _run_stages(plan, workers, progress, until, command)
    _set_aside_old_report(plan.folder)
    try:
        return _run_stages(plan, workers, progress, until, command)
    except BaseException:
        _restore_old_report(plan.folder)
        raise


def _run_stages(plan: StudyPlan, workers: int, progress: bool, until: str, command: str) -> dict[str, Any]:
    """:func:`run_study`'s work, the previous report already set aside when ``until`` is all."""
    cfg = plan.cfg
    data_root = _build_dataset(plan.dataset, cfg.dataset, plan.cache, workers, progress, cfg.executor)
    eval_root = data_root
    if plan.eval_dataset is not plan.dataset:
        eval_root = _build_dataset(plan.eval_dataset, plan.eval_dataset_config, plan.cache, workers, progress,
                                   cfg.executor)
    if until == "dataset":
        return {"study": cfg.name, "stopped_after": "dataset", "datasets": sorted({str(data_root), str(eval_root)})}
    run_dirs = {model: _train(t, plan.cache, data_root, progress) for model, t in plan.trains.items()}
    if until == "train":
        return {"study": cfg.name, "stopped_after": "train", "runs": {m: str(d) for m, d in run_dirs.items()}}
    categories, seen = _categories(cfg, eval_root)
    for ev in plan.evals:
        _evaluate(ev, plan.cache, run_dirs[ev.model], eval_root, categories, progress, cfg.executor, workers)
    records = collect_records(plan, eval_root, seen)
    qualitative = qualitative_figures(plan, run_dirs, eval_root, categories, seen, progress=progress)
    results = {
        "study": cfg.name,
        "description": cfg.description,
        "generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "config": to_dict(cfg),
        "dataset": {"id": plan.dataset.id, "root": str(data_root), "eval_root": str(eval_root),
                    "description": _describe_dataset(cfg)},
        "runs": {m: {"run_dir": str(d), "stage": plan.trains[m].stage.id} for m, d in run_dirs.items()},
        "records": records,
        "qualitative": qualitative,
        "provenance": {"machine": machine(), "commit": code_commit(), "command": command,
                       "stages": stage_times(plan.stages())},
    }
    write_json(plan.folder / "results.json", results)
    paths = build_report(plan.folder)
    shutil.rmtree(plan.folder / STALE, ignore_errors=True)
    results["report"] = {k: str(v) for k, v in paths.items()}
    return results


def results_match_plan(results: dict[str, Any], plan: StudyPlan) -> bool:
    """Whether a study's ``results.json`` was made from exactly ``plan``'s inputs, so that it
    stands for the plan even when the cached stages behind it are gone (a committed report).

    Reports that record every stage id (``provenance.stages[].id``) are compared stage by stage;
    older ones by the study config, the data set id and each training's stage id, which fix
    every evaluation's inputs too. The config's training overrides are left out of that
    comparison: they reach nothing but the trainings, whose ids (made from the resolved training
    configs) are compared instead, so overrides written another way for the same trainings match."""
    recorded = results.get("provenance", {}).get("stages", [])
    if recorded and all("id" in s for s in recorded):
        return ({(s["kind"], s["name"], s["id"]) for s in recorded}
                == {(stage.kind, stage.name, stage.id) for stage, _ in plan.stages()})
    runs = results.get("runs", {})

    def beyond_training(config: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in config.items() if k not in ("train", "model_overrides")}

    return (beyond_training(results.get("config", {})) == beyond_training(to_dict(plan.cfg))
            and results.get("dataset", {}).get("id") == plan.dataset.id
            and set(runs) == set(plan.trains)
            and all(runs[m].get("stage") == t.stage.id for m, t in plan.trains.items()))


def _describe_dataset(cfg: StudyConfig) -> str:
    d, r = cfg.dataset, cfg.dataset.render
    return (f"source {d.source}, per_category {d.per_category}, views {r.views.count}, resolution {r.width}x{r.height}, "
            f"sampler {r.views.kind}")
