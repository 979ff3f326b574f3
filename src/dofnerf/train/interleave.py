"""Several training runs in one process, their steps interleaved: a cost comparison measured in one run.

Two training runs started one after the other on a shared machine see different machine states (on
2 cores a run's median step time moves by up to a third between processes), far more than the 5% that
separates DoF-NeRF from NeRF. :func:`run_interleaved` runs each job (a whole ``train_run``: set-up,
training, evaluation) in its own thread, but lets exactly one thread work at a time and passes the turn
round robin after every training step (:class:`InterleavedSteps`, a Lightning callback). Step ``k`` of
every run then happens within the same few hundred milliseconds, so a slow spell of the machine falls
on all runs alike, and each run still has all of the process's threads for its own step.

Nothing runs concurrently: a thread works only while it holds the turn, so the global torch generator,
``torch.set_num_threads`` and the model initialisations of one run never interleave with another's.
The time a run waits for its turn is added to the module's ``paused_seconds``, which the curve callback
leaves out of the training time (:class:`dofnerf.train.callbacks.CurveCallback`), as it leaves out the
scatter cost probe; metrics.json's ``wall_seconds`` still counts the waits.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Mapping, Optional, Sequence

import lightning as L


class TurnTaking:
    """Round-robin turns among named participants; exactly one holds the turn at a time.

    The turn starts with the first name. A participant that :meth:`leave` s is skipped from then on
    (a finished or failed run must not make the others wait for it).
    """

    def __init__(self, names: Sequence[str]) -> None:
        if not names or len(set(names)) != len(names):
            raise ValueError(f"turn taking needs distinct participant names, got {list(names)}")
        self._active = list(names)
        self._current: Optional[str] = self._active[0]
        self._condition = threading.Condition()

    @property
    def current(self) -> Optional[str]:
        """Who holds the turn (None once everyone left)."""
        with self._condition:
            return self._current

    def wait(self, name: str) -> float:
        """Block until ``name`` holds the turn; the seconds waited."""
        started = time.perf_counter()
        with self._condition:
            self._condition.wait_for(lambda: self._current == name)
        return time.perf_counter() - started

    def pass_turn(self, name: str) -> None:
        """``name`` (the holder) hands the turn to the next active participant (itself when alone)."""
        with self._condition:
            if self._current != name:
                raise RuntimeError(f"{name!r} passed a turn it does not hold (holder: {self._current!r})")
            self._current = self._next_after(name)
            self._condition.notify_all()

    def leave(self, name: str) -> None:
        """``name`` takes no more turns; if it held the turn, the next participant gets it."""
        with self._condition:
            if name not in self._active:
                return
            if self._current == name:
                following = self._next_after(name)
                self._current = following if following != name else None
            self._active.remove(name)
            self._condition.notify_all()

    def _next_after(self, name: str) -> str:
        position = self._active.index(name)
        return self._active[(position + 1) % len(self._active)]


class InterleavedSteps(L.Callback):
    """After every training step: pass the turn and wait for the next one; the wait goes into the
    module's ``paused_seconds`` (not training time)."""

    def __init__(self, turns: TurnTaking, name: str) -> None:
        self.turns = turns
        self.name = name

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.turns.pass_turn(self.name)
        waited = self.turns.wait(self.name)
        pl_module.paused_seconds = float(getattr(pl_module, "paused_seconds", 0.0)) + waited


#: A job of :func:`run_interleaved`: called with the callbacks its trainer must carry, returns its result.
Job = Callable[[list], object]


def run_interleaved(jobs: Mapping[str, Job]) -> dict[str, object]:
    """Run ``jobs`` (name -> job) in threads with interleaved steps; name -> the job's return value.

    Every job gets ``[InterleavedSteps(...)]`` to add to its trainer's callbacks. The first name starts;
    a job that ends (or fails) leaves the rotation. The first failure is raised after every thread ended.
    """
    names = list(jobs)
    turns = TurnTaking(names)
    results: dict[str, object] = {}
    errors: dict[str, BaseException] = {}

    def work(name: str) -> None:
        try:
            turns.wait(name)
            results[name] = jobs[name]([InterleavedSteps(turns, name)])
        except BaseException as error:  # noqa: BLE001 - re-raised in the calling thread below
            errors[name] = error
        finally:
            turns.leave(name)

    # daemon threads: an interrupted benchmark (Ctrl-C in the calling thread) does not hang on them
    threads = [threading.Thread(target=work, args=(name,), name=f"interleaved-{name}", daemon=True) for name in names]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for name in names:
        if name in errors:
            raise errors[name]
    return results
