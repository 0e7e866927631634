"""The JSON documents users hand us (``cameras.json``, nerfstudio / NeRF-synthetic
``transforms.json``): read once, with one line for each way such a file can be wrong."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from core.errors import InputError


def read_list_document(path: str | Path, key: str, missing: str) -> dict[str, Any]:
    """The JSON object in ``path`` whose ``key`` is a non-empty list; InputError ``missing`` when
    the file does not exist, and one line when it is not JSON or has no such list."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(missing, path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid JSON: {exc}", path) from None
    if not isinstance(doc, dict) or not isinstance(doc.get(key), list) or not doc[key]:
        raise InputError(f"expected an object with a non-empty '{key}' list", path)
    return doc
