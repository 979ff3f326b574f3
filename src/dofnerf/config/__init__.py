"""Configuration: composing, identity (the config hash), validation and the one ``instantiate`` route.

- :mod:`.compose`: :func:`compose` a config the way the CLI does, :func:`group_choice`, :func:`plain_config`;
- :mod:`.identity`: :func:`config_hash`, :func:`hashed_config`, the run folder's name
  (:func:`run_name_suffix`, resolver ``dofnerf.run_suffix``), :func:`config_differences`;
- :mod:`.validate`: :func:`validate_train_config` (every number that cannot work, named by its key);
- :mod:`.instantiate`: :func:`instantiate`, the one route from a config node to an object.

Importing this package registers the ``dofnerf.run_suffix`` resolver (the CLI imports it before Hydra
composes anything).
"""

from dofnerf.config.compose import CONF_DIR, compose, group_choice, plain_config
from dofnerf.config.identity import (
    HASH_EXCLUDED_KEYS,
    HASH_EXCLUDED_NESTED,
    RUN_NAME_HASH_DIGITS,
    RUN_NAME_MAX_OVERRIDES_CHARS,
    RUN_NAME_SILENT_KEYS,
    RUN_SUFFIX_RESOLVER,
    config_differences,
    config_hash,
    describe_differences,
    flatten_config,
    hash_of,
    hashed_config,
    register_resolvers,
    run_name_suffix,
)
from dofnerf.config.instantiate import instantiate
from dofnerf.config.validate import (
    require_choice,
    require_positive_float,
    require_positive_int,
    validate_train_config,
)

__all__ = [
    "CONF_DIR",
    "HASH_EXCLUDED_KEYS",
    "HASH_EXCLUDED_NESTED",
    "RUN_NAME_HASH_DIGITS",
    "RUN_NAME_MAX_OVERRIDES_CHARS",
    "RUN_NAME_SILENT_KEYS",
    "RUN_SUFFIX_RESOLVER",
    "compose",
    "config_differences",
    "config_hash",
    "describe_differences",
    "flatten_config",
    "group_choice",
    "hash_of",
    "hashed_config",
    "instantiate",
    "plain_config",
    "register_resolvers",
    "require_choice",
    "require_positive_float",
    "require_positive_int",
    "run_name_suffix",
    "validate_train_config",
]
