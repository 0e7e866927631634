"""A pool of spawned worker processes that survives workers dying: :func:`run_in_workers`.

The local executor of :mod:`core.batch` (``3d43d render``, ``dataset make``, ``evaluate``).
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
    from core.allocator import keep_freed_memory

    _die_with_parent(parent_pid)
    keep_freed_memory()  # as the main process does (pipelines/cli.py): no page faults per item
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


class _Pool:
    """The parent's side of :func:`run_in_workers`: which worker holds which item, and what to do
    on each message (``ready``, ``progress``, ``done``) or end of file (a death) from a worker."""

    def __init__(self, init: Callable[[], S], work: Callable[[S, T, Progress], R], items: Sequence[T], workers: int,
                 on_result: Callable[[int, R], None], on_death: Callable[[int, int | None], R],
                 recycle_every: int, on_progress: Progress | None, name: str):
        self.init, self.work, self.items, self.workers = init, work, items, workers
        self.on_result, self.on_death, self.on_progress = on_result, on_death, on_progress
        self.recycle_every, self.name = recycle_every, name
        self.context = mp.get_context("spawn")
        self.pending = deque(range(len(items)))
        """Indices of the items no worker has taken yet."""
        self.live: dict[Connection, _Worker] = {}
        self.retired: list[BaseProcess] = []
        """Processes told to exit, joined at the end."""
        self.finished = 0
        """Items with a result (including deaths)."""
        self.idle_deaths = 0
        """Workers that died holding no item."""

    def run(self) -> None:
        """Start the workers, serve their messages until every item has a result, then end them."""
        try:
            for _ in range(min(self.workers, len(self.items))):
                self.spawn()
            while self.finished < len(self.items):
                assert self.live, "items are left but no worker is"
                for conn in wait(list(self.live)):
                    self.receive(self.live[conn])
        except BaseException:
            for worker in self.live.values():
                worker.process.terminate()
            raise
        finally:
            self.shut_down()

    def spawn(self) -> None:
        """Start a worker process."""
        parent, child = self.context.Pipe()
        process = self.context.Process(target=_worker_loop, args=(self.init, self.work, child, os.getpid()), daemon=True)
        process.start()
        child.close()  # so the parent's end reads EOF once the worker is gone
        self.live[parent] = _Worker(process, parent)

    def receive(self, worker: _Worker) -> None:
        """Handle the next message of ``worker``, or its death."""
        try:
            kind, payload = worker.conn.recv()
        except EOFError:
            self.bury(worker)
            return
        if kind == "progress":
            if self.on_progress is not None:
                self.on_progress(payload)
            return
        if kind == "done":
            self.finish(worker, payload)
            if self.recycle_every and worker.count >= self.recycle_every:
                self.retire(worker)
                if self.pending:
                    self.spawn()
                return
        self.feed(worker)  # after "ready" or "done"

    def finish(self, worker: _Worker, result: R) -> None:
        """Hand the result of the item ``worker`` held to ``on_result``; the worker is idle again."""
        index, worker.index = worker.index, None
        worker.count += 1
        self.finished += 1
        self.on_result(index, result)

    def feed(self, worker: _Worker) -> None:
        """Give an idle worker the next item, or let it go when none is left."""
        if not self.pending:
            self.retire(worker)
            return
        worker.index = self.pending.popleft()
        try:
            worker.conn.send(self.items[worker.index])
        except OSError:  # it died between items: the item goes back, the EOF is handled as an idle death
            self.pending.appendleft(worker.index)
            worker.index = None

    def bury(self, worker: _Worker) -> None:
        """Handle a worker whose pipe reads EOF: fail its item, replace it."""
        del self.live[worker.conn]
        worker.conn.close()
        worker.process.join(timeout=10)
        code = worker.process.exitcode
        if worker.index is not None:
            self.finished += 1
            self.on_result(worker.index, self.on_death(worker.index, code))
        else:
            self.idle_deaths += 1
            if self.idle_deaths > 2 * self.workers:
                raise RuntimeError(f"{self.name} processes keep dying at start (exit code {code})")
        if self.pending:
            self.spawn()

    def retire(self, worker: _Worker) -> None:
        """Tell a worker to exit; it is joined at the end (finished ones are reaped now)."""
        self.retired[:] = [p for p in self.retired if p.is_alive()]
        del self.live[worker.conn]
        try:
            worker.conn.send(None)
        except OSError:  # already dead
            pass
        worker.conn.close()
        self.retired.append(worker.process)

    def shut_down(self) -> None:
        """End every worker: tell the live ones to exit, join all, terminate the ones that do not."""
        for worker in list(self.live.values()):
            self.retire(worker)
        for process in self.retired:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
                process.join(timeout=10)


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
    _Pool(init, work, items, workers, on_result, on_death, recycle_every, on_progress, name).run()
