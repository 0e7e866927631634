"""Files for other tools (``--formats``): NeRF-synthetic, nerfstudio, a COLMAP text model, EXR.

Each format is read back with a reader written here from the format's own description (or with
pycolmap, COLMAP's own reader), and must give back our cameras and arrays.
"""

from __future__ import annotations

import json
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.ndimage import binary_dilation, binary_erosion

from helpers_dataset import make_tiny_dataset
from helpers_render import lumpy_mesh, small_config, write_meshes
from pipelines.cli import main
from render import cameras
from render.formats import FORMATS, format_problem
from render.formats.nerf_synthetic import split_views
from render.formats.points import MAX_POINTS
from render.renderer import Renderer
from render.viewpoints import ViewpointConfig
from render.writer import write_object_folder

ALL = tuple(FORMATS)
W, H = 48, 40
#: Per-view intrinsics that differ (focal lengths, off-centre principal points; the renderer needs fx = fy).
K_VARY = np.stack([cameras.intrinsics_from_fov(fov, W, H, principal_point=(22.5 + k, 21.0 - k))
                   for k, fov in enumerate((45.0, 50.0, 55.0))])


@pytest.fixture(scope="module")
def renderer():
    return Renderer(small_config(formats=ALL, views=ViewpointConfig(kind="sphere", count=8, distance=2.2)))


@pytest.fixture(scope="module")
def result(renderer):
    return renderer.render(lumpy_mesh(), seed=5)


@pytest.fixture(scope="module")
def folder(result, tmp_path_factory):
    return write_object_folder(result, tmp_path_factory.mktemp("out") / "meshes" / "lumpy", ALL)


# --- NeRF-synthetic ------------------------------------------------------------------------------


def read_nerf_synthetic(path: Path) -> list[dict]:
    """A NeRF-synthetic reader as the format describes it: ``camera_angle_x`` (horizontal fov,
    radians) gives the focal length of a centred pinhole unless ``fl_x``/``fl_y``/``cx``/``cy`` are
    given (per frame first, then at the top, as instant-ngp reads them); ``transform_matrix`` is
    camera-to-world with the camera looking down -z, y up (OpenGL/Blender); the image is
    ``file_path`` + ".png" relative to the JSON file's folder."""
    doc = json.loads(path.read_text())
    frames = []
    for frame in doc["frames"]:
        w, h = frame.get("w", doc.get("w")), frame.get("h", doc.get("h"))
        image = np.asarray(Image.open(path.parent / (frame["file_path"] + ".png")))
        if w is None:
            h, w = image.shape[:2]
        f = 0.5 * w / np.tan(0.5 * frame.get("camera_angle_x", doc["camera_angle_x"]))
        get = lambda key, default: frame.get(key, doc.get(key, default))  # noqa: E731
        K = np.array([[get("fl_x", f), 0, get("cx", w / 2)], [0, get("fl_y", f), get("cy", h / 2)], [0, 0, 1]])
        c2w = np.asarray(frame["transform_matrix"], float)
        c2w_opencv = c2w @ np.diag([1.0, -1.0, -1.0, 1.0])  # y up, z back -> y down, z forward
        frames.append({"K": K, "T": np.linalg.inv(c2w_opencv)[:3], "image": image, "name": frame["file_path"]})
    return frames


def test_nerf_synthetic_gives_back_our_cameras_and_rgba_images(result, folder):
    seen = {}
    for split in ("train", "val", "test"):
        for frame in read_nerf_synthetic(folder / f"transforms_{split}.json"):
            k = int(Path(frame["name"]).name)
            assert k not in seen, f"view {k} in two splits"
            seen[k] = split
            np.testing.assert_allclose(frame["K"], result.K[k], atol=1e-6)
            np.testing.assert_allclose(frame["T"], result.T[k], atol=1e-6)
            image = frame["image"]
            assert image.shape == (H, W, 4) and frame["name"].startswith("rgba/")
            alpha, mask = image[..., 3], result.mask[k]
            assert (alpha[~binary_dilation(mask)] == 0).all()  # transparent background
            assert (alpha[binary_erosion(mask)] == 255).mean() > 0.99  # opaque object (a sample may slip by)
            opaque = alpha == 255  # there the straight colour is the image over any background
            diff = np.abs(image[..., :3][opaque].astype(int) - result.rgb[k][opaque].astype(int))
            assert diff.max() <= 1
    assert seen == {0: "test", 4: "val", 1: "train", 2: "train", 3: "train", 5: "train", 6: "train", 7: "train"}
    doc = json.loads((folder / "transforms_train.json").read_text())
    assert "fl_x" not in doc["frames"][0]  # shared intrinsics are written once


def test_nerf_synthetic_per_frame_intrinsics_and_transparent_images(renderer, tmp_path):
    cfg = replace(renderer.config, transparent=True, views=ViewpointConfig(kind="sphere", count=3, distance=2.2))
    res = Renderer(cfg).render(lumpy_mesh(), seed=2, K=K_VARY)
    assert res.rgba is None  # the image is RGBA itself
    out = write_object_folder(res, tmp_path / "obj", ("nerf-synthetic",))
    splits = {split: read_nerf_synthetic(out / f"transforms_{split}.json") for split in ("train", "val", "test")}
    names = {split: [f["name"] for f in frames] for split, frames in splits.items()}
    assert names == {"train": ["img/001", "img/002"], "val": ["img/000", "img/001", "img/002"], "test": ["img/000"]}
    frames = [f for split in splits.values() for f in split]
    for frame in frames:
        k = int(Path(frame["name"]).name)
        assert frame["name"].startswith("img/") and not (out / "rgba").exists()
        np.testing.assert_allclose(frame["K"], K_VARY[k], atol=1e-6)
        np.testing.assert_allclose(frame["T"], res.T[k], atol=1e-6)


def test_views_split_by_index_deterministically():
    s = split_views(24)
    assert s["test"] == [0, 8, 16] and s["val"] == [4, 12, 20] and len(s["train"]) == 18
    assert sorted(s["train"] + s["val"] + s["test"]) == list(range(24))
    assert split_views(1) == {"train": [0], "val": [0], "test": [0]}
    assert split_views(5) == {"train": [1, 2, 3], "val": [4], "test": [0]}


# --- nerfstudio ----------------------------------------------------------------------------------


def test_nerfstudio_rgba_depth_png_mask_and_ply(result, folder):
    doc = json.loads((folder / "transforms.json").read_text())
    assert doc["ply_file_path"] == "points.ply" and doc["depth_unit_scale_factor"] == 1e-3
    for k, frame in enumerate(doc["frames"]):
        assert frame["file_path"] == f"rgba/{k:03d}.png" and frame["mask_path"] == f"mask/{k:03d}.png"
        T = np.linalg.inv(np.asarray(frame["transform_matrix"]) @ np.diag([1.0, -1.0, -1.0, 1.0]))[:3]
        np.testing.assert_allclose(T, result.T[k], atol=1e-6)
        with Image.open(folder / frame["depth_file_path"]) as png:
            assert png.mode in ("I;16", "I;16B", "I")  # 16-bit grayscale
            raw = np.asarray(png)
        assert raw.dtype.itemsize >= 2 and raw.max() > 255
        depth = raw.astype(np.float64) * doc["depth_unit_scale_factor"]
        assert np.abs(depth - result.depth[k]).max() <= 1e-3 and (raw[~result.mask[k]] == 0).all()
    ply = (folder / "points.ply").read_bytes()
    header, body = ply.split(b"end_header\n", 1)
    count = int(header.split(b"element vertex ")[1].split(b"\n")[0])
    vertex = np.frombuffer(body, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    assert len(vertex) == count == min(MAX_POINTS, int(result.mask.sum()))
    xyz = np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=1)
    assert np.abs(xyz).max() <= 0.5 + 1e-3  # on the normalized object (largest edge 1)


def test_without_a_nerfstudio_format_transforms_json_is_unchanged(result, tmp_path):
    out = write_object_folder(result, tmp_path / "obj", ("nerf-synthetic",))
    doc = json.loads((out / "transforms.json").read_text())
    assert doc["frames"][0]["file_path"] == "img/000.png" and doc["frames"][0]["mask_path"] == "mask/000.png"
    assert "depth_file_path" not in doc["frames"][0] and not (out / "depth" / "000.png").exists()
    out = write_object_folder(result, tmp_path / "ns", ("nerfstudio",))
    doc = json.loads((out / "transforms.json").read_text())
    assert "mask_path" not in doc["frames"][0] and "ply_file_path" not in doc  # both opt-in
    assert not (out / "transforms_train.json").exists()


# --- EXR -----------------------------------------------------------------------------------------


def exr_header(path: Path) -> dict[str, bytes | list[tuple[str, int]]]:
    """The attributes of an OpenEXR header (channels as (name, pixel type: 2 = FLOAT)), parsed from
    the file format's layout: magic, version, then name\\0 type\\0 size value ... \\0."""
    data = path.read_bytes()
    assert data[:4] == b"\x76\x2f\x31\x01"
    pos, attrs = 8, {}
    while data[pos] != 0:
        name_end = data.index(b"\0", pos)
        type_end = data.index(b"\0", name_end + 1)
        name, kind = data[pos:name_end].decode(), data[name_end + 1:type_end].decode()
        (size,) = struct.unpack("<i", data[type_end + 1:type_end + 5])
        value = data[type_end + 5:type_end + 5 + size]
        if kind == "chlist":
            channels, i = [], 0
            while value[i] != 0:
                end = value.index(b"\0", i)
                channels.append((value[i:end].decode(), struct.unpack("<i", value[end + 1:end + 5])[0]))
                i = end + 17
            value = channels
        attrs[name] = value
        pos = type_end + 5 + size
    return attrs


def test_exr_depth_and_normals_read_back_bit_exact_and_state_their_frame(result, folder):
    from render.formats.exr import read_exr

    rays = cameras.pixel_rays(result.K[2], W, H)
    for k in (0, 2):
        depth, meta, channels = read_exr(folder / "depth" / f"{k:03d}.exr")
        assert depth.dtype == np.float32 and np.array_equal(depth, result.depth[k]) and channels == ["Y"]
        world, meta_w, _ = read_exr(folder / "normal" / f"{k:03d}.exr")
        assert np.array_equal(world, result.normal[k].astype(np.float32)) and meta_w["frame"].startswith("world")
        camera, meta_c, channels = read_exr(folder / "normal_camera" / f"{k:03d}.exr")
        assert meta_c["frame"].startswith("camera: OpenCV") and channels == ["R", "G", "B"]
        m = result.mask[k]
        facing = np.einsum("hwc,hwc->hw", camera.astype(float), rays)[m]
        assert (facing < 0).all()  # camera-frame normals face the camera: n . ray < 0 at every pixel
        np.testing.assert_allclose(np.linalg.norm(camera[m], axis=-1), 1.0, atol=1e-5)
    header = exr_header(folder / "normal_camera" / "000.exr")
    assert [c for c, _ in header["channels"]] == ["B", "G", "R"] and {t for _, t in header["channels"]} == {2}
    assert b"OpenCV" in header["frame"] and b"world" in exr_header(folder / "normal" / "000.exr")["frame"]


# --- COLMAP --------------------------------------------------------------------------------------


def test_colmap_text_model_round_trips_through_pycolmap(result, folder):
    pycolmap = pytest.importorskip("pycolmap", reason="pycolmap is a dependency (pyproject.toml); pip install pycolmap")
    rec = pycolmap.Reconstruction(str(folder / "sparse" / "0"))
    assert len(rec.cameras) == 1 and len(rec.images) == len(result.K)
    for image_id, image in rec.images.items():
        k = int(image.name.split(".")[0])
        assert image_id == k + 1 and (folder / "img" / image.name).is_file()
        camera = rec.cameras[image.camera_id]
        assert camera.model.name == "PINHOLE" and (camera.width, camera.height) == (W, H)
        np.testing.assert_allclose(camera.calibration_matrix(), result.K[k], atol=1e-6)
        np.testing.assert_allclose(image.cam_from_world().matrix(), result.T[k], atol=1e-6)
    assert len(rec.points3D) == min(MAX_POINTS, int(result.mask.sum()))
    errors = []
    for point in list(rec.points3D.values())[::50]:  # each observation is the point's projection
        for element in point.track.elements:
            k = element.image_id - 1
            uv = rec.images[element.image_id].points2D[element.point2D_idx].xy
            x = result.K[k] @ (result.T[k][:, :3] @ point.xyz + result.T[k][:, 3])
            errors.append(np.abs(x[:2] / x[2] - uv).max())
            col, row = np.floor(uv).astype(int)
            assert result.mask[k][row, col]
    assert max(errors) < 1e-6


def test_quaternions_known_answers_and_round_trip():
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # +90 degrees about z
    np.testing.assert_allclose(cameras.quaternion_from_rotation(Rz), [c, 0, 0, s], atol=1e-12)
    np.testing.assert_allclose(cameras.quaternion_from_rotation(np.diag([1.0, -1.0, -1.0])), [0, 1, 0, 0], atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.normal(size=4)
        q = q / np.linalg.norm(q) * np.sign(q[0])
        R = cameras.rotation_from_quaternion(q)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(cameras.quaternion_from_rotation(R), q, atol=1e-10)


# --- the flag ------------------------------------------------------------------------------------


def test_formats_flag_default_none_and_bad_names(tmp_path, capsys):
    mesh = write_meshes(tmp_path / "in")["box"]
    small = ["--width", "16", "--height", "16", "--spp", "1", "--views.count", "2"]
    assert main(["render", str(mesh), "--out", str(tmp_path / "default"), *small]) == 0
    assert "formats for other tools: nerf-synthetic" in capsys.readouterr().out
    obj = next((tmp_path / "default").glob("*/*/cameras.json")).parent
    assert (obj / "transforms_train.json").is_file() and (obj / "rgba" / "000.png").is_file()
    assert json.loads((tmp_path / "default" / "render.json").read_text())["config"]["formats"] == ["nerf-synthetic"]
    assert main(["render", str(mesh), "--out", str(tmp_path / "none"), "--formats", "", *small]) == 0
    obj = next((tmp_path / "none").glob("*/*/cameras.json")).parent
    assert not (obj / "transforms_train.json").exists() and not (obj / "rgba").exists()
    capsys.readouterr()
    assert main(["render", str(mesh), "--out", str(tmp_path / "bad"), "--formats", "colmap,nerf_synthetic", *small]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'nerf_synthetic'" in err[0] and "known: nerf-synthetic, nerfstudio" in err[0]
    assert not (tmp_path / "bad").exists()
    assert format_problem(("exr", "exr")) and format_problem(ALL) is None


def test_dataset_make_writes_formats_on_request(tmp_path, capsys):
    pycolmap = pytest.importorskip("pycolmap")
    _, summary = make_tiny_dataset(tmp_path / "data", categories=("chair",), per_category=1, views=3, res=24,
                                   formats=("colmap", "exr"))
    assert summary["built"] == 1
    obj = next((tmp_path / "data").glob("chair/*/cameras.json")).parent
    assert len(pycolmap.Reconstruction(str(obj / "sparse" / "0")).images) == 3 and (obj / "depth" / "000.exr").is_file()
    assert not (obj / "transforms_train.json").exists()  # only the formats asked for
    from pipelines.dataset_check import check_dataset

    assert check_dataset(tmp_path / "data", progress=False) == {}  # the extra files are no problem
    from pipelines.dataset import DatasetConfig, dataset_id

    assert dataset_id(DatasetConfig(formats=("colmap",))) != dataset_id(DatasetConfig())  # other files, other id
    assert main(["dataset", "make", "--out", str(tmp_path / "bad"), "--formats", "ply"]) == 2
    assert "known: nerf-synthetic" in capsys.readouterr().err
