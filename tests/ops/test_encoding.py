"""Positional encoding against NeRF's embedder loop."""

import math

import pytest
import torch

from dofnerf.ops.encoding import encoding_dim, positional_encoding, positional_encoding_reference


@pytest.mark.parametrize("include_input", [True, False])
@pytest.mark.parametrize("log_sampling", [True, False])
@pytest.mark.parametrize("num_freqs", [0, 1, 4, 10])
def test_matches_reference(include_input, log_sampling, num_freqs):
    x = torch.rand(5, 7, 3, dtype=torch.float64) * 2 - 1
    out = positional_encoding(x, num_freqs, include_input, log_sampling)
    ref = positional_encoding_reference(x, num_freqs, include_input, log_sampling)
    assert out.shape == (5, 7, encoding_dim(3, num_freqs, include_input))
    torch.testing.assert_close(out, ref)


def test_nerf_dims_and_convention():
    assert encoding_dim(3, 10) == 63 and encoding_dim(3, 4) == 27
    x = torch.tensor([[0.5, -0.25, 1.0]], dtype=torch.float64)
    out = positional_encoding(x, 3)
    # [x, sin(x), cos(x), sin(2x), cos(2x), sin(4x), cos(4x)] without a factor pi.
    k = 2  # third frequency, 2^2 = 4
    torch.testing.assert_close(out[0, 3 + 6 * k : 6 + 6 * k], torch.sin(4 * x[0]))
    torch.testing.assert_close(out[0, 6 + 6 * k : 9 + 6 * k], torch.cos(4 * x[0]))
    assert float(out[0, 3]) == pytest.approx(math.sin(0.5))


def test_gradients_and_dtype():
    x = torch.rand(4, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v: positional_encoding(v, 3), (x,))
    assert positional_encoding(torch.rand(2, 3), 2).dtype == torch.float32
