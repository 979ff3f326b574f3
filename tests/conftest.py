"""Test-wide settings: one torch thread per test process and per test (2-core CI machine), deterministic seeds, and
one temporary cache for the built-in scenes and the compiled scatter kernel of a test run (never the user's)."""

import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Every test starts on one torch thread: a run trained in this process sets its own count
    (``threads``), and two test processes on two threads each on a 2-core machine spin-wait on each
    other's cores (OpenMP) and run several times slower."""
    yield
    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)


@pytest.fixture(scope="session", autouse=True)
def _scene_cache(tmp_path_factory):
    """All built-in scenes of the test session go to one temporary cache (not the user's).

    Under pytest-xdist every worker points at the same folder (beside the workers' own temporary
    folders), so that each scene is generated once per run; the generator's file lock serialises
    concurrent first uses."""
    cache = os.environ.get("DOFNERF_TEST_CACHE")
    if cache:
        path = Path(cache)
    elif os.environ.get("PYTEST_XDIST_WORKER"):
        path = tmp_path_factory.getbasetemp().parent / "dofnerf-cache"
        path.mkdir(exist_ok=True)
    else:
        path = tmp_path_factory.mktemp("dofnerf-cache")
    # the compiled scatter kernel goes there too (built once per run, not into the user's ~/.cache)
    settings = {"DOFNERF_CACHE": str(path), "DOFNERF_NATIVE_CACHE": str(path / "native")}
    old = {key: os.environ.get(key) for key in settings}
    os.environ.update(settings)
    yield path
    for key, value in old.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
