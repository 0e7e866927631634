"""Models: shapes, view-order invariance, the one-view path, gradients, decoders, encoder weights."""

import dataclasses

import numpy as np
import pytest
import torch

from helpers_recon import intrinsics, look_at
from recon.config import MODEL_NAMES, resolve_config
from recon.decoders import ConditionalBatchNorm1d, ConditionalOccupancyDecoder, PointFeatureMLP
from recon.encoders import GlobalEncoder, UNetFeatureEncoder, load_encoder_weights, normalize_imagenet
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


def conditioned(model):
    """``model`` with random weights on its decoder's conditioning code, as a trained model has:
    at initialization they are zero (as in im2mesh), which would hide whatever the code holds."""
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for module in model.decoder.modules():
            if isinstance(module, ConditionalBatchNorm1d):
                for layer in (module.gamma, module.beta):
                    layer.weight.copy_(torch.randn(layer.weight.shape, generator=g))
    return model


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_shapes_and_finite_output(name):
    from recon.models import OccupancyModel

    torch.manual_seed(0)
    model = tiny(name).eval()
    assert isinstance(model, OccupancyModel)
    images, K, T, points = views()
    with torch.no_grad():
        out = model(images, K, T, points)
    assert out.shape == (2, 40) and torch.isfinite(out).all()


@pytest.mark.parametrize("variance", ["elementwise", "norm"])
def test_the_variance_reaches_the_decoder(variance):
    """3D43D is P+C with ĝ as the decoder's conditioning code: with the same weights the two agree
    on one view (ĝ = 0) and differ on two or more (ĝ != 0)."""
    torch.manual_seed(0)
    full = conditioned(tiny("3d43d", variance=variance)).eval()
    mean_only = tiny("p+c", variance=variance).eval()
    own = mean_only.state_dict()
    shared = {k: v for k, v in full.state_dict().items() if own[k].shape == v.shape}
    # only the code's weights of the conditional batch norms may differ in shape (D inputs against 1)
    assert full.state_dict().keys() == own.keys()
    assert all(k.endswith((".gamma.weight", ".beta.weight")) for k in own.keys() - shared.keys())
    mean_only.load_state_dict({**own, **shared})
    for V in (1, 2, 3):
        images, K, T, points = views(V=V)
        with torch.no_grad():
            a, b = full(images, K, T, points), mean_only(images, K, T, points)
        if V == 1:
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
        else:
            gap = float((a - b).abs().mean())
            assert gap > 0.05 * float(b.abs().mean()) and gap > 1e-2, (V, gap)


@pytest.mark.parametrize("name", ["3d43d", "p", "p+c", "occnet"])
def test_output_does_not_depend_on_view_order(name):
    # train mode: batch statistics (permuted with the views, so the same); an untrained encoder
    # with its initial running statistics gives every image the same global feature
    torch.manual_seed(0)
    model = conditioned(tiny(name)).train()
    images, K, T, points = views(V=3)
    with torch.no_grad():
        a = model(images, K, T, points)
        for order in ([2, 0, 1], [1, 0, 2], [0, 2, 1]):
            b = model(images[:, order], K[:, order], T[:, order], points)
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
        # the views matter (the equality above is not that of a constant): another set changes it
        other = model(images[:, [0, 1, 1]], K[:, [0, 1, 1]], T[:, [0, 1, 1]], points)
    assert float((other - a).abs().max()) > 1e-3


class RampEncoder(torch.nn.Module):
    """Feature maps (C, H, W) whose channel 0 is the column coordinate u and channel 1 the row
    coordinate v of each pixel centre (i + 0.5, j + 0.5): sampled bilinearly inside the image they
    read back the pixel coordinates the model projected a point to."""

    def __init__(self, channels: int, width: int, height: int):
        super().__init__()
        self.channels, self.width, self.height = channels, width, height

    def forward(self, images):
        maps = torch.zeros(images.shape[0], self.channels, self.height, self.width)
        maps[:, 0] = (torch.arange(self.width) + 0.5)[None, :]
        maps[:, 1] = (torch.arange(self.height) + 0.5)[:, None]
        return maps


def _rotation_y(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_pixel_aligned_models_sample_where_k_and_t_project(monkeypatch):
    """docs/conventions.md: ``x_cam = R p + t``, ``(u, v) = (fx x/z + cx, fy y/z + cy)``, pixel
    (i, j) centred at (i + 0.5, j + 0.5), camera centre ``-R^T t``: worked out by hand for one
    point seen by an off-centre, non-square camera on a 40 x 24 image."""
    W, H = 40, 24
    R, t = _rotation_y(30.0), np.array([0.1, -0.2, 2.0])
    K = np.array([[30.0, 0.0, 17.0], [0.0, 26.0, 13.0], [0.0, 0.0, 1.0]])
    p = np.array([0.2, -0.1, 0.3])
    x_cam = np.array([0.1 * np.sqrt(3) + 0.15 + 0.1, -0.3, -0.1 + 0.15 * np.sqrt(3) + 2.0])  # R p + t
    u = 30.0 * x_cam[0] / x_cam[2] + 17.0  # 22.36: column 22
    v = 26.0 * x_cam[1] / x_cam[2] + 13.0  # 9.39: row 8, 0.89 of the way to row 9's centre
    centre = np.array([-0.1 * np.sqrt(3) / 2 + 1.0, 0.2, -0.05 - np.sqrt(3)])  # -R^T t
    model = tiny("3d43d").eval()
    C = model.encoder(torch.rand(1, 3, 32, 32)).shape[1]
    monkeypatch.setattr(model, "encoder", RampEncoder(C, W, H))
    seen = []
    model.point_mlp.register_forward_pre_hook(lambda module, args: seen.append(args[0]))
    T = torch.tensor(np.concatenate([R, t[:, None]], axis=1), dtype=torch.float32)
    with torch.no_grad():
        model(torch.zeros(1, 1, 3, H, W), torch.tensor(K, dtype=torch.float32)[None, None], T[None, None],
              torch.tensor(p, dtype=torch.float32)[None, None])
    (inputs,) = seen  # g's input [c (C), p' (3), camera centre (3)] of the one point in the one view
    sampled, p_cam, t_i = inputs[0, 0, 0, :C], inputs[0, 0, 0, C:C + 3], inputs[0, 0, 0, C + 3:]
    torch.testing.assert_close(sampled[:2], torch.tensor([u, v], dtype=torch.float32), atol=1e-4, rtol=0)
    torch.testing.assert_close(p_cam, torch.tensor(x_cam, dtype=torch.float32), atol=1e-6, rtol=0)
    torch.testing.assert_close(t_i, torch.tensor(centre, dtype=torch.float32), atol=1e-6, rtol=0)


def test_occnet_v_works_in_the_first_views_frame():
    """OccNet-v's decoder gets the point in view 0's camera frame (R_0 p + t_0, by hand), OccNet's
    in the world frame; so view 0's pose changes OccNet-v's output and another view's pose does not."""
    R0, t0 = _rotation_y(90.0), np.array([0.0, 0.1, 1.5])  # x_cam = (p_z, p_y + 0.1, 1.5 - p_x)
    p = torch.tensor([[[0.2, -0.1, 0.3], [-0.25, 0.05, 0.1]]])
    by_hand = torch.tensor([[[0.3, 0.0, 1.3], [0.1, 0.15, 1.75]]])
    torch.manual_seed(0)
    images, K, T, _ = views(B=1, V=2)
    T[:, 0] = torch.tensor(np.concatenate([R0, t0[:, None]], axis=1), dtype=torch.float32)
    moved_first, moved_other = T.clone(), T.clone()
    moved_first[:, 0, :, 3] += 0.3
    moved_other[:, 1, :, 3] += 0.3
    for name, expected in (("occnet-v", by_hand), ("occnet", p)):
        model = conditioned(tiny(name)).eval()
        seen = []
        model.decoder.register_forward_pre_hook(lambda module, args: seen.append(args[0]))
        with torch.no_grad():
            out = model(images, K, T, p)
            torch.testing.assert_close(model(images, K, moved_other, p), out)
            changed = float((model(images, K, moved_first, p) - out).abs().max())
        torch.testing.assert_close(seen[0], expected, atol=1e-6, rtol=0)
        assert (changed > 1e-3) == (name == "occnet-v"), (name, changed)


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
    with pytest.raises(ValueError, match=r"K must have shape \(B=2, V=3, 3, 3\), got \(2, 2, 3, 3\)"):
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
