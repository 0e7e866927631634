"""Mesh input: formats, ShapeNet folders, normalization, colours/materials, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image

from helpers_render import lumpy_mesh, write_nan_obj
from core.errors import InputError
from render.meshes import DEFAULT_CATEGORY, find_meshes, occnet_normalization, prepare_mesh, srgb_to_linear


def _two_material_obj(folder, texture: str | None = None):
    """A quad of two triangles with materials red and blue (or a texture on the second)."""
    mtl = "newmtl red\nKd 1 0 0\n\nnewmtl blue\nKd 0 0 1\n" + (f"map_Kd {texture}\n" if texture else "")
    (folder / "two.mtl").write_text(mtl)
    obj = ("mtllib two.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
           "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
           "usemtl red\nf 1/1 2/2 3/3\nusemtl blue\nf 1/1 3/3 4/4\n")
    path = folder / "two.obj"
    path.write_text(obj)
    return path


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".glb", ".off"])
def test_formats_load_and_normalize(tmp_path, suffix):
    mesh = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    mesh.apply_translation((5.0, -1.0, 0.5))
    path = tmp_path / f"box{suffix}"
    mesh.export(path)
    prepared = prepare_mesh(path)
    np.testing.assert_allclose(prepared.loc, [5.0, -1.0, 0.5], atol=1e-6)
    assert prepared.scale == pytest.approx(3.0)
    extent = prepared.vertices.max(0) - prepared.vertices.min(0)
    np.testing.assert_allclose(extent, [1 / 3, 2 / 3, 1.0], atol=1e-6)
    np.testing.assert_allclose(prepared.original_vertices().min(0), mesh.bounds[0], atol=1e-5)
    assert prepared.faces.shape[1] == 3 and prepared.colors.shape == prepared.vertices.shape


def test_occnet_normalization_known_answer():
    v = np.array([[0.0, 0, 0], [2, 1, 0], [1, 4, 3]])
    loc, scale = occnet_normalization(v)
    np.testing.assert_allclose(loc, [1.0, 2.0, 1.5])
    assert scale == 4.0
    with pytest.raises(ValueError, match=r"\(V, 3\)"):
        occnet_normalization(np.zeros((4, 2)))


def test_face_colours_are_kept_per_face():
    mesh = lumpy_mesh()
    rng = np.random.default_rng(0)
    colours = rng.integers(0, 256, (len(mesh.faces), 4)).astype(np.uint8)
    mesh.visual.face_colors = colours
    prepared = prepare_mesh(mesh)
    per_face = prepared.colors[prepared.faces]  # (F, 3 corners, 3)
    np.testing.assert_allclose(per_face, np.repeat(srgb_to_linear(colours[:, None, :3] / 255.0), 3, 1), atol=1e-6)


def test_vertex_colours_and_default_colour():
    mesh = trimesh.creation.icosphere(subdivisions=1)
    plain = prepare_mesh(mesh.copy(), default_color=(0.5, 0.5, 0.5))
    np.testing.assert_allclose(plain.colors, srgb_to_linear(0.5), atol=1e-6)
    mesh.visual.vertex_colors = np.tile([255, 0, 0, 255], (len(mesh.vertices), 1))
    red = prepare_mesh(mesh)
    np.testing.assert_allclose(red.colors, np.tile([1.0, 0.0, 0.0], (len(red.colors), 1)), atol=1e-6)


def test_mtl_materials_split_into_sub_meshes(tmp_path):
    prepared = prepare_mesh(_two_material_obj(tmp_path))
    face_colours = prepared.colors[prepared.faces[:, 0]]
    assert sorted(map(tuple, np.round(face_colours, 3))) == [(0.0, 0.0, 1.0), (1.0, 0.0, 0.0)]


def test_texture_is_sampled(tmp_path):
    Image.fromarray(np.full((4, 4, 3), (0, 255, 0), np.uint8)).save(tmp_path / "green.png")
    prepared = prepare_mesh(_two_material_obj(tmp_path, texture="green.png"))
    face_colours = np.round(prepared.colors[prepared.faces[:, 0]], 3)
    assert (1.0, 0.0, 0.0) in map(tuple, face_colours) and (0.0, 1.0, 0.0) in map(tuple, face_colours)


def test_shapenet_folders(tmp_path):
    box = trimesh.creation.box()
    v1 = tmp_path / "v1" / "02691156" / "abc123"
    v1.mkdir(parents=True)
    box.export(v1 / "model.obj")
    v2 = tmp_path / "v2" / "03001627" / "def456" / "models"
    v2.mkdir(parents=True)
    box.export(v2 / "model_normalized.obj")
    box.export(tmp_path / "loose.ply")
    found = find_meshes([tmp_path / "v1", tmp_path / "v2", tmp_path / "loose.ply"])
    assert [(s.category, s.model_id) for s in found] == [
        ("02691156", "abc123"), ("03001627", "def456"), (DEFAULT_CATEGORY, "loose")]
    with pytest.raises(InputError, match="no such file"):
        find_meshes([tmp_path / "nothing"])


def _bad_inputs(tmp_path):
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01garbage")
    empty = tmp_path / "empty.obj"
    empty.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    missing_tex = tmp_path / "tex"
    missing_tex.mkdir()
    return {
        "unreadable": (garbage, "cannot read mesh"),
        "empty": (empty, "no faces"),
        "nan": (write_nan_obj(tmp_path / "nan.obj"), "NaN/inf"),
        "zero_area": (flat, "zero surface area"),
        "missing_texture": (_two_material_obj(missing_tex, texture="gone.png"), "missing texture gone.png"),
        "missing_file": (tmp_path / "absent.obj", "no such mesh file"),
    }


@pytest.mark.parametrize("case", ["unreadable", "empty", "nan", "zero_area", "missing_texture", "missing_file"])
def test_bad_inputs_are_one_line_input_errors(tmp_path, case):
    path, message = _bad_inputs(tmp_path)[case]
    with pytest.raises(InputError, match=message) as info:
        prepare_mesh(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_wrong_type_is_a_type_error():
    with pytest.raises(TypeError, match="mesh must be"):
        prepare_mesh(42)


def test_ascii_stl_with_a_latin1_name_loads(tmp_path):
    """trimesh decodes non-UTF-8 text with charset_normalizer (a dependency of ours for that)."""
    from render.meshes import load_mesh

    tri = "facet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 0 0\n  vertex 0 1 0\n endloop\nendfacet\n"
    path = tmp_path / "piece.stl"
    path.write_bytes(("solid pi\xe8ce\n" + tri + "endsolid pi\xe8ce\n").encode("latin-1"))
    parts = load_mesh(path)
    assert len(parts) == 1 and len(parts[0].faces) == 1
