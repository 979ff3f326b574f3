"""The compiled scatter kernel: threads and bands give the same bits, the reference on tall images,
the build into its cache, and the fallback to the torch path without a compiler."""

import os
from pathlib import Path

import pytest
import torch

import dofnerf.ops.scatter_native as native
from dofnerf.errors import ConfigError
from dofnerf.ops.scatter import backend_setting, resolve_backend, scatter_defocus
from dofnerf.ops.scatter_reference import scatter_defocus_reference

F64 = torch.float64

@pytest.fixture
def needs_kernel():
    """Skip without the compiled kernel (asked at test time, after conftest points its build at the
    test run's cache, never at collection)."""
    if not native.native_available():
        pytest.skip(native.native_status())


@pytest.fixture
def fresh_load():
    """Forget the loaded kernel before and after the test (it is rebuilt or reloaded on next use)."""
    native._load.cache_clear()
    yield
    native._load.cache_clear()


def _inputs(seed, B, H, W, C, max_r, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    rad = 0.05 + torch.rand(B, H, W, C, generator=g, dtype=F64)
    S = (torch.rand(B, H, W, generator=g, dtype=F64) * 2 - 1) * max_r
    return rad.to(dtype), S.to(dtype)


def _run(rad, S, **kw):
    a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()
    y = scatter_defocus(a, b, gamma=2, backend="native", **kw)
    (y * torch.linspace(0.1, 1, y.numel(), dtype=y.dtype).reshape(y.shape)).sum().backward()
    return y.detach(), a.grad, b.grad


@pytest.mark.usefixtures("needs_kernel")
@pytest.mark.parametrize("shape", [(1, 75, 41, 3), (5, 20, 23, 3), (2, 40, 30, 5)])
def test_same_bits_on_any_thread_count(monkeypatch, shape):
    """Images taller than the band (75, 40 rows: banded forward) and a batch of small ones (threads over
    images): 1, 2 and 3 threads give identical forward and backward bits."""
    monkeypatch.setattr(native, "SINGLE_THREAD_WORK", 0)  # threads even on these small inputs
    rad, S = _inputs(1, *shape, max_r=6.5)
    runs = []
    for threads in (1, 2, 3):
        torch.set_num_threads(threads)
        runs.append(_run(rad, S))
    for other in runs[1:]:
        for x, y in zip(runs[0], other):
            assert torch.equal(x, y)


@pytest.mark.usefixtures("needs_kernel")
@pytest.mark.parametrize("blades", [None, 6])
def test_tall_image_matches_reference(monkeypatch, blades):
    """The banded forward (bands of 32 source rows, each with its reach of rows above and below) and the
    backward against the float64 reference and the plain-autograd gather."""
    monkeypatch.setattr(native, "SINGLE_THREAD_WORK", 0)
    torch.set_num_threads(2)
    rad, S = _inputs(2, 1, 70, 9, 3, max_r=7.5, dtype=F64)
    y, grad_rad, grad_S = _run(rad, S, blades=blades, rotation=0.3)
    ref = scatter_defocus_reference(rad, S, gamma=2, blades=blades, rotation=0.3)
    torch.testing.assert_close(y, ref, rtol=0, atol=1e-10)
    a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()
    t = scatter_defocus(a, b, gamma=2, blades=blades, rotation=0.3, backend="torch")
    (t * torch.linspace(0.1, 1, t.numel(), dtype=F64).reshape(t.shape)).sum().backward()
    torch.testing.assert_close(grad_rad, a.grad, rtol=0, atol=1e-10)
    torch.testing.assert_close(grad_S, b.grad, rtol=0, atol=1e-10)


@pytest.mark.usefixtures("needs_kernel")
def test_float32_agrees_with_the_torch_path():
    rad, S = _inputs(3, 2, 24, 24, 3, max_r=5.9)
    ours = _run(rad, S)
    a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()
    t = scatter_defocus(a, b, gamma=2, backend="torch")
    (t * torch.linspace(0.1, 1, t.numel()).reshape(t.shape)).sum().backward()
    for x, y in zip(ours, (t.detach(), a.grad, b.grad)):
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-6)


@pytest.mark.usefixtures("needs_kernel")
def test_one_sided_gradients_equal_the_full_ones():
    """The backward with one input's gradient only (the lens search's and the in-focus paths') gives
    that gradient as the backward with both."""
    rad, S = _inputs(4, 1, 10, 12, 3, max_r=3.0)
    a = rad.clone().requires_grad_()
    scatter_defocus(a, S, gamma=2, backend="native").sum().backward()  # defocus without grad
    b = S.clone().requires_grad_()
    scatter_defocus(rad, b, gamma=2, backend="native").sum().backward()  # radiance without grad
    a2, b2 = rad.clone().requires_grad_(), S.clone().requires_grad_()
    scatter_defocus(a2, b2, gamma=2, backend="native").sum().backward()
    assert torch.equal(a.grad, a2.grad) and torch.equal(b.grad, b2.grad)


def test_no_compiler_falls_back_to_torch(monkeypatch, fresh_load, capsys):
    monkeypatch.setattr(native, "_compiler", lambda: None)
    assert not native.native_available()
    assert "no C compiler" in native.native_status()
    assert capsys.readouterr().err.count("notice: no C compiler") == 1  # said once, not per call
    rad, S = _inputs(5, 1, 6, 7, 3, max_r=2.5, dtype=F64)
    monkeypatch.delenv("DOFNERF_SCATTER", raising=False)
    torch.testing.assert_close(scatter_defocus(rad, S, gamma=2), scatter_defocus_reference(rad, S, gamma=2),
                               rtol=0, atol=1e-10)
    with pytest.raises(RuntimeError, match="native.*no C compiler"):
        scatter_defocus(rad, S, gamma=2, backend="native")
    monkeypatch.setenv("DOFNERF_SCATTER", "native")
    with pytest.raises(ConfigError, match="DOFNERF_SCATTER=native"):  # a user's setting: one error line
        scatter_defocus(rad, S, gamma=2)


def test_failed_build_leaves_no_file_and_falls_back(monkeypatch, tmp_path, fresh_load, capsys):
    if native._compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("DOFNERF_NATIVE_CACHE", str(tmp_path / "native"))
    monkeypatch.setattr(native, "CFLAGS", ("-O3", "-shared", "-fPIC", "--no-such-flag"))
    monkeypatch.setattr(native.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    assert not native.native_available()
    assert "could not build the scatter kernel" in native.native_status()
    assert "--no-such-flag" in capsys.readouterr().err
    leftovers = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert leftovers == []
    assert resolve_backend(None, torch.device("cpu"), 3) == "torch"


def test_build_goes_to_the_cache_folder(monkeypatch, tmp_path, fresh_load, capsys):
    if native._compiler() is None:
        pytest.skip("no C compiler")
    cache = tmp_path / "native"
    monkeypatch.setenv("DOFNERF_NATIVE_CACHE", str(cache))
    assert native.native_available(), native.native_status()
    built = sorted(p.name for p in cache.iterdir())
    assert len(built) == 1 and built[0].startswith("scatter-") and built[0].endswith(".so")
    assert str(cache) in native.native_status()
    assert f"notice: compiled the scatter kernel into {cache}" in capsys.readouterr().err
    native._load.cache_clear()
    assert native.native_available()  # loaded from the cache: no second build, no notice
    assert capsys.readouterr().err == ""


def test_backend_names_are_checked(monkeypatch):
    rad, S = _inputs(6, 1, 4, 4, 3, max_r=1.0)
    with pytest.raises(ValueError, match="backend must be one of auto, native, torch, got 'fast'"):
        scatter_defocus(rad, S, gamma=2, backend="fast")
    monkeypatch.setenv("DOFNERF_SCATTER", "gpu")
    with pytest.raises(ConfigError, match="DOFNERF_SCATTER must be one of auto, native, torch, got 'gpu'"):
        scatter_defocus(rad, S, gamma=2)
    with pytest.raises(ConfigError, match="got 'gpu'"):
        backend_setting()
    monkeypatch.setenv("DOFNERF_SCATTER", "torch")
    assert backend_setting() == "torch"


def test_too_many_channels_use_the_torch_path(monkeypatch):
    """NATIVE_MAX_CHANNELS guards the backward's fixed-size channel array: wider inputs go to torch."""
    rad, S = _inputs(7, 1, 5, 6, native.NATIVE_MAX_CHANNELS + 1, max_r=2.0, dtype=F64)
    assert resolve_backend("auto", torch.device("cpu"), rad.shape[-1]) == "torch"
    torch.testing.assert_close(scatter_defocus(rad, S, gamma=2, backend="auto"),
                               scatter_defocus_reference(rad, S, gamma=2), rtol=0, atol=1e-10)
    with pytest.raises(RuntimeError, match="at most 64 channels"):
        scatter_defocus(rad, S, gamma=2, backend="native")


def test_cuda_tensors_use_the_torch_path():
    assert resolve_backend("auto", torch.device("cuda"), 3) == "torch"
    with pytest.raises(RuntimeError, match="CPU only"):
        resolve_backend("native", torch.device("cuda"), 3)


def test_a_folder_others_can_write_to_is_not_loaded_from(monkeypatch, tmp_path, fresh_load, capsys):
    """The kernel is a shared library: a cache folder writable by other users is refused (one could plant a
    library there), and the per-user folder under the temporary directory is used instead."""
    if native._compiler() is None:
        pytest.skip("no C compiler")
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv("DOFNERF_NATIVE_CACHE", str(shared))
    monkeypatch.setattr(native.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    assert native.native_available(), native.native_status()
    assert list(shared.iterdir()) == []
    assert str(tmp_path / "tmp") in native.native_status()


def _composed(rad, S, gamma, blades=None):
    """The op as the torch path composes it around the kernel's sums: power, sums, root as tensor ops."""
    from dofnerf.ops.scatter import _check_inputs, _from_linear, _plan_for, _to_linear

    aperture, ry, rx = _plan_for(S, _check_inputs(rad, S, gamma, blades, 0.0), blades, 0.0)
    acc = native.native_accumulate(_to_linear(rad, gamma), S.abs(), aperture, ry, rx)
    C = rad.shape[-1]
    return _from_linear(acc[..., :C], acc[..., C:], gamma)


@pytest.mark.usefixtures("needs_kernel")
@pytest.mark.parametrize("dtype", [torch.float32, F64])
@pytest.mark.parametrize("gamma", [1.0, 2.0, 4.0, 2.2, 0.5])
def test_the_fused_op_equals_power_sums_and_root_composed(dtype, gamma):
    """The one-call op (power, sums and root in the kernel) against the same sums with the power and
    the root as tensor operations: values and both gradients, on a patch with black pixels (the radiance
    floor of gamma < 1), an all-black band (the root floor: no gradient below it) and radii of 0."""
    rad, S = _inputs(5, 2, 16, 18, 3, max_r=4.5, dtype=dtype)
    # a black band of 8 columns with radii under 1 px: the windows of its first 3 columns hold black
    # sources only (the largest radius outside, 4.5 px, reaches 5 columns into it)
    rad[0, :, :8] = 0.0
    S[0, :, :8] = S[0, :, :8].clamp(-0.8, 0.8)
    rad[1, 8, ::3, 1] = 0.0
    S[1, 4, ::2] = 0.0
    weights = torch.linspace(-1, 1, rad.numel(), dtype=dtype).reshape(rad.shape)
    results = []
    for op in (lambda a, b: scatter_defocus(a, b, gamma=gamma, backend="native"), lambda a, b: _composed(a, b, gamma)):
        a, b = rad.clone().requires_grad_(), S.clone().requires_grad_()
        y = op(a, b)
        (y * weights).sum().backward()
        results.append((y.detach(), a.grad, b.grad))
    tol = dict(rtol=1e-5, atol=1e-6) if dtype == torch.float32 else dict(rtol=1e-10, atol=1e-12)
    for fused, composed in zip(*results):
        # finite: without the root floor, x^(1/gamma) at x = 0 gives 0 / 0 in the backward
        assert torch.isfinite(fused).all()
        torch.testing.assert_close(fused, composed, **tol)


@pytest.mark.usefixtures("needs_kernel")
def test_the_kernel_refuses_a_channel_count_it_cannot_hold():
    """MAX_CHANNELS in the C file guards the backward's local array even when called directly."""
    lib = native._load()[0]
    C = native.NATIVE_MAX_CHANNELS + 1
    lin, r = torch.rand(1, 4, 4, C), torch.rand(1, 4, 4)
    out = torch.zeros(1, 4, 4, C + 1)
    args = native._plan_args(lin.shape, 1, 1, (None, 0.0), 1)
    rc = lib.dof_scatter_forward_f32(lin.data_ptr(), r.data_ptr(), out.data_ptr(), *args)
    assert rc == 2 and torch.equal(out, torch.zeros_like(out))
    y = torch.zeros(1, 4, 4, C)
    rc = lib.dof_defocus_forward_f32(lin.data_ptr(), r.data_ptr(), torch.empty_like(lin).data_ptr(),
                                     torch.empty_like(r).data_ptr(), out.data_ptr(), y.data_ptr(), 2.0, 1e-5, 1e-10,
                                     *args)
    assert rc == 2 and torch.equal(y, torch.zeros_like(y))
    with pytest.raises(ValueError, match="takes 1 to 64 channels"):
        native._check_rc(rc)
    with pytest.raises(MemoryError):
        native._check_rc(1)


ASAN_SCRIPT = r'''
import ctypes, sys, torch
import dofnerf.ops.scatter_native as sn
lib = ctypes.CDLL(sys.argv[1]); sn._declare(lib)
sn._load = lambda: (lib, "AddressSanitizer build")
from dofnerf.ops.scatter import scatter_defocus
from dofnerf.ops.scatter_reference import scatter_defocus_reference
torch.manual_seed(0)
# (B, H, W, C, largest |S|, blades): patches, tall images (bands), one pixel, one row, radii past the image
# and past the split exponent's range (r = 100: one exponential per class)
cases = [(1, 24, 24, 3, 5.5, None), (3, 40, 37, 6, 7.2, None), (2, 70, 50, 3, 3.3, 6), (1, 5, 5, 3, 20.0, None),
         (1, 1, 1, 3, 2.5, None), (2, 1, 9, 1, 3.0, None), (1, 97, 3, 2, 40.0, 5), (1, 66, 40, 3, 100.0, None)]
sn.SINGLE_THREAD_WORK = 0
for threads in (1, 3):
    torch.set_num_threads(threads)
    for dtype in (torch.float32, torch.float64):
        for B, H, W, C, rmax, blades in cases:
            rad = torch.rand(B, H, W, C, dtype=dtype).requires_grad_()
            d = ((torch.rand(B, H, W, dtype=dtype) * 2 - 1) * rmax).requires_grad_()
            y = scatter_defocus(rad, d, gamma=2.0, blades=blades, backend="native")
            y.square().sum().backward()
            lin, r = rad.detach().square().requires_grad_(), d.detach().abs().requires_grad_()
            aperture, ry, rx = (None if blades is None else blades, 0.0), min(int(rmax) + 1, H - 1), min(int(rmax) + 1, W - 1)
            sn.native_accumulate(lin, r, aperture, ry, rx).square().sum().backward()  # the sums-only entry points
            if dtype == torch.float64 and B * H * W <= 2000:
                ref = scatter_defocus_reference(rad.detach(), d.detach(), gamma=2.0, blades=blades)
                assert torch.allclose(y.detach(), ref, atol=1e-10), (B, H, W, C, rmax, blades)
print("clean")
'''


@pytest.mark.slow
def test_the_kernel_is_clean_under_address_sanitizer(tmp_path):
    """The kernel built with -fsanitize=address runs forward and backward on the hard shapes with 1 and 3
    threads: any out-of-bounds read or write ends the process with AddressSanitizer's report."""
    import subprocess
    import sys

    cc = native._compiler()
    if cc is None:
        pytest.skip("no C compiler")
    runtime = subprocess.run([cc, "-print-file-name=libasan.so"], capture_output=True, text=True).stdout.strip()
    if not runtime or not Path(runtime).is_file():
        pytest.skip("no AddressSanitizer runtime (libasan) for this compiler")
    lib = tmp_path / "scatter_asan.so"
    build = subprocess.run([cc, "-O1", "-g", "-fsanitize=address", "-fno-omit-frame-pointer", "-shared", "-fPIC",
                            "-pthread", "-o", str(lib), str(native.SOURCE), "-lm"], capture_output=True, text=True)
    if build.returncode != 0:
        pytest.skip(f"the AddressSanitizer build failed: {build.stderr.strip()[-300:]}")
    script = tmp_path / "asan_check.py"
    script.write_text(ASAN_SCRIPT)
    env = {**os.environ, "LD_PRELOAD": str(Path(runtime).resolve()), "ASAN_OPTIONS": "detect_leaks=0"}
    run = subprocess.run([sys.executable, str(script), str(lib)], capture_output=True, text=True, env=env, timeout=600)
    assert run.returncode == 0 and run.stdout.strip().endswith("clean"), run.stderr[-3000:]
