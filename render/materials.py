"""Material and texture files of a mesh as users have them: missing, misspelt, Windows paths.

OBJ files reference a ``.mtl`` (``mtllib``) and textures (``map_Kd``, ``map_d``, ...); GLTF files
reference images and buffers.  ShapeNet and downloads break these links in known ways: the
``.mtl`` was not downloaded, a texture is missing, a path uses backslashes, or its case differs
from the file on disk.  :func:`find_file` repairs what can be repaired (backslashes, case, a
file beside the mesh under its base name); :func:`missing_references` lists what cannot.  A
missing material or texture is a warning by default (the object renders with its ``Kd`` where
known, else the default colour) and an error with ``strict``; a missing GLTF *buffer* is always an
error (the geometry itself is missing).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from core.errors import InputError

#: MTL keys that name a texture file.
TEXTURE_KEYS = ("map_kd", "map_ka", "map_d", "map_bump", "bump", "map_ks", "map_ns", "norm")


def find_file(folder: Path, name: str) -> Path | None:
    """The file ``name`` refers to, relative to ``folder``: as written, with ``\\`` as ``/``, with
    any letter case, or by its base name beside ``folder``; None when there is none."""
    name = name.strip().strip('"')
    candidates = [name, name.replace("\\", "/")]
    for candidate in candidates:
        path = folder / candidate
        if path.is_file():
            return path
    parts = [p for p in candidates[1].split("/") if p not in ("", ".")]
    here = folder
    for k, part in enumerate(parts):  # case-insensitive walk down the path
        if part == "..":
            here = here.parent
            continue
        if not here.is_dir():
            break
        match = next((p for p in here.iterdir() if p.name.lower() == part.lower()), None)
        if match is None:
            break
        here = match
        if k == len(parts) - 1 and here.is_file():
            return here
    if parts:
        base = parts[-1].lower()
        match = next((p for p in folder.iterdir() if p.is_file() and p.name.lower() == base), None)
        if match is not None:
            return match
    return None


@dataclass(frozen=True)
class MissingReference:
    """A file a mesh refers to that is not there."""

    kind: str
    """``material`` (an .mtl), ``texture`` (an image) or ``buffer`` (GLTF geometry: always fatal)."""
    name: str
    """The name as written in the mesh or material file."""
    referrer: str
    """The file that refers to it (the mesh, or its .mtl)."""

    def message(self) -> str:
        what = {"material": "material file", "texture": "texture", "buffer": "buffer"}[self.kind]
        via = "" if self.kind == "material" or self.kind == "buffer" else f" (referenced by {self.referrer})"
        return f"missing {what} {self.name}{via}"


def missing_references(path: Path) -> list[MissingReference]:
    """Material, texture and buffer files ``path`` (an OBJ or GLTF) refers to that cannot be found."""
    suffix = path.suffix.lower()
    missing: list[MissingReference] = []
    if suffix == ".obj":
        text = path.read_text(errors="replace")
        for mtl_name in re.findall(r"^\s*mtllib\s+(.+?)\s*$", text, flags=re.M):
            mtl = find_file(path.parent, mtl_name)
            if mtl is None:
                missing.append(MissingReference("material", mtl_name, path.name))
                continue
            for line in mtl.read_text(errors="replace").splitlines():
                parts = line.split()
                if parts and parts[0].lower() in TEXTURE_KEYS and len(parts) > 1:
                    texture = parts[-1]
                    if find_file(mtl.parent, texture) is None:
                        missing.append(MissingReference("texture", texture, mtl.name))
    elif suffix == ".gltf":
        try:
            doc = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read mesh: {exc}", path) from None
        for kind, key in (("texture", "images"), ("buffer", "buffers")):
            for entry in doc.get(key, []):
                uri = entry.get("uri", "")
                if uri and not uri.startswith("data:") and find_file(path.parent, uri) is None:
                    missing.append(MissingReference(kind, uri, path.name))
    return missing


def forgiving_resolver(mesh_path: Path):
    """A trimesh resolver for ``mesh_path`` that finds referenced files as :func:`find_file` does
    (backslashes, letter case, base names); a file that is not there reads as missing, which
    trimesh survives (the material keeps its ``Kd``)."""
    from trimesh.resolvers import FilePathResolver

    class ForgivingResolver(FilePathResolver):
        def get(self, name: str) -> bytes:
            path = find_file(Path(self.parent), name)
            if path is None:
                raise FileNotFoundError(name)
            return path.read_bytes()

    return ForgivingResolver(str(mesh_path), allow_anywhere=True)
