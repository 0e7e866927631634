"""The evaluation record: which cell a prediction belongs to, and the row of what was measured.

Shared by ``3d43d evaluate`` (:mod:`recon.evaluate`, :mod:`recon.tables`), the study and sweep
pipelines and the reports, so that a cell, a run label and a row are spelled in one place.

* :class:`Cell`: a number of input views under one viewpoint regime (:mod:`recon.views`). Its
  string forms: :attr:`Cell.name` for file and folder names (``5v-all``, ``1v-elevation_15_40``:
  study stage names, saved meshes), :attr:`Cell.label` for display (``5 views, all viewpoints``).
  Two keys of committed file formats are kept as they were, here only: :attr:`Cell.summary_key`
  (``summary.json``: ``5-views/all``) and :meth:`Cell.metric_key` (a sweep's ``results.json``:
  ``iou@5v``).
* The regime of views drawn from all of an object's renders is :data:`ALL_VIEWS` (``all``);
  study results written before regimes existed said ``default`` or nothing: :func:`read_regime`
  reads both as ``all``.
* Run labels: a refined column is ``<run>+refine-<variant>`` (:func:`refined_label`,
  :func:`split_label`, :func:`base_label`).
* :class:`EvaluationRow`: one run × object × cell, with a :class:`Status`. Its dict form
  (:meth:`EvaluationRow.to_dict`, :meth:`EvaluationRow.from_dict`) is the row of ``objects.csv``
  and of the per-object cache: the same columns in the same order as the rows had when they were
  plain dicts (optional groups of columns are absent where they were absent).
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from recon.metrics import (
    HEADLINE_FSCORE,
    MESH_METRIC_COLUMNS,
    MeshMetrics,
    PoseErrors,
)

#: The viewpoint regime "views drawn from all of an object's renders" (the paper's protocol).
ALL_VIEWS = "all"
#: What study results of older code called :data:`ALL_VIEWS` (read as it, never written).
LEGACY_ALL_VIEWS = "default"

#: Between a run's label and the refinement variant in a refined column's label.
REFINE_SEPARATOR = "+refine-"


def read_regime(value: Any) -> str:
    """A stored viewpoint regime: ``all`` for the legacy ``default`` and for a missing one."""
    if value is None or value == "" or value == LEGACY_ALL_VIEWS:
        return ALL_VIEWS
    return str(value)


@dataclass(frozen=True, order=True)
class Cell:
    """One evaluation setting: a number of input views drawn under one viewpoint regime."""

    views: int
    """Number of input views per prediction."""
    viewpoints: str = ALL_VIEWS
    """Viewpoint regime (:func:`recon.views.parse_regime`), e.g. ``all``, ``elevation:50:75``."""

    @property
    def name(self) -> str:
        """The file-name form: ``5v-all``, ``1v-elevation_15_40`` (``:`` as ``_``; :meth:`from_name` reads it)."""
        return f"{self.views}v-{self.viewpoints.replace(':', '_')}"

    @classmethod
    def from_name(cls, name: str) -> Cell:
        """The cell of a :attr:`name` (regimes hold no ``_``, so the form is invertible)."""
        views, sep, regime = name.partition("v-")
        if not sep or not views.isdigit() or not regime:
            raise ValueError(f"not a cell name: {name!r} (expected e.g. '5v-all')")
        return cls(int(views), regime.replace("_", ":"))

    @property
    def label(self) -> str:
        """The display form: ``1 view, all viewpoints``, ``5 views, elevation:50:75 viewpoints``."""
        noun = "view" if self.views == 1 else "views"
        return f"{self.views} {noun}, {self.viewpoints} viewpoints"

    @property
    def summary_key(self) -> str:
        """Key of the cell in ``3d43d evaluate``'s ``summary.json`` (``5-views/all``)."""
        return f"{self.views}-views/{self.viewpoints}"

    def metric_key(self, metric: str) -> str:
        """Key of one metric of the cell in a sweep's ``results.json``: ``iou@5v``, and
        ``iou@5v/elevation:50:75`` outside the :data:`ALL_VIEWS` regime."""
        return f"{metric}@{self.views}v" + ("" if self.viewpoints == ALL_VIEWS else f"/{self.viewpoints}")

    @classmethod
    def from_metric_key(cls, key: str) -> tuple[str, Cell]:
        """``(metric, cell)`` of a :meth:`metric_key`."""
        metric, sep, rest = key.partition("@")
        views, _, regime = rest.partition("/")
        if not sep or not views.endswith("v") or not views[:-1].isdigit():
            raise ValueError(f"not a metric key: {key!r} (expected e.g. 'iou@5v')")
        return metric, cls(int(views[:-1]), regime or ALL_VIEWS)

    @classmethod
    def of(cls, record: Mapping[str, Any]) -> Cell:
        """The cell of a row or a study record (``views``, ``viewpoints``; legacy regimes read as ``all``)."""
        return cls(int(record["views"]), read_regime(record.get("viewpoints")))


def refined_label(run: str, variant: str) -> str:
    """Label of a refinement variant's column: ``3D43D+refine-sil``."""
    return f"{run}{REFINE_SEPARATOR}{variant}"


def split_label(label: str) -> tuple[str, str]:
    """``(run, variant)`` of a column label; variant ``""`` for a plain run."""
    run, _, variant = label.partition(REFINE_SEPARATOR)
    return run, variant


def base_label(label: str) -> str:
    """The run a column refines (``"3d43d+refine-sil"`` -> ``"3d43d"``); a plain run's own label."""
    return split_label(label)[0]


def label_folder(label: str) -> str:
    """A run label as a folder name (spaces and brackets to '_')."""
    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", label).strip("_") or "run"


def saved_mesh_path(out: Path, row: EvaluationRow) -> Path:
    """Where ``evaluate --save-meshes`` puts a row's mesh: ``meshes/<run>/<category>/<id>/<cell name>.ply``
    (``out``: the evaluation folder; read back by ``3d43d view``)."""
    return out / "meshes" / label_folder(row.run) / row.category / row.model_id / f"{row.cell.name}.ply"


def refines(label: str, run: str) -> bool:
    """Whether ``label`` is a refinement variant's column of ``run``."""
    return label.startswith(run + REFINE_SEPARATOR)


class Status(enum.Enum):
    """What became of one prediction."""

    OK = "ok"
    """A mesh with faces was predicted and scored."""
    EMPTY = "empty"
    """The prediction had no surface: scored with im2mesh's worst-case values."""
    FAILED = "failed"
    """No prediction (broken object, too few views, a dead worker): worst-case values, and a reason."""


@dataclass(frozen=True)
class RefineOutcome:
    """What the refinement of one prediction decided (a refined row's ``refine_*`` columns)."""

    accepted: bool = False
    """The guard kept the refined mesh."""
    reason: str = ""
    """Why it kept or rejected it (or why nothing was refined)."""
    seconds: float = 0.0
    """Wall time of the refinement."""


def _pose_from(values: Mapping[str, Any], suffix: str) -> PoseErrors | None:
    """The :class:`PoseErrors` of a row's pose columns (``suffix`` ``""`` or ``"_after"``); None when absent."""
    template = PoseErrors(0.0, 0.0, 0.0).columns(suffix)
    if next(iter(template)) not in values:
        return None
    return PoseErrors(*(float(values[k]) for k in template))


def _refine_from(values: Mapping[str, Any]) -> RefineOutcome | None:
    if "refine_accepted" not in values:
        return None
    accepted = values["refine_accepted"]
    return RefineOutcome(accepted if isinstance(accepted, bool) else accepted == "True",
                         str(values.get("refine_reason", "")), float(values.get("refine_s", 0.0)))


#: How each structured field of :class:`EvaluationRow` becomes columns and back (every other
#: field is one column of its own name, absent while None).
_COLUMNS_OF: dict[str, Any] = {
    "cell": lambda cell: {"views": cell.views, "viewpoints": cell.viewpoints},
    "view_ids": lambda ids: {"view_ids": " ".join(map(str, ids))},
    "status": lambda status: {"status": status.value},
    "pose_given": lambda pose: {} if pose is None else pose.columns(),
    "metrics": lambda metrics: {k: v for k, v in metrics.as_row().items() if k != "empty"},
    "refine": lambda refine: {} if refine is None else {
        "refine_accepted": refine.accepted, "refine_reason": refine.reason, "refine_s": refine.seconds},
    "pose_refined": lambda pose: {} if pose is None else pose.columns("_after"),
}
_FIELD_OF: dict[str, Any] = {
    "cell": lambda v: Cell(int(v["views"]), str(v["viewpoints"])),
    "view_ids": lambda v: tuple(int(i) for i in str(v.get("view_ids", "")).split()),
    "status": lambda v: Status(v["status"]),
    "pose_given": lambda v: _pose_from(v, ""),
    "metrics": lambda v: metrics_from_columns(v),
    "refine": _refine_from,
    "pose_refined": lambda v: _pose_from(v, "_after"),
}
#: a plain column's value from its stored form (JSON, or a string read from objects.csv), by field type
_PARSE = {"str": str, "int": lambda v: int(float(v)), "float": float, "float | None": float}


@dataclass
class EvaluationRow:
    """One run on one object in one :class:`Cell`: its status, OccNet's metrics and the rest of
    the columns of ``objects.csv``, in column order (a field that is None is a column the row
    does not have). A new plain column is a new field here, set where the row is made."""

    run: str
    """Column label of the run (``3D43D``; a refined row: ``3D43D+refine-sil``)."""
    category: str
    """Category folder of the object."""
    model_id: str
    """The object's id."""
    cell: Cell
    """Number of views and viewpoint regime (columns ``views``, ``viewpoints``)."""
    view_ids: tuple[int, ...] = ()
    """The input views chosen (:func:`recon.views.choose_views`); empty when none could be."""
    status: Status = Status.OK
    """ok / empty / failed."""
    reason: str = ""
    """Why the prediction failed (first line of the error); empty otherwise."""
    pose_given: PoseErrors | None = None
    """Errors of the cameras the model was given (noisy-pose regimes only)."""
    metrics: MeshMetrics = field(kw_only=True)
    """OccNet's metrics of the predicted mesh (worst case for an empty or failed prediction)."""
    faces: int = 0
    """Faces of the predicted mesh."""
    queries: int = 0
    """Occupancy queries mesh extraction made."""
    predict_s: float = 0.0
    """Seconds of the view choice and the prediction (with mesh extraction)."""
    metrics_s: float = 0.0
    """Seconds of the metrics."""
    reproj_iou: float | None = None
    """Mask IoU of the mesh against its input views (None: not scored)."""
    reproj_depth: float | None = None
    """Depth error of the mesh against its input views (None: not scored)."""
    refine: RefineOutcome | None = None
    """A refined row's refinement outcome (None: not a refined row)."""
    pose_refined: PoseErrors | None = None
    """Camera errors after pose refinement (pose variants only)."""

    @property
    def variant(self) -> str:
        """The refinement variant of a refined row ("" otherwise)."""
        return split_label(self.run)[1]

    @property
    def is_scored(self) -> bool:
        """Whether the row has the reprojection columns."""
        return self.reproj_iou is not None or self.reproj_depth is not None

    def to_dict(self) -> dict[str, Any]:
        """The row as ``objects.csv`` and the per-object cache hold it (column order included)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _COLUMNS_OF:
                out.update(_COLUMNS_OF[f.name](value))
            elif value is not None:
                out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> EvaluationRow:
        """A row from :meth:`to_dict`'s form, as stored in JSON or read back from ``objects.csv``
        (strings; an empty cell is a column the row does not have)."""
        present = {k: v for k, v in values.items() if v is not None and v != ""}
        found: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in _FIELD_OF:
                found[f.name] = _FIELD_OF[f.name](present)
            elif f.name in present:
                found[f.name] = _PARSE[f.type](present[f.name])
        return cls(**found)

    def value(self, column: str) -> float:
        """A numeric column's value as a float (NaN where the row does not have it)."""
        found = self.to_dict().get(column)
        try:
            return float(found)
        except (TypeError, ValueError):
            return math.nan


def metrics_from_columns(columns: Mapping[str, Any]) -> MeshMetrics:
    """The :class:`MeshMetrics` of a row's metric columns (``fscore@<τ>`` in their order; the
    headline ``fscore`` column is the first of them again)."""
    fscores = {float(k.split("@", 1)[1]): float(v) for k, v in columns.items()
               if k.startswith(HEADLINE_FSCORE + "@")}
    return MeshMetrics(**{k: float(columns[k]) for k in MESH_METRIC_COLUMNS}, fscore=fscores)

