"""The one route from a config node to an object: :func:`instantiate`.

Every object built from config goes through it, so that a bad ``_target_`` or a bad keyword becomes
one :class:`~dofnerf.errors.ConfigError` naming the config key, never a traceback.
"""

from __future__ import annotations

from typing import Any

from hydra.errors import InstantiationException
from hydra.utils import instantiate as hydra_instantiate
from omegaconf import DictConfig

from dofnerf.errors import ConfigError


def instantiate(node: Any, key: str, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate(node, **kwargs)`` with errors reported against config ``key``."""
    if node is None or (isinstance(node, DictConfig) and "_target_" not in node):
        raise ConfigError(f"config key '{key}' has no _target_; expected a config with _target_: <class>")
    target = node.get("_target_") if isinstance(node, DictConfig) else node
    try:
        # objects in kwargs (dataclasses, tensors) are passed as they are, not merged into the config
        factory = hydra_instantiate(node, _partial_=True, _convert_="all")
    except InstantiationException as exc:
        cause = exc.__cause__ or exc
        raise ConfigError(f"cannot build '{key}' ({target}): {_one_line(cause)}") from None
    try:
        return factory(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"cannot build '{key}' ({target}): {_one_line(exc)}") from None


def _one_line(exc: BaseException) -> str:
    """An exception's message folded onto one line (Hydra's messages span several)."""
    text = " ".join(part.strip() for part in str(exc).splitlines() if part.strip())
    return text or type(exc).__name__

