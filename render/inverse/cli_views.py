"""The flags of the commands that check a mesh against posed views (``3d43d score``, ``3d43d refine``).

Not a command itself: the arguments both commands take, and the views they read from them
(render/inverse/observations.py reads them).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from render.images import add_keying_arguments, keying_from_args
from render.inverse.evidence import NAMES, Evidence, richest
from render.inverse.observations import ObservedViews, read_views


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags shared by score and refine: the mesh, its views, and where masks come from."""
    parser.add_argument("mesh", type=Path, metavar="MESH", help="mesh in the cameras' (normalized object) frame")
    parser.add_argument("--views", required=True, type=Path, metavar="FOLDER_OR_JSON",
                        help="object folder (cameras.json + mask/ [+ depth/]) or a cameras.json naming its images")
    parser.add_argument("--masks", nargs="+", metavar="MASK",
                        help="mask images, one per view of a camera file (object bright: 0/255 or 0/1)")
    add_keying_arguments(parser, "background colour in [0, 1] of images without alpha: other pixels are the object")
    add_inputs_arguments(parser)
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the per-view scores / the report as JSON here")


def add_inputs_arguments(parser: argparse.ArgumentParser) -> None:
    """``--inputs EVIDENCE`` and ``--noise-seed SEED`` (render/inverse/evidence.py)."""
    parser.add_argument("--inputs", choices=NAMES, metavar="EVIDENCE",
                        help="what is read of the views: rgb (the images only: masks derived from them, colour "
                             "compared), sil (masks), sil+depth (masks and depth), sil+depth-noisy (depth with the "
                             "sensor noise model); +poses also corrects the cameras. Default: the richest the views "
                             "have (sil+depth, else sil)")
    parser.add_argument("--noise-seed", type=int, default=0, metavar="SEED",
                        help="seed of the depth noise of --inputs sil+depth-noisy (default: 0)")


def chosen_evidence(args: argparse.Namespace, poses: bool = False) -> Evidence | None:
    """The evidence ``--inputs`` names (``poses``: with ``+poses`` added, as ``--refine-poses`` asks);
    None when it names none (the views decide: :func:`load_views`)."""
    if args.inputs is None:
        return None
    evidence = Evidence.parse(args.inputs)
    return Evidence.parse(evidence.name + "+poses") if poses and not evidence.poses else evidence


def load_views(args: argparse.Namespace, poses: bool = False) -> tuple[ObservedViews, Evidence]:
    """The views the flags of :func:`add_view_arguments` name, and the evidence read of them (without
    ``--inputs``: the richest the views have)."""
    evidence = chosen_evidence(args, poses)
    views = read_views(args.views, args.masks, keying_from_args(args), evidence=evidence, seed=args.noise_seed)
    return views, evidence or richest(views.depth is not None, poses)
