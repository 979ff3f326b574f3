"""Validation: every number that cannot work stops before any work, with a message naming the key."""

from __future__ import annotations

import math
from typing import Any, Iterable

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from dofnerf.errors import ConfigError


def _get(cfg: DictConfig, key: str) -> Any:
    try:
        return OmegaConf.select(cfg, key, throw_on_missing=False)
    except OmegaConfBaseException as exc:  # a bad interpolation: ${nope}, a self-reference, ${oc.env:UNSET}
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise ConfigError(f"{key}: cannot resolve its value ({first})") from None
    except OverflowError:  # an interpolation of a float key onto an integer beyond float range
        raise ConfigError(f"{key}: its value is beyond the float range") from None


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
    # imported here, not at the top: composing and checking a config must not load torch and the
    # scene renderer for the CLI's fast error paths (unknown options, wrong types, --help)
    from dofnerf.data.scenes.catalog import SCENE_NAMES, is_builtin_scene
    from dofnerf.dof.estimate import FIELD_BLUR_MODES, FOCUS_GROUP_MODES, GROUP_MODES, SEARCHES
    from dofnerf.train.lens_search import PLACEMENTS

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
    require_positive_int(cfg, "train.joint_warmup_steps", allow_zero=True)
    require_positive_int(cfg, "train.lr_decay_steps")
    require_positive_float(cfg, "train.lr_decay_factor")
    require_positive_float(cfg, "train.grad_clip", allow_none=True)
    require_positive_float(cfg, "train.adam_eps", allow_none=True)
    ema = require_positive_float(cfg, "train.ema_decay", allow_zero=True, allow_none=True)
    if ema is not None and ema >= 1.0:
        raise ConfigError(f"train.ema_decay={ema!r}: expected a decay in [0, 1) or null (off)")
    betas = _get(cfg, "train.adam_betas")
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
    kind = _get(cfg, "data.kind")
    if kind in ("path", "folder") and (OmegaConf.is_missing(cfg.data, "root") or _get(cfg, "data.root") in (None, "", "???")):
        raise ConfigError(
            "data.root is not set: "
            + ("data=path needs the scene folder, e.g. dofnerf-train data=path data.root=/path/to/scene "
               "(a folder with poses_bounds.npy and images/, as dofnerf-colmap writes)" if kind == "path"
               else "point it at the folder that holds your scenes (data.root=/path/to/dataset, or export DOFNERF_DATA=...)")
        )
    if _get(cfg, "data.factor") != "auto":
        require_positive_int(cfg, "data.factor")
    else:
        require_positive_float(cfg, "data.max_image_memory_mb")
    if _get(cfg, "data.sharp_every") is not None:
        require_positive_int(cfg, "data.sharp_every")
    require_choice(cfg, "data.train_mix", ["alternate", "f4_obj", "f4_bak", "f11"])
    if kind == "builtin":
        if not is_builtin_scene(str(_get(cfg, "data.scene"))):
            require_choice(cfg, "data.scene", [*SCENE_NAMES, "proc-<seed>"])
        for key in ("data.width", "data.height", "data.num_views"):
            require_positive_int(cfg, key)
    if _get(cfg, "method.dof"):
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
        require_choice(cfg, "lens.groups", GROUP_MODES)
        require_choice(cfg, "lens.focus_groups", FOCUS_GROUP_MODES)
        require_choice(cfg, "lens.init_placement", PLACEMENTS)
        require_choice(cfg, "lens.init_search", SEARCHES)
        require_choice(cfg, "lens.init_field_blur", FIELD_BLUR_MODES)
        require_positive_float(cfg, "lens.init_K_scale")
        require_choice(cfg, "lens.aperture_param", ["log", "softplus", "relu"])
        require_positive_float(cfg, "lens.init_in_focus_tolerance", allow_zero=True)
        require_positive_float(cfg, "lens.init_in_focus_max_radius_px", allow_zero=True)
        require_positive_int(cfg, "lens.init_patches")
