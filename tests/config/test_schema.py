"""The typed config schemas: one source of every default, types checked at composition, the keys'
documentation in ``--help``, and config hashes unchanged by the schemas."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from dofnerf.backbones.grid.config import GridConfig
from dofnerf.backbones.nerf.config import NeRFConfig
from dofnerf.config import compose, config_hash, config_help, field_docs
from dofnerf.config.schema import (
    BuiltinDataConfig,
    DataConfig,
    PathDataConfig,
    DofMethodConfig,
    EvalAppConfig,
    LensConfig,
    NerfMethodConfig,
    RenderAppConfig,
    RunConfig,
    SceneAppConfig,
    TrainConfig,
)
from dofnerf.errors import USER_ERROR_EXIT_CODE, ConfigError
from dofnerf.testing.cli import run_cli
from dofnerf_dsnerf.config import DSNeRFConfig

BIN = Path(sys.executable).parent

#: Config hashes of compositions that cover every group, first computed on the tree before the schemas
#: existed (untyped YAML, commit de2bf57): the schemas must not change what a run's identity is. A
#: deliberate change of a key or a default changes them: recompute them then (last: the
#: lens search's depth-guided patch placement, lens.init_placement=depth).
PINNED_HASHES = [
    (["backbone=nerf", "method=dof", "lens=learn_both", "profile=cpu"], "5f2e81fe246078bf"),
    (["backbone=grid", "method=dof_paper", "lens=aperture_only", "profile=bench"], "683a2057636d5392"),
    (["backbone=dsnerf", "method=nerf", "lens=focus_only", "profile=smoke"], "5efe02197935f529"),
    (["experiment=bench/dof", "+cell=both", "data.scene=deep"], "30701f595d0325b2"),
    (["data=triplet", "data.root=/x", "data.scene=y"], "1d8d15c4904c87c8"),
    (["data.scene=proc-3", "backbone=grid", "profile=cpu"], "67ac268407fc70fe"),
    (["lens.init=constant", "lens.init_K=0.5", "lens.init_focus_disparity=0.3"], "1b5525843fda09a8"),
    (["experiment=paper/real_dof", "data.root=/x", "data.scene=s"], "000650ba56104253"),
    (["search.scenes=[proc-0,proc-2]"], "5f2e81fe246078bf"),  # search does not change a run
    (["train.adam_betas=[0.9,0.99]"], "eeb41d9318ade099"),
]


@pytest.fixture(autouse=True)
def _no_data_env(monkeypatch):
    for var in ("DOFNERF_DATA", "DOFNERF_REAL_DOF", "DOFNERF_SYNTH_DOF", "DOFNERF_LLFF"):
        monkeypatch.delenv(var, raising=False)


@pytest.mark.parametrize("overrides,expected", PINNED_HASHES, ids=[" ".join(o) for o, _ in PINNED_HASHES])
def test_config_hash_is_unchanged_by_the_schemas(overrides, expected):
    assert config_hash(compose(overrides)) == expected


@pytest.mark.parametrize("overrides,types", [
    ([], {"data": BuiltinDataConfig, "method": DofMethodConfig, "backbone": NeRFConfig}),
    (["method=nerf", "backbone=grid", "data=path", "data.root=/x"],
     {"data": PathDataConfig, "method": NerfMethodConfig, "backbone": GridConfig}),
    (["data=triplet", "data.root=/x", "data.scene=y"], {"data": DataConfig}),
    (["method=dof_paper", "backbone=dsnerf"], {"method": DofMethodConfig, "backbone": DSNeRFConfig}),
])
def test_every_group_is_typed(overrides, types):
    cfg = compose(overrides)
    assert OmegaConf.get_type(cfg.lens) is LensConfig and OmegaConf.get_type(cfg.train) is TrainConfig
    for key, schema in types.items():
        assert OmegaConf.get_type(cfg[key]) is schema, key


def test_dof_paper_sets_the_released_choices_over_the_schema():
    cfg = compose(["method=dof_paper"])
    assert (cfg.method.name, cfg.method.units, cfg.method.in_focus_images_as_rays) == ("dof_paper", "legacy", False)
    assert (cfg.lens.init, cfg.lens.aperture_param, cfg.lens.optimizer, cfg.lens.init_K) == ("constant", "relu", "adam", 5.0)


def test_yaml_defaults_are_the_schema_defaults():
    """A group option that changes nothing sets no key: its values are the schema's defaults."""
    cfg = compose(["profile=paper"])
    assert OmegaConf.to_container(cfg.lens) == dataclasses.asdict(LensConfig())
    assert OmegaConf.to_container(cfg.backbone) == {**dataclasses.asdict(NeRFConfig()),
                                                    "_target_": "dofnerf.backbones.nerf.model.NeRFBackbone"}
    method = dataclasses.asdict(DofMethodConfig())
    assert OmegaConf.to_container(cfg.method) == method


@pytest.mark.parametrize("override,key", [("train.lr=abc", "train.lr"), ("lens.init_K=abc", "lens.init_K"),
                                          ("method=dof_paper method.gamma=abc", "method.gamma"),
                                          ("backbone=grid backbone.density_features=x", "backbone.density_features")])
def test_wrong_type_fails_at_composition_naming_the_key(override, key):
    with pytest.raises(ConfigError) as info:
        compose(override.split())
    assert str(info.value).startswith(f"{key}:") and "\n" not in str(info.value)


def test_nullable_keys_take_null_and_numbers():
    cfg = compose(["lens.init_K=null", "lens.init_focus_disparity=0.25", "train.joint_lr=null"])
    assert cfg.lens.init_K is None and cfg.lens.init_focus_disparity == 0.25 and cfg.train.joint_lr is None


@pytest.mark.parametrize("schema", [RunConfig, LensConfig, TrainConfig, DofMethodConfig, BuiltinDataConfig, PathDataConfig,
                                    NeRFConfig, GridConfig, DSNeRFConfig, EvalAppConfig, RenderAppConfig,
                                    SceneAppConfig])
def test_every_field_is_documented(schema):
    docs = field_docs(schema)
    nested = {f.name for f in dataclasses.fields(schema) if dataclasses.is_dataclass(f.type) or f.name in (
        "lens", "search", "train", "eval", "checkpoint", "watchdog", "trainer")}
    undocumented = [f.name for f in dataclasses.fields(schema) if f.name not in docs and f.name not in nested]
    assert not undocumented, undocumented


def test_help_lists_every_key_with_its_documentation():
    text = config_help(compose(["backbone=grid"]))
    for key, doc in [("lens.aperture_param=log", "K = e^raw"), ("train.lr=0.005", "field learning rate"),
                     ("lens.groups=auto", "share one K"), ("search.scenes=null", "mean all-in-focus PSNR"),
                     ("backbone.sampler=field", "")]:
        line = next((line for line in text.splitlines() if line.split() and line.split()[0] == key), None)
        assert line is not None and doc in line, (key, text[:3000])


@pytest.mark.slow
def test_train_cli_help_and_wrong_type(tmp_path):
    help_proc = subprocess.run([str(BIN / "dofnerf-train"), "--help"], capture_output=True, text=True, cwd=tmp_path,
                               timeout=300)
    assert help_proc.returncode == 0, help_proc.stderr[-2000:]
    assert "lens.init_patches=6" in help_proc.stdout and "patches per image" in help_proc.stdout
    assert "method: dof, dof_paper, nerf\n" in help_proc.stdout  # the schemas are no options of their group
    bad = run_cli("dofnerf.cli.train", "train.lr=abc", f"output_root={tmp_path / 'runs'}", cwd=tmp_path, timeout=300)
    assert bad.returncode == USER_ERROR_EXIT_CODE and "Traceback" not in bad.stderr
    assert bad.stderr.strip().splitlines() == [
        "error: train.lr: Value 'abc' of type 'str' could not be converted to Float (override train.lr=abc)"]
    assert not (tmp_path / "runs").exists()
