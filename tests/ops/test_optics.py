"""Thin-lens optics helpers: CoC (Eq. 7, 8), K, f-number, defocus radius, polygon factor (Eq. 9)."""

import math

import pytest
import torch

from dofnerf.ops.optics import (
    aperture_diameter_from_K,
    aperture_diameter_from_f_number,
    aperture_K_from_lens,
    coc_diameter_approx,
    coc_diameter_exact,
    defocus_radius,
    f_number_from_aperture_diameter,
    polygon_aperture_factor,
)


# 35 mm at f/4 (D = 8.75 mm) focused at F = 2 m, objects at h = 1, 2 and 4 m. By hand, in fractions:
# f D = 0.035 * 0.00875 = 49/160000 m^2 and F - f = 1.965 m = 393/200 m.
HAND_LENS = {"focus_distance": 2.0, "focal_length": 0.035, "aperture_diameter": 0.035 / 4.0}
HAND_DEPTHS = (1.0, 2.0, 4.0)
#: Eq. 7, delta = f D |h - F| / (h (F - f)): h = 1: (49/160000) * 1 / (1 * 393/200) = 49/314400;
#: h = 2: 0 (in focus); h = 4: (49/160000) * 2 / (4 * 393/200) = 49/628800 (metres).
HAND_EXACT = (49 / 314400, 0.0, 49 / 628800)
#: Eq. 8, delta = f D |1/F - 1/h|: h = 1: (49/160000) * 1/2 = 49/320000; h = 2: 0;
#: h = 4: (49/160000) * 1/4 = 49/640000 (metres).
HAND_APPROX = (49 / 320000, 0.0, 49 / 640000)


def test_coc_exact_matches_hand_value_and_vanishes_at_focus():
    h = torch.tensor(HAND_DEPTHS, dtype=torch.float64)
    got = coc_diameter_exact(h, **HAND_LENS)
    torch.testing.assert_close(got, torch.tensor(HAND_EXACT, dtype=torch.float64), rtol=1e-14, atol=0)
    assert got[1] == 0


def test_coc_approx_matches_hand_value():
    h = torch.tensor(HAND_DEPTHS, dtype=torch.float64)
    got = coc_diameter_approx(h, **HAND_LENS)
    torch.testing.assert_close(got, torch.tensor(HAND_APPROX, dtype=torch.float64), rtol=1e-14, atol=0)


def test_coc_approx_is_exact_times_focus_ratio():
    f, D = 0.05, 0.01
    h = torch.linspace(0.5, 20.0, 50, dtype=torch.float64)
    F = 3.0
    exact = coc_diameter_exact(h, F, f, D)
    approx = coc_diameter_approx(h, F, f, D)
    torch.testing.assert_close(exact, approx * F / (F - f), rtol=1e-12, atol=1e-18)
    # Eq. 8 is linear in disparity: equal steps in 1/h give equal steps of the diameter on each side of F
    disparity = torch.tensor([1 / 3.0 - 0.1, 1 / 3.0 - 0.2, 1 / 3.0 + 0.1, 1 / 3.0 + 0.2], dtype=torch.float64)
    steps = coc_diameter_approx(1 / disparity, F, f, D)
    torch.testing.assert_close(steps[1], 2 * steps[0], rtol=1e-12, atol=0)
    torch.testing.assert_close(steps[2:], steps[:2], rtol=1e-12, atol=0)


def test_K_and_f_number_round_trips():
    focal_px, D = torch.tensor(400.0, dtype=torch.float64), torch.tensor(0.02, dtype=torch.float64)
    K = aperture_K_from_lens(focal_px, D)
    assert float(K) == pytest.approx(4.0)
    torch.testing.assert_close(aperture_diameter_from_K(K, focal_px), D)
    N = f_number_from_aperture_diameter(0.035, 0.035 / 1.8)
    assert float(N) == pytest.approx(1.8)
    assert float(aperture_diameter_from_f_number(0.035, N)) == pytest.approx(0.035 / 1.8)


def test_defocus_radius_is_half_the_eq8_diameter_in_pixels():
    focal_px, D, F = 500.0, 0.01, 2.5
    h = torch.linspace(0.7, 30.0, 17, dtype=torch.float64)
    K = aperture_K_from_lens(focal_px, D)
    S = defocus_radius(1.0 / h, K, 1.0 / F)
    diameter_px = coc_diameter_approx(h, F, focal_px, D)  # focal length in pixels -> diameter in pixels
    torch.testing.assert_close(2 * S.abs(), diameter_px, rtol=1e-12, atol=1e-12)
    assert (S[h < F] > 0).all() and (S[h > F] < 0).all()  # near side positive (larger disparity)


def test_defocus_radius_broadcasts_per_batch():
    disp = torch.rand(3, 4, 5, dtype=torch.float64)
    K = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64, requires_grad=True)
    F = torch.tensor([0.1, 0.5, 0.9], dtype=torch.float64)
    S = defocus_radius(disp, K, F)
    assert S.shape == (3, 4, 5)
    for b in range(3):
        torch.testing.assert_close(S[b], K[b] * (disp[b] - F[b]))
    S.sum().backward()
    torch.testing.assert_close(K.grad, (disp - F[:, None, None]).sum((1, 2)))
    torch.testing.assert_close(defocus_radius(disp, 2.0, 0.5), 2.0 * (disp - 0.5))


@pytest.mark.parametrize("name", ["K", "focus_disparity"])
def test_defocus_radius_rejects_misaligned_batch(name):
    disp = torch.rand(3, 4, 5)
    args = {"K": 1.0, "focus_disparity": 0.5}
    args[name] = torch.ones(5)  # matches the trailing dim, not the batch: must not silently broadcast
    with pytest.raises(ValueError, match=name):
        defocus_radius(disp, **args)
    args[name] = torch.ones(3, 1)
    with pytest.raises(ValueError, match=name):
        defocus_radius(disp, **args)


@pytest.mark.parametrize("blades", [3, 4, 5, 6, 7, 9])
@pytest.mark.parametrize("rotation", [0.0, 0.37, -1.2])
def test_polygon_factor_vertices_and_edges(blades, rotation):
    j = torch.arange(blades, dtype=torch.float64)
    vertex = -rotation + 2 * math.pi * j / blades
    k_v = polygon_aperture_factor(torch.cos(vertex), torch.sin(vertex), blades, rotation)
    torch.testing.assert_close(k_v, torch.ones_like(k_v), rtol=0, atol=1e-12)
    mid = vertex + math.pi / blades
    k_m = polygon_aperture_factor(3 * torch.cos(mid), 3 * torch.sin(mid), blades, rotation)
    torch.testing.assert_close(k_m, torch.full_like(k_m, math.cos(math.pi / blades)), rtol=0, atol=1e-12)
    theta = torch.linspace(-math.pi, math.pi, 721, dtype=torch.float64)
    k = polygon_aperture_factor(torch.cos(theta), torch.sin(theta), blades, rotation)
    assert k.min() >= math.cos(math.pi / blades) - 1e-12 and k.max() <= 1 + 1e-12


def _inside_regular_polygon(x, y, radius, blades, rotation):
    """Signed distance test against the n-gon with vertices radius * (cos, sin)(-rotation + 2 pi j / n)."""
    ang = -rotation + 2 * math.pi * torch.arange(blades, dtype=torch.float64) / blades
    vx, vy = radius * torch.cos(ang), radius * torch.sin(ang)
    inside = torch.ones_like(x, dtype=torch.bool)
    margin = torch.full_like(x, float("inf"))
    for a in range(blades):
        b = (a + 1) % blades
        ex, ey = vx[b] - vx[a], vy[b] - vy[a]
        cross = (ex * (y - vy[a]) - ey * (x - vx[a])) / math.hypot(float(ex), float(ey))
        inside &= cross > 0  # counter-clockwise vertex order: interior on the left of each edge
        margin = torch.minimum(margin, cross.abs())
    return inside, margin


@pytest.mark.parametrize("blades,rotation", [(3, 0.0), (5, 0.3), (6, 0.0), (7, -0.8), (4, math.pi / 4)])
def test_polygon_support_is_regular_ngon(blades, rotation):
    r = 6.3
    g = torch.linspace(-8, 8, 161, dtype=torch.float64)
    y, x = torch.meshgrid(g, g, indexing="ij")
    k = polygon_aperture_factor(x, y, blades, rotation)
    support = torch.hypot(x, y) < r * k  # where tanh(4 (r k - l)) > 0
    inside, margin = _inside_regular_polygon(x, y, r, blades, rotation)
    clear = margin > 1e-9
    assert clear.sum() > 20000
    assert torch.equal(support[clear], inside[clear])


def test_polygon_uses_full_angle_for_odd_blades():
    # a triangle is not point-symmetric: atan2 (full angle) distinguishes theta from theta + pi
    k_right = polygon_aperture_factor(1.0, 0.0, 3, 0.0)  # vertex direction
    k_left = polygon_aperture_factor(-1.0, 0.0, 3, 0.0)  # edge-midpoint direction
    assert float(k_right) == pytest.approx(1.0)
    assert float(k_left) == pytest.approx(0.5)


@pytest.mark.parametrize("blades", [2, 0, -3, 2.5, True])
def test_polygon_rejects_bad_blades(blades):
    with pytest.raises(ValueError, match="blades"):
        polygon_aperture_factor(1.0, 1.0, blades)
