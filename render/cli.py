"""``3d43d render INPUT... --out DIR``: posed multi-view renderings in the OccNet layout.

Besides our own files each object folder gets the files other tools read (``--formats``, by
default NeRF-synthetic's ``transforms_{train,val,test}.json``; :mod:`render.formats`).
Resumable (complete objects are skipped; each object is written atomically; other settings into
the same ``--out`` are refused, naming the settings that differ: ``<out>/render.json``), robust
to bad meshes (one-line error, listed in ``<out>/failures.json``, exit status 1) and parallel
(``--workers N`` local processes, each recycled after ``--recycle-every`` objects so memory stays
bounded, or Ray actors). The work itself is :func:`render.objects.render_meshes`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from core import configs
from core.atomic import output_lock
from core.batch import add_executor_arguments, executor_from_args
from core.errors import InputError
from core.outputs import check_outputs
from render import layout, variant
from render.meshes import find_meshes
from render.objects import render_meshes
from render.renderer import RenderConfig
from render.scene import load_template

HELP = "render posed RGB, masks, depth and normals of meshes into OccNet-style object folders"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="+", metavar="INPUT", help="mesh files or folders (ShapeNet v1/v2 folders too)")
    parser.add_argument("--out", required=True, type=Path, help="output data set root")
    parser.add_argument("--config", type=Path, help="TOML file of render settings (flags override it)")
    add_executor_arguments(parser, "rendered", recycle_every=500)
    configs.add_arguments(parser, RenderConfig)


def resolve_config(args: argparse.Namespace) -> RenderConfig:
    """The render config: defaults, then ``--config`` TOML, then flags."""
    cfg = RenderConfig()
    if getattr(args, "config", None):
        cfg = configs.load_config_file(RenderConfig, args.config)
    return configs.apply_overrides(cfg, configs.overrides_from_args(args))


def run(args: argparse.Namespace) -> int:
    cfg = resolve_config(args)  # checked as it is built (RenderConfig.__post_init__)
    load_template(cfg.scene)  # a bad template, setting or variant fails here, before any work starts
    variant.configure(cfg.variant or None)
    executor = executor_from_args(args)
    out: Path = args.out
    check_outputs(datasets={"--out": out})
    executor.check_address()  # an unreachable Ray cluster fails before anything is written
    sources = find_meshes(args.inputs)
    if not sources:
        raise InputError("no mesh files found (" + ", ".join(str(i) for i in args.inputs) + ")")
    with output_lock(out, "render"):
        batch = render_meshes(cfg, sources, out, executor)
    failed, warned = len(batch.failed), len(batch.warned)
    print(f"rendered {len(batch.done)}, skipped {batch.skipped} (already done), failed {failed} -> {out}"
          + (f" (see {out / layout.FAILURES_FILE})" if failed else ""))
    print("formats for other tools: " + (", ".join(cfg.formats) if cfg.formats else "none")
          + " (--formats; docs/render.md, \"Formats for other tools\")")
    if warned:
        print(f"{warned} objects rendered with warnings (fallback materials for missing .mtl or texture files, face budget; "
              f"see {out / layout.WARNINGS_FILE}; --strict-materials fails them instead)")
    return 1 if failed else 0
