"""The dataclass config machinery: docstrings, strict loading, presets, CLI flags, ids."""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass, field
from typing import Literal

import pytest

from core import configs
from core.atomic import atomic_dir, atomic_path, remove_stale_temporaries, write_json
from core.errors import InputError


@dataclass
class Inner:
    lr: float = 1e-4
    """Learning rate of Adam."""
    steps: int = 10
    """Optimizer steps."""


@dataclass
class Outer:
    name: str = "x"
    """A name."""
    kind: Literal["a", "b"] = "a"
    """Which kind."""
    views: tuple[int, ...] = (1, 5)
    """View counts."""
    flag: bool = False
    """A switch."""
    inner: Inner = field(default_factory=Inner)
    """Nested settings."""


def test_field_docs_are_read_from_source():
    docs = configs.field_docs(Outer)
    assert docs["kind"] == "Which kind."
    assert configs.field_docs(Inner)["lr"] == "Learning rate of Adam."


def test_from_dict_nested_and_coerced():
    cfg = configs.from_dict(Outer, {"views": [2, 3], "inner": {"steps": "20"}})
    assert cfg.views == (2, 3) and cfg.inner.steps == 20 and cfg.inner.lr == 1e-4


@pytest.mark.parametrize(
    "data, message",
    [
        ({"inner": {"stpes": 3}}, "unknown config key 'inner.stpes' (did you mean 'steps'?)"),
        ({"kind": "c"}, "kind must be one of 'a', 'b'"),
        ({"inner": {"steps": 2.5}}, "inner.steps must be an integer"),
        ({"flag": "maybe"}, "flag must be true or false"),
    ],
)
def test_from_dict_rejects_bad_input(data, message):
    with pytest.raises(InputError, match=re.escape(message)):
        configs.from_dict(Outer, data)


def test_apply_overrides_dotted_and_nested_do_not_mutate():
    base = Outer()
    a = configs.apply_overrides(base, {"inner.lr": 1e-3, "views": "1,2,3"})
    b = configs.apply_overrides(base, {"inner": {"lr": 1e-3}, "views": [1, 2, 3]})
    assert a == b and a.inner.lr == 1e-3 and a.views == (1, 2, 3)
    assert base.inner.lr == 1e-4
    with pytest.raises(InputError, match="unknown config key"):
        configs.apply_overrides(base, {"inner.nope": 1})


def test_cli_flags_generated_with_help():
    parser = argparse.ArgumentParser()
    configs.add_arguments(parser, Outer)
    assert "Learning rate of Adam." in parser.format_help()
    args = parser.parse_args(["--inner.lr", "0.5", "--kind", "b", "--flag"])
    assert configs.overrides_from_args(args) == {"inner.lr": 0.5, "kind": "b", "flag": True}
    with pytest.raises(SystemExit):
        parser.parse_args(["--kind", "z"])


def test_config_id_depends_on_content_only():
    assert configs.config_id(Outer()) == configs.config_id(Outer())
    assert configs.config_id(Outer()) != configs.config_id(configs.apply_overrides(Outer(), {"inner.steps": 11}))


def test_load_toml_errors(tmp_path):
    with pytest.raises(InputError, match="no such config file"):
        configs.load_toml(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("a = [")
    with pytest.raises(InputError, match="not valid TOML"):
        configs.load_toml(bad)


def test_atomic_path_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.json"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []
    write_json(target, {"a": 1})
    assert target.read_text().strip().startswith("{")


def test_atomic_dir_replaces_whole_and_stale_cleanup(tmp_path):
    target = tmp_path / "obj"
    with atomic_dir(target) as tmp:
        (tmp / "a.txt").write_text("1")
    assert (target / "a.txt").exists()
    with pytest.raises(RuntimeError):
        with atomic_dir(target) as tmp:
            (tmp / "b.txt").write_text("2")
            raise RuntimeError("killed")
    assert sorted(p.name for p in target.iterdir()) == ["a.txt"]
    (tmp_path / ".obj.123.tmp").mkdir()
    assert remove_stale_temporaries(tmp_path) == 1


@dataclass
class Ranged:
    band: tuple[float, float] = (0.0, 1.0)
    """A fixed-length pair."""


def test_fixed_length_tuple_is_coerced_elementwise():
    assert configs.from_dict(Ranged, {"band": [15, 40]}).band == (15.0, 40.0)
    with pytest.raises(InputError, match="must have 2 entries"):
        configs.from_dict(Ranged, {"band": [1, 2, 3]})


def test_atomic_writes_get_the_umask_mode_not_the_temporary_one(tmp_path):
    """mkstemp/mkdtemp make 0600/0700 temporaries; the renamed files and folders must be readable
    by others under the usual umask 022 (shared machines, clusters)."""
    import os
    import stat

    from core.atomic import atomic_dir, write_json, write_npz

    old = os.umask(0o022)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
        write_npz(tmp_path / "b.npz", x=[1, 2])
        with atomic_dir(tmp_path / "folder") as tmp:
            (tmp / "inner.txt").write_text("x")
        os.umask(0o077)
        write_json(tmp_path / "private.json", {})
    finally:
        os.umask(old)
    mode = lambda p: stat.S_IMODE((tmp_path / p).stat().st_mode)  # noqa: E731
    assert mode("a.json") == mode("b.npz") == 0o644
    assert mode("folder") == 0o755
    assert mode("private.json") == 0o600


def test_merge_tables_merges_at_every_depth_and_replaces_lists():
    from core.configs import merge_tables

    base = {"a": 1, "t": {"x": 1, "inner": {"p": 1, "q": 2}}, "l": [1, 2]}
    own = {"t": {"inner": {"q": 3}, "y": 2}, "l": [3], "b": 4}
    assert merge_tables(base, own) == {"a": 1, "t": {"x": 1, "y": 2, "inner": {"p": 1, "q": 3}}, "l": [3], "b": 4}
    assert base == {"a": 1, "t": {"x": 1, "inner": {"p": 1, "q": 2}}, "l": [1, 2]}  # neither input changed
    assert own == {"t": {"inner": {"q": 3}, "y": 2}, "l": [3], "b": 4}


def test_merge_overrides_layers_dotted_and_nested_later_wins():
    layers = ({"inner.lr": 1.0, "views": (1,)}, {"inner": {"steps": 3}}, {"inner.lr": 2.0, "name": "y"})
    merged = configs.merge_overrides(Outer, *layers)
    assert merged == {"inner": {"lr": 2.0, "steps": 3}, "views": (1,), "name": "y"}
    one_by_one = Outer()
    for layer in layers:
        one_by_one = configs.apply_overrides(one_by_one, layer)
    assert configs.apply_overrides(Outer(), merged) == one_by_one
    # unknown keys are left for apply_overrides to name, with its closest-key hint
    with pytest.raises(InputError, match=re.escape("unknown config key 'inner.stpes' (did you mean 'steps'?)")):
        configs.apply_overrides(Outer(), configs.merge_overrides(Outer, {"inner.stpes": 1}))


@dataclass(frozen=True)
class Checked:
    low: int = 0
    """Lower end."""
    high: int = 1
    """Upper end."""

    def __post_init__(self) -> None:
        configs.require(self.low < self.high, f"low must be below high, got {self.low} and {self.high}")


def test_a_config_checks_itself_however_it_is_made(tmp_path):
    with pytest.raises(InputError, match="low must be below high, got 2 and 1"):
        Checked(low=2)
    with pytest.raises(InputError, match="low must be below high"):
        configs.from_dict(Checked, {"low": 5})
    with pytest.raises(InputError, match="low must be below high"):
        configs.apply_overrides(Checked(), {"low": 1})
    # a layer that only makes sense with the next one is fine once the layers are merged
    assert configs.apply_overrides(Checked(), configs.merge_overrides(Checked, {"low": 5}, {"high": 9})) == Checked(5, 9)


@pytest.mark.parametrize("module, name, values, message", [
    ("render.viewpoints", "ViewpointConfig", {"count": 0}, "views.count must be >= 1"),
    ("render.viewpoints", "ViewpointConfig", {"kind": "poses"}, "needs views.poses_file"),
    ("render.renderer", "RenderSettings", {"spp": 0}, "spp must be >= 1"),
    ("render.renderer", "RenderConfig", {"fov_deg": 180.0}, "fov_deg must be in"),
    ("render.inverse.refine", "RefineConfig", {"iterations": -1}, "iterations must be >= 0"),
    ("render.inverse.refine", "PoseConfig", {"iterations_before": -1}, "iterations must be >= 0"),
    ("render.groundtruth", "GroundTruthConfig", {"n_uniform": 0}, "n_uniform"),
    ("recon.config", "DataConfig", {"num_views": 0}, "data.num_views must be >= 1"),
    ("recon.config", "TrainConfig", {"lr": 0.0}, "train.lr must be > 0"),
    ("recon.config", "ModelConfig", {"hidden_dim": 0}, "model widths"),
    ("pipelines.dataset", "DatasetConfig", {"splits": (0.5, 0.5, 0.5)}, "splits must be"),
    ("pipelines.study_config", "StudyConfig", {"models": ("3d43d", "3d43d")}, "models lists a model twice"),
])
def test_every_config_checks_its_values_on_construction(module, name, values, message):
    import importlib

    cls = getattr(importlib.import_module(module), name)
    cls()  # the defaults are valid
    with pytest.raises(InputError, match=re.escape(message)):
        cls(**values)
