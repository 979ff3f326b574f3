"""Registration of the schemas in Hydra's ConfigStore (idempotent; done on import of dofnerf.config).

The YAML files name them in their defaults lists: ``conf/train.yaml`` extends ``base_train``; each
option of a group extends its group's schema, stored under ``schema/<group>`` (not an option of the
group itself): ``data/builtin.yaml`` extends ``/schema/data/builtin@_here_``, the folder options
``/schema/data/folder``; ``method/dof.yaml`` and ``method/dof_paper.yaml`` ``/schema/method/dof``;
``method/nerf.yaml`` ``/schema/method/nerf``. ``eval.yaml``, ``render.yaml`` and ``scene.yaml`` extend
``base_eval``, ``base_render`` and ``base_scene``. Backbone schemas (``schema/backbone/<name>``) are
registered by each backbone's config package (``dofnerf.backbones.<name>.conf``, a plugin's own), which
Hydra imports when it looks for the backbone's files.
"""

from __future__ import annotations

from hydra.core.config_store import ConfigStore

from dofnerf.config.schema import (
    BuiltinDataConfig,
    DataConfig,
    PathDataConfig,
    DofMethodConfig,
    EvalAppConfig,
    NerfMethodConfig,
    RenderAppConfig,
    RunConfig,
    SceneAppConfig,
)

#: (group, name, schema) of every core schema; group None is the root of the config search path.
SCHEMAS = (
    (None, "base_train", RunConfig),
    (None, "base_eval", EvalAppConfig),
    (None, "base_render", RenderAppConfig),
    (None, "base_scene", SceneAppConfig),
    ("schema/data", "builtin", BuiltinDataConfig),
    ("schema/data", "folder", DataConfig),
    ("schema/data", "path", PathDataConfig),
    ("schema/method", "dof", DofMethodConfig),
    ("schema/method", "nerf", NerfMethodConfig),
)


def register_schemas() -> None:
    """Store every core schema in Hydra's ConfigStore (storing again replaces with the same)."""
    store = ConfigStore.instance()
    for group, name, schema in SCHEMAS:
        store.store(group=group, name=name, node=schema)


def register_backbone_schema(name: str, schema: type) -> None:
    """Store a backbone's schema as ``schema/backbone/<name>`` (its YAML's defaults list names it:
    ``- /schema/backbone/<name>@_here_``)."""
    ConfigStore.instance().store(group="schema/backbone", name=name, node=schema)
