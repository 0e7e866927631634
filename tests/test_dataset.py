"""Data sets: make (resumable, parallel, failure policy), splits, sources, check and info."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from helpers_dataset import make_tiny_dataset, tiny_config
from pipelines.cli import main
from pipelines.dataset import dataset_id, list_tasks, make_dataset, split_of, stored_config
from pipelines.dataset_check import check_dataset, dataset_info, format_info
from render import layout
from core.errors import InputError

REPO = Path(__file__).resolve().parents[1]
CRASH_DRIVER = Path(__file__).with_name("crash_driver.py")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny") / "data"
    cfg, summary = make_tiny_dataset(root, per_category=3)
    return root, cfg, summary


def _snapshot(root: Path) -> dict[str, object]:
    """Every file of a data set as comparable content (arrays for npz and png, text otherwise)."""
    out = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        key = str(path.relative_to(root))
        if path.suffix == ".npz":
            with np.load(path) as f:
                out[key] = {k: f[k] for k in f.files}
        elif path.suffix == ".png":
            out[key] = np.asarray(Image.open(path))
        else:
            out[key] = path.read_text()
    return out


def _assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for key in a:
        if isinstance(a[key], dict):
            assert a[key].keys() == b[key].keys(), key
            for k in a[key]:
                np.testing.assert_array_equal(a[key][k], b[key][k], err_msg=f"{key}:{k}")
        elif isinstance(a[key], np.ndarray):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


def test_make_builds_complete_valid_dataset(tiny):
    root, cfg, summary = tiny
    assert summary["built"] == summary["objects"] == 6 and summary["failed"] == 0
    assert set(summary["seconds"]) == {"shape", "ground_truth", "render", "write"}
    assert check_dataset(root, progress=False) == {}
    meta = json.loads((root / "dataset.json").read_text())
    assert meta["id"] == dataset_id(cfg) and meta["config"]["per_category"] == 3
    assert yaml.safe_load((root / "metadata.yaml").read_text()) == {
        "chair": {"id": "chair", "name": "chair"}, "lamp": {"id": "lamp", "name": "lamp"}}
    for category in ("chair", "lamp"):
        listed = [m for s in ("train", "val", "test") for m in (root / category / f"{s}.lst").read_text().split()]
        assert sorted(listed) == [f"{category}-{i:05d}" for i in range(3)]
        assert all((root / category / f"{s}.lst").read_text().split() for s in ("train", "val", "test"))
    folder = root / "chair" / "chair-00000"
    with np.load(folder / "points.npz") as f:
        assert f["points"].shape == (4096, 3) and f["occupancies"].shape == (512,)
    cams = json.loads((folder / "cameras.json").read_text())
    assert cams["image_size"] == [32, 32] and len(cams["views"]) == 3
    info = dataset_info(root)
    assert info["objects"] == 6 and info["views"] == 3 and info["image_size"] == [32, 32]
    assert info["categories"]["lamp"] == {"name": "lamp", "objects": 3, "train": 1, "val": 1, "test": 1}
    assert "6 objects, 3 views at 32x32" in format_info(info)
    assert main(["dataset", "info", str(root)]) == 0 and info["incomplete"] is None


def test_info_says_when_a_folder_is_not_a_data_set_or_is_half_built(tiny, tmp_path, capsys):
    root, _, _ = tiny
    (tmp_path / "empty").mkdir()
    assert main(["dataset", "info", str(tmp_path / "empty")]) == 2
    assert "not a data set" in capsys.readouterr().err
    half = tmp_path / "half"
    shutil.copytree(root, half)
    shutil.rmtree(half / "lamp" / "lamp-00002")
    assert main(["dataset", "info", str(half)]) == 1
    assert "incomplete: 5 of 6 objects" in capsys.readouterr().out


def test_aliased_flags_may_be_given_once(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["dataset", "make", "--out", str(tmp_path / "d"), "--res", "32", "--resolution", "48"])
    assert "given twice" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_make_again_skips_everything_and_refuses_other_config(tiny, tmp_path):
    root, cfg, _ = tiny
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    before = _snapshot(copy)
    summary = make_dataset(cfg, copy, progress=False)
    assert summary["built"] == 0 and summary["skipped"] == 6
    _assert_same(before, _snapshot(copy))
    with pytest.raises(InputError, match="another data set"):
        make_dataset(tiny_config(per_category=3, views=4), copy, progress=False)


def test_check_catches_corrupted_objects(tiny, tmp_path, capsys):
    root, _, _ = tiny
    bad = tmp_path / "bad"
    shutil.copytree(root, bad)
    (bad / "chair" / "chair-00000" / "points.npz").write_bytes(b"not an archive")
    (bad / "chair" / "chair-00001" / "depth" / "001.npz").unlink()
    cloud = bad / "lamp" / "lamp-00000" / "pointcloud.npz"
    with np.load(cloud) as f:
        arrays = {k: f[k].copy() for k in f.files}
    arrays["normals"][5] = np.nan
    np.savez(cloud, **arrays)
    cams_path = bad / "lamp" / "lamp-00001" / "cameras.json"
    cams = json.loads(cams_path.read_text())
    cams["views"][2]["T"][0][0] *= 2.0  # not a rotation any more
    cams_path.write_text(json.dumps(cams))
    cams_path = bad / "lamp" / "lamp-00002" / "cameras.json"
    cams = json.loads(cams_path.read_text())
    cams["views"][0]["T"][2][3] = -cams["views"][0]["T"][2][3]  # camera moved through the object
    cams_path.write_text(json.dumps(cams))
    (bad / "chair" / "chair-00002" / "img" / "cameras.npz").write_bytes(np.random.default_rng(0).bytes(2000))
    report = check_dataset(bad, progress=False)
    assert set(report) == {"chair/chair-00000", "chair/chair-00001", "chair/chair-00002", "lamp/lamp-00000",
                           "lamp/lamp-00001", "lamp/lamp-00002"}
    assert report["chair/chair-00002"] == [report["chair/chair-00002"][0]] and "cameras.npz: unreadable" in report["chair/chair-00002"][0]
    assert "unreadable" in report["chair/chair-00000"][0]
    assert report["chair/chair-00001"] == ["missing depth/001.npz"]
    assert any("NaN" in p for p in report["lamp/lamp-00000"])
    assert any("orthonormal" in p for p in report["lamp/lamp-00001"])
    assert any("behind the camera" in p or "outside the image" in p for p in report["lamp/lamp-00002"])
    assert main(["dataset", "check", str(bad)]) == 1
    assert "chair/chair-00001: missing depth/001.npz" in capsys.readouterr().out
    assert main(["dataset", "check", str(root)]) == 0


def test_check_validates_occnet_cameras_npz(tiny, tmp_path):
    """img/cameras.npz is what OccNet-style readers use: keys, shapes, finiteness and agreement with cameras.json."""
    root, _, _ = tiny
    bad = tmp_path / "bad"
    shutil.copytree(root, bad)
    for model_id, edit in (("chair-00000", "nan"), ("chair-00001", "drop"), ("chair-00002", "shift")):
        path = bad / "chair" / model_id / "img" / "cameras.npz"
        with np.load(path) as f:
            arrays = {k: f[k].copy() for k in f.files}
        if edit == "nan":
            arrays["world_mat_1"][0, 0] = np.nan
        elif edit == "drop":
            del arrays["camera_mat_2"]
        else:
            arrays["world_mat_0"][:, 3] += 0.5
        np.savez(path, **arrays)
    report = check_dataset(bad, progress=False)
    assert set(report) == {"chair/chair-00000", "chair/chair-00001", "chair/chair-00002"}
    assert "world_mat_1 has NaN/inf" in report["chair/chair-00000"][0]
    assert "missing key 'camera_mat_2'" in report["chair/chair-00001"][0]
    assert "view 0 disagrees with cameras.json" in report["chair/chair-00002"][0]


def test_killed_and_resumed_make_equals_uninterrupted(tmp_path):
    args = ["--categories", "chair,lamp", "--per-category", "4", "--views", "3", "--res", "32", "--spp", "2",
            "--sampler", "sphere", "--distance", "2.2", "--ground_truth.n_uniform", "4096",
            "--ground_truth.n_training", "4096", "--ground_truth.n_pointcloud", "4096"]
    killed = tmp_path / "killed"
    # the whole process group (the two spawned workers too) killed when the first object is reported:
    # the other worker holds or has just finished one, so 1 or 2 objects are complete, never all 8
    proc = subprocess.run([sys.executable, str(CRASH_DRIVER), "result:1", "dataset", "make", "--out", str(killed),
                           "--workers", "2", *args], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                          start_new_session=True)
    assert proc.returncode == -signal.SIGKILL
    done = layout.list_objects(killed)
    assert 1 <= len(done) <= 2
    assert not (killed / "chair" / "train.lst").exists()
    assert main(["dataset", "make", "--out", str(killed), *args]) == 0
    assert not [p for p in killed.rglob(".*") if ".tmp" in p.name]
    whole = tmp_path / "whole"
    assert main(["dataset", "make", "--out", str(whole), *args]) == 0
    _assert_same(_snapshot(whole), _snapshot(killed))


def test_bad_mesh_is_named_skipped_listed(tmp_path, capsys):
    import trimesh

    meshes = tmp_path / "things"
    meshes.mkdir()
    trimesh.creation.icosphere(subdivisions=2).export(meshes / "ball.ply")
    (meshes / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    root = tmp_path / "data"
    rc = main(["dataset", "make", "--out", str(root), "--meshes", str(meshes), "--views", "2", "--res", "16",
               "--spp", "1", "--sampler", "sphere", "--ground_truth.n_uniform", "512", "--ground_truth.n_training", "512",
               "--ground_truth.n_pointcloud", "512", "--splits", "1,0,0"])
    assert rc == 1
    failures = json.loads((root / "failures.json").read_text())
    assert [(f["category"], f["model_id"]) for f in failures] == [("things", "broken")]
    assert "NaN" in failures[0]["error"] and "broken.obj" in failures[0]["error"]
    assert (root / "things" / "train.lst").read_text().split() == ["ball"]
    captured = capsys.readouterr()
    assert "broken.obj" in captured.out + captured.err  # named on the console too


def test_model_ids_with_spaces_and_non_ascii_are_kept_whole(tmp_path, capsys):
    import trimesh

    from recon.data import list_objects

    meshes = tmp_path / "things"
    meshes.mkdir()
    trimesh.creation.icosphere(subdivisions=2).export(meshes / "my ball é.ply")
    trimesh.creation.box().export(meshes / "box.ply")
    root = tmp_path / "data"
    assert main(["dataset", "make", "--out", str(root), "--meshes", str(meshes), "--views", "2", "--res", "16",
                 "--spp", "1", "--sampler", "sphere", "--ground_truth.n_uniform", "512", "--ground_truth.n_training", "512",
                 "--ground_truth.n_pointcloud", "512", "--splits", "1,0,0"]) == 0
    assert layout.read_split(root / "things" / "train.lst") == sorted(["box", "my ball é"])
    assert check_dataset(root, progress=False) == {}
    assert dataset_info(root)["categories"]["things"]["train"] == 2
    assert [r.model_id for r in list_objects(root, ("things",), "train")] == sorted(["box", "my ball é"])


def test_shapenet_layouts_and_category_names(tmp_path):
    import trimesh

    box = trimesh.creation.box()
    for synset, model, rel in (("03001627", "aaa", "model.obj"), ("03001627", "bbb", "model.obj"),
                               ("02691156", "ccc", "models/model_normalized.obj"), ("02691156", "ddd", "notes.txt")):
        path = tmp_path / synset / model / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        box.export(path) if path.suffix == ".obj" else path.write_text("x")
    cfg = tiny_config(source="shapenet", path=str(tmp_path), categories=("all",), per_category=0)
    tasks = list_tasks(cfg)
    assert [(t.category, t.model_id, t.name) for t in tasks] == [
        ("02691156", "ccc", "airplane"), ("03001627", "aaa", "chair"), ("03001627", "bbb", "chair")]
    assert len(list_tasks(tiny_config(source="shapenet", path=str(tmp_path), categories=("chair",), per_category=1))) == 1
    assert list_tasks(tiny_config(source="shapenet", path=str(tmp_path), categories=("03001627",), per_category=0))[0].name == "chair"
    with pytest.raises(InputError, match="no folder for lamp"):
        list_tasks(tiny_config(source="shapenet", path=str(tmp_path), categories=("lamp",)))


def test_splits_ids_and_config_checks():
    cfg = tiny_config(categories=("car",), per_category=20)
    tasks = list_tasks(cfg)
    splits = split_of(tasks, cfg)
    assert splits == split_of(tasks, cfg) and len(splits) == 20
    counts = {s: sum(v == s for v in splits.values()) for s in ("train", "val", "test")}
    assert counts == {"train": 14, "val": 2, "test": 4}
    assert dataset_id(cfg) == dataset_id(tiny_config(categories=("car",), per_category=20))
    assert dataset_id(cfg) != dataset_id(tiny_config(categories=("car",), per_category=21))
    with pytest.raises(InputError, match="splits"):
        list_tasks(tiny_config(splits=(0.5, 0.2, 0.2)))
    with pytest.raises(InputError, match="per_category"):
        list_tasks(tiny_config(per_category=0))
    with pytest.raises(InputError, match="unknown category"):
        list_tasks(tiny_config(categories=("giraffe",)))
    with pytest.raises(InputError, match="needs path"):
        list_tasks(tiny_config(source="meshes", path=""))


def test_old_constant_framing_data_set_still_reads_checks_and_evaluates(tmp_path):
    """A data set of generator 2 (r2n2 at the constant sqrt(3) diagonal, no framing key anywhere)."""
    from helpers_eval import SphereModel, stand_in_loader
    from recon.data import list_objects, load_views
    from recon.evaluate import EvaluationConfig, evaluate_runs
    from recon.extraction import ExtractionConfig
    from recon.metrics import MetricsConfig

    root = tmp_path / "data"
    make_tiny_dataset(root, categories=("car",), per_category=3, views=3, splits=(0.0, 0.0, 1.0),
                      **{"render.views.kind": "r2n2", "render.views.r2n2_framing": "fixed"})
    meta = json.loads((root / "dataset.json").read_text())
    flat = {k: v for k, v in meta["config"].items() if k != "render"}  # generator 2's flat config
    flat.update(views=3, resolution=32, sampler="r2n2", distance=2.2, elevation_deg=30.0,
                elevation_range=[-10.0, 40.0], spp=2, fov_deg=49.13, scene="studio")
    (root / "dataset.json").write_text(json.dumps({"id": meta["id"], "config": flat}))
    for _, _, folder in layout.list_objects(root):  # as generator 2 wrote cameras.json
        cams = json.loads((folder / "cameras.json").read_text())
        assert cams["sampler"]["r2n2_framing"] == "fixed"
        for key in ("r2n2_framing", "object_diagonal"):
            cams["sampler"].pop(key, None)
        (folder / "cameras.json").write_text(json.dumps(cams))

    assert check_dataset(root, progress=False) == {}
    old = stored_config(flat)
    assert (old.render.width, old.render.height, old.render.views.count, old.render.views.kind) == (32, 32, 3, "r2n2")
    assert (old.render.views.r2n2_framing, old.render.pixel_filter) == ("fixed", "gaussian")  # what generator 2 did
    info = dataset_info(root)
    assert "constant diagonal 1.732" in info["framing"]
    assert "coverage: the object covers a median" in format_info(info)
    records = list_objects(root, ("car",), "test")
    views = load_views(records[0].path, [0, 1], 16)
    assert views["images"].shape[:2] == (2, 3)
    run = tmp_path / "runs" / "sphere"
    run.mkdir(parents=True)
    (run / "best.pt").write_bytes(b"weights")
    config = EvaluationConfig(views=(1,), extraction=ExtractionConfig(resolution_0=8, upsampling_steps=1),
                              metrics=MetricsConfig(n_surface_points=1000), categories=("car",), reprojection=False)
    summary = evaluate_runs([run], root, tmp_path / "eval", config,
                            load_model=stand_in_loader({"sphere": SphereModel()}), progress=False)
    cell = summary["results"]["3D43D"]["1-views/all"]
    assert cell["objects"] == 3 and cell["failed"] == 0 and cell["mean"]["iou"] > 0
