"""The compiled CPU kernel of the scatter (``scatter_native.c``): build, load and autograd wrapper.

:func:`dofnerf.ops.scatter.scatter_defocus` uses it for CPU tensors when it is available (backend
``auto``); the torch implementation in ``scatter.py`` stays the portable path (CUDA, no C compiler) and,
with ``scatter_reference.py``, the reference the tests compare it against. Same sums, same guards (the
argument checks stay in ``scatter.py``; the kernel's gamma power and root take the floors of
``scatter.ROOT_MIN_RADIANCE`` and ``scatter._root_floor`` as arguments); the results agree with the
torch path to float rounding (a different summation order), and are deterministic: the order depends
on the shapes only, not on the thread count. :func:`native_scatter_defocus` is the whole op (power,
sums, root) in one call each way, which ``scatter_defocus`` uses; :func:`native_accumulate` the sums
alone.

Why a kernel: the torch path visits every offset of the call's reach for every pixel as whole-tensor
operations; the kernel visits only each source's own window (a pixel of radius 0.3 costs 3 x 3 however
large the reach), computes each source's weights once per offset class, and for the round aperture
with one exponential per source. It is faster at every size and radius of the scatter benchmark (a 32
px patch at max radius 5, forward + backward: about 4x; docs/benchmarks.md, "Scatter operator").

Build: on first use the C file is compiled with the system C compiler (``$CC`` or ``cc``; ``-O3
-shared -fPIC -pthread``) into ``$DOFNERF_NATIVE_CACHE`` or ``~/.cache/dofnerf/native`` (a file named by
the hash of the source, compiler and flags, written atomically; a folder that another user owns or can
write to is refused, and a per-user folder under the temporary directory is tried next), then loaded
with ctypes. If no compiler is found or the build fails, one ``notice:`` line on stderr and
:func:`native_status` say why, and ``auto`` falls back to the torch path. ``DOFNERF_SCATTER=torch`` (or ``scatter_defocus(..., backend="torch")``) turns the kernel off.
"""

from __future__ import annotations

import ctypes
import functools
import getpass
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch import Tensor

__all__ = ["native_available", "native_status", "native_accumulate", "native_scatter_defocus", "NATIVE_MAX_CHANNELS",
           "SINGLE_THREAD_WORK"]

SOURCE = Path(__file__).with_name("scatter_native.c")
CFLAGS = ("-O3", "-shared", "-fPIC", "-pthread")
BUILD_TIMEOUT_S = 180
"""Seconds the compiler may take before the build is given up (the torch path is used then)."""

NATIVE_MAX_CHANNELS = 64
"""Most channels (C of (B, H, W, C)) the kernel takes: its backward sums a source's channel gradients in
a fixed-size local array. Wider inputs use the torch path."""

SINGLE_THREAD_WORK = 1 << 18
"""Below this many (pixel, offset) visits (B H W (2 R + 1)^2 at the call's reach R) the kernel runs on
the calling thread only: starting threads (and sharing the cores with torch's idle OpenMP workers) costs
more than they save on a training patch. Crossover measured on machine A (2 cores), forward + backward:
a 24 px patch at reach 7 (130k visits) 0.42 ms on one thread against 0.63 ms on two, a 32 px patch at
reach 7 (230k) 0.97 against 0.85 ms, 48 px at reach 9 (830k) 2.2 against 1.6 ms."""

def _cache_dir() -> Path:
    env = os.environ.get("DOFNERF_NATIVE_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "dofnerf" / "native"


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc") or shutil.which("clang")


def _compiler_version(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.splitlines()[0] if out.stdout else ""


def _private_folder(folder: Path) -> None:
    """Create ``folder`` (mode 0700) or check that it is this user's and not writable by others: a shared
    library is loaded from it, so a folder another user can write to (a planted ``.so``) is refused."""
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    info = folder.stat()
    if hasattr(os, "getuid") and info.st_uid != os.getuid():
        raise RuntimeError(f"{folder} belongs to another user")
    if info.st_mode & 0o022:
        raise RuntimeError(f"{folder} is writable by other users")


def _build(cc: str, target: Path) -> None:
    """Compile SOURCE into ``target`` (atomically: a temporary file in the same folder, then renamed)."""
    fd, tmp = tempfile.mkstemp(prefix=target.stem + "-", suffix=".so.tmp", dir=target.parent)
    os.close(fd)
    try:
        proc = subprocess.run([cc, *CFLAGS, "-o", tmp, str(SOURCE), "-lm"], capture_output=True, text=True,
                              timeout=BUILD_TIMEOUT_S)
        if proc.returncode != 0:
            raise RuntimeError(f"{cc} failed on {SOURCE.name}: {proc.stderr.strip()[-500:]}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _declare(lib: ctypes.CDLL) -> None:
    p, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
    plan = [i, i, i, i, i, i, p, p, p, i, p, d, i]  # B H W C ry rx class_k class_l class_ring n offset_class rso threads
    for suffix in ("f32", "f64"):
        fwd = getattr(lib, f"dof_scatter_forward_{suffix}")
        fwd.argtypes = [p, p, p, *plan]
        fwd.restype = i
        bwd = getattr(lib, f"dof_scatter_backward_{suffix}")
        bwd.argtypes = [p, p, p, p, p, *plan]
        bwd.restype = i
        fused_fwd = getattr(lib, f"dof_defocus_forward_{suffix}")
        fused_fwd.argtypes = [p, p, p, p, p, p, d, d, d, *plan]
        fused_fwd.restype = i
        fused_bwd = getattr(lib, f"dof_defocus_backward_{suffix}")
        fused_bwd.argtypes = [p, p, p, p, p, p, p, p, p, p, d, d, d, *plan]
        fused_bwd.restype = i
    lib.dof_scatter_max_channels.restype = i


@functools.lru_cache(maxsize=1)
def _load() -> tuple[ctypes.CDLL | None, str]:
    """(library, status line); the library is None when it cannot be built or loaded (status says why)."""
    if not SOURCE.is_file():
        return None, f"kernel source {SOURCE} is missing"
    cc = _compiler()
    if cc is None:
        status = "no C compiler found ($CC, cc, gcc, clang): the torch scatter is used"
        print(f"notice: {status}", file=sys.stderr, flush=True)
        return None, status
    key = hashlib.sha1()
    key.update(SOURCE.read_bytes())
    key.update(" ".join((cc, _compiler_version(cc), *CFLAGS, platform.machine(), platform.system())).encode())
    name = f"scatter-{key.hexdigest()[:16]}.so"
    user = os.getuid() if hasattr(os, "getuid") else getpass.getuser()
    candidates = [_cache_dir() / name, Path(tempfile.gettempdir()) / f"dofnerf-native-{user}" / name]
    errors = []
    for target in candidates:
        try:
            _private_folder(target.parent)
            built = not target.is_file()
            if built:
                started = time.perf_counter()
                _build(cc, target)
                print(f"notice: compiled the scatter kernel into {target} ({time.perf_counter() - started:.1f} s, "
                      "once per machine and kernel version)", file=sys.stderr, flush=True)
            lib = ctypes.CDLL(str(target))
            _declare(lib)
            if lib.dof_scatter_max_channels() != NATIVE_MAX_CHANNELS:
                return None, f"{target} was built from another kernel version"
            return lib, f"compiled kernel {target}"
        except (OSError, RuntimeError, subprocess.SubprocessError, AttributeError) as exc:
            errors.append(f"{target}: {exc}")
    status = "could not build the scatter kernel (" + "; ".join(errors) + "): the torch scatter is used"
    print(f"notice: {status}", file=sys.stderr, flush=True)
    return None, status


def native_available() -> bool:
    """Whether the compiled kernel is built and loaded (builds it on the first call)."""
    return _load()[0] is not None


def native_status() -> str:
    """One line: the loaded kernel's file, or why it is not available."""
    return _load()[1]


@functools.lru_cache(maxsize=256)
def _plan_arrays(reach_y: int, reach_x: int, blades: int | None, rotation: float):
    """The offset plan of ``scatter._offset_plan`` as the kernel's arrays: per class k, l (float64) and
    ring (int32), sorted by ring; and the class of every offset, a (2 ry + 1, 2 rx + 1) int32 table."""
    from .scatter import _offset_plan

    plan = _offset_plan(reach_y, reach_x, blades, rotation)
    rings = [c[2] for c in plan]
    if rings != sorted(rings):  # the kernel takes the first classes up to a source's window
        raise AssertionError("offset plan not sorted by ring")
    class_k = torch.tensor([c[0] for c in plan], dtype=torch.float64)
    class_l = torch.tensor([c[1] for c in plan], dtype=torch.float64)
    class_ring = torch.tensor(rings, dtype=torch.int32)
    table = torch.full((2 * reach_y + 1, 2 * reach_x + 1), -1, dtype=torch.int32)
    for index, (_, _, _, offsets) in enumerate(plan):
        for dy, dx in offsets:
            table[dy + reach_y, dx + reach_x] = index
    if bool((table < 0).any()):
        raise AssertionError("offset plan does not cover its reach")
    return class_k, class_l, class_ring, table.contiguous()


def _threads(shape: torch.Size, reach_y: int, reach_x: int) -> int:
    B, H, W = shape[:3]
    work = B * H * W * (2 * reach_y + 1) * (2 * reach_x + 1)
    return 1 if work < SINGLE_THREAD_WORK else max(1, torch.get_num_threads())


def _plan_args(shape, reach_y, reach_x, aperture, threads):
    from .scatter import RADIUS_SQ_OFFSET

    class_k, class_l, class_ring, table = _plan_arrays(reach_y, reach_x, *aperture)
    B, H, W, C = shape
    return (B, H, W, C, reach_y, reach_x, class_k.data_ptr(), class_l.data_ptr(), class_ring.data_ptr(),
            class_k.numel(), table.data_ptr(), RADIUS_SQ_OFFSET, threads)


def _suffix(dtype: torch.dtype) -> str:
    return {torch.float32: "f32", torch.float64: "f64"}[dtype]


def _check_rc(rc: int) -> None:
    """The kernel's return code: 0 fine, 1 out of memory, 2 a channel count it does not take."""
    if rc == 1:
        raise MemoryError("scatter kernel: out of memory for its work buffers")
    if rc != 0:
        raise ValueError(f"scatter kernel: takes 1 to {NATIVE_MAX_CHANNELS} channels (return code {rc})")


class _NativeScatterAccumulate(torch.autograd.Function):
    """(linear (B,H,W,C), r (B,H,W)) -> (B,H,W,C+1): [sum_i w_ij C_i, sum_i w_ij] per target j.

    The same function as ``scatter._ScatterAccumulate`` (its docstring has the backward's formulas),
    computed by the kernel. Saves only the two inputs; the backward recomputes the weights.
    """

    @staticmethod
    def forward(ctx, linear: Tensor, r: Tensor, aperture: tuple, reach_y: int, reach_x: int):
        lib = _load()[0]
        linear_c, r_c = linear.contiguous(), r.contiguous()
        B, H, W, C = linear_c.shape
        out = torch.zeros((B, H, W, C + 1), dtype=linear.dtype)
        args = _plan_args(linear_c.shape, reach_y, reach_x, aperture, _threads(linear_c.shape, reach_y, reach_x))
        rc = getattr(lib, f"dof_scatter_forward_{_suffix(linear.dtype)}")(
            linear_c.data_ptr(), r_c.data_ptr(), out.data_ptr(), *args)
        _check_rc(rc)
        ctx.save_for_backward(linear_c, r_c)
        ctx.plan = (aperture, reach_y, reach_x)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_acc: Tensor):
        linear, r = ctx.saved_tensors
        aperture, reach_y, reach_x = ctx.plan
        need_lin, need_r = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        if not (need_lin or need_r):
            return None, None, None, None, None
        lib = _load()[0]
        g = grad_acc.contiguous()
        grad_lin = torch.empty_like(linear) if need_lin else None
        grad_r = torch.empty_like(r) if need_r else None
        args = _plan_args(linear.shape, reach_y, reach_x, aperture, _threads(linear.shape, reach_y, reach_x))
        rc = getattr(lib, f"dof_scatter_backward_{_suffix(linear.dtype)}")(
            linear.data_ptr(), r.data_ptr(), g.data_ptr(),
            grad_lin.data_ptr() if need_lin else None, grad_r.data_ptr() if need_r else None, *args)
        _check_rc(rc)
        return grad_lin, grad_r, None, None, None


class _NativeScatterDefocus(torch.autograd.Function):
    """(radiance (B,H,W,C), signed defocus S (B,H,W)) -> (B,H,W,C): the whole of ``scatter_defocus``
    (power, sums, root) in one kernel call each way.

    The same function as ``scatter._from_linear(acc(scatter._to_linear(radiance), |S|))``, with the same
    guards (``ROOT_MIN_RADIANCE`` on the radiance before a power gamma < 1 and ``scatter._root_floor`` on
    the normalised value before the root); on a training patch the dozen small tensor operations around
    the sums (each with its autograd node) cost more than the sums themselves. Saves the inputs, the
    powered radiance, |S|, the sums and the output.
    """

    @staticmethod
    def forward(ctx, radiance: Tensor, defocus: Tensor, gamma: float, aperture: tuple, reach_y: int, reach_x: int):
        from .scatter import ROOT_MIN_RADIANCE, _root_floor

        lib = _load()[0]
        radiance_c, defocus_c = radiance.contiguous(), defocus.contiguous()
        B, H, W, C = radiance_c.shape
        linear = torch.empty_like(radiance_c)
        r = torch.empty_like(defocus_c)
        acc = torch.empty((B, H, W, C + 1), dtype=radiance.dtype)
        out = torch.empty_like(radiance_c)
        floors = (float(gamma), ROOT_MIN_RADIANCE, _root_floor(float(gamma), radiance.dtype))
        args = _plan_args(radiance_c.shape, reach_y, reach_x, aperture, _threads(radiance_c.shape, reach_y, reach_x))
        rc = getattr(lib, f"dof_defocus_forward_{_suffix(radiance.dtype)}")(
            radiance_c.data_ptr(), defocus_c.data_ptr(), linear.data_ptr(), r.data_ptr(), acc.data_ptr(),
            out.data_ptr(), *floors, *args)
        _check_rc(rc)
        ctx.save_for_backward(radiance_c, defocus_c, linear, r, acc, out)
        ctx.plan = (floors, aperture, reach_y, reach_x)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out: Tensor):
        radiance, defocus, linear, r, acc, out = ctx.saved_tensors
        floors, aperture, reach_y, reach_x = ctx.plan
        need_radiance, need_defocus = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        if not (need_radiance or need_defocus):
            return None, None, None, None, None, None
        lib = _load()[0]
        g = grad_out.contiguous()
        g_acc = torch.empty_like(acc)
        grad_radiance = torch.empty_like(radiance) if need_radiance else None
        grad_defocus = torch.empty_like(defocus) if need_defocus else None
        args = _plan_args(radiance.shape, reach_y, reach_x, aperture, _threads(radiance.shape, reach_y, reach_x))
        rc = getattr(lib, f"dof_defocus_backward_{_suffix(radiance.dtype)}")(
            radiance.data_ptr(), defocus.data_ptr(), linear.data_ptr(), r.data_ptr(), acc.data_ptr(),
            out.data_ptr(), g.data_ptr(), g_acc.data_ptr(),
            grad_radiance.data_ptr() if need_radiance else None, grad_defocus.data_ptr() if need_defocus else None,
            *floors, *args)
        _check_rc(rc)
        return grad_radiance, grad_defocus, None, None, None, None


def native_scatter_defocus(radiance: Tensor, defocus: Tensor, gamma: float, aperture: tuple, reach_y: int,
                           reach_x: int) -> Tensor:
    """``scatter_defocus`` of checked CPU tensors by the kernel: power, sums and root in one call each way
    (see :class:`_NativeScatterDefocus`); ``aperture``, ``reach_y``, ``reach_x`` as for
    :func:`native_accumulate`. Needs :func:`native_available`."""
    return _NativeScatterDefocus.apply(radiance, defocus, float(gamma), aperture, reach_y, reach_x)


def native_accumulate(linear: Tensor, r: Tensor, aperture: tuple, reach_y: int, reach_x: int) -> Tensor:
    """The kernel's (B, H, W, C + 1) sums for CPU tensors (see :class:`_NativeScatterAccumulate`).

    ``aperture`` is (blades or None, rotation in radians); reach_y, reach_x the call's window half-widths
    (``scatter._plan_for``). Needs :func:`native_available`.

    Example: the same sums as the torch path (here with radius 2 everywhere, reach 3)::

        >>> from dofnerf.ops.scatter import _ScatterAccumulate
        >>> linear, r = torch.rand(1, 8, 8, 3, dtype=torch.float64), torch.full((1, 8, 8), 2.0, dtype=torch.float64)
        >>> if native_available():
        ...     native = native_accumulate(linear, r, (None, 0.0), 3, 3)
        ... else:  # no C compiler: the torch path is all there is
        ...     native = _ScatterAccumulate.apply(linear, r, (None, 0.0), 3, 3)
        >>> bool(torch.allclose(native, _ScatterAccumulate.apply(linear, r, (None, 0.0), 3, 3), atol=1e-12))
        True
    """
    return _NativeScatterAccumulate.apply(linear, r, aperture, reach_y, reach_x)
