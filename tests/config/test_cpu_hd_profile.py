"""profile=cpu_hd: the built-in scene at 504x378 on 2 CPU cores, composed and validated per backbone."""

from __future__ import annotations

import pytest

from dofnerf.config import compose, validate_train_config


@pytest.mark.parametrize("backbone", ["grid", "nerf"])
def test_cpu_hd_composes_and_validates(backbone):
    cfg = compose([f"backbone={backbone}", "method=dof", "profile=cpu_hd"])
    validate_train_config(cfg)
    assert cfg.hydra.runtime.choices.profile == "cpu_hd"
    assert (cfg.data.kind, cfg.data.width, cfg.data.height, cfg.data.num_views) == ("builtin", 504, 378, 24)
    assert cfg.train.patch_size == 96 and cfg.train.patch_size <= min(cfg.data.width, cfg.data.height)
    assert cfg.train.pretrain_steps < cfg.train.steps


def test_cpu_hd_grid_schedule_extends_grid_cpu():
    """The grid keeps grid_cpu's rates and averages (ema) with its own, longer schedule; NeRF keeps the
    cpu sizes."""
    hd = compose(["backbone=grid", "method=dof", "profile=cpu_hd"])
    cpu = compose(["backbone=grid", "method=dof", "profile=cpu"])
    assert hd.train.ema_decay == cpu.train.ema_decay and hd.train.batch_rays == cpu.train.batch_rays
    assert hd.train.steps > cpu.train.steps and hd.train.lr_decay_steps == hd.train.steps
    assert hd.backbone.resolutions == cpu.backbone.resolutions
    nerf_hd = compose(["backbone=nerf", "method=dof", "profile=cpu_hd"])
    nerf_cpu = compose(["backbone=nerf", "method=dof", "profile=cpu"])
    assert (nerf_hd.backbone.depth, nerf_hd.backbone.width) == (nerf_cpu.backbone.depth, nerf_cpu.backbone.width)


def test_cpu_hd_command_line_wins():
    cfg = compose(["backbone=grid", "method=dof", "profile=cpu_hd", "data.width=640", "data.height=480",
                   "train.steps=100", "train.pretrain_steps=50"])
    validate_train_config(cfg)
    assert (cfg.data.width, cfg.data.height, cfg.train.steps) == (640, 480, 100)
