"""Composing a config the way the CLI does, and reading a composed one (group choices, plain dicts)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from dofnerf.plugins import register_search_path_plugin

#: The Hydra config tree (inside the package, so that an installed dofnerf carries it).
CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


def compose(overrides: Sequence[str] = (), config_name: str = "train") -> DictConfig:
    """Compose a config the way the CLI does (plugin search path included), for tests and tools.

    ``hydra:`` interpolations (run dir, group choices) are resolved as in a real run.
    """
    register_search_path_plugin()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = hydra_compose(config_name=config_name, overrides=list(overrides), return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)
    GlobalHydra.instance().clear()
    return cfg


def group_choice(cfg: DictConfig, group: str, default: str = "?") -> str:
    """The option chosen for config group ``group`` (from Hydra's runtime choices)."""
    try:
        choices = cfg.hydra.runtime.choices
    except Exception:  # noqa: BLE001 - not composed through Hydra
        try:
            choices = HydraConfig.get().runtime.choices
        except Exception:  # noqa: BLE001
            return default
    return str(choices.get(group, default))


def plain_config(cfg: DictConfig, *, skip: Sequence[str] = ("hydra",)) -> dict:
    """The config as a plain, resolved dict without the ``hydra`` node (and other ``skip`` keys)."""
    out = {}
    for key in cfg:
        if key in skip:
            continue
        node = cfg[key]
        out[key] = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
    return out
