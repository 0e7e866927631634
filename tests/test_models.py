"""Models: shapes, view-order invariance, the one-view path, gradients, decoders, encoder weights."""

import dataclasses

import numpy as np
import pytest
import torch

from helpers_recon import intrinsics, look_at
from recon.config import MODEL_NAMES, resolve_config
from recon.decoders import ConditionalBatchNorm1d, ConditionalOccupancyDecoder, PointFeatureMLP
from recon.encoders import GlobalEncoder, UNetFeatureEncoder, load_encoder_weights, normalize_imagenet
from recon.geometry import world_to_camera
from recon.models import aggregate_views, build_model
from core.errors import InputError

SIZE = 32


def tiny(name: str, **model):
    cfg = resolve_config("smoke", name).model
    return build_model(dataclasses.replace(cfg, **model))


def views(B: int = 2, V: int = 3, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    T = torch.tensor(np.stack([look_at(70.0 * i + 5, 10.0 * i, 1.6) for i in range(V)]), dtype=torch.float32)
    K = torch.tensor(intrinsics(SIZE), dtype=torch.float32)
    images = torch.rand(B, V, 3, SIZE, SIZE, generator=g)
    points = torch.rand(B, 40, 3, generator=g) - 0.5
    return images, K.expand(B, V, 3, 3).clone(), T.expand(B, V, 3, 4).clone(), points


def test_the_model_table_is_the_one_source():
    from typing import get_args

    from recon.config import MODEL_DISPLAY_NAMES, MODEL_SPECS, MODELS, ModelName

    assert set(get_args(ModelName)) == set(MODEL_NAMES) == set(MODEL_SPECS) == set(MODEL_DISPLAY_NAMES)
    # the paper's columns, then 3D43D trained on single views (its one-view protocol, Table 2)
    assert [m.display for m in MODELS] == ["OccNet", "OccNet-v", "P", "P+C", "3D43D", "3D43D-sv"]
    assert resolve_config("cpu", "occnet").data.num_views == 1  # a row's overrides apply
    assert resolve_config("cpu", "3d43d").data.num_views == 4
    single = resolve_config("cpu", "3d43d-sv")
    assert single.data.num_views == 1 and single.model.name == "3d43d-sv"
    assert MODEL_SPECS["3d43d-sv"].options == MODEL_SPECS["3d43d"].options
    assert MODEL_SPECS["3d43d-sv"].protocol_of == "3d43d" and all(
        MODEL_SPECS[m.protocol_of].family == m.family for m in MODELS if m.protocol_of)
    from recon.models import ARCHITECTURES  # each row's network is its family's class

    assert all(type(tiny(m.name)) is ARCHITECTURES[m.family] for m in MODELS)
    assert MODEL_SPECS["3d43d"].options.variance and not MODEL_SPECS["p+c"].options.variance
    assert tiny("3d43d").use_variance and not tiny("p+c").use_variance and tiny("occnet-v").view_centric
    with pytest.raises(InputError, match="unknown model 'pix2vox'"):
        resolve_config("cpu", "pix2vox")


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_shapes_and_encode_decode_equals_forward(name):
    from recon.models import OccupancyModel

    torch.manual_seed(0)
    model = tiny(name).eval()
    assert isinstance(model, OccupancyModel)
    images, K, T, points = views()
    with torch.no_grad():
        out = model(images, K, T, points)
        again = model.decode(model.encode(images, K, T), points)
    assert out.shape == (2, 40) and torch.isfinite(out).all()
    torch.testing.assert_close(out, again)


@pytest.mark.parametrize("name", ["3d43d", "p", "p+c", "occnet"])
def test_output_does_not_depend_on_view_order(name):
    torch.manual_seed(0)
    model = tiny(name).eval()
    images, K, T, points = views(V=3)
    order = torch.tensor([2, 0, 1])
    with torch.no_grad():
        a = model(images, K, T, points)
        b = model(images[:, order], K[:, order], T[:, order], points)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


def test_occnet_v_works_in_the_first_views_frame():
    torch.manual_seed(0)
    model = tiny("occnet-v").eval()
    images, K, T, points = views(V=2)
    with torch.no_grad():
        code = model.encode(images, K, T)
        direct = model.decoder(world_to_camera(points, T[:, :1])[:, 0], code.feature[:, None])
        torch.testing.assert_close(model.decode(code, points), direct)


@pytest.mark.parametrize("variance", ["elementwise", "norm"])
def test_one_view_path_gives_zero_variance_and_finite_gradients(variance):
    torch.manual_seed(0)
    model = tiny("3d43d", variance=variance)
    images, K, T, points = views(V=1)
    code = model.encode(images, K, T)
    mean, var = aggregate_views(model.point_features(code, points), variance)
    assert (var == 0).all()
    model(images, K, T, points).sum().backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_aggregation_known_answer():
    g = torch.tensor([[[[0.0, 0.0]], [[2.0, 0.0]], [[4.0, 3.0]]]])  # (B=1, V=3, N=1, D=2)
    mean, var = aggregate_views(g, "elementwise")
    torch.testing.assert_close(mean, torch.tensor([[[2.0, 1.0]]]))
    torch.testing.assert_close(var, torch.tensor([[[8.0 / 3, 2.0]]]))
    _, norm = aggregate_views(g, "norm")
    expected = (np.hypot(2, 1) + 1 + np.hypot(2, 2)) / 3
    torch.testing.assert_close(norm, torch.tensor([[[expected]]], dtype=torch.float32))
    with pytest.raises(ValueError):
        aggregate_views(g, "max")


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_gradients_reach_the_encoder(name):
    torch.manual_seed(0)
    model = tiny(name)
    images, K, T, points = views()
    # OccNet's conditional batch norms start with zero weights on the code (as in im2mesh), which
    # blocks the encoder's gradient for exactly one step; take that step first.
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
    for _ in range(2):
        optimizer.zero_grad()
        model(images, K, T, points).square().mean().backward()
        optimizer.step()
    first = next(model.encoder.parameters())
    assert first.grad is not None and first.grad.abs().sum() > 0


def test_points_behind_or_outside_all_views_give_finite_output():
    torch.manual_seed(0)
    model = tiny("3d43d").eval()
    images, K, T, _ = views(B=1, V=2)
    far = torch.tensor([[[0.0, 0.0, 50.0], [30.0, 0.0, 0.0], [0.0, -40.0, 0.0]]])
    with torch.no_grad():
        out = model(images, K, T, far)
    assert torch.isfinite(out).all()


def test_shape_errors_name_expected_shape():
    model = tiny("3d43d")
    images, K, T, points = views()
    with pytest.raises(ValueError, match=r"K must be \(2, 3, 3, 3\)"):
        model(images, K[:, :2], T, points)
    with pytest.raises(ValueError, match="points"):
        model(images, K, T, points[..., :2])
    with pytest.raises(ValueError, match="multiple of 32"):
        UNetFeatureEncoder("resnet18", 8, (8,) * 5)(torch.rand(1, 3, 40, 40))


def test_decoder_components():
    mlp = PointFeatureMLP(7, 16, 2)
    assert mlp(torch.rand(2, 3, 5, 7)).shape == (2, 3, 5, 16)
    cbn = ConditionalBatchNorm1d(4, 6)
    x = torch.randn(3, 50, 6) * 5 + 2
    out = cbn(x, torch.zeros(3, 1, 4))  # gamma = 1, beta = 0 at init: plain normalization
    torch.testing.assert_close(out.mean(dim=(0, 1)), torch.zeros(6), atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match=r"expected x \(B, N, D\)"):
        cbn(x, torch.zeros(3, 7, 4))
    dec = ConditionalOccupancyDecoder(5, 4, 16, 2)
    assert dec(torch.rand(2, 30, 5), torch.rand(2, 30, 4)).shape == (2, 30)
    assert dec(torch.rand(2, 30, 5), torch.rand(2, 1, 4)).shape == (2, 30)
    with pytest.raises(ValueError, match="cond"):
        dec(torch.rand(2, 30, 5), torch.rand(2, 30, 3))


def test_imagenet_normalization_known_answer():
    images = torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1).expand(3, 2, 2)
    torch.testing.assert_close(normalize_imagenet(images), torch.zeros(3, 2, 2))


@pytest.mark.parametrize("fmt", ["pt", "safetensors"])
def test_encoder_weights_load_from_local_file(tmp_path, fmt):
    source = GlobalEncoder("resnet18", 8).net
    state = {k: v for k, v in source.state_dict().items() if not k.startswith("fc.")}
    path = tmp_path / f"w.{fmt}"
    if fmt == "pt":
        torch.save(state, path)
    else:
        from safetensors.torch import save_file

        save_file({k: v.contiguous() for k, v in state.items()}, str(path))
    unet = UNetFeatureEncoder("resnet18", 8, (8,) * 5, weights=str(path))
    torch.testing.assert_close(unet.net.encoder.conv1.weight, source.conv1.weight)
    bad = tmp_path / "bad.pt"
    torch.save({"conv1.weight": torch.zeros(1)}, bad)
    with pytest.raises(InputError, match="do not fit"):
        load_encoder_weights(GlobalEncoder("resnet18", 8).net, bad)
    with pytest.raises(InputError, match="no such weights file"):
        load_encoder_weights(GlobalEncoder("resnet18", 8).net, tmp_path / "missing.pt")


def test_group_norm_global_encoder_is_independent_of_the_batch():
    torch.manual_seed(0)
    encoder = GlobalEncoder("resnet18", 8, norm="group").train()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in encoder.modules())
    images = torch.rand(3, 3, 32, 32)
    alone = encoder(images[:1])  # one image in train mode: impossible with batch norm at 32²
    torch.testing.assert_close(encoder(images)[:1], alone, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(encoder.eval()(images[:1]), alone)
    small = GlobalEncoder("mobilenet_v3_small", 8, norm="group").train()
    assert small(torch.rand(1, 3, 32, 32)).shape == (1, 8)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in small.modules())
    batch_norm = GlobalEncoder("resnet18", 8).train()
    assert not torch.allclose(batch_norm(images)[:1], batch_norm(images[:2])[:1])
    with pytest.raises(ValueError, match="'batch' or 'group'"):
        GlobalEncoder("resnet18", 8, norm="layer")
    with pytest.raises(InputError, match="group-norm"):
        GlobalEncoder("resnet18", 8, weights="w.pt", norm="group")
