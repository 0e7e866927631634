"""The channels-last decoder against OccNet's Conv1d layout (the naive reference), old checkpoints."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn as nn

from recon.decoders import ConditionalOccupancyDecoder, Conv1dOccupancyDecoder
from recon.train import reshape_optimizer_state


def reference_and_decoder(dtype=torch.float32):
    torch.manual_seed(0)
    reference = Conv1dOccupancyDecoder(5, 4, 16, 2).to(dtype)
    for p in reference.parameters():
        p.data.normal_(0.0, 0.3)  # not the zero-initialized start: every layer matters
    decoder = ConditionalOccupancyDecoder(5, 4, 16, 2).to(dtype)
    decoder.load_state_dict(reference.state_dict())  # Conv1d weights (out, in, 1) load
    return reference, decoder


@pytest.mark.parametrize("per_point", [True, False])
def test_decoder_matches_the_conv1d_layout_in_train_and_eval_mode(per_point):
    reference, decoder = reference_and_decoder()
    x = torch.randn(3, 40, 5, requires_grad=True)
    cond = torch.randn(3, 40 if per_point else 1, 4, requires_grad=True)
    for mode in ("train", "eval"):
        getattr(reference, mode)(), getattr(decoder, mode)()
        expected, got = reference(x, cond), decoder(x, cond)
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)
        ref_grads = torch.autograd.grad(expected.square().sum(), (x, cond))
        grads = torch.autograd.grad(got.square().sum(), (x, cond))
        for g, r in zip(grads, ref_grads):
            torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-5)
    # The batch statistics taken in train mode are the same running statistics.
    for (name, buf), (_, ref_buf) in zip(decoder.named_buffers(), reference.named_buffers()):
        torch.testing.assert_close(buf, ref_buf, msg=name)


def test_decoder_gradcheck():
    _, decoder = reference_and_decoder(torch.float64)
    decoder.eval()
    x = torch.randn(2, 6, 5, dtype=torch.float64, requires_grad=True)
    cond = torch.randn(2, 6, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(decoder, (x, cond))


def test_state_dict_round_trip_and_wrong_shapes_fail():
    _, decoder = reference_and_decoder()
    fresh = ConditionalOccupancyDecoder(5, 4, 16, 2)
    fresh.load_state_dict(decoder.state_dict())
    x, cond = torch.randn(1, 9, 5), torch.randn(1, 9, 4)
    torch.testing.assert_close(fresh.eval()(x, cond), decoder.eval()(x, cond))
    with pytest.raises(RuntimeError, match="size mismatch"):
        ConditionalOccupancyDecoder(5, 4, 8, 2).load_state_dict(decoder.state_dict())


def test_adam_state_of_conv1d_weights_resumes_on_linear_weights():
    torch.manual_seed(0)
    conv, linear = nn.Conv1d(4, 3, 1), nn.Linear(4, 3)
    linear.load_state_dict({"weight": conv.weight.detach()[..., 0].clone(), "bias": conv.bias.detach().clone()})
    x = torch.randn(2, 4, 7)

    def step(module, optimizer, out):
        optimizer.zero_grad()
        out.square().sum().backward()
        optimizer.step()

    conv_opt = torch.optim.Adam(conv.parameters(), lr=0.1)
    step(conv, conv_opt, conv(x))  # one step in the old layout, then the checkpoint
    linear.load_state_dict({"weight": conv.weight.detach()[..., 0].clone(), "bias": conv.bias.detach().clone()})
    linear_opt = torch.optim.Adam(linear.parameters(), lr=0.1)
    linear_opt.load_state_dict(copy.deepcopy(conv_opt.state_dict()))  # as read from a file
    reshape_optimizer_state(linear_opt)
    assert linear_opt.state[linear.weight]["exp_avg"].shape == (3, 4)
    step(conv, conv_opt, conv(x))
    step(linear, linear_opt, linear(x.transpose(1, 2)).transpose(1, 2))
    torch.testing.assert_close(linear.weight, conv.weight[..., 0], rtol=1e-5, atol=1e-6)
