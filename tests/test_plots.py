"""Report plots: which files, what they plot, and how refinement variants are drawn."""

from __future__ import annotations

import pytest

from pipelines import plots, records


def _records(views=(1, 5)):
    return [
        {"model": model, "category": category, "object": f"{category}-{k}", "seen": category == "car",
         "views": n, "viewpoints": "all", "iou": 0.2 + 0.1 * k + 0.05 * n, "fscore": 0.1, "failed": False}
        for model in ("occnet", "3d43d", "3d43d+refine-sil")
        for category in ("car", "lamp")
        for n in views
        for k in range(3)
    ]


def test_one_file_per_regime_and_metric_and_a_bar_chart_per_cell(tmp_path):
    found = plots.write_plots(_records(), tmp_path)
    names = sorted(path.name for _, path in found)
    assert names == ["fscore_vs_views_all.png", "iou_per_category_1v_all.png",
                     "iou_per_category_5v_all.png", "iou_vs_views_all.png"]
    assert all(path.stat().st_size > 1000 for _, path in found)
    assert not list(tmp_path.glob("plots/*.tmp*"))


def test_no_curve_from_a_single_view_count(tmp_path):
    path = tmp_path / "curve.png"
    assert plots.plot_metric_vs_views(_records(views=(4,)), "iou", path) is False
    assert not path.exists()


def test_the_curve_plots_the_report_mean_with_its_interval(tmp_path, monkeypatch):
    drawn = []
    real = plots.mean_interval

    def recorded(*args, **kwargs):
        drawn.append(real(*args, **kwargs))
        return drawn[-1]

    monkeypatch.setattr(plots, "mean_interval", recorded)
    recs = _records()
    plots.plot_metric_vs_views(recs, "iou", tmp_path / "curve.png")
    means = records.headline([r for r in recs if not r["seen"]], seen=False)
    assert any(m.value == pytest.approx(means["5 views, all viewpoints"]["3d43d"]) for m in drawn)
    assert all(m.low <= m.value <= m.high for m in drawn)
    assert len(drawn) == 3 * 2 * 2  # models x view counts x (seen, unseen)


def test_a_refinement_variant_shares_its_base_colour_and_is_dashed():
    styles = plots._line_styles(["occnet", "3d43d", "3d43d+refine-sil", "3d43d+refine-sil+depth"])
    assert styles["3d43d+refine-sil"]["color"] == styles["3d43d"]["color"] != styles["occnet"]["color"]
    assert [styles[m]["linestyle"] for m in ("3d43d", "3d43d+refine-sil", "3d43d+refine-sil+depth")] == ["-", "--", ":"]
