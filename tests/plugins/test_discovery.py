"""Plugin discovery, the dofnerf-plugins CLI, and broken / unknown plugins failing only when selected."""

import importlib.metadata as md
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import dofnerf.cli.plugins as plugins_cli
import dofnerf.plugins as plugins_module
from dofnerf.config import compose, instantiate
from dofnerf.errors import ConfigError
from dofnerf.plugins import PluginInfo, discover_plugins
from dofnerf.testing import DEFAULT_SCENE

from ._broken import BROKEN_CONF, BROKEN_IMPL, BROKEN_MESSAGE, BROKEN_NAME, write_broken_plugin

BIN = Path(sys.executable).parent
BUNDLED = {"dsnerf": ("dofnerf-dsnerf", "dofnerf_dsnerf.conf"), "example": ("dofnerf-example", "dofnerf_example.conf")}


def installed(distribution: str) -> bool:
    try:
        md.distribution(distribution)
        return True
    except md.PackageNotFoundError:
        return False


def need(distribution: str) -> None:
    # the bundled plugins ship in plugins/ and ``make test`` installs them: a missing one is a failure
    assert installed(distribution), (
        f"{distribution} is not installed: pip install --no-deps -e plugins/{distribution} (make test does)")


def run(args, env_extra=None, timeout=120):
    env = dict(os.environ, OMP_NUM_THREADS="1", HYDRA_FULL_ERROR="0")
    env.update(env_extra or {})
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=env)


def test_discovery_lists_builtin_nerf():
    infos = {i.name: i for i in discover_plugins()}
    assert infos["nerf"] == PluginInfo("nerf", "dofnerf", md.version("dofnerf"), "dofnerf.backbones.nerf.conf")
    assert list(infos) == sorted(infos)


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_discovery_lists_bundled_plugins(name):
    distribution, package = BUNDLED[name]
    need(distribution)
    info = {i.name: i for i in discover_plugins()}[name]
    assert (info.distribution, info.version, info.config_package) == (distribution, md.version(distribution), package)


@pytest.mark.slow
def test_discovery_imports_no_plugin_code():
    code = (
        "import sys; from dofnerf.plugins import discover_plugins, config_search_path; "
        "discover_plugins(); config_search_path(); "
        "print(sorted(m for m in sys.modules if m.startswith(('dofnerf_', 'dofnerf.backbones'))))"
    )
    out = run([sys.executable, "-c", code])
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.slow
def test_cli_lists_plugins_with_import_check(capsys):
    need("dofnerf-dsnerf")
    need("dofnerf-example")
    out = run([str(BIN / "dofnerf-plugins"), "--json"])
    rows = {r["name"]: r for r in map(json.loads, out.stdout.splitlines())}
    for name in ("nerf", "dsnerf", "example"):
        row = rows[name]
        assert row["ok"] is True, row
        assert row["message"].startswith("ok: ")
        assert set(row) == {"name", "distribution", "version", "config_package", "ok", "message"}
    assert rows["dsnerf"]["message"] == "ok: dofnerf_dsnerf.model.DSNeRFBackbone, dofnerf_dsnerf.model.DSGridBackbone"
    assert rows["example"]["distribution"] == "dofnerf-example" and rows["example"]["version"] == "0.1.0"
    # exit status: 0 exactly when every discovered plugin imports
    assert out.returncode == (0 if all(r["ok"] for r in rows.values()) else 1)
    # the table (its checks in this process: the isolated ones are what the JSON run above went through)
    from dofnerf.cli.plugins import main

    assert main(["--in-process"]) == out.returncode
    table = capsys.readouterr().out
    header = table.splitlines()[0].split()
    assert header[:3] == ["name", "distribution", "version"] and "package" in header
    assert any(line.startswith("dsnerf ") and "dofnerf_dsnerf.conf" in line for line in table.splitlines())
    assert sum(" ok (ok: " in line for line in table.splitlines()) == sum(r["ok"] for r in rows.values())


@pytest.fixture
def broken_plugin(tmp_path, monkeypatch):
    """The broken plugin registered in this process by monkeypatching discovery."""
    write_broken_plugin(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    real = plugins_module.discover_plugins
    fake = PluginInfo(BROKEN_NAME, "dofnerf-broken", "0.0.1", BROKEN_CONF)
    def with_broken():
        return sorted([*real(), fake], key=lambda i: i.name)

    monkeypatch.setattr(plugins_module, "discover_plugins", with_broken)
    monkeypatch.setattr(plugins_cli, "discover_plugins", with_broken)  # its own name, bound at import
    sys.modules.pop(BROKEN_IMPL, None)
    yield fake
    sys.modules.pop(BROKEN_IMPL, None)
    sys.modules.pop(BROKEN_CONF, None)


def test_broken_plugin_fails_only_when_selected(broken_plugin):
    cfg = compose(["backbone=nerf", "profile=smoke"])
    assert cfg.backbone._target_.endswith("NeRFBackbone")
    assert BROKEN_IMPL not in sys.modules  # its search path entry is there, its code was not imported
    instantiate(cfg.backbone, "backbone", scene_info=DEFAULT_SCENE)
    cfg = compose([f"backbone={BROKEN_NAME}", "profile=smoke"])
    assert cfg.backbone._target_ == f"{BROKEN_IMPL}.Model"
    with pytest.raises(ConfigError, match=f"(?s)cannot build .backbone.*{BROKEN_MESSAGE}"):
        instantiate(cfg.backbone, "backbone", scene_info=DEFAULT_SCENE)


@pytest.mark.parametrize("isolated", [pytest.param(True, marks=pytest.mark.slow), False])  # True: a subprocess
def test_cli_reports_broken_plugin(broken_plugin, capsys, isolated):
    from dofnerf.cli.plugins import main

    rc = main(["--json"] if isolated else ["--json", "--in-process"])
    rows = {r["name"]: r for r in map(json.loads, capsys.readouterr().out.splitlines())}
    assert rc == 1
    assert rows[BROKEN_NAME]["ok"] is False
    assert BROKEN_IMPL in rows[BROKEN_NAME]["message"] and BROKEN_MESSAGE in rows[BROKEN_NAME]["message"]
    assert rows["nerf"]["ok"] is True


@pytest.mark.slow
def test_broken_installed_plugin_subprocess(tmp_path):
    """A really installed (dist-info on the path) broken plugin: listed as broken, harmless unless selected."""
    from dofnerf.testing.scene import write_plane_scene

    write_broken_plugin(tmp_path / "site", dist_info=True)
    env = {"PYTHONPATH": str(tmp_path / "site")}
    listing = run([str(BIN / "dofnerf-plugins")], env)
    assert listing.returncode == 1
    line = next(l for l in listing.stdout.splitlines() if l.startswith(BROKEN_NAME + " "))
    assert "dofnerf-broken" in line and "0.0.1" in line and BROKEN_CONF in line and "BROKEN" in line
    assert BROKEN_MESSAGE in line
    # other backbones still compose with the broken plugin installed
    job = run([str(BIN / "dofnerf-train"), "backbone=nerf", "profile=smoke", "--cfg", "job"], env)
    assert job.returncode == 0, job.stderr
    # selecting it: one error line, exit 2, no traceback
    scene = write_plane_scene(tmp_path / "scene")
    out = run([str(BIN / "dofnerf-train"), f"backbone={BROKEN_NAME}", "profile=smoke", "data.kind=path",
               f"data.root={scene}", f"output_root={tmp_path / 'runs'}"], env)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "Traceback" not in out.stderr + out.stdout
    assert "error: cannot build 'backbone'" in out.stderr and BROKEN_MESSAGE in out.stderr


@pytest.mark.slow
def test_unknown_backbone_lists_installed_ones(tmp_path):
    out = run([str(BIN / "dofnerf-train"), "backbone=foo", "profile=smoke", f"output_root={tmp_path}"])
    text = out.stdout + out.stderr
    assert out.returncode != 0
    assert "Traceback" not in text
    assert "Could not find 'backbone/foo'" in text
    listed = text.split("Available options in 'backbone':", 1)[1].split("Config search path", 1)[0].split()
    assert "nerf" in listed
    for name, (distribution, _) in BUNDLED.items():
        if installed(distribution):
            assert name in listed
