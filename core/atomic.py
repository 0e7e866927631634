"""Write files and folders so that a killed process never leaves something that looks complete.

Every writer in the project goes through these helpers: the data lands under a temporary name in
the destination's folder and is renamed into place (``os.replace`` is atomic on POSIX).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import threading
from pathlib import Path
from typing import Any, Iterator

from core.errors import InputError


def _umask() -> int:
    """The process umask (read without changing it for longer than the call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _apply_umask(path: Path, mode: int) -> None:
    """Give a temporary (``mkstemp``: 0600, ``mkdtemp``: 0700) the mode a normal create would have."""
    os.chmod(path, mode & ~_umask())


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary file path next to ``path``; rename it to ``path`` if the block succeeds.

    ``suffix`` defaults to ``path``'s own suffix, so libraries that infer the format from the
    extension (``np.savez`` adds ``.npz``; PIL reads ``.png``) keep working.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix if suffix is None else suffix
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{suffix}", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.exists():  # libraries may replace the file; give it the umask's mode either way
            _apply_umask(tmp_path, 0o666)
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text(path: str | Path, text: str) -> None:
    """Atomically write ``text`` to ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: str | Path, obj: Any) -> None:
    """Atomically write ``obj`` as indented JSON."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def write_npz(path: str | Path, compressed: bool = True, **arrays: Any) -> None:
    """Atomically write a ``.npz`` archive."""
    import numpy as np

    with atomic_path(path, suffix=".npz") as tmp:
        (np.savez_compressed if compressed else np.savez)(tmp, **arrays)


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield a fresh temporary folder next to ``path``; on success it replaces ``path`` whole.

    A folder left by a killed run keeps its ``.tmp`` name, so it is never mistaken for a
    finished one and is removed by the next attempt.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    _apply_umask(tmp, 0o777)
    try:
        yield tmp
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


#: Lock file of an output folder (``render``, ``dataset make``, ``train``, ``evaluate``, a study's
#: cached stages): one writer at a time.
LOCK_FILE = ".3d43d.lock"


#: The output locks this process holds: (pid, resolved lock file) -> [fd, depth]. A command that
#: writes into a folder its own caller already holds (a study's evaluate stage running
#: ``evaluate_runs`` into the stage folder) enters it again instead of refusing itself: ``flock`` on
#: a second descriptor of the same file conflicts even within one process. The pid keeps a forked
#: child from mistaking its parent's lock for its own.
_HELD: dict[tuple[int, str], list[int]] = {}
_HELD_GUARD = threading.Lock()


def _take_lock(path: Path, root: Path, command: str) -> int:
    """A descriptor of ``path`` holding its exclusive ``flock``, the holder named in the file;
    InputError naming the holder when another one has it."""
    import fcntl

    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 200).decode(errors="replace").strip() or "another 3d43d command"
        os.close(fd)
        raise InputError(f"{holder} is writing into this folder; this run stops so as not to redo its work "
                         "(wait for it, or choose another output folder)", root) from None
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"3d43d {command} (pid {os.getpid()})".encode())
    except BaseException:
        os.close(fd)  # closing the descriptor drops the lock
        raise
    return fd


@contextlib.contextmanager
def output_lock(root: str | Path, command: str) -> Iterator[None]:
    """Hold an exclusive lock on the output folder ``root`` while ``command`` writes into it.

    A second command into the same folder fails at once with an InputError naming the holder,
    instead of silently doing all the work again or mixing its files with the first one's. The
    lock is ``flock`` on ``root/.3d43d.lock``: the kernel drops it when the holder dies, so a
    killed run never leaves a stale lock. Re-entrant within one process (see :data:`_HELD`): the
    lock is released when the outermost holder leaves.
    """
    import fcntl

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = root / LOCK_FILE
    key = (os.getpid(), str(path.resolve()))
    with _HELD_GUARD:
        entry = _HELD.get(key)
        if entry is None:
            entry = _HELD[key] = [_take_lock(path, root, command), 0]
        entry[1] += 1
    try:
        yield
    finally:
        with _HELD_GUARD:
            entry[1] -= 1
            if entry[1] == 0:
                del _HELD[key]
                fcntl.flock(entry[0], fcntl.LOCK_UN)
                os.close(entry[0])


def remove_stale_temporaries(folder: str | Path) -> int:
    """Delete ``.*.tmp`` folders/files left in ``folder`` by killed runs; return how many."""
    folder = Path(folder)
    count = 0
    if not folder.is_dir():
        return 0
    for entry in folder.iterdir():
        if entry.name.startswith(".") and ".tmp" in entry.name:
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            count += 1
    return count
