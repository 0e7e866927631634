"""Meshes and cameras in the capture's own frame, for ``reconstruct`` and ``refine`` on an imported
capture (an object folder or camera file with ``normalization.json`` beside its ``cameras.json``).

``--frame capture`` (the default) writes ``-o MESH`` in the capture's frame (COLMAP's, the
transforms file's: it lines up with the user's scene) and ``MESH.normalized.<ext>`` beside it in
the normalized frame; ``--frame normalized`` the other way round (``MESH.capture.<ext>``).
Corrected cameras stay in ``<mesh>.cameras.json`` in the normalized frame (what our commands read)
and go in the capture's frame into ``<mesh>.capture.cameras.json`` (``"coordinates": "capture"``).
``refine`` reads its input MESH in the ``--frame`` frame as well. Without ``normalization.json``
there is one frame and nothing changes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from render import cameras
from render.captures.normalization import NORMALIZATION_FILE, Normalization, read_normalization

FRAMES = ("capture", "normalized")


def add_frame_argument(parser: argparse.ArgumentParser, reads_mesh: bool = False) -> None:
    """``--frame capture|normalized``."""
    reads = " (and MESH is read in it)" if reads_mesh else ""
    parser.add_argument("--frame", choices=FRAMES, default="capture",
                        help=f"on an imported capture (normalization.json beside cameras.json): the frame of the "
                             f"output mesh{reads}; the other frame is written beside it as <mesh>.normalized.<ext> "
                             "or <mesh>.capture.<ext> (default: capture)")


def capture_normalization(views: str | Path) -> Normalization | None:
    """The normalization of the capture an object folder or camera file was imported from, or None."""
    views = Path(views)
    path = (views if views.is_dir() else views.parent) / NORMALIZATION_FILE
    return read_normalization(path) if path.is_file() else None


def other_frame_path(output: Path, frame: str) -> Path:
    """Where the mesh in the frame other than ``frame`` goes: ``<stem>.<other>.<ext>`` beside ``output``."""
    other = FRAMES[1] if frame == FRAMES[0] else FRAMES[0]
    return output.with_name(f"{output.stem}.{other}{output.suffix}")


def mesh_to_normalized(vertices: np.ndarray, views: str | Path, frame: str) -> np.ndarray:
    """Input mesh vertices (V, 3) of ``refine`` in the normalized frame (mapped from the capture's
    frame when ``views`` is an imported capture and ``frame`` is "capture")."""
    normalization = capture_normalization(views)
    if normalization is None or frame != "capture":
        return vertices
    return cameras.transform_points(normalization.capture_to_normalized, vertices)


def write_mesh_in_frames(output: Path, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None,
                         views: str | Path, frame: str) -> list[Path]:
    """Write the normalized-frame mesh as the module says; the paths written (``output`` first)."""
    from render.inverse.colours import write_mesh

    output = Path(output)
    normalization = capture_normalization(views)
    if normalization is None:
        write_mesh(output, vertices, faces, colors)
        return [output]
    in_capture = cameras.transform_points(normalization.normalized_to_capture, vertices)
    first, second = (in_capture, vertices) if frame == "capture" else (vertices, in_capture)
    other = other_frame_path(output, frame)
    write_mesh(output, first, faces, colors)
    write_mesh(other, second, faces, colors)
    return [output, other]


def write_capture_cameras(cameras_out: Path, K: np.ndarray, T: np.ndarray, size: tuple[int, int],
                          names: list[str], views: str | Path) -> Path | None:
    """The corrected normalized-frame cameras K (N, 3, 3), T (N, 3, 4) in the capture's frame, as
    ``<cameras_out stem without .cameras>.capture.cameras.json``; None when ``views`` is no imported capture."""
    from core.atomic import write_json

    normalization = capture_normalization(views)
    if normalization is None:
        return None
    stem = cameras_out.name.removesuffix(".json").removesuffix(".cameras")
    path = cameras_out.with_name(f"{stem}.capture.cameras.json")
    T_capture = cameras.extrinsics_through(T, normalization.normalized_to_capture)
    write_json(path, {
        "frame": "opencv", "coordinates": "capture", "image_size": list(size),
        "normalized_to_capture": normalization.normalized_to_capture.tolist(),
        "views": [{"file": name, "K": np.asarray(K[k]).tolist(), "T": T_capture[k].tolist()}
                  for k, name in enumerate(names)],
    })
    return path
