"""Paired model differences and their bootstrap intervals, on records with known numbers."""

from __future__ import annotations

import numpy as np
import pytest

from core.errors import InputError
from recon.records import Cell
from pipelines import differences, records
from pipelines.differences import compared_pairs, paired_difference

CELL = Cell(4, "all")


def _records(per_model: dict[str, dict[str, list[float]]], seen: bool = False, views: int = 4) -> list[dict]:
    """``{model: {category: [iou of object 0, 1, ...]}}`` -> results.json records."""
    return [
        {"model": model, "category": category, "object": f"{category}-{k}", "seen": seen,
         "views": views, "viewpoints": "all", "iou": value, "failed": False}
        for model, by_category in per_model.items()
        for category, values in by_category.items()
        for k, value in enumerate(values)
    ]


def test_constant_difference_has_a_zero_width_interval():
    recs = _records({"p": {"bench": [0.1, 0.3, 0.2], "lamp": [0.4, 0.0]},
                     "p+c": {"bench": [0.15, 0.35, 0.25], "lamp": [0.45, 0.05]}})
    d = paired_difference(recs, "p+c", "p", CELL, seen=False)
    assert d.interval.value == pytest.approx(0.05)
    assert d.interval.low == pytest.approx(0.05) and d.interval.high == pytest.approx(0.05)
    assert d.interval.resolved and d.interval.objects == 5 and d.interval.categories == 2


def test_delta_is_the_difference_of_the_report_means():
    rng = np.random.default_rng(3)
    data = {m: {c: list(rng.uniform(0, 1, size=n)) for c, n in (("bench", 4), ("sofa", 7), ("lamp", 2))}
            for m in ("p", "3d43d")}
    recs = _records(data)
    means = records.headline(recs, seen=False)["4 views, all viewpoints"]
    d = paired_difference(recs, "3d43d", "p", CELL, seen=False)
    assert d.interval.value == pytest.approx(means["3d43d"] - means["p"])
    assert d.interval.low <= d.interval.value <= d.interval.high


def test_interval_matches_the_standard_error_of_a_mean():
    # one category of 400 objects: the bootstrap's 95% interval ~ ±1.96 σ/√n of the per-object differences.
    rng = np.random.default_rng(0)
    base = rng.uniform(0.2, 0.6, size=400)
    diffs = rng.normal(0.02, 0.1, size=400)
    recs = _records({"p": {"sofa": list(base)}, "p+c": {"sofa": list(base + diffs)}})
    d = paired_difference(recs, "p+c", "p", CELL, seen=False, resamples=4000)
    half = 1.96 * diffs.std(ddof=1) / np.sqrt(len(diffs))
    assert (d.interval.high - d.interval.low) / 2 == pytest.approx(half, rel=0.1)
    assert d.interval.value == pytest.approx(diffs.mean())


def test_noise_around_zero_is_not_resolved_and_the_draw_is_seeded():
    rng = np.random.default_rng(1)
    a = rng.uniform(0.2, 0.6, size=30)
    recs = _records({"p": {"sofa": list(a)}, "p+c": {"sofa": list(a + rng.normal(0.0, 0.1, size=30) - 0.0)}})
    d = paired_difference(recs, "p+c", "p", CELL, seen=False)
    assert d.interval.low < 0 < d.interval.high and not d.interval.resolved
    assert paired_difference(recs, "p+c", "p", CELL, seen=False) == d


def test_only_objects_both_models_evaluated_count():
    recs = _records({"p": {"sofa": [0.2, 0.4, 0.9]}, "p+c": {"sofa": [0.3, 0.5]}})
    d = paired_difference(recs, "p+c", "p", CELL, seen=False)
    assert d.interval.objects == 2 and d.interval.value == pytest.approx(0.1)
    assert paired_difference(recs, "p+c", "p", Cell(1, "all"), seen=False) is None
    assert paired_difference(recs, "p+c", "p", CELL, seen=True) is None


def test_bad_inputs_say_what_is_wrong():
    recs = _records({"p": {"sofa": [0.2]}, "p+c": {"sofa": [0.3]}})
    with pytest.raises(InputError, match="no records of model 'occnet'"):
        paired_difference(recs, "occnet", "p", CELL)
    with pytest.raises(InputError, match="level"):
        paired_difference(recs, "p+c", "p", CELL, level=1.5)
    with pytest.raises(InputError, match="resamples"):
        paired_difference(recs, "p+c", "p", CELL, resamples=0)


def test_pairs_follow_the_paper_order_and_refinements_their_base():
    assert compared_pairs({"3d43d", "p", "p+c"}) == [("p+c", "p"), ("3d43d", "p+c")]
    assert compared_pairs({"3d43d", "occnet", "3d43d+refine-sil"}) == [
        ("3d43d", "occnet"), ("3d43d+refine-sil", "3d43d")]
    assert compared_pairs({"3d43d"}) == []
    # the single-view-trained 3D43D: against the 4-view one (training views) and OccNet (Table 2)
    assert compared_pairs({"3d43d", "3d43d-sv", "occnet"}) == [
        ("3d43d", "occnet"), ("3d43d-sv", "3d43d"), ("3d43d-sv", "occnet")]
    assert compared_pairs({"3d43d-sv", "occnet"}) == [("3d43d-sv", "occnet")]


def test_section_lists_each_pair_per_cell_and_kind():
    recs = _records({"p": {"sofa": [0.2, 0.3]}, "3d43d": {"sofa": [0.5, 0.6]}}, seen=False)
    recs += _records({"p": {"car": [0.2, 0.3]}, "3d43d": {"car": [0.2, 0.3]}}, seen=True, views=1)
    lines = differences.differences_section(recs)
    rows = [line for line in lines if line.startswith("| seen") or line.startswith("| unseen")]
    assert rows == [
        "| unseen | 4 views, all viewpoints | 3D43D − P | +0.300 | [+0.300, +0.300] | 2 | yes |",
        "| seen | 1 view, all viewpoints | 3D43D − P | +0.000 | [+0.000, +0.000] | 2 | no |",
    ]
    assert differences.differences_section(_records({"p": {"sofa": [0.2]}})) == []


def test_mean_interval_is_the_report_mean_with_its_bootstrap():
    rng = np.random.default_rng(5)
    data = {"3d43d": {c: list(rng.uniform(0, 1, size=n)) for c, n in (("bench", 5), ("sofa", 9), ("lamp", 3))}}
    recs = _records(data)
    m = differences.mean_interval(recs, "3d43d", CELL, seen=False)
    assert m.value == pytest.approx(records.headline(recs, seen=False)["4 views, all viewpoints"]["3d43d"])
    assert m.low < m.value < m.high and (m.objects, m.categories) == (17, 3)
    # a constant model has no spread; a cell it was not evaluated in has no interval
    flat = differences.mean_interval(_records({"p": {"sofa": [0.3, 0.3], "lamp": [0.5]}}), "p", CELL, seen=False)
    assert (flat.value, flat.low, flat.high) == pytest.approx((0.4, 0.4, 0.4))
    assert differences.mean_interval(recs, "3d43d", Cell(1, "all"), seen=False) is None
    with pytest.raises(InputError, match="level"):
        differences.mean_interval(recs, "3d43d", CELL, level=0.0)


def test_mean_interval_matches_the_standard_error_of_a_mean():
    rng = np.random.default_rng(2)
    values = rng.normal(0.4, 0.15, size=400)
    m = differences.mean_interval(_records({"p": {"sofa": list(values)}}), "p", CELL, resamples=4000)
    half = 1.96 * values.std(ddof=1) / np.sqrt(len(values))
    assert (m.high - m.low) / 2 == pytest.approx(half, rel=0.1)


def _regime_records():
    recs = []
    for regime, shift in (("elevation:15:40", 0.0), ("elevation:50:75", -0.1), ("within:45", 0.02)):
        for r in _records({"3d43d": {"sofa": [0.5, 0.6, 0.4], "lamp": [0.3, 0.2]}}):
            recs.append({**r, "viewpoints": regime, "iou": r["iou"] + shift})
    return recs


def test_regimes_are_compared_with_the_first_on_the_same_objects():
    found = differences.regime_differences(_regime_records(), ["elevation:15:40", "elevation:50:75", "within:45"])
    assert [(d.regime, d.reference) for d in found] == [
        ("elevation:50:75", "elevation:15:40"), ("within:45", "elevation:15:40")]
    above, narrow = found[0].interval, found[1].interval
    assert above.value == pytest.approx(-0.1) and above.low == pytest.approx(-0.1) and above.resolved
    assert narrow.value == pytest.approx(0.02) and (narrow.objects, narrow.categories) == (5, 2)
    # the reference is the study's first regime, not the alphabetical first
    other = differences.regime_differences(_regime_records(), ["within:45", "elevation:15:40", "elevation:50:75"])
    assert other[0].reference == "within:45" and other[0].interval.value == pytest.approx(-0.02)


def test_no_regime_section_with_one_regime():
    assert differences.regime_section(_records({"p": {"sofa": [0.2]}})) == []
    lines = differences.regime_section(_regime_records(), ["elevation:15:40", "elevation:50:75", "within:45"])
    assert "| unseen | 3D43D | 4 | `elevation:50:75` | -0.100 | [-0.100, -0.100] | 5 | yes |" in lines


def test_a_section_warns_when_few_objects_per_category_make_the_interval_too_narrow():
    few = _records({"p": {"sofa": [0.2, 0.3]}, "3d43d": {"sofa": [0.5, 0.7]}})
    assert any("2 object(s) per category" in line for line in differences.differences_section(few))
    many = _records({"p": {"sofa": [0.2] * 8}, "3d43d": {"sofa": [0.5] * 8}})
    assert not any("too narrow" in line for line in differences.differences_section(many))


def test_pooled_records_average_each_object_over_runs():
    run_a = _records({"p": {"bench": [0.2, 0.4], "lamp": [0.1]}, "p+c": {"bench": [0.3, 0.5], "lamp": [0.3]}})
    run_b = _records({"p": {"bench": [0.4, 0.0], "lamp": [0.3]}, "p+c": {"bench": [0.5, 0.3], "lamp": [0.1]}})
    pooled = differences.pooled_records([run_a, run_b])
    by_key = {(r["model"], r["object"]): r["iou"] for r in pooled}
    assert by_key[("p", "bench-0")] == pytest.approx(0.3) and by_key[("p+c", "lamp-0")] == pytest.approx(0.2)
    assert all(r["runs"] == 2 for r in pooled)
    # the pooled difference is the mean of the runs' differences (same objects in both)
    d = {i: paired_difference(recs, "p+c", "p", CELL, seen=False).interval.value
         for i, recs in enumerate((run_a, run_b, pooled))}
    assert d[2] == pytest.approx((d[0] + d[1]) / 2)


def test_pooled_records_keep_only_objects_every_run_has():
    run_a = _records({"p": {"bench": [0.2, 0.4]}})
    run_b = _records({"p": {"bench": [0.6]}})
    pooled = differences.pooled_records([run_a, run_b])
    assert [(r["object"], r["iou"]) for r in pooled] == [("bench-0", pytest.approx(0.4))]
    with pytest.raises(InputError, match="share no object"):
        differences.pooled_records([run_a, _records({"p": {"lamp": [0.1]}})])
    with pytest.raises(InputError, match="no runs"):
        differences.pooled_records([])


def test_without_categories_drops_them_and_names_unknown_ones():
    recs = _records({"p": {"bench": [0.2], "loudspeaker": [0.9]}, "p+c": {"bench": [0.2], "loudspeaker": [0.5]}})
    kept = differences.without_categories(recs, ["loudspeaker"])
    assert {r["category"] for r in kept} == {"bench"}
    assert paired_difference(kept, "p+c", "p", CELL, seen=False).interval.value == pytest.approx(0.0)
    with pytest.raises(InputError, match="'chair'.*have bench, loudspeaker"):
        differences.without_categories(recs, ["chair"])
