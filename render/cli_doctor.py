"""``3d43d doctor``: what this machine will use (Mitsuba variant, libLLVM, threads, torch device)."""

from __future__ import annotations

import argparse

HELP = "print the Mitsuba variant, libLLVM, thread count and torch device this machine uses"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--variant", default="", help="Mitsuba variant to try instead of the automatic choice")


def torch_device() -> str:
    """``cuda:0 (<name>)``, ``mps`` or ``cpu``: the device torch code will use."""
    import torch

    if torch.cuda.is_available():
        return f"cuda:0 ({torch.cuda.get_device_name(0)})"
    if getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available():
        return "mps"
    return "cpu"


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
