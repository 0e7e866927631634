"""Qualitative figures as in the paper: the input views, then each model's mesh from 5 orbit views.

One PNG per shown object, ``<study>/figures/<category>-<object>.png``: the first row holds the
input views (the ones the evaluation chose for the largest view count), each further row one
model's predicted mesh rendered by our renderer from 5 views on a ring at 30° elevation.  Meshes
are predicted again for the few shown objects (cheaper than saving every evaluated mesh).

Beside each PNG, ``<same name>.glb``: the object's ground-truth mesh and each model's prediction in
one glTF scene (any glTF viewer opens it, no server needed), left to right in the PNG's row order,
each in the normalized frame (+y up) shifted by :data:`SCENE_SPACING` along +x.

The renderer, the models and the data readers are imported inside the functions that use them:
:mod:`pipelines.study` imports this module to plan a study, which loads none of them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from core.atomic import atomic_path
from core.configs import config_id

TILE = 96
ORBIT_VIEWS = 5
#: distance (normalized units) between the meshes of a figure's 3D scene: the padded cube is 1.1 wide
SCENE_SPACING = 1.25
#: a colour per mesh of the 3D scene (sRGB), in order: ground truth, then the models
SCENE_COLORS = ((150, 150, 150), (230, 120, 40), (60, 130, 220), (90, 170, 90), (190, 80, 170), (200, 180, 60))


def orbit_viewpoints(count: int = ORBIT_VIEWS, elevation_deg: float = 30.0, distance: float = 1.6):
    """``count`` poses evenly spaced in azimuth on a ring, looking at the origin."""
    from render.viewpoints import from_spherical

    az = np.arange(count) * 360.0 / count + 20.0
    return from_spherical(az, np.full(count, elevation_deg), np.full(count, distance))


def _tile(image: np.ndarray) -> np.ndarray:
    from PIL import Image

    img = Image.fromarray(np.ascontiguousarray(image[..., :3])).resize((TILE, TILE), Image.BILINEAR)
    return np.asarray(img)


def compose(rows: list[tuple[str, list[np.ndarray]]]) -> np.ndarray:
    """Stack labelled rows of images into one uint8 picture (label strip on the left)."""
    from PIL import Image, ImageDraw

    label_w, cols = 90, max(len(images) for _, images in rows)
    canvas = Image.new("RGB", (label_w + cols * TILE, len(rows) * TILE), "white")
    draw = ImageDraw.Draw(canvas)
    for r, (label, images) in enumerate(rows):
        draw.text((6, r * TILE + TILE // 2 - 6), label, fill="black")
        for c, image in enumerate(images):
            canvas.paste(Image.fromarray(_tile(image)), (label_w + c * TILE, r * TILE))
    return np.asarray(canvas)


def render_mesh_orbit(mesh: Any, renderer: Any) -> list[np.ndarray]:
    """5 RGB views (uint8) of a trimesh mesh; grey tiles for an empty prediction."""
    if mesh is None or len(mesh.faces) == 0:
        return [np.full((TILE, TILE, 3), 200, np.uint8) for _ in range(ORBIT_VIEWS)]
    return list(renderer.render(mesh, views=orbit_viewpoints()).rgb)


def scene_glb(meshes: list[tuple[str, Any]]) -> bytes:
    """One glTF binary of ``meshes`` ((name, trimesh or None), in order), side by side along +x;
    the ground truth (first) keeps its own colours, each prediction gets one of :data:`SCENE_COLORS`.
    An empty or missing prediction leaves its place empty."""
    import trimesh

    scene = trimesh.Scene()
    for i, (name, mesh) in enumerate(meshes):
        if mesh is None or len(mesh.faces) == 0:
            continue
        shown = trimesh.Trimesh(np.asarray(mesh.vertices) + [i * SCENE_SPACING, 0.0, 0.0], mesh.faces, process=False)
        colors = getattr(mesh.visual, "vertex_colors", None) if i == 0 else None
        if colors is not None and len(colors) == len(shown.vertices):
            shown.visual.vertex_colors = colors
        else:
            shown.visual.face_colors = (*SCENE_COLORS[i % len(SCENE_COLORS)], 255)
        scene.add_geometry(shown, node_name=name, geom_name=name)
    return scene.export(file_type="glb")


def ground_truth_mesh(object_folder: Path) -> Any:
    """The object's mesh in the normalized frame with its colours (from cameras.json's source), or None."""
    import trimesh

    from pipelines.viewer.content import object_mesh, read_cameras

    try:
        layer, _ = object_mesh(object_folder, read_cameras(object_folder / "cameras.json"))
    except Exception:  # noqa: BLE001 - a figure without its ground truth is still a figure
        return None
    if layer is None:
        return None
    return trimesh.Trimesh(layer.vertices, layer.faces, vertex_colors=layer.colors, process=False)


def qualitative_figures(plan: Any, run_dirs: dict[str, Path], data_root: Path, categories: list[str],
                        seen: set[str], progress: bool = True) -> list[dict[str, Any]]:
    """Write the figures of a study (cached by the runs and objects they show); return their index."""
    from tqdm import tqdm

    from core.devices import resolve_device
    from recon.data import list_objects, read_stored_views
    from recon.predict import predict_stored
    from recon.runs import load_model
    from recon.views import choose_views
    from render import layout
    from render.renderer import RenderConfig, Renderer

    per_category = plan.cfg.scope.qualitative_per_category
    if per_category <= 0:
        return []
    ev = plan.cfg.evaluation
    views, regime = max(ev.views), ev.viewpoints[0]
    records = []
    for category in categories:
        records += list_objects(data_root, (category,), ev.split)[:per_category]
    device = resolve_device(ev.device)
    models = {m: load_model(d, which=ev.checkpoint, device=device) for m, d in run_dirs.items()}
    renderer = Renderer(RenderConfig(width=TILE, height=TILE, spp=16, scene="studio"))
    names = layout.category_names(data_root)
    key = config_id({"runs": {m: plan.trains[m].stage.id for m in run_dirs}, "views": views, "regime": regime,
                     "seed": ev.seed, "extraction": ev.extraction}, 8)
    index = []
    for record in tqdm(records, desc="figures", unit="object", disable=not progress):
        name = names.get(record.category, record.category)
        path = plan.folder / "figures" / f"{name}-{record.model_id}-{key}.png"
        glb = path.with_suffix(".glb")
        entry = {"category": name, "object": record.model_id, "seen": record.category in seen,
                 "figure": str(path.relative_to(plan.folder)), "scene": str(glb.relative_to(plan.folder))}
        index.append(entry)
        if path.is_file() and glb.is_file():
            continue
        meshes: list[tuple[str, Any]] = [("ground truth", ground_truth_mesh(record.path))]
        stored = {}  # per image folder setting, as evaluate reads them (cameras and images alike)
        rows: list[tuple[str, list[np.ndarray]]] = []
        for model, (net, cfg, info) in models.items():
            folder = cfg.data.image_folder
            if folder not in stored:
                stored[folder] = read_stored_views(record.path, folder)
            ids = choose_views(stored[folder].T, views, regime, ev.seed, f"{record.category}/{record.model_id}")
            result, inputs = predict_stored(net, stored[folder], ids, int(info["image_size"]), ev.extraction, device)
            if not rows:
                rows.append(("input", [(img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
                                       for img in inputs["images"]]))
            rows.append((model, render_mesh_orbit(result.mesh, renderer)))
            meshes.append((model, result.mesh))
        from PIL import Image

        with atomic_path(glb) as tmp:
            Path(tmp).write_bytes(scene_glb(meshes))
        with atomic_path(path) as tmp:
            Image.fromarray(compose(rows)).save(tmp, format="PNG")
    return index
