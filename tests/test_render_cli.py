"""``3d43d render`` end to end: layout, failures, resume after a kill, parallel workers, doctor."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import trimesh

from helpers_render import assert_same_renders, write_meshes, write_nan_obj
from pipelines.cli import main
from render import layout

CRASH_DRIVER = Path(__file__).with_name("crash_driver.py")
SMALL = ["--width", "32", "--height", "24", "--spp", "2", "--views.count", "4"]


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_render_end_to_end_with_a_bad_mesh(tmp_path, capsys):
    inputs = tmp_path / "in"
    write_meshes(inputs)
    write_nan_obj(inputs / "broken.obj")
    shapenet = tmp_path / "shapenet" / "02691156" / "plane01"
    shapenet.mkdir(parents=True)
    trimesh.creation.box().export(shapenet / "model.obj")
    out = tmp_path / "out"
    status = main(["render", str(inputs), str(tmp_path / "shapenet"), "--out", str(out), *SMALL])
    assert status == 1
    captured = capsys.readouterr()
    assert "broken.obj: mesh has 1 vertices with NaN/inf coordinates" in captured.err
    assert "rendered 4, skipped 0 (already done), failed 1" in captured.out
    failures = json.loads((out / "failures.json").read_text())
    assert [(f["category"], f["model_id"]) for f in failures] == [("meshes", "broken")]
    objects = [(c, m) for c, m, _ in layout.list_objects(out)]
    assert objects == [("02691156", "plane01"), ("meshes", "ball"), ("meshes", "box"), ("meshes", "lumpy")]
    assert all(layout.is_complete(path) for _, _, path in layout.list_objects(out))
    before = _tree(out)
    assert main(["render", str(inputs), str(tmp_path / "shapenet"), "--out", str(out), *SMALL]) == 1
    assert "rendered 0, skipped 4 (already done), failed 1" in capsys.readouterr().out
    assert _tree(out) == before
    (inputs / "broken.obj").unlink()
    assert main(["render", str(inputs), "--out", str(out), *SMALL]) == 0
    assert not (out / "failures.json").exists()


def test_config_file_and_bad_flags(tmp_path, capsys):
    write_meshes(tmp_path / "in")
    cfg = tmp_path / "render.toml"
    cfg.write_text('width = 16\nheight = 16\nspp = 1\n[views]\nkind = "ring"\ncount = 2\n')
    out = tmp_path / "out"
    assert main(["render", str(tmp_path / "in" / "box.obj"), "--out", str(out), "--config", str(cfg)]) == 0
    doc = json.loads((out / "meshes" / "box" / "cameras.json").read_text())
    assert doc["image_size"] == [16, 16] and doc["sampler"]["kind"] == "ring" and len(doc["views"]) == 2
    cfg.write_text("widht = 16\n")
    assert main(["render", str(tmp_path / "in"), "--out", str(out), "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'width'" in err
    assert f"{cfg}: unknown config key 'widht'" in err  # the file, then the key: never 'render.toml.widht'
    cfg.write_text("[views]\ncuont = 2\n")
    assert main(["render", str(tmp_path / "in"), "--out", str(out), "--config", str(cfg)]) == 2
    assert f"{cfg}: unknown config key 'views.cuont'" in capsys.readouterr().err
    assert main(["render", str(tmp_path / "nothing"), "--out", str(out)]) == 2
    assert main(["render", str(tmp_path / "in"), "--out", str(out), "--variant", "nope"]) == 2
    assert "unknown Mitsuba variant 'nope'" in capsys.readouterr().err


def test_killed_and_resumed_equals_uninterrupted(tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for i in range(8):
        mesh = trimesh.creation.icosphere(subdivisions=2)
        mesh.apply_scale((1.0 + 0.1 * i, 1.0, 0.7))
        mesh.export(inputs / f"blob{i}.ply")
    flags = ["--width", "64", "--height", "64", "--spp", "8", "--views.count", "12"]
    reference = tmp_path / "reference"
    assert main(["render", str(inputs), "--out", str(reference), *flags]) == 0

    out = tmp_path / "out"
    # killed while it writes the third object (two finished, the third's temporary folder half full)
    crashed = subprocess.run([sys.executable, str(CRASH_DRIVER), "write:2", "render", str(inputs), "--out", str(out),
                              *flags], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert crashed.returncode == -signal.SIGKILL
    done = layout.list_objects(out)
    assert len(done) == 2
    assert all(layout.is_complete(p) for _, _, p in done)  # a final name is always complete
    assert [p.name for p in (out / "meshes").iterdir() if p.name.startswith(".")], "a half-written temporary is left"
    assert main(["render", str(inputs), "--out", str(out), *flags]) == 0
    assert not any(p.name.startswith(".") for p in (out / "meshes").iterdir())  # temporaries removed
    assert_same_renders(out, reference)


def test_parallel_workers_match_serial(tmp_path):
    write_meshes(tmp_path / "in")
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    assert main(["render", str(tmp_path / "in"), "--out", str(serial), *SMALL]) == 0
    assert main(["render", str(tmp_path / "in"), "--out", str(parallel), "--workers", "2", *SMALL]) == 0
    assert_same_renders(parallel, serial)


def test_doctor(capsys):
    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    for line in ("variant", "libLLVM", "threads", "torch device"):
        assert line in out


def test_import_render_stays_light():
    code = ("import sys, render, render.cli, render.layout; import render.viewpoints;"
            "heavy = [m for m in ('mitsuba', 'drjit', 'torch') if m in sys.modules]; assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True)


def _render_error(tmp_path, capsys, *flags):
    mesh = write_meshes(tmp_path / "meshes")["box"]
    rc = main(["render", str(mesh), "--out", str(tmp_path / "out"), "--width", "16", "--height", "16", "--spp", "1", *flags])
    captured = capsys.readouterr()
    return rc, captured.err + captured.out


def test_degenerate_cameras_are_refused_before_rendering(tmp_path, capsys):
    """Poses are validated once, where they are read or sampled: finite, orthonormal, right-handed,
    the camera outside the object's bounding sphere, the object in front and in view."""
    import numpy as np

    from render import cameras

    def poses(tmp, entries):
        path = tmp / "poses.json"
        path.write_text(json.dumps(entries))
        return ["--views.kind", "poses", "--views.poses_file", str(path)]

    good = cameras.look_at(np.array([0.0, 0.5, 2.0]))
    nan = good.copy()
    nan[0, 3] = np.nan
    sheared = good.copy()
    sheared[0, 0] *= 1.5
    away = np.diag([-1.0, 1.0, -1.0]) @ good
    sideways = cameras.look_at(np.array([0.0, 0.5, 2.0]), target=np.array([10.0, 0.5, -2.0]))  # 69 deg off
    cases = [
        ([{"T": nan.tolist()}], "poses.json: pose 0: non-finite T"),
        ([{"T": sheared.tolist()}], "pose 0: the rotation of T is not orthonormal"),
        ([{"T": (-good).tolist()}], "reflection"),
        ([{"T": [[1, 0, 0], [0, 1]]}], "ragged or non-numeric T"),
        ([{"azimuth_deg": "north", "elevation_deg": 0, "distance": 2}], "numeric T or azimuth"),
        ([{"T": away.tolist()}], "view 0: the camera has the object (the origin) behind it"),
        ([{"T": sideways.tolist()}], "does not see the object region"),
        ([{"azimuth_deg": 0, "elevation_deg": 0, "distance": 0.3}], "inside the object's bounding sphere"),
    ]
    for k, (entries, message) in enumerate(cases):
        tmp = tmp_path / f"case{k}"
        tmp.mkdir()
        rc, text = _render_error(tmp, capsys, *poses(tmp, entries))
        assert rc != 0 and message in text, (message, text)
        assert not list((tmp / "out").glob("*/*/cameras.json"))  # nothing rendered
    folder = tmp_path / "folder"
    folder.mkdir()
    rc, text = _render_error(folder, capsys, "--views.kind", "poses", "--views.poses_file", str(folder))
    assert rc == 2 and "is a folder, not a JSON file" in text


def test_bad_sampler_settings_are_one_error_up_front(tmp_path, capsys):
    for flags, message in ((["--views.count", "0"], "views.count must be >= 1"),
                           (["--views.kind", "band", "--views.elevation_range", "40,10"], "elevation_range"),
                           (["--views.distance", "0.1"], "inside every object")):
        rc, text = _render_error(tmp_path, capsys, *flags)
        assert rc == 2 and message in text and text.count("error:") == 1, text
        assert not (tmp_path / "out" / "failures.json").exists()


def test_output_paths_of_the_wrong_kind_are_one_line_errors(tmp_path, capsys):
    mesh = write_meshes(tmp_path / "meshes")["box"]
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    assert main(["render", str(mesh), "--out", str(a_file)]) == 2
    assert "--out must be a folder" in capsys.readouterr().err
    for name in ("chair.xyz", "chair"):
        assert main(["shapes", "export", "chair", "-o", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "must end in one of .ply" in err
        assert not (tmp_path / name).exists()


def test_a_second_writer_into_the_same_output_stops_at_once(tmp_path, capsys):
    """render and dataset make hold a lock on their output folder; a second run says who holds it."""
    import fcntl
    import os

    from core.atomic import LOCK_FILE

    out = tmp_path / "out"
    out.mkdir()
    fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT)
    os.write(fd, b"3d43d render (pid 12345)")
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        rc, text = _render_error(tmp_path, capsys, "--out", str(out))
        assert rc == 2 and "3d43d render (pid 12345) is writing into this folder" in text
        assert main(["dataset", "make", "--out", str(out), "--categories", "chair", "--per-category", "1"]) == 2
        assert "is writing into this folder" in capsys.readouterr().err
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
    rc, _ = _render_error(tmp_path, capsys, "--out", str(out))
    assert rc == 0 and list(out.glob("*/*/cameras.json"))


def _material_cases(folder: Path) -> Path:
    """An OBJ whose .mtl is missing and one whose texture is missing, beside a good box."""
    folder.mkdir()
    quad = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
    faces = "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\nf 1/1 2/2 5/3\nf 2/2 3/3 5/4\n"
    (folder / "no_mtl.obj").write_text("mtllib gone.mtl\n" + quad + "usemtl x\n" + faces)
    (folder / "tex.mtl").write_text("newmtl wood\nKd 0.6 0.4 0.2\nmap_Kd wood.png\n")
    (folder / "no_texture.obj").write_text("mtllib tex.mtl\n" + quad + "usemtl wood\n" + faces)
    trimesh.creation.box().export(folder / "box.ply")
    return folder


def test_missing_material_files_warn_and_strict_materials_fails_them(tmp_path, capsys):
    inputs = _material_cases(tmp_path / "in")
    out = tmp_path / "out"
    assert main(["render", str(inputs), "--out", str(out), *SMALL]) == 0
    captured = capsys.readouterr()
    assert "2 objects rendered with warnings" in captured.out
    assert "no_mtl.obj: missing material file gone.mtl" in captured.err
    warnings = json.loads((out / layout.WARNINGS_FILE).read_text())
    assert [(w["model_id"], w["warnings"]) for w in warnings] == [
        ("no_mtl", ["missing material file gone.mtl"]),
        ("no_texture", ["missing texture wood.png (referenced by tex.mtl)"])]
    cams = json.loads((out / "meshes" / "no_texture" / "cameras.json").read_text())
    assert cams["warnings"] == ["missing texture wood.png (referenced by tex.mtl)"]
    assert json.loads((out / "meshes" / "box" / "cameras.json").read_text())["warnings"] == []
    assert not (out / layout.FAILURES_FILE).exists()

    strict = tmp_path / "strict"
    assert main(["render", str(inputs), "--out", str(strict), "--strict-materials", *SMALL]) == 1
    failures = json.loads((strict / layout.FAILURES_FILE).read_text())
    assert sorted(f["model_id"] for f in failures) == ["no_mtl", "no_texture"]
    assert layout.is_complete(strict / "meshes" / "box") and not (strict / "meshes" / "no_mtl").exists()


def test_dataset_make_lists_fallback_materials_too(tmp_path, capsys):
    inputs = _material_cases(tmp_path / "in")
    root = tmp_path / "data"
    assert main(["dataset", "make", "--out", str(root), "--meshes", str(inputs), "--views", "2", "--res", "16",
                 "--spp", "1", "--sampler", "sphere", "--ground_truth.n_uniform", "512", "--ground_truth.n_training",
                 "512", "--ground_truth.n_pointcloud", "512", "--splits", "1,0,0"]) == 0
    assert "2 objects built with warnings" in capsys.readouterr().out
    assert [w["model_id"] for w in json.loads((root / layout.WARNINGS_FILE).read_text())] == ["no_mtl", "no_texture"]
