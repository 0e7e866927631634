"""The one exception type that user-facing commands turn into a one-line error.

Raise :class:`InputError` for anything the *user* got wrong (a missing file, a mesh with NaN
vertices, a config key that does not exist).  The CLI prints ``error: <path>: <message>`` and exits
with status 2; programming errors keep their traceback.
"""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad user input.  ``path`` (optional) names the offending file or folder."""

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else str(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path else message)
