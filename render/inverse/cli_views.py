"""The flags of the commands that check a mesh against posed views (``3d43d score``, ``3d43d refine``).

Not a command itself: the arguments both commands take, and the views they read from them
(render/inverse/observations.py reads them).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from render.images import add_keying_arguments, keying_from_args
from render.inverse.observations import ObservedViews, read_views


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags shared by score and refine: the mesh, its views, and where masks come from."""
    parser.add_argument("mesh", type=Path, metavar="MESH", help="mesh in the cameras' (normalized object) frame")
    parser.add_argument("--views", required=True, type=Path, metavar="FOLDER_OR_JSON",
                        help="object folder (cameras.json + mask/ [+ depth/]) or a cameras.json naming its images")
    parser.add_argument("--masks", nargs="+", metavar="MASK",
                        help="mask images, one per view of a camera file (object bright: 0/255 or 0/1)")
    add_keying_arguments(parser, "background colour in [0, 1] of images without alpha: other pixels are the object")
    parser.add_argument("--no-depth", action="store_true", help="ignore the views' depth even when they have it")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the per-view scores / the report as JSON here")


def load_views(args: argparse.Namespace) -> ObservedViews:
    """The views the flags of :func:`add_view_arguments` name."""
    return read_views(args.views, args.masks, keying_from_args(args), depth=not args.no_depth)
