"""Integration helpers: tiny CPU runs on the smoke-size built-in scene (the scene cache: tests/conftest.py)."""

from __future__ import annotations

from pathlib import Path


def smoke_overrides(tmp_path: Path, *extra: str) -> list[str]:
    return ["profile=smoke", f"output_root={tmp_path}", "trainer.enable_progress_bar=false", *extra]
