"""Renderer throughput: our full pipeline beside a bare ``mi.render`` loop of the same scene.

Setting (issue 2): 224x224 px, 16 spp, a 20k-triangle mesh, studio lighting, RGB + depth + mask +
normals written to disk, on this machine's cores.  Printed side by side in one run:

* bare: ``mi.render`` of the colour pass only, same scene, sensor, integrator and poses;
* arrays: ``Renderer.render`` (colour + AOV pass, depth/normal post-processing), no disk;
* full: the ``3d43d render`` serial path (mesh loading, both passes, files written by a thread),
  with the same Renderer (scene, sensors, integrators) as the two rows above.

Usage: ``python benchmarks/bench_render.py [--objects 4] [--views 24] [--scene studio]``
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import trimesh

from core.batch import Executor
from render.meshes import MeshSource
from render.objects import render_meshes
from render.renderer import RenderConfig, Renderer, object_seed
from render.viewpoints import ViewpointConfig, sample_viewpoints


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=4)
    parser.add_argument("--views", type=int, default=24)
    parser.add_argument("--size", type=int, default=224)
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--scene", default="studio")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--workers2", action=argparse.BooleanOptionalAction, default=True,
                        help="also time the full path with 2 worker processes (1 thread each)")
    args = parser.parse_args()

    cfg = RenderConfig(width=args.size, height=args.size, spp=args.spp, scene=args.scene,
                       views=ViewpointConfig(kind="sphere", count=args.views, distance=2.0))
    mesh = trimesh.creation.icosphere(subdivisions=5)  # 20480 triangles
    mesh.apply_scale((1.0, 0.7, 0.5))
    tmp = Path(tempfile.mkdtemp(prefix="bench_render."))
    mesh_path = tmp / "mesh.ply"
    mesh.export(mesh_path)
    sources = [MeshSource(mesh_path, "bench", f"obj{i:03d}") for i in range(args.objects)]
    seeds = [object_seed(cfg.seed, s.category, s.model_id) for s in sources]
    n_views = args.objects * args.views

    renderer = Renderer(cfg)
    prepared = renderer.prepare(mesh_path)
    renderer.render(prepared, seed=0)  # warm-up: build the scene, compile kernels

    def bare() -> None:  # mi.render of the renderer's own scene, sensor and integrator
        for seed in seeds:
            views = sample_viewpoints(cfg.views, seed)
            for k in range(len(views)):
                renderer.colour_pass(renderer.default_K, views.T[k], seed=k)

    def arrays() -> None:
        for seed in seeds:
            renderer.render(prepared, seed=seed)

    def full() -> None:
        out = Path(tempfile.mkdtemp(prefix="out.", dir=tmp))
        batch = render_meshes(cfg, sources, out, Executor(), progress=False, renderer=renderer)
        assert not batch.failed, batch.failed

    def full_2_workers() -> None:
        out = Path(tempfile.mkdtemp(prefix="out.", dir=tmp))
        batch = render_meshes(cfg, sources, out, Executor(workers=2, recycle_every=500), progress=False)
        assert not batch.failed, batch.failed

    full()  # warm-up of the full path
    runs = {"bare": bare, "arrays": arrays, "full": full}
    if args.workers2:
        runs["full-2w"] = full_2_workers
    wall = {name: float("inf") for name in runs}
    cpu = dict(wall)
    for _ in range(args.rounds):  # interleaved rounds, best of each: robust to other load on the machine
        for name, fn in runs.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[name] = min(wall[name], time.perf_counter() - w0)
            cpu[name] = min(cpu[name], time.process_time() - c0)
    cores = os.cpu_count() or 1
    print(f"machine: {cores} cores (load average {os.getloadavg()[0]:.1f}), variant {renderer.variant.variant}; "
          f"{args.size}x{args.size} px, {args.spp} spp, {len(mesh.faces)} triangles, scene {args.scene}, {n_views} views")
    print("  pass       wall views/s   CPU s/view   views/s if the cores were ours (cores / CPU s per view)")
    for name in runs:
        if name == "full-2w":  # the work runs in child processes: no CPU time here
            print(f"  {name:8s} {n_views / wall[name]:10.2f}          n/a        n/a")
            continue
        print(f"  {name:8s} {n_views / wall[name]:10.2f} {cpu[name] / n_views:12.4f} {cores * n_views / cpu[name]:10.2f}")
    if "full-2w" in runs:
        print(f"  overhead full with 2 workers vs bare: wall {wall['full-2w'] / wall['bare'] - 1:+.1%}")
    print(f"  overhead full vs bare: wall {wall['full'] / wall['bare'] - 1:+.1%}, CPU {cpu['full'] / cpu['bare'] - 1:+.1%}")
    print(f"  overhead arrays (AOV pass + post-processing) vs bare: wall {wall['arrays'] / wall['bare'] - 1:+.1%}, "
          f"CPU {cpu['arrays'] / cpu['bare'] - 1:+.1%}")


if __name__ == "__main__":
    main()
