"""Rendering against peers, measured in one run: Blender Cycles (bpy), ``3d43d render``, bare Mitsuba.

Setting (issue 16): one 20k-triangle mesh (and N copies of it for a many-object run), 24 views on
a ring at 30° elevation, distance 2, 224², 16 spp, horizontal fov 49.13°, PNG files. Each tool runs
as a whole process (start-up, imports, scene, rendering, files), alternating, ``--rounds`` times;
the table gives medians and min–max, and each tool's in-loop rate (views per second once it is
rendering, start-up excluded), as the tool itself measures it.

* Blender Cycles on the CPU, as common ShapeNet renderers use it: default light paths (12
  bounces, Blender 5's defaults), no denoising, no adaptive sampling, a uniform world light,
  RGBA PNG only. ``bpy`` (from PyPI) is installed on first use into ``.venv-bpy/`` next to the
  project, never into the project's environment; where that fails the Blender rows say why.
* ``3d43d render``: all our outputs (RGB, mask, depth, normals, three camera files).
* bare Mitsuba: ``mi.render`` + ``write_bitmap`` per view (``bench_render_process.BARE``).

Run by ``make bench-peers`` (not by ``make bench`` or the tests). Usage:
``python benchmarks/bench_render_peers.py [--rounds 5] [--objects 20] [--views 24] [--size 224]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import trimesh

from bench_render_process import BARE  # the same bare loop as the whole-process benchmark

REPO = Path(__file__).resolve().parents[1]
BPY_VENV = REPO / ".venv-bpy"

BLENDER = r'''
import json, math, sys, time
t_start = time.perf_counter()
import bpy
from mathutils import Vector
args = json.loads(sys.argv[-1])
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = args["spp"]
scene.cycles.use_denoising = False
scene.cycles.use_adaptive_sampling = False
scene.render.resolution_x = scene.render.resolution_y = args["size"]
scene.render.resolution_percentage = 100
scene.render.film_transparent = True
scene.render.image_settings.file_format = "PNG"
scene.render.image_settings.color_mode = "RGBA"
world = bpy.data.worlds.new("world")
scene.world = world
world.use_nodes = True
world.node_tree.nodes["Background"].inputs[1].default_value = 1.0
camera = bpy.data.cameras.new("camera")
camera.sensor_fit = "HORIZONTAL"
camera.angle = math.radians(49.13)
camera_object = bpy.data.objects.new("camera", camera)
scene.collection.objects.link(camera_object)
scene.camera = camera_object
loop_seconds, views = 0.0, 0
for index, mesh_path in enumerate(args["meshes"]):
    for obj in [o for o in scene.objects if o.type == "MESH"]:
        bpy.data.objects.remove(obj, do_unlink=True)
    bpy.ops.wm.ply_import(filepath=mesh_path)  # Y-up file -> Blender's Z-up
    t0 = time.perf_counter()
    for k in range(args["views"]):
        az, el, d = 2 * math.pi * k / args["views"], math.radians(30.0), 2.0
        x, y, z = d * math.cos(el) * math.sin(az), d * math.sin(el), d * math.cos(el) * math.cos(az)
        camera_object.location = (x, -z, y)  # our y-up frame in Blender's z-up frame
        camera_object.rotation_euler = (-Vector((x, -z, y))).to_track_quat("-Z", "Y").to_euler()
        scene.render.filepath = f"{args['out']}/{index:03d}_{k:03d}.png"
        bpy.ops.render.render(write_still=True)
    if index > 0 or len(args["meshes"]) == 1:  # the first object of many warms up (kernels, BVH code)
        loop_seconds += time.perf_counter() - t0
        views += args["views"]
print("LOOP_VIEWS_PER_S", views / loop_seconds)
'''

OURS_IN_PROCESS = r'''
import sys, time
from render.renderer import RenderConfig, Renderer
from render.viewpoints import ViewpointConfig
views, size, spp, meshes = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
renderer = Renderer(RenderConfig(width=size, height=size, spp=spp,
                                 views=ViewpointConfig(kind="ring", count=views, distance=2.0)))
renderer.render(meshes[0])  # warm-up, as the loops of the other tools
t0 = time.perf_counter()
for mesh in meshes[1:] or meshes:
    renderer.render(mesh)
print("LOOP_VIEWS_PER_S", views * len(meshes[1:] or meshes) / (time.perf_counter() - t0))
'''


def ensure_bpy() -> tuple[Path | None, str]:
    """The python of ``.venv-bpy`` with bpy installed (made on first use), or None and why not."""
    python = BPY_VENV / "bin" / "python"
    probe = [str(python), "-c", "import bpy; print(bpy.app.version_string)"]
    if python.is_file():
        done = subprocess.run(probe, capture_output=True, text=True)
        if done.returncode == 0:
            return python, done.stdout.strip().splitlines()[-1]
    try:
        subprocess.run([sys.executable, "-m", "venv", str(BPY_VENV)], check=True, capture_output=True)
        print(f"installing bpy into {BPY_VENV} (first use, ~400 MB) ...", flush=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", "bpy"], check=True, capture_output=True, text=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        detail = getattr(exc, "stderr", "") or str(exc)
        return None, f"bpy could not be installed: {detail.strip().splitlines()[-1] if detail.strip() else exc}"
    done = subprocess.run(probe, capture_output=True, text=True)
    if done.returncode != 0:
        return None, f"bpy does not import: {done.stderr.strip().splitlines()[-1]}"
    return python, done.stdout.strip().splitlines()[-1]


def run_timed(cmd: list[str], env: dict[str, str]) -> tuple[float, float | None]:
    """(wall seconds, the in-loop views/s the process printed, if any)."""
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[:3])} failed:\n{done.stderr[-3000:]}")
    rate = next((float(line.split()[1]) for line in done.stdout.splitlines() if line.startswith("LOOP_VIEWS_PER_S")), None)
    return wall, rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--objects", type=int, default=20, help="objects of the many-object run (0: skip it)")
    parser.add_argument("--views", type=int, default=24)
    parser.add_argument("--size", type=int, default=224)
    parser.add_argument("--spp", type=int, default=16)
    args = parser.parse_args()

    from render import variant

    info = variant.configure(None)
    import mitsuba

    bpy_python, bpy_version = ensure_bpy()
    tmp = Path(tempfile.mkdtemp(prefix="bench_render_peers."))
    mesh = trimesh.creation.icosphere(subdivisions=5)  # 20480 triangles
    mesh.apply_scale((0.5, 0.35, 0.25))  # normalized already: every tool sees the same object
    meshes = []
    for i in range(max(args.objects, 1)):
        meshes.append(tmp / "in" / f"obj{i:03d}.ply")
        meshes[-1].parent.mkdir(exist_ok=True)
        mesh.export(meshes[-1])
    (tmp / "bare.py").write_text(BARE)
    (tmp / "ours_loop.py").write_text(OURS_IN_PROCESS)
    (tmp / "blender.py").write_text(BLENDER)
    env = {**os.environ, "BENCH_VARIANT": info.variant, "PYTHONPATH": str(REPO)}
    ours = Path(sys.executable).parent / "3d43d"
    flags = ["--width", str(args.size), "--height", str(args.size), "--spp", str(args.spp),
             "--views.kind", "ring", "--views.count", str(args.views), "--views.distance", "2"]

    def tools(objects: list[Path], r: int) -> dict[str, list[str] | None]:
        out = tmp / f"out{len(objects)}-{r}"
        return {  # bare: one scene, the same number of views (no per-object mesh loading)
            "Blender Cycles": None if bpy_python is None else [
                str(bpy_python), str(tmp / "blender.py"), "--", json.dumps(
                    {"meshes": [str(m) for m in objects], "out": str(out / "blender"), "views": args.views,
                     "size": args.size, "spp": args.spp})],
            "3d43d render": [str(ours), "render", *map(str, objects), "--out", str(out / "ours"), *flags],
            "bare Mitsuba": [sys.executable, str(tmp / "bare.py"), str(objects[0]), str(out / "bare"),
                             str(args.views * len(objects)), str(args.size), str(args.spp)],
        }

    runs = {"1 object": meshes[:1]} | ({f"{args.objects} objects": meshes} if args.objects > 1 else {})
    walls: dict[tuple[str, str], list[float]] = {}
    rates: dict[tuple[str, str], list[float]] = {}
    for label, objects in runs.items():
        for r in range(args.rounds):
            for tool, cmd in tools(objects, r).items():
                if cmd is None:
                    continue
                wall, rate = run_timed(cmd, env)
                walls.setdefault((label, tool), []).append(wall)
                if rate is not None:
                    rates.setdefault((label, tool), []).append(rate)
        loop = [sys.executable, str(tmp / "ours_loop.py"), str(args.views), str(args.size), str(args.spp),
                *map(str, objects if len(objects) > 1 else objects * 2)]
        for _ in range(args.rounds):
            rates.setdefault((label, "3d43d render"), []).append(run_timed(loop, env)[1])
    print(f"machine: {os.cpu_count()} cores (load average {os.getloadavg()[0]:.1f}); Mitsuba {mitsuba.__version__} "
          f"({info.variant}), Blender {bpy_version if bpy_python else 'n/a: ' + bpy_version}; one 20k-triangle mesh, "
          f"{args.views} views, {args.size}², {args.spp} spp; {args.rounds} alternating rounds, median (min–max)")
    print("| run | tool | whole process s | views/s (whole) | in-loop views/s |")
    print("|---|---|---:|---:|---:|")
    for label, objects in runs.items():
        n_views = args.views * len(objects)
        for tool in ("Blender Cycles", "3d43d render", "bare Mitsuba"):
            w = walls.get((label, tool))
            if not w:
                print(f"| {label} | {tool} | {bpy_version} | | |")
                continue
            rate = rates.get((label, tool))
            in_loop = f"{statistics.median(rate):.2f} ({min(rate):.2f}–{max(rate):.2f})" if rate else "—"
            print(f"| {label} | {tool} | {statistics.median(w):.2f} ({min(w):.2f}–{max(w):.2f}) | "
                  f"{n_views / statistics.median(w):.2f} | {in_loop} |")
        if ("1 object" == label) and walls.get((label, "Blender Cycles")):
            ratio = statistics.median(walls[(label, "Blender Cycles")]) / statistics.median(walls[(label, "3d43d render")])
            print(f"| {label} | Blender / 3d43d render, whole process | ×{ratio:.2f} (target ≥ ×2) | | |")


if __name__ == "__main__":
    main()
