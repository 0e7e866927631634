"""``3d43d view``: the scene it builds (server side: frustum poses, meshes, metrics equal to
objects.csv), bad input, and the page drawn in a real headless Chromium (slow).

``VIEWER_SCREENSHOT=docs/img/viewer.png`` makes the object-folder browser test write its
screenshot there (docs/viewer.md shows it)."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers_eval import SphereModel, make_eval_dataset, stand_in_loader
from helpers_render import coloured_boxes

from pipelines.cli import main
from pipelines.viewer.app import Viewer, check_port
from pipelines.viewer.config import ViewerConfig
from pipelines.viewer.evaluation import PANEL_METRICS
from pipelines.viewer.scene import metrics_markdown
from pipelines.viewer.sources import open_source
from render.cameras import camera_center

REPO = Path(__file__).resolve().parents[1]
VIEWS = 4


def _with_mesh_and_views(folder: Path, mesh_path: Path) -> Path:
    """Give a helpers_eval object folder what a render has: a source mesh (coloured boxes, its
    loc / scale in cameras.json), masks and depth maps."""
    from render.meshes import prepare_mesh

    coloured_boxes().export(mesh_path)
    prepared = prepare_mesh(mesh_path)
    doc = json.loads((folder / "cameras.json").read_text())
    doc.update(source=str(mesh_path), loc=prepared.loc.tolist(), scale=float(prepared.scale))
    (folder / "cameras.json").write_text(json.dumps(doc))
    from PIL import Image

    (folder / "mask").mkdir(exist_ok=True)
    (folder / "depth").mkdir(exist_ok=True)
    w, h = doc["image_size"]
    for k in range(len(doc["views"])):
        disc = np.hypot(*np.meshgrid(np.arange(w) - w / 2, np.arange(h) - h / 2)) < w / 4
        Image.fromarray((disc * 255).astype(np.uint8)).save(folder / "mask" / f"{k:03d}.png")
        np.savez(folder / "depth" / f"{k:03d}.npz", depth=np.where(disc, 1.8, 0).astype(np.float32))
    return folder


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    """A real object folder of ``3d43d render`` (Mitsuba): the coloured boxes from 4 views, 96 px."""
    from helpers_render import small_config

    from render.renderer import Renderer
    from render.viewpoints import ViewpointConfig
    from render.writer import write_object_folder

    root = tmp_path_factory.mktemp("render")
    coloured_boxes().export(root / "boxes.ply")
    config = small_config(width=96, height=96, views=ViewpointConfig(kind="sphere", count=VIEWS, distance=2.2))
    return write_object_folder(Renderer(config).render(root / "boxes.ply", seed=3), root / "meshes" / "boxes")


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    root = make_eval_dataset(tmp_path_factory.mktemp("view") / "data", categories=("ball",), per_category=2,
                             views=VIEWS)
    _with_mesh_and_views(root / "ball" / "ball-00000", root.parent / "boxes.ply")
    return root


class SmallSphere(SphereModel):
    """A second stand-in: a smaller sphere (inside the first run's), so the two runs differ."""

    def encode(self, images, K, T):
        return 0.6 * super().encode(images, K, T)


@pytest.fixture(scope="module")
def evaluation(data) -> Path:
    """A real evaluation (``--save-meshes``) of two stand-in runs on the tiny data set."""
    from recon.evaluate import EvaluationConfig, evaluate_runs
    from recon.extraction import ExtractionConfig
    from recon.metrics import MetricsConfig

    runs = [data.parent / "runs" / "good", data.parent / "runs" / "small"]
    for r in runs:
        r.mkdir(parents=True)
    loader = stand_in_loader({"good": SphereModel(), "small": SmallSphere()}, model_names={"small": "occnet"})
    config = EvaluationConfig(views=(1, 2), viewpoints=("all", "all+noise:5:0.02"), save_meshes=True,
                              extraction=ExtractionConfig(resolution_0=8, upsampling_steps=1),
                              metrics=MetricsConfig(n_surface_points=1000))
    out = data.parent / "eval"
    evaluate_runs(runs, data, out, config, load_model=loader, progress=False)
    return out


def _viewer(path: Path, **settings) -> Viewer:
    config = ViewerConfig(port=0, **settings)
    return Viewer(open_source(path, config), config, port=0)


def _port_free(port: int) -> bool:
    try:
        check_port("127.0.0.1", port)
        return True
    except Exception:  # noqa: BLE001
        return False


def test_object_folder_scene(rendered):
    folder = rendered
    doc = json.loads((folder / "cameras.json").read_text())
    viewer = _viewer(folder)
    try:
        scene = viewer.scene
        assert sorted(scene.frustums) == [f"view {k:03d}" for k in range(VIEWS)]
        for k, view in enumerate(doc["views"]):
            frustum = scene.frustums[f"view {k:03d}"]
            np.testing.assert_allclose(frustum.position, camera_center(np.asarray(view["T"])), atol=1e-5)
            from viser import transforms

            R = transforms.SO3(np.asarray(frustum.wxyz)).as_matrix()  # camera-to-world: the transpose of T's R
            np.testing.assert_allclose(R, np.asarray(view["T"])[:, :3].T, atol=1e-5)
        mesh = scene.meshes["mesh"]
        assert mesh.visible
        # +y up, and the first viewpoint looks at the mesh's centre from away from every camera
        vertices = next(layer.vertices for layer in scene.content.layers if layer.name == "mesh")
        assert np.abs(vertices).max() == pytest.approx(0.5, abs=1e-5)  # the normalized frame of cameras.json
        np.testing.assert_allclose(viewer.server.initial_camera.look_at, (vertices.min(0) + vertices.max(0)) / 2,
                                   atol=1e-5)
        np.testing.assert_allclose(viewer.server.initial_camera.up, (0, 1, 0))
        sight = viewer.server.initial_camera.position - viewer.server.initial_camera.look_at
        for view in doc["views"]:
            centre = camera_center(np.asarray(view["T"]))
            assert np.dot(sight, centre) / np.linalg.norm(sight) / np.linalg.norm(centre) < np.cos(np.radians(25))
        assert not scene.points  # a render has no point files
        # clicking a camera shows its image, mask and depth in the panel
        cam = next(c for c in scene.content.cameras if c.name == "view 002")
        scene.show_view(cam)
        assert "view 002" in scene.view_md.content
        assert all(scene.view_images[k].visible for k in ("img", "mask", "depth"))
        assert scene.view_images["mask"].image.max() == 255
        scene._toggle("views", False)
        assert not any(f.visible for f in scene.frustums.values())
    finally:
        viewer.stop()


def test_decimation_and_subsampling(data):
    viewer = _viewer(data / "ball" / "ball-00000", max_faces=30, max_points=500)  # its source: the boxes
    try:
        assert len(viewer.scene.meshes["mesh"].faces) <= 30
        assert any("decimated for display" in note for note in viewer.scene.notes)
        assert "decimated for display" in viewer.scene.notes_md.content
        assert len(viewer.scene.points["surface samples"].points) == 500
    finally:
        viewer.stop()


def test_evaluation_scene_matches_the_csv(evaluation, data):
    with open(evaluation / "objects.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["model_id"] == "ball-00000"]
    viewer = _viewer(evaluation, data=str(data))
    try:
        source, scene = viewer.source, viewer.scene
        assert source.keys == ["ball/ball-00000", "ball/ball-00001"]
        cells = scene.content.cells
        assert cells == ["1v-all", "1v-all+noise_5_0.02", "2v-all", "2v-all+noise_5_0.02"]
        for cell in cells:
            scene._choose_cell(cell)
            views, regime = int(cell[0]), cell.split("-", 1)[1].replace("_", ":")
            mine = [r for r in rows if r["views"] == str(views) and r["viewpoints"] == regime]
            assert {r["run"] for r in mine} == {"3D43D", "OccNet"}
            expected = [(r["run"], {label: r[col] for label, col in PANEL_METRICS.items()}) for r in mine]
            assert scene.metrics.content.endswith(metrics_markdown(expected))
            for r in mine:  # each prediction's numbers, as the panel prints them
                assert f"| {r['run']} | {float(r['iou']):.4f} | {float(r['chamfer_l1']):.4f} | " \
                       f"{float(r['fscore']):.4f} |" in scene.metrics.content
                mesh = scene.meshes[f"{r['run']} {cell}"]
                assert mesh.visible
            # the input views of the cell, where the data set has them, and no other cell's meshes
            ids = [int(i) for i in mine[0]["view_ids"].split()]
            doc = json.loads((data / "ball" / "ball-00000" / "cameras.json").read_text())
            for k in ids:
                frustum = scene.frustums[f"{cell}/input views view {k:03d}"]
                assert frustum.visible
                np.testing.assert_allclose(frustum.position, camera_center(np.asarray(doc["views"][k]["T"])), atol=1e-5)
            given = [n for n in scene.frustums if n.startswith(f"{cell}/given cameras")]
            assert len(given) == (views if "noise" in cell else 0)  # the noisy cameras the models were given
            for name, handle in scene.meshes.items():  # only this cell's predictions (and the ground truth)
                assert handle.visible == (name == "ground truth" or name.endswith(f" {cell}")), name
        assert "ground truth" in scene.meshes  # the data set's mesh of this object
        viewer.show("ball/ball-00001")  # the other object, loaded when picked
        assert viewer.scene.content.title == "ball/ball-00001"
        assert "ground truth" in viewer.scene.points  # no mesh there: its surface samples
    finally:
        viewer.stop()


def test_refinement_variants_are_toggled(evaluation, data, tmp_path):
    """A refined row (``<run>+refine-<variant>``, as evaluate writes with refine.variants) is its
    own switch, off at first, in the variant's colour, with its own metrics row."""
    folder = tmp_path / "eval"
    shutil.copytree(evaluation, folder)
    with open(folder / "objects.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        columns, rows = reader.fieldnames, list(reader)
    row = next(r for r in rows if r["run"] == "3D43D" and r["views"] == "1" and r["viewpoints"] == "all"
               and r["model_id"] == "ball-00000")
    refined = {**row, "run": "3D43D+refine-sil", "iou": "0.9123"}
    with open(folder / "objects.csv", "a", newline="") as fh:
        csv.DictWriter(fh, columns).writerow(refined)
    target = folder / "meshes" / "3D43D+refine-sil" / "ball" / "ball-00000"
    target.mkdir(parents=True)
    shutil.copy(folder / "meshes" / "3D43D" / "ball" / "ball-00000" / "1v-all.ply", target / "1v-all.ply")
    viewer = _viewer(folder, data=str(data))
    try:
        scene = viewer.scene
        mesh = scene.meshes["3D43D+refine-sil 1v-all"]
        assert not mesh.visible and scene.groups["3D43D+refine-sil"] is False
        assert tuple(mesh.color) != tuple(scene.meshes["3D43D 1v-all"].color)
        scene._toggle("3D43D+refine-sil", True)
        assert mesh.visible
        assert "| 3D43D+refine-sil | 0.9123 |" in scene.metrics.content
    finally:
        viewer.stop()


def test_data_set_and_mesh_file(data, tmp_path):
    loaded = []
    config = ViewerConfig(port=0)
    source = open_source(data, config)
    assert source.kind == "data set" and source.keys == ["ball/ball-00000", "ball/ball-00001"]
    load = source.load
    source.load = lambda key: loaded.append(key) or load(key)
    viewer = Viewer(source, config, port=0)
    try:
        assert loaded == ["ball/ball-00000"]  # lazy: one object at a time
        import time

        viewer.picker.value = "ball/ball-00001"  # as the panel's object list does
        for _ in range(100):
            if viewer.scene.content.title == "ball/ball-00001":
                break
            time.sleep(0.05)
        assert loaded == ["ball/ball-00000", "ball/ball-00001"] and viewer.shown == set(loaded)
        scene = viewer.scene
        assert len(scene.frustums) == VIEWS and not scene.meshes  # no source mesh there
        assert any("no mesh" in n for n in scene.notes)
        assert scene.points["occupancy points"].visible is False  # shown on demand
        assert len(scene.points["occupancy points"].points) == 4000
        inside = np.linalg.norm(scene.points["occupancy points"].points.astype(float), axis=1) < 0.3
        red = (np.asarray(scene.points["occupancy points"].colors) == (220, 40, 40)).all(axis=1)
        assert (red == inside).mean() > 0.98  # inside the sphere red, outside blue (float16 points at the edge)
        assert len(scene.points["surface samples"].points) == 4000
    finally:
        viewer.stop()
    # a single mesh with a cameras.json beside it
    shutil.copy(data / "ball" / "ball-00001" / "cameras.json", tmp_path / "cameras.json")
    mesh = coloured_boxes()
    mesh.export(tmp_path / "pred.ply")
    corrected = json.loads((tmp_path / "cameras.json").read_text())  # as refine --refine-poses writes them
    for view in corrected["views"]:
        view["T"] = (np.asarray(view["T"]) + [[0, 0, 0, 0.1]] * 3).tolist()
    (tmp_path / "pred.cameras.json").write_text(json.dumps(corrected))
    viewer = _viewer(tmp_path / "pred.ply")
    try:
        assert viewer.source.kind == "mesh" and list(viewer.scene.meshes) == ["pred"]
        frustums = viewer.scene.frustums
        assert len(frustums) == 2 * VIEWS
        for k, view in enumerate(corrected["views"]):
            np.testing.assert_allclose(frustums[f"corrected cameras view {k:03d}"].position,
                                       camera_center(np.asarray(view["T"])), atol=1e-5)
            assert tuple(frustums[f"corrected cameras view {k:03d}"].color) != tuple(frustums[f"view {k:03d}"].color)
    finally:
        viewer.stop()


def test_a_broken_object_of_a_data_set_is_said_in_the_panel(data, tmp_path):
    import time

    root = shutil.copytree(data, tmp_path / "data")
    (root / "ball" / "ball-00001" / "cameras.json").write_text("{")
    viewer = _viewer(root)
    try:
        viewer.picker.value = "ball/ball-00001"
        for _ in range(100):
            if "cannot show" in viewer.status.content:
                break
            time.sleep(0.05)
        assert "cannot show ball/ball-00001" in viewer.status.content and "not valid JSON" in viewer.status.content
        assert viewer.scene.content.title == "ball/ball-00000"  # still there
    finally:
        viewer.stop()


def test_export_writes_one_html_file(rendered, tmp_path):
    out = tmp_path / "scene.html"
    assert main(["view", str(rendered), "--export", str(out)]) == 0
    text = out.read_text()
    assert "__VISER_EMBED_DATA__" in text and "http://" not in text.split("__VISER_EMBED_DATA__")[1][:200]
    assert not list(tmp_path.glob("*.tmp*"))


def test_bad_input(tmp_path, evaluation, capsys):
    def error(*argv) -> str:
        assert main(["view", *map(str, argv)]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1, lines
        return lines[0]

    (tmp_path / "empty").mkdir()
    assert "not an object folder" in error(tmp_path / "empty")
    assert "no such file" in error(tmp_path / "nothing")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "cameras.json").write_text("{")
    assert "cameras.json" in error(tmp_path / "broken")
    bare = tmp_path / "bare-eval"  # an evaluation without --save-meshes
    bare.mkdir()
    shutil.copy(evaluation / "objects.csv", bare / "objects.csv")
    assert "--save-meshes" in error(bare)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        line = error(evaluation, "--port", port)
        assert f"port {port}" in line and "in use" in line and "--port" in line
    assert "port must be" in error(evaluation, "--port", 70000)


def test_study_folder_finds_its_evaluations(evaluation, data, tmp_path):
    """A study's results.json names its evaluation stages; they live in the cache beside its data sets."""
    cache = tmp_path / "cache"
    root = cache / "datasets" / "procedural-abc" / "data"
    shutil.copytree(data, root)
    shutil.copytree(evaluation, cache / "evaluate" / "3d43d-1v-all-0123")
    study = tmp_path / "out" / "tiny"
    study.mkdir(parents=True)
    (study / "results.json").write_text(json.dumps({
        "dataset": {"root": str(root), "eval_root": str(root)},
        "provenance": {"stages": [{"kind": "train", "name": "3d43d", "id": "9"},
                                  {"kind": "evaluate", "name": "3d43d-1v-all", "id": "0123"}]}}))
    viewer = _viewer(study)
    try:
        assert viewer.source.kind == "study" and viewer.source.keys == ["ball/ball-00000", "ball/ball-00001"]
        assert "ground truth" in viewer.scene.meshes and "3D43D 1v-all" in viewer.scene.meshes
        assert any(n.startswith("1v-all/input views") for n in viewer.scene.frustums)
    finally:
        viewer.stop()
    (study / "results.json").write_text(json.dumps({"dataset": {}, "provenance": {"stages": []}}))
    assert main(["view", str(study)]) == 2


def test_host_warning():
    from pipelines.viewer.app import host_warning

    assert host_warning("127.0.0.1") is None and host_warning("localhost") is None
    line = host_warning("0.0.0.0")
    assert "0.0.0.0" in line and "no authentication" in line and "\n" not in line


# ---------------------------------------------------------------------------------------------
# In a real browser
# ---------------------------------------------------------------------------------------------


def _chromium() -> str:
    found = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
    if found is None:
        pytest.skip("no Chromium found (Debian: apt-get install chromium; .ci/run installs it): browser test skipped")
    return found


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Browser:
    """Headless Chromium (software WebGL) driven over the DevTools protocol: open a page, then
    take screenshots until the scene is drawn (a page served over a websocket draws when its
    data arrives, so a fixed wait is either too short or too long)."""

    def __init__(self, tmp: Path, size=(1400, 800)):
        port = _free_port()
        self.proc = subprocess.Popen(
            [_chromium(), "--headless=new", "--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
             "--hide-scrollbars", "--no-first-run", f"--user-data-dir={tmp / 'chromium'}",
             f"--window-size={size[0]},{size[1]}", f"--remote-debugging-port={port}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.socket, self._id = self._connect(port), 0

    def _connect(self, port: int):
        import time
        import urllib.request

        from websockets.sync.client import connect

        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as reply:
                    pages = [t for t in json.load(reply) if t["type"] == "page"]
                return connect(pages[0]["webSocketDebuggerUrl"], max_size=None, open_timeout=10)
            except (OSError, IndexError, KeyError):
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise
                time.sleep(0.3)

    def call(self, method: str, **params):
        self._id += 1
        self.socket.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            reply = json.loads(self.socket.recv(timeout=60))
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def screenshot(self, url: str, ready, timeout: float = 40.0) -> np.ndarray:
        """The page at ``url`` as (H, W, 3) int, once ``ready(image)`` holds (or the last one at ``timeout``)."""
        import base64
        import io
        import time

        from PIL import Image

        self.call("Page.navigate", url=url)
        deadline = time.monotonic() + timeout
        while True:
            time.sleep(0.5)
            try:
                data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
            except RuntimeError:  # the page is not ready to be captured yet
                if time.monotonic() > deadline:
                    raise
                continue
            image = np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(int)
            if ready(image) or time.monotonic() > deadline:
                self.png = data
                return image

    def close(self) -> None:
        self.socket.close()
        self.proc.terminate()
        self.proc.wait(timeout=10)


@pytest.fixture
def browser(tmp_path):
    found = Browser(tmp_path)
    yield found
    found.close()


def _centre(image: np.ndarray) -> np.ndarray:
    h, w, _ = image.shape
    return image[int(0.3 * h):int(0.7 * h), int(0.38 * w):int(0.62 * w)]


def _frustum_pixels(image: np.ndarray) -> int:
    """Blue frustum-line pixels left of the panel (the axes gizmo in the corner left out)."""
    h, w, _ = image.shape
    part = image[:, : int(0.65 * w)].copy()
    part[h - 110:, :110] = 255
    r, g, b = part[..., 0], part[..., 1], part[..., 2]
    return int(((b > r + 60) & (b > g + 30)).sum())


def _serve(path: Path, *flags: str):
    """``3d43d view PATH`` in a subprocess on a free loopback port, once it says it serves."""
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "pipelines.cli", "view", str(path), "--port", str(port), *flags],
                            cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    for line in proc.stdout:
        if f":{port}/" in line and "Ctrl-C" in line:
            return proc, port
    raise AssertionError(f"3d43d view did not start (exit {proc.wait()})")


def _stop(proc, port: int) -> None:
    proc.send_signal(signal.SIGINT)
    rest = proc.communicate(timeout=20)[0]
    assert proc.returncode == 0, rest
    assert "stopped" in rest
    assert _port_free(port)


def _green_mesh(image: np.ndarray) -> int:
    """Pixels of the green boxes mesh in the middle of the canvas."""
    r, g, b = (_centre(image)[..., i] for i in range(3))
    return int(((g > r + 40) & (g > b + 20)).sum())


def _orange_mesh(image: np.ndarray) -> int:
    """Pixels of the orange predicted sphere in the middle of the canvas."""
    r, g, b = (_centre(image)[..., i] for i in range(3))
    return int(((r > 100) & (r > g + 40) & (g > b + 10)).sum())


def _panel_drawn(image: np.ndarray, text: int = 400) -> bool:
    """The object's panel (dark text right of the canvas) has arrived."""
    h, w, _ = image.shape
    return int((image[: h // 2, int(0.72 * w):].max(axis=-1) < 90).sum()) > text


def test_serves_its_page_and_ctrl_c_ends_it(rendered):
    """Without a browser too: the command serves viser's bundled page, and SIGINT ends it with
    status 0, its port free again."""
    import urllib.request

    proc, port = _serve(rendered)
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as reply:
            page = reply.read().decode()
        assert reply.status == 200 and "<html" in page.lower() and "https://" not in page.split("<body")[0]
        assert not _port_free(port)
    finally:
        _stop(proc, port)


@pytest.mark.slow
def test_object_folder_and_its_export_in_the_browser(rendered, tmp_path, browser):
    proc, port = _serve(rendered)
    try:
        image = browser.screenshot(f"http://127.0.0.1:{port}/", lambda im: _green_mesh(im) > 300
                                   and _frustum_pixels(im) > 100 and _panel_drawn(im))
    finally:
        _stop(proc, port)
    assert image.std() > 10  # not a blank canvas
    assert _green_mesh(image) > 300, "no mesh in the middle of the canvas"
    assert _frustum_pixels(image) > 100, "no camera frustums"
    assert _panel_drawn(image), "no panel"
    target = os.environ.get("VIEWER_SCREENSHOT")
    if target:
        import io

        from PIL import Image

        shot = Image.open(io.BytesIO(browser.png)).convert("RGB")
        shot.quantize(colors=64, method=Image.Quantize.MEDIANCUT).save(target, optimize=True)
    # the same scene exported as one HTML file opens without a server
    out = tmp_path / "scene.html"
    assert main(["view", str(rendered), "--export", str(out)]) == 0
    image = browser.screenshot(out.as_uri(), lambda im: _green_mesh(im) > 300 and _frustum_pixels(im) > 100)
    assert _green_mesh(image) > 300 and _frustum_pixels(image) > 100, "the exported page draws no scene"


@pytest.mark.slow
def test_evaluation_in_the_browser(evaluation, data, tmp_path, browser):
    proc, port = _serve(evaluation, "--data", str(data))
    try:
        image = browser.screenshot(f"http://127.0.0.1:{port}/", lambda im: _orange_mesh(im) > 300 and _panel_drawn(im))
    finally:
        _stop(proc, port)
    assert image.std() > 10
    assert _orange_mesh(image) > 300, "no predicted mesh in the middle of the canvas"
    assert _panel_drawn(image), "no panel"
