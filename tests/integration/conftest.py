"""Integration fixtures: tiny CPU runs on the smoke-size built-in scene, generated once per session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="session", autouse=True)
def _scene_cache(tmp_path_factory):
    """All built-in scenes of the test session go to one temporary cache (not the user's)."""
    cache = os.environ.get("DOFNERF_TEST_CACHE")
    path = Path(cache) if cache else tmp_path_factory.mktemp("dofnerf-cache")
    old = os.environ.get("DOFNERF_CACHE")
    os.environ["DOFNERF_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("DOFNERF_CACHE", None)
    else:
        os.environ["DOFNERF_CACHE"] = old


def smoke_overrides(tmp_path: Path, *extra: str) -> list[str]:
    return ["profile=smoke", f"output_root={tmp_path}", "trainer.enable_progress_bar=false", *extra]
