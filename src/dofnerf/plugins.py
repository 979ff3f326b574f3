"""Plugin discovery: backbones (built-in or external) register by entry point.

A plugin distribution declares, in its ``pyproject.toml``::

    [project.entry-points."dofnerf.plugins"]
    mybackbone = "my_package.conf"

where ``my_package/conf/`` is a config package holding ``backbone/mybackbone.yaml`` (and optionally
``backbone_profile/mybackbone_<profile>.yaml`` specialisations). The CLIs add ``pkg://my_package.conf``
to Hydra's search path through a SearchPathPlugin registered at start-up, so ``backbone=mybackbone``
works once the plugin is installed. Only the config package is imported, when Hydra builds its search
path: its ``__init__`` may register the backbone's typed schema in Hydra's ConfigStore
(``dofnerf.config.store.register_backbone_schema``; it must not import the model). The plugin's code is
imported only through ``_target_`` when the backbone is selected, so a broken plugin fails only when it
is used; a config package that does not import is left out of the search path the same way. (The
``hydra_plugins`` namespace is not used: it breaks under editable installs.)
"""

from __future__ import annotations

import importlib
import importlib.metadata as md
import importlib.resources as resources
import importlib.util
from dataclasses import dataclass

import yaml
from hydra.core.config_search_path import ConfigSearchPath
from hydra.core.plugins import Plugins
from hydra.plugins.search_path_plugin import SearchPathPlugin

ENTRY_POINT_GROUP = "dofnerf.plugins"


@dataclass(frozen=True)
class PluginInfo:
    """One discovered plugin: entry-point name, distribution, version and config package."""

    name: str
    distribution: str
    version: str
    config_package: str


def discover_plugins() -> list[PluginInfo]:
    """All entry points in group ``dofnerf.plugins``, sorted by name (nothing is imported)."""
    found: dict[str, PluginInfo] = {}
    for ep in md.entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(ep, "dist", None)
        found[ep.name] = PluginInfo(
            name=ep.name,
            distribution=dist.metadata["Name"] if dist is not None else "?",
            version=dist.version if dist is not None else "?",
            config_package=ep.value.split(":")[0].strip(),
        )
    return [found[k] for k in sorted(found)]


def config_search_path() -> list[str]:
    """``pkg://`` search-path entries of every discovered plugin whose config package exists (nothing
    is imported)."""
    entries = []
    for info in discover_plugins():
        if importlib.util.find_spec(info.config_package.split(".")[0]) is None:
            continue
        entries.append(f"pkg://{info.config_package}")
    return entries


def import_config_packages(entries: list[str]) -> list[str]:
    """Import the config packages of ``entries`` (``pkg://<package>``), so that each registers its
    schemas before Hydra snapshots its ConfigStore; returns the entries that imported (a package that
    raises is left out: its backbone then fails, when selected, as an unknown option)."""
    imported = []
    for entry in entries:
        try:
            importlib.import_module(entry[len("pkg://"):])
        except Exception:  # noqa: BLE001 - a broken plugin must not break the others
            continue
        imported.append(entry)
    return imported


_REGISTERED = False


def register_search_path_plugin() -> None:
    """Register (once) a Hydra SearchPathPlugin that appends every plugin's config package."""
    global _REGISTERED
    if _REGISTERED:
        return

    class DofnerfPluginSearchPath(SearchPathPlugin):
        def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
            for entry in import_config_packages(config_search_path()):
                search_path.append(provider="dofnerf-plugins", path=entry)

    Plugins.instance().register(DofnerfPluginSearchPath)
    _REGISTERED = True


def check_plugin(info: PluginInfo) -> tuple[bool, str]:
    """Import the plugin's config package and every ``_target_`` module of its backbone configs
    in this process; return (ok, message)."""
    try:
        pkg = importlib.import_module(info.config_package)
    except Exception as exc:  # noqa: BLE001 - report any import failure
        return False, f"cannot import config package {info.config_package}: {type(exc).__name__}: {exc}"
    targets = []
    try:
        folder = resources.files(pkg) / "backbone"
        for entry in folder.iterdir():
            if entry.name.endswith(".yaml"):
                data = yaml.safe_load(entry.read_text()) or {}
                if isinstance(data, dict) and "_target_" in data:
                    targets.append(data["_target_"])
    except Exception as exc:  # noqa: BLE001
        return False, f"cannot read backbone configs of {info.config_package}: {exc}"
    if not targets:
        return False, f"{info.config_package} has no backbone/<name>.yaml with a _target_"
    for target in targets:
        module_name, _, attr = target.rpartition(".")
        try:
            module = importlib.import_module(module_name)
            getattr(module, attr)
        except Exception as exc:  # noqa: BLE001
            return False, f"cannot import {target}: {type(exc).__name__}: {exc}"
    return True, "ok: " + ", ".join(targets)
