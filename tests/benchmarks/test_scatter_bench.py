"""The scatter benchmark (python -m benchmarks.scatter): one timed case per backend, its table row, and
the argument checks of --backend."""

from __future__ import annotations

import pytest

from benchmarks import scatter as bench
from dofnerf.ops.scatter_native import native_available


@pytest.mark.parametrize("backend", ["torch", "native"])
def test_a_case_is_timed_on_the_backend_asked_for(backend, monkeypatch):
    if backend == "native" and not native_available():
        pytest.skip("no compiled kernel")
    seen = []
    real = bench.scatter_defocus
    monkeypatch.setattr(bench, "scatter_defocus", lambda *a, **k: seen.append(k["backend"]) or real(*a, **k))
    row = bench.bench_case(16, 12, 3.0, "cpu", repeats=1, with_reference=True, backend=backend)
    assert set(seen) == {backend}
    assert row["reach"] == 4 and row["visits"] == 12 * 16 * 81
    assert row["fwd"] > 0 and row["fwd_bwd"] > 0 and row["ref"] > 0
    line = bench._fmt_row(row)
    assert line.startswith("| 16x12 | 3 | 4 | 0.02 |")


def test_bad_backend_is_one_error(capsys):
    with pytest.raises(SystemExit) as exc:
        bench.main(["--backend", "fastest"])
    assert exc.value.code == 2
    assert "--backend must be both or one of auto, native, torch, got 'fastest'" in capsys.readouterr().err
