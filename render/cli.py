"""``3d43d render INPUT... --out DIR``: posed multi-view renderings in the OccNet layout.

Resumable (complete objects are skipped; each object is written atomically), robust to bad meshes
(one-line error, listed in ``<out>/failures.json``, exit status 1) and parallel (``--workers N``
local processes, each recycled after ``--recycle-every`` objects so memory stays bounded).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Callable

from core import configs
from core.atomic import output_lock, remove_stale_temporaries
from core.errors import InputError
from core.workers import run_in_workers
from render import layout, variant
from render.meshes import MeshSource, find_meshes
from render.renderer import RenderConfig, object_seed

HELP = "render posed RGB, masks, depth and normals of meshes into OccNet-style object folders"
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Outcome:
    """What happened to one object."""

    source: MeshSource
    """The object."""
    error: str | None
    """One-line error, or None when it was rendered."""
    warnings: tuple[str, ...] = ()
    """Missing material or texture files replaced by a fallback colour."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="+", metavar="INPUT", help="mesh files or folders (ShapeNet v1/v2 folders too)")
    parser.add_argument("--out", required=True, type=Path, help="output data set root")
    parser.add_argument("--config", type=Path, help="TOML file of render settings (flags override it)")
    parser.add_argument("--workers", type=int, default=1, help="parallel render processes or Ray actors (default: 1)")
    parser.add_argument("--executor", choices=("local", "ray"), default="local",
                        help="where objects render: local processes, or Ray actors (default: local)")
    parser.add_argument("--ray-address", default=None, metavar="ADDRESS",
                        help="Ray cluster to join (auto, HOST:PORT); default: start a local Ray instance")
    parser.add_argument("--recycle-every", type=int, default=500,
                        help="restart a worker process after this many objects (bounds memory; 0: never; default: 500)")
    configs.add_arguments(parser, RenderConfig)


def resolve_config(args: argparse.Namespace) -> RenderConfig:
    """The render config: defaults, then ``--config`` TOML, then flags."""
    cfg = RenderConfig()
    if getattr(args, "config", None):
        cfg = configs.load_config_file(RenderConfig, args.config)
    return configs.apply_overrides(cfg, configs.overrides_from_args(args))


def render_object(renderer, source: MeshSource, out: Path, on_view: Callable[[int], None],
                  write: Callable[[Callable[[], None]], None]) -> Outcome:
    """Render one object and hand its (atomic) write to ``write``; bad input becomes an Outcome error."""
    from render.writer import write_object_folder

    seed = object_seed(renderer.config.seed, source.category, source.model_id)
    if layout.is_complete(layout.object_dir(out, source.category, source.model_id)):  # e.g. a retried task
        return Outcome(source, None)
    try:
        result = renderer.render(source.path, seed=seed, on_view=on_view)
    except InputError as exc:
        return Outcome(source, str(exc) if exc.path else f"{source.path}: {exc}")
    except Exception as exc:  # a broken mesh must not end a run over thousands of objects
        return Outcome(source, f"{source.path}: {type(exc).__name__}: {exc}".splitlines()[0])
    write(lambda: write_object_folder(result, layout.object_dir(out, source.category, source.model_id)))
    return Outcome(source, None, result.warnings)


def render_serial(cfg: RenderConfig, todo: list[MeshSource], out: Path, bar, report: Callable[[Outcome], None],
                  renderer=None) -> None:
    """Render in this process; each object's files are written by a thread while the next renders.

    ``renderer``: a :class:`~render.renderer.Renderer` of ``cfg`` to reuse (default: a new one).
    """
    from render.renderer import Renderer

    renderer = renderer or Renderer(cfg)
    with ThreadPoolExecutor(max_workers=1) as pool:
        pending: list[tuple[Outcome, Future]] = []

        def flush(keep: int) -> None:
            while len(pending) > keep:
                outcome, future = pending.pop(0)
                try:
                    future.result()
                except OSError as exc:
                    outcome = Outcome(outcome.source, f"{outcome.source.path}: cannot write: {exc}", outcome.warnings)
                report(outcome)

        for source in todo:
            futures: list[Future] = []
            outcome = render_object(renderer, source, out, lambda k: bar.update(1),
                                    lambda job: futures.append(pool.submit(job)))
            if futures:
                pending.append((outcome, futures[0]))
                flush(keep=1)
            else:
                report(outcome)
        flush(keep=0)


def _render_in_worker(out: Path, renderer, source: MeshSource, progress: Callable[[int], None]) -> Outcome:
    """:func:`render_object` in a worker process: written there, one ``progress(1)`` per view."""
    try:
        return render_object(renderer, source, out, lambda k: progress(1), lambda job: job())
    except OSError as exc:
        return Outcome(source, f"{source.path}: cannot write: {exc}")


def _render_process_died(todo: list[MeshSource], index: int, exit_code: int | None) -> Outcome:
    return Outcome(todo[index], f"{todo[index].path}: render process died (exit code {exit_code})")


def render_parallel(cfg: RenderConfig, todo: list[MeshSource], out: Path, workers: int, recycle: int, bar,
                    report: Callable[[Outcome], None]) -> None:
    """Render in ``workers`` spawned processes, each recycled after ``recycle`` objects (0: never).

    A crashed process fails its object and is replaced (see :func:`core.workers.run_in_workers`).
    """
    from render.renderer import Renderer

    cfg = replace(cfg, threads=cfg.threads or max(1, (os.cpu_count() or 1) // workers))
    run_in_workers(partial(Renderer, cfg), partial(_render_in_worker, out), todo, workers,
                   on_result=lambda index, outcome: report(outcome),
                   on_death=partial(_render_process_died, todo), recycle_every=recycle,
                   on_progress=bar.update, name="render worker")


def render_on_ray(cfg: RenderConfig, todo: list[MeshSource], out: Path, workers: int, address: str | None, bar,
                  report: Callable[[Outcome], None]) -> None:
    """Render on ``workers`` Ray actors (one renderer each), written into ``out`` (a shared filesystem)."""
    from core.ray_executor import run_on_ray
    from render.renderer import Renderer

    cfg = replace(cfg, threads=cfg.threads or (max(1, (os.cpu_count() or 1) // workers) if address is None else 1))
    run_on_ray(partial(Renderer, cfg), partial(_render_in_worker, out), todo, workers,
               on_result=lambda index, outcome: report(outcome), on_death=partial(_render_process_died, todo),
               on_progress=bar.update, address=address)


def _views_per_object(cfg: RenderConfig) -> int:
    if cfg.views.kind == "poses":
        from render.viewpoints import load_poses

        return len(load_poses(cfg.views.poses_file))
    return cfg.views.count


def run(args: argparse.Namespace) -> int:
    from render.scene import load_template

    cfg = resolve_config(args)  # checked as it is built (RenderConfig.__post_init__)
    load_template(cfg.scene)  # a bad template, setting or variant fails here, before any work starts
    variant.configure(cfg.variant or None)
    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    if args.recycle_every < 0:
        raise InputError(f"--recycle-every must be >= 0, got {args.recycle_every}")
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise InputError("--out must be a folder (the data set root), this is a file", out)
    sources = find_meshes(args.inputs)
    if not sources:
        raise InputError("no mesh files found (" + ", ".join(str(i) for i in args.inputs) + ")")
    with output_lock(out, "render"):
        return _render_sources(cfg, args, sources, out)


def _render_sources(cfg: RenderConfig, args: argparse.Namespace, sources: list[MeshSource], out: Path) -> int:
    """Render what is not done yet of ``sources`` into ``out`` (holding its lock)."""
    from tqdm import tqdm

    for category in sorted({s.category for s in sources}):
        remove_stale_temporaries(out / category)
    todo = [s for s in sources if not layout.is_complete(layout.object_dir(out, s.category, s.model_id))]
    skipped = len(sources) - len(todo)
    failures: list[dict] = []
    warned: list[dict] = []
    rendered = 0
    views_per_object = _views_per_object(cfg)
    bar = tqdm(total=len(todo) * views_per_object, unit="view", desc=f"0/{len(todo)} objects", dynamic_ncols=True)

    def report(outcome: Outcome) -> None:
        nonlocal rendered
        if outcome.warnings:
            warned.append({"category": outcome.source.category, "model_id": outcome.source.model_id,
                           "input": str(outcome.source.path), "warnings": list(outcome.warnings)})
            bar.write(f"warning: {outcome.source.path}: {'; '.join(outcome.warnings)}", file=sys.stderr)
        if outcome.error is None:
            rendered += 1
        else:
            failures.append({"category": outcome.source.category, "model_id": outcome.source.model_id,
                             "input": str(outcome.source.path), "error": outcome.error})
            bar.write(f"error: {outcome.error}", file=sys.stderr)
            bar.update(views_per_object)  # a bad mesh fails before its first view
        bar.set_description(f"{rendered + len(failures)}/{len(todo)} objects")

    try:
        if todo and args.executor == "ray":
            render_on_ray(cfg, todo, out, min(args.workers, len(todo)), args.ray_address, bar, report)
        elif todo and args.workers == 1:
            render_serial(cfg, todo, out, bar, report)
        elif todo:
            render_parallel(cfg, todo, out, min(args.workers, len(todo)), args.recycle_every, bar, report)
    finally:
        bar.close()
        layout.update_failures(out, failures, clear=rendered == len(todo))
        if warned:
            layout.update_warnings(out, warned)
    print(f"rendered {rendered}, skipped {skipped} (already done), failed {len(failures)} -> {out}"
          + (f" (see {out / layout.FAILURES_FILE})" if failures else ""))
    if warned:
        print(f"{len(warned)} objects rendered with warnings (fallback materials for missing .mtl or texture files, face budget; "
              f"see {out / layout.WARNINGS_FILE}; --strict-materials fails them instead)")
    return 1 if failures else 0
