"""Whole processes, as a user runs them: ``3d43d render`` on one mesh beside a bare Mitsuba script.

Setting (issue 11): one 20k-triangle mesh, 24 views at 224², 16 spp, path tracing under an
environment map, PNGs written. Both are fresh processes, timed from ``exec`` to exit (start-up,
imports, scene build, kernel compilation, rendering, files), in interleaved rounds (best of each),
with their peak resident memory:

* bare: a minimal Mitsuba script (Mitsuba's PLY loader, two-sided diffuse, an envmap, one
  ``mi.render`` + ``write_bitmap`` per view): the floor for any tool doing this job;
* ``3d43d render``: the same views plus exact depth, mask and normals (the AOV pass), the three
  camera files, validation and the progress bar.

The in-process rates are in ``bench_render.py``. Usage:
``python benchmarks/bench_render_process.py [--views 24] [--size 224] [--rounds 3]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import trimesh

BARE = r'''
import math, os, sys
import numpy as np
import mitsuba as mi
mesh, out, views, size, spp = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
mi.set_variant(os.environ.get("BENCH_VARIANT", "llvm_ad_rgb"))
env = np.ones((128, 256, 3), np.float32) * 0.1
env[:40, 40:110] = 7.0  # one soft box, as bright as the studio's key light
scene = mi.load_dict({
    "type": "scene", "integrator": {"type": "path", "max_depth": 3},
    "env": {"type": "envmap", "bitmap": mi.Bitmap(env)},
    "mesh": {"type": "ply", "filename": mesh, "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse"}}},
})
sensor = mi.load_dict({
    "type": "perspective", "fov": 49.13, "fov_axis": "x",
    "sampler": {"type": "independent", "sample_count": spp},
    "film": {"type": "hdrfilm", "width": size, "height": size, "pixel_format": "rgb", "rfilter": {"type": "box"}},
})
params = mi.traverse(sensor)  # one sensor, moved per view: kernels are compiled once
os.makedirs(out, exist_ok=True)
import time
t0 = None
for k in range(views):
    if k == 1:
        t0 = time.perf_counter()  # in-loop rate: after the first view (kernel compilation)
    az, el = 2 * math.pi * k / views, math.radians(30.0)
    eye = [2 * math.cos(el) * math.sin(az), 2 * math.sin(el), 2 * math.cos(el) * math.cos(az)]
    params["to_world"] = mi.Transform4f().look_at(origin=eye, target=[0, 0, 0], up=[0, 1, 0])
    params.update()
    image = mi.render(scene, sensor=sensor, seed=k)
    mi.util.write_bitmap(os.path.join(out, f"{k:03d}.png"), image)
if t0 is not None:
    print("LOOP_VIEWS_PER_S", (views - 1) / (time.perf_counter() - t0))
'''


def timed(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(wall seconds, peak RSS MiB) of one child process; fails loudly when it fails."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{cmd[:3]} failed: {proc.stderr.read().decode()[-2000:]}")
    return wall, usage.ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=24)
    parser.add_argument("--size", type=int, default=224)
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()

    from render import variant

    info = variant.configure(None)  # the variant and libLLVM both processes use
    tmp = Path(tempfile.mkdtemp(prefix="bench_render_process."))
    mesh = trimesh.creation.icosphere(subdivisions=5)  # 20480 triangles
    mesh.apply_scale((0.5, 0.35, 0.25))  # already normalized (largest edge 1): both see the same object
    mesh.export(tmp / "mesh.ply")
    (tmp / "bare.py").write_text(BARE)
    env = {**os.environ, "BENCH_VARIANT": info.variant}
    bin_dir = Path(sys.executable).parent
    runs = {
        "bare": lambda r: [sys.executable, str(tmp / "bare.py"), str(tmp / "mesh.ply"), str(tmp / f"bare{r}"),
                           str(args.views), str(args.size), str(args.spp)],
        "3d43d render": lambda r: [str(bin_dir / "3d43d"), "render", str(tmp / "mesh.ply"), "--out", str(tmp / f"ours{r}"),
                                   "--width", str(args.size), "--height", str(args.size), "--spp", str(args.spp),
                                   "--views.kind", "ring", "--views.count", str(args.views), "--views.distance", "2"],
    }
    best = {name: (float("inf"), 0.0) for name in runs}
    for r in range(args.rounds):
        for name, cmd in runs.items():
            wall, rss = timed(cmd(r), env)
            best[name] = min(best[name], (wall, rss))
    print(f"machine: {os.cpu_count()} cores (load average {os.getloadavg()[0]:.1f}), variant {info.variant}; "
          f"one 20k-triangle mesh, {args.views} views at {args.size}², {args.spp} spp; best of {args.rounds} rounds")
    print("  process            wall s   views/s   peak RSS MiB")
    for name, (wall, rss) in best.items():
        print(f"  {name:16s} {wall:8.2f} {args.views / wall:9.2f} {rss:14.0f}")
    ratio = best["3d43d render"][0] / best["bare"][0]
    print(f"  3d43d render / bare: wall ×{ratio:.2f} (target ≤ ×1.3), memory ×{best['3d43d render'][1] / best['bare'][1]:.2f}")


if __name__ == "__main__":
    main()
