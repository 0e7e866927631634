"""Issue 40, items 6, 13, 14, 15 (results/TOML), 18: users' images read right, and bad input as one line.

Users' images (render/images.py): EXIF orientation, 16-bit greyscale, 0/1 masks, empty masks,
CMYK and paletted files, and the background keying of JPEG photos.
"""

from __future__ import annotations

import json
import logging
import shutil

import numpy as np
import pytest
import trimesh
from PIL import Image

from core.errors import InputError
from helpers_refine import procedural
from pipelines.cli import main
from render.images import MaskKeying, read_mask, read_rgb
from render.inverse.observations import read_views

SIZE = 64
WHITE = (1.0, 1.0, 1.0)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A procedural chair rendered by ``3d43d render`` (RGB over white, 3 views at 64 px): its folder
    (img/, exact pixel-centre mask/, cameras.json) and its mesh."""
    tmp = tmp_path_factory.mktemp("faults_images")
    procedural("chair", 0).export(tmp / "chair.ply")
    assert main(["render", str(tmp / "chair.ply"), "--out", str(tmp / "out"), "--width", str(SIZE), "--height",
                 str(SIZE), "--spp", "4", "--views.kind", "sphere", "--views.count", "3", "--views.distance", "1.8"]) == 0
    return tmp / "out" / "meshes" / "chair", tmp / "chair.ply"


def exact_masks(folder) -> np.ndarray:
    return np.stack([np.asarray(Image.open(p)) > 127 for p in sorted((folder / "mask").glob("*.png"))])


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a > 0.5, b > 0.5
    return float((a & b).sum() / max((a | b).sum(), 1))


def camera_file(folder, out, entries: list[dict]) -> str:
    """A copy of ``folder``'s cameras.json at ``out/cameras.json`` naming its images by absolute path,
    whose views get ``entries`` merged in."""
    meta = json.loads((folder / "cameras.json").read_text())
    meta["views"] = [{**view, "file": str(folder / view["file"]), **entry} for view, entry in zip(meta["views"], entries)]
    out.mkdir(parents=True, exist_ok=True)
    (out / "cameras.json").write_text(json.dumps(meta))
    return str(out / "cameras.json")


def save_jpeg(image: Image.Image, path, orientation: int = 1, mode: str = "RGB") -> None:
    """``image`` as a quality-90 JPEG; orientation 6: stored turned 90° anticlockwise, shown upright."""
    stored = image.transpose(Image.Transpose.ROTATE_90) if orientation == 6 else image
    exif = Image.Exif()
    exif[0x0112] = orientation
    stored.convert(mode).save(path, quality=90, exif=exif)


def one_line_error(argv, capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


# ---------------------------------------------------------------------------------------------
# Item 6: users' images
# ---------------------------------------------------------------------------------------------


def test_orientation_6_jpegs_are_read_upright(scene, tmp_path, capsys):
    folder, mesh = scene
    entries = []
    for k, image in enumerate(sorted((folder / "img").glob("*.png"))):
        save_jpeg(Image.open(image), tmp_path / f"{k}.jpg", orientation=6)
        entries.append({"file": str(tmp_path / f"{k}.jpg")})
    cams = camera_file(folder, tmp_path, entries)
    assert main(["score", str(mesh), "--views", cams, "--mask-background", "1,1,1", "--json", str(tmp_path / "s.json")]) == 0
    assert json.loads((tmp_path / "s.json").read_text())["mask_iou"] > 0.8  # sideways: about 0.3
    # a mask file with an EXIF orientation is turned upright too
    exact = exact_masks(folder)[0]
    sideways = Image.fromarray((255 * exact).astype(np.uint8)).transpose(Image.Transpose.ROTATE_90)
    exif = Image.Exif()
    exif[0x0112] = 6
    sideways.save(tmp_path / "mask.png", exif=exif)
    assert np.array_equal(read_mask(tmp_path / "mask.png", "view 0") > 0.5, exact)


def test_16_bit_greyscale_reads_to_its_values(scene, tmp_path):
    folder, mesh = scene
    entries = []
    for k, image in enumerate(sorted((folder / "img").glob("*.png"))):
        grey = np.asarray(Image.open(image).convert("L")).astype(np.uint16) * 257  # 8 -> 16 bits: 255 -> 65535
        Image.fromarray(grey).save(tmp_path / f"{k}.png")  # I;16
        entries.append({"file": str(tmp_path / f"{k}.png")})
    cams = camera_file(folder, tmp_path / "cams", entries)
    # read through 8 bits, every pixel above 255 of 65535 turned white: the keyed masks were empty
    assert main(["score", str(mesh), "--views", cams, "--mask-background", "1,1,1", "--json", str(tmp_path / "s.json")]) == 0
    assert json.loads((tmp_path / "s.json").read_text())["mask_iou"] > 0.9
    ramp = np.array([[0, 1000, 32768, 65535]], np.uint16)
    Image.fromarray(ramp).save(tmp_path / "ramp.png")
    rgb, alpha = read_rgb(tmp_path / "ramp.png")
    assert alpha is None and rgb.shape == (1, 4, 3)
    assert np.allclose(rgb[..., 0], ramp / 65535.0) and np.allclose(rgb[..., 2], ramp / 65535.0)
    assert np.allclose(read_mask(tmp_path / "ramp.png", "view 0"), ramp / 65535.0)


def test_masks_stored_as_0_1_read_as_0_255(scene, tmp_path):
    folder, _ = scene
    exact = exact_masks(folder)
    for k, mask in enumerate(exact):
        Image.fromarray(mask.astype(np.uint8)).save(tmp_path / f"{k}.01.png")
        Image.fromarray(255 * mask.astype(np.uint8)).save(tmp_path / f"{k}.255.png")
    ones = read_views(folder / "cameras.json", masks=[tmp_path / f"{k}.01.png" for k in range(len(exact))])
    full = read_views(folder / "cameras.json", masks=[tmp_path / f"{k}.255.png" for k in range(len(exact))])
    assert np.array_equal(ones.masks, full.masks) and np.array_equal(full.masks > 0.5, exact)


def test_an_all_black_mask_warns_naming_the_view(scene, tmp_path, caplog):
    folder, _ = scene
    exact = exact_masks(folder)
    paths = []
    for k, mask in enumerate(exact):
        Image.fromarray(255 * mask.astype(np.uint8) * (k != 1)).save(tmp_path / f"{k}.png")
        paths.append(tmp_path / f"{k}.png")
    with caplog.at_level(logging.WARNING):
        views = read_views(folder / "cameras.json", masks=paths)
    assert not views.masks[1].any()  # read: a view may miss the object, but said
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warned) == 1 and "view 1" in warned[0] and "1.png" in warned[0] and "empty" in warned[0]


def test_cmyk_and_paletted_images_read_to_the_same_rgb(tmp_path):
    rng = np.random.default_rng(0)
    colours = rng.integers(0, 256, (6, 3), dtype=np.uint8)
    rgb = colours[rng.integers(0, 6, (12, 20))]  # few colours: the palette holds them exactly
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    Image.fromarray(rgb).quantize(colors=6, method=Image.Quantize.MAXCOVERAGE).save(tmp_path / "p.png")
    Image.fromarray(rgb).convert("CMYK").save(tmp_path / "cmyk.tiff")
    want, _ = read_rgb(tmp_path / "rgb.png")
    for name in ("p.png", "cmyk.tiff"):
        got, alpha = read_rgb(tmp_path / name)
        assert alpha is None and got.shape == want.shape and np.abs(got - want).max() <= 1 / 255 + 1e-6, name
    # transparency: a paletted image's transparent index and an RGBA file's alpha alike
    rgba = np.concatenate([rgb, np.where(rgb[..., :1] > 128, 255, 0).astype(np.uint8)], axis=-1)
    Image.fromarray(rgba).save(tmp_path / "rgba.png")
    paletted = Image.fromarray(rgb).quantize(colors=6, method=Image.Quantize.MAXCOVERAGE)
    paletted.info["transparency"] = int(np.asarray(paletted)[0, 0])
    paletted.save(tmp_path / "pt.png", transparency=paletted.info["transparency"])
    _, alpha = read_rgb(tmp_path / "pt.png")
    assert alpha is not None and set(np.unique(alpha)) <= {0.0, 1.0} and alpha[0, 0] == 0.0
    _, alpha = read_rgb(tmp_path / "rgba.png")
    assert np.array_equal(alpha, rgba[..., 3] / 255.0)
    Image.fromarray(np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])).save(tmp_path / "opaque.png")
    assert read_rgb(tmp_path / "opaque.png")[1] is None  # opaque everywhere: says nothing about the object


def test_jpeg_keying_with_the_default_tolerance_beats_0_02(scene, tmp_path, capsys):
    folder, mesh = scene
    exact = exact_masks(folder)
    for mode in ("RGB", "CMYK"):
        entries = []
        for k, image in enumerate(sorted((folder / "img").glob("*.png"))):
            save_jpeg(Image.open(image), tmp_path / f"{mode}{k}.jpg", mode=mode)
            entries.append({"file": str(tmp_path / f"{mode}{k}.jpg")})
        cams = camera_file(folder, tmp_path / mode, entries)
        keyed = {t: read_views(cams, keying=MaskKeying(WHITE, t)).masks for t in (0.02, MaskKeying.tolerance)}
        old, new = (np.mean([iou(m, e) for m, e in zip(keyed[t], exact)]) for t in (0.02, MaskKeying.tolerance))
        assert new > old + 0.05 and new > 0.9, (mode, old, new)
    # the flag sets it
    argv = ["score", str(mesh), "--views", cams, "--mask-background", "1,1,1", "--json", str(tmp_path / "s.json")]
    assert main(argv + ["--mask-background-tolerance", "0.02"]) == 0
    low = json.loads((tmp_path / "s.json").read_text())["mask_iou"]
    assert main(argv) == 0
    assert json.loads((tmp_path / "s.json").read_text())["mask_iou"] > low + 0.05
    assert "--mask-background-tolerance must be in [0, 1)" in one_line_error(argv + ["--mask-background-tolerance",
                                                                                    "1.5"], capsys)


# ---------------------------------------------------------------------------------------------
# Items 13, 14: zero-area meshes, focal lengths
# ---------------------------------------------------------------------------------------------


def test_a_zero_area_mesh_is_one_line_before_mitsuba(scene, tmp_path, capsys):
    folder, _ = scene
    flat = tmp_path / "flat.ply"
    trimesh.Trimesh(np.array([[0, 0, 0], [0.1, 0.1, 0.1], [0.2, 0.2, 0.2], [0.3, 0.3, 0.3]], float),
                    np.array([[0, 1, 2], [1, 2, 3]]), process=False).export(flat)
    for argv in (["score", str(flat), "--views", str(folder)],
                 ["refine", str(flat), "--views", str(folder), "-o", str(tmp_path / "r.ply"), "--no-progress"]):
        err = one_line_error(argv, capsys)
        assert "zero area" in err and "flat.ply" in err
    assert not (tmp_path / "r.ply").exists()


@pytest.mark.parametrize("focal", [0.0, -60.0])
def test_a_bad_focal_length_names_the_cameras_file_and_view(scene, tmp_path, capsys, focal):
    folder, mesh = scene
    K = json.loads((folder / "cameras.json").read_text())["views"][1]["K"]
    K[0][0] = K[1][1] = focal
    cams = camera_file(folder, tmp_path / "focal", [{}, {"K": K}, {}])
    err = one_line_error(["score", str(mesh), "--views", cams, "--mask-background", "1,1,1"], capsys)
    assert "focal/cameras.json" in err and "view 1" in err and "focal lengths must be > 0" in err


# ---------------------------------------------------------------------------------------------
# Item 15: corrupt internal files
# ---------------------------------------------------------------------------------------------


def test_results_with_null_numbers_report_them_as_missing(tmp_path, capsys):
    records = [{"model": model, "category": "chair", "object": f"o{k}", "seen": False, "views": 1,
                "viewpoints": "all", "iou": None if k == 0 else 0.5, "chamfer_l1": 0.1, "normal_consistency": 0.8,
                "fscore": 0.4, "reproj_iou": 0.7, "failed": False} for model in ("occnet", "3d43d") for k in range(2)]
    results = {"study": "t", "runs": {"occnet": {}, "3d43d": {}}, "dataset": {"id": "abc"}, "records": records}
    (tmp_path / "results.json").write_text(json.dumps(results))
    assert main(["report", str(tmp_path)]) == 0
    assert "0.500" in (tmp_path / "report.md").read_text()
    records[1]["iou"] = "high"
    (tmp_path / "results.json").write_text(json.dumps(results))
    err = one_line_error(["report", str(tmp_path)], capsys)
    assert "results.json" in err and "record 1" in err and "'iou'" in err


def test_a_study_file_that_is_not_utf8_is_one_line(tmp_path, capsys):
    (tmp_path / "latin.toml").write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    err = one_line_error(["study", str(tmp_path / "latin.toml"), "--dry-run"], capsys)
    assert "latin.toml" in err and "UTF-8" in err


# ---------------------------------------------------------------------------------------------
# Item 18: messages
# ---------------------------------------------------------------------------------------------


def test_depth_of_the_wrong_shape_says_its_shape(scene, tmp_path):
    folder, _ = scene
    np.savez(tmp_path / "d.npz", depth=np.ones((SIZE, SIZE, 3), np.float32))
    cams = camera_file(folder, tmp_path, [{"depth_path": "d.npz"}] * 3)
    with pytest.raises(InputError, match=r"shape \(64, 64, 3\)"):
        read_views(cams, masks=sorted((folder / "mask").glob("*.png")))


@pytest.mark.parametrize("text, want", [
    ("v 0 0 0\nv 1 0 0\nv 0 1.#INF 0\nf 1 2 3\n", "line 3: vertex coordinate '1.#INF' is not a finite number"),
    ("v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n", "NaN/inf coordinates (line 3: vertex coordinate 'inf'"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 99999999999999999999\n", "line 5: face index"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "line 4: face index 7 names no vertex"),
])
def test_a_bad_obj_says_what_is_wrong(tmp_path, capsys, text, want):
    from render.meshes import prepare_mesh

    (tmp_path / "bad.obj").write_text(text)
    with pytest.raises(InputError) as raised:
        prepare_mesh(tmp_path / "bad.obj")
    assert want in str(raised.value) and "bad.obj" in str(raised.value)


def test_a_sweep_whose_base_is_itself(tmp_path):
    from pipelines.sweep import load_sweep

    (tmp_path / "self.toml").write_text('name = "s"\nstudy = "self.toml"\n[[variants]]\nname = "baseline"\n')
    with pytest.raises(InputError, match="names this sweep file itself"):
        load_sweep(tmp_path / "self.toml")


def test_refine_says_kept_the_input_mesh_once(scene, tmp_path, capsys):
    folder, mesh = scene
    assert main(["refine", str(mesh), "--views", str(folder), "-o", str(tmp_path / "r.ply"), "--iterations", "0",
                 "--bound", "0.01", "--no-progress"]) == 0  # the mesh is outside so small a cube: kept the input
    assert capsys.readouterr().out.count("kept the input mesh") == 1


def test_reconstruct_pose_refinement_of_one_view_fails_before_inference(scene, tmp_path, monkeypatch, capsys):
    import recon.runs

    folder, _ = scene

    def no_model(*args, **kwargs):
        raise AssertionError("the model was loaded before the views were checked")

    monkeypatch.setattr(recon.runs, "load_model", no_model)
    (tmp_path / "run").mkdir()
    one = shutil.copy(folder / "img" / "000.png", tmp_path / "000.png")
    err = one_line_error(["reconstruct", "--run", str(tmp_path / "run"), str(one), "--cameras",
                          str(folder / "cameras.json"), "-o", str(tmp_path / "m.ply"), "--refine", "--refine-poses",
                          "--mask-background", "1,1,1"], capsys)
    assert "at least 2 views" in err
