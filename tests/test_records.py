"""The evaluation record (recon/records.py): cells and their string forms, run labels, the typed
row and its CSV / JSON forms (the columns and order objects.csv and the cache had as plain dicts)."""

from __future__ import annotations

import csv
import io
import json
import math
from types import SimpleNamespace

import pytest

from pipelines import records as study_records
from pipelines.report import build_report
from recon.evaluate import EvaluationConfig, failed_rows
from recon.metrics import WORST_DISTANCE, MetricsConfig
from recon.records import (ALL_VIEWS, Cell, EvaluationRow, Status, base_label, read_regime, refined_label, refines,
                           split_label)
from recon.tables import read_csv_rows, rows_to_csv

REGIMES = ["all", "elevation:15:40", "within:45", "elevation:15:40+within:45", "all+noise:3:0.01"]


@pytest.mark.parametrize("regime", REGIMES)
@pytest.mark.parametrize("views", [1, 5, 12])
def test_cell_string_forms_round_trip(views, regime):
    cell = Cell(views, regime)
    assert Cell.from_name(cell.name) == cell
    assert ":" not in cell.name and "/" not in cell.name  # a file name
    assert Cell.from_metric_key(cell.metric_key("iou")) == ("iou", cell)


def test_cell_forms_are_those_of_the_committed_files():
    assert Cell(5).name == "5v-all" and Cell(1, "elevation:15:40").name == "1v-elevation_15_40"  # study stage names
    assert Cell(5).summary_key == "5-views/all"  # summary.json
    assert Cell(5).metric_key("iou") == "iou@5v"  # a sweep's results.json
    assert Cell(1, "within:45").metric_key("fscore") == "fscore@1v/within:45"
    assert Cell(1).label == "1 view, all viewpoints" and Cell(5, "within:45").label == "5 views, within:45 viewpoints"
    with pytest.raises(ValueError, match="not a cell name"):
        Cell.from_name("5views-all")


def test_old_default_regime_reads_as_all():
    assert read_regime("default") == read_regime(None) == read_regime("") == ALL_VIEWS == "all"
    assert read_regime("within:45") == "within:45"
    assert Cell.of({"views": "5", "viewpoints": "default"}) == Cell.of({"views": 5}) == Cell(5, "all")


def test_old_default_records_rebuild_the_same_report(tmp_path):
    """A results.json of older code ('default' regime, or none) gives the report of the same records with 'all'."""
    def records(regime):
        out = []
        for model, base in (("occnet", 0.2), ("3d43d", 0.4)):
            for k in range(3):
                rec = {"model": model, "category": "lamp", "object": f"lamp-{k}", "seen": False, "views": 2,
                       "iou": base + 0.01 * k, "chamfer_l1": 0.5, "normal_consistency": 0.7, "fscore": base,
                       "failed": False}
                if regime is not None:
                    rec["viewpoints"] = regime
                out.append(rec)
        return out

    texts = []
    for name, regime in (("new", "all"), ("old", "default"), ("older", None)):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "results.json").write_text(json.dumps({"study": "s", "runs": {"occnet": {}, "3d43d": {}},
                                                         "records": records(regime)}))
        build_report(folder)
        texts.append((folder / "report.md").read_text())
        assert sorted(p.name for p in (folder / "plots").iterdir()) == ["iou_per_category_2v_all.png"]
    assert texts[0] == texts[1] == texts[2]
    assert "Unseen categories, 2 views, all viewpoints" in texts[0]


def test_run_labels_of_refinement_variants():
    assert refined_label("3D43D", "sil+depth") == "3D43D+refine-sil+depth"
    assert split_label("3D43D+refine-sil+depth") == ("3D43D", "sil+depth") and split_label("3D43D") == ("3D43D", "")
    assert base_label("3d43d+refine-sil") == base_label("3d43d") == "3d43d"
    assert refines("3d43d+refine-sil", "3d43d") and not refines("3d43d", "3d43d") and not refines("p+c", "p")
    assert study_records.model_label("3d43d+refine-sil") == "3D43D + refine (sil)"


def test_status_is_an_enum_of_the_csv_words():
    assert [s.value for s in Status] == ["ok", "empty", "failed"]
    assert Status("empty") is Status.EMPTY
    with pytest.raises(ValueError):
        EvaluationRow.from_dict({**_BASE, "status": "broken"})


# Rows as the evaluation wrote them when they were dicts, column for column and in that order.
_IDENTITY = {"run": "3D43D", "category": "chair", "model_id": "chair-00003", "views": 2, "viewpoints": "all+noise:3:0.01",
             "view_ids": "4 0", "status": "ok", "reason": ""}
_POSE = {"pose_error_deg": 2.5, "centre_error": 0.011, "pose_error_px": 1.75}
_METRICS = {"iou": 0.61, "chamfer_l1": 0.031, "chamfer_l2": 0.002, "accuracy": 0.03, "completeness": 0.032,
            "normal_consistency": 0.81, "fscore@0.01": 0.4, "fscore@0.015": 0.55, "fscore@0.02": 0.66, "fscore": 0.4}
_TAIL = {"faces": 812, "queries": 4913, "predict_s": 0.8123, "metrics_s": 0.2501}
_REPROJ = {"reproj_iou": 0.9, "reproj_depth": float("nan")}
_BASE = {**_IDENTITY, **_POSE, **_METRICS, **_TAIL, **_REPROJ}
_REFINED = {**_BASE, "run": "3D43D+refine-sil+poses", "refine_accepted": True, "refine_reason": "score improved",
            "refine_s": 3.25, "pose_error_after_deg": 1.5, "centre_error_after": 0.007, "pose_error_px_after": 1.0,
            "faces": 790, "iou": 0.63}
_PLAIN = {**_IDENTITY, "viewpoints": "all", **_METRICS, **_TAIL}  # no noise, no reprojection


def _same(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
                                      for x, y in zip(a.values(), b.values()))


@pytest.mark.parametrize("old", [_BASE, _REFINED, _PLAIN], ids=["noisy-scored", "refined", "plain"])
def test_a_rows_json_form_is_the_dict_it_was(old):
    row = EvaluationRow.from_dict(old)
    assert _same(row.to_dict(), old)
    assert _same(EvaluationRow.from_dict(json.loads(json.dumps(row.to_dict()))).to_dict(), old)  # the cache


def test_typed_fields_of_a_refined_row():
    row = EvaluationRow.from_dict(_REFINED)
    assert row.cell == Cell(2, "all+noise:3:0.01") and row.view_ids == (4, 0) and row.status is Status.OK
    assert row.variant == "sil+poses" and row.refine.accepted and row.refine.seconds == 3.25
    assert row.pose_given.rotation_deg == 2.5 and row.pose_refined.rotation_deg == 1.5
    assert row.metrics.iou == 0.63 and row.metrics.fscore == {0.01: 0.4, 0.015: 0.55, 0.02: 0.66}
    assert row.value("fscore@0.015") == 0.55 and math.isnan(row.value("nothing"))


def _old_csv(rows: list[dict]) -> str:
    """objects.csv as it was written from dict rows."""
    buffer = io.StringIO()
    fields = list(dict.fromkeys(k for r in rows for k in r))
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n", restval="")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def test_objects_csv_is_the_one_dict_rows_gave_and_reads_back(tmp_path):
    old = [_PLAIN, _BASE, _REFINED]  # later rows add columns: they go last, empty in earlier rows
    text = rows_to_csv([EvaluationRow.from_dict(r) for r in old])
    assert text == _old_csv(old)
    (tmp_path / "objects.csv").write_text(text)
    columns, rows = read_csv_rows(tmp_path / "objects.csv")
    assert columns == list(dict.fromkeys(k for r in old for k in r))
    assert rows_to_csv(rows) == text  # byte for byte after a round trip through the file
    assert rows[0].pose_given is None and rows[0].refine is None and not rows[0].is_scored


def test_failed_rows_are_the_worst_case_rows_they_were():
    config = EvaluationConfig(views=(1, 3), viewpoints=("all", "within:45"), metrics=MetricsConfig())
    record = SimpleNamespace(category="lamp", model_id="lamp-00001")
    rows = failed_rows("OccNet", record, config, "pointcloud.npz: non-finite points")
    assert [r.cell for r in rows] == [Cell(1, "all"), Cell(1, "within:45"), Cell(3, "all"), Cell(3, "within:45")]
    worst = {"iou": 0.0, "chamfer_l1": WORST_DISTANCE, "chamfer_l2": 3.0, "accuracy": WORST_DISTANCE,
             "completeness": WORST_DISTANCE, "normal_consistency": -1.0,
             "fscore@0.01": 0.0, "fscore@0.015": 0.0, "fscore@0.02": 0.0, "fscore": 0.0}
    assert rows[1].to_dict() == {"run": "OccNet", "category": "lamp", "model_id": "lamp-00001", "views": 1,
                                 "viewpoints": "within:45", "view_ids": "", "status": "failed",
                                 "reason": "pointcloud.npz: non-finite points", **worst,
                                 "faces": 0, "queries": 0, "predict_s": 0.0, "metrics_s": 0.0}
    assert list(rows[1].to_dict()) == list(_PLAIN)
