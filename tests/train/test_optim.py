"""The optimiser's learning rates per step (train/optim.py): the joint phase's rate and its warm-up."""

from __future__ import annotations

import pytest
import torch

from dofnerf.api import Backbone
from dofnerf.config.schema import TrainConfig
from dofnerf.dof.lens import LensParams
from dofnerf.train.optim import LENS_GROUP, build_optimizer, set_learning_rates


class TwoGroups(Backbone):
    """The least a backbone needs for the optimiser: two named parameter groups, one with its own rate."""

    def __init__(self):
        super().__init__()
        self.a = torch.nn.Parameter(torch.zeros(2))
        self.b = torch.nn.Parameter(torch.zeros(3))

    def param_groups(self):
        return {"a": [self.a], "b": [self.b]}

    def default_lrs(self):
        return {"b": 1e-2}


def rates_by_step(train: TrainConfig, steps, *, dof=True, patch_step=True):
    lens = LensParams(4, learn_aperture=True, learn_focus=True)
    optimizers = build_optimizer(TwoGroups(), lens, train, lens_lr=0.05, lens_optimizer="lazy_adam")
    return [set_learning_rates(optimizers, s, train, dof=dof, patch_step=patch_step) for s in steps]


def test_the_joint_rate_ramps_from_the_switch_in_every_field_group():
    """joint_lr / lr scales every backbone group (each keeps its own ratio); the warm-up multiplies it
    by (j + 1) / W at joint step j; the decay runs on the global step; the lens rate never changes."""
    train = TrainConfig(steps=100, pretrain_steps=10, lr=5e-3, joint_lr=5e-4, joint_warmup_steps=4,
                        lr_decay_steps=100, lr_decay_factor=0.1)
    before, first, third, after = rates_by_step(train, [9, 10, 12, 40])
    decay = lambda step: 0.1 ** (step / 100)
    assert before["a"] == pytest.approx(5e-3 * decay(9)) and before["b"] == pytest.approx(1e-2 * decay(9))
    assert first["a"] == pytest.approx(5e-4 * 0.25 * decay(10)) and first["b"] == pytest.approx(1e-3 * 0.25 * decay(10))
    assert third["a"] == pytest.approx(5e-4 * 0.75 * decay(12))
    assert after["a"] == pytest.approx(5e-4 * decay(40)) and after["b"] == pytest.approx(1e-3 * decay(40))
    assert {r[LENS_GROUP] for r in (before, first, third, after)} == {0.05}


def test_no_warmup_for_the_baseline_or_when_off():
    train = TrainConfig(steps=100, pretrain_steps=10, lr=5e-3, joint_lr=None, joint_warmup_steps=0,
                        lr_decay_steps=100, lr_decay_factor=0.1)
    (off,) = rates_by_step(train, [10])
    assert off["a"] == pytest.approx(5e-3 * 0.1 ** 0.1)
    ramped = TrainConfig(steps=100, pretrain_steps=10, lr=5e-3, joint_lr=None, joint_warmup_steps=50,
                         lr_decay_steps=100, lr_decay_factor=0.1)
    (baseline,) = rates_by_step(ramped, [10], dof=False)  # the baseline never enters the joint phase
    assert baseline["a"] == pytest.approx(5e-3 * 0.1 ** 0.1)


def test_a_joint_step_on_rays_keeps_the_pretraining_rate():
    """A joint step on random rays of the in-focus images (patch_step=False) has the pretraining's
    batch, so it keeps train.lr: neither joint_lr nor the warm-up applies."""
    train = TrainConfig(steps=100, pretrain_steps=10, lr=5e-3, joint_lr=5e-4, joint_warmup_steps=4,
                        lr_decay_steps=100, lr_decay_factor=0.1)
    rays, patch = rates_by_step(train, [11], patch_step=False)[0], rates_by_step(train, [11])[0]
    assert rays["a"] == pytest.approx(5e-3 * 0.1 ** 0.11) and rays["b"] == pytest.approx(1e-2 * 0.1 ** 0.11)
    assert patch["a"] == pytest.approx(5e-4 * 0.5 * 0.1 ** 0.11)
