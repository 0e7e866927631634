"""The renderer and the object-folder writer: geometry against the mesh, exported cameras, seeds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.ndimage import binary_dilation

from helpers_render import assert_images_close, coloured_boxes, distance_to_surface, lumpy_mesh, mask_hits, small_config
from render import cameras, layout, variant
from render.renderer import Renderer, depth_from_ray_distance
from render.viewpoints import ViewpointConfig, from_spherical
from render.writer import write_object_folder

W, H = 48, 40
#: An off-centre principal point on a non-square image: the hardest case for the conventions.
K_OFF = cameras.intrinsics_from_fov(50.0, W, H, principal_point=(22.5, 21.0))


@pytest.fixture(scope="module")
def renderer():
    return Renderer(small_config())


@pytest.fixture(scope="module")
def lumpy():
    return lumpy_mesh()


@pytest.fixture(scope="module")
def result(renderer, lumpy):
    return renderer.render(lumpy, seed=11, K=K_OFF)


@pytest.fixture(scope="module")
def surface(renderer, lumpy):
    """(normalized mesh, 4000 normalized surface points, 4000 original surface points)."""
    prepared = renderer.prepare(lumpy)
    mesh = trimesh.Trimesh(prepared.vertices.astype(float), prepared.faces, process=False)
    points = trimesh.sample.sample_surface(mesh, 4000, seed=0)[0]
    return mesh, points, points * prepared.scale + prepared.loc


@pytest.fixture(scope="module")
def folder(result, tmp_path_factory):
    return write_object_folder(result, tmp_path_factory.mktemp("out") / "meshes" / "lumpy")


def test_result_shapes(result):
    n = 3
    assert result.rgb.shape == (n, H, W, 3) and result.rgb.dtype == np.uint8
    assert result.mask.shape == (n, H, W) and result.mask.dtype == bool
    assert result.depth.shape == (n, H, W) and result.depth.dtype == np.float32
    assert result.normal.shape == (n, H, W, 3) and result.T.shape == (n, 3, 4) and result.K.shape == (n, 3, 3)
    assert result.image_size == (W, H)
    assert 0.05 < result.mask.mean() < 0.9
    assert np.all(result.depth[~result.mask] == 0) and np.all(result.depth[result.mask] > 0)


def _check_geometry(mask, depth, K, T, mesh, points):
    uv, _ = cameras.project(points, K, T)
    assert mask_hits(mask, uv).mean() >= 0.99
    world = cameras.unproject_depth(depth, K, T)[mask]
    assert distance_to_surface(mesh, world).mean() < 0.005  # object size is 1 (normalized)


def test_surface_points_in_mask_and_depth_on_surface(result, surface):
    mesh, points, _ = surface
    for k in range(len(result.T)):
        _check_geometry(result.mask[k], result.depth[k], result.K[k], result.T[k], mesh, points)


def test_normals_are_world_frame_unit_and_face_the_camera(result, surface):
    mesh = surface[0]
    for k in range(len(result.T)):
        m = result.mask[k]
        n = result.normal[k][m]
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-4)
        world = cameras.unproject_depth(result.depth[k], result.K[k], result.T[k])[m]
        _, _, tri = trimesh.proximity.closest_point(mesh, world)
        agree = np.abs(np.sum(n * mesh.face_normals[tri], axis=1))
        assert np.median(agree) > 0.999
        assert np.all(np.sum(n * (world - cameras.camera_center(result.T[k])), axis=1) <= 1e-6)


def test_depth_known_answer_on_a_plane():
    """A cube face at distance 1.5 facing the camera: z-depth is 1.5 at every pixel (not the ray length)."""
    cfg = small_config(width=33, height=33)
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    res = Renderer(cfg).render(cube, views=from_spherical([0.0], [0.0], [2.0]))
    m = res.mask[0]
    assert m.sum() > 100
    np.testing.assert_allclose(res.depth[0][m], 1.5, atol=1e-4)
    np.testing.assert_allclose(res.normal[0][m], np.tile([0.0, 0.0, 1.0], (m.sum(), 1)), atol=1e-4)
    # the silhouette is the projected square exactly: pixel centres inside [-0.5, 0.5]^2 at z=1.5
    uv = cameras.pixel_centers(33, 33)
    rays = cameras.pixel_rays(res.K[0], 33, 33) * 1.5
    inside = (np.abs(rays[..., 0]) < 0.5 - 1e-3) & (np.abs(rays[..., 1]) < 0.5 - 1e-3)
    outside = (np.abs(rays[..., 0]) > 0.5 + 1e-3) | (np.abs(rays[..., 1]) > 0.5 + 1e-3)
    assert m[inside].all() and not m[outside].any() and uv.shape == (33, 33, 2)


def test_depth_from_ray_distance_matches_naive():
    K = np.array([[30.0, 0, 10.0], [0, 30.0, 7.0], [0, 0, 1]])
    t = np.random.default_rng(0).uniform(0.5, 2.0, (6, 9))
    t[0, 0] = 0.0
    rays = cameras.pixel_rays(K, 9, 6)
    fast = depth_from_ray_distance(t, 1.0 / np.linalg.norm(rays, axis=-1), near_clip=0.01)
    for j in range(6):
        for i in range(9):
            d = np.linalg.solve(K, [i + 0.5, j + 0.5, 1.0])
            d /= np.linalg.norm(d)
            hit = (0.01 / d[2] + t[j, i]) * d  # the ray starts where it crosses the near plane z = 0.01
            assert fast[j, i] == pytest.approx(0.0 if t[j, i] == 0 else hit[2], abs=1e-6)


def test_seed_reproducibility(renderer):
    mesh = trimesh.creation.icosphere(subdivisions=2)
    a, b, c = (renderer.render(mesh, seed=s) for s in (3, 3, 4))
    assert_images_close(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth, b.depth)
    assert not np.allclose(a.T, c.T)
    same_views = renderer.render(mesh, views=a.viewpoints, seed=4)  # same poses, other noise seed
    assert not np.array_equal(same_views.rgb, a.rgb)


def test_render_does_not_depend_on_the_previous_object():
    """The first object of a fresh Renderer renders exactly as the same object after another one.

    (A Mitsuba scene built around an object renders it a few levels differently on edges than a
    buffer swap does; the Renderer therefore always swaps.)
    """
    cfg = small_config()
    first = Renderer(cfg).render(coloured_boxes(), seed=3)
    other = Renderer(cfg)
    other.render(lumpy_mesh(), seed=1)
    later = other.render(coloured_boxes(), seed=3)
    assert_images_close(first.rgb, later.rgb)  # the old behaviour differed by up to 8 levels
    np.testing.assert_array_equal(first.depth, later.depth)


def test_background_transparency_and_colours():
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.visual.face_colors = np.tile([255, 0, 0, 255], (len(mesh.faces), 1))
    views = ViewpointConfig(kind="ring", count=1, elevation_deg=0.0, distance=2.0)
    solid = Renderer(small_config(scene="uniform", background=(0.0, 0.0, 1.0), views=views)).render(mesh)
    bg = ~binary_dilation(solid.mask[0], iterations=3)  # the colour filter blurs 2 px across edges
    assert np.all(solid.rgb[0][bg][:, :2] < 30) and np.all(solid.rgb[0][bg][:, 2] > 230)  # blue background
    inner = solid.rgb[0][solid.mask[0]]
    assert inner[:, 0].mean() > 100 and inner[:, 1:].mean() < 20  # red object
    clear = Renderer(small_config(transparent=True, views=views)).render(mesh)
    assert clear.rgb.shape[-1] == 4
    assert np.all(clear.rgb[0][~binary_dilation(clear.mask[0], iterations=3)][:, 3] == 0) and np.median(clear.rgb[0][clear.mask[0]][:, 3]) == 255


def test_unknown_scene_template():
    from core.errors import InputError

    with pytest.raises(InputError, match="unknown scene template"):
        Renderer(small_config(scene="nope"))


# ------------------------------------------------------------------------------------------
# The object folder.
# ------------------------------------------------------------------------------------------


def test_object_folder_files(folder, result):
    assert layout.is_complete(folder)
    names = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}
    assert names == {p.relative_to(folder).as_posix() for p in layout.render_files(folder, 3)}
    img = np.asarray(Image.open(folder / "img" / "001.png"))
    np.testing.assert_array_equal(img, result.rgb[1])
    mask = np.asarray(Image.open(folder / "mask" / "001.png"))
    assert set(np.unique(mask)) <= {0, 255}
    np.testing.assert_array_equal(mask == 255, result.mask[1])
    normal = np.load(folder / "normal" / "001.npz")["normal"]
    assert normal.dtype == np.float16 and normal.shape == (H, W, 3)
    doc = json.loads((folder / "cameras.json").read_text())
    assert doc["frame"] == "opencv" and doc["image_size"] == [W, H] and doc["seed"] == 11
    assert doc["sampler"]["kind"] == "sphere" and len(doc["views"]) == 3
    np.testing.assert_allclose(doc["views"][2]["T"], result.T[2])


def test_cameras_npz_read_the_occnet_way(folder, surface):
    """Original-coordinate cameras: project original points; R' = R s, t' = t + R loc gives T."""
    mesh, _, original_points = surface
    cams = np.load(folder / "img" / "cameras.npz")
    doc = json.loads((folder / "cameras.json").read_text())
    loc, scale = np.array(doc["loc"]), doc["scale"]
    for k in range(3):
        world_mat, K = cams[f"world_mat_{k}"].astype(float), cams[f"camera_mat_{k}"].astype(float)
        mask = np.asarray(Image.open(folder / "mask" / f"{k:03d}.png")) == 255
        uv, _ = cameras.project(original_points, K, world_mat)
        assert mask_hits(mask, uv).mean() >= 0.99
        R, t = world_mat[:, :3], world_mat[:, 3]
        T = np.c_[R * scale, t + R @ loc]  # OccNet's fix_Rt_camera
        depth = np.load(folder / "depth" / f"{k:03d}.npz")["depth"]
        assert depth.dtype == np.float32
        world = cameras.unproject_depth(depth, K, T)[mask]
        assert distance_to_surface(mesh, world).mean() < 0.005


def test_transforms_json_nerfstudio(folder, surface):
    mesh, points, _ = surface
    doc = json.loads((folder / "transforms.json").read_text())
    assert doc["camera_model"] == "OPENCV" and (doc["w"], doc["h"]) == (W, H)
    K = np.array([[doc["fl_x"], 0, doc["cx"]], [0, doc["fl_y"], doc["cy"]], [0, 0, 1]])
    for frame in doc["frames"]:
        T = cameras.opencv_from_opengl(np.array(frame["transform_matrix"]))
        k = int(frame["file_path"].split("/")[-1][:3])
        mask = np.asarray(Image.open(folder / frame["mask_path"])) == 255
        depth = np.load(folder / "depth" / f"{k:03d}.npz")["depth"]
        _check_geometry(mask, depth, K, T, mesh, points)


# ------------------------------------------------------------------------------------------
# Variant selection.
# ------------------------------------------------------------------------------------------


def test_llvm_version_parsing_and_search(tmp_path):
    assert variant.llvm_major_version("/usr/lib/x86_64-linux-gnu/libLLVM-19.so") == 19
    assert variant.llvm_major_version("/usr/lib/x86_64-linux-gnu/libLLVM.so.18.1") == 18
    assert variant.llvm_major_version("/usr/lib/llvm-17/lib/libLLVM.so") == 17
    for name in ("libLLVM-14.so", "libLLVM-15.so", "libLLVM-16.so", "libLLVM-19.so"):
        (tmp_path / name).write_bytes(b"")
    assert variant.find_libllvm((str(tmp_path / "libLLVM-*.so"),)) == str(tmp_path / "libLLVM-19.so")
    (tmp_path / "libLLVM-16.so").unlink()
    (tmp_path / "libLLVM-19.so").unlink()
    assert variant.find_libllvm((str(tmp_path / "libLLVM-*.so"),)) is None


def test_user_llvm_14_is_refused(tmp_path):
    old = tmp_path / "libLLVM-14.so"
    old.write_bytes(b"")
    path, reason = variant.choose_llvm({"DRJIT_LIBLLVM_PATH": str(old)})
    assert path != str(old) and "LLVM 14" in reason and "ignored" in reason
    assert path is None or variant.llvm_major_version(path) >= 16  # the system's, if any
    good = tmp_path / "libLLVM-19.so"
    good.write_bytes(b"")
    assert variant.choose_llvm({"DRJIT_LIBLLVM_PATH": str(good)})[0] == str(good)


def test_fast_npz_matches_numpy(tmp_path):
    from render.writer import save_npz_fast

    arrays = {"depth": np.random.default_rng(0).random((5, 7), np.float32), "normal": np.ones((2, 3, 3), np.float16)}
    save_npz_fast(tmp_path / "fast.npz", **arrays)
    np.savez_compressed(tmp_path / "numpy.npz", **arrays)
    fast, ref = np.load(tmp_path / "fast.npz"), np.load(tmp_path / "numpy.npz")
    assert sorted(fast.files) == sorted(ref.files)
    for key in arrays:
        assert fast[key].dtype == ref[key].dtype
        np.testing.assert_array_equal(fast[key], ref[key])


def test_scalar_fallback_variant_matches_llvm(renderer, tmp_path):
    """The scalar_rgb fallback (own process: one variant per process) gives the same geometry."""
    if renderer.variant.variant == "scalar_rgb":
        pytest.skip("already running the scalar variant")
    import subprocess
    import sys

    mesh_path = tmp_path / "ball.ply"
    trimesh.creation.icosphere(subdivisions=2).export(mesh_path)
    script = (
        "import sys, numpy as np; from helpers_render import small_config; from render.renderer import Renderer;"
        "r = Renderer(small_config(variant='scalar_rgb')).render(sys.argv[1], seed=2);"
        "np.savez(sys.argv[2], depth=r.depth, mask=r.mask)"
    )
    env = {**__import__("os").environ, "PYTHONPATH": str(Path(__file__).parent)}
    subprocess.run([sys.executable, "-c", script, str(mesh_path), str(tmp_path / "scalar.npz")], check=True, env=env)
    scalar = np.load(tmp_path / "scalar.npz")
    llvm = renderer.render(mesh_path, seed=2)
    assert (scalar["mask"] != llvm.mask).mean() < 0.002
    both = scalar["mask"] & llvm.mask
    np.testing.assert_allclose(scalar["depth"][both], llvm.depth[both], atol=1e-4)


@pytest.mark.parametrize("change,message", [({"width": 0}, "width and height"), ({"spp": 0}, "spp"),
                                            ({"fov_deg": 190.0}, "fov_deg"), ({"background": (2.0, 0.0, 0.0)}, "background")])
def test_bad_render_settings(change, message):
    from core.errors import InputError

    with pytest.raises(InputError, match=message):
        Renderer(small_config(**change))


def test_is_complete_needs_every_file(folder, tmp_path):
    import shutil

    copy = tmp_path / "meshes" / "copy"
    shutil.copytree(folder, copy)
    assert layout.is_complete(copy)
    assert not layout.is_complete(copy, required=("points.npz",))
    (copy / "points.npz").write_bytes(b"")
    assert layout.is_complete(copy, required=("points.npz",))
    (copy / "normal" / "002.npz").unlink()
    assert not layout.is_complete(copy)
    (copy / "cameras.json").write_text("{")
    assert layout.num_views(copy) is None and not layout.is_complete(copy)
    assert [(c, m) for c, m, _ in layout.list_objects(tmp_path)] == [("meshes", "copy")]


def test_scene_template_without_an_integrator_names_the_missing_key(tmp_path):
    from core.errors import InputError
    from render.scene import load_template

    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"environment": {"type": "constant"}}))
    with pytest.raises(InputError, match="scene template has no 'integrator'"):
        load_template(str(path))
    path.write_text("{not json")
    with pytest.raises(InputError, match="bad scene template"):
        load_template(str(path))


def test_variant_preference_puts_the_gpu_first_when_there_is_one():
    from render.variant import preferred_variants

    available = ("scalar_rgb", "llvm_ad_rgb", "cuda_ad_rgb")
    assert preferred_variants(True, True, available) == ["cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb"]
    assert preferred_variants(True, False, available) == ["llvm_ad_rgb", "scalar_rgb"]
    assert preferred_variants(False, True, ("scalar_rgb", "llvm_ad_rgb")) == ["scalar_rgb"]
    assert preferred_variants(False, False, available) == ["scalar_rgb"]


def test_renders_repeat_bit_for_bit(renderer, lumpy):
    """The box pixel filter adds each sample into one pixel, so however Dr.Jit's threads split the
    work, a render repeats exactly (Mitsuba's Gaussian filter does not: see docs/conventions.md)."""
    assert renderer.config.pixel_filter == "box"
    first = renderer.render(lumpy, seed=5)
    for _ in range(3):
        again = renderer.render(lumpy, seed=5)
        np.testing.assert_array_equal(again.rgb, first.rgb)
        np.testing.assert_array_equal(again.depth, first.depth)
    mi = variant.mitsuba_module(renderer.config.variant or None)
    if mi.variant().startswith("scalar"):
        return
    from render import scene as scene_lib

    sensor = mi.load_dict(scene_lib.sensor_dict(64, 64, 45.0, 16, False, 1e-2, 1e3, "box"))
    scene = mi.load_dict({"type": "scene", "integrator": {"type": "path"}, "ball": {"type": "sphere", "center": [0, 0, 3], "radius": 0.5},
                          "light": {"type": "constant"}})
    floats = [np.array(mi.render(scene, sensor=sensor, seed=3)) for _ in range(8)]  # before any 8-bit rounding
    for image in floats[1:]:
        np.testing.assert_array_equal(image, floats[0])


def test_pixel_filter_is_checked_and_gaussian_still_renders(lumpy):
    from core.configs import apply_overrides
    from core.errors import InputError

    with pytest.raises(InputError, match="pixel_filter"):
        apply_overrides(small_config(), {"pixel_filter": "lanczos"})
    soft = Renderer(small_config(pixel_filter="gaussian")).render(lumpy, seed=5)
    sharp = Renderer(small_config()).render(lumpy, seed=5)
    assert soft.rgb.shape == sharp.rgb.shape and not np.array_equal(soft.rgb, sharp.rgb)
    np.testing.assert_array_equal(soft.mask, sharp.mask)  # the AOV pass never changes
