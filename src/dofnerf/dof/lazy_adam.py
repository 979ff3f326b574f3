"""Adam for the lens parameters, updating only the entries that got a gradient this step.

Each image's focus (and, with one K per image, its aperture) gets a gradient only on the joint steps
that draw one of its patches: one step in N for N training images. Plain Adam keeps moving such an
entry on the steps in between with its decaying first moment (the momentum of one gradient adds up
to the gradient itself over the next steps), while its second moment, updated with zeros on N - 1 of
every N steps, settles at about g^2 / N instead of g^2: one gradient of an image moves its value by
about ``lr * sqrt(N)`` (4.6 lr for 21 training images; more in the first draws, before the second
moment has built up), so a weakly determined focus random-walks several times faster than
``lens.lr`` says. :class:`LazyAdam` updates the moments, the step count and the value of an entry
only where its gradient is non-zero (the dense form of ``torch.optim.SparseAdam``'s rule), so an image's
lens moves by about ``lr`` per patch of it, and an entry that every step touches (a lens group's shared
K) follows plain Adam exactly
(:func:`lazy_adam_step_reference` and the tests check both).

Two paths, the same rule: a lens parameter has one entry per image or lens group (tens of entries), on
which some twenty tensor operations cost more than the arithmetic (about 0.2 ms a parameter on the CPU,
1-2% of a small training step); parameters of at most :data:`SCALAR_PATH_MAX_ENTRIES` entries on the CPU
are updated entry by entry in Python floats (one read and one write per tensor), larger ones or CUDA
tensors with tensor operations.
"""

from __future__ import annotations

import math
from typing import Iterable

import torch
from torch import Tensor


def lazy_adam_step_reference(param: Tensor, grad: Tensor, exp_avg: Tensor, exp_avg_sq: Tensor, steps: Tensor, *,
                             lr: float, beta1: float, beta2: float, eps: float) -> None:
    """One lazy Adam step, element by element in plain Python (slow reference; tensors changed in place).

    Args:
        param, grad, exp_avg, exp_avg_sq: (...) the value, its gradient and Adam's two moments.
        steps: (...) float, how many updates each entry has had.
    """
    flat = [t.view(-1) for t in (param, grad, exp_avg, exp_avg_sq, steps)]
    p, g, m, v, n = flat
    for i in range(p.numel()):
        if float(g[i]) == 0.0:
            continue
        n[i] += 1
        m[i] = beta1 * m[i] + (1 - beta1) * g[i]
        v[i] = beta2 * v[i] + (1 - beta2) * g[i] * g[i]
        m_hat = m[i] / (1 - beta1 ** float(n[i]))
        v_hat = v[i] / (1 - beta2 ** float(n[i]))
        p[i] -= lr * m_hat / (v_hat.sqrt() + eps)


SCALAR_PATH_MAX_ENTRIES = 256
"""Largest CPU parameter (entries) that :class:`LazyAdam` updates in Python floats; larger ones, and CUDA
parameters (where a read to the host waits for the device), take the tensor path."""


def _scalar_step(param: Tensor, grad: Tensor, state: dict, *, lr: float, beta1: float, beta2: float,
                 eps: float) -> None:
    """The lazy rule on a small CPU parameter, entry by entry in float64 Python arithmetic (rounded to
    the tensors' dtype when written back)."""
    g = grad.reshape(-1).tolist()
    touched = [i for i, value in enumerate(g) if value != 0.0]
    if not touched:
        return
    tensors = (param.data, state["step"], state["exp_avg"], state["exp_avg_sq"])
    p, n, m, v = (t.reshape(-1).tolist() for t in tensors)
    for i in touched:
        n[i] += 1.0
        m[i] = beta1 * m[i] + (1 - beta1) * g[i]
        v[i] = beta2 * v[i] + (1 - beta2) * g[i] * g[i]
        m_hat = m[i] / (1 - beta1 ** n[i])
        v_hat = v[i] / (1 - beta2 ** n[i])
        p[i] -= lr * m_hat / (math.sqrt(v_hat) + eps)
    for t, values in zip(tensors, (p, n, m, v)):
        t.copy_(torch.tensor(values, dtype=t.dtype).reshape(t.shape))


class LazyAdam(torch.optim.Optimizer):
    """Adam that leaves entries with a zero gradient untouched (value, moments and step count).

    Args:
        params: parameters or parameter groups (as for ``torch.optim.Adam``).
        lr, betas, eps: Adam's settings.
    """

    def __init__(self, params: Iterable, lr: float = 1e-3, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        if lr < 0 or eps < 0 or not (0.0 <= betas[0] < 1.0 and 0.0 <= betas[1] < 1.0):
            raise ValueError(f"LazyAdam: invalid settings lr={lr}, betas={betas}, eps={eps}")
        super().__init__(params, dict(lr=lr, betas=betas, eps=eps))

    @torch.no_grad()
    def step(self, closure=None):
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            for param in group["params"]:
                if param.grad is None:
                    continue
                grad = param.grad
                state = self.state[param]
                if not state:
                    state["step"] = torch.zeros_like(param)
                    state["exp_avg"] = torch.zeros_like(param)
                    state["exp_avg_sq"] = torch.zeros_like(param)
                if param.device.type == "cpu" and param.numel() <= SCALAR_PATH_MAX_ENTRIES:
                    _scalar_step(param, grad, state, lr=group["lr"], beta1=beta1, beta2=beta2, eps=group["eps"])
                    continue
                touched = grad != 0
                if not bool(touched.any()):
                    continue
                steps, m, v = state["step"], state["exp_avg"], state["exp_avg_sq"]
                steps.add_(touched.to(steps.dtype))
                m.copy_(torch.where(touched, beta1 * m + (1 - beta1) * grad, m))
                v.copy_(torch.where(touched, beta2 * v + (1 - beta2) * grad * grad, v))
                count = steps.clamp_min(1.0)
                m_hat = m / (1 - beta1**count)
                v_hat = v / (1 - beta2**count)
                update = group["lr"] * m_hat / (v_hat.sqrt() + group["eps"])
                param.sub_(torch.where(touched, update, torch.zeros_like(update)))
        return loss
