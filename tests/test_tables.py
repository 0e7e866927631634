"""The shared paper-style table formatter."""

from __future__ import annotations

import math

from recon.tables import METRIC_GROUPS, paper_table


def test_scaling_bold_and_class_mean():
    values = {
        "iou": {"a": {"x": 0.5, "y": 0.7}, "b": {"x": 0.6, "y": 0.4}},
        "chamfer_l1": {"a": {"x": 0.02, "y": 0.04}, "b": {"x": 0.03, "y": 0.01}},
        "normal_consistency": {"a": {"x": 0.8, "y": 0.9}, "b": {"x": math.nan, "y": 0.7}},
    }
    text = paper_table(values, [("x", "cat-x"), ("y", "cat-y")], [("a", "A"), ("b", "B")], METRIC_GROUPS)
    lines = text.strip().splitlines()
    assert len(lines) == 2 + 2 + 1
    # Chamfer ×10, lower is bold; NaN shown as a dash and not bold-compared.
    assert lines[2] == "| cat-x | 0.500 | **0.600** | **0.200** | 0.300 | 0.800 | – |"
    assert lines[3] == "| cat-y | **0.700** | 0.400 | 0.400 | **0.100** | **0.900** | 0.700 |"
    # class mean: categories count once; B's normal consistency has a NaN category -> nan mean.
    assert lines[4] == "| **mean** | **0.600** | 0.500 | 0.300 | **0.200** | 0.850 | – |"
