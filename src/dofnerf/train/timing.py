"""Timing of training steps: device synchronisation, the scatter cost probe and the timing report.

Every step records its forward, backward and optimiser milliseconds by label (``pretrain``, ``joint``,
``joint_rays``); at a few joint steps the probe times the same step with and without the scatter, so
that metrics.json reports the scatter's cost as a ratio measured within one run.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Optional

import torch
import torch.nn.functional as F
from torch import Tensor

#: Where in the joint phase the scatter cost probe runs (fractions of its length), and how many paired
#: with / without repeats it times at each at most (metrics.json reports the median ratio over all of
#: them; :func:`probe_repeats` gives fewer to a joint phase too short to carry them).
PROBE_FRACTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)
PROBE_REPEATS = 7


def sync(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA), so that wall-clock times measure it; no-op on CPU."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def median(values: list[float]) -> Optional[float]:
    """The median of ``values`` (float64), or None for an empty list."""
    if not values:
        return None
    return float(torch.tensor(values, dtype=torch.float64).median())


def probe_steps(steps: int, pretrain_steps: int) -> set[int]:
    """The global steps at which the scatter cost probe runs (:data:`PROBE_FRACTIONS` of the joint phase)."""
    joint_steps = int(steps) - int(pretrain_steps)
    return {int(pretrain_steps) + int(joint_steps * f) for f in PROBE_FRACTIONS}


def probe_repeats(steps: int, pretrain_steps: int) -> int:
    """Paired repeats of the scatter cost probe at each probe step: :data:`PROBE_REPEATS`, fewer where
    the probe's 2 x repeats x len(:data:`PROBE_FRACTIONS`) extra forward + backward passes would
    outnumber the joint phase's own steps, but always at least one (a 70-step joint phase and longer
    gets all 7; one under 10 steps, such as a 6-step smoke run, still gets 1 pair, and so 10 probe
    passes for fewer steps)."""
    joint_steps = max(0, int(steps) - int(pretrain_steps))
    return max(1, min(PROBE_REPEATS, joint_steps // (2 * len(PROBE_FRACTIONS))))


def probe_scatter_cost(module, batch: dict, target: Tensor,
                       scatter_patch: Callable[..., tuple[dict, bool]], repeats: int = PROBE_REPEATS) -> tuple[float, float]:
    """Median milliseconds of one joint step's forward + backward with and without the scatter.

    Args:
        module: the LightningModule (its backbone, parameters and device).
        batch: the step's patch batch (``rays`` of a P x P patch, ``image_index``).
        target: (P * P, 3) the patch's colours.
        scatter_patch: ``(output, image_index, height, width) -> (colours, ran)``, the module's scatter.
        repeats: paired with / without repeats (:func:`probe_repeats`).
    Returns:
        (with scatter, without scatter), each the median over ``repeats`` paired repeats.
    """
    device = module.device
    rays = batch["rays"].to(device)
    P = int(round(math.sqrt(len(rays))))
    with_ms, without_ms = [], []
    for _ in range(int(repeats)):
        for use_scatter, bucket in ((True, with_ms), (False, without_ms)):
            sync(device)
            t0 = time.perf_counter()
            o = module.backbone(rays, training=True)
            if use_scatter:
                preds, _ = scatter_patch(o, int(batch["image_index"]), P, P)
                preds = {k: v.reshape(-1, 3) for k, v in preds.items()}
            else:
                preds = o.supervised_rgbs()
            loss = sum(F.mse_loss(p, target) for p in preds.values())
            grads = torch.autograd.grad(loss, [p for p in module.parameters() if p.requires_grad], allow_unused=True)
            del grads
            sync(device)
            bucket.append((time.perf_counter() - t0) * 1e3)
    return float(torch.tensor(with_ms).median()), float(torch.tensor(without_ms).median())


def timing_report(timings: dict[str, list[float]]) -> dict:
    """metrics.json's ``timing_ms``: the median of every recorded timing, and the scatter's cost as
    ``scatter_overhead_ratio`` (median probe time with / without the scatter; None without a probe)."""
    out = {name: median(values) for name, values in sorted(timings.items())}
    with_s, without_s = median(timings.get("probe_with_scatter_ms", [])), median(timings.get("probe_without_scatter_ms", []))
    out["scatter_overhead_ratio"] = (with_s / without_s) if with_s and without_s else None
    return out
