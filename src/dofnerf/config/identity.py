"""A run's identity: the config hash, the run folder's name, and how two configurations differ.

Two runs with equal hashes train the same thing; any key that changes training changes the hash. The
hash is over the resolved config without the keys that do not change training
(:data:`HASH_EXCLUDED_KEYS`) and without keys added later while they hold the value that trains as
before (:data:`HASH_NEUTRAL_DEFAULTS`). A run folder's name carries the overrides its readable part does not
already say and the first digits of the hash (:func:`run_name_suffix`, the ``dofnerf.run_suffix``
resolver that ``run_name`` in conf/train.yaml calls).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from typing import Any, Optional, Sequence

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from dofnerf.config.compose import plain_config

#: Keys that do not change what a run trains, left out of :func:`config_hash`: Hydra's own node, where
#: runs go, resume / overwrite flags, torch threads, the loggers, the sweep's bookkeeping (``report``, ``reuse_from``),
#: where this launch stops training, and the console progress bar. Dotted keys name nested entries.
HASH_EXCLUDED_KEYS = ("hydra", "output_root", "run_name", "resume", "force", "threads", "report", "reuse_from",
                      "search", "logger")
HASH_EXCLUDED_NESTED = ("train.stop_at_step", "trainer.enable_progress_bar")
#: Keys added after runs existed, with the value that trains as those runs did: at that value a key is
#: left out of the hash, so adding it does not change the identity (and the folder) of any earlier run.
HASH_NEUTRAL_DEFAULTS: dict[str, Any] = {"lens.init_field_blur": "none", "method.depth_gradient": True,
                                         "lens.focus_groups": "image", "lens.init_placement": "grid"}
#: Hex digits of the config hash that a run folder's name carries (metrics.json keeps all 16).
RUN_NAME_HASH_DIGITS = 8
#: Override keys that the readable part of a run folder's name leaves out: the name already says them
#: (data, scene, method, backbone, lens row, profile, seed), they are the sweep itself (sweep, experiment,
#: the Table 6 ``cell`` row, which sets method and lens), or they do not change the run (see above).
RUN_NAME_SILENT_KEYS = frozenset({
    "data", "data.scene", "method", "backbone", "lens", "profile", "seed", "sweep", "experiment", "cell",
    "launcher", "trainer.enable_progress_bar", "train.stop_at_step", *HASH_EXCLUDED_KEYS,
})
#: Significant digits of a float value in the readable part of a run folder's name.
RUN_NAME_FLOAT_DIGITS = 4
#: Longest readable override part of a run folder's name (characters); the hash keeps longer ones apart.
RUN_NAME_MAX_OVERRIDES_CHARS = 60


def hashed_config(cfg: DictConfig) -> dict:
    """The resolved config that :func:`config_hash` hashes: without :data:`HASH_EXCLUDED_KEYS` and
    :data:`HASH_EXCLUDED_NESTED`. A plain dict; the run's identity is this dict."""
    container = plain_config(cfg, skip=HASH_EXCLUDED_KEYS)
    if not (container.get("method") or {}).get("dof", True):
        # the lens settings do not change a run without the DoF plug-in (NeRF baselines of different
        # lens rows or lens learning rates are one run)
        container.pop("lens", None)
    for dotted in (*HASH_EXCLUDED_NESTED, *HASH_NEUTRAL_DEFAULTS):
        head, _, leaf = dotted.rpartition(".")
        node = container
        for part in head.split("."):
            node = node.get(part, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict) and leaf in node:
            if dotted not in HASH_NEUTRAL_DEFAULTS or node[leaf] == HASH_NEUTRAL_DEFAULTS[dotted]:
                node.pop(leaf)
    return container


def hash_of(container: dict) -> str:
    """Short sha256 (16 hex digits) of a plain config dict, key order ignored."""
    text = json.dumps(container, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def config_hash(cfg: DictConfig) -> str:
    """The run's identity: the hash of :func:`hashed_config`. Two runs with equal hashes train the same
    thing (a sweep may reuse one for the other, see ``reuse_from``); any key that changes training
    changes it."""
    return hash_of(hashed_config(cfg))


def flatten_config(container: Any, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (lists stay values)."""
    if not isinstance(container, dict):
        return {prefix: container} if prefix else {}
    out: dict[str, Any] = {}
    for key, value in container.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict) and value:
            out.update(flatten_config(value, name))
        else:
            out[name] = value
    return out


_ABSENT = "<absent>"


def config_differences(old: dict, new: dict) -> list[tuple[str, Any, Any]]:
    """(dotted key, old value, new value) for every key whose value differs; a key missing on one side
    shows as ``<absent>``. Sorted by key."""
    a, b = flatten_config(old), flatten_config(new)
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key, _ABSENT), b.get(key, _ABSENT)
        if va != vb:
            out.append((key, va, vb))
    return out


def describe_differences(diffs: Sequence[tuple[str, Any, Any]], limit: int = 8) -> str:
    """``train.lr: 0.001 -> 0.005, method.gamma: 2.0 -> 4.0`` (at most ``limit``, then a count)."""
    shown = [f"{key}: {old!r} -> {new!r}" for key, old, new in list(diffs)[:limit]]
    if len(diffs) > limit:
        shown.append(f"and {len(diffs) - limit} more")
    return ", ".join(shown) if shown else "none"


def _override_text(override: str) -> Optional[str]:
    """The readable form of one job override for a folder name, or None when it stays silent."""
    key, sep, value = override.partition("=")
    if not sep:
        return None
    bare = key.lstrip("+~")
    if bare in RUN_NAME_SILENT_KEYS or bare.split(".")[0] in ("hydra",) or bare.startswith("hydra/"):
        return None
    value = value.strip().strip("'\"")
    try:
        number = float(value)
    except ValueError:
        number = None
    if number is not None and not value.lstrip("+-").isdigit() and math.isfinite(number):
        value = format(number, f".{RUN_NAME_FLOAT_DIGITS}g")  # the hash keeps finer values apart
    value = re.sub(r"[^A-Za-z0-9._+\-]+", "_", value).strip("_") or "_"
    return f"{bare}={value}"


def run_name_suffix(root: DictConfig) -> str:
    """The part of a run folder's name after ``<method>-<backbone>-<lens>-<profile>-s<seed>``:
    ``-<readable overrides>-h<hash>``, where the readable part lists the job's overrides that the rest
    of the name does not already say (e.g. ``train.lr=0.001``), and the hash (:func:`config_hash`,
    :data:`RUN_NAME_HASH_DIGITS` digits) tells apart every configuration, overrides or not."""
    overrides = OmegaConf.select(root, "hydra.overrides.task", default=None)
    if overrides is None:  # a task config (Hydra keeps its own node apart): the running job's overrides
        try:
            overrides = HydraConfig.get().overrides.task
        except Exception:  # noqa: BLE001 - composed outside Hydra: no overrides to show
            overrides = []
    parts = [text for text in (_override_text(str(o)) for o in overrides) if text]
    readable = ",".join(parts)
    if len(readable) > RUN_NAME_MAX_OVERRIDES_CHARS:
        readable = readable[: RUN_NAME_MAX_OVERRIDES_CHARS].rstrip(",.=") + "~"
    digest = config_hash(root)[:RUN_NAME_HASH_DIGITS]
    return (f"-{readable}" if readable else "") + f"-h{digest}"


def _run_name_suffix_resolver(*, _root_: DictConfig) -> str:
    return run_name_suffix(_root_)


#: The OmegaConf resolver that run_name (conf/train.yaml) calls: ``${dofnerf.run_suffix:}``.
RUN_SUFFIX_RESOLVER = "dofnerf.run_suffix"


def register_resolvers() -> None:
    """Register dofnerf's OmegaConf resolvers (idempotent); called on import of this module."""
    if not OmegaConf.has_resolver(RUN_SUFFIX_RESOLVER):
        OmegaConf.register_new_resolver(RUN_SUFFIX_RESOLVER, _run_name_suffix_resolver)


register_resolvers()

