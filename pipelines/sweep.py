"""One factor at a time: a sweep runs a base study once per variant and tabulates the headline.

A sweep file (TOML, ``studies/gap.toml``) names a base study and the variants, each a set of
dotted overrides of that study (the first variant is the baseline the others are compared with,
unless a variant names an earlier one as its start: ``against = "res-96"``)::

    name = "gap"
    study = "unseen-categories.toml"       # relative to this file
    set = { models = ["3d43d", "occnet"] }  # applied to every variant

    [[variants]]
    name = "baseline"

    [[variants]]
    name = "res-96"
    factor = "input resolution"
    set = { "dataset.render.width" = 96, "dataset.render.height" = 96, train = { "data.image_size" = 96 } }

Each variant is an ordinary study named ``<sweep>-<variant>`` (its own folder, report and cache
entries: data sets and trained runs are shared with every other study of the same config), run one
after another; a finished variant (a report in ``<out>/<sweep>-<variant>/`` made from exactly
today's inputs: the same stage ids) is never recomputed, even when the cached stages behind it
are gone, so an interrupted sweep resumes where it stopped, committed variant reports stand for
themselves, and a variant whose settings changed runs again.  After each variant the sweep writes
``<out>/<sweep>/report.md`` and ``results.json``: per variant and model, mean unseen IoU and
F-score per view count, the difference from the baseline, the wall time of each training, and
the machine, code and date each variant ran with.  ``3d43d sweep FILE --report-only --out DIR``
rebuilds that table from the finished variants under ``DIR`` (say ``docs/results``) alone.
"""

from __future__ import annotations

import datetime as _dt
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.atomic import write_json, write_text
from core.configs import from_dict, load_toml, merge_tables
from core.errors import InputError
from pipelines.differences import paired_interval
from pipelines.paper import paper_mean, resolve_paper_tables
from pipelines.provenance import machine_line
from pipelines.records import category_means, cell_values, cells, load_results, model_label, ordered_models
from pipelines.study import STALE, plan_study, results_match_plan, run_study
from pipelines.study_config import StudyConfig, check_name, load_study
from recon.records import ALL_VIEWS, Cell

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SweepVariant:
    """One variant: the base study with some settings changed."""

    name: str
    """Short name (folder suffix), e.g. ``res-96``."""
    factor: str = "baseline"
    """The factor this variant changes (rows of one factor are grouped in the report)."""
    description: str = ""
    """What changed, in words (shown in the report)."""
    set: dict[str, Any] = field(default_factory=dict)
    """Dotted overrides of the base study (dict values of ``train`` / ``eval_dataset`` merge with the common ``set``)."""
    against: str = ""
    """An earlier variant this one changes one factor of (empty: the baseline, the first variant):
    it starts from that variant's settings (its own ``set`` on top of theirs), and the report's
    differences for it are from that variant. Lets a sweep go on from another starting point (say
    the preset a factor changed) without retraining what it already has."""
    noise_variants: tuple[str, ...] = ()
    """For a variant that others are measured ``against``: the variants that repeat it with other
    seeds (each measured against it), the yardstick of their differences as the sweep's own
    ``noise_variants`` are the baseline's."""

    def __post_init__(self) -> None:
        check_name(self.name, "variant name")  # a part of its study's folder name


@dataclass(frozen=True)
class SweepConfig:
    """A sweep: a base study and its variants."""

    name: str = "sweep"
    """Name of the sweep (its folder under --out, and the prefix of every variant's study)."""
    description: str = ""
    """One line saying what the sweep asks."""
    study: str = ""
    """Base study file, relative to the sweep file."""
    set: dict[str, Any] = field(default_factory=dict)
    """Dotted overrides of the base study applied to every variant."""
    variants: tuple[SweepVariant, ...] = ()
    """The variants; the first is the baseline."""
    noise_variants: tuple[str, ...] = ()
    """Variants that repeat the baseline with other seeds (empty: none). Each one's difference from
    the baseline is a sample of run-to-run noise; the report sets in italics every other
    difference from the baseline no larger than the largest of them (same model and column). A
    variant that others are measured ``against`` names its own repeats in its own
    ``noise_variants``."""

    def __post_init__(self) -> None:
        check_name(self.name)  # its report's folder under --out, and the prefix of its studies' names

    def reference(self, variant: SweepVariant) -> str:
        """The name of the variant ``variant`` is compared with ("" for the baseline itself)."""
        first = self.variants[0].name
        return "" if variant.name == first else (variant.against or first)

    def noise_of(self, reference: str) -> tuple[str, ...]:
        """The seed repeats of the variant named ``reference`` (empty when it has none)."""
        if reference == self.variants[0].name:
            return self.noise_variants
        return next((v.noise_variants for v in self.variants if v.name == reference), ())

    def seed_repeats(self) -> set[str]:
        """The names of every variant that is some reference's seed repeat."""
        return {repeat for v in self.variants for repeat in self.noise_of(v.name)}


def _check_references(cfg: SweepConfig, path: Path) -> None:
    """``against`` names an earlier variant; every ``noise_variants`` entry is measured against its owner."""
    names = [v.name for v in cfg.variants]
    for i, variant in enumerate(cfg.variants):
        if variant.against and variant.against not in names[:i]:
            raise InputError(f"variant {variant.name!r}: against = {variant.against!r} must name an earlier "
                             f"variant (choose from {', '.join(names[:i]) or 'none'})", path)
    owners = [(cfg.variants[0], cfg.noise_variants)] + [(v, v.noise_variants) for v in cfg.variants[1:]]
    if cfg.variants[0].noise_variants:
        raise InputError(f"the baseline's seed repeats are the sweep's own noise_variants, not variant "
                         f"{names[0]!r}'s", path)
    for owner, repeats in owners:
        measured = [v.name for v in cfg.variants if cfg.reference(v) == owner.name]
        for repeat in repeats:
            if repeat not in measured:
                whose = "the baseline" if owner is cfg.variants[0] else f"variant {owner.name!r}"
                raise InputError(f"noise_variants entry {repeat!r} of {whose} must name a variant measured "
                                 f"against it (choose from {', '.join(measured) or 'none'})", path)


def load_sweep(path: str | Path) -> tuple[SweepConfig, dict[str, StudyConfig]]:
    """Read a sweep file and the study of every variant (all checked before any work)."""
    path = Path(path)
    try:
        cfg = from_dict(SweepConfig, load_toml(path))
    except InputError as exc:
        raise InputError(exc.message, path) from None
    if not cfg.study:
        raise InputError("a sweep needs study = \"<base study file>\"", path)
    if (path.parent / cfg.study).resolve() == path.resolve():
        raise InputError(f"study = {cfg.study!r} names this sweep file itself: it must name the base study's file", path)
    if not cfg.variants:
        raise InputError("a sweep needs at least one [[variants]] table", path)
    names = [v.name for v in cfg.variants]
    if len(set(names)) != len(names) or not all(names):
        raise InputError(f"variant names must be non-empty and distinct, got {names}", path)
    _check_references(cfg, path)
    base = (path.parent / cfg.study).resolve()
    studies, settings = {}, {}
    for variant in cfg.variants:
        start = settings[variant.against] if variant.against else cfg.set  # its reference's settings
        settings[variant.name] = merge_tables(start, variant.set)  # train / eval_dataset tables merge key by key
        overrides = {**settings[variant.name], "name": f"{cfg.name}-{variant.name}"}
        try:
            studies[variant.name] = load_study(base, overrides)
            plan_study(studies[variant.name], Path("."), Path("."))  # training configs resolve (no disk access)
        except InputError as exc:
            raise InputError(f"variant {variant.name!r}: {exc.message}", path) from None
    return cfg, studies


# --------------------------------------------------------------------------------------------
# The sweep report
# --------------------------------------------------------------------------------------------


def variant_summary(results: dict[str, Any]) -> dict[str, Any]:
    """Mean unseen IoU / F-score per model and view count of one study's results, its stage
    times, the machine, code and date it ran with, and each unseen test object's IoU (``objects``:
    model → cell → ``"category/object"`` → IoU, for :func:`reference_differences`)."""
    provenance = results.get("provenance", {})
    out: dict[str, Any] = {"metrics": {}, "stages": provenance.get("stages", []),
                           "ran": {"machine": provenance.get("machine"), "commit": provenance.get("commit"),
                                   "generated": results.get("generated")}}
    records = results["records"]
    for metric in ("iou", "fscore"):
        for cell in cells(records):
            table = category_means(records, metric, cell, False)
            key = cell.metric_key(metric)
            for model in ordered_models({m for t in table.values() for m in t}):
                values = [t[model] for t in table.values() if model in t]
                out["metrics"].setdefault(model, {})[key] = sum(values) / len(values)
    objects: dict[str, dict[str, dict[str, float]]] = {}  # model → IoU cell → "category/object" → IoU
    for cell in cells(records):
        for r, value in cell_values(records, "iou", cell, False):
            objects.setdefault(r["model"], {}).setdefault(cell.metric_key("iou"), {})[
                f"{r['category']}/{r['object']}"] = value
    out["objects"] = objects
    return out


def reference_differences(cfg: SweepConfig, summaries: dict[str, dict[str, Any]], seed: int = 0) -> list[dict[str, Any]]:
    """Every variant's IoU minus its reference's (the baseline's, or the variant it is
    ``against``), per model and cell, paired over the unseen test objects both evaluated, with the
    95% stratified bootstrap interval of :func:`pipelines.differences.paired_interval` (it covers
    the choice of test objects, not training noise: that is what the noise variants' rows measure)."""
    rows = []
    for variant in cfg.variants[1:]:
        against = cfg.reference(variant)
        base = summaries.get(against, {}).get("objects", {})
        objects = summaries.get(variant.name, {}).get("objects", {})
        for model in (m for m in objects if m in base):
            for key in (k for k in objects[model] if k in base[model]):
                a, b = ({tuple(name.split("/", 1)): v for name, v in side[model][key].items()}
                        for side in (objects, base))
                found = paired_interval(a, b, seed=seed)
                if found is not None:
                    rows.append({"variant": variant.name, "against": against, "model": model, "cell": key,
                                 "interval": found})
    return rows


def differences_table(cfg: SweepConfig, summaries: dict[str, dict[str, Any]]) -> str:
    """Markdown lines of :func:`reference_differences` (empty without a reference to pair with)."""
    rows = reference_differences(cfg, summaries)
    if not rows:
        return ""
    lines = ["| variant | model | cell | Δ IoU | 95% interval | objects | resolved |",
             "|---|---|---|---:|---|---:|---|"]
    for row in rows:
        i = row["interval"]
        lines.append(f"| {_variant_cell(cfg, row['variant'])} | {model_label(row['model'])} | {row['cell'].removeprefix('iou@')} | "
                     f"{i.value:+.3f} | [{i.low:+.3f}, {i.high:+.3f}] | {i.objects} | {'yes' if i.resolved else 'no'} |")
    return "\n".join(lines)


def _variant_cell(cfg: SweepConfig, name: str) -> str:
    """The variant's name in backticks, followed by ``vs`` and its reference when that is not the baseline."""
    variant = next(v for v in cfg.variants if v.name == name)
    against = cfg.reference(variant)
    return f"`{name}`" + (f" vs `{against}`" if against and against != cfg.variants[0].name else "")


def _fmt(value: float | None, baseline: float | None = None) -> str:
    if value is None or value != value:
        return "—"
    if baseline is None or baseline != baseline:
        return f"{value:.3f}"
    return f"{value:.3f} ({value - baseline:+.3f})"


def sweep_table(cfg: SweepConfig, summaries: dict[str, dict[str, Any]], paper_tables: tuple[str, ...] = ()) -> str:
    """Markdown: one row per variant, per model mean unseen IoU and F-score per cell (Δ from its
    reference: the baseline or the variant it is ``against``; in italics when no larger than the
    largest of the reference's own seed repeats');
    a last row with the paper's means where ``paper_tables`` (the base study's) have the cell."""
    models = ordered_models({m for s in summaries.values() for m in s["metrics"]})
    keys = sorted({k for s in summaries.values() for m in s["metrics"].values() for k in m},
                  key=lambda k: (not k.startswith("iou"), k))
    repeats = cfg.seed_repeats()

    def within_noise(noises: list[dict[str, Any]], m: str, k: str, value: float | None, ref: float | None) -> bool:
        repeats = [r for r in (n["metrics"].get(m, {}).get(k) for n in noises) if r is not None]
        return None not in (value, ref) and bool(repeats) and abs(value - ref) <= max(abs(r - ref) for r in repeats)

    names = {"iou": "IoU", "fscore": "F@1%"}
    header = ["factor", "variant"] + [f"{model_label(m)} {names[k.split('@')[0]]} {k.split('@')[1]}"
                                      for m in models for k in keys]
    lines = ["| " + " | ".join(header) + " | train min |", "|" + "---|" * 2 + "---:|" * (len(header) - 1)]
    for variant in cfg.variants:
        summary = summaries.get(variant.name)
        against = cfg.reference(variant)
        base = summaries.get(against) if against else None
        noises = [summaries[n] for n in cfg.noise_of(against) if n in summaries] if against else []
        cells = [variant.factor, _variant_cell(cfg, variant.name)]
        if summary is None:
            cells += ["not run yet"] * (len(header) - 2) + [""]
        else:
            for m in models:
                for k in keys:
                    ref = None if base is None else base["metrics"].get(m, {}).get(k)
                    value = summary["metrics"].get(m, {}).get(k)
                    text = _fmt(value, ref)
                    if variant.name not in repeats and within_noise(noises, m, k, value, ref):
                        text = f"*{text}*"
                    cells.append(text)
            minutes = [f"{s['name']} {s['seconds'] / 60:.0f}" for s in summary["stages"] if s["kind"] == "train"]
            cells.append(", ".join(minutes))
        lines.append("| " + " | ".join(cells) + " |")
    tables = resolve_paper_tables(paper_tables)
    if tables:
        cells_of = {k: Cell.from_metric_key(k) for k in keys}
        values = [paper_mean(tables, metric, m, cell.views, seen=False) if cell.viewpoints == ALL_VIEWS else None
                  for m in models for metric, cell in (cells_of[k] for k in keys)]
        lines.append("| paper | ShapeNet, 224², ResNet-50, 2000 epochs | " + " | ".join(_fmt(v) for v in values) + " | |")
    return "\n".join(lines)


def _differences_section(cfg: SweepConfig, summaries: dict[str, dict[str, Any]]) -> str:
    table = differences_table(cfg, summaries)
    if not table:
        return ""
    repeats = _repeats_list(cfg)
    return ("## Differences from the baseline\n\nEach variant's mean unseen IoU minus the baseline's "
            "(or, for a row that says *vs*, that variant's), "
            "paired over the test objects both evaluated (mean of per-category means), with a 95% "
            "bootstrap interval that draws each category's objects again. *resolved*: the interval "
            "excludes zero. It covers the choice of test objects only; one training's own noise comes "
            f"on top{f' (the {repeats} rows measure it)' if repeats else ''}.\n\n"
            f"{table}\n\n")


def _repeats_list(cfg: SweepConfig) -> str:
    """Every seed repeat of the sweep in backticks, comma-separated, in file order."""
    repeats = cfg.seed_repeats()
    return ", ".join(f"`{v.name}`" for v in cfg.variants if v.name in repeats)


def _ran_line(summary: dict[str, Any] | None) -> str:
    """``; ran 2026-12-15 on 2 CPU cores (...), no GPU; code 1c76ce5`` for a finished variant."""
    ran = (summary or {}).get("ran") or {}
    if not ran.get("machine"):
        return ""
    when = (ran.get("generated") or "")[:10]
    where = machine_line({**ran["machine"], "commit": ran.get("commit") or "unknown"}).removeprefix("Machine: ")
    return f"; ran {when} on {where}" if when else f"; ran on {where}"


def _noise_paragraph(cfg: SweepConfig) -> str:
    """Which variant repeats which with another seed, and what the italics mean."""
    pairs = [(cfg.noise_of(v.name), v.name) for v in cfg.variants if cfg.noise_of(v.name)]
    if not pairs:
        return ""
    said = "; ".join(" and ".join(f"`{r}`" for r in repeats) + (" repeat " if len(repeats) > 1 else " repeats ")
                     + ("the baseline" if ref == cfg.variants[0].name else f"`{ref}`")
                     for repeats, ref in pairs)
    return (f"{said} with another seed: each such difference is one sample of training noise, and every "
            "other difference from the same reference no larger than the largest of them (same model and "
            "column) is in *italics*.\n\n")


def write_sweep_report(cfg: SweepConfig, folder: Path, summaries: dict[str, dict[str, Any]],
                       errors: dict[str, str], command: str, paper_tables: tuple[str, ...] = ()) -> Path:
    """``folder/report.md`` and ``folder/results.json`` of the variants done so far; ``paper_tables``:
    the base study's, for a row of the paper's numbers."""
    described = "\n".join(f"* `{v.name}` ({v.factor}"
                          + (f", against `{v.against}`" if v.against and v.against != cfg.variants[0].name else "")
                          + f"): {v.description or 'as the base study'}"
                          + (f" — `{v.set}`" if v.set else "") + _ran_line(summaries.get(v.name))
                          for v in cfg.variants)
    failed = "".join(f"\n* `{name}` failed: {error}" for name, error in errors.items())
    text = (f"# Sweep `{cfg.name}`\n\n{cfg.description}\n\n"
            f"Command: `{command}`. This report: {machine_line()}. Written "
            f"{_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')}; "
            f"{len(summaries)} of {len(cfg.variants)} variants done.\n\n"
            f"Base study `{cfg.study}`; every number is the mean over the unseen categories of the "
            "per-category means (as the study reports); in brackets the difference from the baseline "
            f"`{cfg.variants[0].name}` (in a row that says *vs*, from the variant named there). Each variant's full report is in its study folder; the machine, "
            "code and date each variant ran with are listed under Variants.\n\n"
            + _noise_paragraph(cfg)
            + f"{sweep_table(cfg, summaries, paper_tables)}\n\n" + _differences_section(cfg, summaries)
            + f"## Variants\n\n{described}{failed}\n")
    write_json(folder / "results.json", {"sweep": cfg.name, "variants": summaries, "errors": errors})
    write_text(folder / "report.md", text)
    return folder / "report.md"


def finished_variants(plans: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The summary of every variant whose folder holds a finished report (no re-run under way)
    made from exactly its plan's inputs (:func:`pipelines.study.results_match_plan`)."""
    summaries = {}
    for name, plan in plans.items():
        if (plan.folder / "results.json").is_file() and not (plan.folder / STALE).exists():
            results = load_results(plan.folder)
            if results_match_plan(results, plan):
                summaries[name] = variant_summary(results)
    return summaries


def run_sweep(
    cfg: SweepConfig, studies: dict[str, StudyConfig], out: Path, cache: Path, only: tuple[str, ...] = (),
    workers: int = 2, progress: bool = True, command: str = "", report_only: bool = False,
) -> dict[str, Any]:
    """Run the variants (``only``: a subset, by name) one after another; a failing variant is
    reported and the next one runs.  ``report_only``: run nothing, only write the report of the
    variants already finished under ``out``.  Returns ``{"summaries", "errors", "report"}``."""
    unknown = [name for name in only if name not in studies]
    if unknown:
        raise InputError(f"--only names unknown variants {unknown} (choose from {', '.join(studies)})")
    plans = {name: plan_study(study, out, cache) for name, study in studies.items()}  # every plan checked first
    folder = Path(out) / cfg.name
    paper = studies[cfg.variants[0].name].paper_tables if cfg.variants else ()
    summaries = finished_variants(plans)
    errors: dict[str, str] = {}
    to_run = [] if report_only else [n for n in plans if n not in summaries and (not only or n in only)]
    for name in to_run:
        log.info("sweep %s: variant %s (%d of %d)", cfg.name, name, list(plans).index(name) + 1, len(plans))
        try:
            summaries[name] = variant_summary(run_study(plans[name], workers=workers, progress=progress,
                                                        command=command))
        except InputError as exc:
            errors[name] = str(exc)
            log.error("variant %s failed: %s", name, exc)
        write_sweep_report(cfg, folder, {n: summaries[n] for n in plans if n in summaries}, errors, command, paper)
    report = write_sweep_report(cfg, folder, {n: summaries[n] for n in plans if n in summaries}, errors, command, paper)
    return {"summaries": summaries, "errors": errors, "report": report}
