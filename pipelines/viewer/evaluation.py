"""Evaluation and study folders: per object, the saved meshes of every run, cell and refinement
variant, the ground truth and input views from the data set, and the rows of ``objects.csv``.

An evaluation folder (``3d43d evaluate --save-meshes``) holds ``objects.csv`` and
``meshes/<run>/<category>/<model_id>/<cell>.ply`` (:func:`recon.records.saved_mesh_path`). A study
folder holds ``results.json``; its evaluations are ``<cache>/evaluate/<name>-<id>/`` (the
``evaluate`` stages of its provenance, the cache found from its data set root) or, for older
studies, ``<study>/evaluate/*/``.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.errors import InputError
from pipelines.viewer.content import (
    COLORS,
    RUN_COLORS,
    VARIANT_COLORS,
    Layer,
    ObjectContent,
    object_cameras,
    object_mesh,
    point_layers,
    read_cameras,
)

#: The metrics of the panel: label -> objects.csv column (the headline F-score).
PANEL_METRICS = {"IoU": "iou", "Chamfer-L1": "chamfer_l1", "F-score": "fscore", "reprojection IoU": "reproj_iou"}
#: What a folder without saved meshes is told.
NO_MESHES = "no saved meshes (meshes/): evaluate with --save-meshes to view an evaluation"


def is_evaluation(folder: Path) -> bool:
    return (folder / "objects.csv").is_file()


def is_study(folder: Path) -> bool:
    return (folder / "results.json").is_file()


def study_evaluations(study: Path) -> tuple[list[Path], Path | None]:
    """The evaluation folders of a study and its evaluation data set root (None when unknown)."""
    try:
        results = json.loads((study / "results.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"not a readable results.json ({exc})", study / "results.json") from None
    dataset = results.get("dataset") or {}
    root = dataset.get("eval_root") or dataset.get("root")
    data_root = Path(root) if root else None
    found = sorted(p for p in (study / "evaluate").glob("*") if is_evaluation(p))
    if data_root is not None and len(data_root.parents) >= 3:
        cache = data_root.parents[2]  # <cache>/datasets/<name>-<id>/data
        for stage in results.get("provenance", {}).get("stages", []):
            folder = cache / "evaluate" / f"{stage.get('name')}-{stage.get('id')}"
            if stage.get("kind") == "evaluate" and is_evaluation(folder) and folder not in found:
                found.append(folder)
    if not found:
        raise InputError("no evaluation folders found for this study (its cache moved?)", study)
    return found, data_root


@dataclass
class _Row:
    """One objects.csv row, as its text (the panel shows what the file says)."""

    folder: Path
    values: dict[str, str]

    @property
    def key(self) -> str:
        return f"{self.values['category']}/{self.values['model_id']}"

    @property
    def cell(self):
        from recon.records import Cell, read_regime

        return Cell(int(self.values["views"]), read_regime(self.values.get("viewpoints")))

    def mesh_path(self) -> Path:
        from recon.records import EvaluationRow, saved_mesh_path

        return saved_mesh_path(self.folder, EvaluationRow.from_dict(self.values))


class EvaluationSource:
    """Objects of one or more evaluation folders that hold saved meshes, loaded one at a time."""

    def __init__(self, folders: list[Path], data_root: Path | None, max_points: int):
        self.rows: list[_Row] = []
        for folder in folders:
            with open(folder / "objects.csv", newline="", encoding="utf-8") as fh:
                self.rows += [_Row(folder, r) for r in csv.DictReader(fh)]
        if not any((f / "meshes").is_dir() and any((f / "meshes").rglob("*.ply")) for f in folders):
            raise InputError(NO_MESHES, folders[0])
        self.data_root, self.max_points = data_root, max_points
        self.keys = sorted({r.key for r in self.rows if r.mesh_path().is_file()})
        if not self.keys:
            raise InputError(NO_MESHES, folders[0])

    def load(self, key: str) -> ObjectContent:
        from recon.records import split_label

        rows = [r for r in self.rows if r.key == key]
        cells = sorted({r.cell for r in rows})
        content = ObjectContent(key, cells=[c.name for c in cells])
        for cell in cells:
            content.metrics[cell.name] = [(r.values["run"], {label: r.values.get(column, "")
                                                             for label, column in PANEL_METRICS.items()})
                                          for r in rows if r.cell == cell]
        import trimesh

        bases = list(dict.fromkeys(split_label(r.values["run"])[0] for r in self.rows))
        variants = [v for v in dict.fromkeys(split_label(r.values["run"])[1] for r in self.rows) if v]
        for r in rows:
            path, run = r.mesh_path(), r.values["run"]
            if not path.is_file():
                continue
            mesh = trimesh.load(path, force="mesh")
            base, variant = split_label(run)
            color = VARIANT_COLORS[variants.index(variant) % len(VARIANT_COLORS)] if variant else \
                RUN_COLORS[bases.index(base) % len(RUN_COLORS)]
            content.layers.append(Layer(f"{run} {r.cell.name}", run, np.asarray(mesh.vertices, np.float32),
                                        np.asarray(mesh.faces, np.int64), cell=r.cell.name, color=color,
                                        visible=not variant))
        if any(r.values.get("centre_error_after") for r in rows):
            content.notes.append("corrected cameras are not saved by the evaluation: their errors are in objects.csv")
        self._add_data(content, rows, cells)
        return content

    def _add_data(self, content: ObjectContent, rows: list[_Row], cells: list) -> None:
        """Ground truth and the input views of each cell, from the data set (when known)."""
        category, model_id = rows[0].values["category"], rows[0].values["model_id"]
        folder = None if self.data_root is None else self.data_root / category / model_id
        if folder is None or not (folder / "cameras.json").is_file():
            content.notes.append("no ground truth or input views: give the data set root with --data ROOT"
                                 if folder is None else f"no object folder {folder}: ground truth and views not shown")
            return
        doc = read_cameras(folder / "cameras.json")
        mesh, _ = object_mesh(folder, doc)
        points = point_layers(folder, self.max_points)
        if mesh is not None:
            mesh.name = mesh.group = "ground truth"
            mesh.color, mesh.colors = COLORS["ground truth"], None
            content.layers.append(mesh)
        for layer in points:
            if mesh is None and layer.group == "surface samples":  # the ground truth as its samples
                layer.name, layer.group, layer.visible, layer.color = "ground truth", "ground truth", True, \
                    COLORS["ground truth"]
            content.layers.append(layer)
        for cell in cells:
            first = next(r for r in rows if r.cell == cell)
            ids = [int(i) for i in first.values.get("view_ids", "").split()]
            if not ids:
                continue
            content.cameras += object_cameras(folder, doc, ids, "input views", cell.name)
            given = _given_cameras(doc, ids, cell, first)
            if given is not None:
                content.cameras += object_cameras(folder, doc, ids, "given cameras", cell.name, T_override=given)


def _given_cameras(doc: dict, ids: list[int], cell, row: _Row) -> np.ndarray | None:
    """The cameras a model was given in a noisy-pose cell (recomputed as the evaluation drew them:
    :func:`recon.views.camera_noise`, seeded by the evaluation's seed), else None."""
    from recon.views import camera_noise, parse_regime

    spec = parse_regime(cell.viewpoints)
    if spec.noise_deg == 0 and spec.noise_fraction == 0:
        return None
    try:
        seed = int(json.loads((row.folder / "summary.json").read_text())["evaluation"]["seed"])
    except (OSError, ValueError, KeyError):
        return None
    T = np.stack([np.asarray(doc["views"][k]["T"], float).reshape(3, 4) for k in ids])
    return camera_noise(T, cell.viewpoints, seed, row.key)
