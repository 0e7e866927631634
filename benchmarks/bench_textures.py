"""Per-pixel textures: views per second of a textured mesh beside the same mesh untextured.

Setting (issue 12): 224², 16 spp, a 20k-triangle sphere with spherical UVs and a 1024² texture,
studio lighting, colour and AOV passes (``Renderer.render``, no disk), interleaved rounds, best
of each.  Target: the texture costs at most 20%.

Usage: ``python benchmarks/bench_textures.py [--views 24] [--size 224] [--rounds 3]``
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np
import trimesh
from PIL import Image

from render.meshes import prepare_mesh
from render.renderer import RenderConfig, Renderer
from render.viewpoints import ViewpointConfig


def textured_sphere(texture_size: int) -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=5)  # 20480 triangles
    x, y, z = mesh.vertices.T
    uv = np.stack([0.5 + np.arctan2(x, z) / (2 * np.pi), 0.5 + np.arcsin(np.clip(y, -1, 1)) / np.pi], axis=1)
    rng = np.random.default_rng(0)
    image = Image.fromarray(rng.integers(0, 255, (texture_size, texture_size, 3), dtype=np.uint8))
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=image)
    return mesh


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=24)
    parser.add_argument("--size", type=int, default=224)
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--texture", type=int, default=1024)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()

    renderer = Renderer(RenderConfig(width=args.size, height=args.size, spp=args.spp,
                                     views=ViewpointConfig(kind="sphere", count=args.views, distance=2.0)))
    textured = prepare_mesh(textured_sphere(args.texture))
    assert textured.textures and textured.textures[0].image.shape[:2] == (args.texture, args.texture)
    plain = replace(textured, textures=())  # same geometry, colours at the vertices
    meshes = {"untextured": plain, "textured": textured}
    for mesh in meshes.values():
        renderer.render(mesh, seed=0)  # warm-up: kernels of both paths
    best = {name: float("inf") for name in meshes}
    for _ in range(args.rounds):
        for name, mesh in meshes.items():
            start = time.perf_counter()
            renderer.render(mesh, seed=1)
            best[name] = min(best[name], time.perf_counter() - start)
    print(f"machine: {os.cpu_count()} cores (load average {os.getloadavg()[0]:.1f}), variant {renderer.variant.variant}; "
          f"{args.size}², {args.spp} spp, 20480 triangles, {args.texture}² texture, {args.views} views; best of {args.rounds}")
    for name, seconds in best.items():
        print(f"  {name:10s} {args.views / seconds:8.2f} views/s")
    print(f"  textured / untextured time: ×{best['textured'] / best['untextured']:.2f} (target ≤ ×1.20)")


if __name__ == "__main__":
    main()
