"""The settings record of an output root.

:func:`claim_root` records the settings an output root is written with (``render.json``,
``dataset.json``) and refuses, naming the settings that differ, a later command that would write
other settings into the same root: resumption skips complete objects, so a mix would go unseen.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from core.atomic import write_json
from core.errors import InputError

#: ``render``'s record of the settings of its output root.
RENDER_FILE = "render.json"


def changed_settings(old: Mapping[str, Any], new: Mapping[str, Any], prefix: str = "") -> list[str]:
    """``key old -> new`` for every dotted setting whose value differs between two plain configs."""
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key, "(unset)"), new.get(key, "(unset)")
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += changed_settings(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(f"{prefix}{key} {json.dumps(a)} -> {json.dumps(b)}")
    return out


def claim_root(root: Path, name: str, record: dict[str, Any], what: str) -> None:
    """Write ``record`` (``{"id", "config", ...}``) to ``root/name`` atomically; InputError, writing
    nothing, when ``root`` already holds a record of another id: the settings that differ named
    (``what``: "data set", "render"). The caller holds the root's lock."""
    path = Path(root) / name
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
            old_id = old.get("id")
        except (ValueError, UnicodeDecodeError, AttributeError):
            raise InputError("not valid JSON: remove it, or choose another --out", path) from None
        if old_id != record["id"]:
            changed = changed_settings(old.get("config") or {}, record["config"])
            said = "; ".join(changed[:6]) + (f"; {len(changed) - 6} more" if len(changed) > 6 else "")
            raise InputError(f"folder holds another {what} (id {old_id}, this config {record['id']}"
                             + (f": {said}" if said else ": the same settings from other code") + "); "
                             "its objects would be kept as they are: choose another --out", root)
    write_json(path, record)
