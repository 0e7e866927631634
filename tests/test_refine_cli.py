"""``3d43d score``, ``3d43d refine`` and ``3d43d reconstruct --refine`` end to end, and their bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from helpers_refine import procedural
from pipelines.cli import main


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A procedural sofa rendered by ``3d43d render`` (RGBA, 6 views at 48 px) and its normalized mesh."""
    tmp = tmp_path_factory.mktemp("refine_cli")
    procedural("sofa", 1).export(tmp / "sofa.ply")  # already normalized: render keeps the frame
    assert main(["render", str(tmp / "sofa.ply"), "--out", str(tmp / "out"), "--width", "48", "--height", "48",
                 "--spp", "2", "--transparent", "--views.kind", "sphere", "--views.count", "6",
                 "--views.distance", "1.8"]) == 0
    folder = tmp / "out" / "meshes" / "sofa"
    trimesh.creation.icosphere(3, radius=0.3).export(tmp / "ball.ply")
    return tmp, folder


def test_score_of_the_true_mesh_is_one(rendered, capsys):
    tmp, folder = rendered
    assert main(["score", str(tmp / "sofa.ply"), "--views", str(folder), "--json", str(tmp / "score.json")]) == 0
    out = capsys.readouterr().out
    assert out.strip().splitlines()[-2].startswith("mean")
    score = json.loads((tmp / "score.json").read_text())
    assert score["mask_iou"] >= 0.99 and score["depth_mae"] < 1e-3 and len(score["views"]) == 6
    assert main(["score", str(tmp / "ball.ply"), "--views", str(folder), "--inputs", "sil"]) == 0
    assert "—" in capsys.readouterr().out  # no depth compared


def test_refine_writes_the_kept_mesh_report_and_corrected_cameras(rendered, capsys):
    tmp, folder = rendered
    out = tmp / "refined.ply"
    argv = ["refine", str(tmp / "ball.ply"), "--views", str(folder), "-o", str(out), "--json", str(tmp / "r.json"),
            "--iterations", "40", "--depth_start", "20", "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    report = json.loads((tmp / "r.json").read_text())
    assert report["accepted"] and report["after"]["mask_iou"] > report["before"]["mask_iou"] + 0.3
    assert "kept the refined mesh" in printed and report["config"]["iterations"] == 40
    assert len(trimesh.load(out).faces) > 0
    assert not list(tmp.glob(".*tmp*"))  # nothing half-written

    posed = tmp / "posed.ply"
    assert main(["refine", str(tmp / "sofa.ply"), "--views", str(folder), "-o", str(posed), "--refine-poses",
                 "--iterations", "0", "--poses.iterations_before", "10", "--no-progress"]) == 0
    cams = json.loads((tmp / "posed.cameras.json").read_text())
    original = json.loads((folder / "cameras.json").read_text())
    assert len(cams["views"]) == 6 and cams["frame"] == "opencv" and cams["views"][0]["T"] == original["views"][0]["T"]
    transforms = json.loads((tmp / "posed.transforms.json").read_text())
    assert len(transforms["frames"]) == 6


@pytest.fixture(scope="module")
def opaque_only(tmp_path_factory):
    """The sofa rendered on white (the background render.json records), its mask/ and depth/ removed."""
    tmp = tmp_path_factory.mktemp("refine_cli_rgb")
    procedural("sofa", 1).export(tmp / "sofa.ply")
    assert main(["render", str(tmp / "sofa.ply"), "--out", str(tmp / "out"), "--width", "48", "--height", "48",
                 "--spp", "4", "--views.kind", "sphere", "--views.count", "5", "--views.distance", "1.8"]) == 0
    folder = tmp / "out" / "meshes" / "sofa"
    shutil.rmtree(folder / "mask")
    shutil.rmtree(folder / "depth")
    trimesh.creation.icosphere(3, radius=0.3).export(tmp / "ball.ply")
    return tmp, folder


def test_inputs_rgb_reads_the_images_only(opaque_only, capsys):
    """--inputs rgb on an object folder without mask/ and depth/: masks keyed from the recorded white
    background, the true mesh scores near 1; the exact-mask inputs refuse the folder in one line."""
    tmp, folder = opaque_only
    assert main(["score", str(tmp / "sofa.ply"), "--views", str(folder), "--inputs", "rgb",
                 "--json", str(tmp / "s.json")]) == 0
    assert "inputs rgb (masks: background)" in capsys.readouterr().out
    score = json.loads((tmp / "s.json").read_text())
    assert score["inputs"] == "rgb" and score["mask_iou"] >= 0.93 and len(score["views"]) == 5
    assert main(["score", str(tmp / "sofa.ply"), "--views", str(folder), "--inputs", "sil"]) == 2
    assert "no mask file" in capsys.readouterr().err


def test_refine_with_rgb_inputs_improves_and_writes_colours(opaque_only, capsys):
    tmp, folder = opaque_only
    out = tmp / "refined.ply"
    assert main(["refine", str(tmp / "ball.ply"), "--views", str(folder), "--inputs", "rgb", "-o", str(out),
                 "--json", str(tmp / "r.json"), "--iterations", "15", "--no-progress"]) == 0
    report = json.loads((tmp / "r.json").read_text())
    assert report["inputs"] == "rgb" and report["config"]["photometric"]["enabled"]
    assert report["accepted"] and report["after"]["mask_iou"] > report["before"]["mask_iou"] + 0.2
    mesh = trimesh.load(out)
    colours = np.asarray(mesh.visual.vertex_colors)[:, :3]
    assert len(colours) == len(mesh.vertices) and colours.std(axis=0).max() > 0  # the albedo, not one default


def test_score_from_a_camera_file_with_alpha_masks(rendered, capsys):
    tmp, folder = rendered
    # cameras.json names img/kkk.png (RGBA): the masks come from the alpha channel, the colour pass's
    # filtered coverage (Gaussian filter at 48 px), so its edges differ from the pixel-centre masks
    assert main(["score", str(tmp / "sofa.ply"), "--views", str(folder / "cameras.json")]) == 0
    assert float(capsys.readouterr().out.strip().splitlines()[-1].split()[1]) >= 0.95


def test_bad_inputs_are_one_line_errors(rendered, tmp_path, capsys):
    tmp, folder = rendered

    def error(argv):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        return err

    assert "no such mesh file" in error(["score", str(tmp_path / "nope.ply"), "--views", str(folder)])
    empty = tmp_path / "empty.ply"
    trimesh.Trimesh(np.zeros((3, 3)), np.zeros((0, 3), int)).export(empty)
    assert "empty" in error(["score", str(empty), "--views", str(folder)])
    nomask = tmp_path / "nomask"
    shutil.copytree(folder, nomask)
    shutil.rmtree(nomask / "mask")
    assert "no mask file for view 0" in error(["score", str(tmp / "sofa.ply"), "--views", str(nomask)])
    # a camera file whose images have no alpha and no masks: say how to give them
    from PIL import Image

    opaque = tmp_path / "opaque"
    (opaque / "img").mkdir(parents=True)
    meta = json.loads((folder / "cameras.json").read_text())
    for view in meta["views"]:
        Image.open(folder / view["file"]).convert("RGB").save(opaque / view["file"])
    (opaque / "cameras.json").write_text(json.dumps(meta))
    assert "--mask-background" in error(["score", str(tmp / "sofa.ply"), "--views", str(opaque / "cameras.json")])
    assert main(["score", str(tmp / "sofa.ply"), "--views", str(opaque / "cameras.json"),
                 "--mask-background", "0,0,0"]) == 0
    capsys.readouterr()
    assert "2 masks" in error(["score", str(tmp / "sofa.ply"), "--views", str(opaque / "cameras.json"),
                               "--masks", str(folder / "mask/000.png"), str(folder / "mask/001.png")])
    squashed = json.loads(json.dumps(meta))
    squashed["views"][2]["K"][1][1] *= 1.2
    (opaque / "squashed.json").write_text(json.dumps(squashed))
    assert "square pixels" in error(["score", str(tmp / "sofa.ply"), "--views", str(opaque / "squashed.json"),
                                     "--mask-background", "0,0,0"])
    away = json.loads(json.dumps(meta))
    away["views"][1]["T"] = (np.diag([-1.0, 1.0, -1.0]) @ np.asarray(away["views"][1]["T"])).tolist()
    (opaque / "away.json").write_text(json.dumps(away))
    assert "behind it" in error(["score", str(tmp / "sofa.ply"), "--views", str(opaque / "away.json"),
                                 "--mask-background", "0,0,0"])
    assert "autodiff variant" in error(["score", str(tmp / "sofa.ply"), "--views", str(folder), "--variant", "scalar_rgb"])
    assert "output must end" in error(["refine", str(tmp / "ball.ply"), "--views", str(folder), "-o", str(tmp_path / "x.txt")])


def _reconstruct_argv(folder, monkeypatch, tmp_path) -> list[str]:
    """``3d43d reconstruct`` of the object folder's images and cameras with a stand-in sphere model."""
    import recon.runs
    from helpers_eval import SphereModel, stand_in_loader

    monkeypatch.setattr(recon.runs, "load_model", stand_in_loader({"run": SphereModel()}, image_size=16))
    (tmp_path / "run").mkdir()
    meta = json.loads((folder / "cameras.json").read_text())
    images = [str(folder / v["file"]) for v in meta["views"]]
    return ["reconstruct", "--run", str(tmp_path / "run"), *images, "--cameras", str(folder / "cameras.json"),
            "--extraction.resolution_0", "8", "--extraction.upsampling_steps", "1"]


def test_reconstruct_with_refine(rendered, monkeypatch, tmp_path, capsys):
    tmp, folder = rendered
    base = _reconstruct_argv(folder, monkeypatch, tmp_path)
    assert main(base + ["-o", str(tmp_path / "plain.ply")]) == 0
    assert main(base + ["-o", str(tmp_path / "refined.ply"), "--refine", "--refine.iterations", "30",
                        "--refine.vertex_budget", "600"]) == 0
    out = capsys.readouterr().out
    assert "refinement: kept the refined mesh: improved" in out
    plain, refined = trimesh.load(tmp_path / "plain.ply"), trimesh.load(tmp_path / "refined.ply")
    assert not np.allclose(plain.bounds, refined.bounds)
    assert main(base + ["-o", str(tmp_path / "x.ply"), "--refine-poses"]) == 2
    assert "go with --refine" in capsys.readouterr().err
    assert main(base + ["-o", str(tmp_path / "x.ply"), "--inputs", "rgb"]) == 2
    assert "go with --refine" in capsys.readouterr().err


def test_reconstruct_with_refine_from_rgb_only(opaque_only, monkeypatch, tmp_path, capsys):
    """reconstruct --refine --inputs rgb: photos without alpha or masks, the background given
    (--mask-background) or estimated from the border; the refined mesh carries its albedo."""
    tmp, folder = opaque_only
    base = _reconstruct_argv(folder, monkeypatch, tmp_path) + ["--refine", "--inputs", "rgb",
                                                               "--refine.iterations", "12", "--refine.vertex_budget", "600"]
    assert main(base + ["-o", str(tmp_path / "given.ply"), "--mask-background", "1,1,1"]) == 0
    assert "refinement: kept the refined mesh: improved" in capsys.readouterr().out
    colours = np.asarray(trimesh.load(tmp_path / "given.ply").visual.vertex_colors)[:, :3]
    assert colours.std(axis=0).max() > 0
    assert main(base + ["-o", str(tmp_path / "border.glb")]) == 0  # the border's white estimated
    assert "refinement: kept the refined mesh" in capsys.readouterr().out
    assert main(base + ["-o", str(tmp_path / "x.ply"), "--masks", *(a for a in base if a.endswith(".png"))]) == 2
    assert "leave out --masks" in capsys.readouterr().err


def test_cuda_variant_without_cuda_is_a_one_line_error(rendered):
    """In a subprocess: a failed set_variant must not disturb this test process's Mitsuba."""
    import subprocess
    import sys

    tmp, folder = rendered
    probe = subprocess.run([sys.executable, "-c", "import drjit as dr; print(dr.has_backend(dr.JitBackend.CUDA))"],
                           capture_output=True, text=True)
    if probe.stdout.strip() == "True":
        pytest.skip("this machine has CUDA")
    done = subprocess.run([sys.executable, "-m", "pipelines.cli", "score", str(tmp / "sofa.ply"), "--views", str(folder),
                           "--variant", "cuda_ad_rgb"], capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "cuda_ad_rgb is not usable on this machine" in done.stderr
