"""An exponential moving average (EMA) of the backbone's parameters, used for every evaluation.

``train.ema_decay: d`` (null: off) keeps, next to the trained parameters ``p``, averages
``a <- a + (1 - d_k) (p - a)`` updated after every optimiser step, and every evaluation (speed-vs-error
curve, final test views, ``dofnerf-eval`` / ``dofnerf-render`` of a saved run) reads the averages.
Polyak averaging removes the step-to-step noise that a high learning rate leaves in the weights, which
is what a grid backbone trained for a few hundred steps at grid learning rates carries: on the built-in
default scene the averaged grid is about 0.1 dB better from step 500 of a ``grid_cpu`` run on, over
three seeds (docs/backbones.md).

``d_k = min(d, (1 + k) / (EMA_WARMUP + k))`` with ``k`` the updates since the last reset: a young
average follows the parameters closely instead of remembering their initial values. A backbone whose
``on_train_step`` returns True has changed its parameters outside the optimiser (the grid's
coarse-to-fine upsampling rewrites the full-resolution planes); the averages then restart from the new
values, since an average across the change would mix two parameterisations.

The averages are buffers of the LightningModule (``parameter_ema.*`` in the checkpoint), so a resumed
run continues them and a loaded run evaluates with them.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator, Sequence

import torch
from torch import Tensor, nn

#: The warm-up constant of the decay schedule ``min(d, (1 + k) / (EMA_WARMUP + k))``: after a reset
#: the first update gives the new parameters weight 1 - 1/10, so an average is never dominated by the
#: values it was reset to.
EMA_WARMUP = 10.0


def ema_decay_at(decay: float, updates_since_reset: int) -> float:
    """The decay of the next update: ``min(decay, (1 + k) / (EMA_WARMUP + k))``."""
    k = float(updates_since_reset)
    return min(float(decay), (1.0 + k) / (EMA_WARMUP + k))


def ema_update_reference(average: Tensor, value: Tensor, decay: float) -> Tensor:
    """One EMA update, written out: ``decay * average + (1 - decay) * value``."""
    return decay * average + (1.0 - decay) * value


def _buffer_name(parameter_name: str) -> str:
    return "avg__" + parameter_name.replace(".", "__")


class ParameterEMA(nn.Module):
    """Averages of a fixed list of parameters (buffers ``avg__<name>``).

    Args:
        named_parameters: (name, parameter) pairs to average; the averages start at their values.
        decay: the EMA decay d in [0, 1).
    """

    def __init__(self, named_parameters: Sequence[tuple[str, nn.Parameter]], decay: float) -> None:
        super().__init__()
        if not 0.0 <= float(decay) < 1.0:
            raise ValueError(f"EMA decay must be in [0, 1), got {decay}")
        self.decay = float(decay)
        self.names = [name for name, _ in named_parameters]
        for name, param in named_parameters:
            self.register_buffer(_buffer_name(name), param.detach().clone())
        self.register_buffer("updates_since_reset", torch.zeros((), dtype=torch.int64))

    def averages(self) -> list[Tensor]:
        return [getattr(self, _buffer_name(name)) for name in self.names]

    @torch.no_grad()
    def update(self, params: Sequence[Tensor]) -> float:
        """Move the averages towards ``params`` (same order as at construction); returns the decay used."""
        decay = ema_decay_at(self.decay, int(self.updates_since_reset))
        torch._foreach_lerp_(self.averages(), [p.detach() for p in params], 1.0 - decay)
        self.updates_since_reset += 1
        return decay

    @torch.no_grad()
    def reset(self, params: Sequence[Tensor]) -> None:
        """Restart the averages at ``params``."""
        torch._foreach_copy_(self.averages(), [p.detach() for p in params])
        self.updates_since_reset.zero_()

    @torch.no_grad()
    def copy_to(self, params: Sequence[Tensor]) -> None:
        """Overwrite ``params`` with the averages."""
        torch._foreach_copy_([p.data for p in params], self.averages())

    @contextmanager
    def applied(self, params: Sequence[Tensor]) -> Iterator[None]:
        """Within the block ``params`` hold the averages; afterwards their own values again (exactly)."""
        with torch.no_grad():
            saved = [p.detach().clone() for p in params]
            self.copy_to(params)
        try:
            yield
        finally:
            with torch.no_grad():
                torch._foreach_copy_([p.data for p in params], saved)
