"""core.batch: resumption, failures.json / warnings.json, worker deaths, deferred writes, the
executor and its flags; this process, local processes and Ray give the same outcomes."""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import pytest

from core.atomic import write_text
from core.batch import (
    FAILURES_FILE,
    WARNINGS_FILE,
    Bar,
    Executor,
    ObjectRecord,
    Outcome,
    Work,
    WriteLater,
    add_executor_arguments,
    executor_from_args,
    run_batch,
    threads_per_worker,
)
from core.errors import InputError


@dataclass(frozen=True)
class Thing:
    """A test item: ``mode`` says what its work does (ok, warn, fail, die, unwritable)."""

    category: str
    model_id: str
    mode: str = "ok"


# Work of the workers: top-level, so picklable.
def _state(tag: str, threads: int = 0) -> tuple[str, int]:
    return tag, threads


def _write_thing(folder: Path) -> None:
    write_text(folder / "done", folder.name)


def _refuse_write() -> None:
    raise PermissionError("read-only file system")


def _make_thing(root: Path, state: tuple[str, int], item: Thing, progress) -> Outcome | WriteLater:
    progress(2)
    if item.mode == "die":
        os._exit(7)
    if item.mode == "fail":
        return Outcome(item, f"{item.model_id}: cannot be made")
    folder = root / item.category / item.model_id
    warnings = ("fallback colour",) if item.mode == "warn" else ()
    write = _refuse_write if item.mode == "unwritable" else partial(_write_thing, folder)
    return WriteLater(Outcome(item, None, warnings, payload=(state[0], item.model_id.upper())), write, item.model_id)


def _complete(root: Path, item: Thing) -> bool:
    return (root / item.category / item.model_id / "done").is_file()


def _run(root: Path, items: list[Thing], executor: Executor = Executor(), record: bool = True):
    work = Work(init=partial(_state, "made"), run=partial(_make_thing, root), describe=lambda t: t.model_id)
    return run_batch(items, work, executor, bar=Bar(unit="view", per_item=2, enabled=False),
                     complete=partial(_complete, root), temporaries=[root / t.category for t in items],
                     record=ObjectRecord(root) if record else None)


def _summary(batch) -> list[tuple]:
    return sorted((o.item.model_id, o.error, o.warnings, o.payload) for o in batch.outcomes)


def test_complete_items_are_skipped_and_stale_temporaries_removed(tmp_path):
    items = [Thing("a", f"m{k}") for k in range(3)]
    (tmp_path / "a" / "m0").mkdir(parents=True)
    (tmp_path / "a" / "m0" / "done").write_text("m0")
    stale = tmp_path / "a" / ".m1.x8f.tmp"
    stale.mkdir()
    (stale / "half-written.png").write_text("x")
    (tmp_path / "a" / ".m2.abc.tmp.json").write_text("{")
    batch = _run(tmp_path, items)
    assert batch.skipped == 1 and [o.item.model_id for o in batch.outcomes] == ["m1", "m2"]
    assert not [p for p in (tmp_path / "a").iterdir() if p.name.startswith(".")]
    assert all(_complete(tmp_path, t) for t in items)
    again = _run(tmp_path, items)
    assert again.skipped == 3 and again.outcomes == []


def test_failures_and_warnings_are_recorded_then_cleared(tmp_path, capsys):
    first = [Thing("b", "bad", "fail"), Thing("a", "warned", "warn"), Thing("a", "fine")]
    batch = _run(tmp_path, first)
    assert [o.item.model_id for o in batch.failed] == ["bad"] and [o.item.model_id for o in batch.warned] == ["warned"]
    assert json.loads((tmp_path / FAILURES_FILE).read_text()) == [
        {"category": "b", "model_id": "bad", "input": "bad", "error": "bad: cannot be made"}]
    assert json.loads((tmp_path / WARNINGS_FILE).read_text()) == [
        {"category": "a", "model_id": "warned", "input": "warned", "warnings": ["fallback colour"]}]
    err = capsys.readouterr().err
    assert "error: bad: cannot be made" in err and "warning: warned: fallback colour" in err
    # the bad object mended, another warned: failures.json goes, warnings.json keeps both objects
    batch = _run(tmp_path, [Thing("b", "bad", "warn"), *first[1:]])
    assert [o.item.model_id for o in batch.outcomes] == ["bad"] and batch.skipped == 2
    assert not (tmp_path / FAILURES_FILE).exists()
    assert [(w["category"], w["model_id"]) for w in json.loads((tmp_path / WARNINGS_FILE).read_text())] == [
        ("a", "warned"), ("b", "bad")]


def test_an_interrupted_batch_keeps_its_failures(tmp_path):
    (tmp_path / FAILURES_FILE).write_text("[]")

    def interrupt(outcome):
        raise KeyboardInterrupt

    work = Work(init=partial(_state, "made"), run=partial(_make_thing, tmp_path), describe=lambda t: t.model_id)
    with pytest.raises(KeyboardInterrupt):
        run_batch([Thing("a", "x", "fail"), Thing("a", "y")], work, Executor(), bar=Bar(enabled=False),
                  record=ObjectRecord(tmp_path), on_outcome=interrupt)
    assert [f["model_id"] for f in json.loads((tmp_path / FAILURES_FILE).read_text())] == ["x"]


def test_a_dying_worker_fails_exactly_its_item(tmp_path):
    items = [Thing("a", f"m{k}", "die" if k == 2 else "ok") for k in range(5)]
    batch = _run(tmp_path, items, Executor(workers=2))
    assert [(o.item.model_id, o.error) for o in batch.failed] == [("m2", "m2: worker process died (exit code 7)")]
    assert sorted(o.item.model_id for o in batch.done) == ["m0", "m1", "m3", "m4"]
    assert all(_complete(tmp_path, t) for t in items if t.mode == "ok")
    assert [f["model_id"] for f in json.loads((tmp_path / FAILURES_FILE).read_text())] == ["m2"]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failed_write_is_an_error_of_its_item(tmp_path, workers):
    items = [Thing("a", "m0"), Thing("a", "m1", "unwritable"), Thing("a", "m2")]
    batch = _run(tmp_path, items, Executor(workers=workers))
    assert [(o.item.model_id, o.error) for o in batch.failed] == [("m1", "m1: cannot write: read-only file system")]
    assert _complete(tmp_path, items[0]) and _complete(tmp_path, items[2])


def test_this_process_local_processes_and_ray_give_the_same_outcomes(tmp_path):
    ray = pytest.importorskip("ray")
    from core.ray_executor import start_ray

    ray.cloudpickle.register_pickle_by_value(__import__(__name__))  # tests/ is not importable on the actors
    items = [Thing(c, f"{c}{k}", mode) for c in ("a", "b") for k, mode in enumerate(("ok", "warn", "fail", "ok"))]
    serial = _run(tmp_path / "serial", items)
    local = _run(tmp_path / "local", items, Executor(workers=2))
    start_ray(None, 2)
    try:
        on_ray = _run(tmp_path / "ray", items, Executor("ray", workers=2))
    finally:
        ray.shutdown()
    assert _summary(serial) == _summary(local) == _summary(on_ray)
    assert len(serial.done) == 6 and len(serial.failed) == 2 and sum(on_ray.ray_nodes.values()) == 8
    trees = [sorted(p.relative_to(root).as_posix() for p in root.rglob("*"))
             for root in (tmp_path / "serial", tmp_path / "local", tmp_path / "ray")]
    assert trees[0] == trees[1] == trees[2] and "b/b3/done" in trees[0]


def test_the_state_is_made_once_per_worker_with_its_share_of_the_cores(tmp_path):
    items = [Thing("a", f"m{k}") for k in range(4)]
    here = _run(tmp_path / "here", items, record=False)
    assert {o.payload[0] for o in here.outcomes} == {"made"}
    given = Work(init=partial(_state, "made"), run=partial(_make_thing, tmp_path / "given"), describe=str,
                 state=("given", 0))
    assert {o.payload[0] for o in run_batch(items, given, Executor(), bar=Bar(enabled=False)).outcomes} == {"given"}
    assert Executor().worker_threads(cores=8) == 0  # this process: the state's own default
    assert Executor(workers=3).worker_threads(cores=8) == 2
    assert Executor("ray", workers=2).worker_threads(cores=8) == 4  # a local Ray instance shares this machine
    assert Executor("ray", workers=2, address="auto").worker_threads(cores=8) == 1
    assert threads_per_worker(4, cores=2) == 1
    assert Executor(workers=5).for_items(2).workers == 2


def test_executor_settings_are_checked_once_and_flags_round_trip():
    for kwargs, message in (({"workers": 0}, "--workers must be >= 1, got 0"),
                            ({"workers": -3}, "--workers must be >= 1, got -3"),
                            ({"kind": "spark"}, "unknown executor 'spark' (choose from local, ray)"),
                            ({"recycle_every": -1}, "--recycle-every must be >= 0")):
        with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
            Executor(**kwargs)
    parser = argparse.ArgumentParser()
    add_executor_arguments(parser, "made", default_workers=2, recycle_every=500)
    assert executor_from_args(parser.parse_args([])) == Executor("local", 2, None, 500)
    args = parser.parse_args(["--executor", "ray", "--workers", "3", "--ray-address", "auto", "--recycle-every", "0"])
    assert executor_from_args(args) == Executor("ray", 3, "auto", 0)
    assert Executor(address="").address is None


@pytest.mark.parametrize("command", [
    ["render", "nothing.obj", "--out", "OUT"],
    ["dataset", "make", "--out", "OUT"],
    ["evaluate", "--run", "RUN", "--data", "DATA", "--out", "OUT"],
])
def test_every_command_refuses_fewer_than_one_worker(tmp_path, capsys, command):
    from pipelines.cli import main

    argv = [str(tmp_path / a) if a in ("OUT", "RUN", "DATA", "nothing.obj") else a for a in command]
    assert main([*argv, "--workers", "-3"]) == 2
    assert "--workers must be >= 1, got -3" in capsys.readouterr().err
    assert not (tmp_path / "OUT").exists()
