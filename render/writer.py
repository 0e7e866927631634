"""Write a :class:`~render.renderer.RenderResult` as an object folder (docs/conventions.md).

Layout of ``<object>/``: ``img/kkk.png`` (RGB or RGBA), ``mask/kkk.png`` (0/255),
``depth/kkk.npz`` (key ``depth``, float32 z-depth), ``normal/kkk.npz`` (key ``normal``, float16
world-frame normals), ``img/cameras.npz`` (OccNet keys over the ORIGINAL mesh coordinates),
``cameras.json`` (OpenCV, normalized frame) and ``transforms.json`` (nerfstudio, OpenGL poses);
plus the files of the chosen formats for other tools (:mod:`render.formats`, :func:`write_formats`).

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


#: Folder of the RGBA images the formats write beside opaque ``img/`` images (``img/`` itself when
#: the render is transparent).
RGBA_DIR = "rgba"
#: nerfstudio's ``ply_file_path`` file (format ``nerfstudio-ply``).
PLY_FILE = "points.ply"


def rgba_images(result: RenderResult) -> tuple[np.ndarray, str, bool]:
    """(straight-alpha RGBA images (N, H, W, 4), their folder, whether they still need writing):
    ``img/`` of a transparent render, else ``rgba/`` from ``result.rgba``. ValueError when the
    render kept no RGBA (render with ``transparent`` or with such a format in ``formats``)."""
    if result.rgb.shape[-1] == 4:
        return result.rgb, "img", False
    if result.rgba is None:
        raise ValueError("these formats write RGBA images, but the render kept none: render with transparent=True "
                         "or with the formats in RenderConfig.formats")
    return result.rgba, RGBA_DIR, True


def transforms_json(result: RenderResult, formats: tuple[str, ...] = ()) -> dict:
    """nerfstudio / instant-ngp ``transforms.json`` (OpenGL camera-to-world poses, normalized frame).

    Without a nerfstudio format: the object's images (``img/``) with our masks as ``mask_path``,
    as always. With ``nerfstudio``: RGBA images, ``depth_file_path`` 16-bit PNGs (``depth/kkk.png``),
    ``mask_path`` only with ``nerfstudio-mask`` (nerfstudio ignores the black pixels of such a
    mask), ``ply_file_path`` with ``nerfstudio-ply``."""
    from render.formats import nerfstudio_options

    names = [layout.view_name(k) for k in range(len(result.viewpoints))]
    options = nerfstudio_options(formats)
    if options is None:
        return transforms_doc(result.K, result.T, result.image_size, [f"img/{n}.png" for n in names])
    _, folder, _ = rgba_images(result)
    return transforms_doc(result.K, result.T, result.image_size, [f"{folder}/{n}.png" for n in names],
                          masks=options["mask"], depth_files=[f"depth/{n}.png" for n in names],
                          ply_file=PLY_FILE if options["ply"] else None)


def transforms_doc(K: np.ndarray, T: np.ndarray, size: tuple[int, int], files: list[str], masks: bool = True,
                   depth_files: list[str] | None = None, ply_file: str | None = None) -> dict:
    """``transforms.json`` of cameras K (N, 3, 3), T (N, 3, 4) at ``size`` (W, H) with image ``files``
    (``img/kkk.png``); with ``masks`` each frame's ``mask_path`` is ``mask/kkk.png``; ``depth_files``:
    each frame's ``depth_file_path`` (16-bit PNG, thousandths: ``depth_unit_scale_factor`` 1e-3);
    ``ply_file``: the ``ply_file_path``."""
    from render.formats.nerfstudio import DEPTH_UNIT

    w, h = size
    K0 = K[0]
    shared = np.allclose(K, K0)
    doc: dict = {"camera_model": "OPENCV", "w": int(w), "h": int(h)}
    if shared:
        doc.update(fl_x=float(K0[0, 0]), fl_y=float(K0[1, 1]), cx=float(K0[0, 2]), cy=float(K0[1, 2]))
    if depth_files is not None:
        doc["depth_unit_scale_factor"] = DEPTH_UNIT
    if ply_file is not None:
        doc["ply_file_path"] = ply_file
    frames = []
    for k, file in enumerate(files):
        frame = {"file_path": file}
        if masks:
            frame["mask_path"] = f"mask/{Path(file).stem}.png"
        if depth_files is not None:
            frame["depth_file_path"] = depth_files[k]
        frame["transform_matrix"] = cameras.opengl_camera_to_world(T[k]).tolist()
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


def write_formats(folder: Path, result: RenderResult, formats: tuple[str, ...]) -> None:
    """Write the files of ``formats`` (:mod:`render.formats`; the nerfstudio ``transforms.json``
    is :func:`transforms_json`'s) for ``result`` into ``folder``."""
    from PIL import Image

    from render.formats import needs_rgba

    names = [layout.view_name(k) for k in range(len(result.viewpoints))]
    if needs_rgba(formats):
        images, rgba_dir, to_write = rgba_images(result)
        if to_write:
            (folder / rgba_dir).mkdir(exist_ok=True)
            for k, name in enumerate(names):
                Image.fromarray(images[k]).save(folder / rgba_dir / f"{name}.png", compress_level=1)
        if "nerf-synthetic" in formats:
            from render.formats import nerf_synthetic

            nerf_synthetic.write(folder, result.K, result.T, result.image_size, [f"{rgba_dir}/{n}" for n in names])
    points = None
    if "nerfstudio-ply" in formats or "colmap" in formats:
        from render.formats.points import surface_points

        points = surface_points(result)
    if any(f.startswith("nerfstudio") for f in formats):
        from render.formats import nerfstudio

        for k, name in enumerate(names):
            nerfstudio.write_depth_png(folder / "depth" / f"{name}.png", result.depth[k])
        if "nerfstudio-ply" in formats:
            nerfstudio.write_ply(folder / PLY_FILE, points.xyz, points.rgb)
    if "colmap" in formats:
        from render.formats import colmap_text

        colmap_text.write_model(folder, result.K, result.T, result.image_size, points)
    if "exr" in formats:
        from render.formats import exr

        (folder / "normal_camera").mkdir(exist_ok=True)
        for k, name in enumerate(names):
            normal = result.normal[k].astype(np.float32)
            exr.write_exr(folder / "depth" / f"{name}.exr", result.depth[k], exr.depth_metadata())
            exr.write_exr(folder / "normal" / f"{name}.exr", normal, exr.normal_metadata(exr.FRAME_WORLD))
            exr.write_exr(folder / "normal_camera" / f"{name}.exr",
                          cameras.normals_to_camera(normal, result.T[k]).astype(np.float32),
                          exr.normal_metadata(exr.FRAME_CAMERA))


def write_render_outputs(result: RenderResult, folder: str | Path, formats: tuple[str, ...] = ()) -> None:
    """Write every render output of ``result`` into the existing (typically temporary) ``folder``,
    and the files of ``formats`` for other tools (:mod:`render.formats`; checked first).

    Not atomic by itself: call it inside ``core.atomic.atomic_dir`` (as :func:`write_object_folder`
    does), so a killed run never leaves a folder that looks complete.
    """
    from core.errors import InputError
    from render.formats import format_problem

    formats = tuple(formats)
    problem = format_problem(formats)
    if problem:
        raise InputError(problem)
    folder = Path(folder)
    for kind in layout.VIEW_FILES:
        (folder / kind).mkdir(parents=True, exist_ok=True)
    for k in range(len(result.viewpoints)):
        write_view(folder, result, k)
    write_npz(folder / "img" / "cameras.npz", compressed=False, **occnet_cameras(result))
    write_formats(folder, result, formats)
    write_json(folder / "transforms.json", transforms_json(result, formats))
    write_json(folder / "cameras.json", cameras_json(result))  # last: is_complete() reads it


def write_object_folder(result: RenderResult, object_folder: str | Path, formats: tuple[str, ...] = ()) -> Path:
    """Atomically write ``result`` as the object folder ``object_folder`` (replacing an old one),
    with the files of ``formats`` (:mod:`render.formats`)."""
    object_folder = Path(object_folder)
    with atomic_dir(object_folder) as tmp:
        write_render_outputs(result, tmp, formats)
    return object_folder
