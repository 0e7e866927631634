"""The paper's published numbers (Bautista et al., 3D43D, Tables 2–5), to set beside a study's own.

Each :class:`PaperTable` holds one evaluation cell of the paper (a number of views, seen or
unseen categories) for the models we implement: OccNet, OccNet-v, P, P+C and 3D43D. The other
baselines of Table 2 (3D-R2N2, Pix2Mesh, PSGN, AtlasNet) are left out: we have no run of them.
Values are as printed, in the paper's table units (Chamfer-L1 ×10, as OccNet's tables and ours);
:func:`paper_values` converts them to the raw units of a study's ``results.json``.

The paper's setting differs from ours in everything but the protocol: ShapeNet's 13 R2N2
categories and renders at 224², a ResNet-50 U-Net, 2000 epochs. The paper does not state its
F-score threshold; ours is 1% of the unit cube.

Studies name the tables they reproduce (``paper_tables = ["table-4"]`` in the study file) and
their report gets a section "Against the paper" (:func:`paper_section`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from core.errors import InputError
from pipelines.records import category_means, model_label
from recon.config import MODEL_SPECS, MODELS
from recon.metrics import CHAMFER_L1_TABLE_SCALE
from recon.records import ALL_VIEWS, Cell
from recon.refinement import spearman

#: displayed value = scale × raw value (the study's results.json holds raw values).
TABLE_SCALES: dict[str, float] = {"chamfer_l1": CHAMFER_L1_TABLE_SCALE}


@dataclass(frozen=True)
class PaperTable:
    """One cell of one of the paper's tables: per-category values of some models and metrics."""

    key: str
    """Name a study file uses (``table-4-5v``)."""
    title: str
    """What the table is, for the report heading."""
    views: int
    """Input views at test time."""
    seen: bool
    """Categories seen in training (Tables 2–3) or unseen (Tables 4–5)."""
    models: tuple[str, ...]
    """Model ids (``recon.config.MODEL_NAMES``) in the order of the value columns."""
    metrics: tuple[str, ...]
    """Metric keys of results.json; each metric has one column per model, metric-major."""
    rows: str
    """The printed rows: ``category v v v …`` per line, the paper's ``mean`` row last."""

    @cached_property
    def values(self) -> dict[str, dict[str, dict[str, float]]]:
        """``{metric: {model: {category: value as printed}}}``, the ``mean`` row under ``"mean"``."""
        out: dict[str, dict[str, dict[str, float]]] = {m: {x: {} for x in self.models} for m in self.metrics}
        width = len(self.models) * len(self.metrics)
        for line in self.rows.strip().splitlines():
            category, *numbers = line.split()
            if len(numbers) != width:
                raise ValueError(f"{self.key}: row {category!r} has {len(numbers)} values, expected {width}")
            for k, number in enumerate(numbers):
                metric, model = self.metrics[k // len(self.models)], self.models[k % len(self.models)]
                out[metric][model][category] = float(number)
        return out

    @property
    def categories(self) -> list[str]:
        """The table's categories, without ``mean``."""
        first = self.values[self.metrics[0]][self.models[0]]
        return [c for c in first if c != "mean"]


PAPER_TABLES: dict[str, PaperTable] = {t.key: t for t in (
    PaperTable(
        "table-2", "Table 2: seen categories, 1 view", views=1, seen=True,
        models=("occnet", "3d43d"), metrics=("iou", "chamfer_l1", "normal_consistency"),
        rows="""
        airplane    0.591 0.571 0.134 0.096 0.845 0.825
        bench       0.492 0.502 0.150 0.112 0.814 0.809
        cabinet     0.750 0.761 0.153 0.119 0.884 0.886
        car         0.746 0.741 0.149 0.122 0.852 0.844
        chair       0.530 0.564 0.206 0.193 0.829 0.832
        display     0.518 0.548 0.258 0.166 0.857 0.883
        lamp        0.400 0.453 0.368 0.561 0.751 0.766
        loudspeaker 0.677 0.729 0.266 0.229 0.848 0.868
        rifle       0.480 0.529 0.143 0.248 0.783 0.798
        sofa        0.693 0.718 0.181 0.125 0.867 0.875
        table       0.542 0.574 0.182 0.146 0.860 0.864
        telephone   0.746 0.740 0.127 0.107 0.939 0.935
        vessel      0.547 0.588 0.201 0.175 0.797 0.799
        mean        0.593 0.621 0.194 0.184 0.840 0.845
        """),
    PaperTable(
        "table-3", "Table 3: seen categories, 5 random views", views=5, seen=True,
        models=("occnet", "3d43d"), metrics=("iou", "chamfer_l1", "normal_consistency", "fscore"),
        rows="""
        airplane    0.600 0.736 0.096 0.021 0.853 0.899 0.735 0.841
        bench       0.547 0.663 0.176 0.027 0.834 0.881 0.691 0.789
        cabinet     0.770 0.831 0.125 0.073 0.893 0.925 0.853 0.898
        car         0.759 0.797 0.109 0.090 0.861 0.873 0.852 0.878
        chair       0.568 0.716 0.187 0.063 0.846 0.911 0.704 0.824
        display     0.593 0.752 0.168 0.089 0.884 0.935 0.723 0.851
        lamp        0.415 0.625 1.083 0.256 0.764 0.858 0.546 0.752
        loudspeaker 0.699 0.807 0.360 0.143 0.856 0.912 0.801 0.883
        rifle       0.466 0.745 0.112 0.012 0.789 0.903 0.625 0.851
        sofa        0.731 0.809 0.171 0.054 0.886 0.927 0.831 0.886
        table       0.569 0.689 0.588 0.058 0.873 0.921 0.703 0.805
        telephone   0.785 0.861 0.103 0.017 0.948 0.971 0.866 0.922
        vessel      0.592 0.708 0.163 0.053 0.818 0.868 0.730 0.821
        mean        0.621 0.749 0.265 0.073 0.854 0.906 0.743 0.846
        """),
    PaperTable(
        "table-4-1v", "Table 4: unseen categories, 1 view", views=1, seen=False,
        models=("occnet", "occnet-v", "3d43d"), metrics=("iou", "chamfer_l1", "normal_consistency", "fscore"),
        rows="""
        bench       0.251 0.291 0.302 0.752 0.323 0.357 0.714 0.733 0.706 0.374 0.426 0.447
        cabinet     0.282 0.404 0.502 1.102 0.621 0.529 0.662 0.739 0.759 0.418 0.551 0.647
        display     0.117 0.162 0.243 3.213 1.836 1.389 0.546 0.612 0.638 0.197 0.260 0.364
        lamp        0.100 0.150 0.223 3.482 2.276 1.997 0.582 0.625 0.618 0.166 0.241 0.340
        loudspeaker 0.311 0.405 0.507 1.649 0.860 0.744 0.655 0.731 0.749 0.452 0.552 0.649
        rifle       0.155 0.150 0.236 2.465 2.206 0.707 0.539 0.527 0.588 0.255 0.252 0.3737
        sofa        0.493 0.552 0.559 0.915 0.399 0.421 0.761 0.799 0.784 0.625 0.688 0.699
        table       0.172 0.214 0.313 1.304 0.861 0.583 0.686 0.722 0.731 0.275 0.331 0.461
        telephone   0.052 0.155 0.271 1.673 1.062 0.996 0.654 0.682 0.700 0.096 0.256 0.403
        vessel      0.324 0.378 0.401 0.849 0.592 0.521 0.648 0.691 0.690 0.463 0.525 0.553
        mean        0.226 0.286 0.356 1.740 1.104 0.824 0.645 0.686 0.696 0.332 0.408 0.494
        """),
    PaperTable(
        "table-4-5v", "Table 4: unseen categories, 5 views", views=5, seen=False,
        models=("occnet", "occnet-v", "3d43d"), metrics=("iou", "chamfer_l1", "normal_consistency", "fscore"),
        rows="""
        bench       0.288 0.147 0.463 0.508 1.960 0.113 0.729 0.625 0.800 0.421 0.242 0.617
        cabinet     0.295 0.312 0.629 0.917 1.273 0.250 0.674 0.655 0.844 0.430 0.458 0.756
        display     0.120 0.127 0.409 2.868 3.179 0.428 0.560 0.534 0.770 0.200 0.213 0.558
        lamp        0.100 0.138 0.369 3.365 2.653 2.057 0.586 0.623 0.738 0.167 0.224 0.513
        loudspeaker 0.315 0.333 0.627 1.460 1.344 0.392 0.660 0.677 0.829 0.457 0.480 0.753
        rifle       0.180 0.095 0.498 1.866 2.610 0.115 0.567 0.444 0.760 0.290 0.169 0.655
        sofa        0.525 0.356 0.679 0.732 1.445 0.147 0.776 0.663 0.858 0.656 0.508 0.795
        table       0.186 0.177 0.455 1.122 1.771 0.255 0.694 0.700 0.827 0.295 0.285 0.609
        telephone   0.036 0.131 0.549 1.588 1.457 0.184 0.689 0.592 0.861 0.066 0.226 0.691
        vessel      0.347 0.256 0.521 0.683 1.524 0.145 0.661 0.603 0.776 0.489 0.390 0.669
        mean        0.239 0.207 0.520 1.511 1.922 0.409 0.660 0.612 0.806 0.347 0.319 0.662
        """),
    PaperTable(
        "table-5", "Table 5: ablation, unseen categories, 4 views (mean IoU only)", views=4, seen=False,
        models=("p", "p+c", "3d43d"), metrics=("iou",),
        rows="""
        mean        0.453 0.476 0.491
        """),
)}

#: what a study file may name: one cell each, or a whole table of the paper.
PAPER_TABLE_GROUPS: dict[str, tuple[str, ...]] = {
    **{key: (key,) for key in PAPER_TABLES},
    "table-4": ("table-4-1v", "table-4-5v"),
}


def resolve_paper_tables(names: tuple[str, ...] | list[str]) -> list[PaperTable]:
    """The :class:`PaperTable` cells a study names (``table-4`` is both its cells); InputError on an unknown name."""
    out: list[PaperTable] = []
    for name in names:
        if name not in PAPER_TABLE_GROUPS:
            raise InputError(f"unknown paper table {name!r} (choose from {', '.join(PAPER_TABLE_GROUPS)})")
        out += [PAPER_TABLES[k] for k in PAPER_TABLE_GROUPS[name] if PAPER_TABLES[k] not in out]
    return out


#: our models that stand for one of the paper's in some of its cells, from the model table
#: (``ModelSpec.protocol_of``): 3D43D-sv (3D43D trained on single views) is the paper's 3D43D at
#: one view, where the paper trained on single views (Table 2's caption). The 4-view-trained 3D43D
#: stays beside it, so a report shows both.
PAPER_COUNTERPARTS: dict[str, str] = {m.name: m.protocol_of for m in MODELS if m.protocol_of}


def paper_model(table: PaperTable, model: str) -> str | None:
    """The paper's model that ``model`` is compared with in ``table``: itself when the table has it,
    its :data:`PAPER_COUNTERPARTS` entry in a table with as many views as it trains on, else None."""
    if model in table.models:
        return model
    counterpart = PAPER_COUNTERPARTS.get(model)
    trained_views = dict(MODEL_SPECS[model].overrides).get("data.num_views") if counterpart else None
    return counterpart if table.views == trained_views and counterpart in table.models else None


def compared_models(table: PaperTable) -> tuple[str, ...]:
    """Our model ids a study can set beside ``table``: the table's own, then the counterparts."""
    return table.models + tuple(m for m in PAPER_COUNTERPARTS if m not in table.models and paper_model(table, m))


def paper_values(table: PaperTable, metric: str, model: str) -> dict[str, float]:
    """``{category: value}`` of one metric in raw units (as results.json), ``mean`` included, for one
    of :func:`compared_models` (a counterpart reads the paper's model it stands for)."""
    scale = TABLE_SCALES.get(metric, 1.0)
    paper = paper_model(table, model)
    if paper is None:
        raise KeyError(f"{table.key} has no value for model {model!r}")
    return {c: v / scale for c, v in table.values[metric][paper].items()}


# ---------------------------------------------------------------------------------------------
# A study's numbers beside the paper's
# ---------------------------------------------------------------------------------------------

#: how each metric is headed in the comparison tables.
METRIC_TITLES: dict[str, str] = {
    "iou": "IoU ↑", "chamfer_l1": f"Chamfer-L1 ↓ (×{CHAMFER_L1_TABLE_SCALE:g})",
    "normal_consistency": "NC ↑", "fscore": "F-score ↑",
}
#: the viewpoint regime of the paper's protocol (views drawn from all of an object's renders).
PAPER_REGIME = ALL_VIEWS


def _fmt(value: float | None, metric: str) -> str:
    if value is None or value != value:
        return "–"
    return f"{TABLE_SCALES.get(metric, 1.0) * value:.3f}"


def _ranking(means: dict[str, float]) -> str:
    order = sorted((m for m in means if means[m] == means[m]), key=lambda m: -means[m])
    return " > ".join(model_label(m) for m in order)


def covers_table(table: PaperTable, categories: list[str]) -> bool:
    """Whether ``categories`` are all of the table's (or the table has only its mean): then the
    paper's printed mean is the one to compare with."""
    return not table.categories or sorted(categories) == sorted(table.categories)


def study_means(records: list[dict], table: PaperTable, metrics: tuple[str, ...]
                ) -> tuple[list[str], dict[str, dict[str, dict[str, float]]], dict[str, dict[str, float]]]:
    """The study's side of one paper cell: ``(shared categories, {metric: {category: {model: mean}}},
    {metric: {model: mean over the shared categories}})``. The cell is ``table.views`` views of the
    ``all`` regime, seen or unseen objects as the table's; a model missing a shared category has no mean."""
    cell = Cell(table.views, PAPER_REGIME)
    per_category = {m: category_means(records, m, cell, table.seen) for m in metrics}
    shared = [c for c in sorted(per_category[metrics[0]]) if not table.categories or c in table.categories]
    means: dict[str, dict[str, float]] = {m: {} for m in metrics}
    for metric in metrics:
        for model in compared_models(table):
            values = [per_category[metric][c][model] for c in shared if model in per_category[metric].get(c, {})]
            if values and len(values) == len(shared):
                means[metric][model] = sum(values) / len(values)
    return shared, per_category, means


def comparison_lines(records: list[dict], table: PaperTable) -> list[str]:
    """Markdown lines: the study's means beside one paper cell, per-category IoU, and the model order.

    The study's cell is ``table.views`` views of the ``all`` regime, its seen or unseen objects as
    the table's. Means are over the categories both have (each category once, the paper's
    convention); the paper's printed mean is used where it covers exactly those categories.
    """
    shared, ours, our_means = study_means(records, table, table.metrics)
    models = [m for m in compared_models(table) if any(m in row for row in ours[table.metrics[0]].values())]
    title = f"### {table.title}"
    if not models:
        return [title, "", f"_this study has no {table.views}-view {'seen' if table.seen else 'unseen'} "
                           f"results of {', '.join(model_label(m) for m in table.models)}_", ""]
    per_category = bool(table.categories)

    def our_mean(metric: str, model: str) -> float:
        return our_means[metric].get(model, float("nan"))

    def paper_mean(metric: str, model: str) -> float:
        return paper_mean_over(table, metric, model, shared)

    scope = (f"mean over {len(shared)} categories" if covers_table(table, shared)
             else f"mean over the {len(shared)} categories both have (the paper's own mean covers {len(table.categories)})")
    lines = [title, "", f"Ours: this study on the procedural categories; paper: ShapeNet ({scope}).", "",
             "| model | " + " | ".join(f"{METRIC_TITLES[m]} ours | paper" for m in table.metrics) + " |",
             "|---|" + "---:|---:|" * len(table.metrics)]
    for model in models:
        lines.append(f"| {model_label(model)} | " + " | ".join(
            f"{_fmt(our_mean(m, model), m)} | {_fmt(paper_mean(m, model), m)}" for m in table.metrics) + " |")
    lines += ["", f"Order by mean IoU: ours {_ranking({m: our_mean('iou', m) for m in models})}; "
                  f"paper {_ranking({m: paper_mean('iou', m) for m in models if m in table.models})}.", ""]
    stand_ins = [m for m in models if m not in table.models]
    if stand_ins:
        lines += ["Beside the paper's " + ", ".join(
            f"{model_label(paper_model(table, m))} its row is our {model_label(m)}'s as well" for m in stand_ins)
            + ": trained on single views, as the paper's one-view models are (Table 2's caption).", ""]
    if per_category and len(shared) >= 3:
        lines += ["| category | " + " | ".join(f"IoU · {model_label(m)} ours | paper" for m in models) + " |",
                  "|---|" + "---:|---:|" * len(models)]
        for c in shared:
            lines.append(f"| {c} | " + " | ".join(
                f"{_fmt(ours['iou'][c].get(m), 'iou')} | {_fmt(paper_values(table, 'iou', m)[c], 'iou')}" for m in models) + " |")
        rhos = []
        for m in models:
            pairs = [(ours["iou"][c][m], paper_values(table, "iou", m)[c]) for c in shared if m in ours["iou"][c]]
            rho = spearman([a for a, _ in pairs], [b for _, b in pairs])
            rhos.append(f"{model_label(m)} {rho:.2f}" if rho == rho else f"{model_label(m)} –")
        lines += ["", "Spearman ρ between our and the paper's per-category IoU (1: the categories are as hard "
                      "for us as for the paper, in the same order): " + ", ".join(rhos) + ".", ""]
    return lines


def paper_section(records: list[dict], names: tuple[str, ...] | list[str]) -> list[str]:
    """The report section "Against the paper" for the paper tables a study names (none: no lines)."""
    tables = resolve_paper_tables(names)
    if not tables:
        return []
    lines = ["## Against the paper", "",
             "The paper's numbers (ShapeNet, 224² inputs, ResNet-50 U-Net, 2000 epochs) beside this study's. "
             "The paper does not state its F-score threshold (ours: 1% of the unit cube); its Chamfer-L1 is in "
             "OccNet's table unit, as ours.", ""]
    for table in tables:
        lines += comparison_lines(records, table)
    return lines


def paper_mean_over(table: PaperTable, metric: str, model: str, categories: list[str]) -> float:
    """The paper's mean over ``categories`` (raw units): its printed mean where they are all of the
    table's categories (or the table has only a mean), else the mean of those rows."""
    values = paper_values(table, metric, model)
    if covers_table(table, categories):
        return values["mean"]
    found = [values[c] for c in categories if c in values]
    return sum(found) / len(found) if found else float("nan")


def paper_mean(tables: list[PaperTable], metric: str, model: str, views: int, seen: bool) -> float | None:
    """The paper's printed mean of ``metric`` for ``model`` in the cell (views, seen), raw units; None if absent."""
    for table in tables:
        if table.views == views and table.seen == seen and metric in table.metrics and paper_model(table, model):
            return paper_mean_over(table, metric, model, table.categories)
    return None


def summary_lines(studies: list[tuple[str, dict]], metrics: tuple[str, ...] = ("iou", "fscore"),
                  paper_tables: tuple[str, ...] | None = None) -> list[str]:
    """One markdown table of several studies against the paper (the README's): per study, paper
    cell and model, our mean and the paper's. ``studies``: (label, results.json contents) pairs;
    each study's own ``paper_tables`` say which cells it has (``paper_tables``: the same ones for
    every study instead). A cell or model the study lacks is left out; means are over the
    categories both have, as in :func:`comparison_lines`."""
    lines = ["| study | paper cell | model | " + " | ".join(f"{METRIC_TITLES[m]} ours | paper" for m in metrics) + " |",
             "|---|---|---|" + "---:|---:|" * len(metrics)]
    for label, results in studies:
        records = results["records"]
        names = results.get("config", {}).get("paper_tables", ()) if paper_tables is None else paper_tables
        for table in resolve_paper_tables(names):
            shared, _, ours = study_means(records, table, metrics)
            for model in compared_models(table):
                row = []
                for metric in metrics:
                    mine = ours[metric].get(model)
                    theirs = paper_mean_over(table, metric, model, shared) if metric in table.metrics else None
                    row += [_fmt(mine, metric), _fmt(theirs, metric)]
                if row[0] != "–":
                    lines.append(f"| {label} | {table.title.split(':')[0]}, {table.views} view{'s' * (table.views > 1)}, "
                                 f"{'seen' if table.seen else 'unseen'} | {model_label(model)} | " + " | ".join(row) + " |")
    return lines
