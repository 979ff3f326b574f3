"""NeRF's positional (frequency) encoding.

Convention (the released NeRF code, which the paper's NeRF uses): frequencies ``2^0 .. 2^(L-1)``
(``log_sampling``; else evenly spaced between them), features ``sin(2^k x)`` and ``cos(2^k x)``
without a factor pi (the paper writes ``sin(2^k pi p)``; the code omits pi, and NDC inputs lie in
[-1, 1]). Layout along the last axis: ``[x, sin(f_0 x), cos(f_0 x), sin(f_1 x), cos(f_1 x), ...]``,
each block D wide, so that weights trained by the released code would line up.
"""

from __future__ import annotations

import torch
from torch import Tensor


def encoding_dim(dim: int, num_freqs: int, include_input: bool = True) -> int:
    """Width of :func:`positional_encoding`'s output for a D-dimensional input.

    Example: NeRF's 10 frequencies of a 3-D position::

        >>> encoding_dim(3, 10)
        63
    """
    return dim * (int(include_input) + 2 * num_freqs)


def _frequencies(num_freqs: int, log_sampling: bool, like: Tensor) -> Tensor:
    if log_sampling:
        return 2.0 ** torch.arange(num_freqs, dtype=like.dtype, device=like.device)
    return torch.linspace(1.0, 2.0 ** (num_freqs - 1), num_freqs, dtype=like.dtype, device=like.device)


def positional_encoding(
    x: Tensor, num_freqs: int, include_input: bool = True, log_sampling: bool = True
) -> Tensor:
    """Frequency encoding: x (..., D) -> (..., D * (include_input + 2 * num_freqs)) (see module doc).

    Example: one 2-D point, one frequency: ``[x, sin x, cos x]``, each block two wide::

        >>> positional_encoding(torch.tensor([[0.5, -1.0]]), 1)
        tensor([[ 0.5000, -1.0000,  0.4794, -0.8415,  0.8776,  0.5403]])
    """
    if num_freqs < 0:
        raise ValueError(f"num_freqs must be >= 0, got {num_freqs}")
    parts = [x] if include_input else []
    if num_freqs > 0:
        freqs = _frequencies(num_freqs, log_sampling, x)
        scaled = x[..., None, :] * freqs[:, None]  # (..., L, D)
        enc = torch.stack([torch.sin(scaled), torch.cos(scaled)], dim=-2)  # (..., L, 2, D)
        parts.append(enc.flatten(-3))
    if not parts:
        return x[..., :0]
    return torch.cat(parts, dim=-1) if len(parts) > 1 else parts[0]


def positional_encoding_reference(
    x: Tensor, num_freqs: int, include_input: bool = True, log_sampling: bool = True
) -> Tensor:
    """Slow reference of :func:`positional_encoding`: NeRF's embedder loop, one function at a time."""
    fns = [lambda v: v] if include_input else []
    if log_sampling:
        freqs = [2.0**k for k in range(num_freqs)]
    else:
        freqs = torch.linspace(1.0, 2.0 ** (num_freqs - 1), num_freqs, dtype=torch.float64).tolist()
    for f in freqs:
        fns.append(lambda v, f=f: torch.sin(v * f))
        fns.append(lambda v, f=f: torch.cos(v * f))
    if not fns:
        return x[..., :0]
    return torch.cat([fn(x) for fn in fns], dim=-1)
