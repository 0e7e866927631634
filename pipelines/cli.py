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
    "score": "render.cli_score",
    "refine": "render.cli_refine",
    "study": "pipelines.cli_study",
    "sweep": "pipelines.cli_sweep",
    "report": "pipelines.cli_report",
    "demo": "pipelines.cli_demo",
}


def _available() -> dict[str, object]:
    modules = {}
    for name, module_name in COMMANDS.items():
        try:
            modules[name] = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:  # a real missing dependency, not an unbuilt command
                raise
    return modules


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    parser = argparse.ArgumentParser(
        prog="3d43d",
        description="Render posed multi-view data, train and evaluate 3D43D, and run studies.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = _available()
    for name, module in modules.items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)  # type: ignore[attr-defined]
        module.add_arguments(p)  # type: ignore[attr-defined]
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s: %(message)s"
    )
    if not args.command:
        parser.print_help()
        return 2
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
