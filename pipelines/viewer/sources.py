"""What PATH is, and its objects: each source lists object keys and loads one object on demand
(a data set of thousands of objects loads only the one picked)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from core.errors import InputError
from pipelines.viewer.config import ViewerConfig
from pipelines.viewer.content import MESH_SUFFIXES, ObjectContent, mesh_file_content, object_folder_content
from pipelines.viewer.evaluation import EvaluationSource, is_evaluation, is_study, study_evaluations
from render import layout


@dataclass
class Source:
    """The objects of PATH."""

    kind: str
    """object folder, data set, evaluation, study or mesh."""
    keys: list[str]
    """Object keys (``category/model_id``), in order; one for an object folder or a mesh."""
    load: Callable[[str], ObjectContent]
    """The content of one key."""


def _dataset_objects(root: Path) -> list[tuple[str, Path]]:
    return [(f"{c}/{m}", folder) for c, m, folder in layout.list_objects(root) if (folder / "cameras.json").is_file()]


def open_source(path: Path, config: ViewerConfig) -> Source:
    """The source of ``path``; InputError (one line) when it is none of the folders the toolkit writes."""
    path = Path(path)
    if path.is_file() and path.suffix.lower() in MESH_SUFFIXES:
        return Source("mesh", [path.name], lambda _: mesh_file_content(path, config.max_points))
    if not path.is_dir():
        raise InputError("no such file or folder" if not path.exists() else
                         f"not a mesh file ({', '.join(MESH_SUFFIXES)}) nor a folder", path)
    if (path / "cameras.json").is_file():
        title = f"{path.parent.name}/{path.name}"
        return Source("object folder", [path.name], lambda _: object_folder_content(path, config.max_points, title))
    data = Path(config.data) if config.data else None
    if is_evaluation(path):
        ev = EvaluationSource([path], data, config.max_points)
        return Source("evaluation", ev.keys, ev.load)
    if is_study(path):
        folders, root = study_evaluations(path)
        ev = EvaluationSource(folders, data or root, config.max_points)
        return Source("study", ev.keys, ev.load)
    objects = dict(_dataset_objects(path))
    if objects:
        return Source("data set", list(objects),
                      lambda key: object_folder_content(objects[key], config.max_points, key))
    raise InputError("not an object folder (cameras.json), data set, evaluation (objects.csv) or study "
                     "(results.json) folder, nor a mesh file", path)
