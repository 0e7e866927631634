"""Issue 40, outputs and settings: every command checks its outputs before any work (one line naming
the flag and the path), render refuses other settings into the same ``--out``, huge numbers are
bounded up front, names are one folder, a failed study re-run keeps the previous report."""

from __future__ import annotations

import errno
import json
import socket
import tempfile
from pathlib import Path

import pytest

from core.errors import InputError
from helpers_render import write_meshes
from pipelines.cli import main
from render import layout

SMALL = {"--width": "16", "--height": "16", "--spp": "1", "--views.count": "2"}
SMALL_ARGS = [w for item in SMALL.items() for w in item]
TINY_SET = ["--views", "2", "--res", "16", "--spp", "1", "--sampler", "sphere", "--ground_truth.n_uniform", "512",
            "--ground_truth.n_training", "512", "--ground_truth.n_pointcloud", "512", "--splits", "1,0,0"]


def _error(capsys, argv: list[str]) -> str:
    """The one-line error ``argv`` ends with (exit status 2)."""
    assert main(argv) == 2, argv
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# --- item 3: render into an --out rendered with other settings -------------------------------


def test_render_refuses_other_settings_into_the_same_out_naming_them(tmp_path, capsys):
    mesh = write_meshes(tmp_path / "in")["box"]
    out = tmp_path / "r"

    def argv(**changed: str) -> list[str]:
        flags = {**SMALL, **{f"--{k.replace('__', '.')}": v for k, v in changed.items()}}
        return ["render", str(mesh), "--out", str(out)] + [w for item in flags.items() for w in item]

    assert main(argv()) == 0
    capsys.readouterr()
    before = _tree(out)
    for changed, named in (({"views__count": "3"}, "views.count 2 -> 3"), ({"width": "24"}, "width 16 -> 24"),
                           ({"views__kind": "ring"}, 'views.kind "sphere" -> "ring"')):
        err = _error(capsys, argv(**changed))
        assert "holds another render" in err and named in err, err
    assert _tree(out) == before  # the old views are not kept as if they were the new ones: nothing written
    assert main(argv(threads="1")) == 0  # where it runs is no setting of the renders
    assert "skipped 1 (already done)" in capsys.readouterr().out
    assert json.loads((out / "render.json").read_text())["config"]["views"]["count"] == 2
