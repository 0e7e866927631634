"""A command's outputs, checked before it does any work; the settings record of an output root.

:func:`check_outputs` is called by every command that writes files (render, dataset make and
check, train, evaluate, reconstruct, refine, score) with its outputs by flag, before anything is
computed, so that a wrong path is one line (``error: <path>: <what is wrong>``) instead of a
traceback after the work, or one output silently replacing another:

* no two outputs are the same file (paths compared resolved: ``-o X.ply --json X.ply``);
* a file output is not a folder, a folder output not a file;
* the folder that will hold an output exists or can be made, and this process can write there
  (a read-only file system, a parent that is a file);
* a run or evaluation folder is not (inside) a data set, nor inside its ``--data``; a data set
  root (render, dataset make) is not inside another data set, whose objects it would become.

:func:`claim_root` records the settings an output root is written with (``render.json``,
``dataset.json``) and refuses, naming the settings that differ, a later command that would write
other settings into the same root: resumption skips complete objects, so a mix would go unseen.

No heavy imports: the CLI calls this before Mitsuba or torch is loaded.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping, Union

from core.atomic import write_json
from core.errors import InputError

PathLike = Union[str, os.PathLike]

#: Files that make a folder a data set root: ``dataset make``'s ``dataset.json``
#: (render.layout.DATASET_FILE) and ``render``'s ``render.json`` (:data:`RENDER_FILE`).
RENDER_FILE = "render.json"
ROOT_FILES = ("dataset.json", RENDER_FILE)


def dataset_root_of(path: Path, include_self: bool = True) -> Path | None:
    """The nearest data set root (a folder holding one of :data:`ROOT_FILES`) at or above the
    resolved ``path`` (strictly above unless ``include_self``), or None."""
    path = path.resolve()
    for folder in [path, *path.parents][0 if include_self else 1:]:
        if any((folder / name).is_file() for name in ROOT_FILES):
            return folder
    return None


def _existing_ancestor(path: Path) -> Path:
    """``path`` itself when it exists, else its nearest existing parent."""
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _cannot_write(folder: Path) -> str | None:
    """Why this process cannot create a file in the existing ``folder`` (None: it can). Tried with
    a real file, so a read-only file system, permissions and ACLs all count."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".3d43d-probe.", suffix=".tmp", dir=folder)
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    os.unlink(probe)
    return None


def _check_place(flag: str, path: Path, folder: bool) -> None:
    """``path`` (a file, or a folder when ``folder``) can be written: right kind, writable parent."""
    if folder and path.exists() and not path.is_dir():
        raise InputError(f"{flag} must be a folder, this is a file", path)
    if not folder and path.is_dir():
        raise InputError(f"{flag} must name a file, this is a folder", path)
    start = path if folder else path.parent
    existing = _existing_ancestor(start)
    if not existing.is_dir():
        raise InputError(f"{flag} cannot be written: {existing} is a file, not a folder", path)
    why = _cannot_write(existing)
    if why is not None:
        raise InputError(f"{flag} cannot be written: {why} ({existing})", path)


def check_outputs(files: Mapping[str, PathLike | None] | None = None,
                  folders: Mapping[str, PathLike | None] | None = None,
                  datasets: Mapping[str, PathLike | None] | None = None,
                  inputs: Mapping[str, PathLike | None] | None = None) -> None:
    """InputError naming the flag and the path of the first output that cannot be written as
    asked (module docstring); None values (outputs not asked for) are left out.

    ``files``: output files by flag; ``folders``: output folders that are not data sets (a run,
    an evaluation); ``datasets``: data set roots being written (render, dataset make);
    ``inputs``: input folders by flag (``--data``) that no output may be or lie inside."""
    kinds = [(flag, Path(p), kind) for kind, group in (("file", files), ("folder", folders), ("dataset", datasets))
             for flag, p in (group or {}).items() if p is not None and str(p) != ""]
    seen: dict[Path, str] = {}
    for flag, path, _ in kinds:
        resolved = path.resolve()
        if resolved in seen:
            raise InputError(f"{seen[resolved]} and {flag} name the same file; give each output its own path", path)
        seen[resolved] = flag
    for flag, path, kind in kinds:
        _check_place(flag, path, folder=kind != "file")
        if kind == "file":
            continue
        for input_flag, root in (inputs or {}).items():
            if root is None or str(root) == "":
                continue
            root = Path(root).resolve()
            if path.resolve() == root or root in path.resolve().parents:
                raise InputError(f"{flag} is inside the data set {input_flag} {root}: its files would be read as "
                                 "the data set's; choose a folder outside it", path)
        inside = dataset_root_of(path, include_self=kind == "folder")
        if inside is not None:
            raise InputError(f"{flag} is inside the data set {inside}: its files would be read as that data set's "
                             "objects; choose a folder outside it", path)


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
