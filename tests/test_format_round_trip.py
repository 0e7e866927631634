"""Our cameras -> each writer (`3d43d render --formats`) -> each importer (`3d43d import`) -> our
cameras, equal to 1e-6 (issue 43). The normalization is pinned to the identity (centre 0, scale 1,
up +y): the written files are in the normalized frame already, so any difference is the formats'."""

import json
from pathlib import Path

import numpy as np
import pytest

from helpers_render import write_meshes
from pipelines.cli import main

IDENTITY = ["--center", "0,0,0", "--scale", "1", "--up", "0,1,0"]


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("round-trip")
    mesh = write_meshes(tmp / "in")["box"]
    assert main(["render", str(mesh), "--out", str(tmp / "render"), "--width", "40", "--height", "40", "--spp", "2",
                 "--views.count", "8", "--formats", "nerf-synthetic,nerfstudio,colmap"]) == 0
    return next((tmp / "render").glob("*/*/cameras.json")).parent


def cameras_by_image(object_folder: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{image file stem: (K, T)} of an object folder's cameras.json."""
    doc = json.loads((object_folder / "cameras.json").read_text())
    files = sorted((object_folder / "img").glob("*.png"))
    assert len(files) == len(doc["views"])
    return {f.stem: (np.array(v["K"]), np.array(v["T"])) for f, v in zip(files, doc["views"])}


def imported(kind: str, source: Path, out: Path, *extra: str) -> Path:
    assert main(["import", kind, str(source), "--out", str(out), *IDENTITY, *extra]) == 0
    return out


@pytest.mark.parametrize("kind", ["colmap", "nerfstudio", "nerf-synthetic"])
def test_cameras_survive_writer_then_importer(rendered, tmp_path, kind):
    if kind == "colmap":
        out = imported(kind, rendered / "sparse" / "0", tmp_path / kind, "--images", str(rendered / "img"),
                       "--masks", str(rendered / "mask"))
    elif kind == "nerfstudio":
        out = imported(kind, rendered / "transforms.json", tmp_path / kind)
    else:
        out = imported(kind, rendered / "transforms_train.json", tmp_path / kind)
    original = json.loads((rendered / "cameras.json").read_text())["views"]
    doc = json.loads((out / "cameras.json").read_text())["views"]
    # the imported views, matched to ours by their cameras' centres (names may be renumbered)
    assert len(doc) == (len(original) if kind != "nerf-synthetic" else len(original) - 2)  # 8 views: 6 train
    for view in doc:
        K, T = np.array(view["K"]), np.array(view["T"])
        centre = -T[:, :3].T @ T[:, 3]
        match = min(original, key=lambda o: np.linalg.norm(-np.array(o["T"])[:, :3].T @ np.array(o["T"])[:, 3] - centre))
        np.testing.assert_allclose(T, np.array(match["T"]), atol=1e-6)
        np.testing.assert_allclose(K, np.array(match["K"]), atol=1e-6)
    normalization = json.loads((out / "normalization.json").read_text())
    np.testing.assert_allclose(np.array(normalization["capture_to_normalized"]), np.eye(4), atol=1e-12)
