"""The differentiable scatter of DoF-NeRF (Algorithm 1), written as an exact, deterministic gather.

Algorithm 1 (the paper's supplement): every source pixel i with radius r_i = |S_i| visits
the square window of half-width ``floor(r_i) + 1`` around itself (targets outside the image are
dropped) and adds the weight

    w_ij = (0.5 + 0.5 tanh(4 (r_i k_ij - l_ij))) / (r_i^2 + 0.2)

to W_j and ``w_ij C_i^gamma`` to I_j; the output is ``(I / W)^(1/gamma)``. l_ij is the Euclidean
distance in pixels, k_ij = 1 for the round aperture and the Eq. 9 factor
(:func:`dofnerf.ops.optics.polygon_aperture_factor`) for a polygonal one; k multiplies r inside the tanh
only, the 1/(r^2 + 0.2) normaliser keeps the plain r.

The weight depends only on the source's radius and the offset o = target - source, so the same sums are
a *gather over offsets*: target p receives, for every o in [-R, R]^2 with R = floor(max r) + 1 of the
call, the source q = p - o iff o lies in q's own window (max(|o_x|, |o_y|) <= floor(r_q) + 1, i.e.
r_q >= max(|o_x|, |o_y|) - 1). That mask makes the gather equal to the per-source-window loop, for
pixels whose windows differ too. No atomics: every output is summed in a fixed order, so two runs give
identical bits (CPU and CUDA).

Backends (:data:`SCATTER_BACKENDS`): for CPU tensors :func:`scatter_defocus` runs the compiled kernel of
:mod:`dofnerf.ops.scatter_native` when it is built (the same sums, source by source over each source's
own window, with the gamma power and root in the same call); otherwise, and on CUDA, the torch
implementation below. Both keep the guards listed under Numerics: the argument checks are this module's,
shared, and the kernel's power and root take this module's floors (``ROOT_MIN_RADIANCE``,
``_root_floor``) as arguments.

Torch implementation (:func:`scatter_defocus`): offsets that share the same weight function of r (the 8
symmetric copies of (|dx|, |dy|) for the round kernel; offsets with equal l and k for the polygon) form
one *class*. Per chunk of classes the weight maps are computed at once over the source pixels, as
``sigmoid(8 (r k - l)) / (r^2 + 0.2)`` (equal to the tanh form; 1 + tanh(z) loses digits in float32 for
z << 0, sigmoid does not), and each class map is shift-added to the targets for every offset of the class
through views of one padded accumulator (one ``torch._foreach_add_`` call on CPU: a C++ loop of in-place
adds in list order; a plain loop on CUDA, where foreach may run pairs concurrently). A custom autograd
Function with an analytic backward (a mirrored gather of the incoming gradient per class) keeps only the
inputs, plus the weight maps when all classes fit in one chunk; work buffers are bounded by
:data:`CHUNK_ELEMENTS`, never (B, H, W, (2R+1)^2, C). :func:`scatter_defocus_simple` is the
plain-autograd, offset-by-offset version of the same gather with the literal window test (slow path,
used by tests as a second reference).

Numerics (every guard is a named constant below, with a test):

- the normaliser W never vanishes: every pixel receives itself (o = 0) with weight >= 0.5 / (r^2 + 0.2);
- ``x^(1/gamma)`` has an infinite slope at x = 0 (radiance exactly 0): the normalised value is clamped
  at :data:`ROOT_MIN_RADIANCE`\\ ``^gamma`` before the root (see there);
- window edge (r at or within 1e-6 of an integer): the half-width floor(r) + 1 jumps from n to n + 1 when
  r reaches the integer n; the newly included ring has l >= n + 1 = r + 1, so each of its pixels gets
  at most 0.5 (1 + tanh(-4)) / (r^2 + 0.2) ~ 3.4e-4 / (r^2 + 0.2) from the source, 6.7e-4 of what the
  source gives its own pixel (diagonal ring pixels far less). So the output is continuous up to that
  small step, and the gradient (piecewise smooth; the mask is piecewise constant) stays finite. The op
  and the reference take the same floor of the same value, so they agree at and next to integers;
- ``K = 0`` is not an identity: with all radii 0 each pixel still takes (4 e^-8 + 4 e^-(8 sqrt 2)) / 0.5
  ~ 0.28% of its value from its 8 neighbours (see :func:`zero_radius_leak`); callers skip the scatter
  for all-in-focus renders;
- r = |S| has a kink at S = 0; its gradient there is taken as 0 (torch's sign(0) convention);
- |S| above :data:`MAX_DEFOCUS_RADIUS` raises (float32 overflow of r^2 otherwise).
"""

from __future__ import annotations

import functools
import math
import numbers
import os

import torch
from torch import Tensor

from dofnerf.errors import ConfigError

from .optics import polygon_aperture_factor

__all__ = [
    "scatter_defocus",
    "scatter_defocus_simple",
    "scatter_reach",
    "zero_radius_leak",
    "SOFT_EDGE_SLOPE",
    "RADIUS_SQ_OFFSET",
    "ROOT_MIN_RADIANCE",
    "MAX_DEFOCUS_RADIUS",
    "CHUNK_ELEMENTS",
    "SCATTER_BACKENDS",
    "backend_setting",
    "resolve_backend",
]

SOFT_EDGE_SLOPE = 4.0
"""The 4 in tanh(4 (r k - l)): sharpness of the soft CoC edge, in 1/pixels (paper constant)."""

RADIUS_SQ_OFFSET = 0.2
"""The 0.2 in 1/(r^2 + 0.2): keeps the per-source normaliser finite at r = 0 (paper constant)."""

ROOT_MIN_RADIANCE = 1e-5
"""Floor, in output radiance units, of the gamma root (and of the gamma power when gamma < 1).

Guards: ``x^(1/gamma)`` for gamma > 1 has an infinite derivative at x = 0, reached when every pixel in a
window is exactly black (x is the weighted mean of C^gamma). The normalised value x is clamped at
``max(ROOT_MIN_RADIANCE^gamma, tiny(dtype))`` before the root, so the output is never below ~1e-5 (far
under one 8-bit level, 1/255 ~ 3.9e-3) and the gradient is finite: 0 below the floor, at most
``ROOT_MIN_RADIANCE^(1-gamma) / gamma`` just above it. Chosen in *output* units rather than as a fixed
epsilon on x so the bias it adds is the same (<= 1e-5) for every gamma (a fixed 1e-10 on x would floor
gamma = 4 outputs at 3.2e-3). Not applied when gamma == 1 (no root). For gamma < 1 the power C^gamma
itself has an infinite slope at C = 0, so radiance is clamped at this floor before the power there.
"""


MAX_DEFOCUS_RADIUS = 1e6
"""Largest accepted |defocus| in pixels. Guards 1/(r^2 + 0.2): in float32, r^2 overflows near 1.8e19 and
the weights underflow long before (r ~ 1e18 gives 1e-36), which would make the normaliser 0 and the
output NaN. No image is a million pixels wide, so a larger radius is a bug upstream (a runaway K) and
raises ValueError instead of being silently clamped."""


def _root_floor(gamma: float, dtype: torch.dtype) -> float:
    """The clamp on the normalised value x before x^(1/gamma) (see :data:`ROOT_MIN_RADIANCE`)."""
    return max(ROOT_MIN_RADIANCE**gamma, torch.finfo(dtype).tiny)


def zero_radius_leak() -> float:
    """Fraction of a pixel's output that comes from its neighbours when every radius is 0 (~0.28%).

    With r = 0 the window is 3x3: self weight 0.5, axis neighbours 0.5 (1 + tanh(-4)), diagonal ones
    0.5 (1 + tanh(-4 sqrt 2)) (all over 0.2). So ``scatter_defocus`` with K = 0 is a slight blur, not
    the identity; skip the scatter where an image is meant to be in focus.
    """
    self_w = 0.5
    axis = 0.5 * (1.0 + math.tanh(-SOFT_EDGE_SLOPE))
    diag = 0.5 * (1.0 + math.tanh(-SOFT_EDGE_SLOPE * math.sqrt(2.0)))
    return (4 * axis + 4 * diag) / (self_w + 4 * axis + 4 * diag)


# ----------------------------------------------------------------------------------------------------
# argument checks


def _check_inputs(radiance, defocus, gamma, blades, rotation) -> float:
    """ValueError naming the argument for a wrong type, shape, dtype, device, value or setting; else
    the largest |defocus| (pixels), which sets the call's reach."""
    if not isinstance(radiance, Tensor):
        raise ValueError(f"radiance must be a torch.Tensor, got {type(radiance).__name__}")
    if not isinstance(defocus, Tensor):
        raise ValueError(f"defocus must be a torch.Tensor, got {type(defocus).__name__}")
    if radiance.ndim != 4:
        raise ValueError(f"radiance must have shape (B, H, W, C), got {tuple(radiance.shape)}")
    if defocus.ndim != 3 or tuple(defocus.shape) != tuple(radiance.shape[:3]):
        raise ValueError(
            f"defocus must have shape (B, H, W) = {tuple(radiance.shape[:3])} matching radiance, "
            f"got {tuple(defocus.shape)}"
        )
    if radiance.numel() == 0:
        raise ValueError(f"radiance must be non-empty, got shape {tuple(radiance.shape)}")
    for name, t in (("radiance", radiance), ("defocus", defocus)):
        if t.dtype not in (torch.float32, torch.float64):
            raise ValueError(f"{name} must be float32 or float64, got {t.dtype}")
    if radiance.dtype != defocus.dtype:
        raise ValueError(f"defocus dtype {defocus.dtype} differs from radiance dtype {radiance.dtype}")
    if radiance.device != defocus.device:
        raise ValueError(f"defocus is on {defocus.device} but radiance is on {radiance.device}")
    if isinstance(gamma, bool) or not isinstance(gamma, numbers.Real) or not math.isfinite(gamma) or gamma <= 0:
        raise ValueError(f"gamma must be a finite real number > 0, got {gamma!r}")
    if blades is not None and (isinstance(blades, bool) or not isinstance(blades, numbers.Integral) or blades < 3):
        raise ValueError(f"blades must be None or an integer >= 3, got {blades!r}")
    if isinstance(rotation, bool) or not isinstance(rotation, numbers.Real) or not math.isfinite(rotation):
        raise ValueError(f"rotation must be a finite real number (radians), got {rotation!r}")
    # one reduction per tensor (about 20 us instead of 0.3 ms for four passes on a lens-search batch):
    # NaN propagates through amax / aminmax, and an inf shows as an infinite extreme
    max_radius = float(defocus.detach().abs().amax())
    if not math.isfinite(max_radius):
        raise ValueError("defocus contains NaN or inf")
    if max_radius > MAX_DEFOCUS_RADIUS:
        raise ValueError(f"defocus has |radius| > MAX_DEFOCUS_RADIUS = {MAX_DEFOCUS_RADIUS:g} pixels")
    low, high = (float(v) for v in torch.aminmax(radiance.detach()))
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError("radiance contains NaN or inf")
    if low < 0:
        raise ValueError("radiance must be >= 0 (C^gamma of a negative value is undefined)")
    return max_radius


def scatter_reach(defocus: Tensor) -> int:
    """Window half-width R = floor(max |defocus|) + 1 that a call on ``defocus`` loops over (pixels).

    All radii 0 give R = 1 (a 3x3 gather). The op further clips the offsets to what fits in the image
    (|dy| <= H - 1, |dx| <= W - 1), so radii larger than the image cost no more than the image.

    Example::

        >>> scatter_reach(torch.tensor([[[0.0, 1.5], [-2.2, 0.3]]]))
        3
    """
    if defocus.numel() == 0:
        return 1
    return int(torch.floor(defocus.detach().abs().max()).item()) + 1


# ----------------------------------------------------------------------------------------------------
# offset plan


@functools.lru_cache(maxsize=256)
def _offset_plan(reach_y: int, reach_x: int, blades: int | None, rotation: float):
    """Offsets (dy, dx) with |dy| <= reach_y, |dx| <= reach_x, grouped by their weight function.

    Returns a tuple of classes ``(k, l, ring, offsets)``: k the aperture factor (1.0 round), l the
    distance, ring = max(|dx|, |dy|) (the source needs floor(r) + 1 >= ring), offsets a tuple of (dy, dx).
    Offsets of one class share the weight w(r) exactly (same k and l as float64 values). The order is
    fixed, so the summation order and hence the result bits are too.
    """
    classes: dict[tuple, list[tuple[int, int]]] = {}
    for dy in range(-reach_y, reach_y + 1):
        for dx in range(-reach_x, reach_x + 1):
            if blades is None:
                k = 1.0
            else:
                k = float(
                    polygon_aperture_factor(
                        torch.tensor(float(dx), dtype=torch.float64),
                        torch.tensor(float(dy), dtype=torch.float64),
                        blades,
                        rotation,
                    )
                )
            a, b = sorted((abs(dx), abs(dy)))
            classes.setdefault((b, a, k), []).append((dy, dx))
    plan = []
    for (b, a, k), offsets in sorted(classes.items()):
        plan.append((k, math.hypot(a, b), b, tuple(offsets)))
    return tuple(plan)


def _slices(dy: int, dx: int, H: int, W: int):
    """Target and source slices for offset (dy, dx) = target - source, clipped to the image."""
    ty = slice(max(0, dy), H + min(0, dy))
    tx = slice(max(0, dx), W + min(0, dx))
    sy = slice(max(0, -dy), H + min(0, -dy))
    sx = slice(max(0, -dx), W + min(0, -dx))
    return ty, tx, sy, sx


CHUNK_ELEMENTS = 1 << 22
"""Memory bound of the fast path: at most this many elements per (classes, B, H, W, C+1) work buffer
(16 MiB in float32). Offset classes are processed in chunks that fit; a chunk holds at least one class."""


def _class_weights(r: Tensor, inv: Tensor, k: Tensor, l: Tensor, lower: Tensor, with_grad: bool):
    """Weights w (and dw/dr) of a chunk of offset classes on the source map r, masked to r's window.

    r, inv: (B, H, W); k, l, lower: (G, 1, 1, 1) per class (aperture factor, distance, and the smallest
    radius whose window reaches the class: ring - 1, since floor(r) + 1 >= ring <=> r >= ring - 1 for
    the integer ring). Returns (G, B, H, W) tensors:
    w = (0.5 + 0.5 T) inv with T = tanh(4 (r k - l)), inv = 1/(r^2 + 0.2), evaluated as
    sigmoid(8 (r k - l)) inv (the same function; 1 + tanh(z) cancels catastrophically in float32 for
    z << 0, e.g. a 1e-4 relative error at the r = 0 neighbours, sigmoid does not);
    dw/dr = 2 k (1 - T^2) inv - (1 + T) r inv^2 = 8 k s (1 - s) inv - 2 s r inv^2, s the sigmoid.
    """
    z = torch.addcmul(l * (-2.0 * SOFT_EDGE_SLOPE), r, k * (2.0 * SOFT_EDGE_SLOPE))
    s = torch.sigmoid(z)
    inside = r >= lower
    w = s * inv
    w.mul_(inside)
    dw = None
    if with_grad:
        one_minus_s = torch.sigmoid(z.neg_())
        dw = one_minus_s.mul_(k * (2.0 * SOFT_EDGE_SLOPE)).sub_(r * inv * 2.0)
        dw.mul_(w).mul_(inside)
    return w, dw


def _offset_views(padded: Tensor, H: int, W: int) -> list[Tensor]:
    """All (B, H, W, C1) windows of a (B, H + 2 Ry, W + 2 Rx, C1) buffer, row-major in (dy, dx).

    View number (dy + Ry) (2 Rx + 1) + (dx + Rx) is ``padded[:, Ry + dy : Ry + dy + H, Rx + dx : ...]``:
    the targets of the sources q (unpadded coordinates) under offset (dy, dx). Built in C++ by unfold
    and unbind (no copies, no per-view python indexing).
    """
    v = padded.unfold(1, H, 1).unfold(2, W, 1).permute(1, 2, 0, 4, 5, 3)
    return [t for row in v.unbind(0) for t in row.unbind(0)]


_FOREACH_DEVICES = ("cpu",)
"""Device types whose ``torch._foreach_add_`` is a sequential C++ loop (safe for overlapping targets)."""


def _add_pairs(dst: list[Tensor], src: list[Tensor]) -> None:
    """dst[i] += src[i] in list order (destinations overlap, so strictly sequential)."""
    if not dst:
        return
    if dst[0].device.type in _FOREACH_DEVICES:
        # CPU foreach is a C++ loop of in-place adds in list order (same result as the loop below).
        torch._foreach_add_(dst, src)
    else:
        # CUDA foreach may run all pairs concurrently; overlapping destinations need the plain loop.
        for d, s_ in zip(dst, src):
            d.add_(s_)


def _plan_tensors(plan, reach_x: int, like: Tensor):
    """Per-class constants as (n, 1, 1, 1) tensors and, per class, the flat view indices of its offsets."""
    shape = (len(plan), 1, 1, 1)
    k = torch.tensor([c[0] for c in plan], dtype=like.dtype, device=like.device).reshape(shape)
    l = torch.tensor([c[1] for c in plan], dtype=like.dtype, device=like.device).reshape(shape)
    lower = torch.tensor([c[2] - 1 for c in plan], dtype=like.dtype, device=like.device).reshape(shape)
    ry = max(abs(o[0]) for c in plan for o in c[3])
    view_index = [[(dy + ry) * (2 * reach_x + 1) + (dx + reach_x) for dy, dx in c[3]] for c in plan]
    return k, l, lower, view_index


@functools.lru_cache(maxsize=256)
def _plan_constants(reach_y: int, reach_x: int, blades: int | None, rotation: float, dtype: torch.dtype,
                    device: torch.device):
    """The offset plan of a reach and aperture with its per-class tensors (:func:`_plan_tensors`) on
    ``device``: built once per (reach, aperture, dtype, device), since every training step's scatter
    asks for the same few (about 0.2 ms of small-tensor construction a call otherwise). The tensors
    are only read."""
    plan = _offset_plan(reach_y, reach_x, blades, rotation)
    return (plan, *_plan_tensors(plan, reach_x, torch.empty(0, dtype=dtype, device=device)))


def _chunks(n_classes: int, per_class: int):
    step = max(1, CHUNK_ELEMENTS // max(1, per_class))
    return [(a, min(n_classes, a + step)) for a in range(0, n_classes, step)]


class _ScatterAccumulate(torch.autograd.Function):
    """(linear (B,H,W,C), r (B,H,W)) -> (B,H,W,C+1): [sum_i w_ij C_i, sum_i w_ij] per target j.

    Backward: with g the incoming (B,H,W,C+1) gradient and G_c[q] = sum over the offsets o of class c of
    g[q + o] (what source q's targets send back), dL/dC_q = sum_c w_c[q] G_c[q, :C] and
    dL/dr_q = sum_c dw_c[q] (G_c[q, :C] . C_q + G_c[q, C]). When all classes fit in one chunk (small
    patches, the training case) the forward keeps w and dw ((classes, B, H, W), bounded by
    CHUNK_ELEMENTS); otherwise the backward recomputes them chunk by chunk.
    """

    @staticmethod
    def forward(ctx, linear: Tensor, r: Tensor, aperture: tuple, reach_y: int, reach_x: int):
        B, H, W, C = linear.shape
        C1 = C + 1
        plan, k, l, lower, view_index = _plan_constants(reach_y, reach_x, *aperture, linear.dtype, linear.device)
        inv = 1.0 / (r * r + RADIUS_SQ_OFFSET)
        # [C, 1] per source: one multiplication by a class's weights gives both sums' terms
        lin1 = torch.cat([linear, torch.ones_like(r).unsqueeze(-1)], dim=-1)
        acc_p = torch.zeros((B, H + 2 * reach_y, W + 2 * reach_x, C1), dtype=linear.dtype, device=linear.device)
        targets = _offset_views(acc_p, H, W)
        chunks = _chunks(len(plan), B * H * W * C1)
        keep = len(chunks) == 1 and (ctx.needs_input_grad[0] or ctx.needs_input_grad[1])
        kept = None
        for a, b in chunks:
            w, dw = _class_weights(r, inv, k[a:b], l[a:b], lower[a:b], with_grad=keep and ctx.needs_input_grad[1])
            if keep:
                kept = (w, dw)
            src = torch.mul(lin1, w.unsqueeze(-1))  # (classes, B, H, W, C1)
            src_views = src.unbind(0)
            dst, srcs = [], []
            for c in range(a, b):
                for vi in view_index[c]:
                    dst.append(targets[vi])
                    srcs.append(src_views[c - a])
            _add_pairs(dst, srcs)
            del src, src_views, dst, srcs
        del lin1
        ctx.save_for_backward(linear, r)
        ctx.kept = kept
        ctx.plan = (aperture, reach_y, reach_x)
        return acc_p[:, reach_y : reach_y + H, reach_x : reach_x + W].contiguous()

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_acc: Tensor):
        linear, r = ctx.saved_tensors
        aperture, reach_y, reach_x = ctx.plan
        kept, ctx.kept = ctx.kept, None
        B, H, W, C = linear.shape
        C1 = C + 1
        need_lin, need_r = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        plan, k, l, lower, view_index = _plan_constants(reach_y, reach_x, *aperture, linear.dtype, linear.device)
        inv = 1.0 / (r * r + RADIUS_SQ_OFFSET) if kept is None else None
        g_p = torch.zeros((B, H + 2 * reach_y, W + 2 * reach_x, C1), dtype=linear.dtype, device=linear.device)
        g_p[:, reach_y : reach_y + H, reach_x : reach_x + W] = grad_acc
        g_views = _offset_views(g_p, H, W)
        grad_lin = torch.zeros_like(linear) if need_lin else None
        grad_r = torch.zeros_like(r) if need_r else None
        lin1 = torch.cat([linear, torch.ones_like(r).unsqueeze(-1)], dim=-1) if need_r else None
        for a, b in _chunks(len(plan), B * H * W * C1):
            # gsum[c, q] = sum over the class's offsets o of grad_acc[q + o] (the targets of source q)
            gsum = torch.zeros((b - a, B, H, W, C1), dtype=linear.dtype, device=linear.device)
            gsum_views = gsum.unbind(0)
            dst, srcs = [], []
            for c in range(a, b):
                for vi in view_index[c]:
                    dst.append(gsum_views[c - a])
                    srcs.append(g_views[vi])
            _add_pairs(dst, srcs)
            del dst, srcs, gsum_views
            if kept is not None:
                w, dw = kept
            else:
                w, dw = _class_weights(r, inv, k[a:b], l[a:b], lower[a:b], with_grad=need_r)
            if need_lin:
                grad_lin.add_((gsum[..., :C] * w.unsqueeze(-1)).sum(0))
            if need_r:
                # sum_c dw_c (G_c . [C, 1]) computed as [C, 1] . (sum_c dw_c G_c)
                t = (gsum.mul_(dw.unsqueeze(-1))).sum(0)
                grad_r.add_((t * lin1).sum(-1))
        return grad_lin, grad_r, None, None, None


def _to_linear(radiance: Tensor, gamma: float) -> Tensor:
    """C^gamma (gamma < 1: radiance clamped at ROOT_MIN_RADIANCE first, see there)."""
    if gamma == 1:
        return radiance
    if gamma < 1:
        return radiance.clamp_min(ROOT_MIN_RADIANCE) ** gamma
    return radiance**gamma


def _from_linear(num: Tensor, den: Tensor, gamma: float) -> Tensor:
    """(num / den)^(1/gamma) with the root guard of ROOT_MIN_RADIANCE (none for gamma == 1)."""
    x = num / den
    if gamma == 1:
        return x
    return x.clamp_min(_root_floor(gamma, x.dtype)) ** (1.0 / gamma)


def _plan_for(defocus: Tensor, max_radius: float, blades, rotation):
    """(aperture key (blades, rotation), reach_y, reach_x) of a call whose largest |defocus| is
    ``max_radius``: the reach of :func:`scatter_reach`, clipped to the image."""
    _, H, W = defocus.shape
    reach = int(math.floor(max_radius)) + 1
    ry, rx = min(reach, H - 1), min(reach, W - 1)
    return (None if blades is None else int(blades), float(rotation)), ry, rx


SCATTER_BACKENDS = ("auto", "native", "torch")
"""Implementations :func:`scatter_defocus` can run: ``native`` the compiled CPU kernel
(:mod:`dofnerf.ops.scatter_native`), ``torch`` the tensor-operation path of this module (any device),
``auto`` the kernel for CPU tensors when it is built, else torch. The default comes from the environment
variable ``DOFNERF_SCATTER`` (unset: ``auto``)."""


def backend_setting() -> str:
    """The ``DOFNERF_SCATTER`` setting (``auto`` when unset), checked: a ConfigError naming the variable
    for an unknown name. Training calls it at start, so a typo fails before any step, not at the
    switch to the joint phase."""
    value = os.environ.get("DOFNERF_SCATTER", "auto") or "auto"
    if value not in SCATTER_BACKENDS:
        raise ConfigError(f"DOFNERF_SCATTER must be one of {', '.join(SCATTER_BACKENDS)}, got {value!r}")
    return value


def resolve_backend(backend: str | None, device: torch.device, channels: int) -> str:
    """``native`` or ``torch`` for a call on ``device`` with ``channels`` channels (see
    :data:`SCATTER_BACKENDS`). For the ``backend`` argument: ValueError for an unknown name,
    RuntimeError when ``native`` is asked for and cannot run (a CUDA tensor, too many channels, no
    compiler: the message says which). For ``DOFNERF_SCATTER`` (a user's setting) both are a
    :class:`~dofnerf.errors.ConfigError` naming the variable, which the command-line tools print as one
    line."""
    from . import scatter_native

    source = "backend"
    if backend is None:
        backend, source = backend_setting(), "DOFNERF_SCATTER"
    elif backend not in SCATTER_BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(SCATTER_BACKENDS)}, got {backend!r}")
    if backend == "torch":
        return "torch"
    problem = None
    if device.type != "cpu":
        problem = f"the compiled scatter runs on the CPU only, the tensors are on {device}"
    elif channels > scatter_native.NATIVE_MAX_CHANNELS:
        problem = f"the compiled scatter takes at most {scatter_native.NATIVE_MAX_CHANNELS} channels, got {channels}"
    elif not scatter_native.native_available():
        problem = scatter_native.native_status()
    if problem is None:
        return "native"
    if backend == "native":
        message = f"{source}=native: {problem}"
        raise ConfigError(message) if source == "DOFNERF_SCATTER" else RuntimeError(message)
    return "torch"


def scatter_defocus(
    radiance: Tensor,
    defocus: Tensor,
    *,
    gamma: float,
    blades: int | None = None,
    rotation: float = 0.0,
    backend: str | None = None,
) -> Tensor:
    """Scatter radiance by a signed per-pixel defocus radius (DoF-NeRF Algorithm 1, exact).

    Args:
        radiance: (B, H, W, C) float32/float64, >= 0 (concentrated radiance, channels last).
        defocus: (B, H, W) same dtype and device, signed CoC radius S in pixels (r = |S|).
        gamma: > 0, the gamma of the linearisation C^gamma (released trainer 2, render helpers 4).
        blades: None for the round aperture, or n >= 3 for the regular n-gon of Eq. 9.
        rotation: polygon rotation phi in radians (vertices at atan2(dy, dx) = -phi + 2 pi j / n).
        backend: ``auto``, ``native`` or ``torch`` (:data:`SCATTER_BACKENDS`); None reads
            ``DOFNERF_SCATTER`` (default ``auto``: the compiled kernel for CPU tensors when built).

    Returns:
        (B, H, W, C), differentiable w.r.t. ``radiance`` and ``defocus`` (both backends). Deterministic
        for a given backend; the two backends agree to float rounding.

    Cost (torch backend): one pass per offset in [-R, R]^2, R = ``scatter_reach(defocus)`` clipped to the
    image; all radii 0 gives 9 offsets. The native backend visits each source's own window only. Memory: O(B H W C), independent of R. Raises ValueError naming the argument for
    wrong shapes, dtypes, devices, NaN/inf, negative radiance, gamma <= 0 or blades < 3.

    Example: one bright pixel blurred with radius 1.5 everywhere spreads into a 5 x 5 disc (gamma 1
    keeps the total light; the weights of Algorithm 1 taper off past the radius)::

        >>> radiance = torch.zeros(1, 5, 5, 3)
        >>> radiance[0, 2, 2] = 1.0
        >>> out = scatter_defocus(radiance, torch.full((1, 5, 5), 1.5), gamma=1.0)
        >>> out.shape
        torch.Size([1, 5, 5, 3])
        >>> out[0, 2, :, 0]
        tensor([0.0034, 0.1282, 0.1302, 0.1282, 0.0034])
        >>> bool(torch.allclose(out[0, :, 2, 0], out[0, 2, :, 0]))  # round aperture: symmetric
        True
    """
    max_radius = _check_inputs(radiance, defocus, gamma, blades, rotation)
    gamma = float(gamma)
    aperture, reach_y, reach_x = _plan_for(defocus, max_radius, blades, rotation)
    C = radiance.shape[-1]
    if resolve_backend(backend, radiance.device, C) == "native":
        from .scatter_native import native_scatter_defocus

        return native_scatter_defocus(radiance, defocus, gamma, aperture, reach_y, reach_x)
    linear = _to_linear(radiance, gamma)
    acc = _ScatterAccumulate.apply(linear, defocus.abs(), aperture, reach_y, reach_x)
    return _from_linear(acc[..., :C], acc[..., C:], gamma)


def scatter_defocus_simple(
    radiance: Tensor,
    defocus: Tensor,
    *,
    gamma: float,
    blades: int | None = None,
    rotation: float = 0.0,
) -> Tensor:
    """Same result as :func:`scatter_defocus`: plain autograd, one offset at a time, no classes.

    The slow-but-simple gather: for each offset o in [-R, R]^2 the shifted sources are weighted with the
    literal window test ``floor(r) + 1 >= max(|o|)`` and added out of place. Memory grows with the
    autograd graph (O(R^2 B H W)); meant for tests and small inputs.
    """
    _check_inputs(radiance, defocus, gamma, blades, rotation)
    gamma = float(gamma)
    B, H, W, C = radiance.shape
    reach = scatter_reach(defocus)
    ry, rx = min(reach, H - 1), min(reach, W - 1)
    linear = _to_linear(radiance, gamma)
    r = defocus.abs()
    half_width = torch.floor(r) + 1
    num = torch.zeros_like(linear)
    den = torch.zeros_like(r)
    for dy in range(-ry, ry + 1):
        for dx in range(-rx, rx + 1):
            ty, tx, sy, sx = _slices(dy, dx, H, W)
            r_s = r[:, sy, sx]
            inside = half_width[:, sy, sx] >= max(abs(dx), abs(dy))
            k = 1.0 if blades is None else float(polygon_aperture_factor(float(dx), float(dy), int(blades), float(rotation)))
            l = math.hypot(dx, dy)
            w = (0.5 + 0.5 * torch.tanh(SOFT_EDGE_SLOPE * (r_s * k - l))) / (r_s * r_s + RADIUS_SQ_OFFSET)
            w = torch.where(inside, w, torch.zeros_like(w))
            pad = (tx.start, W - tx.stop, ty.start, H - ty.stop)
            den = den + torch.nn.functional.pad(w, pad)
            contrib = (w.unsqueeze(-1) * linear[:, sy, sx]).permute(0, 3, 1, 2)
            num = num + torch.nn.functional.pad(contrib, pad).permute(0, 2, 3, 1)
    return _from_linear(num, den.unsqueeze(-1), gamma)
