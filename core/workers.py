"""A pool of spawned worker processes that survives workers dying: :func:`run_in_workers`.

Shared by ``3d43d render`` (:mod:`render.cli`) and ``3d43d dataset make`` (:mod:`pipelines.dataset`).
The parent hands each worker one item at a time over the worker's own pipe, so it always knows
which item a worker holds:

- a worker that dies (segfault, out of memory, ``os._exit``) fails exactly the item it held,
  through ``on_death(index, exit_code)``, and a fresh worker takes its place;
- a worker that dies before taking any item (a broken set-up, not a broken item) is replaced at
  most ``2 * workers`` times, then the run raises instead of looping forever;
- ``recycle_every=N`` restarts a worker after N items, which bounds memory that ``init``'s state
  leaks (Mitsuba's ``load_dict`` does);
- ``progress(n)`` calls inside ``work`` reach ``on_progress(n)`` in the parent (per-view bars);
- on Linux a worker is killed (SIGTERM) when the parent dies, so a killed command leaves no
  worker finishing its item in the background.

The start method is spawn (Dr.Jit/LLVM threads make fork unsafe), so ``init`` and ``work`` must
be picklable: top-level functions, or :func:`functools.partial` of them.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import Callable, Sequence, TypeVar

S = TypeVar("S")
"""Per-process state made by ``init`` (a renderer)."""
T = TypeVar("T")
"""An item of work (a mesh to render)."""
R = TypeVar("R")
"""What ``work`` returns for an item (an outcome)."""

Progress = Callable[[int], None]
"""``progress(n)``: n more units (views) of the current item are done."""


_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent_pid: int) -> None:
    """Linux: ask the kernel for SIGTERM when the parent dies (it would otherwise only notice at its
    next item). Elsewhere, or without ``prctl``, the worker still ends at its next item."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
        except (OSError, AttributeError):
            return
        if os.getppid() != parent_pid:  # the parent died before the request was in place
            os._exit(0)


def _worker_loop(init: Callable[[], S], work: Callable[[S, T, Progress], R], conn: Connection,
                 parent_pid: int) -> None:
    """A worker process: make the state, then ``work`` each item received until a None (or EOF)."""
    _die_with_parent(parent_pid)
    state = init()
    conn.send(("ready", None))
    try:
        while (item := conn.recv()) is not None:
            conn.send(("done", work(state, item, lambda n: conn.send(("progress", n)))))
    except (EOFError, BrokenPipeError, ConnectionResetError):  # the parent is gone (ended or killed)
        pass


@dataclass
class _Worker:
    """A live worker process as the parent sees it."""

    process: BaseProcess
    """The spawned process."""
    conn: Connection
    """The parent's end of the worker's pipe."""
    index: int | None = None
    """Index of the item it holds, or None when idle."""
    count: int = 0
    """Items it has finished."""


def run_in_workers(init: Callable[[], S], work: Callable[[S, T, Progress], R], items: Sequence[T], workers: int,
                   on_result: Callable[[int, R], None], on_death: Callable[[int, int | None], R],
                   recycle_every: int = 0, on_progress: Progress | None = None, name: str = "worker") -> None:
    """Run ``work(init(), item, progress)`` for every item in ``workers`` spawned processes.

    Args:
        init: makes a process's state, once per process (picklable).
        work: ``work(state, item, progress) -> result`` (picklable); an exception it raises ends
            its process, which then counts as a death.
        items: the work, sent to the processes one item at a time.
        workers: number of processes, >= 1 (never more than ``len(items)`` are started).
        on_result: ``on_result(index, result)`` in this process for every item, in completion order,
            including the results made by ``on_death``.
        on_death: ``on_death(index, exit_code)`` makes the result of an item whose process died
            holding it (exit code negative for a signal, None if unknown).
        recycle_every: restart a process after this many items (0: never).
        on_progress: receives the ``progress(n)`` calls of ``work``.
        name: what a process is called in the error when processes keep dying at start.

    Raises:
        ValueError: ``workers < 1`` or ``recycle_every < 0``.
        RuntimeError: more than ``2 * workers`` processes died before taking an item.
    """
    if workers < 1 or recycle_every < 0:
        raise ValueError(f"need workers >= 1 and recycle_every >= 0, got {workers} and {recycle_every}")
    ctx = mp.get_context("spawn")
    pending = deque(range(len(items)))
    live: dict[Connection, _Worker] = {}
    retired: list[BaseProcess] = []
    finished = idle_deaths = 0

    def spawn() -> None:
        parent, child = ctx.Pipe()
        process = ctx.Process(target=_worker_loop, args=(init, work, child, os.getpid()), daemon=True)
        process.start()
        child.close()  # so the parent's end reads EOF once the worker is gone
        live[parent] = _Worker(process, parent)

    def retire(worker: _Worker) -> None:
        """Tell a worker to exit; it is joined at the end (finished ones are reaped now)."""
        retired[:] = [p for p in retired if p.is_alive()]
        del live[worker.conn]
        try:
            worker.conn.send(None)
        except OSError:  # already dead
            pass
        worker.conn.close()
        retired.append(worker.process)

    def feed(worker: _Worker) -> None:
        """Give an idle worker the next item, or let it go when none is left."""
        if not pending:
            retire(worker)
            return
        worker.index = pending.popleft()
        try:
            worker.conn.send(items[worker.index])
        except OSError:  # it died between items: the item goes back, the EOF is handled as an idle death
            pending.appendleft(worker.index)
            worker.index = None

    def bury(worker: _Worker) -> None:
        """Handle a worker whose pipe reads EOF: fail its item, replace it."""
        nonlocal finished, idle_deaths
        del live[worker.conn]
        worker.conn.close()
        worker.process.join(timeout=10)
        code = worker.process.exitcode
        if worker.index is not None:
            finished += 1
            on_result(worker.index, on_death(worker.index, code))
        else:
            idle_deaths += 1
            if idle_deaths > 2 * workers:
                raise RuntimeError(f"{name} processes keep dying at start (exit code {code})")
        if pending:
            spawn()

    try:
        for _ in range(min(workers, len(items))):
            spawn()
        while finished < len(items):
            assert live, "items are left but no worker is"
            for conn in wait(list(live)):
                worker = live[conn]
                try:
                    kind, payload = conn.recv()
                except EOFError:
                    bury(worker)
                    continue
                if kind == "progress":
                    if on_progress is not None:
                        on_progress(payload)
                    continue
                if kind == "done":
                    index, worker.index = worker.index, None
                    worker.count += 1
                    finished += 1
                    on_result(index, payload)
                    if recycle_every and worker.count >= recycle_every:
                        retire(worker)
                        if pending:
                            spawn()
                        continue
                feed(worker)  # after "ready" or "done"
    except BaseException:
        for worker in live.values():
            worker.process.terminate()
        raise
    finally:
        for worker in list(live.values()):
            retire(worker)
        for process in retired:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
                process.join(timeout=10)
