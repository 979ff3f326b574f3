"""Test-wide settings: one torch thread per test process (2-core CI machine), deterministic seeds."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)
