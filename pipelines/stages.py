"""Cached pipeline stages: a stage's folder is named by the content id of its inputs.

A :class:`Stage` is *what* to compute (its kind, a readable name, and every input that can change
its result, as plain JSON).  Its folder is ``<root>/<kind>/<name>-<id>`` where ``id`` hashes the
inputs, and it is *done* when ``stage.json`` exists there.  So

* re-running a study finds finished stages by name and skips them;
* changing one input (one model's config, the data set) changes only the ids that depend on it;
* an interrupted stage has no ``stage.json`` and is run again, and the stage bodies themselves
  resume (data sets per object, training from its last checkpoint, evaluation per object).
"""

from __future__ import annotations

import datetime as _dt
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from core.atomic import output_lock, write_json
from core.configs import config_id
from pipelines.provenance import code_commit

MARKER = "stage.json"


@dataclass
class Stage:
    """One unit of cached work."""

    kind: str
    """Stage kind: ``dataset``, ``train`` or ``evaluate`` (the folder under the root)."""
    name: str
    """Readable part of the folder name, e.g. the model name."""
    inputs: dict[str, Any]
    """Everything that determines the result, as plain JSON (configs, upstream ids)."""
    depends_on: list["Stage"] = field(default_factory=list)
    """Upstream stages (their ids are part of ``inputs`` already; kept for the plan)."""

    @property
    def id(self) -> str:
        return config_id({"kind": self.kind, "inputs": self.inputs})

    def folder(self, root: Path) -> Path:
        return Path(root) / self.kind / f"{self.name}-{self.id}"

    def is_done(self, root: Path) -> bool:
        return (self.folder(root) / MARKER).is_file()

    def outputs(self, root: Path) -> dict[str, Any]:
        """What the finished stage recorded (empty when not done)."""
        marker = self.folder(root) / MARKER
        return json.loads(marker.read_text()).get("outputs", {}) if marker.is_file() else {}

    def run(self, root: Path, body: Callable[[Path], dict[str, Any] | None]) -> dict[str, Any]:
        """Run ``body(folder)`` unless done; record its outputs in ``stage.json``.

        The stage holds its folder's output lock while it runs, so two studies sharing a cache
        never work on one stage at once: the second one stops with an error naming the first.
        """
        folder = self.folder(root)
        if self.is_done(root):
            return self.outputs(root)
        with output_lock(folder, f"study ({self.kind} stage {self.name})"):
            if self.is_done(root):  # finished by another study between the check and the lock
                return self.outputs(root)
            return self._run_body(folder, body)

    def _run_body(self, folder: Path, body: Callable[[Path], dict[str, Any] | None]) -> dict[str, Any]:
        write_json(folder / "inputs.json", {"kind": self.kind, "name": self.name, "id": self.id, "inputs": self.inputs})
        start = time.time()
        outputs = body(folder) or {}
        write_json(folder / MARKER, {
            "kind": self.kind, "name": self.name, "id": self.id,
            "seconds": round(time.time() - start, 1),
            "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "code": code_commit(),  # the checkout that finished it (a resumed stage may have begun under another)
            "outputs": outputs,
        })
        return outputs
