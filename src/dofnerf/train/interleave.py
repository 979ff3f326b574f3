"""Several training runs in one process, their steps interleaved: a cost comparison measured in one run.

Two training runs started one after the other on a shared machine see different machine states (on
2 cores a run's median step time moves by up to a third between processes), far more than the 5% that
separates DoF-NeRF from NeRF. :func:`run_interleaved` runs each job (a whole ``train_run``: set-up,
training, evaluation) as a coroutine of the calling thread (a greenlet) and passes the turn round robin
after every training step (:class:`InterleavedSteps`, a Lightning callback). Step ``k`` of every run
then happens within the same few hundred milliseconds, so a slow spell of the machine falls on all runs
alike.

One operating-system thread runs everything, so there is one OpenMP team for all runs, with all of the
process's threads for each step. (Python threads taking turns would give every run its own team, and a
team that has just finished a step keeps spinning for a while on the cores the next run's step needs;
making the teams passive instead slows the many small operations of the grid backbone.) Nothing runs
concurrently: the global torch generator, ``torch.set_num_threads`` and one run's model initialisation
never interleave with another's. The state torch keeps per thread and a run may hold across a step is
its gradient mode: every job starts with the caller's, and a run's own is saved when it gives up the
turn and restored when it gets the turn back.

The time a run waits for its turn is added to the module's ``paused_seconds``, which the curve callback
leaves out of the training time (:class:`dofnerf.train.callbacks.CurveCallback`), as it leaves out the
scatter cost probe; metrics.json's ``wall_seconds`` still counts the waits.
"""

from __future__ import annotations

import time
from typing import Callable, Mapping

import lightning as L
import torch

try:
    from greenlet import getcurrent, greenlet
except ImportError:  # pragma: no cover - greenlet is in the test and bench extras
    greenlet = None


def _require_greenlet() -> None:
    if greenlet is None:
        raise RuntimeError("interleaved runs need the greenlet package: pip install greenlet "
                           "(or pip install -e '.[bench]')")


def yield_turn() -> float:
    """From inside a job of :func:`run_interleaved`: give the turn to the next job; returns the seconds
    until this job has the turn again. The gradient mode is restored on return."""
    _require_greenlet()
    scheduler = getcurrent().parent
    if scheduler is None:
        raise RuntimeError("yield_turn() called outside a job of run_interleaved()")
    grad_enabled = torch.is_grad_enabled()
    started = time.perf_counter()
    scheduler.switch()
    waited = time.perf_counter() - started
    torch.set_grad_enabled(grad_enabled)
    return waited


class InterleavedSteps(L.Callback):
    """After every training step: pass the turn and wait for the next one; the wait goes into the
    module's ``paused_seconds`` (not training time)."""

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        waited = yield_turn()
        pl_module.paused_seconds = float(getattr(pl_module, "paused_seconds", 0.0)) + waited


#: A job of :func:`run_interleaved`: called with the callbacks its trainer must carry, returns its result.
Job = Callable[[list], object]


def run_interleaved(jobs: Mapping[str, Job]) -> dict[str, object]:
    """Run ``jobs`` (name -> job) with interleaved steps; name -> the job's return value.

    Every job gets ``[InterleavedSteps()]`` to add to its trainer's callbacks. The jobs take turns in
    the order given; a job that ends (or fails) leaves the rotation, and the first failure is raised
    once every other job has ended. An interrupt (Ctrl-C) stops them all.
    """
    _require_greenlet()
    results: dict[str, object] = {}
    errors: dict[str, Exception] = {}
    grad_enabled = torch.is_grad_enabled()  # every job starts with the caller's gradient mode

    def body(name: str):
        def work() -> None:
            torch.set_grad_enabled(grad_enabled)
            try:
                results[name] = jobs[name]([InterleavedSteps()])
            except Exception as error:  # noqa: BLE001 - re-raised by run_interleaved once the others end
                errors[name] = error
        return work

    coroutines = {name: greenlet(body(name)) for name in jobs}
    active = list(jobs)
    while active:
        for name in list(active):
            coroutines[name].switch()  # runs the job's next step (or its set-up, or its end)
            if coroutines[name].dead:
                active.remove(name)
    torch.set_grad_enabled(grad_enabled)
    for name in jobs:
        if name in errors:
            raise errors[name]
    return results
