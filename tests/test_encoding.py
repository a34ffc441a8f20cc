"""One positional encoding: the engine's, used by the grad networks (jets), the sampling
network and the NeRF baseline (plain tensors) — bit-identical to the two it replaced."""

import math

import torch

from autoint_cli.engine import Jet, PositionalEncoding, positional_encoding
from autoint_cli.render.sampling import encode


def old_sampling_encode(x, bands):  # render/sampling.encode before the merge
    freqs = 2.0 ** torch.arange(bands, device=x.device, dtype=x.dtype)
    scaled = (x.unsqueeze(-2) * freqs[:, None]).flatten(-2)
    return torch.cat([x, torch.sin(scaled), torch.cos(scaled)], -1)


def test_ray_encoding_is_bit_identical_to_the_old_one():
    for dtype in (torch.float32, torch.float64):
        x = torch.randn(7, 5, 3, dtype=dtype) * 3
        assert torch.equal(encode(x, 5), old_sampling_encode(x, 5))
        assert encode(x, 0).shape == (7, 5, 3)


def test_block_primal_equals_the_plain_encoding():
    x = torch.randn(11, 3)
    for normalize in (True, False):
        for include_input in (True, False):
            block = PositionalEncoding(3, 4, normalize=normalize, include_input=include_input)
            plain = positional_encoding(x, 4, normalize=normalize, include_input=include_input)
            assert torch.equal(block(Jet.constant(x)).primal, plain)
            assert plain.shape[-1] == block.out_features


def test_known_values_and_layouts():
    x = torch.tensor([[0.25, -1.0]], dtype=torch.float64)
    nerf = positional_encoding(x, 2)  # [x, sin x, cos x, sin 2x / 2, cos 2x / 2]
    want = [0.25, -1.0]
    for k in range(2):
        f = 2.0**k
        want += [math.sin(f * v) / f for v in (0.25, -1.0)] + [
            math.cos(f * v) / f for v in (0.25, -1.0)
        ]
    assert torch.allclose(nerf, torch.tensor([want], dtype=torch.float64), atol=1e-15)
    grouped = positional_encoding(x, 2, normalize=False, interleave=False)
    sines = [math.sin(f * v) for f in (1.0, 2.0) for v in (0.25, -1.0)]
    cosines = [math.cos(f * v) for f in (1.0, 2.0) for v in (0.25, -1.0)]
    expected = torch.tensor([[0.25, -1.0, *sines, *cosines]], dtype=torch.float64)
    assert torch.allclose(grouped, expected, atol=1e-15)
