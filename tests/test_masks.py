"""Issue 41, "Masks from the images": soft masks derived from the images (render/inverse/masks.py).

Known answers: a synthetic box-filtered composite of known coverage; our own renders (the exact
pixel-centre masks the renderer stores, and the true coverage of the same colour pass, its alpha).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import binary_erosion, distance_transform_edt

from core.errors import InputError
from helpers_refine import procedural
from render.images import MaskKeying
from render.inverse.masks import MaskConfig, border_background, coverage_from_background, derive_mask
from render.meshes import srgb_to_linear

SIZE = 64


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a > 0.5, b > 0.5
    return float((a & b).sum() / max((a | b).sum(), 1))


def srgb(linear: np.ndarray) -> np.ndarray:
    """Linear values to sRGB in [0, 1], through 8 bits (what a PNG stores)."""
    from render.renderer import linear_to_srgb8

    return linear_to_srgb8(linear).astype(np.float32) / 255.0


def disc_coverage(size: int = SIZE, radius: float = 18.0, samples: int = 8) -> np.ndarray:
    """(size, size) exact-ish area coverage of a disc (samples² sub-pixel samples per pixel)."""
    offsets = (np.arange(samples) + 0.5) / samples
    y, x = np.mgrid[0:size, 0:size].astype(np.float64)
    inside = np.zeros((size, size))
    for dy in offsets:
        for dx in offsets:
            inside += np.hypot(x + dx - size / 2, y + dy - size / 2) < radius
    return inside / samples**2


def composite(coverage: np.ndarray, colour, background) -> np.ndarray:
    """The box-filtered image of an object of (linear) ``colour`` over ``background`` (sRGB), sRGB 8-bit."""
    back = srgb_to_linear(np.asarray(background, np.float64))
    linear = coverage[..., None] * np.asarray(colour) + (1 - coverage[..., None]) * back
    return srgb(linear)


# ---------------------------------------------------------------------------------------------
# Known answers on synthetic composites
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("colour,background", [((0.05, 0.05, 0.05), (1, 1, 1)), ((0.6, 0.1, 0.05), (1, 1, 1)),
                                               ((0.1, 0.5, 0.9), (1, 1, 1)), ((0.01, 0.012, 0.012), (0, 0, 0)),
                                               ((0.15, 0.17, 0.2), (0.5, 0.5, 0.5))])
def test_coverage_of_a_box_filtered_disc_is_its_area_fraction(colour, background):
    """Dark on black and grey on grey: faint colours whose edges are not filled as on white."""
    truth = disc_coverage()
    image = composite(truth, colour, background)
    derived = derive_mask(image, None, np.asarray(background, np.float32)).coverage
    edge = (truth > 0.05) & (truth < 0.95)
    assert edge.sum() > 50
    assert np.abs(derived - truth)[edge].mean() < 0.05  # 8-bit rounding only
    assert (derived[truth >= 1.0] > 0.99).all() and (derived[truth <= 0.0] == 0.0).all()
    # soft: the edge pixels are strictly between 0 and 1, not thresholded
    mid = (truth > 0.2) & (truth < 0.8)
    assert ((derived[mid] > 0) & (derived[mid] < 1)).mean() > 0.9


def test_alpha_is_the_coverage_and_wins_over_a_background():
    truth = disc_coverage()
    image = composite(truth, (0.2, 0.3, 0.4), (1, 1, 1))
    derived = derive_mask(image, truth.astype(np.float32), np.ones(3))
    assert derived.source == "alpha" and derived.background is None
    assert np.array_equal(derived.coverage, truth.astype(np.float32))


def test_the_border_gives_the_background_of_a_photo():
    truth = disc_coverage()
    grey = (0.35, 0.55, 0.45)
    image = composite(truth, (0.8, 0.2, 0.1), grey)
    noisy = np.clip(image + np.random.default_rng(0).normal(0, 0.01, image.shape), 0, 1).astype(np.float32)
    derived = derive_mask(noisy, None, None)
    assert derived.source == "border"
    assert np.abs(derived.background - np.asarray(grey)).max() < 0.01
    assert iou(derived.coverage, truth) > 0.97
    colour, noise = border_background(noisy)
    assert 0.005 < noise < 0.02  # the added noise (sigma 0.01), measured robustly


def test_a_background_that_is_not_uniform_is_one_line_saying_what_to_pass():
    ramp = np.repeat(np.linspace(0, 1, SIZE, dtype=np.float32)[None, :, None], SIZE, axis=0).repeat(3, axis=2)
    with pytest.raises(InputError) as caught:
        derive_mask(ramp, None, None, where="photo.png")
    message = str(caught.value)
    assert "\n" not in message and "photo.png" in message
    for needed in ("--masks", "alpha", "--mask-background R,G,B"):
        assert needed in message


def test_bad_settings_are_refused():
    with pytest.raises(InputError, match="border_fraction"):
        MaskConfig(border_fraction=0.2)


@pytest.mark.parametrize("config,want", [
    ({"render": {"background": [0.1, 0.2, 0.3], "transparent": False, "scene": "uniform"}}, ((0.1, 0.2, 0.3), "uniform")),
    ({"render": {"background": [0.1, 0.2, 0.3], "transparent": True, "scene": "studio"}}, (None, "studio")),
    ({"views": 24, "scene": "uniform"}, ((1.0, 1.0, 1.0), "uniform")),  # generators <= 3: flat, white
])
def test_the_render_record_is_read_from_the_root_above(tmp_path, config, want):
    import json

    from render.inverse.masks import RenderRecord, render_record

    (tmp_path / "dataset.json").write_text(json.dumps({"id": "x", "config": config}))
    (tmp_path / "chair" / "chair-0").mkdir(parents=True)
    assert render_record(tmp_path / "chair" / "chair-0") == RenderRecord(*want)
    (tmp_path / "dataset.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        render_record(tmp_path / "chair" / "chair-0")


def test_an_image_of_only_background_has_no_object():
    image = np.ones((16, 16, 3), np.float32)
    assert not coverage_from_background(image, np.ones(3)).any()


# ---------------------------------------------------------------------------------------------
# Our renders: procedural objects at 64², studio light on white
# ---------------------------------------------------------------------------------------------


def render(category: str, seed: int, views: int = 4):
    """(images (N, H, W, 3) sRGB, exact pixel-centre masks (N, H, W), true coverage (N, H, W)) of a
    procedural object rendered as ``dataset make`` does (r2n2 views, 16 spp, box filter, studio)."""
    from render.renderer import view_seed

    renderer = _renderer(views)
    result = renderer.render(procedural(category, seed), seed=seed)
    alpha = np.stack([renderer.colour_pass(result.K[k], result.T[k], view_seed(seed, k))[..., 3]
                      for k in range(len(result.K))])  # the same samples: the true box-filtered coverage
    return result.rgb.astype(np.float32) / 255.0, result.mask, np.clip(alpha, 0, 1)


_RENDERERS: dict = {}


def _renderer(views: int):
    from render.renderer import RenderConfig, Renderer
    from render.viewpoints import ViewpointConfig

    if views not in _RENDERERS:
        _RENDERERS[views] = Renderer(RenderConfig(width=SIZE, height=SIZE, spp=16,
                                                  views=ViewpointConfig(kind="r2n2", count=views)))
    return _RENDERERS[views]


@pytest.mark.parametrize("category,seed", [("car", 0), ("sofa", 1), ("telephone", 0)])
def test_derived_masks_match_the_exact_masks_of_our_renders(category, seed):
    images, exact, _ = render(category, seed)
    derived = [derive_mask(image, None, np.ones(3)).coverage for image in images]
    assert np.mean([iou(d, e) for d, e in zip(derived, exact)]) >= 0.98, category


@pytest.mark.parametrize("category,seed,bound", [("chair", 0, 0.96), ("bench", 0, 0.96), ("lamp", 1, 0.96), ("cabinet", 1, 0.93)])
def test_thin_and_bright_parts_follow_the_true_coverage(category, seed, bound):
    """Thin parts (chair legs, lamp stems) are a pixel wide at 64²: coverage > 0.5 and a pixel-centre
    hit differ there even for the exact coverage, so the derived masks are held to the true coverage
    of the same render, and must beat the fixed-tolerance keying of --mask-background. The cabinet's
    top face is clipped to white under the studio light (bright faces): its pixels that are exactly
    the background cannot be told apart from it near the face's far edge, hence its lower bound."""
    images, exact, alpha = render(category, seed)
    derived = [derive_mask(image, None, np.ones(3)).coverage for image in images]
    keyed = [MaskKeying((1.0, 1.0, 1.0)).mask(image) for image in images]
    ours = np.mean([iou(d, a) for d, a in zip(derived, alpha)])
    assert ours >= bound, (category, ours)
    ours, theirs = (np.mean([iou(m, e) for m, e in zip(masks, exact)]) for masks in (derived, keyed))
    assert ours >= theirs - 0.01, (category, ours, theirs)


def test_render_edges_are_soft_interior_one_background_zero():
    images, exact, alpha = render("car", 0, views=2)
    for image, mask, truth in zip(images, exact, alpha):
        coverage = derive_mask(image, None, np.ones(3)).coverage
        assert (coverage[binary_erosion(mask, iterations=2)] == 1).all()
        assert (coverage[distance_transform_edt(~mask) > 2] == 0).all()
        edge = (truth > 0.25) & (truth < 0.75)
        assert ((coverage[edge] > 0) & (coverage[edge] < 1)).mean() > 0.5
        assert np.abs(coverage - truth)[edge].mean() < 0.2


# ---------------------------------------------------------------------------------------------
# The readers: render/inverse/observations.py with evidence
# ---------------------------------------------------------------------------------------------

BACKGROUND = (0.2, 0.3, 0.45)


def render_folder(root, *flags: str):
    """``3d43d render`` of a procedural chair (3 views at 64², 8 spp) into ``root``: its object folder."""
    from pipelines.cli import main

    root.mkdir(parents=True, exist_ok=True)
    procedural("chair", 0).export(root / "chair.ply")
    argv = ["render", str(root / "chair.ply"), "--out", str(root / "out"), "--width", str(SIZE), "--height", str(SIZE),
            "--spp", "8", "--views.kind", "sphere", "--views.count", "3", "--views.distance", "1.8"]
    assert main(argv + list(flags)) == 0
    return root / "out" / "meshes" / "chair"


@pytest.fixture(scope="module")
def coloured(tmp_path_factory):
    """An object folder rendered over a coloured background, and its exact masks and depth."""
    from render.inverse.observations import read_object_views

    folder = render_folder(tmp_path_factory.mktemp("coloured"), "--background", ",".join(map(str, BACKGROUND)))
    exact = read_object_views(folder)
    return folder, exact


def evidence(name: str):
    from render.inverse.evidence import Evidence

    return Evidence.parse(name)


def copy_folder(folder, to):
    import shutil

    shutil.copytree(folder, to)
    return to


def test_rgb_reads_only_the_images_of_a_folder_without_mask_and_depth(coloured, tmp_path):
    import shutil

    from render.inverse.observations import read_object_views

    folder, exact = coloured
    root = copy_folder(folder.parent.parent, tmp_path / "out")  # render.json comes along
    shutil.rmtree(root / "meshes" / "chair" / "mask")
    shutil.rmtree(root / "meshes" / "chair" / "depth")
    views = read_object_views(root / "meshes" / "chair", evidence=evidence("rgb"))
    assert views.mask_source == "background" and views.lighting == "studio" and views.depth is None
    assert np.allclose(views.background, srgb_to_linear(np.asarray(BACKGROUND)), atol=1e-6)
    assert views.rgb.shape == (3, SIZE, SIZE, 3) and views.rgb.dtype == np.float32
    corner = views.rgb[:, 0, 0]  # background pixels: the recorded colour, linear
    assert np.allclose(corner, views.background, atol=0.01)
    assert np.mean([iou(d, e) for d, e in zip(views.masks, exact.masks)]) > 0.95
    assert ((views.masks > 0) & (views.masks < 1)).any()  # soft
    assert np.array_equal(views.K, exact.K) and np.array_equal(views.T, exact.T)
    # views subset, carried through
    assert np.array_equal(read_object_views(root / "meshes" / "chair", [2, 0], evidence=evidence("rgb")).rgb,
                          views.rgb[[2, 0]])


def test_evidence_none_reads_as_before_and_sil_reads_no_depth(coloured):
    from render.inverse.observations import read_object_views

    folder, exact = coloured
    assert exact.rgb is None and exact.mask_source == "files" and exact.depth is not None
    sil = read_object_views(folder, evidence=evidence("sil"))
    assert sil.depth is None and sil.rgb is None and np.array_equal(sil.masks, exact.masks)
    with_depth = read_object_views(folder, evidence=evidence("sil+depth"))
    assert np.array_equal(with_depth.depth, exact.depth)


def test_noisy_depth_is_seeded_and_never_the_stored_one(coloured, tmp_path):
    import shutil

    from render.inverse.observations import read_object_views

    folder, exact = coloured
    a, b, c = (read_object_views(folder, evidence=evidence("sil+depth-noisy"), seed=s).depth for s in (3, 3, 4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    kept = (a > 0) & (exact.depth > 0)
    assert 0 < np.abs(a - exact.depth)[kept].mean() < 0.05 and (exact.depth > 0).sum() > kept.sum()
    assert np.array_equal(read_object_views(folder).depth, exact.depth)  # the files are untouched
    copy = copy_folder(folder, tmp_path / "chair")
    shutil.rmtree(copy / "depth")
    with pytest.raises(InputError, match="have no depth"):
        read_object_views(copy, evidence=evidence("sil+depth-noisy"))


def photometric_sil():
    """Exact masks with the images read (the photometric term beside mask files)."""
    from dataclasses import replace

    return replace(evidence("sil"), photometric=True)


def test_photometric_reads_the_images_beside_the_mask_files(coloured):
    from render.inverse.observations import read_object_views

    folder, exact = coloured
    views = read_object_views(folder, evidence=photometric_sil())
    assert views.mask_source == "files" and np.array_equal(views.masks, exact.masks)
    assert views.rgb is not None and np.allclose(views.background, srgb_to_linear(np.asarray(BACKGROUND)), atol=1e-6)


def test_an_image_of_another_size_than_the_cameras_is_one_line(coloured, tmp_path):
    from PIL import Image

    from render.inverse.observations import read_object_views

    folder, _ = coloured
    copy = copy_folder(folder, tmp_path / "chair")
    Image.open(copy / "img" / "001.png").resize((32, 32)).save(copy / "img" / "001.png")
    for reads in (evidence("rgb"), photometric_sil()):
        with pytest.raises(InputError) as caught:
            read_object_views(copy, evidence=reads)
        message = str(caught.value)
        assert "\n" not in message and "view 1: the image is 32x32" in message and "64x64" in message
        assert "001.png" in message
    with pytest.raises(InputError, match="view 1: the image is 32x32"):
        read_object_views(copy, [2, 1], evidence=evidence("rgb"))  # named by its number, not its place


def camera_file_of(folder, out, image_of=lambda path: str(path)) -> str:
    """``folder``'s cameras.json at ``out/cameras.json``, its views naming ``image_of(image path)``."""
    import json

    meta = json.loads((folder / "cameras.json").read_text())
    meta["views"] = [{**view, "file": image_of(folder / view["file"])} for view in meta["views"]]
    out.mkdir(parents=True, exist_ok=True)
    (out / "cameras.json").write_text(json.dumps(meta))
    return str(out / "cameras.json")


def test_camera_files_of_our_renders_find_their_record_and_photos_use_the_border(coloured, tmp_path):
    import shutil

    from render.inverse.observations import read_views

    folder, exact = coloured
    ours = read_views(camera_file_of(folder, tmp_path / "ours"), evidence=evidence("rgb"))
    assert ours.mask_source == "background" and ours.lighting == "studio"
    assert np.mean([iou(d, e) for d, e in zip(ours.masks, exact.masks)]) > 0.95
    # copied out of the render root: a photo of unknown background, estimated from the border
    photos = tmp_path / "photos"
    photos.mkdir()

    def copied(path):
        shutil.copy(path, photos / path.name)
        return path.name

    border = read_views(camera_file_of(folder, photos, copied), evidence=evidence("rgb"))
    assert border.mask_source == "border" and border.lighting is None
    assert np.allclose(border.background, srgb_to_linear(np.asarray(BACKGROUND)), atol=0.01)
    assert np.mean([iou(b, o) for b, o in zip(border.masks, ours.masks)]) > 0.99
    given = read_views(photos / "cameras.json", keying=MaskKeying(BACKGROUND), evidence=evidence("rgb"))
    assert given.mask_source == "background"
    with pytest.raises(InputError, match="leave out --masks"):
        read_views(photos / "cameras.json", masks=[folder / "mask" / "000.png"] * 3, evidence=evidence("rgb"))


def test_images_of_another_size_than_a_camera_file_says_are_one_line(coloured, tmp_path):
    import json

    from PIL import Image

    from render.inverse.observations import read_views

    folder, _ = coloured
    small = tmp_path / "small"
    small.mkdir()

    def halved(path):
        Image.open(path).resize((SIZE // 2, SIZE // 2)).save(small / path.name)
        return path.name

    cams = camera_file_of(folder, small, halved)
    with pytest.raises(InputError, match="view 0: the image is 32x32, image_size says 64x64"):
        read_views(cams, evidence=evidence("rgb"))
    meta = json.loads(Path(cams).read_text())
    del meta["image_size"]  # then K says it: its principal point (32, 32) is the corner of a 32x32 image
    for view in meta["views"]:
        view["K"][0][2] = view["K"][1][2] = 40.0
    Path(cams).write_text(json.dumps(meta))
    with pytest.raises(InputError, match=r"principal point \(40, 40\) lies outside the 32x32 image"):
        read_views(cams, evidence=evidence("rgb"))


def test_a_photo_on_a_background_that_is_not_uniform_is_one_line(coloured, tmp_path):
    from PIL import Image

    from render.inverse.observations import read_views

    folder, _ = coloured
    photos = tmp_path / "photos"
    photos.mkdir()
    ramp = np.linspace(0, 255, SIZE).astype(np.uint8)

    def on_a_ramp(path):
        image = np.asarray(Image.open(path).convert("RGB")).copy()
        image[:, :, 0] = ramp[None, :]
        Image.fromarray(image).save(photos / path.name)
        return path.name

    with pytest.raises(InputError) as caught:
        read_views(camera_file_of(folder, photos, on_a_ramp), evidence=evidence("rgb"))
    message = str(caught.value)
    assert "\n" not in message and "not one uniform background" in message and "--mask-background R,G,B" in message


def test_alpha_images_give_their_alpha(tmp_path):
    from render.inverse.observations import read_object_views

    folder = render_folder(tmp_path, "--transparent")
    exact = read_object_views(folder)
    views = read_object_views(folder, evidence=evidence("rgb"))
    assert views.mask_source == "alpha" and views.background is None
    assert np.mean([iou(d, e) for d, e in zip(views.masks, exact.masks)]) > 0.95


@pytest.mark.parametrize("quality,bound", [(75, 0.85), (95, 0.92)])
def test_jpeg_photos_beat_the_fixed_tolerance_keying(coloured, tmp_path, quality, bound):
    """JPEG ringing and chroma subsampling around the edges, over a coloured background (measured:
    0.879 at quality 75, 0.932 at 95; the keying 0.748 at 75)."""
    from PIL import Image

    from render.inverse.observations import read_views

    folder, exact = coloured
    photos = tmp_path / "jpeg"
    photos.mkdir()

    def jpeg(path):
        Image.open(path).convert("RGB").save(photos / f"{path.stem}.jpg", quality=quality)
        return f"{path.stem}.jpg"

    cams = camera_file_of(folder, photos, jpeg)
    views = read_views(cams, evidence=evidence("rgb"))
    keyed = read_views(cams, keying=MaskKeying(BACKGROUND)).masks  # the sil route's keying, default tolerance
    ours, theirs = (np.mean([iou(m, e) for m, e in zip(masks, exact.masks)]) for masks in (views.masks, keyed))
    assert views.mask_source == "border" and ours > bound and ours >= theirs + 0.02, (ours, theirs)


@pytest.mark.parametrize("kind", ["paletted", "grey16"])
def test_paletted_and_16_bit_grey_images_go_through_read_rgb(coloured, tmp_path, kind):
    from PIL import Image

    from render.inverse.observations import read_views

    folder, exact = coloured
    photos = tmp_path / kind
    photos.mkdir()

    def converted(path):
        image = Image.open(path).convert("RGB")
        if kind == "paletted":
            image.quantize(64).save(photos / path.name)
        else:
            Image.fromarray(np.asarray(image.convert("L")).astype(np.uint16) * 257).save(photos / path.name)
        return path.name

    views = read_views(camera_file_of(folder, photos, converted), evidence=evidence("rgb"))
    assert views.mask_source == "border"
    assert np.mean([iou(d, e) for d, e in zip(views.masks, exact.masks)]) > 0.9, kind
