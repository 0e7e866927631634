"""The paper's numbers (pipelines.paper) and the report section that sets them beside a study's."""

from __future__ import annotations

import json

import pytest

from core.errors import InputError
from pipelines import paper
from pipelines.cli import main
from pipelines.study_config import load_study
from recon.config import MODEL_NAMES

#: the only printed means of the paper that are not the mean of its own per-category rows (±0.0005):
#: misprints of the paper itself, kept as printed.
PAPER_MISPRINTED_MEANS = {("table-2", "iou", "3d43d"): 0.6168, ("table-3", "iou", "occnet"): 0.6226}


def test_transcription_means_match_the_rows():
    """A typo in a transcribed row shows up as a mean that no longer matches the paper's mean row."""
    checked = 0
    for table in paper.PAPER_TABLES.values():
        for metric in table.metrics:
            for model in table.models:
                values = table.values[metric][model]
                if not table.categories:
                    continue
                mean = sum(values[c] for c in table.categories) / len(table.categories)
                expected = PAPER_MISPRINTED_MEANS.get((table.key, metric, model), values["mean"])
                assert mean == pytest.approx(expected, abs=6e-4), (table.key, metric, model)
                checked += 1
    assert checked == 2 * 3 + 2 * 4 + 2 * 3 * 4


def test_tables_are_well_formed():
    for table in paper.PAPER_TABLES.values():
        assert set(table.models) <= set(MODEL_NAMES)
        assert "mean" in table.values[table.metrics[0]][table.models[0]]
    assert paper.PAPER_TABLES["table-4-5v"].values["iou"]["3d43d"]["mean"] == 0.520
    assert paper.PAPER_TABLES["table-5"].values["iou"] == {"p": {"mean": 0.453}, "p+c": {"mean": 0.476}, "3d43d": {"mean": 0.491}}
    assert len(paper.PAPER_TABLES["table-2"].categories) == 13 and len(paper.PAPER_TABLES["table-4-1v"].categories) == 10


def test_raw_units():
    """Chamfer-L1 is printed ×10 (OccNet's unit); results.json holds raw values."""
    raw = paper.paper_values(paper.PAPER_TABLES["table-4-5v"], "chamfer_l1", "3d43d")
    assert raw["mean"] == pytest.approx(0.0409)
    assert paper.paper_values(paper.PAPER_TABLES["table-4-5v"], "iou", "occnet")["sofa"] == 0.525


def test_resolve_groups_and_unknown_names():
    assert [t.key for t in paper.resolve_paper_tables(["table-4", "table-4-5v"])] == ["table-4-1v", "table-4-5v"]
    with pytest.raises(InputError, match="unknown paper table 'table-9'"):
        paper.resolve_paper_tables(["table-9"])


def _records(values: dict[str, dict[str, float]], views: int = 5, seen: bool = False) -> list[dict]:
    """Two objects per (model, category) whose mean IoU is ``values[model][category]``."""
    out = []
    for model, per_category in values.items():
        for category, value in per_category.items():
            for k, noise in enumerate((-0.01, 0.01)):
                out.append({"model": model, "category": category, "object": f"{category}-{k}", "seen": seen,
                            "views": views, "viewpoints": "all", "iou": value + noise, "chamfer_l1": 0.05,
                            "normal_consistency": 0.7, "fscore": 0.3, "failed": False})
    return out


def test_comparison_known_answer():
    table = paper.PAPER_TABLES["table-4-5v"]
    # ours = half the paper's IoU in every category: same order of categories, rho = 1.
    ours = {m: {c: 0.5 * v for c, v in paper.paper_values(table, "iou", m).items() if c != "mean"}
            for m in ("occnet", "3d43d")}
    lines = paper.comparison_lines(_records(ours), table)
    text = "\n".join(lines)
    assert "| 3D43D | 0.260 | 0.520 | 0.500 | 0.409 |" in text  # IoU ours | paper, Chamfer ×10 ours | paper
    assert "| OccNet | 0.120 | 0.239 |" in text
    assert "OccNet-v" not in text.split("Order")[0]  # a model the study lacks gets no row
    assert "Order by mean IoU: ours 3D43D > OccNet; paper 3D43D > OccNet." in text
    assert "3D43D 1.00" in text and "OccNet 1.00" in text
    assert "| sofa | 0.263 | 0.525 |" in text


def test_single_view_trained_model_stands_for_the_papers_at_one_view():
    table2, table3 = paper.PAPER_TABLES["table-2"], paper.PAPER_TABLES["table-3"]
    assert paper.compared_models(table2) == ("occnet", "3d43d", "3d43d-sv")
    assert paper.compared_models(table3) == ("occnet", "3d43d")  # 5 views: the paper trained on 4
    assert paper.paper_model(table3, "3d43d-sv") is None
    with pytest.raises(KeyError, match="3d43d-sv"):
        paper.paper_values(table3, "iou", "3d43d-sv")
    assert paper.paper_values(table2, "iou", "3d43d-sv") == paper.paper_values(table2, "iou", "3d43d")
    ours = {"occnet": {"car": 0.6, "sofa": 0.5, "lamp": 0.2}, "3d43d": {"car": 0.3, "sofa": 0.3, "lamp": 0.1},
            "3d43d-sv": {"car": 0.5, "sofa": 0.4, "lamp": 0.3}}
    text = "\n".join(paper.comparison_lines(_records(ours, views=1, seen=True), table2))
    # both 3D43D rows against the paper's 3D43D (mean of car 0.741, sofa 0.718, lamp 0.453 = 0.637)
    assert "| 3D43D | 0.233 | 0.637 |" in text and "| 3D43D-sv | 0.400 | 0.637 |" in text
    assert "Order by mean IoU: ours OccNet > 3D43D-sv > 3D43D; paper 3D43D > OccNet." in text
    assert "3D43D its row is our 3D43D-sv's as well" in text
    summary = "\n".join(paper.summary_lines([("seen", {"records": _records(ours, views=1, seen=True)})],
                                            paper_tables=("table-2",)))
    assert "| seen | Table 2, 1 view, seen | 3D43D-sv | 0.400 | 0.637 |" in summary


def test_comparison_over_shared_categories_only():
    table = paper.PAPER_TABLES["table-4-1v"]
    lines = paper.comparison_lines(_records({"3d43d": {"sofa": 0.4, "lamp": 0.2}}, views=1), table)
    text = "\n".join(lines)
    # the paper's mean over sofa and lamp (0.559, 0.223), not its printed mean over ten
    assert "the 2 categories both have" in text and "| 3D43D | 0.300 | 0.391 |" in text
    assert "Spearman" not in text  # too few categories for a rank correlation


def test_comparison_without_the_cell():
    lines = paper.comparison_lines(_records({"3d43d": {"sofa": 0.4}}, views=1), paper.PAPER_TABLES["table-3"])
    assert "no 5-view seen results" in "\n".join(lines)


def test_report_section_from_study_config_and_cli(tmp_path, capsys):
    records = _records({"p": {"sofa": 0.30}, "p+c": {"sofa": 0.35}, "3d43d": {"sofa": 0.40}}, views=4)
    results = {"study": "toy", "runs": {"p": {}, "p+c": {}, "3d43d": {}}, "config": {"paper_tables": ["table-5"]},
               "records": records}
    (tmp_path / "results.json").write_text(json.dumps(results))
    assert main(["report", str(tmp_path)]) == 0
    md = (tmp_path / "report.md").read_text()
    assert "## Against the paper" in md and "| P+C | 0.350 | 0.476 |" in md
    assert "ours 3D43D > P+C > P; paper 3D43D > P+C > P" in md
    assert main(["report", str(tmp_path), "--paper", ""]) == 0  # an empty list turns the section off
    assert "Against the paper" not in (tmp_path / "report.md").read_text()
    assert main(["report", str(tmp_path), "--paper", "table-7"]) == 2
    assert "unknown paper table 'table-7'" in capsys.readouterr().err


def test_study_files_name_known_tables(tmp_path):
    import tomllib
    from pathlib import Path

    studies = Path(__file__).resolve().parents[1] / "studies"
    files = [p for p in studies.glob("*.toml") if "variants" not in tomllib.loads(p.read_text())]  # sweeps aside
    assert {"gap", "ablation-seeds"}.isdisjoint(p.stem for p in files)
    named = {p.stem: load_study(p).paper_tables for p in files}
    assert named["unseen-categories"] == ("table-4",) and named["ablation"] == ("table-5",)
    assert named["seen-categories"] == ("table-2", "table-3")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\npaper_tables = ["table-8"]\n')
    with pytest.raises(InputError, match="unknown paper table"):
        load_study(bad)


def test_summary_of_several_studies(tmp_path, capsys):
    ablation = {"config": {"paper_tables": ["table-5"]},
                "records": _records({"p": {"sofa": 0.30}, "3d43d": {"sofa": 0.40}}, views=4)}
    unseen = {"config": {"paper_tables": ["table-4"]}, "records": _records({"3d43d": {"sofa": 0.5, "lamp": 0.3}})}
    lines = paper.summary_lines([("ablation", ablation), ("unseen", unseen)])
    assert lines[2:] == [
        "| ablation | Table 5, 4 views, unseen | P | 0.300 | 0.453 | 0.300 | – |",
        "| ablation | Table 5, 4 views, unseen | 3D43D | 0.400 | 0.491 | 0.300 | – |",
        # only the 5-view cell exists; the paper's mean is over the same two categories (sofa, lamp)
        "| unseen | Table 4, 5 views, unseen | 3D43D | 0.400 | 0.524 | 0.300 | 0.654 |",
    ]
    assert paper.summary_lines([("unseen", unseen)], paper_tables=())[2:] == []
    for name, results in (("a", ablation), ("u", unseen)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps({**results, "runs": {}}))
    assert main(["report", str(tmp_path / "a"), str(tmp_path / "u"), "--summary"]) == 0
    out = capsys.readouterr().out
    assert "| a | Table 5, 4 views, unseen | P+C" not in out and "| u | Table 4, 5 views, unseen | 3D43D |" in out
    assert not (tmp_path / "a" / "report.md").exists()  # --summary rebuilds nothing
    assert main(["report", str(tmp_path / "a"), str(tmp_path / "u")]) == 2
    assert "one STUDY_DIR at a time" in capsys.readouterr().err
