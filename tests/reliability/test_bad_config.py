"""Bad input to ``dofnerf-train``: unknown options list the valid ones, invalid numbers stop before any
work with a message naming the key, and a hypothesis fuzz of config values never escapes as anything
but a ConfigError.

Command cases (the real CLI, as ``python -m dofnerf.cli.train``, forked from dofnerf.testing.cli's
preloaded server) are kept to eight; every invalid number is also checked in-process (compose +
train_run), where it costs milliseconds.
"""

from __future__ import annotations

import copy
import math
import os
import subprocess
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf
from omegaconf.errors import ValidationError

from dofnerf.config import compose, validate_train_config
from dofnerf.errors import USER_ERROR_EXIT_CODE, ConfigError
from dofnerf.runs.run import train_run
from dofnerf.testing.cli import run_cli

from tests.integration.conftest import smoke_overrides

CLI_TIMEOUT_S = 300


def _cli(out_root: Path, *overrides: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    env["OMP_NUM_THREADS"] = "1"
    return run_cli("dofnerf.cli.train", *smoke_overrides(out_root), "threads=1", "hydra/job_logging=disabled",
                   *overrides, env=env, timeout=CLI_TIMEOUT_S, cwd=out_root.parent)


def _no_work_done(root: Path) -> None:
    """Nothing trained: no checkpoint, no metrics, no logs anywhere under the output root."""
    assert not list(root.rglob("*.ckpt")), list(root.rglob("*.ckpt"))
    assert not list(root.rglob("metrics.json"))
    assert not list(root.rglob("metrics.csv"))


# ---------------------------------------------------------------------------------------------------
# unknown options (subprocess: what a user sees)

UNKNOWN_OPTIONS = [
    # (override, exit code, the valid names the message must list)
    ("backbone=nope", 1, ["nerf", "grid"]),
    ("lens=nope", 1, ["aperture_only", "focus_only", "learn_both"]),
    ("profile=nope", 1, ["cpu", "paper", "smoke"]),
    ("data.scene=nope", USER_ERROR_EXIT_CODE, ["cards", "floor", "deep", "highlights", "flat", "hard"]),
]


@pytest.mark.parametrize("override,code,valid", UNKNOWN_OPTIONS, ids=[o for o, _, _ in UNKNOWN_OPTIONS])
@pytest.mark.slow
def test_unknown_option_lists_the_valid_ones(tmp_path, override, code, valid):
    proc = _cli(tmp_path / "runs", override)
    text = proc.stdout + proc.stderr
    assert proc.returncode == code, text[-2000:]
    assert "Traceback" not in text
    assert "nope" in text
    for name in valid:
        assert name in text, (name, text[-2000:])
    _no_work_done(tmp_path / "runs")


# ---------------------------------------------------------------------------------------------------
# invalid numbers

INVALID_NUMBERS = [
    # (override, the key the message must name)
    ("train.lr=-0.001", "train.lr"),
    ("train.patch_size=1000", "train.patch_size"),  # larger than the 32 x 24 smoke images
    ("data.holdout=0", "data.holdout"),
    ("train.batch_rays=0", "train.batch_rays"),
    ("backbone.n_coarse=0", "backbone.n_coarse"),
    ("train.steps=0", "train.steps"),
    ("train.pretrain_steps=50", "train.pretrain_steps"),  # > train.steps = 12
    ("method.gamma=0", "method.gamma"),
    ("lens.lr=-1", "lens.lr"),
    ("train.lr=true", "train.lr"),  # a boolean is not a number (float(True) would read as 1.0)
    ("lens.init_K=false", "lens.init_K"),
    ("data.scene=nope", "data.scene"),  # named by its config key, with the valid scenes
    ("train.adam_betas=[0.9,1.5]", "train.adam_betas"),
    ("train.adam_betas=[0.9]", "train.adam_betas"),
    ("train.adam_eps=-1e-8", "train.adam_eps"),
    # a value of the wrong type: refused by the typed schema at composition
    ("train.lr=abc", "train.lr"),
    ("train.steps=ten", "train.steps"),
    ("lens.init_patches=many", "lens.init_patches"),
    ("method.in_focus_images_as_rays=maybe", "method.in_focus_images_as_rays"),
    ("backbone.width=wide", "backbone.width"),
]
#: The subset also run through the real CLI (one per place the check lives: config validation, the
#: scene-size check after loading, the backbone's own constructor check, the DoF method's keys, the
#: typed schema at composition).
CLI_INVALID = {"train.lr=-0.001", "train.patch_size=1000", "backbone.n_coarse=0", "lens.lr=-1", "train.lr=abc"}


@pytest.mark.parametrize("override,key", INVALID_NUMBERS, ids=[o for o, _ in INVALID_NUMBERS])
@pytest.mark.slow
def test_invalid_number_stops_before_any_work_in_process(tmp_path, override, key):
    # a value of the wrong type (train.lr=true) stops at composition, one of the right type that cannot
    # work (train.lr=-0.001) at validation: either way a one-line ConfigError naming the key
    with pytest.raises(ConfigError) as info:
        train_run(compose(smoke_overrides(tmp_path, override)))
    message = str(info.value)
    assert key in message and "\n" not in message, message
    _no_work_done(tmp_path)


@pytest.mark.parametrize("override,key", [c for c in INVALID_NUMBERS if c[0] in CLI_INVALID],
                         ids=[o for o, _ in INVALID_NUMBERS if o in CLI_INVALID])
@pytest.mark.slow
def test_invalid_number_cli_exits_2_naming_the_key(tmp_path, override, key):
    proc = _cli(tmp_path / "runs", override)
    assert proc.returncode == USER_ERROR_EXIT_CODE, (proc.stdout + proc.stderr)[-2000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and key in errors[0], proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    _no_work_done(tmp_path / "runs")


# ---------------------------------------------------------------------------------------------------
# fuzz: validate_train_config either passes or raises ConfigError, never anything else

#: The numeric keys that validate_train_config checks, with what it accepts: ("int", allow_zero) or
#: ("float", allow_zero, allow_none).
NUMERIC_KEYS = {
    "train.steps": ("int", False),
    "train.pretrain_steps": ("int", True),
    "train.batch_rays": ("int", False),
    "train.sparse_batch_rays": ("int", False),
    "train.patch_size": ("int", False),
    "train.anchor_stride": ("int", False),
    "train.lr_decay_steps": ("int", False),
    "train.joint_warmup_steps": ("int", True),
    "eval.chunk_rays": ("int", False),
    "eval.curve_every": ("int", False),
    "eval.curve_views": ("int", True),
    "checkpoint.every_steps": ("int", False),
    "data.holdout": ("int", False),
    "data.factor": ("int", False),
    "data.width": ("int", False),
    "data.height": ("int", False),
    "data.num_views": ("int", False),
    "train.lr": ("float", False, False),
    "train.joint_lr": ("float", False, True),
    "train.lr_decay_factor": ("float", False, False),
    "train.grad_clip": ("float", False, True),
    "train.adam_eps": ("float", False, True),
    "method.gamma": ("float", False, False),
    "method.in_focus_radius_px": ("float", True, False),
    "lens.lr": ("float", False, False),
    "lens.init_K": ("float", True, True),  # null: the released constant
    "lens.init_focus_disparity": ("float", False, True),  # null: the released constant
}

VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.integers(min_value=10**300, max_value=10**400),  # beyond float range: float() overflows
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(alphabet=st.characters(blacklist_characters="${}\\"), max_size=12),
    st.sampled_from(["1e-3", "nan", "inf", "-1", "0", "1e400", "???", "null", "[1, 2]",
                     "${train.lr}", "${train.steps}", "${nope}", "${oc.env:DOFNERF_SURELY_UNSET}"]),
)


def _must_reject(key: str, value) -> bool:
    """Values that no numeric key can accept (an independent oracle, looser than the validator)."""
    spec = NUMERIC_KEYS[key]
    if isinstance(value, str) and value.startswith("${"):
        return False  # an interpolation: its target decides
    if value == "???":
        value = None  # OmegaConf's missing value reads as None
    if value is None:
        return not (spec[0] == "float" and spec[2])
    if isinstance(value, bool):
        return True  # a flag is not a number, for integer and float keys alike
    if isinstance(value, (int, float)):
        if isinstance(value, float) and (math.isnan(value) or math.isinf(value)):
            return True
        if value < 0 or (value == 0 and not spec[1]):
            return True
        return spec[0] == "int" and not isinstance(value, int)
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            return True
        return spec[0] == "int" or not math.isfinite(number) or number < 0
    return True


@pytest.mark.parametrize("key", ["data.factor", "data.kind", "data.root", "data.sharp_every", "method.dof",
                                 "train.adam_betas", "train.ema_decay"])
def test_an_unresolvable_interpolation_on_a_key_the_checks_branch_on_is_a_config_error(tmp_path, key):
    """The keys that decide which checks run are read as carefully as the numbers: ``${nope}`` on any of
    them is one ConfigError naming the key (found by the fuzz below on data.factor)."""
    cfg = compose(smoke_overrides(tmp_path))
    OmegaConf.update(cfg, key, "${nope}", force_add=True)
    if key == "data.root":
        OmegaConf.update(cfg, "data.kind", "path")
    with pytest.raises(ConfigError, match=f"^{key}: cannot resolve its value"):
        validate_train_config(cfg)


@pytest.fixture(scope="module")
def base_cfg(tmp_path_factory):
    return compose(smoke_overrides(tmp_path_factory.mktemp("fuzz")))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(sorted(NUMERIC_KEYS)), VALUES), min_size=1, max_size=3))
def test_fuzzed_values_pass_or_raise_config_error(base_cfg, pairs):
    cfg = copy.deepcopy(base_cfg)
    for key, value in pairs:
        try:
            OmegaConf.update(cfg, key, value, force_add=True)
        except (ValidationError, OverflowError):
            return  # the typed config refuses the value itself (a wrong type, beyond float range)
    try:
        validate_train_config(cfg)
    except ConfigError as exc:
        message = str(exc)
        assert message and "\n" not in message
        return
    # passed: then no value may be one that no key could accept (last write wins per key); judged as
    # stored, after the typed schema's conversion (a string "5" for an integer key is stored as 5)
    final = {key: OmegaConf.select(cfg, key) for key in dict(pairs)}
    for key, value in final.items():
        assert not _must_reject(key, value), (key, value)


def test_a_float_key_interpolating_an_integer_beyond_float_range_is_a_config_error(base_cfg):
    """The case the fuzzer found: lens.lr=${train.steps} with train.steps = 10**400 overflows when the
    float key is read; that is one ConfigError naming the key, not an OverflowError."""
    cfg = copy.deepcopy(base_cfg)
    OmegaConf.update(cfg, "lens.lr", "${train.steps}")
    OmegaConf.update(cfg, "train.steps", 10**400)
    with pytest.raises(ConfigError, match=r"^lens\.lr: its value is beyond the float range$"):
        validate_train_config(cfg)
