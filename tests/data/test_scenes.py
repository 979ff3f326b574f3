"""Built-in scene generator: optics (CoC, pinhole limit, depth), determinism, layout, bad input."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest
import torch

from dofnerf.data.llff_format import decode_poses_bounds
from dofnerf.data.scenes import catalog, generate, geometry, synthetic, textures, thinlens
from dofnerf.data.scenes.catalog import SCENE_NAMES, get_scene_spec
from dofnerf.data.scenes.generate import builtin_scene_path, generate_scene, scene_cameras
from dofnerf.data.scenes.geometry import CompiledScene, Quad, Sphere, trace_reference
from dofnerf.data.scenes.thinlens import Camera, ThinLens, render, render_adaptive, render_depth
from dofnerf.errors import ConfigError, DataError
from dofnerf.testing.cli import run_cli

TINY = dict(width=16, height=12, num_views=3, lens_samples=16, aa_samples=4)

IDENTITY = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0))


def _hashes(folder):
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


# ----------------------------------------------------------------------------------------- optics


def _edge_fraction(a: np.ndarray) -> np.ndarray:
    """Fraction of the unit disc with x < a."""
    a = np.clip(a, -1.0, 1.0)
    return 0.5 + (a * np.sqrt(1 - a * a) + np.arcsin(a)) / math.pi


def _edge_profile(radius: float, columns: np.ndarray, edge_u: float) -> np.ndarray:
    """Expected pixel values of a white half-plane (left) blurred by a disc of ``radius`` px, box pixels."""
    sub = (np.arange(64) + 0.5) / 64
    u = columns[:, None] + sub[None, :] - edge_u
    if radius < 1e-6:
        return (u < 0).mean(1)
    return _edge_fraction(-u / radius).mean(1)


@pytest.mark.parametrize("depth,focus", [(2.0, 6.0), (6.0, 2.0), (3.0, 3.6), (4.0, 4.0)])
def test_coc_radius_in_render_matches_thin_lens(depth, focus):
    """A fronto-parallel white half-plane at depth z seen with focus F: the measured disc radius of the
    blurred edge is K |1/z - 1/F| within half a pixel."""
    width, height = 48, 8
    f = 40.0
    lens = ThinLens(aperture_diameter=0.8, focus_distance=focus)
    half_plane = Quad((-50.0, -50.0, -depth), (50.0, 0.0, 0.0), (0.0, 100.0, 0.0), None, color=(1.0, 1.0, 1.0))
    scene = CompiledScene([half_plane], f)
    camera = Camera(IDENTITY, f, width, height)
    image = render(scene, camera, lens, 256, seed=3)
    profile = image[..., 0].double().mean(0).numpy()  # linear radiance, averaged over rows
    columns = np.arange(width, dtype=np.float64)
    candidates = np.arange(0.0, 20.0, 0.01)
    errors = [np.square(_edge_profile(r, columns, width / 2.0) - profile).sum() for r in candidates]
    measured = candidates[int(np.argmin(errors))]
    expected = lens.coc_slope_px(f) * abs(1.0 / depth - 1.0 / focus)
    assert abs(measured - expected) < 0.5, (measured, expected)


def test_coc_slope_is_focal_times_half_aperture():
    assert ThinLens(0.3, 2.0).coc_slope_px(100.0) == pytest.approx(15.0)


def _small_cards(width=32, height=24):
    spec = get_scene_spec("cards")
    cam = scene_cameras(spec, width, height, 24)[7]
    return spec, cam, CompiledScene(spec.primitives, cam.focal_px)


def test_all_in_focus_equals_zero_aperture_limit():
    spec, cam, scene = _small_cards()
    pinhole = render(scene, cam, None, 16, seed=5)
    zero = render(scene, cam, ThinLens(0.0, spec.focus_obj), 16, seed=5)
    assert torch.equal(pinhole, zero)
    tiny = render(scene, cam, ThinLens(1e-5, spec.focus_obj), 16, seed=5)
    assert (tiny - pinhole).abs().mean() < 1e-3
    wide = render(scene, cam, ThinLens(spec.aperture_diameter, spec.focus_obj), 16, seed=5)
    assert (wide - pinhole).abs().mean() > 1e-2  # and the real aperture does blur


def test_depth_map_matches_geometry():
    width, height, f = 40, 30, 36.0
    floor_y, card_z = -1.0, 5.0
    prims = [Quad((-20.0, floor_y, 0.5), (40.0, 0.0, 0.0), (0.0, 0.0, -40.0), None),  # floor y = -1
             Quad((-0.5, 0.0, -card_z), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), None),
             Sphere((1.5, 1.0, -6.0), 0.8, None)]
    scene = CompiledScene(prims, f)
    cam = Camera(IDENTITY, f, width, height)
    depth = render_depth(scene, cam).double()
    rows = np.arange(height) + 0.5
    for i in range(height // 2 + 1, height):  # rows below the horizon that see the floor at column 0
        expected = -floor_y * f / (rows[i] - height / 2)
        assert depth[i, 0].item() == pytest.approx(expected, rel=1e-5)
    # card: pixel (row, col) whose centre ray hits x in [-0.5, 0.5], y in [0, 1] at z = 5
    col = int(width / 2)  # x = 0.5 px * 5 / 36 inside the card
    row = int(height / 2) - 2  # y = 1.5 px * 5 / 36 = 0.21
    assert depth[row, col].item() == pytest.approx(card_z, rel=1e-6)
    # sphere: the ray through the projection of its centre hits the front at z = 6 - 0.8 (approximately
    # the pixel centre, so use the exact ray-sphere solution for that pixel)
    u, v = width / 2 + 1.5 * f / 6.0, height / 2 - 1.0 * f / 6.0
    j, i = int(u), int(v)
    d = np.array([(j + 0.5 - width / 2) / f, -(i + 0.5 - height / 2) / f, -1.0])
    t, k = trace_reference(prims, (0.0, 0.0, 0.0), d)
    assert k == 2 and depth[i, j].item() == pytest.approx(t, rel=1e-5)


def test_trace_matches_python_reference():
    rng = np.random.default_rng(0)
    prims = list(get_scene_spec("cards").primitives) + list(get_scene_spec("floor").primitives)
    scene = CompiledScene(prims, 100.0)
    origins = rng.uniform(-0.3, 0.3, (300, 3)) * np.array([1, 1, 0])
    dirs = np.concatenate([rng.uniform(-0.6, 0.6, (300, 2)), -np.ones((300, 1))], axis=1)
    t, index, _ = scene.trace(torch.tensor(origins, dtype=torch.float64), torch.tensor(dirs, dtype=torch.float64))
    for r in range(300):
        t_ref, k_ref = trace_reference(prims, origins[r], dirs[r])
        assert int(index[r]) == k_ref
        if k_ref >= 0:
            assert float(t[r]) == pytest.approx(t_ref, rel=1e-9)


def test_ray_t_min_rejects_self_hit_and_parallel_rays_miss():
    card = Quad((-1.0, -1.0, -2.0), (2.0, 0.0, 0.0), (0.0, 2.0, 0.0), None)
    on_surface = torch.tensor([[0.0, 0.0, -2.0]])
    t, hit, _, _ = geometry.intersect_quad(card, on_surface, torch.tensor([[0.0, 0.0, -1.0]]))
    assert not hit.any() and math.isinf(float(t[0]))
    t, hit, _, _ = geometry.intersect_quad(card, torch.zeros(1, 3), torch.tensor([[1.0, 0.0, 0.0]]))
    assert not hit.any() and not torch.isnan(t).any()
    slanted = Quad((-1.0, -1.0, -2.0), (2.0, 0.0, 0.0), (0.0, 1.0, -1.0), None)  # general path
    t, hit, _, _ = geometry.intersect_quad(slanted, torch.zeros(1, 3), torch.tensor([[1.0, 1.0, 1.0]]))
    assert not hit.any() and not torch.isnan(t).any()


def test_concentric_disk_is_uniform_on_the_disk():
    gen = torch.Generator().manual_seed(0)
    square = thinlens.stratified_unit_square(200, 64, gen)
    disk = thinlens.concentric_disk(square)
    r2 = (disk**2).sum(-1)
    assert r2.max() <= 1.0 + 1e-12
    assert r2.mean().item() == pytest.approx(0.5, abs=0.01)  # E[r^2] = 1/2 for a uniform disk
    assert thinlens.concentric_disk(torch.tensor([[0.5, 0.5]])).abs().max() == 0  # centre, no 0/0


def test_non_square_sample_counts_are_stratified_per_axis():
    square = thinlens.stratified_unit_square(3, 10, torch.Generator().manual_seed(1))
    strata = torch.sort((square[..., 0] * 10).floor(), dim=1).values
    assert torch.equal(strata, torch.arange(10, dtype=strata.dtype).expand(3, 10))


def test_adaptive_render_agrees_with_full_render():
    spec, cam, scene = _small_cards(24, 18)
    lens = ThinLens(spec.aperture_diameter, spec.focus_bak)
    full = render(scene, cam, lens, 256, seed=1)
    adaptive, frac = render_adaptive(scene, cam, lens, 256, seed=2)
    assert 0.0 < frac < 1.0
    assert (textures.linear_to_srgb(full) - textures.linear_to_srgb(adaptive)).abs().mean() < 2.0 / 255


def test_culling_does_not_change_the_image():
    spec, cam, scene = _small_cards(24, 18)
    lens = ThinLens(spec.aperture_diameter, spec.focus_obj)
    culled = render(scene, cam, lens, 16, seed=4)
    saved = thinlens.screen_row_bounds
    try:
        thinlens.screen_row_bounds = lambda s, c, l: np.tile([-np.inf, np.inf], (len(s.primitives), 1))
        uncull = render(scene, cam, lens, 16, seed=4)
    finally:
        thinlens.screen_row_bounds = saved
    assert torch.equal(culled, uncull)


def test_srgb_round_trip_and_linear_segment():
    x = torch.linspace(0, 1, 1001, dtype=torch.float64)
    assert torch.allclose(textures.linear_to_srgb(textures.srgb_to_linear(x)), x, atol=1e-12)
    assert float(textures.srgb_to_linear(torch.tensor(textures.SRGB_LINEAR_THRESHOLD, dtype=torch.float64))) == \
        pytest.approx(textures.SRGB_LINEAR_THRESHOLD / 12.92)


def test_every_texture_loads_without_network():
    for name in textures.TEXTURE_LOADERS:
        tex = textures.load_texture(name, max_width=32)
        assert tex.ndim == 3 and tex.shape[2] == 3 and tex.shape[1] <= 32 and 0 <= tex.min() and tex.max() <= 1


# -------------------------------------------------------------------------------------- catalogue


def test_catalogue_names_and_unknown_name():
    assert catalog.DEFAULT_SCENE == "cards" and set(SCENE_NAMES) >= {"cards", "floor", "deep", "highlights", "flat", "hard"}
    with pytest.raises(ConfigError, match="cards, floor, deep, highlights, flat, hard"):
        get_scene_spec("nope")
    assert len(catalog.list_scenes()) == len(SCENE_NAMES)


def test_default_scene_blurs_the_out_of_focus_layer_by_several_pixels():
    spec = get_scene_spec("cards")
    k = catalog.focal_px_for_width(128) * spec.aperture_diameter / 2
    assert k * abs(1 / 6.0 - 1 / spec.focus_obj) >= 4.0  # wall when focused on the front cards
    assert k * abs(1 / 2.0 - 1 / spec.focus_bak) >= 4.0  # front cards when focused on the wall
    flat = get_scene_spec("flat")
    kf = catalog.focal_px_for_width(128) * flat.aperture_diameter / 2
    assert kf * abs(1 / 5.0 - 1 / 5.5) < 0.5


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_every_scene_fills_the_views_and_has_the_stated_depths(name):
    spec = get_scene_spec(name)
    cams = scene_cameras(spec, 16, 12, 24)
    scene = CompiledScene(spec.primitives, cams[0].focal_px)
    for cam in (cams[0], cams[-1]):
        depth = render_depth(scene, cam)
        if name != "hard":  # hard is a black void by design
            assert torch.isfinite(depth).all()
        finite = depth[torch.isfinite(depth)]
        assert finite.min() > 0.5


# ------------------------------------------------------------------------------------ on disk


def test_layout_round_trip_and_lens_truth(tmp_path):
    out = generate_scene("cards", tmp_path / "s", **TINY)
    poses, hwf, bounds = decode_poses_bounds(np.load(out / "poses_bounds.npy"))
    spec = get_scene_spec("cards")
    cams = scene_cameras(spec, 16, 12, 3)
    assert np.allclose(poses, np.stack([c.c2w_array() for c in cams]))
    assert np.allclose(hwf, [[12, 16, cams[0].focal_px]] * 3)
    for i in range(3):
        assert (out / "images" / "f11" / f"{i:03d}.png").is_file()
        depth = np.load(out / "depth" / f"{i:03d}.npy")
        assert depth.dtype == np.float32 and depth.shape == (12, 16)
        assert bounds[i, 0] < depth.min() and bounds[i, 1] > depth.max()
        assert bounds[i, 0] == pytest.approx(0.9 * depth.min(), rel=1e-6)
    truth = json.loads((out / "lens_truth.json").read_text())
    assert truth["scene"] == "cards" and truth["generator_version"] == generate.GENERATOR_VERSION
    assert len(truth["images"]) == 9
    for entry in truth["images"]:
        if entry["kind"] == "f11":
            assert entry["K_px_per_disparity"] == 0.0
            continue
        F = spec.focus_obj if entry["kind"] == "f4_obj" else spec.focus_bak
        assert entry["focus_distance"] == F and entry["focus_disparity"] == pytest.approx(1 / F)
        assert entry["K_px_per_disparity"] == pytest.approx(entry["focal_px"] * entry["aperture_diameter"] / 2)


def test_generation_is_byte_identical_and_seed_matters(tmp_path):
    a = _hashes(generate_scene("cards", tmp_path / "a", seed=1, **TINY))
    b = _hashes(generate_scene("cards", tmp_path / "b", seed=1, **TINY))
    c = _hashes(generate_scene("cards", tmp_path / "c", seed=2, **TINY))
    assert a == b
    assert a["images/f4_obj/000.png"] != c["images/f4_obj/000.png"]


def test_threads_do_not_change_the_bytes(tmp_path):
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        a = _hashes(generate_scene("floor", tmp_path / "a", **TINY))
        torch.set_num_threads(2)
        b = _hashes(generate_scene("floor", tmp_path / "b", **TINY))
    finally:
        torch.set_num_threads(threads)
    assert a == b


def test_factor_writes_downsampled_images(tmp_path):
    out = generate_scene("flat", tmp_path / "s", factor=2, **TINY)
    import imageio.v3 as iio

    assert iio.imread(out / "images_2" / "f4_bak" / "001.png").shape == (6, 8, 3)
    with pytest.raises(ConfigError, match="factor=5"):
        generate_scene("flat", tmp_path / "t", factor=5, **TINY)


@pytest.mark.parametrize("key,value,param", [
    ("width", 0, "width"), ("height", -3, "height"), ("num_views", 0, "views"),
    ("lens_samples", 0, "lens_samples"), ("aa_samples", -1, "aa_samples"), ("seed", -1, "seed"),
    ("width", 2.5, "width"), ("protocol", "nope", "protocol"),
])
def test_bad_parameters_name_the_parameter(tmp_path, key, value, param):
    kwargs = dict(TINY)
    kwargs[key] = value
    with pytest.raises(ConfigError, match=param):
        generate_scene("cards", tmp_path / "s", **kwargs)
    assert not (tmp_path / "s").exists()


def test_unknown_scene_name_lists_known(tmp_path):
    with pytest.raises(ConfigError, match="known scenes: cards"):
        generate_scene("nope", tmp_path / "s")
    with pytest.raises(ConfigError, match="known scenes"):
        builtin_scene_path("nope", cache_dir=tmp_path)


def test_non_empty_out_is_refused_and_overwrite_keeps_foreign_files(tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(DataError, match="overwrite"):
        generate_scene("cards", out, **TINY)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    generate_scene("cards", out, overwrite=True, **TINY)
    assert (out / "notes.txt").read_text() == "mine" and (out / "lens_truth.json").is_file()
    (tmp_path / "file").write_text("x")
    with pytest.raises(DataError, match="not a folder"):
        generate_scene("cards", tmp_path / "file", overwrite=True, **TINY)


def test_cache_generates_once_and_clears_stale_temporaries(tmp_path):
    kw = dict(width=16, height=12, num_views=2, lens_samples=16)
    key = generate.cache_key("flat", 16, 12, 2, 0, 16)
    stale = tmp_path / f".{key}.tmp-99999999"
    stale.mkdir()
    (stale / "half.png").write_bytes(b"")
    path = builtin_scene_path("flat", cache_dir=tmp_path, **kw)
    assert path == tmp_path / key and (path / "lens_truth.json").is_file() and not stale.exists()
    mtime = (path / "lens_truth.json").stat().st_mtime_ns
    assert builtin_scene_path("flat", cache_dir=tmp_path, **kw) == path
    assert (path / "lens_truth.json").stat().st_mtime_ns == mtime
    assert not list(tmp_path.glob(".*tmp*"))


def test_cache_root_honours_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("DOFNERF_CACHE", str(tmp_path))
    assert generate.default_cache_root() == tmp_path / "scenes"
    assert generate.cache_key("cards", 128, 96, 24, 0) == f"cards-128x96-n24-s0-v{generate.GENERATOR_VERSION}"


# -------------------------------------------------------------------------------------- synthetic


def test_normalised_disparity_guards_constant_depth():
    norm, lo, hi = synthetic.normalised_disparity(torch.full((4, 5), 3.0))
    assert torch.isfinite(norm).all() and norm.abs().max() == 0 and lo == hi
    norm, lo, hi = synthetic.normalised_disparity(torch.tensor([[1.0, 2.0], [4.0, math.inf]]))
    assert norm.min() == 0 and norm.max() == 1 and lo == 0.0 and hi == 1.0


def test_synthetic_defocus_truth_is_exact():
    depth = torch.tensor([[1.0, 2.0], [4.0, 8.0]], dtype=torch.float64)
    defocus, k, focus_disp = synthetic.synthetic_defocus(depth, 0.1, 20.0)
    assert torch.allclose(defocus, k * (1.0 / depth - focus_disp))
    assert defocus.max().item() == pytest.approx(20 * 0.9) and defocus.min().item() == pytest.approx(-20 * 0.1)


def test_synthetic_protocol_on_generated_and_plain_llff_scene(tmp_path):
    out = generate_scene("cards", tmp_path / "s", protocol="synthetic", **TINY)
    truth = json.loads((out / "lens_truth.json").read_text())
    kinds = sorted({e["kind"] for e in truth["images"]})
    assert kinds == ["f11", "f4_bak", "f4_obj"] and truth["protocol"] == "synthetic"
    depth = np.load(out / "depth" / "000.npy").astype(np.float64)
    entry = next(e for e in truth["images"] if e["index"] == 0 and e["kind"] == "f4_bak")
    span = (1 / depth).max() - (1 / depth).min()
    assert entry["K_px_per_disparity"] == pytest.approx(20.0 / span, rel=1e-5)
    # a plain LLFF folder: images/*.png + depth/*.npy -> images/{f11, f4_bak, f4_obj}
    plain = tmp_path / "plain"
    (plain / "images").mkdir(parents=True)
    (plain / "depth").mkdir()
    for i in range(2):
        (plain / "images" / f"IMG_{i}.png").write_bytes((out / "images" / "f11" / f"00{i}.png").read_bytes())
        np.save(plain / "depth" / f"IMG_{i}.npy", np.load(out / "depth" / f"00{i}.npy"))
    entries = synthetic.synthesize_dof(plain, write_truth=True)
    assert len(entries) == 4 and (plain / "images" / "f4_obj" / "IMG_1.png").is_file()
    assert (plain / "images" / "f11" / "IMG_0.png").is_file() and (plain / "lens_truth.json").is_file()
    with pytest.raises(DataError, match="overwrite"):
        synthetic.synthesize_dof(plain)
    np.save(plain / "depth" / "IMG_2.npy", np.ones((12, 16)))
    with pytest.raises(DataError, match="depth maps"):
        synthetic.synthesize_dof(plain, overwrite=True)


def test_synthetic_bad_parameters(tmp_path):
    with pytest.raises(ConfigError, match="blur_parameter"):
        synthetic.synthesize_dof(tmp_path, blur_parameter=0.0)
    with pytest.raises(ConfigError, match="focus_obj"):
        synthetic.synthesize_dof(tmp_path, focus_obj=1.5)
    with pytest.raises(DataError, match="images"):
        synthetic.synthesize_dof(tmp_path)


# ------------------------------------------------------------------------------------------- CLI


@pytest.mark.slow
def test_cli_user_error_is_one_line_exit_2(tmp_path):
    proc = run_cli("dofnerf.cli.scene", "name=nope", f"out={tmp_path / 'x'}", cwd=tmp_path, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and proc.stderr.startswith("error: name='nope'")
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no outputs/, no .log


@pytest.mark.slow
def test_cli_lists_and_writes(tmp_path):
    proc = run_cli("dofnerf.cli.scene", "list=true", cwd=tmp_path, timeout=120)
    assert proc.returncode == 0 and all(name in proc.stdout for name in SCENE_NAMES)
    proc = run_cli("dofnerf.cli.scene", "name=flat", "out=s", "width=16", "height=12", "views=2", "lens_samples=16",
                   cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "s" / "images" / "f4_obj" / "001.png").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]
