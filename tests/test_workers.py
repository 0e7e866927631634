"""core.workers: every item's result, a dying worker fails exactly its item, recycling, broken set-ups."""

from __future__ import annotations

import os
import sys
from collections import Counter
from functools import partial

import pytest

from core.workers import run_in_workers


# Work of the spawned processes: top-level, so picklable.
def _offset(value: int) -> int:
    return value


def _add(offset: int, item: int, progress) -> int:
    for _ in range(item):
        progress(1)
    return item * item + offset


def _add_or_die(offset: int, item: int, progress) -> int:
    if item == 3:
        os._exit(7)
    if item == 5:
        raise ValueError("an uncaught error ends the process too")
    return item * item + offset


def _pid(state: int, item: int, progress) -> int:
    return os.getpid()


def _die_at_start() -> int:
    os._exit(3)


def _run(work, items, workers=2, init=partial(_offset, 10), **kwargs):
    """``run_in_workers`` with results and deaths collected: ({index: [results]}, [(index, exit code)], progress)."""
    results: dict[int, list] = {}
    deaths: list[tuple[int, int | None]] = []
    progress: list[int] = []

    def on_death(index: int, code: int | None) -> str:
        deaths.append((index, code))
        return f"died {code}"

    run_in_workers(init, work, items, workers, on_result=lambda i, r: results.setdefault(i, []).append(r),
                   on_death=on_death, on_progress=progress.append, **kwargs)
    return results, deaths, progress


def test_every_item_gets_its_result_once():
    items = [4, 0, 7, 2, 5, 1, 3]
    results, deaths, progress = _run(_add, items)
    assert results == {i: [v * v + 10] for i, v in enumerate(items)}
    assert deaths == []
    assert sum(progress) == sum(items)  # every progress call of the workers reaches the parent


def test_a_dying_worker_fails_exactly_its_item():
    items = list(range(8))
    results, deaths, _ = _run(_add_or_die, items)
    assert sorted(deaths) == [(3, 7), (5, 1)]  # os._exit code; an uncaught exception exits with 1
    assert results[3] == ["died 7"] and results[5] == ["died 1"]
    assert {i: r for i, r in results.items() if i not in (3, 5)} == {i: [i * i + 10] for i in items if i not in (3, 5)}


def test_recycling_starts_new_processes():
    items = list(range(6))
    recycled, _, _ = _run(_pid, items, workers=1, recycle_every=2)
    per_process = Counter(r[0] for r in recycled.values())
    assert sorted(per_process.values()) == [2, 2, 2]
    assert os.getpid() not in per_process
    kept, _, _ = _run(_pid, items, workers=1)
    assert len({r[0] for r in kept.values()}) == 1


def test_workers_dying_at_start_raise_instead_of_looping():
    with pytest.raises(RuntimeError, match=r"test worker processes keep dying at start \(exit code 3\)"):
        _run(_pid, [1, 2], workers=1, init=_die_at_start, name="test worker")


def test_bad_arguments_and_no_items():
    with pytest.raises(ValueError, match="workers >= 1"):
        _run(_add, [1], workers=0)
    with pytest.raises(ValueError, match="recycle_every >= 0"):
        _run(_add, [1], recycle_every=-1)
    assert _run(_add, []) == ({}, [], [])


def _write_pid_and_wait(folder: str, state: int, item: int, progress) -> int:
    import time
    from pathlib import Path

    (Path(folder) / f"worker-{item}.pid").write_text(str(os.getpid()))
    time.sleep(120)
    return item


_PARENT = """
from functools import partial
from core.workers import run_in_workers
from test_workers import _offset, _write_pid_and_wait
run_in_workers(partial(_offset, 0), partial(_write_pid_and_wait, {folder!r}), [0, 1], 2,
               on_result=lambda i, r: None, on_death=lambda i, c: None)
"""


def _gone(pid: int) -> bool:
    """True once ``pid`` has exited (a zombie waiting for its new parent to reap it counts)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's prctl")
def test_killing_the_parent_ends_its_workers_mid_item(tmp_path):
    """A command killed with SIGKILL (no chance to clean up) leaves no worker running its item on."""
    import signal
    import subprocess
    import time
    from pathlib import Path

    tests = Path(__file__).parent
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tests), str(tests.parent), os.environ.get("PYTHONPATH", "")])}
    parent = subprocess.Popen([sys.executable, "-c", _PARENT.format(folder=str(tmp_path))], env=env)
    try:
        deadline = time.monotonic() + 120
        while len(list(tmp_path.glob("worker-*.pid"))) < 2:
            assert parent.poll() is None and time.monotonic() < deadline, "the workers never started their items"
            time.sleep(0.2)
        pids = [int(p.read_text()) for p in tmp_path.glob("worker-*.pid")]
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 20
        while not all(_gone(pid) for pid in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert all(_gone(pid) for pid in pids), "workers outlived their killed parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        for p in tmp_path.glob("worker-*.pid"):
            try:
                os.kill(int(p.read_text()), signal.SIGKILL)
            except ProcessLookupError:
                pass
