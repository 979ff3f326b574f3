"""Sample positions along rays: stratified (coarse) and inverse-CDF hierarchical (fine) sampling.

Pure functions; N rays, S samples. Randomness comes from ``generator`` when given, else from torch's
global RNG (seeded by Lightning). Each fast function has a slow reference beside it for the tests.
"""

from __future__ import annotations

import torch
from torch import Tensor

#: Smallest ray bound used by ``lindisp`` (sampling linearly in 1/t): it guards 1/near at near = 0
#: (NDC rays start at t = 0), which would give inf and then 0 * inf = NaN. Bounds below it are
#: raised to it, so the first samples sit at about this t instead of at 0.
LINDISP_MIN_BOUND = 1e-6

#: Added to every weight before normalising it into a PDF (as NeRF does). It guards all-zero weights
#: (a ray through empty space): 0 / 0 in the PDF. With it, all-zero weights give a uniform PDF over
#: the bins, and every bin keeps a little mass so fine samples never collapse onto one bin.
PDF_WEIGHT_EPS = 1e-5

#: Smallest CDF step that the inverse-CDF interpolation divides by. Where one weight dominates, the
#: float32 CDF is flat (equal values) over the other bins even after PDF_WEIGHT_EPS (1e-5 / 1e8 is
#: below float32's resolution at 1), and (u - cdf_lo) / (cdf_hi - cdf_lo) would be 0 / 0. Steps
#: below it are treated as flat: the sample goes to the bin's lower edge. Any positive step is safe
#: (the fraction is clamped to [0, 1]), so the threshold only needs to catch exact zeros and
#: denormals; unlike NeRF's 1e-5 it leaves samples in nearly-empty bins spread across the bin.
CDF_MIN_STEP = 1e-10


def midpoints(t: Tensor) -> Tensor:
    """Midpoints of consecutive samples: (N, S) -> (N, S - 1).

    Example::

        >>> midpoints(torch.tensor([[0.0, 1.0, 3.0]]))
        tensor([[0.5000, 2.0000]])
    """
    return 0.5 * (t[..., 1:] + t[..., :-1])


def stratified_t(
    near: Tensor,
    far: Tensor,
    num_samples: int,
    *,
    perturb: bool,
    generator: torch.Generator | None = None,
    lindisp: bool = False,
) -> Tensor:
    """Sorted sample positions in [near, far]: near (N,), far (N,) -> t (N, num_samples).

    Evenly spaced in t (or in 1/t with ``lindisp``), endpoints included, as NeRF. With ``perturb``
    each sample is drawn uniformly in its stratum (between the midpoints around it; the first and
    last strata are half-width and end at near / far), so the result stays sorted and inside
    [near, far]. Without it the result is deterministic.

    Example (one ray on [0, 1], unperturbed)::

        >>> stratified_t(torch.tensor([0.0]), torch.tensor([1.0]), 5, perturb=False)
        tensor([[0.0000, 0.2500, 0.5000, 0.7500, 1.0000]])
    """
    if near.dim() != 1 or near.shape != far.shape:
        raise ValueError(f"near and far must both be (N,), got {tuple(near.shape)}, {tuple(far.shape)}")
    if num_samples < 1:
        raise ValueError(f"num_samples must be >= 1, got {num_samples}")
    u = torch.linspace(0.0, 1.0, num_samples, dtype=near.dtype, device=near.device)
    if lindisp:
        inv_near = 1.0 / near.clamp(min=LINDISP_MIN_BOUND)
        inv_far = 1.0 / far.clamp(min=LINDISP_MIN_BOUND)
        t = 1.0 / (inv_near[:, None] * (1.0 - u) + inv_far[:, None] * u)
    else:
        t = near[:, None] * (1.0 - u) + far[:, None] * u
    if perturb and num_samples > 1:
        mids = midpoints(t)
        upper = torch.cat([mids, t[:, -1:]], dim=-1)
        lower = torch.cat([t[:, :1], mids], dim=-1)
        r = torch.rand(t.shape, dtype=t.dtype, device=t.device, generator=generator)
        t = lower + (upper - lower) * r
    return t


def sample_pdf(
    bins: Tensor,
    weights: Tensor,
    num_samples: int,
    *,
    deterministic: bool,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Inverse-CDF sampling of a piecewise-constant PDF: bins (N, B+1), weights (N, B) -> (N, num_samples).

    Bin i spans ``[bins[:, i], bins[:, i+1]]`` and has probability proportional to
    ``weights[:, i] + PDF_WEIGHT_EPS``. ``deterministic`` uses u = linspace(0, 1, num_samples)
    (NeRF's eval setting), else u ~ U[0, 1). The result is sorted when ``deterministic`` (not
    otherwise), lies in [bins[:, 0], bins[:, -1]] and carries no gradient to ``weights`` in a useful
    sense: callers detach it, as NeRF does. All-zero weights give uniform samples.

    Example: all the weight on the second of two bins [0, 1], [1, 2]::

        >>> sample_pdf(torch.tensor([[0.0, 1.0, 2.0]]), torch.tensor([[0.0, 1.0]]), 3, deterministic=True)
        tensor([[0.0000, 1.5000, 2.0000]])
    """
    if bins.dim() != 2 or weights.dim() != 2 or bins.shape[0] != weights.shape[0]:
        raise ValueError(f"bins (N, B+1) and weights (N, B) expected, got {tuple(bins.shape)}, {tuple(weights.shape)}")
    if bins.shape[1] != weights.shape[1] + 1:
        raise ValueError(f"bins must have one more column than weights: {tuple(bins.shape)}, {tuple(weights.shape)}")
    if num_samples < 1:
        raise ValueError(f"num_samples must be >= 1, got {num_samples}")
    n, b = weights.shape
    weights = weights.clamp(min=0.0) + PDF_WEIGHT_EPS
    pdf = weights / weights.sum(dim=-1, keepdim=True)
    cdf = torch.cumsum(pdf, dim=-1)
    cdf = torch.cat([torch.zeros_like(cdf[:, :1]), cdf], dim=-1)  # (N, B+1), cdf[:, 0] = 0
    if deterministic:
        u = torch.linspace(0.0, 1.0, num_samples, dtype=bins.dtype, device=bins.device).expand(n, num_samples)
    else:
        u = torch.rand((n, num_samples), dtype=bins.dtype, device=bins.device, generator=generator)
    u = u.contiguous()
    idx = torch.searchsorted(cdf.contiguous(), u, right=True)
    lo = (idx - 1).clamp(min=0, max=b)
    hi = idx.clamp(max=b)
    cdf_lo = torch.gather(cdf, 1, lo)
    cdf_hi = torch.gather(cdf, 1, hi)
    bins_lo = torch.gather(bins, 1, lo)
    bins_hi = torch.gather(bins, 1, hi)
    step = cdf_hi - cdf_lo
    flat = step < CDF_MIN_STEP
    frac = torch.where(flat, torch.zeros_like(u), (u - cdf_lo) / torch.where(flat, torch.ones_like(step), step))
    frac = frac.clamp(0.0, 1.0)
    return bins_lo + frac * (bins_hi - bins_lo)


def sample_pdf_reference(bins: Tensor, weights: Tensor, u: Tensor) -> Tensor:
    """Slow reference of :func:`sample_pdf` for given u (N, K): a per-ray, per-sample Python loop."""
    out = torch.empty_like(u)
    for r in range(weights.shape[0]):
        w = [float(x) + PDF_WEIGHT_EPS for x in weights[r].clamp(min=0.0)]
        total = sum(w)
        cdf = [0.0]
        for x in w:
            cdf.append(cdf[-1] + x / total)
        for k in range(u.shape[1]):
            uk = float(u[r, k])
            i = 0  # the bin with cdf[i] <= u < cdf[i + 1]; the last bin for u >= cdf[-1]
            while i < len(w) - 1 and cdf[i + 1] <= uk:
                i += 1
            step = cdf[i + 1] - cdf[i]
            frac = min(max((uk - cdf[i]) / step, 0.0), 1.0)
            out[r, k] = float(bins[r, i]) + frac * float(bins[r, i + 1] - bins[r, i])
    return out
