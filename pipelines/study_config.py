"""The typed config of a study (a TOML file in ``studies/``).

A study names a data set, the categories to train on, the models, the training preset and the
evaluation grid.  Everything else has a default, and every key is checked: an unknown key or
model fails before any work starts.  Example (``studies/unseen-categories.toml``)::

    name = "unseen-categories"
    models = ["3d43d", "occnet", "occnet-v"]
    train_categories = ["car", "chair", "airplane"]

    [dataset]               # pipelines.dataset.DatasetConfig
    per_category = 40
    render.views.count = 24  # render: render.renderer.RenderSettings

    [evaluation]
    views = [1, 5]

A study can start from another: ``extends = "unseen-categories.toml"`` (relative to the file)
takes that study's settings and applies this file's on top, table by table (``[dataset]``,
``[eval_dataset]``, ``[evaluation]``... merge key by key; lists and plain values replace). Studies
that must share data sets and trained runs say so this way instead of copying the tables.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from core.batch import Executor, ExecutorKind
from core.configs import apply_overrides, from_dict, load_toml, merge_tables, require
from core.errors import InputError
from pipelines.dataset import DatasetConfig
from pipelines.paper import resolve_paper_tables
from recon.config import MODEL_NAMES, PRESETS
from recon.evaluate import EvaluationConfig


#: A study's or sweep's name is its folder under ``--out``: one plain path component.
NAME_PATTERN = re.compile(r"[A-Za-z0-9._-]+")


def check_name(name: str, what: str = "name") -> None:
    """InputError unless ``name`` is one plain folder name ([A-Za-z0-9._-], not "." or ".."): it
    names a folder under ``--out``, so a path ("../escape", "/tmp/x", "") would write outside it."""
    require(NAME_PATTERN.fullmatch(name) is not None and name not in (".", ".."),
            f"{what} {name!r} must be one plain folder name (letters, digits, '.', '_', '-'; not '.' or '..'): "
            "it names the folder written under --out")


@dataclass(frozen=True)
class StudyScope:
    """Which objects a study evaluates and shows, beyond the evaluation grid itself."""

    seen_categories: bool = False
    """Also evaluate the test objects of the training categories (seen vs unseen)."""
    qualitative_per_category: int = 1
    """Objects per evaluated category shown in the qualitative figure (0: no figure)."""


@dataclass(frozen=True)
class ExecutorConfig:
    """Where a study's per-object stages (data sets, evaluation) run; training stays in-process."""

    kind: ExecutorKind = "local"
    """local: processes on this machine (``--workers``); ray: Ray actors (:data:`core.batch.KINDS`)."""
    workers: int = 0
    """Processes (local) or Ray actors (ray) for data-set building and evaluation (0: the command's ``--workers``)."""
    ray_address: str = ""
    """Ray cluster to join (auto, HOST:PORT); empty: start a local Ray instance."""

    def executor(self, workers: int) -> Executor:
        """The :class:`core.batch.Executor` of this section; ``workers``: the command's ``--workers``,
        used when the study file names none."""
        return Executor(self.kind, self.workers or workers, self.ray_address or None)


@dataclass(frozen=True)
class StudyConfig:
    """A controlled study: data set → training of each model → evaluation grid → report."""

    name: str = "study"
    """Name of the study (its folder under --out)."""
    description: str = ""
    """One line saying what the study asks."""
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    """The data set the models are trained on (built once, cached by content id)."""
    eval_dataset: dict[str, Any] = field(default_factory=dict)
    """Overrides of ``dataset`` for a second rendering of the same objects used for evaluation
    (e.g. other viewpoints); empty: evaluate on ``dataset``."""
    train_categories: tuple[str, ...] = ("car", "chair", "airplane")
    """Categories seen in training; the other categories of the data set are the unseen ones."""
    test_categories: tuple[str, ...] = ()
    """Unseen categories to evaluate; empty: every data-set category not in train_categories."""
    models: tuple[str, ...] = ("3d43d", "occnet", "occnet-v")
    """Models to train and compare: 3d43d, occnet, occnet-v, p, p+c."""
    preset: str = "cpu"
    """Training preset of every model (smoke, cpu, paper)."""
    train: dict[str, Any] = field(default_factory=dict)
    """Dotted overrides of the training config for every model (e.g. {"train.max_steps" = 900})."""
    model_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per-model dotted overrides, e.g. [model_overrides."3d43d"] "model.variance" = "norm"."""
    evaluation: EvaluationConfig = field(default_factory=lambda: EvaluationConfig(views=(1, 5)))
    """The evaluation grid (view counts × viewpoint regimes), extraction and metric settings; its
    ``categories`` are set by the study (unseen, and seen when scope.seen_categories);
    ``max_objects`` limits the objects per category."""
    scope: StudyScope = field(default_factory=StudyScope)
    """Which objects are evaluated and shown."""
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    """Where data sets are built and objects evaluated (``[executor]`` table, or ``--executor ray``)."""
    paper_tables: tuple[str, ...] = ()
    """The paper's tables this study reproduces (``table-2``, ``table-3``, ``table-4``, ``table-4-1v``,
    ``table-4-5v``, ``table-5``: :data:`pipelines.paper.PAPER_TABLE_GROUPS`); the report sets the
    paper's numbers beside the study's."""

    def __post_init__(self) -> None:
        """Checks that need more than types; InputError names the key."""
        check_name(self.name)
        require(bool(self.models), "models must name at least one model")
        for model in self.models:
            require(model in MODEL_NAMES, f"unknown model {model!r} in models (choose from {', '.join(MODEL_NAMES)})")
        require(len(set(self.models)) == len(self.models), "models lists a model twice")
        for model in self.model_overrides:
            require(model in self.models, f"model_overrides names {model!r}, which is not in models")
        require(self.preset in PRESETS, f"unknown preset {self.preset!r} (choose from {', '.join(PRESETS)})")
        require(bool(self.train_categories), "train_categories must name at least one category")
        require(not self.evaluation.categories,
                "evaluation.categories is set by the study: use test_categories / scope.seen_categories")
        missing = sorted(set(self.evaluation.refine.views) - set(self.evaluation.views))
        require(not missing, f"evaluation.refine.views {missing} are not among the evaluated views "
                             f"{list(self.evaluation.views)}")
        resolve_paper_tables(self.paper_tables)
        if self.eval_dataset:
            apply_overrides(self.dataset, self.eval_dataset, where="eval_dataset")  # the overrides must fit


def study_tables(path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The tables of a study file with its ``extends`` chain resolved (the base's, then this file's)."""
    path = Path(path).resolve()
    if path in _chain:
        raise InputError("extends makes a cycle: " + " -> ".join(p.name for p in (*_chain, path)), _chain[0])
    data = load_toml(path)
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str) or not base:
        raise InputError(f"extends must name a study file, got {base!r}", path)
    return merge_tables(study_tables(path.parent / base, (*_chain, path)), data)


def load_study(path: str | Path, overrides: dict[str, Any] | None = None) -> StudyConfig:
    """Read and check a study file (its ``extends`` chain resolved); ``overrides`` are dotted keys applied on top."""
    data = study_tables(path)
    try:
        cfg = from_dict(StudyConfig, data)
        if overrides:
            cfg = apply_overrides(cfg, overrides)
    except InputError as exc:
        raise InputError(exc.message, path) from None
    return cfg
