"""Report tables and files from a synthetic results.json with known numbers."""

from __future__ import annotations

import json
import math

import pytest

from pipelines import records, report
from pipelines.cli import main
from core.errors import InputError
from recon.records import Cell


def _records():
    recs = []
    # two categories, two models, 1 and 5 views; values chosen so means are known exactly.
    for model, base in (("occnet", 0.2), ("3d43d", 0.4)):
        for category, seen, shift in (("chair", True, 0.2), ("lamp", False, 0.0)):
            for views in (1, 5):
                for k, noise in enumerate((-0.05, 0.05)):
                    recs.append({
                        "model": model, "category": category, "object": f"{category}-{k}", "seen": seen,
                        "views": views, "viewpoints": "all",
                        "iou": base + shift + 0.1 * (views == 5) + noise,
                        "chamfer_l1": 1.0 - base, "normal_consistency": 0.7, "fscore": base,
                        "failed": False,
                    })
    return recs


@pytest.fixture
def study_dir(tmp_path):
    results = {"study": "toy", "runs": {"occnet": {}, "3d43d": {}}, "dataset": {"id": "abc"}, "records": _records()}
    (tmp_path / "results.json").write_text(json.dumps(results))
    return tmp_path


def test_category_means_known_values():
    table = records.category_means(_records(), "iou", Cell(5))
    assert table["chair"]["3d43d"] == pytest.approx(0.4 + 0.2 + 0.1)
    assert table["lamp"]["occnet"] == pytest.approx(0.2 + 0.1)


def test_paper_table_layout_and_bold_best():
    text = report.paper_table(_records(), Cell(1), seen=False)
    lines = text.strip().splitlines()
    assert lines[0].startswith("| category | IoU ↑ · OccNet | IoU ↑ · 3D43D | Chamfer-L1 ↓ (×10")
    assert lines[2].startswith("| lamp | 0.200 | **0.400** | 8.000 | **6.000** |")
    # lower Chamfer is better, shown in OccNet's unit (x10): 3D43D's 0.6 -> 6.000 is bold.
    assert lines[-1].startswith("| **mean** | 0.200 | **0.400** | 8.000 | **6.000** |")


def test_headline_mean_over_categories():
    h = records.headline(_records(), seen=None)
    assert h["1 view, all viewpoints"]["3d43d"] == pytest.approx(((0.6) + (0.4)) / 2)
    assert math.isclose(h["5 views, all viewpoints"]["occnet"], ((0.5) + (0.3)) / 2)


def test_build_report_holds_the_numbers(study_dir):
    paths = report.build_report(study_dir)
    md = paths["md"].read_text()
    assert "0.700" in md and "Unseen categories, 5 views" in md
    html = paths["html"].read_text()
    assert "<table>" in html and "data:image/png;base64," in html
    assert (study_dir / "plots" / "iou_vs_views_all.png").stat().st_size > 1000


def test_report_cli(study_dir, capsys):
    assert main(["report", str(study_dir)]) == 0
    out = capsys.readouterr().out
    assert "report:" in out and "3D43D" in out


def test_report_missing_results(tmp_path, capsys):
    with pytest.raises(InputError):
        records.load_results(tmp_path)
    assert main(["report", str(tmp_path)]) == 2
    assert "no results.json" in capsys.readouterr().err


def test_seen_vs_unseen_section_known_values():
    lines = report.generalization_section(_records())
    assert "| input | OccNet | 3D43D |" in lines
    # 3D43D, 1 view: chair (seen) 0.6, lamp (unseen) 0.4 -> 67% kept; OccNet 5 views 0.5 / 0.3 -> 60%
    assert "| 1 view, all viewpoints | 0.400 / 0.200 (50%) | 0.600 / 0.400 (67%) |" in lines
    assert "| 5 views, all viewpoints | 0.500 / 0.300 (60%) | 0.700 / 0.500 (71%) |" in lines
    assert report.generalization_section([r for r in _records() if not r["seen"]]) == []


def test_time_per_object_section_gives_medians_per_model_and_cell():
    recs = _records()
    for k, r in enumerate(recs):
        r.update(predict_s=float(k % 2 + 1), metrics_s=0.5)  # 1 or 2 s: median 1.5 over the 4 objects
    refined = [{**r, "model": "3d43d+refine-sil", "refine_s": 20.0 + 20.0 * (r["object"].endswith("1"))}
               for r in recs if r["model"] == "3d43d"]
    failed = [{**recs[0], "object": "chair-9", "failed": True, "predict_s": 0.0, "metrics_s": 0.0}]
    lines = report.timing_section(recs + refined + failed)  # a failed object's zero seconds are left out
    assert "| 1 view, all viewpoints | 3D43D | 4 | 1.5 | 0.5 | — |" in lines
    assert "| 1 view, all viewpoints | 3D43D + refine (sil) | 4 | 1.5 | 0.5 | 30.0 |" in lines
    assert report.timing_section(_records()) == []


def test_reprojection_section_gives_pose_errors_as_given_and_after_pose_refinement():
    nan = float("nan")
    base = {"views": 5, "viewpoints": "all+noise:3:0.01", "category": "lamp", "seen": False, "failed": False,
            "iou": 0.2, "fscore": 0.1, "reproj_iou": 0.6, "pose_error_deg": 2.4, "centre_error": 0.008,
            "pose_error_px": 3.5, "pose_error_after_deg": nan, "centre_error_after": nan, "pose_error_px_after": nan}  # records hold NaN where a row has no value
    rows = []
    for k in range(3):
        scores = {"iou": 0.2 + 0.1 * k, "reproj_iou": 0.6 + 0.1 * k}
        rows.append({**base, **scores, "model": "3d43d", "object": f"lamp-{k}"})
        rows.append({**base, **scores, "model": "3d43d+refine-sil+depth", "object": f"lamp-{k}", "refine_accepted": True})
        rows.append({**base, **scores, "model": "3d43d+refine-sil+depth+poses", "object": f"lamp-{k}", "refine_accepted": True,
                     "pose_error_after_deg": 1.0 + k, "centre_error_after": 0.01 * (k + 1), "pose_error_px_after": 0.5 * k})
    lines = "\n".join(report.reprojection_section(rows))
    assert "| 3D43D | RGB only | 3 | 0.300 | 0.100 | 0.700 | 1.00 |" in lines  # what each row sees, then its numbers
    assert "| — | 2.40 | 0.80 | 3.50 |" in lines  # as given
    assert "| RGB + exact masks + exact depth, poses corrected | 3 |" in lines
    assert "| 3/3 | 2.40 | 0.80 | 3.50 |" in lines  # silhouettes + depth keeps the given cameras
    assert "| 3/3 | 2.00 | 2.00 | 0.50 |" in lines  # after pose refinement: means of 1, 2, 3 deg, 1, 2, 3 %, 0, 0.5, 1 px


def test_report_differences_cli_pools_studies_and_drops_categories(study_dir, tmp_path, capsys):
    other = tmp_path / "seed-1"
    other.mkdir()
    records = _records()
    for r in records:
        r["iou"] += 0.1 if r["model"] == "3d43d" else 0.0
    (other / "results.json").write_text(json.dumps({"study": "toy", "runs": {}, "records": records}))
    assert main(["report", "--differences", "--without", "chair", str(study_dir), str(other)]) == 0
    out = capsys.readouterr().out
    # lamp only (unseen): 3D43D − OccNet is 0.2 in the first study, 0.3 in the second, 0.25 pooled
    assert "without chair" in out and "each object's mean over the 2 studies" in out
    assert "| unseen | 1 view, all viewpoints | 3D43D − OccNet | +0.200 |" in out
    assert "| unseen | 1 view, all viewpoints | 3D43D − OccNet | +0.300 |" in out
    assert "| unseen | 1 view, all viewpoints | 3D43D − OccNet | +0.250 |" in out
    assert "| seen |" not in out


def test_report_differences_cli_bad_inputs(study_dir, capsys):
    assert main(["report", "--differences", "--without", "sofa", str(study_dir)]) == 2
    err = capsys.readouterr().err
    assert "results.json" in err and "'sofa'" in err
    assert main(["report", "--differences", "--metric", "nope", str(study_dir)]) == 2
    assert "no record has the metric 'nope'" in capsys.readouterr().err
    assert main(["report", "--without", "lamp", str(study_dir)]) == 2
    assert "go with --differences" in capsys.readouterr().err


def test_report_modes_do_not_combine(study_dir, capsys):
    """--summary and --differences are two modes; options of one are refused with the other."""
    with pytest.raises(SystemExit) as exit_info:
        main(["report", "--summary", "--differences", str(study_dir)])
    assert exit_info.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert main(["report", "--summary", "--without", "lamp", str(study_dir)]) == 2
    assert "go with --differences" in capsys.readouterr().err
    assert main(["report", "--differences", "--paper", "table-4", str(study_dir)]) == 2
    assert "--paper goes with --summary" in capsys.readouterr().err


def test_terminal_table_marks_a_cell_without_rows_with_a_dash():
    """A refinement of 5-view predictions only: its 1-view cell is "—", not "nan"."""
    from pipelines.cli_report import headline_text

    text = headline_text({"1 view": {"3d43d": 0.1}, "5 views": {"3d43d": 0.4, "3d43d+refine-sil": 0.45}})
    one_view = text.splitlines()[1]
    assert "nan" not in text and one_view.rstrip().endswith("—") and "0.100" in one_view
    assert "0.450" in text.splitlines()[2]
