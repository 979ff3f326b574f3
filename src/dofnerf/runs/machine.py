"""Facts about the machine a run trains on: device choice and name, threads, peak memory, git commit."""

from __future__ import annotations

import os
import platform
import resource
import subprocess
from pathlib import Path
from typing import Optional

import torch

#: Most torch threads a run takes when ``threads`` is null (more rarely help the small CPU batches).
DEFAULT_MAX_THREADS = 8


def pick_device(name: str) -> str:
    """``auto`` -> ``cuda`` when available, else ``cpu``; any other name as it is."""
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return name


def set_threads(threads: Optional[int]) -> None:
    """torch's CPU threads: ``threads``, or min(cpu count, :data:`DEFAULT_MAX_THREADS`) when None."""
    if threads is None:
        threads = max(1, min(os.cpu_count() or 1, DEFAULT_MAX_THREADS))
    torch.set_num_threads(int(threads))


def git_commit() -> Optional[str]:
    """The commit of the dofnerf source tree, or None outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def peak_memory_mb(device: torch.device) -> float:
    """Peak memory of this process in MiB: CUDA's largest allocation, else the resident set (Linux)."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux; the platform's processor name elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_name(device: torch.device) -> str:
    """``<CUDA device name>`` or ``cpu (<CPU model>, <N> threads)``."""
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return f"cpu ({cpu_model()}, {torch.get_num_threads()} threads)"
