"""Vertex colours projected from posed images (visibility-aware) and coloured mesh files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from core.errors import InputError
from helpers_refine import renderer
from render import cameras
from render.inverse.colours import project_vertex_colours, write_mesh
from render.inverse.observations import ObservedViews
from render.meshes import srgb_to_linear

SIZE = 48
RED, BLUE = (0.9, 0.1, 0.1), (0.1, 0.2, 0.9)


def _slab(extents, centre, colour, subdivisions: int) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=extents)
    for _ in range(subdivisions):  # vertices inside the faces, not only at the corners
        box = box.subdivide()
    box.apply_translation(centre)
    box.visual.face_colors = [int(255 * c) for c in colour] + [255]
    return box


def occluder_scene() -> tuple[trimesh.Trimesh, np.ndarray]:
    """A blue back plate and, in front of it (+z), a small red plate; already normalized (largest
    edge 1, centred). Returns the mesh and a (V,) bool: the vertex belongs to the red plate."""
    back = _slab((1.0, 1.0, 0.1), (0.0, 0.0, -0.3), BLUE, 3)
    front = _slab((0.4, 0.4, 0.1), (0.0, 0.0, 0.3), RED, 2)
    mesh = trimesh.util.concatenate([back, front])
    return mesh, np.arange(len(mesh.vertices)) >= len(back.vertices)


def rendered_views(mesh: trimesh.Trimesh, azimuths, elevations) -> ObservedViews:
    """The mesh rendered by our renderer (render.renderer, studio lighting) as ObservedViews."""
    from render.renderer import RenderConfig, Renderer
    from render.viewpoints import from_spherical

    config = RenderConfig(width=SIZE, height=SIZE, spp=8, fov_deg=45.0)
    result = Renderer(config).render(mesh, views=from_spherical(np.array(azimuths, float), np.array(elevations, float),
                                                                np.full(len(azimuths), 2.2)))
    np.testing.assert_allclose(result.loc, 0.0, atol=1e-9)  # the scene is normalized: its frame is kept
    return ObservedViews(result.K, result.T, result.mask.astype(np.float32), result.depth,
                         tuple(f"{k:03d}" for k in range(len(azimuths))),
                         rgb=srgb_to_linear(result.rgb / 255.0).astype(np.float32))


@pytest.fixture(scope="module")
def scene():
    return occluder_scene()


def _is_red(colors: np.ndarray, margin: float = 0.05) -> np.ndarray:
    return colors[:, 0] > colors[:, 2] + margin


def _is_blue(colors: np.ndarray, margin: float = 0.05) -> np.ndarray:
    return colors[:, 2] > colors[:, 0] + margin


def test_rendered_two_colour_scene_gives_each_vertex_its_colour(scene):
    mesh, red = scene
    views = rendered_views(mesh, [0.0, 50.0, -50.0], [0.0, 25.0, -20.0])
    colors, seen = project_vertex_colours(mesh.vertices, mesh.faces, views, renderer())
    assert colors.shape == (len(mesh.vertices), 3) and colors.dtype == np.float32
    assert 0.0 <= colors.min() and colors.max() <= 1.0
    v = mesh.vertices
    fronts = np.where(red, v[:, 2] > 0.34, v[:, 2] > -0.26)  # the plates' faces towards the cameras (+z)
    assert seen[fronts].all()
    fronts &= np.abs(v[:, :2]).max(axis=1) < np.where(red, 0.19, 0.49)  # their insides, off the rims
    assert _is_red(colors[red & fronts], 0.4).all() and _is_blue(colors[~red & fronts], 0.4).all()
    # the thin sides' vertices are seen on edges only, where pixels blend in the white background:
    # they may be pale, but none takes the other plate's hue
    assert _is_red(colors[red], 0.0).all() and _is_blue(colors[~red], 0.0).all()


def test_a_vertex_hidden_behind_another_surface_is_not_seen_and_not_coloured_by_it(scene):
    mesh, red = scene
    views = rendered_views(mesh, [0.0], [0.0])  # frontal only: the red plate hides the middle of the back plate
    colors, seen = project_vertex_colours(mesh.vertices, mesh.faces, views, renderer())
    v = mesh.vertices
    behind = ~red & (v[:, 2] > -0.26) & (np.abs(v[:, 0]) < 0.15) & (np.abs(v[:, 1]) < 0.15)
    assert behind.sum() >= 4
    assert not seen[behind].any()
    visible_back = ~red & (v[:, 2] > -0.26) & (np.abs(v[:, :2]).max(axis=1) > 0.3)
    assert seen[visible_back].all()
    assert _is_blue(colors[behind], 0.4).all()  # they take the nearest seen (blue) vertex's colour
    assert _is_blue(colors[~red], 0.0).all()
    naive = _colours_without_visibility(v, views)
    assert _is_red(naive[behind], 0.4).all()  # what the test guards against: plain projection paints them red


def _colours_without_visibility(vertices: np.ndarray, views: ObservedViews) -> np.ndarray:
    """The naive reference: the nearest pixel's colour of view 0, occluded or not."""
    uv, _ = cameras.project(vertices, views.K[0], views.T[0])
    i = np.clip(np.floor(uv[:, 0]).astype(int), 0, SIZE - 1)
    j = np.clip(np.floor(uv[:, 1]).astype(int), 0, SIZE - 1)
    return views.rgb[0][j, i]


def test_projection_samples_the_pixel_under_each_vertex():
    """Known answer: images whose colour is a linear function of the surface point each pixel
    shows; the projected colour of a seen vertex is that function at the vertex."""
    sphere = trimesh.creation.icosphere(3, radius=0.35)
    K = np.repeat(cameras.intrinsics_from_fov(45.0, 64, 64)[None], 2, axis=0)
    T = cameras.look_at_batch(cameras.spherical_to_position(np.array([0.0, 120.0]), np.array([10.0, -15.0]),
                                                            np.full(2, 1.8)))
    views = renderer().observe(sphere.vertices, sphere.faces, K, T, (64, 64))
    points = np.stack([cameras.unproject_depth(views.depth[k], K[k], T[k]) for k in range(2)])
    albedo = np.clip(points + 0.5, 0.0, 1.0) * views.masks[..., None]
    views = dataclasses.replace(views, rgb=albedo.astype(np.float32))
    colors, seen = project_vertex_colours(sphere.vertices, sphere.faces, views, renderer())
    assert 0.4 < seen.mean() < 0.95  # two views see part of the sphere
    error = np.abs(srgb_to_linear(colors[seen]) - (sphere.vertices[seen] + 0.5))
    # measured: median 0.0029; images shifted by half a pixel give 0.0076, by one pixel 0.0137. The
    # largest errors are grazing vertices and those seen on silhouette edges only (filled from a
    # neighbour one edge away, ~0.05)
    assert np.median(error) < 0.005 and error.max() < 0.1
    donors = {tuple(c) for c in colors[seen]}
    assert all(tuple(c) in donors for c in colors[~seen])  # the unseen take seen vertices' colours


def test_views_without_images_are_an_input_error(scene):
    mesh, _ = scene
    K = cameras.intrinsics_from_fov(45.0, 16, 16)[None]
    T = cameras.look_at_batch(np.array([[0.0, 0.0, 2.0]]))
    views = ObservedViews(K, T, np.ones((1, 16, 16), np.float32), None, ("000",))
    with pytest.raises(InputError, match="images"):
        project_vertex_colours(mesh.vertices, mesh.faces, views, renderer())


@pytest.mark.parametrize("suffix", [".ply", ".glb", ".obj"])
def test_coloured_mesh_files_keep_their_colours(tmp_path, suffix):
    mesh = trimesh.creation.icosphere(1)
    colors = np.random.default_rng(0).integers(0, 256, (len(mesh.vertices), 3)) / 255.0
    path = tmp_path / f"mesh{suffix}"
    write_mesh(path, mesh.vertices, mesh.faces, colors)
    loaded = trimesh.load(path, force="mesh", process=False)
    assert loaded.visual.kind == "vertex" and len(loaded.vertices) == len(mesh.vertices)
    np.testing.assert_allclose(loaded.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(loaded.visual.vertex_colors)[:, :3], np.round(255 * colors))
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically: no temporary left


@pytest.mark.parametrize("suffix", [".off", ".stl", ".ply"])
def test_formats_without_colour_write_the_geometry(tmp_path, suffix):
    mesh = trimesh.creation.box()
    write_mesh(tmp_path / f"box{suffix}", mesh.vertices, mesh.faces)
    assert trimesh.load(tmp_path / f"box{suffix}", force="mesh").is_watertight


def test_bad_suffix_and_colour_count_are_errors(tmp_path):
    mesh = trimesh.creation.box()
    with pytest.raises(InputError, match=r"must end in \.ply, \.glb, \.obj, \.off, \.stl") as info:
        write_mesh(tmp_path / "mesh.xyz", mesh.vertices, mesh.faces)
    assert "\n" not in str(info.value)
    assert not (tmp_path / "mesh.xyz").exists()
    with pytest.raises(ValueError, match="colors"):
        write_mesh(tmp_path / "mesh.ply", mesh.vertices, mesh.faces, np.zeros((3, 3)))


def test_reconstruct_writes_a_mesh_coloured_from_the_input_images(tmp_path, monkeypatch, capsys):
    """``3d43d reconstruct --colour`` with a stand-in model (a sphere inside a rendered sofa): the
    written GLB carries vertex colours, those of the sofa's pixels (not the background's); a
    format without colours is refused in one line."""
    import json

    import recon.runs
    from helpers_eval import SphereModel, stand_in_loader
    from helpers_refine import procedural
    from pipelines.cli import main
    from render.images import read_rgb

    procedural("sofa", 1).export(tmp_path / "sofa.ply")
    assert main(["render", str(tmp_path / "sofa.ply"), "--out", str(tmp_path / "out"), "--width", "40", "--height", "40",
                 "--spp", "4", "--transparent", "--views.kind", "sphere", "--views.count", "4",
                 "--views.distance", "1.8"]) == 0
    folder = tmp_path / "out" / "meshes" / "sofa"
    monkeypatch.setattr(recon.runs, "load_model", stand_in_loader({"run": SphereModel()}, image_size=16))
    (tmp_path / "run").mkdir()
    images = [str(folder / v["file"]) for v in json.loads((folder / "cameras.json").read_text())["views"]]
    base = ["reconstruct", "--run", str(tmp_path / "run"), *images, "--cameras", str(folder / "cameras.json"),
            "--extraction.resolution_0", "8", "--extraction.upsampling_steps", "1", "--colour"]
    capsys.readouterr()
    assert main(base + ["-o", str(tmp_path / "mesh.glb")]) == 0
    assert "coloured the vertices from 4 views" in capsys.readouterr().out
    mesh = trimesh.load(tmp_path / "mesh.glb", force="mesh")
    assert mesh.visual.kind == "vertex"
    colors = np.asarray(mesh.visual.vertex_colors, float)[:, :3] / 255.0
    pixels = [(rgb, alpha) for rgb, alpha in map(read_rgb, images)]
    sofa = np.concatenate([rgb[alpha > 0.99] for rgb, alpha in pixels])  # the object's pixels, straight colour
    np.testing.assert_allclose(np.median(colors, axis=0), np.median(sofa, axis=0), atol=0.08)
    assert colors.max(axis=1).min() > 0.04  # none took the masked-out background (black in these RGBA files)
    assert main(base + ["-o", str(tmp_path / "mesh.stl")]) == 2
    err = capsys.readouterr().err
    assert "--colour needs an output that keeps vertex colours (.ply, .glb, .obj)" in err and err.count("\n") == 1
