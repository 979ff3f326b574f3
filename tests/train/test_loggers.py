"""The ``logger`` config group: which loggers a run gets, W&B's missing-package message, preview
images in TensorBoard."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

from dofnerf.config import compose
from dofnerf.config.identity import config_hash
from dofnerf.errors import ConfigError
from dofnerf.train.callbacks import log_preview
from dofnerf.train.fit import build_loggers


def test_logger_group_chooses_the_loggers(tmp_path):
    default = compose(["profile=smoke"])
    assert [type(x) for x in build_loggers(default, tmp_path)] == [CSVLogger, TensorBoardLogger]
    assert [type(x) for x in build_loggers(compose(["profile=smoke", "logger=csv"]), tmp_path)] == [CSVLogger]
    # the loggers do not change what a run trains: same config hash
    assert config_hash(compose(["profile=smoke", "logger=csv"])) == config_hash(default)


@pytest.mark.skipif(importlib.util.find_spec("wandb") is not None, reason="wandb is installed here")
def test_wandb_selected_but_missing_is_one_message(tmp_path):
    with pytest.raises(ConfigError, match="logger=wandb: the wandb package is not installed; pip install wandb"):
        build_loggers(compose(["profile=smoke", "logger=wandb"]), tmp_path)


def test_preview_image_reaches_tensorboard(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logger = TensorBoardLogger(str(tmp_path), name="logs", version="tb")
    strip = np.random.default_rng(0).random((8, 24, 3)).astype(np.float32)
    assert log_preview([logger, CSVLogger(str(tmp_path))], strip, 6, "preview/view_000") == 1
    logger.experiment.flush()
    events = EventAccumulator(str(tmp_path / "logs" / "tb"), size_guidance={"images": 0})
    events.Reload()
    assert "preview/view_000" in events.Tags()["images"]
    image = events.Images("preview/view_000")[0]
    assert image.step == 6 and (image.width, image.height) == (24, 8)
