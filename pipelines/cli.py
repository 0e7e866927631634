"""The ``3d43d`` console command: one subcommand per module, errors as one line, exit codes.

Each subcommand lives in its own module exposing

* ``HELP``: one line for ``3d43d --help``;
* ``add_arguments(parser)``: its flags (usually generated from its config dataclass);
* ``run(args) -> int``: does the work, returns the exit status (0 ok, 1 some objects failed).

:func:`main` turns :class:`core.errors.InputError` into ``error: <path>: <message>`` and exit
status 2, and Ctrl-C into status 130, so every command behaves the same way.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from core.allocator import keep_freed_memory
from core.errors import InputError

#: subcommand name -> module implementing it (imported lazily, so ``--help`` stays fast).
COMMANDS: dict[str, str] = {
    "doctor": "render.cli_doctor",
    "render": "render.cli",
    "shapes": "pipelines.cli_shapes",
    "dataset": "pipelines.cli_dataset",
    "train": "recon.cli_train",
    "evaluate": "recon.cli_evaluate",
    "reconstruct": "recon.cli_reconstruct",
    "score": "render.inverse.cli_score",
    "refine": "render.inverse.cli_refine",
    "import": "render.captures.cli_import",
    "study": "pipelines.cli_study",
    "sweep": "pipelines.cli_sweep",
    "report": "pipelines.cli_report",
    "demo": "pipelines.cli_demo",
    "view": "pipelines.cli_view",
}


def _load(name: str) -> object | None:
    """The module of command ``name``, or None when it is not built here."""
    module_name = COMMANDS[name]
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name != module_name:  # a real missing dependency, not an unbuilt command
            raise
        return None


def _chosen(argv: list[str]) -> str | None:
    """The subcommand named in ``argv`` (the first word that is one), else None."""
    return next((a for a in argv if a in COMMANDS), None)


def build_parser(argv: list[str] | None = None) -> tuple[argparse.ArgumentParser, dict[str, object]]:
    """The parser; only the chosen subcommand's module is imported and given its flags (every
    other one is listed by its help line), so ``3d43d render`` never imports torch."""
    parser = argparse.ArgumentParser(
        prog="3d43d",
        description="Render posed multi-view data, train and evaluate 3D43D, and run studies.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = _chosen(sys.argv[1:] if argv is None else argv)
    names = [chosen] if chosen else list(COMMANDS)
    modules = {name: m for name in names if (m := _load(name)) is not None}
    for name in COMMANDS:
        if name in modules:
            p = sub.add_parser(name, help=modules[name].HELP, description=modules[name].HELP)  # type: ignore[attr-defined]
            if chosen:
                modules[name].add_arguments(p)  # type: ignore[attr-defined]
        elif chosen:
            sub.add_parser(name)
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser(argv)
    args = parser.parse_args(argv)
    args.command_words = list(sys.argv[1:] if argv is None else argv)  # for reports: the command as typed
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s: %(message)s"
    )
    if not args.command:
        parser.print_help()
        return 2
    keep_freed_memory()  # training and evaluation reuse freed pages (core/allocator.py)
    try:
        return int(modules[args.command].run(args) or 0)  # type: ignore[attr-defined]
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
