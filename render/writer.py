"""Write a :class:`~render.renderer.RenderResult` as an object folder (docs/conventions.md).

Layout of ``<object>/``: ``img/kkk.png`` (RGB or RGBA), ``mask/kkk.png`` (0/255),
``depth/kkk.npz`` (key ``depth``, float32 z-depth), ``normal/kkk.npz`` (key ``normal``, float16
world-frame normals), ``img/cameras.npz`` (OccNet keys over the ORIGINAL mesh coordinates),
``cameras.json`` (OpenCV, normalized frame) and ``transforms.json`` (nerfstudio, OpenGL poses).

:func:`write_object_folder` writes a whole folder atomically (``core.atomic.atomic_dir``);
:func:`write_render_outputs` writes into a folder the caller made (e.g. its own atomic folder
that also receives ground truth).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from core.atomic import atomic_dir, write_json, write_npz
from render import cameras, layout
from render.renderer import RenderResult


def cameras_json(result: RenderResult) -> dict:
    """The readable ``cameras.json`` content (OpenCV cameras in the normalized frame)."""
    v = result.viewpoints
    return {
        "frame": "opencv",
        "coordinates": "normalized",
        "image_size": list(result.image_size),
        "loc": [float(x) for x in result.loc],
        "scale": float(result.scale),
        "sampler": result.sampler,
        "seed": int(result.seed),
        "source": result.source,
        "warnings": list(result.warnings),
        "views": [
            {
                "file": f"img/{layout.view_name(k)}.png",
                "K": result.K[k].tolist(),
                "T": np.asarray(v.T[k]).tolist(),
                "azimuth_deg": float(v.azimuth_deg[k]),
                "elevation_deg": float(v.elevation_deg[k]),
                "distance": float(v.distance[k]),
            }
            for k in range(len(v))
        ],
    }


def transforms_json(result: RenderResult) -> dict:
    """nerfstudio / instant-ngp ``transforms.json`` (OpenGL camera-to-world poses, normalized frame)."""
    files = [f"img/{layout.view_name(k)}.png" for k in range(len(result.viewpoints))]
    return transforms_doc(result.K, result.T, result.image_size, files)


def transforms_doc(K: np.ndarray, T: np.ndarray, size: tuple[int, int], files: list[str]) -> dict:
    """``transforms.json`` of cameras K (N, 3, 3), T (N, 3, 4) at ``size`` (W, H) with image ``files``
    (``img/kkk.png``; each frame's ``mask_path`` is ``mask/kkk.png``)."""
    w, h = size
    K0 = K[0]
    shared = np.allclose(K, K0)
    doc: dict = {"camera_model": "OPENCV", "w": int(w), "h": int(h)}
    if shared:
        doc.update(fl_x=float(K0[0, 0]), fl_y=float(K0[1, 1]), cx=float(K0[0, 2]), cy=float(K0[1, 2]))
    frames = []
    for k, file in enumerate(files):
        frame = {
            "file_path": file,
            "mask_path": f"mask/{Path(file).stem}.png",
            "transform_matrix": cameras.opengl_camera_to_world(T[k]).tolist(),
        }
        if not shared:
            Kk = K[k]
            frame.update(fl_x=float(Kk[0, 0]), fl_y=float(Kk[1, 1]), cx=float(Kk[0, 2]), cy=float(Kk[1, 2]))
        frames.append(frame)
    doc["frames"] = frames
    return doc


def occnet_cameras(result: RenderResult) -> dict[str, np.ndarray]:
    """OccNet ``cameras.npz`` arrays: ``world_mat_k`` (3, 4) over original coordinates, ``camera_mat_k`` (3, 3)."""
    arrays = {}
    for k in range(len(result.viewpoints)):
        arrays[f"world_mat_{k}"] = cameras.world_mat_from_normalized(result.T[k], result.loc, result.scale).astype(np.float32)
        arrays[f"camera_mat_{k}"] = result.K[k].astype(np.float32)
    return arrays


def save_npz_fast(path: Path, **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` with zlib level 1 (same .npz format, ~5x faster, similar size)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, array in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(array), allow_pickle=False)


def write_view(folder: Path, result: RenderResult, k: int) -> None:
    """Write the image, mask, depth and normal files of view ``k`` into ``folder``."""
    from PIL import Image

    paths = layout.view_paths(folder, k)
    Image.fromarray(result.rgb[k]).save(paths["img"], compress_level=1)
    Image.fromarray((result.mask[k] * 255).astype(np.uint8)).save(paths["mask"], compress_level=1)
    save_npz_fast(paths["depth"], depth=result.depth[k].astype(np.float32))
    save_npz_fast(paths["normal"], normal=result.normal[k].astype(np.float16))


def write_render_outputs(result: RenderResult, folder: str | Path) -> None:
    """Write every render output of ``result`` into the existing (typically temporary) ``folder``.

    Not atomic by itself: call it inside ``core.atomic.atomic_dir`` (as :func:`write_object_folder`
    does), so a killed run never leaves a folder that looks complete.
    """
    folder = Path(folder)
    for kind in layout.VIEW_FILES:
        (folder / kind).mkdir(parents=True, exist_ok=True)
    for k in range(len(result.viewpoints)):
        write_view(folder, result, k)
    write_npz(folder / "img" / "cameras.npz", compressed=False, **occnet_cameras(result))
    write_json(folder / "transforms.json", transforms_json(result))
    write_json(folder / "cameras.json", cameras_json(result))  # last: is_complete() reads it


def write_object_folder(result: RenderResult, object_folder: str | Path) -> Path:
    """Atomically write ``result`` as the object folder ``object_folder`` (replacing an old one)."""
    object_folder = Path(object_folder)
    with atomic_dir(object_folder) as tmp:
        write_render_outputs(result, tmp)
    return object_folder
