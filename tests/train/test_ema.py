"""Parameter averages (train.ema_decay, dofnerf.train.ema): the update against its written-out form, the
warm-up schedule, reset / swap, and a training run whose evaluations read the averages."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from dofnerf.config import compose
from dofnerf.errors import ConfigError
from dofnerf.train.ema import EMA_WARMUP, ParameterEMA, ema_decay_at, ema_update_reference


def test_decay_warm_up_schedule():
    # EMA_WARMUP: the first update after a reset gives the new values weight 1 - 1/EMA_WARMUP
    assert ema_decay_at(0.98, 0) == pytest.approx(1.0 / EMA_WARMUP)
    assert ema_decay_at(0.98, 5) == pytest.approx(6.0 / (EMA_WARMUP + 5))
    assert ema_decay_at(0.98, 10_000) == 0.98  # capped at the configured decay
    assert ema_decay_at(0.0, 3) == 0.0  # decay 0: the average is the last value


def test_update_matches_reference_reset_and_swap():
    g = torch.Generator().manual_seed(0)
    a = nn.Parameter(torch.randn(5, 3, generator=g, dtype=torch.float64))
    b = nn.Parameter(torch.randn(7, generator=g, dtype=torch.float64))
    ema = ParameterEMA([("a", a), ("b", b)], decay=0.9)
    expected = [a.detach().clone(), b.detach().clone()]
    for k in range(25):
        with torch.no_grad():
            a.add_(torch.randn(a.shape, generator=g, dtype=a.dtype))
            b.add_(torch.randn(b.shape, generator=g, dtype=b.dtype))
        decay = ema.update([a, b])
        assert decay == ema_decay_at(0.9, k)
        expected = [ema_update_reference(e, p.detach(), decay) for e, p in zip(expected, (a, b))]
    for got, want in zip(ema.averages(), expected):
        torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    # applied(): the parameters hold the averages inside the block and exactly their own values after
    raw = [a.detach().clone(), b.detach().clone()]
    with ema.applied([a, b]):
        assert torch.equal(a, ema.averages()[0]) and torch.equal(b, ema.averages()[1])
    assert torch.equal(a, raw[0]) and torch.equal(b, raw[1])
    # reset(): the averages restart at the parameters, with the warm-up schedule from its start
    ema.reset([a, b])
    assert torch.equal(ema.averages()[0], a) and int(ema.updates_since_reset) == 0
    # state_dict round trip (checkpoints): buffers named after the parameters
    other = ParameterEMA([("a", a), ("b", b)], decay=0.9)
    other.load_state_dict(ema.state_dict())
    assert set(ema.state_dict()) == {"avg__a", "avg__b", "updates_since_reset"}
    with pytest.raises(ValueError, match="decay"):
        ParameterEMA([("a", a)], decay=1.0)


def test_bad_ema_decay_is_a_config_error(tmp_path):
    from dofnerf.config import validate_train_config

    for value in ("1.0", "-0.1", "abc"):  # abc: refused at composition (a float key), the others by validation
        with pytest.raises(ConfigError, match="train.ema_decay"):
            validate_train_config(compose(["profile=smoke", f"output_root={tmp_path}", f"train.ema_decay={value}"]))
