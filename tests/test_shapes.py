"""Procedural categories: every generator is watertight, non-degenerate, deterministic, varied."""

from __future__ import annotations

import numpy as np
import pytest

from core.errors import InputError
from render.groundtruth import normalize_mesh
from render.shapes import CATEGORIES, SYNSETS, generate
from render.shapes import primitives as P

SEEDS = range(10)


@pytest.mark.parametrize("category", CATEGORIES)
def test_generator_watertight_nondegenerate_in_unit_cube(category):
    extents, coloured = [], 0
    for seed in SEEDS:
        mesh = generate(category, seed)
        where = f"{category} seed {seed}"
        assert mesh.is_watertight, where
        assert mesh.is_winding_consistent, where
        assert mesh.volume > 0, where  # outward orientation
        assert np.isfinite(mesh.vertices).all(), where
        unit, loc, scale = normalize_mesh(mesh)
        assert np.abs(unit.vertices).max() <= 0.5 + 1e-9, where
        assert np.isclose(unit.extents.max(), 1.0), where
        # non-degenerate: real volume, real faces, several coloured parts
        assert unit.volume > 1e-4, where
        assert (unit.area_faces > 0).all(), where
        coloured += len(np.unique(mesh.visual.face_colors, axis=0)) >= 2
        assert mesh.body_count <= 3, where  # parts touch: at most rare slivers float
        extents.append(unit.extents)
    assert coloured >= len(SEEDS) // 2, category  # parts carry their own colours (a table may be all wood)
    # the seed changes proportions visibly
    assert np.ptp(np.asarray(extents), axis=0).max() > 0.05, category


@pytest.mark.parametrize("category", CATEGORIES)
def test_generator_deterministic(category):
    a, b, c = generate(category, 7), generate(category, 7), generate(category, 8)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.visual.face_colors, b.visual.face_colors)
    assert a.vertices.shape != c.vertices.shape or not np.allclose(a.vertices, c.vertices)


def test_registry():
    assert len(CATEGORIES) == 13 and set(SYNSETS) == set(CATEGORIES)
    assert SYNSETS["chair"] == "03001627" and SYNSETS["airplane"] == "02691156"
    with pytest.raises(InputError, match="unknown category"):
        generate("giraffe", 0)
    with pytest.raises(InputError, match="seed"):
        generate("chair", -1)


def test_orientation_chair_back_at_minus_z_and_car_lights_at_plus_z():
    for seed in range(5):
        chair = generate("chair", seed)
        v = chair.vertices
        top = v[v[:, 1] > v[:, 1].max() - 0.1]  # the top of the back rest
        assert top[:, 2].mean() < 0
        car = generate("car", seed)
        colours = car.visual.face_colors[:, :3].astype(int)
        light = (colours.min(axis=1) > 170) & (colours[:, 2] < 230) & (colours[:, 0] > 230)
        red = (colours[:, 0] > 180) & (colours[:, 1] < 60)
        centres = car.triangles_center
        assert centres[light, 2].mean() > 0 > centres[red, 2].mean()


def test_primitive_volumes_match_formulas():
    n = 32
    polygon = n / 2 * np.sin(2 * np.pi / n)  # area of the inscribed n-gon of a unit circle
    assert np.isclose(P.box((1, 2, 3)).volume(), 6.0)
    cyl = P.cylinder((0, 0, 0), (1, 1, 0), 0.5, n)
    assert np.isclose(cyl.volume(), polygon * 0.25 * np.sqrt(2), rtol=1e-9)
    cone = P.cone((0, 0, 0), (0, 0, 2), 1.0, 0.0, n)
    assert np.isclose(cone.volume(), polygon * 2 / 3, rtol=1e-9)
    tor = P.torus(1.0, 0.2, segments=96, ring_segments=48)
    assert np.isclose(tor.volume(), 2 * np.pi ** 2 * 1.0 * 0.2 ** 2, rtol=0.01)
    bev = P.bevelled_box((1.0, 0.5, 0.3), 0.05)
    lo, hi = bev.bounding_box()[:3], bev.bounding_box()[3:]
    np.testing.assert_allclose(np.subtract(hi, lo), (1.0, 0.5, 0.3), atol=1e-6)
    assert 0.9 * 0.15 < bev.volume() < 0.15


def test_extrusion_planes_and_rotation():
    tri = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    for plane, axes in (("zy", (2, 1, 0)), ("xz", (0, 2, 1)), ("xy", (0, 1, 2))):
        solid = P.extrusion(tri, 0.5, plane)
        bb = np.asarray(solid.bounding_box()).reshape(2, 3)
        ext = bb[1] - bb[0]
        assert np.allclose(ext[list(axes)], (2.0, 1.0, 0.5)), plane
        assert np.isclose(solid.volume(), 0.5)
    for d in ([1, 2, 3], [0, 0, -1], [0, 0, 1]):
        r = P.rotation_z_to(d)
        np.testing.assert_allclose(r @ [0, 0, 1], np.asarray(d) / np.linalg.norm(d), atol=1e-12)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)


def test_primitive_input_errors():
    with pytest.raises(ValueError, match="positive"):
        P.box((1, 0, 1))
    with pytest.raises(ValueError, match="coincide"):
        P.cylinder((0, 0, 0), (0, 0, 0), 1.0)
    with pytest.raises(ValueError, match=r"\(N>=3, 2\)"):
        P.extrusion(np.zeros((2, 2)), 1.0)
    with pytest.raises(ValueError, match="minor < major"):
        P.torus(0.1, 0.2)
    with pytest.raises(ValueError, match="unknown colour family"):
        P.pick_colour(np.random.default_rng(0), "neon")


def test_assembly_colours_follow_parts():
    a = P.Assembly()
    a.add(P.box((1, 1, 1)), (255, 0, 0, 255))
    a.add(P.box((1, 1, 1), (0.8, 0, 0)), (0, 0, 255, 255))
    mesh = a.to_trimesh()
    assert mesh.is_watertight and np.isclose(mesh.volume, 1.8)
    centres, colours = mesh.triangles_center, mesh.visual.face_colors
    red = colours[:, 0] == 255
    assert red.any() and (~red).any()
    assert centres[red, 0].max() <= 0.5 + 1e-9 and centres[~red, 0].min() >= 0.3 - 1e-9
    with pytest.raises(ValueError, match="no parts"):
        P.Assembly().to_trimesh()


def test_cli_export_and_gallery(tmp_path):
    import trimesh
    from PIL import Image

    from pipelines.cli import main

    out = tmp_path / "chair.ply"
    assert main(["shapes", "export", "chair", "--seed", "2", "-o", str(out), "--normalize"]) == 0
    mesh = trimesh.load(out, process=False)
    assert mesh.is_watertight and np.isclose(mesh.extents.max(), 1.0)
    np.testing.assert_array_equal(mesh.visual.face_colors, generate("chair", 2).visual.face_colors)
    png = tmp_path / "gallery.png"
    assert main(["shapes", "gallery", "--out", str(png), "--categories", "chair,lamp", "--seeds", "2",
                 "--tile", "24", "--spp", "1", "--label_width", "0"]) == 0
    image = np.asarray(Image.open(png))
    assert image.shape == (48, 48, 3)
    tiles = image.reshape(2, 24, 2, 24, 3).transpose(0, 2, 1, 3, 4)
    assert all((tile < 250).any() for row in tiles for tile in row)  # an object in every tile
    assert main(["shapes", "gallery", "--out", str(png), "--categories", "giraffe"]) == 2  # InputError
