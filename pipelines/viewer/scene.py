"""Draw an :class:`~pipelines.viewer.content.ObjectContent` into a viser server, with its panel:
the object's notes, a switch per group (views, mesh, each run, ...), the evaluation cell, its
metrics table, and the image / mask / depth of the camera last clicked."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from pipelines.viewer.config import ViewerConfig
from pipelines.viewer.content import COLORS, Camera, Layer, ObjectContent
from render.cameras import camera_center

#: Candidate directions of the initial viewpoint, the preferred first (from the front (+z), right
#: and above): the first at least :data:`MIN_CAMERA_ANGLE_DEG` from every camera is taken (else the
#: one farthest from them), so no frustum's image hides the object.
VIEW_DIRECTIONS = np.array([[1.0, 0.8, 1.3], [-1.0, 0.8, 1.3], [1.3, 0.8, -1.0], [-1.3, 0.8, -1.0],
                            [0.6, 0.6, 1.3], [-0.6, 0.6, 1.3], [1.3, 0.6, 0.6], [-1.3, 0.6, 0.6],
                            [1.0, 1.5, 1.0], [-1.0, 1.5, -1.0], [1.0, -0.6, 1.3], [0.0, 1.0, 0.01]])
MIN_CAMERA_ANGLE_DEG = 25.0
#: Frustum depth in normalized units (the object fits the unit cube).
FRUSTUM_SCALE = 0.15


def node_name(*parts: str) -> str:
    """A scene-tree path of readable parts (``/input_views/1v-all/view_003``)."""
    return "/" + "/".join(re.sub(r"[^A-Za-z0-9_.+-]+", "_", p).strip("_") or "_" for p in parts if p)


def camera_pose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(wxyz, position) of an OpenCV world-to-camera T (3, 4) as viser places a frustum (its
    local frame is OpenCV's: +z forward, +y down): the camera-to-world rotation and the centre."""
    from viser import transforms

    R = np.asarray(T, float)[:, :3]
    return transforms.SO3.from_matrix(R.T).wxyz, camera_center(T)


def decimate(layer: Layer, max_faces: int) -> Layer:
    """``layer`` with at most ``max_faces`` faces (fast-simplification; its colours become one)."""
    if layer.faces is None or len(layer.faces) <= max_faces:
        return layer
    import fast_simplification

    v, f = fast_simplification.simplify(layer.vertices.astype(np.float32), layer.faces.astype(np.int32),
                                        target_reduction=1.0 - max_faces / len(layer.faces))
    color = tuple(int(c) for c in layer.colors.mean(axis=0)) if layer.colors is not None else layer.color
    note = f"{layer.name}: decimated for display, {len(layer.faces):,d} → {len(f):,d} faces"
    return Layer(layer.name, layer.group, v, f, None, color, layer.visible, layer.cell, note)


def initial_view(content: ObjectContent) -> tuple[np.ndarray, np.ndarray]:
    """(position, look-at) of the viewer's first camera: at the object's centre, from a candidate
    direction away from every camera (:data:`VIEW_DIRECTIONS`), far enough to see the cameras too."""
    verts = [layer.vertices for layer in content.layers if len(layer.vertices)]
    target = np.zeros(3) if not verts else 0.5 * (np.min(np.concatenate(verts), 0) + np.max(np.concatenate(verts), 0))
    directions = VIEW_DIRECTIONS / np.linalg.norm(VIEW_DIRECTIONS, axis=1, keepdims=True)
    distance = 2.6
    if content.cameras:
        centres = np.stack([camera_center(c.T) for c in content.cameras]) - target
        distance = max(distance, 1.2 * float(np.linalg.norm(centres, axis=1).max()))
        unit = centres / np.maximum(np.linalg.norm(centres, axis=1, keepdims=True), 1e-9)
        nearest = (directions @ unit.T).max(axis=1)  # cosine to the nearest camera, per candidate
        clear = np.flatnonzero(nearest < np.cos(np.radians(MIN_CAMERA_ANGLE_DEG)))
        directions = directions[[int(clear[0]) if len(clear) else int(np.argmin(nearest))]]
    return target + distance * directions[0], target


def _texture(path: Path | None, size: int) -> np.ndarray | None:
    """An image file as (H, W, 3) uint8, its longest side at most ``size``."""
    if path is None or not path.is_file():
        return None
    from PIL import Image

    with Image.open(path) as image:
        image = image.convert("RGB")
        image.thumbnail((size, size))
        return np.asarray(image)


def _depth_image(path: Path) -> np.ndarray:
    """A depth map (.npz, 0 = background) as a grey image: near light, far dark, background black."""
    with np.load(path) as data:
        depth = np.asarray(data["depth"], np.float32)
    known = depth > 0
    out = np.zeros(depth.shape, np.uint8)
    if known.any():
        lo, hi = float(depth[known].min()), float(depth[known].max())
        out[known] = (255 - 200 * (depth[known] - lo) / max(hi - lo, 1e-9)).astype(np.uint8)
    return np.repeat(out[..., None], 3, axis=2)


def metrics_markdown(rows: list[tuple[str, dict[str, str]]]) -> str:
    """The metrics table of a cell: one row per run (and refinement), values as objects.csv has them."""
    if not rows:
        return "no metrics"
    columns = list(rows[0][1])
    lines = ["| run | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for label, values in rows:
        lines.append(f"| {label} | " + " | ".join(_number(values.get(c, "")) for c in columns) + " |")
    return "\n".join(lines)


def _number(text: str) -> str:
    """A CSV value for the panel: 4 decimals (empty or nan as a dash)."""
    try:
        value = float(text)
    except ValueError:
        return "–"
    return "–" if value != value else f"{value:.4f}"


class ObjectScene:
    """One object drawn into ``server``: its nodes (:attr:`frustums`, :attr:`meshes`,
    :attr:`points`) and its panel (:attr:`metrics`: the metrics table shown)."""

    def __init__(self, server, content: ObjectContent, config: ViewerConfig):
        self.server, self.content, self.config = server, content, config
        self.frustums: dict[str, object] = {}
        self.meshes: dict[str, object] = {}
        self.points: dict[str, object] = {}
        self._items: list[tuple[object, Camera | Layer]] = []
        self.cell = content.cells[0] if content.cells else None
        self.groups: dict[str, bool] = {}
        self.notes = list(content.notes)
        self._draw()
        self._panel()
        self._refresh()

    # -- scene -------------------------------------------------------------------------------
    def _draw(self) -> None:
        scene = self.server.scene
        scene.reset()
        scene.set_up_direction("+y")
        scene.configure_environment_map(None)  # colours as the files say (the default map washes them out)
        scene.add_light_hemisphere("/light", sky_color=(255, 255, 255), ground_color=(110, 110, 110), intensity=0.9)
        for cam in self.content.cameras:
            W, H = cam.size
            wxyz, position = camera_pose(cam.T)
            handle = scene.add_camera_frustum(
                node_name(cam.group, cam.cell or "", cam.name), fov=float(2 * np.arctan2(H / 2, cam.K[1, 1])),
                aspect=W / H, scale=FRUSTUM_SCALE, thickness=0.004, color=COLORS[cam.group],
                image=_texture(cam.files.get("img"), self.config.texture_size), wxyz=wxyz, position=position)
            handle.on_click(lambda _event, cam=cam: self.show_view(cam))
            self.frustums[cam.name if cam.cell is None else f"{cam.cell}/{cam.name}"] = handle
            self._items.append((handle, cam))
            self.groups.setdefault(cam.group, True)
        for layer in self.content.layers:
            layer = decimate(layer, self.config.max_faces)
            if layer.note:
                self.notes.append(layer.note)
            name = node_name(layer.group, layer.cell or "", layer.name)
            if layer.faces is None:
                colors = layer.colors if layer.colors is not None else np.array(layer.color, np.uint8)
                handle = scene.add_point_cloud(name, layer.vertices, colors, point_size=0.008, point_shape="circle")
                self.points[layer.name] = handle
            else:
                handle = self._mesh(name, layer)
                self.meshes[layer.name] = handle
            self._items.append((handle, layer))
            self.groups.setdefault(layer.group, layer.visible)
        position, target = initial_view(self.content)
        self.server.initial_camera.position = position
        self.server.initial_camera.look_at = target
        self.server.initial_camera.up = (0.0, 1.0, 0.0)
        for client in self.server.get_clients().values():  # a client already there looks at the new object
            client.camera.position, client.camera.look_at = position, target

    def _mesh(self, name: str, layer: Layer):
        if layer.colors is None:
            return self.server.scene.add_mesh_simple(name, layer.vertices, layer.faces, color=layer.color,
                                                     side="double")
        import trimesh

        mesh = trimesh.Trimesh(layer.vertices, layer.faces, vertex_colors=layer.colors, process=False)
        return self.server.scene.add_mesh_trimesh(name, mesh)

    # -- panel -------------------------------------------------------------------------------
    def _panel(self) -> None:
        gui = self.server.gui
        self.folder = gui.add_folder(self.content.title)
        with self.folder:
            self.notes_md = gui.add_markdown("\n\n".join(self.notes) or " ")
            for group, on in self.groups.items():
                box = gui.add_checkbox(group, initial_value=on)
                box.on_update(lambda _e, group=group, box=box: self._toggle(group, box.value))
            if self.content.cells:
                cell = gui.add_dropdown("cell", tuple(self.content.cells), initial_value=self.cell)
                cell.on_update(lambda _e, cell=cell: self._choose_cell(cell.value))
            self.metrics = gui.add_markdown(self._metrics_text()) if self.content.metrics else None
            self.view_md = gui.add_markdown("click a camera to see its image, mask and depth")
            blank = np.zeros((8, 8, 3), np.uint8)
            self.view_images = {kind: gui.add_image(blank, label=kind, visible=False)
                                for kind in ("img", "mask", "depth")}

    def _metrics_text(self) -> str:
        return f"**metrics, {self.cell}** (objects.csv)\n\n" + metrics_markdown(self.content.metrics.get(self.cell, []))

    def _toggle(self, group: str, on: bool) -> None:
        self.groups[group] = on
        self._refresh()

    def _choose_cell(self, cell: str) -> None:
        self.cell = cell
        if self.metrics is not None:
            self.metrics.content = self._metrics_text()
        self._refresh()

    def _refresh(self) -> None:
        """Show each node whose group is on and whose cell is the chosen one (or every cell)."""
        for handle, item in self._items:
            handle.visible = self.groups.get(item.group, True) and item.cell in (None, self.cell)

    def show_view(self, cam: Camera) -> None:
        """Put the clicked camera's image, mask and depth into the panel."""
        self.view_md.content = f"**{cam.name}**" + (f" ({cam.cell})" if cam.cell else "")
        for kind, handle in self.view_images.items():
            path = cam.files.get(kind)
            if path is None:
                handle.visible = False
                continue
            handle.image = _depth_image(path) if kind == "depth" else _texture(path, 512)
            handle.visible = True

    def remove(self) -> None:
        """Take this object's panel away (the scene is reset by the next object)."""
        self.folder.remove()
