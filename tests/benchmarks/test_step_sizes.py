"""The in-process step-time benchmark (python -m benchmarks.step_sizes): interleaved steps per size,
medians, variation across sizes, the files it writes, and its argument check."""

from __future__ import annotations

import json
import math

import pytest

from benchmarks import step_sizes


def test_quick_run_times_every_size_interleaved_and_writes_json_and_markdown(tmp_path):
    out = tmp_path / "steps"
    assert step_sizes.main(["--quick", "--threads", "1", "--out", str(out)]) == 0
    result = json.loads((out / "step_sizes.json").read_text())
    rows = result["rows"]
    assert [(r["width"], r["height"]) for r in rows] == [(32, 24), (48, 36)]
    for r in rows:
        assert r["steps_timed"] == 10 and r["median_ms"] > 0 and r["batch_rays"] > 0
    assert math.isclose(result["variation"], max(r["median_ms"] for r in rows) / min(r["median_ms"] for r in rows) - 1)
    assert result["exponent"] is not None
    assert "| 48x36 |" in (out / "step_sizes.md").read_text()


def test_interleaved_medians_leave_out_the_warmup_steps(monkeypatch):
    calls = []

    def fake_step(cell, step):  # a slow first step per cell (as a real run's first steps are), then 5 ms
        calls.append((cell["width"], step))
        return 100.0 if step == 0 else 5.0

    monkeypatch.setattr(step_sizes, "timed_step", fake_step)
    cells = [dict(width=4, height=3, batch_rays=8), dict(width=8, height=6, batch_rays=8)]
    rows = step_sizes.interleaved_medians(cells, steps=21, warmup=1)
    assert calls[:4] == [(4, 0), (8, 0), (4, 1), (8, 1)]  # round robin
    assert [r["median_ms"] for r in rows] == [5.0, 5.0] and [r["steps_timed"] for r in rows] == [20, 20]
    assert rows[0]["block_spread"] == 0.0


def test_steps_must_exceed_the_warmup(tmp_path):
    with pytest.raises(SystemExit, match="--steps 10 must exceed --warmup 10"):
        step_sizes.main(["--steps", "10", "--warmup", "10", "--out", str(tmp_path / "never")])
    assert not (tmp_path / "never").exists()
