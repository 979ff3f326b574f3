"""``--help`` of the Hydra apps: every key of the composed config with its value and its documentation.

The documentation of a key is the string literal under its field in the schema (``dofnerf.config.schema``,
a backbone's ``config.py``): :func:`field_docs` reads it from the source. The apps' help template
(``conf/hydra/help/dofnerf.yaml``) calls the ``dofnerf.config_help`` resolver, so that
``dofnerf-train backbone=grid --help`` lists the keys of that composition.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import textwrap
from typing import Any, Iterator, Optional

from omegaconf import DictConfig, OmegaConf

#: The resolver that the help template calls: ``${dofnerf.config_help:}``.
HELP_RESOLVER = "dofnerf.config_help"
#: Widest ``key=value`` column of the key list (longer ones push their documentation to the right).
KEY_COLUMN = 44
#: Longest value shown (characters); longer ones are cut with ``...``.
VALUE_CHARS = 36
#: Top-level keys the key list leaves out (Hydra's own node).
HIDDEN_KEYS = ("hydra",)


@functools.lru_cache(maxsize=None)
def field_docs(schema: type) -> dict[str, str]:
    """``{field name: its documentation}`` of a dataclass and its bases (a subclass's wins).

    The documentation of a field is the string literal right below it in the class body (the
    convention of nerfstudio's configs and of Sphinx's autodoc); whitespace is folded.
    """
    docs: dict[str, str] = {}
    for cls in reversed(schema.__mro__):
        if not dataclasses.is_dataclass(cls):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(cls))
        except (OSError, TypeError):  # no source (built in an interpreter): no documentation
            continue
        body = ast.parse(source).body[0].body
        for node, following in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)
                    and isinstance(following.value.value, str)):
                docs[node.target.id] = " ".join(following.value.value.split())
    return docs


def _schema_of(node: Any) -> Optional[type]:
    """The dataclass a config node was built from, or None for an untyped node."""
    kind = OmegaConf.get_type(node) if OmegaConf.is_config(node) else None
    return kind if kind is not None and dataclasses.is_dataclass(kind) else None


def _shown(node: DictConfig, key: str) -> str:
    """The value of ``node[key]`` as the command line writes it (interpolations unresolved, ??? for a
    value that must be set)."""
    value = OmegaConf.to_container(node, resolve=False)[key]
    text = "null" if value is None else str(value).lower() if isinstance(value, bool) else str(value)
    return text if len(text) <= VALUE_CHARS else text[: VALUE_CHARS - 3] + "..."


def key_docs(cfg: DictConfig, prefix: str = "") -> Iterator[tuple[str, str, str]]:
    """(dotted key, shown value, documentation) of every leaf key of ``cfg`` (``hydra`` left out);
    keys of an untyped node (a plugin's backbone) have no documentation."""
    schema = _schema_of(cfg)
    docs = field_docs(schema) if schema is not None else {}
    for key in cfg.keys():
        if not prefix and key in HIDDEN_KEYS:
            continue
        name = f"{prefix}{key}"
        nested = not OmegaConf.is_missing(cfg, key) and not OmegaConf.is_interpolation(cfg, key) \
            and OmegaConf.is_dict(cfg[key]) and len(cfg[key]) > 0
        if nested:
            yield from key_docs(cfg[key], f"{name}.")
        else:
            yield name, _shown(cfg, key), docs.get(str(key), "")


def config_help(cfg: DictConfig) -> str:
    """The key list of ``--help``: one line per key, ``key=value`` then its documentation."""
    lines = []
    for key, value, doc in key_docs(cfg):
        entry = f"{key}={value}"
        lines.append(f"  {entry:<{KEY_COLUMN}} {doc}".rstrip())
    return "\n".join(lines)


def _config_help_resolver(*, _root_: DictConfig) -> str:
    # the help template is a string.Template: a literal $ (an interpolation's) is written $$
    return config_help(_root_).replace("$", "$$")


def register_help_resolver() -> None:
    """Register the ``dofnerf.config_help`` resolver (idempotent)."""
    if not OmegaConf.has_resolver(HELP_RESOLVER):
        OmegaConf.register_new_resolver(HELP_RESOLVER, _config_help_resolver)
