"""The watchdog: stop training on the first non-finite loss or gradient, with a debug checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Optional

import torch
from torch import Tensor

from dofnerf.errors import DofnerfError


class NonFiniteError(DofnerfError):
    """Raised by the watchdog on the first non-finite loss or gradient."""


def first_nonfinite(named: Iterable[tuple[str, Tensor]]) -> Optional[str]:
    """Name of the first tensor holding a NaN or an infinity, or None when all are finite.

    Fast path: one sum per tensor and one finiteness test of their total (a NaN or an infinity anywhere
    makes the total non-finite). Only when the total is non-finite are the tensors checked one by one,
    element-wise, so finite values whose sum overflows float range are not reported.
    """
    named = list(named)
    if not named:
        return None
    total = torch.stack([t.detach().sum(dtype=torch.float32) for _, t in named]).sum()
    if bool(torch.isfinite(total)):
        return None
    for name, tensor in named:
        if not bool(torch.isfinite(tensor).all()):
            return name
    return None


def nonfinite_value(loss: Tensor, parts: dict[str, Tensor], named_parameters) -> Optional[str]:
    """What is not finite after a backward pass (``"loss (rgb) = nan"``, ``"gradient of <name>"``), or None."""
    if not torch.isfinite(loss):
        names = [k for k, v in parts.items() if not torch.isfinite(v)]
        return f"loss ({', '.join(names) or 'total'}) = {float(loss)}"
    name = first_nonfinite((n, p.grad) for n, p in named_parameters if p.grad is not None)
    return None if name is None else f"gradient of {name}"


def check_step(module, step: int, loss: Tensor, parts: dict[str, Tensor]) -> None:
    """Raise :class:`NonFiniteError` naming the first non-finite value of this step, after saving a
    debug checkpoint ``<run_dir>/checkpoints/debug-nonfinite-step<N>.ckpt`` when a trainer is attached."""
    bad = nonfinite_value(loss, parts, module.named_parameters())
    if bad is None:
        return
    path = None
    trainer = getattr(module, "_trainer", None)  # None when the module is used without a Trainer
    if trainer is not None and getattr(trainer, "default_root_dir", None):
        path = Path(trainer.default_root_dir) / "checkpoints" / f"debug-nonfinite-step{step}.ckpt"
        try:
            trainer.save_checkpoint(str(path))
        except Exception:  # noqa: BLE001 - the error message below matters more
            path = None
    where = f"; debug checkpoint: {path}" if path else ""
    raise NonFiniteError(f"non-finite value at step {step}: {bad}{where} (set watchdog.enabled=false to disable)")
