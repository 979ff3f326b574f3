"""Configuration: composing, identity (the config hash), validation and the one ``instantiate`` route.

- :mod:`.compose`: :func:`compose` a config the way the CLI does, :func:`group_choice`, :func:`plain_config`;
- :mod:`.identity`: :func:`config_hash`, :func:`hashed_config`, the run folder's name
  (:func:`run_name_suffix`, resolver ``dofnerf.run_suffix``), :func:`config_differences`;
- :mod:`.validate`: :func:`validate_train_config` (every number that cannot work, named by its key);
- :mod:`.instantiate`: :func:`instantiate`, the one route from a config node to an object;
- :mod:`.schema`: the typed schemas (one dataclass per group; defaults, types and documentation of
  every key), registered in Hydra's ConfigStore by :mod:`.store`;
- :mod:`.help`: ``--help``'s list of keys with their documentation.

Importing this package registers the schemas and the ``dofnerf.run_suffix`` and ``dofnerf.config_help``
resolvers (the CLI imports it before Hydra composes anything, also in launcher workers).
"""

from dofnerf.config.compose import CONF_DIR, compose, composition_error_message, group_choice, plain_config
from dofnerf.config.help import config_help, field_docs, register_help_resolver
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
from dofnerf.config.schema import ModuleConfig, module_config
from dofnerf.config.store import register_schemas
from dofnerf.config.validate import (
    require_choice,
    require_positive_float,
    require_positive_int,
    validate_train_config,
)

register_schemas()
register_help_resolver()

__all__ = [
    "CONF_DIR",
    "HASH_EXCLUDED_KEYS",
    "HASH_EXCLUDED_NESTED",
    "RUN_NAME_HASH_DIGITS",
    "RUN_NAME_MAX_OVERRIDES_CHARS",
    "RUN_NAME_SILENT_KEYS",
    "RUN_SUFFIX_RESOLVER",
    "ModuleConfig",
    "compose",
    "composition_error_message",
    "config_help",
    "config_differences",
    "config_hash",
    "describe_differences",
    "field_docs",
    "flatten_config",
    "group_choice",
    "hash_of",
    "hashed_config",
    "instantiate",
    "module_config",
    "plain_config",
    "register_help_resolver",
    "register_resolvers",
    "register_schemas",
    "require_choice",
    "require_positive_float",
    "require_positive_int",
    "run_name_suffix",
    "validate_train_config",
]
