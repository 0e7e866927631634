"""The one choice of torch device, shared by training, evaluation, reconstruction and ``doctor``."""

from __future__ import annotations

from typing import Any

from core.errors import InputError


def resolve_device(choice: str = "auto", setting: str = "device") -> Any:
    """The ``torch.device`` of ``choice``: ``auto`` is CUDA when available, else the CPU (Apple's
    ``mps`` only when asked for by name: its float64 and sparse ops are incomplete); ``cuda``
    without a CUDA device is an InputError naming ``setting``; anything else as torch reads it."""
    import torch

    if choice == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(choice)
    except RuntimeError:
        raise InputError(f"{setting} {choice!r} is not a torch device (auto, cpu, cuda, cuda:N)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"{setting} is {choice!r} but no CUDA device is available")
    return device


def describe_device(device: Any) -> str:
    """``cuda:0 (<GPU name>)`` or ``cpu``."""
    import torch

    if device.type == "cuda":
        index = device.index or 0
        return f"cuda:{index} ({torch.cuda.get_device_name(index)})"
    return str(device)
