"""``3d43d doctor``: what this machine will use (Mitsuba variant, libLLVM, threads, torch device)."""

from __future__ import annotations

import argparse

HELP = "print the Mitsuba variant, libLLVM, thread count and torch device this machine uses"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--variant", default="", help="Mitsuba variant to try instead of the automatic choice")


def torch_device() -> str:
    """The device training and evaluation use with ``device = "auto"`` (core.devices)."""
    from core.devices import describe_device, resolve_device

    return describe_device(resolve_device("auto"))


def run(args: argparse.Namespace) -> int:
    from render import variant

    info = variant.configure(args.variant or None)
    import mitsuba as mi

    print(f"mitsuba        {mi.__version__}")
    print(f"variant        {info.variant} ({info.reason})")
    print(f"libLLVM        {info.llvm_path or 'none'}")
    print(f"threads        {variant.set_thread_count(0)}")
    print(f"torch device   {torch_device()}")
    return 0
