"""Render meshes into OccNet-style object folders: :func:`render_meshes` (the library side of
``3d43d render``; the batch mechanics are :mod:`core.batch`'s).

Each object is written atomically and skipped once complete, so a killed run resumes; a bad mesh
is an error outcome (listed in ``<out>/failures.json``), never the end of the run. The settings
an output root was rendered with are recorded in ``<out>/render.json``; rendering other settings
into it is refused, naming the settings that differ (complete objects would be kept as they are).
"""

from __future__ import annotations

from dataclasses import fields, replace
from functools import partial
from pathlib import Path
from typing import Callable

from core.batch import Bar, BatchResult, Executor, ObjectRecord, Outcome, Work, WriteLater, run_batch
from core.configs import config_id, to_dict
from core.errors import InputError
from core.outputs import RENDER_FILE, claim_root
from render import layout
from render.meshes import MeshSource
from render.renderer import RenderConfig, Renderer, object_seed
from render.writer import write_object_folder


#: RenderConfig fields that decide where and how strictly objects are rendered, never their pixels:
#: not in the render id (threads and the variant: "renders do not depend on it").
OUTPUT_NEUTRAL = ("threads", "variant", "strict_materials")


def render_record(cfg: RenderConfig) -> dict:
    """``render.json`` of an output root rendered with ``cfg``: its settings and their id."""
    settings = {f.name: to_dict(getattr(cfg, f.name)) for f in fields(cfg) if f.name not in OUTPUT_NEUTRAL}
    return {"id": config_id(settings), "config": settings}


def new_renderer(cfg: RenderConfig, threads: int = 0) -> Renderer:
    """A Renderer of ``cfg``; ``threads`` (a worker's share of the cores) unless ``cfg`` sets them."""
    return Renderer(replace(cfg, threads=cfg.threads or threads))


def object_folder(out: Path, source: MeshSource) -> Path:
    return layout.object_dir(out, source.category, source.model_id)


def render_object(out: Path, renderer: Renderer, source: MeshSource,
                  on_view: Callable[[int], None]) -> Outcome[MeshSource] | WriteLater[MeshSource]:
    """Render one object (``on_view(1)`` per view); its files are left to write (atomically) by the
    runner. Bad input becomes an Outcome error."""
    if layout.is_complete(object_folder(out, source)):  # e.g. a retried Ray task
        return Outcome(source)
    seed = object_seed(renderer.config.seed, source.category, source.model_id)
    try:
        result = renderer.render(source.path, seed=seed, on_view=lambda k: on_view(1))
    except InputError as exc:
        return Outcome(source, str(exc) if exc.path else f"{source.path}: {exc}")
    except Exception as exc:  # a broken mesh must not end a run over thousands of objects
        return Outcome(source, f"{source.path}: {type(exc).__name__}: {exc}".splitlines()[0])
    write = partial(write_object_folder, result, object_folder(out, source), renderer.config.formats)
    return WriteLater(Outcome(source, None, result.warnings), write, str(source.path))


def render_meshes(cfg: RenderConfig, sources: list[MeshSource], out: Path, executor: Executor = Executor(),
                  progress: bool = True, renderer: Renderer | None = None) -> BatchResult[MeshSource]:
    """Render what is not complete yet of ``sources`` into the data set root ``out`` with
    ``executor`` (the caller holds ``out``'s lock); failures.json / warnings.json are kept there.
    ``renderer``: a Renderer of ``cfg`` to reuse when the work runs in this process. InputError,
    before any object, when ``out`` was rendered with other settings (``render.json``)."""
    claim_root(out, RENDER_FILE, render_record(cfg), "render")
    work = Work(init=partial(new_renderer, cfg), run=partial(render_object, out), describe=lambda s: str(s.path),
                process="render worker", state=renderer)
    return run_batch(sources, work, executor, bar=Bar(unit="view", per_item=cfg.views.views_per_object(), enabled=progress),
                     complete=lambda s: layout.is_complete(object_folder(out, s)),
                     temporaries=[out / s.category for s in sources], record=ObjectRecord(out))
