"""``3d43d import colmap | nerfstudio | nerf-synthetic``: our own renders written in each format in a
frame moved by a known similarity (with fx != fy and distortion where the format has them), imported
back; the true mesh mapped through normalization.json must score on the imported views, sit in the
unit cube, and the frames must round-trip. Bad input: one line each."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from PIL import Image, ImageDraw

from pipelines.cli import main
from render import cameras
from render.captures.capture import Lens, lens_from_params
from render.captures.undistort import pinhole_target, resample, resampling

SIZE = 256
VIEWS = 12
#: The capture's frame: x_capture = S_TRUE @ [x_normalized, 1] (scale 2.5, a rotation, a translation).
AXIS = np.array([0.3, 0.8, -0.5]) / np.linalg.norm([0.3, 0.8, -0.5])


def _rotation(axis: np.ndarray, angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


S_TRUE = cameras.similarity_matrix(2.5, _rotation(AXIS, 40.0), np.array([3.0, -1.0, 2.0]))
#: The lenses of the captures: fx != fy and OpenCV distortion (COLMAP, nerfstudio).
OPENCV_LENS = Lens("OPENCV", SIZE, SIZE, fx=300.0, fy=276.0, cx=131.0, cy=125.5, k1=-0.06, k2=0.01, p1=0.0015, p2=-0.001)


def textured_object(seed: int = 0, cells: int = 12, tile: int = 256) -> trimesh.Trimesh:
    """A bulged box, each face a grid with its own tile of a texture atlas of random discs (no UV seam
    inside a face), centred, its largest bounding-box edge 1 (the normalized frame)."""
    rng = np.random.default_rng(seed)
    atlas = Image.new("RGB", (3 * tile, 2 * tile), (110, 110, 110))
    draw = ImageDraw.Draw(atlas)
    for _ in range(2500):
        x, y, r = rng.uniform(0, 3 * tile), rng.uniform(0, 2 * tile), rng.uniform(3, 12)
        draw.ellipse((x - r, y - r, x + r, y + r), fill=tuple(int(v) for v in rng.integers(0, 256, 3)))
    half = np.array([0.6, 0.35, 0.45])
    s = np.linspace(-1.0, 1.0, cells + 1)
    a, b = np.meshgrid(s, s, indexing="ij")
    vertices, uvs, faces = [], [], []
    for f, (axis, sign) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)]):
        u_axis, v_axis = [d for d in range(3) if d != axis]
        p = np.zeros(a.shape + (3,))
        p[..., axis], p[..., u_axis], p[..., v_axis] = sign, a, b
        p = p.reshape(-1, 3)
        bulge = 1.0 + 0.12 * (1.0 - p[:, u_axis] ** 2) * (1.0 - p[:, v_axis] ** 2)
        p = p * half
        p[:, axis] *= bulge
        col, row = f % 3, f // 3
        uv = np.stack([(col + 0.5 + 0.48 * a.ravel()) / 3, 1 - (row + 0.5 + 0.48 * b.ravel()) / 2], axis=1)
        base = sum(len(v) for v in vertices)
        idx = np.arange((cells + 1) ** 2).reshape(cells + 1, cells + 1) + base
        quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
        tri = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
        corner = p[tri[0] - base]
        if np.cross(corner[1] - corner[0], corner[2] - corner[0])[axis] * sign < 0:  # outward
            tri = tri[:, ::-1]
        vertices.append(p)
        uvs.append(uv)
        faces.append(tri)
    v = np.concatenate(vertices)
    v = (v - 0.5 * (v.min(0) + v.max(0))) / (v.max(0) - v.min(0)).max()
    return trimesh.Trimesh(v, np.concatenate(faces), process=False,
                           visual=trimesh.visual.TextureVisuals(uv=np.concatenate(uvs), image=atlas))


def ring_views(n: int, elevations=(-10.0, 35.0), distance: float = 2.2):
    """Viewpoints on two rings around the object (half the views each), one below the equator: views
    from above only leave the visual hull open below the object (its box reaches too low)."""
    from render.viewpoints import from_spherical

    az = np.concatenate([np.linspace(0, 360, n - n // 2, endpoint=False), np.linspace(20, 380, n // 2, endpoint=False)])
    el = np.concatenate([np.full(n - n // 2, elevations[0]), np.full(n // 2, elevations[1])])
    return from_spherical(az, el, np.full(n, distance))


def render_rgba(mesh: trimesh.Trimesh, views, size: int = SIZE, spp: int = 4, fov: float = 50.0):
    """RGBA uint8 (N, H, W, 4) renders (alpha: coverage), K (3, 3), T (N, 3, 4) in the normalized frame."""
    from render.renderer import RenderConfig, Renderer

    renderer = Renderer(RenderConfig(width=size, height=size, spp=spp, fov_deg=fov, transparent=True))
    result = renderer.render(mesh, views=views)
    assert np.allclose(result.loc, 0, atol=1e-6) and abs(result.scale - 1) < 1e-6  # kept the frame
    return result.rgb, renderer.default_K, result.T


def undistort_points(xd: np.ndarray, yd: np.ndarray, lens: Lens) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of render.cameras.distort_normalized (fixed-point iteration, to 1e-12)."""
    x, y = xd.copy(), yd.copy()
    for _ in range(100):
        dx, dy = cameras.distort_normalized(x, y, lens.k1, lens.k2, lens.k3, lens.p1, lens.p2)
        x, y = x - (dx - xd), y - (dy - yd)
    return x, y


def through_lens(rgba: np.ndarray, K: np.ndarray, lens: Lens) -> np.ndarray:
    """What ``lens`` sees of a pinhole image ``rgba`` (H, W, 4) of intrinsics K (bilinear)."""
    from scipy.ndimage import map_coordinates

    u, v = np.meshgrid(np.arange(lens.width) + 0.5, np.arange(lens.height) + 0.5)
    x, y = undistort_points((u - lens.cx) / lens.fx, (v - lens.cy) / lens.fy, lens)
    cols, rows = K[0, 0] * x + K[0, 2] - 0.5, K[1, 1] * y + K[1, 2] - 0.5
    out = np.stack([map_coordinates(rgba[..., c].astype(float), [rows, cols], order=1, mode="constant")
                    for c in range(rgba.shape[-1])], axis=-1)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """The textured object (normalized) rendered in VIEWS views, and its capture-frame cameras."""
    tmp = tmp_path_factory.mktemp("captures")
    mesh = textured_object()
    rgba, K, T = render_rgba(mesh, ring_views(VIEWS))
    T_capture = cameras.extrinsics_through(T, S_TRUE)
    return {"tmp": tmp, "mesh": mesh, "rgba": rgba, "K": K, "T": T, "T_capture": T_capture}


def write_colmap_text(folder, lens: Lens, T: np.ndarray, names: list[str], points: np.ndarray | None = None,
                      model: str = "OPENCV", params: list[float] | None = None) -> None:
    """A COLMAP text model (cameras.txt, images.txt, points3D.txt) from the format's documentation:
    quaternion qw qx qy qz and t of cam_from_world, one camera."""
    from scipy.spatial.transform import Rotation

    folder.mkdir(parents=True, exist_ok=True)
    params = params if params is not None else [lens.fx, lens.fy, lens.cx, lens.cy, lens.k1, lens.k2, lens.p1, lens.p2]
    (folder / "cameras.txt").write_text(f"# camera list\n1 {model} {lens.width} {lens.height} "
                                        + " ".join(repr(float(p)) for p in params) + "\n")
    lines = ["# image list"]
    for k, (T_k, name) in enumerate(zip(T, names)):
        x, y, z, w = Rotation.from_matrix(T_k[:, :3]).as_quat()
        numbers = " ".join(repr(float(v)) for v in (w, x, y, z, *T_k[:, 3]))
        lines += [f"{k + 1} {numbers} 1 {name}", ""]
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    rows = [f"{i + 1} " + " ".join(repr(float(v)) for v in p) + " 128 128 128 0.5"
            for i, p in enumerate(points if points is not None else [])]
    (folder / "points3D.txt").write_text("\n".join(["# points"] + rows) + "\n")


def check_import(scene, out, capsys, min_iou: float = 0.97) -> dict:
    """The imported object folder passes: the true mesh through normalization.json scores, sits in
    the unit cube; the frames round-trip; returns normalization.json."""
    norm = json.loads((out / "normalization.json").read_text())
    M, M_inv = np.array(norm["capture_to_normalized"]), np.array(norm["normalized_to_capture"])
    assert np.allclose(M @ M_inv, np.eye(4), atol=1e-9)
    points = np.random.default_rng(1).uniform(-5, 5, (100, 3))
    back = cameras.transform_points(M_inv, cameras.transform_points(M, points))
    assert np.abs(back - points).max() < 1e-6
    assert np.allclose(M[:3, :3], norm["scale"] * np.array(norm["rotation"]), atol=1e-12)
    vertices = cameras.transform_points(M @ S_TRUE, np.asarray(scene["mesh"].vertices))  # normalized -> capture -> ours
    low, high = vertices.min(0), vertices.max(0)
    assert abs((high - low).max() - 1.0) <= 0.1, (low, high)
    assert np.abs(0.5 * (low + high)).max() <= 0.05, (low, high)
    mesh_path = out.parent / f"{out.name}_truth.ply"
    trimesh.Trimesh(vertices, scene["mesh"].faces, process=False).export(mesh_path)
    score_path = out.parent / f"{out.name}_score.json"
    capsys.readouterr()
    assert main(["score", str(mesh_path), "--views", str(out), "--inputs", "sil", "--json", str(score_path)]) == 0
    score = json.loads(score_path.read_text())
    assert score["mask_iou"] >= min_iou and min(v["mask_iou"] for v in score["views"]) >= min_iou - 0.02, score
    return norm


# ---------------------------------------------------------------------------------------------
# Conversions
# ---------------------------------------------------------------------------------------------


def test_similarity_and_extrinsics_round_trip():
    T = cameras.look_at(np.array([1.0, 2.0, 3.0]))
    T_c = cameras.extrinsics_through(T, S_TRUE)
    back = cameras.extrinsics_through(T_c, cameras.similarity_inverse(S_TRUE))
    assert np.abs(back - T).max() < 1e-12
    points = np.random.default_rng(0).uniform(-0.5, 0.5, (50, 3))
    uv, z = cameras.project(points, np.eye(3), T)
    uv_c, z_c = cameras.project(cameras.transform_points(S_TRUE, points), np.eye(3), T_c)
    assert np.abs(uv - uv_c).max() < 1e-9 and np.allclose(z_c, 2.5 * z)  # same pixels, distances scaled
    s, R, t = cameras.similarity_parts(S_TRUE)
    assert abs(s - 2.5) < 1e-12 and np.allclose(R @ R.T, np.eye(3)) and np.allclose(t, [3, -1, 2])
    up = cameras.rotation_between(np.array([0.2, -1.0, 0.1]), np.array([0.0, 1.0, 0.0]))
    assert np.allclose(up @ (np.array([0.2, -1.0, 0.1]) / np.linalg.norm([0.2, -1.0, 0.1])), [0, 1, 0])
    assert np.allclose(cameras.rotation_between(np.array([0, -1.0, 0]), np.array([0, 1.0, 0])) @ [0, -1, 0], [0, 1, 0])


@pytest.mark.parametrize("model, params", [
    ("SIMPLE_PINHOLE", [280.0, 120.0, 130.0]),
    ("PINHOLE", [280.0, 300.0, 120.0, 130.0]),
    ("SIMPLE_RADIAL", [280.0, 120.0, 130.0, -0.1]),
    ("RADIAL", [280.0, 120.0, 130.0, -0.1, 0.02]),
    ("OPENCV", [280.0, 300.0, 120.0, 130.0, -0.1, 0.02, 0.003, -0.002]),
])
def test_lens_models_project_as_pycolmap_does(model, params):
    """Each COLMAP model read into a Lens projects camera points where pycolmap's camera does."""
    pycolmap = pytest.importorskip("pycolmap")
    lens = lens_from_params(model, 256, 240, params, "cameras.txt", "camera 1")
    camera = pycolmap.Camera.create_from_model_name(1, model, 1.0, 256, 240)
    camera.params = params
    points = np.random.default_rng(2).uniform([-0.5, -0.5, 1.0], [0.5, 0.5, 2.0], (200, 3))
    expected = np.asarray(camera.img_from_cam(points))
    xd, yd = cameras.distort_normalized(points[:, 0] / points[:, 2], points[:, 1] / points[:, 2],
                                        lens.k1, lens.k2, lens.k3, lens.p1, lens.p2)
    assert np.abs(np.stack([lens.fx * xd + lens.cx, lens.fy * yd + lens.cy], 1) - expected).max() < 1e-9


def test_resampling_to_square_pixels_sees_the_same_rays():
    """The pinhole target of a distorted fx != fy lens: f = max(fx, fy), the same field of view; a
    point the target sees at (u, v) is read where the lens images it."""
    K, size = pinhole_target(OPENCV_LENS)
    assert K[0, 0] == K[1, 1] == 300.0 and size == (256, round(256 * 300 / 276))
    plan = resampling(OPENCV_LENS)
    lens = OPENCV_LENS
    for point in ([0.1, -0.07, 1.0], [-0.3, 0.25, 1.2], [0.0, 0.0, 2.0]):
        uv, _ = cameras.project(np.array([point]), K, np.eye(3, 4))
        u, v = uv[0]
        xd, yd = cameras.distort_normalized(np.array(point[0] / point[2]), np.array(point[1] / point[2]),
                                            lens.k1, lens.k2, lens.k3, lens.p1, lens.p2)
        want_row, want_col = lens.fy * yd + lens.cy - 0.5, lens.fx * xd + lens.cx - 0.5
        # the plan holds the source position of each target pixel centre: interpolate it at (u, v)
        i, j = int(np.floor(u - 0.5)), int(np.floor(v - 0.5))
        fu, fv = u - 0.5 - i, v - 0.5 - j
        for grid, want in ((plan.rows, want_row), (plan.cols, want_col)):
            cell = grid[j:j + 2, i:i + 2]
            got = (1 - fv) * ((1 - fu) * cell[0, 0] + fu * cell[0, 1]) + fv * ((1 - fu) * cell[1, 0] + fu * cell[1, 1])
            assert abs(got - want) < 2e-3, (point, got, want)
    ramp = np.tile(np.arange(256, dtype=np.float32), (256, 1))  # the value is the column index
    inside = (plan.cols > 0) & (plan.cols < 255) & (plan.rows > 0) & (plan.rows < 255)
    assert np.abs(resample(ramp, plan)[inside] - plan.cols[inside]).max() < 1e-3
    assert (resample(ramp + 1, plan)[~inside & ((plan.cols < -0.5) | (plan.cols > 255.5))] == 0).all()


# ---------------------------------------------------------------------------------------------
# Importers
# ---------------------------------------------------------------------------------------------


def test_import_colmap_with_distortion_and_masks(scene, capsys):
    tmp = scene["tmp"] / "colmap"
    (tmp / "images").mkdir(parents=True)
    (tmp / "masks").mkdir()
    names = []
    for k in range(VIEWS):
        seen = through_lens(scene["rgba"][k], scene["K"], OPENCV_LENS)
        names.append(f"shot_{k:02d}.jpg")
        Image.fromarray(seen[..., :3]).save(tmp / "images" / names[-1], quality=95)
        Image.fromarray(np.where(seen[..., 3] >= 128, 255, 0).astype(np.uint8)).save(tmp / "masks" / f"shot_{k:02d}.png")
    write_colmap_text(tmp / "text", OPENCV_LENS, scene["T_capture"], names)
    import pycolmap

    (tmp / "binary").mkdir()
    pycolmap.Reconstruction(str(tmp / "text")).write_binary(str(tmp / "binary"))
    out = tmp / "object"
    assert main(["import", "colmap", str(tmp / "binary"), "--images", str(tmp / "images"), "--masks", str(tmp / "masks"),
                 "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert f"imported {VIEWS} views" in printed and f"{VIEWS} resampled" in printed
    assert "centre and scale from the visual hull" in printed and "the mean camera up" in printed
    meta = json.loads((out / "cameras.json").read_text())
    K = np.array(meta["views"][0]["K"])
    assert K[0, 0] == K[1, 1] == 300.0 and meta["image_size"] == [256, 278]
    assert meta["views"][3]["source"] == names[3]
    check_import(scene, out, capsys)
    from render.captures.colmap import read_colmap

    binary, text = read_colmap(tmp / "binary", tmp / "images"), read_colmap(tmp / "text", tmp / "images")
    assert binary.names == text.names == names and binary.lenses == text.lenses == [OPENCV_LENS] * VIEWS
    assert np.abs(binary.T - scene["T_capture"]).max() < 1e-9 and np.abs(text.T - binary.T).max() < 1e-12
    # the up rotation: the composed similarity turns about +y only (the rings' mean up is the object's +y)
    norm = json.loads((out / "normalization.json").read_text())
    composed = np.array(norm["capture_to_normalized"]) @ S_TRUE
    assert np.allclose(composed[:3, :3] @ [0, 1, 0], [0, composed[1, 1], 0], atol=1e-6)


def test_import_nerfstudio_rgba_fx_fy_and_distortion(scene, capsys):
    tmp = scene["tmp"] / "nerfstudio"
    (tmp / "images").mkdir(parents=True)
    frames = []
    lens = OPENCV_LENS
    for k in range(VIEWS):
        Image.fromarray(through_lens(scene["rgba"][k], scene["K"], lens)).save(tmp / "images" / f"frame_{k:05d}.png")
        frames.append({"file_path": f"images/frame_{k:05d}.png",
                       "transform_matrix": cameras.opengl_camera_to_world(scene["T_capture"][k]).tolist()})
    doc = {"camera_model": "OPENCV", "w": SIZE, "h": SIZE, "fl_x": lens.fx, "fl_y": lens.fy, "cx": lens.cx,
           "cy": lens.cy, "k1": lens.k1, "k2": lens.k2, "p1": lens.p1, "p2": lens.p2, "frames": frames}
    (tmp / "transforms.json").write_text(json.dumps(doc))
    out = tmp / "object"
    assert main(["import", "nerfstudio", str(tmp / "transforms.json"), "--out", str(out), "--no-progress"]) == 0
    assert "masks: alpha" in capsys.readouterr().out
    check_import(scene, out, capsys)
    with Image.open(out / "img" / "000.png") as im:
        assert im.mode == "RGBA"  # the alpha kept

    # the same capture with the masks in a folder, and a given up and scale
    (tmp / "masks").mkdir()
    for k in range(VIEWS):
        with Image.open(tmp / "images" / f"frame_{k:05d}.png") as im:
            Image.fromarray(np.where(np.asarray(im)[..., 3] >= 128, 255, 0).astype(np.uint8)).save(
                tmp / "masks" / f"frame_{k:05d}.png")
    up = S_TRUE[:3, :3] @ [0, 1, 0]
    given = tmp / "given"
    assert main(["import", "nerfstudio", str(tmp / "transforms.json"), "--masks", str(tmp / "masks"), "--out",
                 str(given), "--up", ",".join(map(str, up)), "--scale", "0.4", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "masks: files" in printed and "(given)" in printed and "scale given" in printed
    norm = json.loads((given / "normalization.json").read_text())
    assert abs(norm["scale"] - 0.4) < 1e-12
    composed = np.array(norm["capture_to_normalized"]) @ S_TRUE  # the true up and scale 1/2.5 given:
    assert np.allclose(composed[:3, :3] @ [0, 1, 0], [0, 1, 0], atol=1e-9)  # a turn about +y, scale 1
    assert np.allclose(composed[:3, :3] @ composed[:3, :3].T, np.eye(3), atol=1e-9)


def test_import_colmap_without_masks_from_sparse_points(scene, capsys, tmp_path):
    """No masks: the centre and scale come from COLMAP's points (here samples of the true surface);
    the object folder then has no mask/ (score --inputs rgb derives the masks)."""
    (tmp_path / "images").mkdir()
    names = [f"{k:03d}.png" for k in range(VIEWS)]
    for k, name in enumerate(names):  # opaque photos over white
        alpha = scene["rgba"][k, ..., 3:4] / 255.0
        Image.fromarray(np.round(scene["rgba"][k, ..., :3] * alpha + 255 * (1 - alpha)).astype(np.uint8)).save(
            tmp_path / "images" / name)
    surface = trimesh.sample.sample_surface(scene["mesh"], 3000, seed=0)[0]
    lens = Lens("PINHOLE", SIZE, SIZE, scene["K"][0, 0], scene["K"][1, 1], scene["K"][0, 2], scene["K"][1, 2])
    write_colmap_text(tmp_path / "model", lens, scene["T_capture"], names, cameras.transform_points(S_TRUE, surface),
                      model="PINHOLE", params=[lens.fx, lens.fy, lens.cx, lens.cy])
    out = tmp_path / "object"
    assert main(["import", "colmap", str(tmp_path / "model"), "--images", str(tmp_path / "images"), "--out", str(out),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "masks: none" in printed and "3,000 sparse points" in printed
    assert not (out / "mask").exists() and "mask_path" not in json.loads((out / "transforms.json").read_text())["frames"][0]
    M = np.array(json.loads((out / "normalization.json").read_text())["capture_to_normalized"])
    vertices = cameras.transform_points(M @ S_TRUE, np.asarray(scene["mesh"].vertices))
    low, high = vertices.min(0), vertices.max(0)
    assert abs((high - low).max() - 1.0) <= 0.1 and np.abs(0.5 * (low + high)).max() <= 0.05, (low, high)
    # --bbox: the true box in the capture's frame gives the true normalization exactly
    corners = cameras.transform_points(S_TRUE, np.array([[x, y, z] for x in (-.5, .5) for y in (-.5, .5) for z in (-.5, .5)]))
    box = ",".join(map(str, [*corners.min(0), *corners.max(0)]))
    assert main(["import", "colmap", str(tmp_path / "model"), "--images", str(tmp_path / "images"), "--out",
                 str(tmp_path / "boxed"), "--bbox", box, "--no-progress"]) == 0
    assert "from the given --bbox" in capsys.readouterr().out
    centre = cameras.transform_points(np.array(json.loads((tmp_path / "boxed" / "normalization.json").read_text())
                                               ["capture_to_normalized"]), S_TRUE[None, :3, 3])
    assert np.abs(centre).max() < 1e-9  # the box's middle (the true origin) is the origin


@pytest.fixture(scope="module")
def synthetic(scene):
    """The renders as a NeRF-synthetic capture (RGBA, camera_angle_x, file_path without extension),
    imported: (the object folder, what the command printed)."""
    import contextlib
    import io

    tmp = scene["tmp"] / "synthetic"
    (tmp / "train").mkdir(parents=True)
    frames = []
    for k in range(VIEWS):
        Image.fromarray(scene["rgba"][k]).save(tmp / "train" / f"r_{k}.png")
        frames.append({"file_path": f"./train/r_{k}", "rotation": 0.0,
                       "transform_matrix": cameras.opengl_camera_to_world(scene["T_capture"][k]).tolist()})
    angle = 2 * math.atan(0.5 * SIZE / scene["K"][0, 0])
    (tmp / "transforms_train.json").write_text(json.dumps({"camera_angle_x": angle, "frames": frames}))
    out = tmp / "object"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["import", "nerf-synthetic", str(tmp / "transforms_train.json"), "--out", str(out),
                     "--no-progress"]) == 0
    return out, printed.getvalue()


def test_import_nerf_synthetic(scene, synthetic, capsys):
    out, printed = synthetic
    assert "0 resampled" in printed and "masks: alpha" in printed
    meta = json.loads((out / "cameras.json").read_text())
    assert np.allclose(meta["views"][0]["K"], scene["K"], atol=1e-9)
    # the imported cameras are the true ones moved by (our normalization) o (the capture's similarity)
    composed = np.array(json.loads((out / "normalization.json").read_text())["capture_to_normalized"]) @ S_TRUE
    expected = cameras.extrinsics_through(scene["T"], composed)
    assert np.abs(np.array([v["T"] for v in meta["views"]]) - expected).max() < 1e-6
    check_import(scene, out, capsys, min_iou=0.98)


@pytest.mark.slow
def test_reconstruct_and_refine_write_the_capture_frame(scene, synthetic, capsys, monkeypatch, tmp_path):
    """--frame capture (default): the mesh lines up with the capture; the normalized one beside it
    (a stand-in sphere model: the frames are what is tested)."""
    import recon.runs
    from helpers_eval import SphereModel, stand_in_loader

    out = synthetic[0]
    monkeypatch.setattr(recon.runs, "load_model", stand_in_loader({"run": SphereModel()}, image_size=16))
    (tmp_path / "run").mkdir()
    images = sorted(str(p) for p in (out / "img").glob("*.png"))
    mesh = tmp_path / "mesh.ply"
    assert main(["reconstruct", "--run", str(tmp_path / "run"), *images, "--cameras", str(out / "cameras.json"),
                 "--extraction.resolution_0", "8", "--extraction.upsampling_steps", "1", "-o", str(mesh)]) == 0
    normalized = trimesh.load(tmp_path / "mesh.normalized.ply")
    in_capture = trimesh.load(mesh)
    M_inv = np.array(json.loads((out / "normalization.json").read_text())["normalized_to_capture"])
    assert np.abs(cameras.transform_points(M_inv, normalized.vertices) - in_capture.vertices).max() < 1e-5
    assert np.abs(normalized.vertices).max() < 0.6 and np.abs(in_capture.vertices - S_TRUE[:3, 3]).max() < 2.0

    refined = tmp_path / "refined.ply"
    capsys.readouterr()
    assert main(["refine", str(mesh), "--views", str(out), "-o", str(refined), "--iterations", "0", "--refine-poses",
                 "--poses.iterations_before", "1", "--resolution", "32", "--vertex_budget", "300", "--no-progress"]) == 0
    assert "capture frame" in capsys.readouterr().out
    capture_cams = json.loads((tmp_path / "refined.capture.cameras.json").read_text())
    assert capture_cams["coordinates"] == "capture" and len(capture_cams["views"]) == VIEWS
    T0 = np.array(capture_cams["views"][0]["T"])  # view 0 is the reference: the capture's own camera
    assert np.abs(T0 - scene["T_capture"][0]).max() < 1e-6
    assert np.abs(trimesh.load(tmp_path / "refined.normalized.ply").vertices).max() < 0.6
    assert main(["refine", str(tmp_path / "mesh.normalized.ply"), "--views", str(out), "-o", str(tmp_path / "n.ply"),
                 "--iterations", "0", "--frame", "normalized", "--resolution", "32", "--no-progress"]) == 0
    assert np.allclose(trimesh.load(tmp_path / "n.ply").vertices, normalized.vertices, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# Bad input: one line each
# ---------------------------------------------------------------------------------------------


def _error(argv, capsys) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and len(err.splitlines()) == 1, err
    return err


def test_bad_captures_are_one_line_errors(scene, capsys, tmp_path):
    images = tmp_path / "images"
    images.mkdir()
    names = [f"{k}.png" for k in range(4)]
    for k, name in enumerate(names[:3]):
        Image.fromarray(scene["rgba"][k]).save(images / name)
    lens = Lens("PINHOLE", SIZE, SIZE, scene["K"][0, 0], scene["K"][1, 1], SIZE / 2, SIZE / 2)
    write_colmap_text(tmp_path / "fisheye", lens, scene["T_capture"][:3], names[:3], model="OPENCV_FISHEYE",
                      params=[300, 300, 128, 128, 0.1, 0, 0, 0])
    err = _error(["import", "colmap", str(tmp_path / "fisheye"), "--images", str(images), "--out", str(tmp_path / "o"), "--no-progress"], capsys)
    assert "OPENCV_FISHEYE" in err and "not supported" in err
    write_colmap_text(tmp_path / "missing", lens, scene["T_capture"][:4], names)
    err = _error(["import", "colmap", str(tmp_path / "missing"), "--images", str(images), "--out", str(tmp_path / "o"), "--no-progress"], capsys)
    assert "1 of 4 images" in err and "3.png" in err

    masks = tmp_path / "masks"
    masks.mkdir()
    for name in names[:3]:
        Image.fromarray(np.zeros((SIZE // 2, SIZE // 2), np.uint8)).save(masks / name)
    write_colmap_text(tmp_path / "three", lens, scene["T_capture"][:3], names[:3])
    err = _error(["import", "colmap", str(tmp_path / "three"), "--images", str(images), "--masks", str(masks),
                  "--out", str(tmp_path / "o"), "--no-progress"], capsys)
    assert "the mask is 128x128, its image 0.png 256x256" in err
    for k, name in enumerate(names[:3]):  # each mask a different corner blob: no common point
        mask = np.zeros((SIZE, SIZE), np.uint8)
        mask[[slice(0, 40), slice(216, 256), slice(0, 40)][k], [slice(0, 40), slice(0, 40), slice(216, 256)][k]] = 255
        Image.fromarray(mask).save(masks / name)
    err = _error(["import", "colmap", str(tmp_path / "three"), "--images", str(images), "--masks", str(masks),
                  "--out", str(tmp_path / "o"), "--no-progress"], capsys)
    assert "masks do not overlap" in err and "visual hull is empty" in err

    frames = [{"file_path": f"images/{name}", "transform_matrix": cameras.opengl_camera_to_world(T).tolist()}
              for name, T in zip(names[:3], scene["T_capture"])]
    (tmp_path / "transforms.json").write_text(json.dumps({"frames": frames}))
    err = _error(["import", "nerfstudio", str(tmp_path / "transforms.json"), "--out", str(tmp_path / "o"), "--no-progress"], capsys)
    assert "frame 0 has no intrinsics" in err and "camera_angle_x" in err
    (tmp_path / "rgb").mkdir()
    for name in names[:3]:
        Image.fromarray(np.asarray(Image.open(images / name))[..., :3]).save(tmp_path / "rgb" / name)
    frames = [{**f, "file_path": f["file_path"].replace("images/", "rgb/")} for f in frames]
    (tmp_path / "rgb.json").write_text(json.dumps({"camera_angle_x": 0.8, "frames": frames}))
    err = _error(["import", "nerfstudio", str(tmp_path / "rgb.json"), "--out", str(tmp_path / "o"), "--no-progress"], capsys)
    assert "cannot normalize" in err and "no masks" in err
    assert not (tmp_path / "o").exists() and not list(tmp_path.glob(".o.*"))  # nothing half-written
