"""Mesh input: formats, ShapeNet folders, normalization, colours/materials, bad inputs."""

from __future__ import annotations

import json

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
        "missing_file": (tmp_path / "absent.obj", "no such mesh file"),
    }


@pytest.mark.parametrize("case", ["unreadable", "empty", "nan", "zero_area", "missing_file"])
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
    parts, warnings = load_mesh(path)
    assert len(parts) == 1 and len(parts[0].faces) == 1 and warnings == []


# -- material files as users have them (render/materials.py) ---------------------------------


def _colours_by_face(prepared):
    return {tuple(np.round(prepared.colors[f].mean(axis=0), 3)) for f in prepared.faces}


def test_missing_texture_keeps_the_kd_and_warns(tmp_path):
    path = _two_material_obj(tmp_path, texture="gone.png")
    prepared = prepare_mesh(path)
    assert prepared.warnings == ("missing texture gone.png (referenced by two.mtl)",)
    assert (0.0, 0.0, 1.0) in _colours_by_face(prepared) and (1.0, 0.0, 0.0) in _colours_by_face(prepared)
    with pytest.raises(InputError, match="missing texture gone.png.*--strict-materials") as info:
        prepare_mesh(path, strict_materials=True)
    assert str(path) in str(info.value)


def test_missing_mtl_renders_with_the_default_colour_and_warns(tmp_path):
    path = _two_material_obj(tmp_path)
    (tmp_path / "two.mtl").unlink()
    prepared = prepare_mesh(path, default_color=(0.5, 0.5, 0.5))
    assert prepared.warnings == ("missing material file two.mtl",)
    grey = float(srgb_to_linear(np.array(0.5)))
    np.testing.assert_allclose(prepared.colors, grey, atol=1e-6)  # ours, not the grey trimesh invents
    with pytest.raises(InputError, match="missing material file two.mtl"):
        prepare_mesh(path, strict_materials=True)


def test_missing_gltf_buffer_is_still_an_error(tmp_path):
    path = tmp_path / "thing.gltf"
    path.write_text(json.dumps({"asset": {"version": "2.0"}, "buffers": [{"uri": "thing.bin", "byteLength": 12}]}))
    with pytest.raises(InputError, match="missing buffer thing.bin"):
        prepare_mesh(path)


def _checker(path, size=8):
    from PIL import Image

    cells = (np.indices((size, size)).sum(axis=0) % 2).astype(np.uint8)
    Image.fromarray(np.stack([cells * 255, np.zeros_like(cells), (1 - cells) * 255], -1)).save(path)


@pytest.mark.parametrize("written", ["Textures\\Checker.PNG", "textures/checker.png", "TEXTURES/CHECKER.png"])
def test_texture_paths_with_backslashes_or_another_case_are_found(tmp_path, written):
    (tmp_path / "textures").mkdir()
    _checker(tmp_path / "textures" / "checker.png")
    path = _two_material_obj(tmp_path, texture=written)
    prepared = prepare_mesh(path)
    assert prepared.warnings == ()
    blue_face = _colours_by_face(prepared) - {(1.0, 0.0, 0.0)}
    assert blue_face and blue_face != {(0.0, 0.0, 1.0)}  # the texture was read: not the plain Kd


def test_find_file_repairs_what_it_can(tmp_path):
    from render.materials import find_file

    (tmp_path / "Sub").mkdir()
    (tmp_path / "Sub" / "Tex.JPG").write_bytes(b"x")
    assert find_file(tmp_path, "sub\\tex.jpg") == tmp_path / "Sub" / "Tex.JPG"
    assert find_file(tmp_path / "Sub", "../SUB/tex.jpg") == tmp_path / "Sub" / "Tex.JPG"
    assert find_file(tmp_path / "Sub", "C:\\art\\tex.jpg") == tmp_path / "Sub" / "Tex.JPG"  # by base name
    assert find_file(tmp_path, "none.png") is None


def test_shapenet_quirks_load(tmp_path):
    """Faces without normals or UVs, duplicate and degenerate faces, disconnected parts, several
    objects and groups in one OBJ: all load, and the degenerate faces do not break anything."""
    text = ("o first\ng g1\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 3\nf 1 3 4\nf 1 2 4\nf 2 3 4\n"
            "f 1 1 2\n"  # degenerate
            "o second\ng g2\nv 3 0 0\nv 4 0 0\nv 3 1 0\nv 3 0 1\nf 5 6 7\nf 5 7 8\nf 5 6 8\nf 6 7 8\n")
    path = tmp_path / "quirks.obj"
    path.write_text(text)
    prepared = prepare_mesh(path)
    assert prepared.warnings == () and len(prepared.faces) >= 9
    extent = prepared.vertices.max(0) - prepared.vertices.min(0)
    assert extent.max() == pytest.approx(1.0)  # both parts, normalized together


def test_a_mesh_above_the_face_budget_is_rendered_with_a_warning():
    sphere = trimesh.creation.icosphere(subdivisions=3)  # 1280 faces
    prepared = prepare_mesh(sphere, face_budget=1000)
    assert len(prepared.faces) == 1280 and "1,280 faces, above the face budget of 1,000" in prepared.warnings[0]
    assert prepare_mesh(sphere).warnings == ()
