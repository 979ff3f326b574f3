"""Config helpers: the one ``instantiate`` route, composition for tests and tools, and validation.

Every object built from config goes through :func:`instantiate`, so that a bad ``_target_`` or a bad
keyword becomes one :class:`~dofnerf.errors.ConfigError` naming the config key, never a traceback.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence

from omegaconf import DictConfig, OmegaConf

from dofnerf.errors import ConfigError

CONF_DIR = Path(__file__).resolve().parent / "conf"


def instantiate(node: Any, key: str, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate(node, **kwargs)`` with errors reported against config ``key``."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate as hydra_instantiate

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


def compose(overrides: Sequence[str] = (), config_name: str = "train") -> DictConfig:
    """Compose a config the way the CLI does (plugin search path included), for tests and tools.

    ``hydra:`` interpolations (run dir, group choices) are resolved as in a real run.
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from dofnerf.plugins import register_search_path_plugin

    register_search_path_plugin()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = hydra_compose(config_name=config_name, overrides=list(overrides), return_hydra_config=True)
    from hydra.core.hydra_config import HydraConfig

    HydraConfig.instance().set_config(cfg)
    GlobalHydra.instance().clear()
    return cfg


def group_choice(cfg: DictConfig, group: str, default: str = "?") -> str:
    """The option chosen for config group ``group`` (from Hydra's runtime choices)."""
    try:
        choices = cfg.hydra.runtime.choices
    except Exception:  # noqa: BLE001 - not composed through Hydra
        try:
            from hydra.core.hydra_config import HydraConfig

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


#: Keys that do not change what a run trains, left out of :func:`config_hash`: Hydra's own node, where
#: runs go, resume / overwrite flags, torch threads, the sweep's bookkeeping (``report``, ``reuse_from``),
#: where this launch stops training, and the console progress bar. Dotted keys name nested entries.
HASH_EXCLUDED_KEYS = ("hydra", "output_root", "run_name", "resume", "force", "threads", "report", "reuse_from",
                      "search")
HASH_EXCLUDED_NESTED = ("train.stop_at_step", "trainer.enable_progress_bar")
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
    for dotted in HASH_EXCLUDED_NESTED:
        head, _, leaf = dotted.rpartition(".")
        node = container
        for part in head.split("."):
            node = node.get(part, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            node.pop(leaf, None)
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
            from hydra.core.hydra_config import HydraConfig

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


# ---------------------------------------------------------------------------------------------------
# validation: every number that cannot work stops before any work, naming the key


def _get(cfg: DictConfig, key: str) -> Any:
    from omegaconf.errors import OmegaConfBaseException

    try:
        return OmegaConf.select(cfg, key, throw_on_missing=False)
    except OmegaConfBaseException as exc:  # a bad interpolation: ${nope}, a self-reference, ${oc.env:UNSET}
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise ConfigError(f"{key}: cannot resolve its value ({first})") from None


def require_positive_int(cfg: DictConfig, key: str, *, allow_zero: bool = False) -> int:
    value = _get(cfg, key)
    ok = isinstance(value, int) and not isinstance(value, bool) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = "a non-negative" if allow_zero else "a positive"
        raise ConfigError(f"{key}={value!r}: expected {bound} integer")
    return int(value)


def require_positive_float(cfg: DictConfig, key: str, *, allow_zero: bool = False, allow_none: bool = False) -> Any:
    value = _get(cfg, key)
    if value is None and allow_none:
        return None
    if isinstance(value, bool):  # float(True) == 1.0: a flag typed where a number belongs
        raise ConfigError(f"{key}={value!r}: expected a number, not a boolean")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}={value!r}: expected a number") from None
    except OverflowError:  # an integer beyond float range (e.g. 10**400 typed on the command line)
        raise ConfigError(f"{key}={value!r}: expected a finite number") from None
    if not math.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        bound = "a non-negative" if allow_zero else "a positive"
        raise ConfigError(f"{key}={value!r}: expected {bound} finite number")
    return number


def require_choice(cfg: DictConfig, key: str, choices: Iterable[str]) -> str:
    value = _get(cfg, key)
    choices = list(choices)
    if value not in choices:
        raise ConfigError(f"{key}={value!r}: expected one of {', '.join(map(str, choices))}")
    return str(value)


def validate_train_config(cfg: DictConfig) -> None:
    """Check every training number before any work; raise ConfigError naming the key."""
    missing = [k for k in ("train.steps", "train.pretrain_steps") if OmegaConf.is_missing(cfg, k)]
    if missing:
        raise ConfigError(f"{missing[0]} is not set; choose a profile (profile=cpu|smoke|paper) or set it")
    steps = require_positive_int(cfg, "train.steps")
    pretrain = require_positive_int(cfg, "train.pretrain_steps", allow_zero=True)
    if pretrain > steps:
        raise ConfigError(f"train.pretrain_steps={pretrain} exceeds train.steps={steps}")
    require_positive_int(cfg, "train.batch_rays")
    require_positive_int(cfg, "train.sparse_batch_rays")
    require_positive_int(cfg, "train.patch_size")
    require_positive_int(cfg, "train.anchor_stride")
    require_choice(cfg, "train.anchor_mode", ["topleft", "center"])
    require_positive_float(cfg, "train.lr")
    require_positive_float(cfg, "train.joint_lr", allow_none=True)
    require_positive_int(cfg, "train.lr_decay_steps")
    require_positive_float(cfg, "train.lr_decay_factor")
    require_positive_float(cfg, "train.grad_clip", allow_none=True)
    require_positive_float(cfg, "train.adam_eps", allow_none=True)
    ema = require_positive_float(cfg, "train.ema_decay", allow_zero=True, allow_none=True)
    if ema is not None and ema >= 1.0:
        raise ConfigError(f"train.ema_decay={cfg.train.ema_decay!r}: expected a decay in [0, 1) or null (off)")
    betas = cfg.train.get("adam_betas")
    if betas is not None:
        ok = OmegaConf.is_list(betas) and len(betas) == 2 and all(
            isinstance(b, (int, float)) and not isinstance(b, bool) and 0.0 <= float(b) < 1.0 for b in betas
        )
        if not ok:
            shown = OmegaConf.to_container(betas) if OmegaConf.is_config(betas) else betas
            raise ConfigError(f"train.adam_betas={shown!r}: expected [beta1, beta2], each in [0, 1)")
    require_positive_int(cfg, "eval.chunk_rays")
    require_positive_int(cfg, "eval.curve_every")
    require_positive_int(cfg, "eval.curve_views", allow_zero=True)
    require_positive_int(cfg, "checkpoint.every_steps")
    require_choice(cfg, "eval.lpips_net", ["alex", "vgg"])
    require_positive_int(cfg, "data.holdout")
    require_positive_int(cfg, "data.factor")
    require_choice(cfg, "data.train_mix", ["alternate", "f4_obj", "f4_bak", "f11"])
    if cfg.data.kind == "builtin":
        from dofnerf.data.scenes.catalog import SCENE_NAMES, is_builtin_scene

        if not is_builtin_scene(str(_get(cfg, "data.scene"))):
            require_choice(cfg, "data.scene", [*SCENE_NAMES, "proc-<seed>"])
        for key in ("data.width", "data.height", "data.num_views"):
            require_positive_int(cfg, key)
    if cfg.method.dof:
        require_positive_float(cfg, "method.gamma")
        require_choice(cfg, "method.units", ["physical", "legacy"])
        require_positive_float(cfg, "method.in_focus_radius_px", allow_zero=True)
        require_positive_int(cfg, "method.in_focus_patch_every", allow_zero=True)
        require_positive_float(cfg, "lens.lr")
        require_positive_float(cfg, "lens.init_K", allow_zero=True, allow_none=True)
        require_positive_float(cfg, "lens.init_focus_disparity", allow_none=True)
        require_choice(cfg, "lens.fixed_at", ["estimate", "released"])
        require_choice(cfg, "lens.optimizer", ["lazy_adam", "adam"])
        require_choice(cfg, "lens.focus_param", ["softplus", "relu"])
        require_choice(cfg, "lens.init", ["data", "constant", "truth"])
        from dofnerf.dof.estimate import GROUP_MODES

        require_choice(cfg, "lens.groups", GROUP_MODES)
        require_choice(cfg, "lens.aperture_param", ["log", "softplus", "relu"])
        require_positive_float(cfg, "lens.init_in_focus_tolerance", allow_zero=True)
        require_positive_float(cfg, "lens.init_in_focus_max_radius_px", allow_zero=True)
        require_positive_int(cfg, "lens.init_patches")
