"""Composing a config the way the CLI does, and reading a composed one (group choices, plain dicts)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Optional, Sequence

from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ValidationError

from dofnerf.errors import ConfigError
from dofnerf.plugins import register_search_path_plugin

#: The Hydra config tree (inside the package, so that an installed dofnerf carries it).
CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


def compose(overrides: Sequence[str] = (), config_name: str = "train") -> DictConfig:
    """Compose a config the way the CLI does (plugin search path included), for tests and tools.

    ``hydra:`` interpolations (run dir, group choices) are resolved as in a real run. A value of the
    wrong type (``train.lr=abc``) raises ConfigError naming the key (:func:`composition_error_message`).
    """
    register_search_path_plugin()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = hydra_compose(config_name=config_name, overrides=list(overrides), return_hydra_config=True)
    except Exception as exc:  # noqa: BLE001 - only a wrong type becomes a ConfigError; the rest as it was
        message = composition_error_message(exc)
        if message is None:
            raise
        raise ConfigError(message) from None
    finally:
        GlobalHydra.instance().clear()
    HydraConfig.instance().set_config(cfg)
    return cfg


def composition_error_message(exc: BaseException) -> Optional[str]:
    """One line naming the key for a value of the wrong type met while composing (an OmegaConf
    ValidationError behind Hydra's exception), with the override or config file it came from; None
    for any other error (Hydra's own message stays: unknown options list the valid ones).

    ``train.lr=abc`` gives ``train.lr: Value 'abc' of type 'str' could not be converted to Float
    (override train.lr=abc)``.
    """
    cause: Optional[BaseException] = exc
    while cause is not None and not isinstance(cause, ValidationError):
        cause = cause.__cause__ or cause.__context__
    if cause is None:
        return None
    reason = (str(cause).strip().splitlines() or [type(cause).__name__])[0]
    key = getattr(cause, "full_key", None) or "?"
    head = (str(exc).strip().splitlines() or [""])[0]
    override = re.search(r"override (\S+)", head)
    source = re.match(r"In '([^']+)'", head)
    where = f" (override {override.group(1)})" if override else f" (in {source.group(1)}.yaml)" if source else ""
    return f"{key}: {reason}{where}"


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
    """The config as a plain, resolved dict without the ``hydra`` node (and other ``skip`` keys) and
    without top-level keys that are unset (``???``)."""
    out = {}
    for key in cfg:
        if key in skip or OmegaConf.is_missing(cfg, key):
            continue
        node = cfg[key]
        out[key] = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
    return out
