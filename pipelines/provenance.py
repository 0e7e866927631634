"""Where a result came from: the machine, the code commit, and the wall time of each stage."""

from __future__ import annotations

import json
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def code_commit() -> str:
    """The git commit of this checkout (``+dirty`` with uncommitted changes to tracked files), or "unknown"."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=REPO, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def machine() -> dict[str, Any]:
    """The machine: OS, CPU model and count, GPU (when torch sees one)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = None
    try:
        import torch

        if torch.cuda.is_available():
            gpu = torch.cuda.get_device_name(0)
    except ImportError:
        pass
    return {"os": f"{platform.system()} {platform.release()}", "cpu": cpu,
            "cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
            "gpu": gpu, "python": platform.python_version()}


def machine_line(info: dict[str, Any] | None = None) -> str:
    """``machine()`` in words, e.g. "2 CPU cores (AMD EPYC ...), no GPU, code a8529ab0c1d2"."""
    info = info or {**machine(), "commit": code_commit()}
    gpu = f"GPU {info['gpu']}" if info.get("gpu") else "no GPU"
    return f"Machine: {info['cpus']} CPU cores ({info['cpu']}), {gpu}; code {info.get('commit', 'unknown')}"


def stage_times(stages: list[tuple[Any, Path]]) -> list[dict[str, Any]]:
    """Kind, name, id, seconds, finish time and finishing code commit of every done stage
    (``(Stage, root)`` pairs).

    ``code`` is None for stages finished before stage records carried it."""
    out = []
    for stage, root in stages:
        marker = stage.folder(root) / "stage.json"
        if marker.is_file():
            done = json.loads(marker.read_text())
            out.append({"kind": stage.kind, "name": stage.name, "id": stage.id, "seconds": done.get("seconds"),
                        "finished": done.get("finished"), "code": done.get("code")})
    return out
