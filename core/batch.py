"""One per-object batch runner: ``3d43d render``, ``dataset make`` and ``evaluate`` (refinement too).

A command gives :func:`run_batch` its items and a :class:`Work` (what one object needs: the
per-worker state and the per-object function); the runner does the rest, the same way for every
command:

- **resumption**: stale temporaries of killed runs are removed, complete items are skipped;
- **dispatch** on an :class:`Executor`: in this process (one worker; a :class:`WriteLater` write
  then overlaps the next item), in spawned local processes (:func:`core.workers.run_in_workers`)
  or on Ray actors (:func:`core.ray_executor.run_on_ray`), which give the same outcomes;
- **deaths**: an item whose worker dies gets an error :class:`Outcome`, the others go on;
- **bookkeeping**: ``failures.json`` / ``warnings.json`` at the output root (:class:`ObjectRecord`),
  one-line ``error:`` / ``warning:`` messages, and a progress bar (per object, or per view).

``--workers / --executor / --ray-address`` are added to a parser by :func:`add_executor_arguments`
and read back by :func:`executor_from_args`. tqdm is imported when a bar is made, not with this
module: the CLI imports it for ``--help``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Callable, Generic, Iterable, Literal, Sequence, TypeVar, get_args

from core.atomic import remove_stale_temporaries, write_json
from core.errors import InputError
from core.ray_executor import parse_address, probe_address, run_on_ray
from core.workers import Progress, run_in_workers

S = TypeVar("S")
"""Per-worker state made by :attr:`Work.init` (a renderer, loaded runs)."""
T = TypeVar("T")
"""An item of work (a mesh, an object task, a (run, object) pair)."""

#: Where per-object work runs: this machine (this process or spawned processes), or Ray actors. A new
#: kind is added here and in :func:`dispatch`; every command, study file and flag takes it from here.
ExecutorKind = Literal["local", "ray"]
KINDS: tuple[str, ...] = get_args(ExecutorKind)
#: Written at an output root when some objects failed.
FAILURES_FILE = "failures.json"
#: Written at an output root when some objects were done with warnings (fallback materials, face budget).
WARNINGS_FILE = "warnings.json"


# ---------------------------------------------------------------------------------------------
# Where the work runs
# ---------------------------------------------------------------------------------------------


def threads_per_worker(workers: int, cores: int | None = None) -> int:
    """Threads each of ``workers`` processes on one machine may use: ``cores`` (default: the
    machine's) split evenly, at least one."""
    return max(1, (cores or os.cpu_count() or 1) // workers)


@dataclass(frozen=True)
class Executor:
    """Where a batch's per-object work runs; checked when made (InputError naming the flag)."""

    kind: ExecutorKind = "local"
    """local: this machine (one worker: this process; more: spawned processes); ray: Ray actors."""
    workers: int = 1
    """Local processes or Ray actors, >= 1 (never more than there are items to do)."""
    address: str | None = None
    """Ray cluster to join (``auto``, ``HOST:PORT``); None (or empty): start a local Ray instance."""
    recycle_every: int = 0
    """Local processes: restart one after this many items, which bounds leaked memory (0: never)."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"unknown executor {self.kind!r} (choose from {', '.join(KINDS)})")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise InputError(f"--workers must be >= 1, got {self.workers}")
        if self.recycle_every < 0:
            raise InputError(f"--recycle-every must be >= 0, got {self.recycle_every}")
        object.__setattr__(self, "address", self.address or None)
        if self.kind == "ray" and self.address not in (None, "auto"):
            parse_address(self.address)  # a malformed address fails here, before any output is written

    def check_address(self) -> None:
        """InputError now, before a command writes anything, when the Ray cluster it is to join
        answers nothing (a local Ray instance, ``auto`` and local processes: nothing to check)."""
        if self.kind == "ray" and self.address not in (None, "auto"):
            probe_address(self.address)

    def for_items(self, count: int) -> "Executor":
        """This executor with at most ``count`` workers (``count`` >= 1)."""
        return Executor(self.kind, min(self.workers, max(count, 1)), self.address, self.recycle_every)

    @property
    def in_process(self) -> bool:
        """True when the work runs in this process (one local worker)."""
        return self.kind == "local" and self.workers == 1

    def worker_threads(self, cores: int | None = None) -> int:
        """Threads of each worker: 0 (the state's own default) in this process, the machine's
        ``cores`` split between the workers of this machine, 1 on a Ray cluster (one CPU an actor)."""
        if self.in_process:
            return 0
        if self.kind == "ray" and self.address is not None:
            return 1
        return threads_per_worker(self.workers, cores)


def as_executor(executor: Executor | str = "local", workers: int = 1, address: str | None = None) -> Executor:
    """The Executor of a library call's keywords: an Executor as given, or its kind with
    ``workers`` and ``address`` (``make_dataset(..., executor="ray", workers=2)``)."""
    return executor if isinstance(executor, Executor) else Executor(executor, workers, address)


def add_executor_arguments(parser: argparse.ArgumentParser, doing: str, default_workers: int = 1,
                           workers_help: str = "", recycle_every: int | None = None) -> None:
    """Add ``--workers``, ``--executor``, ``--ray-address`` (and ``--recycle-every`` when it has a
    default) to ``parser``; ``doing`` ends "where objects are ..." (``rendered``)."""
    parser.add_argument("--workers", type=int, default=default_workers,
                        help=workers_help or f"parallel processes or Ray actors (default: {default_workers})")
    parser.add_argument("--executor", choices=KINDS, default="local",
                        help=f"where objects are {doing}: processes on this machine, or Ray actors (default: local)")
    parser.add_argument("--ray-address", default=None, metavar="ADDRESS",
                        help="Ray cluster to join (auto, HOST:PORT); default: start a local Ray instance")
    if recycle_every is not None:
        parser.add_argument("--recycle-every", type=int, default=recycle_every,
                            help="restart a worker process after this many objects (bounds memory; 0: never; "
                                 "default: %(default)s)")


def executor_from_args(args: argparse.Namespace) -> Executor:
    """The Executor of the flags :func:`add_executor_arguments` added."""
    return Executor(args.executor, args.workers, args.ray_address, getattr(args, "recycle_every", 0))


# ---------------------------------------------------------------------------------------------
# What one item gives
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome(Generic[T]):
    """What happened to one item."""

    item: T
    """The item."""
    error: str | None = None
    """One-line error, or None when it was done."""
    warnings: tuple[str, ...] = ()
    """What was done with a fallback (missing material or texture files, face budget)."""
    payload: Any = None
    """The command's own result of the item (seconds per stage, evaluation rows)."""


@dataclass(frozen=True)
class WriteLater(Generic[T]):
    """An outcome whose files are still to be written by ``write``: in this process the runner
    writes them on a thread while the next item works, in a worker process at once."""

    outcome: Outcome[T]
    """The outcome once written."""
    write: Callable[[], None]
    """Writes the item's files (atomically)."""
    name: str
    """The item as named in an error message (its input file)."""

    def written(self, error: OSError | None) -> Outcome[T]:
        """The outcome after the write, which failed with ``error`` unless None."""
        if error is None:
            return self.outcome
        return Outcome(self.outcome.item, f"{self.name}: cannot write: {error}", self.outcome.warnings)


def _write_now(run: Callable[..., Any], state: Any, item: Any, progress: Progress) -> Outcome:
    """``run`` in a worker process or Ray actor, its :class:`WriteLater` written there."""
    result = run(state, item, progress)
    if not isinstance(result, WriteLater):
        return result
    try:
        result.write()
    except OSError as exc:
        return result.written(exc)
    return result.written(None)


@dataclass
class Work(Generic[S, T]):
    """What a command does per item; :func:`run_batch` does the rest."""

    init: Callable[..., S]
    """``init(threads=N)`` makes a worker's state (N: its threads, 0 = its default); picklable."""
    run: Callable[[S, T, Progress], Outcome[T] | WriteLater[T]]
    """``run(state, item, progress)``: one item's outcome; bad input is an error outcome, not an
    exception (an exception ends a worker, which fails the item). Picklable."""
    describe: Callable[[T], str]
    """The item as named in messages and records (its input file); used in this process only."""
    process: str = "worker"
    """What a worker is called in errors ("render worker process died (exit code -9)")."""
    state: S | None = None
    """A state already made in this process, used instead of ``init`` when the work runs here."""
    cores: int | None = None
    """Cores the local workers share (default: the machine's; evaluation gives PyTorch's threads)."""


# ---------------------------------------------------------------------------------------------
# Bookkeeping: failures.json / warnings.json, messages, progress
# ---------------------------------------------------------------------------------------------


@dataclass
class ObjectRecord:
    """The failed and warned objects of a batch, written to ``failures.json`` / ``warnings.json`` at
    ``root``: entries ``{"category", "model_id", "input", "error" | "warnings"}``, sorted by object."""

    root: Path
    """The output root."""
    failures: list[dict[str, Any]] = field(default_factory=list)
    """This run's failed objects."""
    warnings: list[dict[str, Any]] = field(default_factory=list)
    """This run's objects done with warnings."""

    def add(self, outcome: Outcome, name: str) -> None:
        """Note ``outcome`` of an item with ``category`` and ``model_id``, named ``name``."""
        entry = {"category": outcome.item.category, "model_id": outcome.item.model_id, "input": name}
        if outcome.warnings:
            self.warnings.append({**entry, "warnings": list(outcome.warnings)})
        if outcome.error is not None:
            self.failures.append({**entry, "error": outcome.error})

    def save(self, all_done: bool) -> None:
        """Write this run's failures (a stale list is removed when ``all_done``: every item of this
        run is done) and merge its warnings into the list of earlier runs, one entry per object."""
        failures = Path(self.root) / FAILURES_FILE
        if self.failures:
            write_json(failures, sorted(self.failures, key=_object_key))
        elif all_done:
            failures.unlink(missing_ok=True)
        if self.warnings:
            merged = {_object_key(w): w for w in _read_entries(Path(self.root) / WARNINGS_FILE)}
            merged.update({_object_key(w): w for w in self.warnings})
            write_json(Path(self.root) / WARNINGS_FILE, [merged[k] for k in sorted(merged)])


def _object_key(entry: dict[str, Any]) -> tuple[str, str]:
    return entry["category"], entry["model_id"]


def _read_entries(path: Path) -> list[dict[str, Any]]:
    """The entries of a record file; none when absent or damaged (it is then rebuilt from this run)."""
    try:
        entries = json.loads(path.read_text())
        return [e for e in entries if _object_key(e)]
    except (OSError, ValueError, KeyError, TypeError):
        return []


@dataclass(frozen=True)
class Bar:
    """How a batch shows its progress."""

    desc: str = ""
    """Label of a per-object bar."""
    unit: str = "object"
    """What the bar counts: ``object``, or the units a work function reports (``view``)."""
    per_item: int = 1
    """Units of one item (views per object); a failed item counts all of its units."""
    enabled: bool = True
    """False: no bar (messages are still printed)."""


class _Progress:
    """A tqdm bar over a batch's items, and its messages."""

    def __init__(self, spec: Bar, items: int):
        from tqdm import tqdm

        self.spec, self.items, self.reported = spec, items, 0
        self.bar = tqdm(total=items * spec.per_item, unit=spec.unit, desc=self._desc(), disable=not spec.enabled,
                        dynamic_ncols=True)

    def _desc(self) -> str:
        return self.spec.desc if self.spec.unit == "object" else f"{self.reported}/{self.items} objects"

    def units(self, n: int) -> None:
        """``n`` more units of an item are done (ignored by a per-object bar)."""
        if self.spec.unit != "object":
            self.bar.update(n)

    def item(self, outcome: Outcome, name: str) -> None:
        """One item is done: print its warnings and error, move the bar."""
        if outcome.warnings:
            self.bar.write(f"warning: {name}: {'; '.join(outcome.warnings)}", file=sys.stderr)
        if outcome.error is not None:
            self.bar.write(f"error: {outcome.error}", file=sys.stderr)
        self.reported += 1
        if self.spec.unit == "object":
            self.bar.update(1)
        elif outcome.error is not None:
            self.bar.update(self.spec.per_item)  # a bad item fails before its first unit
        if self.spec.unit != "object":  # a per-object bar's label does not change (and update drew it)
            self.bar.set_description(self._desc())

    def close(self) -> None:
        self.bar.close()


# ---------------------------------------------------------------------------------------------
# The runner
# ---------------------------------------------------------------------------------------------


@dataclass
class BatchResult(Generic[T]):
    """What :func:`run_batch` did."""

    outcomes: list[Outcome[T]]
    """The outcome of every item it ran, in completion order."""
    skipped: int
    """Items already complete, not run."""
    ray_nodes: dict[str, int] = field(default_factory=dict)
    """Items done per Ray node (by node id); empty off Ray."""

    @property
    def done(self) -> list[Outcome[T]]:
        return [o for o in self.outcomes if o.error is None]

    @property
    def failed(self) -> list[Outcome[T]]:
        return [o for o in self.outcomes if o.error is not None]

    @property
    def warned(self) -> list[Outcome[T]]:
        return [o for o in self.outcomes if o.warnings]


def pending(items: Sequence[T], complete: Callable[[T], bool] | None, temporaries: Iterable[Path] = ()) -> list[T]:
    """Resumption: remove the stale temporaries of killed runs in the ``temporaries`` folders, then
    the items not ``complete`` yet (all of them without a test)."""
    for folder in sorted(set(temporaries)):
        remove_stale_temporaries(folder)
    return [item for item in items if complete is None or not complete(item)]


def run_batch(items: Sequence[T], work: Work[Any, T], executor: Executor, *, bar: Bar = Bar(),
              complete: Callable[[T], bool] | None = None, temporaries: Iterable[Path] = (),
              record: ObjectRecord | None = None, on_outcome: Callable[[Outcome[T]], None] | None = None) -> BatchResult[T]:
    """Run ``work`` on the items not yet ``complete`` (after removing stale ``temporaries``) with
    ``executor``; every outcome goes to ``on_outcome`` (as it arrives) and ``record`` (saved at the
    end, also when interrupted), its messages are printed and the bar moved."""
    todo = pending(items, complete, temporaries)
    outcomes: list[Outcome[T]] = []
    progress = _Progress(bar, len(todo))

    def handle(outcome: Outcome[T]) -> None:
        name = work.describe(outcome.item)
        outcomes.append(outcome)
        if record is not None:
            record.add(outcome, name)
        if on_outcome is not None:
            on_outcome(outcome)
        progress.item(outcome, name)

    nodes: dict[str, int] = {}
    try:
        if todo:
            nodes = dispatch(todo, work, executor.for_items(len(todo)), handle, progress.units)
    finally:
        progress.close()
        if record is not None:
            record.save(all_done=len(outcomes) == len(todo) and all(o.error is None for o in outcomes))
    return BatchResult(outcomes, len(items) - len(todo), nodes)


def dispatch(todo: Sequence[T], work: Work[Any, T], executor: Executor, handle: Callable[[Outcome[T]], None],
             units: Progress) -> dict[str, int]:
    """Run every item of ``todo`` where ``executor`` says, ``handle`` each outcome in this process;
    returns the items done per Ray node (empty off Ray)."""
    if executor.in_process:
        run_here(todo, work, handle, units)
        return {}
    init = partial(work.init, threads=executor.worker_threads(work.cores))
    run = partial(_write_now, work.run)
    on_result = lambda index, outcome: handle(outcome)  # noqa: E731
    on_death = partial(_died, todo, work)
    if executor.kind == "ray":
        return run_on_ray(init, run, todo, executor.workers, on_result=on_result, on_death=on_death,
                          on_progress=units, address=executor.address)
    run_in_workers(init, run, todo, executor.workers, on_result=on_result, on_death=on_death,
                   recycle_every=executor.recycle_every, on_progress=units, name=work.process)
    return {}


def _died(todo: Sequence[T], work: Work[Any, T], index: int, exit_code: int | None) -> Outcome[T]:
    """The outcome of an item whose worker died holding it."""
    return Outcome(todo[index], f"{work.describe(todo[index])}: {work.process} process died (exit code {exit_code})")


def run_here(todo: Sequence[T], work: Work[Any, T], handle: Callable[[Outcome[T]], None], units: Progress) -> None:
    """Run the items in this process; an item's :class:`WriteLater` write runs on a thread while the
    next item works (one write at a time), and its outcome is handled once written."""
    state = work.state if work.state is not None else work.init(threads=0)
    with ThreadPoolExecutor(max_workers=1) as writer:
        writing: deque[tuple[WriteLater[T], Future]] = deque()

        def settle(keep: int) -> None:
            while len(writing) > keep:
                later, future = writing.popleft()
                error = future.exception()
                if error is not None and not isinstance(error, OSError):
                    raise error
                handle(later.written(error))

        for item in todo:
            result = work.run(state, item, units)
            if isinstance(result, WriteLater):
                writing.append((result, writer.submit(result.write)))
                settle(keep=1)
            else:
                handle(result)
        settle(keep=0)
