"""``3d43d view PATH [--port 8080] [--host 127.0.0.1] [--export scene.html]``: look at an object
folder, a data set, an evaluation or study folder, or a mesh with its cameras.json, in 3D in a
browser (viser; docs/viewer.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from core import configs

HELP = "look at an object folder, data set, evaluation / study folder or mesh in 3D in the browser (viser)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pipelines.viewer.config import ViewerConfig

    parser.add_argument("path", type=Path, metavar="PATH",
                        help="object folder, data set root, evaluation folder (--save-meshes), study folder, "
                             "or a mesh file (with a cameras.json beside it)")
    configs.add_arguments(parser, ViewerConfig)


def run(args: argparse.Namespace) -> int:
    from pipelines.viewer.app import export_html, serve
    from pipelines.viewer.config import ViewerConfig

    config = configs.apply_overrides(ViewerConfig(), configs.overrides_from_args(args))
    if config.export:
        out = export_html(args.path, config, Path(config.export))
        print(f"3d43d view: wrote {out} ({out.stat().st_size / 1e6:.1f} MB, opens in a browser without a server)")
        return 0
    return serve(args.path, config)
