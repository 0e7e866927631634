"""Per-pixel image textures: a checkerboard quad seen face-on lands cell by cell where K and T say,
through OBJ/MTL and GLB; geometry of textured multi-material meshes as for any mesh."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from PIL import Image

from render import cameras
from render.meshes import prepare_mesh
from render.renderer import RenderConfig, Renderer
from render.viewpoints import from_spherical

CELLS = 4
SIZE = 64


def _checker_image(path=None, cells: int = CELLS, px: int = 16) -> Image.Image:
    """Red where (row + column) is even, blue where odd; row 0 at the top of the image."""
    rows, cols = np.indices((cells * px, cells * px)) // px
    red = (rows + cols) % 2 == 0
    rgb = np.where(red[..., None], [220, 30, 30], [30, 30, 220]).astype(np.uint8)
    image = Image.fromarray(rgb)
    if path is not None:
        image.save(path)
    return image


QUAD = np.array([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, 0.5, 0.0]])
QUAD_UV = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])  # v up: (0, 0) at the bottom left
QUAD_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def _obj_quad(folder) -> str:
    _checker_image(folder / "checker.png")
    (folder / "quad.mtl").write_text("newmtl checker\nKd 1 1 1\nmap_Kd checker.png\n")
    lines = ["mtllib quad.mtl"] + [f"v {x} {y} {z}" for x, y, z in QUAD] + [f"vt {u} {v}" for u, v in QUAD_UV]
    lines += ["usemtl checker"] + ["f " + " ".join(f"{i + 1}/{i + 1}" for i in face) for face in QUAD_FACES]
    (folder / "quad.obj").write_text("\n".join(lines) + "\n")
    return str(folder / "quad.obj")


def _glb_quad(folder) -> str:
    visual = trimesh.visual.TextureVisuals(uv=QUAD_UV, image=_checker_image())
    mesh = trimesh.Trimesh(QUAD, QUAD_FACES, visual=visual, process=False)
    mesh.export(folder / "quad.glb")
    return str(folder / "quad.glb")


def _expected_red(renderer: Renderer, T: np.ndarray, margin_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel centre on the quad: whether its checker cell is red, and whether it is far enough
    from a cell edge (``margin_px`` pixels) to be judged."""
    K = renderer.default_K
    rays = cameras.pixel_rays(K, SIZE, SIZE).reshape(-1, 3)  # camera frame, z = 1
    R, t = T[:, :3], T[:, 3]
    origin = -R.T @ t
    dirs = rays @ R  # world directions
    s = -origin[2] / dirs[:, 2]  # hit the z = 0 plane
    hit = origin + s[:, None] * dirs
    u, v = hit[:, 0] + 0.5, hit[:, 1] + 0.5
    col, row = np.floor(u * CELLS), np.floor((1.0 - v) * CELLS)  # image row 0 is the top (v = 1)
    red = ((row + col) % 2 == 0).reshape(SIZE, SIZE)
    cell_px = K[0, 0] / origin[2] / CELLS  # pixels per cell at this distance
    fu, fv = (u * CELLS) % 1.0, ((1.0 - v) * CELLS) % 1.0
    edge = np.minimum(np.minimum(fu, 1 - fu), np.minimum(fv, 1 - fv)) * cell_px
    inside = ((u > 0) & (u < 1) & (v > 0) & (v < 1)).reshape(SIZE, SIZE)
    return red, inside & (edge.reshape(SIZE, SIZE) > margin_px)


def _match(result, red, judged) -> float:
    rgb = result.rgb[0].astype(int)
    looks_red = rgb[..., 0] > rgb[..., 2]
    return float((looks_red == red)[judged].mean())


@pytest.fixture(scope="module")
def renderer():
    return Renderer(RenderConfig(width=SIZE, height=SIZE, spp=16, scene="uniform"))


@pytest.mark.parametrize("make", [_obj_quad, _glb_quad], ids=["obj-mtl", "glb"])
def test_checker_cells_land_where_K_and_T_say(renderer, tmp_path, make):
    prepared = prepare_mesh(make(tmp_path))
    assert len(prepared.textures) == 1 and prepared.textures[0].image.shape == (64, 64, 3)
    views = from_spherical(np.array([0.0]), np.array([0.0]), np.array([1.4]))  # face-on, from +z
    red, judged = _expected_red(renderer, views.T[0])
    assert judged.sum() > 500
    result = renderer.render(prepared, views=views)
    assert result.mask[0][judged].all()
    assert _match(result, red, judged) > 0.99
    # the same mesh with its colours sampled at the four vertices cannot show the cells
    vertex_sampled = renderer.render(replace(prepared, textures=()), views=views)
    assert _match(vertex_sampled, red, judged) < 0.8


def test_textured_and_plain_materials_together_keep_their_geometry(tmp_path):
    """A textured quad plus a plain-coloured box in one OBJ, rendered by ``3d43d render``: masks and
    depth as for any mesh."""
    _checker_image(tmp_path / "checker.png")
    (tmp_path / "two.mtl").write_text("newmtl checker\nKd 1 1 1\nmap_Kd checker.png\n\nnewmtl green\nKd 0 0.8 0\n")
    box = trimesh.creation.box(extents=(0.4, 0.4, 0.4))
    box.apply_translation((0.0, 0.0, -0.4))
    lines = ["mtllib two.mtl"] + [f"v {x} {y} {z}" for x, y, z in QUAD] + [f"vt {u} {v}" for u, v in QUAD_UV]
    lines += [f"v {x} {y} {z}" for x, y, z in box.vertices]
    lines += ["usemtl checker"] + ["f " + " ".join(f"{i + 1}/{i + 1}" for i in face) for face in QUAD_FACES]
    lines += ["usemtl green"] + ["f " + " ".join(str(i + 5) for i in face) for face in box.faces]
    (tmp_path / "two.obj").write_text("\n".join(lines) + "\n")
    prepared = prepare_mesh(tmp_path / "two.obj")
    assert len(prepared.textures) == 1
    # through the command, as a user runs it: the written masks, depth and cameras
    from pipelines.cli import main
    from recon.data import read_stored_views

    poses = tmp_path / "poses.json"
    poses.write_text('[{"azimuth_deg": 20, "elevation_deg": 15, "distance": 2}, '
                     '{"azimuth_deg": 160, "elevation_deg": -20, "distance": 2}]')
    out = tmp_path / "out"
    assert main(["render", str(tmp_path / "two.obj"), "--out", str(out), "--width", str(SIZE), "--height", str(SIZE),
                 "--spp", "4", "--scene", "uniform", "--views.kind", "poses", "--views.poses_file", str(poses)]) == 0
    folder = out / "meshes" / "two"
    stored = read_stored_views(folder)
    masks = np.stack([np.asarray(Image.open(folder / "mask" / f"{k:03d}.png")) > 127 for k in range(2)])
    depths = np.stack([np.load(folder / "depth" / f"{k:03d}.npz")["depth"] for k in range(2)])
    rgb = np.stack([np.asarray(Image.open(f)) for f in stored.files])
    mesh = trimesh.Trimesh(prepared.vertices, prepared.faces, process=False)
    for k in range(2):
        ys, xs = np.nonzero(masks[k])
        points = cameras.unproject_depth(depths[k], stored.K[k], stored.T[k])[masks[k]]
        _, distance, _ = trimesh.proximity.closest_point(mesh, points[::7])
        assert len(xs) > 100 and distance.max() < 2e-3  # depth lands on the surface
        surface, _ = trimesh.sample.sample_surface(mesh, 2000, seed=k)
        uv, z = cameras.project(surface, stored.K[k], stored.T[k])
        visible = (z > 0) & (uv >= 0).all(1) & (uv < SIZE).all(1)
        cols, rows = np.floor(uv[visible]).astype(int).T
        # a projected surface point lands on the mask (or next to it, at the silhouette)
        from scipy.ndimage import binary_dilation

        assert binary_dilation(masks[k])[rows, cols].mean() > 0.99
    green = (rgb[..., 1].astype(int) > 2 * rgb[..., 0].astype(int)) & masks
    assert green[1].sum() > 20  # the box behind the quad, seen from the back, keeps its plain colour
