"""Tests for pysph_frac.geometry: lattices, wall builders, self-affine surfaces."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pysph_frac.geometry import (
    HeightField,
    box_lattice,
    diamond_square,
    diamond_square_expected_rms,
    heightfield_wall,
    measure_hurst,
    n_wall_layers,
    parallel_plates,
    remove_overlap,
    rough_fracture_fluid,
    rough_fracture_walls,
    spectral_surface,
    sphere_lattice,
    spherical_cap_lattice,
    spherical_cap_params,
)

DX = 2e-4  # the paper's spacing (m)


def _sorted(p: np.ndarray) -> np.ndarray:
    return p[np.lexsort(p.T[::-1])]


# ---- lattices


def test_box_lattice_counts_and_bounds():
    lo = np.array([-1e-3, 0.0, 5e-4])
    n = np.array([7, 4, 5])
    hi = lo + n * DX
    p = box_lattice(lo, hi, DX)
    assert p.shape == (int(np.prod(n)), 3)
    for d in range(3):
        u = np.unique(np.round((p[:, d] - lo[d]) / DX - 0.5, 6))
        np.testing.assert_array_equal(u, np.arange(n[d]))
    assert np.all(p >= lo + 0.5 * DX - 1e-15) and np.all(p <= hi - 0.5 * DX + 1e-15)
    assert box_lattice([0, 0, 0], [8 * DX] * 3, DX).shape == (512, 3)


def test_box_lattice_tiles_periodically():
    n, lo = 6, np.array([0.3, -0.1, 0.0])
    hi = lo + n * DX
    p = box_lattice(lo, hi, DX) - lo
    tree = cKDTree(p, boxsize=n * DX)
    d, _ = tree.query(p, k=7)
    # nearest neighbour (across the seam too) at exactly dx, 6 of them, like an infinite lattice
    np.testing.assert_allclose(d[:, 1:], DX, rtol=1e-9)
    seam = np.min(np.abs(p[:, 0][:, None] - (p[:, 0][None, :] - n * DX)))
    assert seam == pytest.approx(DX, rel=1e-9)


@pytest.mark.parametrize(
    ("lo", "hi", "dx"),
    [((0, 0, 0), (1, 1, 1), 0.0), ((0, 0, 0), (1, 1, 1), -1.0), ((0, 0, 0), (1, 0, 1), 0.1)],
)
def test_box_lattice_rejects_bad_input(lo, hi, dx):
    with pytest.raises(ValueError, match="dx|hi > lo"):
        box_lattice(lo, hi, dx)


def test_sphere_lattice():
    c = np.array([1e-3, -2e-3, 3.3e-3])
    r = 10 * DX
    p = sphere_lattice(c, r, DX)
    assert abs(len(p) - 4.0 / 3.0 * math.pi * (r / DX) ** 3) < 0.03 * len(p)
    assert np.all(np.linalg.norm(p - c, axis=1) <= r * (1 + 1e-9))
    assert np.min(np.linalg.norm(p - c, axis=1)) == 0.0  # the centre is a lattice point
    k = (p - c) / DX
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)


def test_spherical_cap():
    theta = math.radians(65.0)
    vol = 1e-9  # 1 microlitre
    r, h = spherical_cap_params(vol, theta)
    assert math.pi * h**2 * (3 * r - h) / 3 == pytest.approx(vol)
    a = r * math.sin(theta)
    assert math.tan(theta / 2) == pytest.approx(h / a)
    dx = 2.5e-5
    base = np.array([0.0, 1e-3, 0.0])
    p = spherical_cap_lattice(base, r, h, axis=1, dx=dx)
    assert np.min(p[:, 1]) == pytest.approx(base[1] + dx / 2)
    centre = base + np.array([0.0, h - r, 0.0])
    assert np.all(np.linalg.norm(p - centre, axis=1) <= r * (1 + 1e-9))
    assert len(p) * dx**3 == pytest.approx(vol, rel=0.03)
    pend = spherical_cap_lattice(base, r, h, axis=1, dx=dx, direction=-1)
    assert len(pend) == len(p) and np.max(pend[:, 1]) == pytest.approx(base[1] - dx / 2)


def test_remove_overlap():
    fluid = box_lattice([0, 0, 0], [10 * DX] * 3, DX)
    ball = sphere_lattice([5 * DX] * 3, 3 * DX, DX) + 0.5 * DX
    kept = remove_overlap(fluid, ball, 0.9 * DX)
    assert len(kept) == len(fluid) - len(ball)
    d, _ = cKDTree(ball).query(kept)
    assert np.all(d >= 0.9 * DX)
    assert len(remove_overlap(fluid, np.empty((0, 3)), DX)) == len(fluid)


# ---- plates


def test_n_wall_layers():
    assert n_wall_layers(3.42 * DX, DX) == 3
    assert n_wall_layers(6.84e-4, 2e-4) == 3
    assert n_wall_layers(2.0 * DX, DX) == 2
    assert n_wall_layers(3.5 * DX, DX) == 3


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_parallel_plates(axis):
    lo, hi = np.zeros(3), np.array([12, 9, 6]) * DX
    ap, layers = 10 * DX, 3
    solid, g0, g1 = parallel_plates(lo, hi, DX, ap, axis, layers, center=7 * DX)
    t = [d for d in range(3) if d != axis]
    n_t = round((hi[t[0]] - lo[t[0]]) / DX) * round((hi[t[1]] - lo[t[1]]) / DX)
    assert solid.shape == (2 * layers * n_t, 3)
    assert g0 == pytest.approx(2 * DX) and g1 == pytest.approx(12 * DX)
    assert g1 - g0 == pytest.approx(ap, rel=1e-12)
    y = solid[:, axis]
    lower, upper = y[y < g0], y[y > g1]
    assert len(lower) == len(upper) == layers * n_t  # nothing inside the gap
    assert not np.any((y > g0) & (y < g1))
    np.testing.assert_allclose(
        np.unique(np.round(lower / DX, 6)) * DX, g0 - (np.arange(3)[::-1] + 0.5) * DX
    )
    assert lower.max() == pytest.approx(g0 - DX / 2) and upper.min() == pytest.approx(g1 + DX / 2)
    # a fluid lattice in the gap continues the solid lattice with spacing dx
    glo, ghi = lo.copy(), hi.copy()
    glo[axis], ghi[axis] = g0, g1
    fluid = box_lattice(glo, ghi, DX)
    assert len(np.unique(np.round(fluid[:, axis] / DX, 6))) == 10
    d, _ = cKDTree(solid).query(fluid)
    assert d.min() == pytest.approx(DX)


def test_parallel_plates_default_center_and_errors():
    lo, hi = np.zeros(3), np.array([4, 20, 4]) * DX
    _, g0, g1 = parallel_plates(lo, hi, DX, 4 * DX, 1, 3)
    assert (g0 + g1) / 2 == pytest.approx(10 * DX)
    with pytest.raises(ValueError, match=r"integer multiple.*aperture/dx=4\.5"):
        parallel_plates(lo, hi, DX, 4.5 * DX, 1, 3)
    with pytest.raises(ValueError, match=">= dx"):
        parallel_plates(lo, hi, DX, 0.5 * DX, 1, 3)


# ---- height-field walls


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_flat_heightfield_equals_plates(axis):
    lo, hi = np.zeros(3), np.array([8, 10, 6]) * DX
    hi[axis] = 20 * DX
    ap = 6 * DX
    solid, g0, g1 = parallel_plates(lo, hi, DX, ap, axis, 3, center=10 * DX)
    t = [d for d in range(3) if d != axis]
    xr, yr = (lo[t[0]], hi[t[0]]), (lo[t[1]], hi[t[1]])
    flat = lambda u, w: np.full_like(u, g0)  # noqa: E731
    below = heightfield_wall(flat, xr, yr, DX, 3, "below", normal_axis=axis)
    above = heightfield_wall(flat, xr, yr, DX, 3, "above", normal_axis=axis, offset=ap)
    np.testing.assert_allclose(_sorted(np.vstack([below, above])), _sorted(solid), atol=1e-15)
    # a constant HeightField gives the same wall
    hf = HeightField(np.full((4, 4), g0), spacing=DX)
    np.testing.assert_allclose(
        _sorted(heightfield_wall(hf, xr, yr, DX, 3, "below", normal_axis=axis)), _sorted(below)
    )
    walls, ids = rough_fracture_walls(hf, ap, DX, 3, (xr, yr), normal_axis=axis)
    np.testing.assert_allclose(_sorted(walls), _sorted(solid), atol=1e-15)
    assert np.sum(ids == 0) == np.sum(ids == 1) == len(solid) // 2


def test_heightfield_wall_side_rule():
    f = lambda u, w: 1e-3 + 3e-4 * np.sin(2 * np.pi * u / 4e-3) * np.cos(2 * np.pi * w / 2e-3)  # noqa: E731
    xr, yr = (0.0, 4e-3), (0.0, 2e-3)
    for side in ("below", "above"):
        p = heightfield_wall(f, xr, yr, DX, 3, side, normal_axis=2, origin=0.3 * DX)
        z = f(p[:, 0], p[:, 1])
        y = p[:, 2]
        if side == "below":
            assert np.all((y < z) & (y >= z - 3 * DX - 1e-15))
        else:
            assert np.all((y >= z) & (y < z + 3 * DX + 1e-15))
        assert len(p) == 3 * 20 * 10
        k = (y - 0.3 * DX) / DX - 0.5
        np.testing.assert_allclose(k, np.round(k), atol=1e-9)


def test_rough_fracture_walls_and_fluid():
    # 6.4 mm x 19.2 mm periodic tile, field spacing = dx / 2
    field = spectral_surface((192, 64), DX / 2, 0.75, 2e-3, seed=3)
    lx, ly = field.extent
    extent = ((0.0, lx), (0.0, ly))
    ap, layers = 10 * DX, 3
    solid, ids = rough_fracture_walls(field, ap, DX, layers, extent, normal_axis=1)
    ncol = round(lx / DX) * round(ly / DX)
    assert np.sum(ids == 0) == np.sum(ids == 1) == layers * ncol
    z = field(solid[:, 0], solid[:, 2])
    y = solid[:, 1]
    assert not np.any((y > z) & (y < z + ap))  # nothing strictly inside the gap
    assert np.all(y[ids == 0] < z[ids == 0]) and np.all(y[ids == 1] >= z[ids == 1] + ap)
    fluid = rough_fracture_fluid(field, ap, DX, extent)
    assert len(fluid) == 10 * ncol
    zf = field(fluid[:, 0], fluid[:, 2])
    assert np.all((fluid[:, 1] >= zf) & (fluid[:, 1] < zf + ap))
    both = np.vstack([solid, fluid])
    d, _ = cKDTree(both).query(both, k=2)
    assert d[:, 1].min() == pytest.approx(DX)  # one lattice, no duplicates


# ---- surfaces


def _seam_ratio(z: np.ndarray, axis: int) -> float:
    """rms height jump across the wrap-around seam / rms jump between interior neighbours."""
    seam = np.take(z, 0, axis) - np.take(z, -1, axis)
    inner = np.diff(z, axis=axis)
    return float(np.sqrt(np.mean(seam**2) / np.mean(inner**2)))


@pytest.mark.parametrize(
    "make",
    [
        lambda s: diamond_square(8, 0.75, 1e-2, 1e-4, seed=s),
        lambda s: diamond_square(7, 0.75, 1e-2, 1e-4, seed=s, interpolation="cubic"),
        lambda s: diamond_square(6, 0.75, 1e-2, 1e-4, seed=s, base_shape=(3, 1)),
        lambda s: spectral_surface((300, 100), 1e-4, 0.75, 1e-2, seed=s),
    ],
)
def test_surfaces_periodic_and_seeded(make):
    f = make(1)
    assert f.periodic_x and f.periodic_y
    for axis in (0, 1):
        assert 0.5 < _seam_ratio(f.z, axis) < 2.0
    lx, ly = f.extent
    x = np.random.default_rng(0).uniform(0, lx, 50)
    y = np.random.default_rng(1).uniform(0, ly, 50)
    np.testing.assert_allclose(f(x + lx, y - 2 * ly), f(x, y), atol=1e-15)
    np.testing.assert_allclose(f(0.0, 0.0), f.z[0, 0])
    assert abs(f.z.mean()) < 1e-12
    np.testing.assert_array_equal(make(1).z, f.z)
    assert not np.allclose(make(2).z, f.z)


def test_diamond_square_shapes_and_crop():
    f = diamond_square(5, 0.75, 1.0, 1.0, seed=0, base_shape=(3, 1))
    assert f.shape == (96, 32) and f.extent == (32.0, 96.0)
    g = diamond_square(5, 0.75, 1.0, 1.0, seed=0, periodic=False)
    assert g.shape == (33, 33) and not g.periodic_x and g.extent == (32.0, 32.0)
    gc = diamond_square(5, 0.75, 1.0, 1.0, seed=0, periodic=False, interpolation="cubic")
    assert gc.shape == (33, 33)
    c = diamond_square(7, 0.75, 1.0, 1.0, seed=0, shape=(128, 40))
    assert c.shape == (128, 40) and c.periodic_y and not c.periodic_x
    assert _seam_ratio(c.z, 1) > 3.0  # a cropped axis has a seam


def test_amplitude_conventions():
    hurst = 0.75
    n = 5
    mc = np.sqrt(np.mean([diamond_square(n, hurst, 1.0, 1.0, seed=s).z.var() for s in range(300)]))
    assert mc == pytest.approx(diamond_square_expected_rms(n, hurst, 1.0), rel=0.03)
    expect = diamond_square_expected_rms(7, hurst, 0.01)
    assert 0.15e-2 < expect < 0.2e-2
    assert spectral_surface((128, 128), 1e-4, hurst, 0.01, seed=4).rms() == pytest.approx(expect)
    f = spectral_surface((100, 60), 1e-4, hurst, 0.02, seed=5, normalize="max")
    assert np.abs(f.z).max() == pytest.approx(0.02)
    f = diamond_square(6, hurst, 0.02, 1e-4, seed=5, normalize="rms")
    assert f.rms() == pytest.approx(0.02)


# ---- Hurst exponent


@pytest.mark.parametrize("hurst", [0.5, 0.75, 0.9])
def test_measure_hurst_spectral(hurst):
    f = spectral_surface((512, 512), 1e-4, hurst, 1e-2, seed=11)
    assert measure_hurst(f) == pytest.approx(hurst, abs=0.02)
    assert measure_hurst(f, method="spectrum") == pytest.approx(hurst, abs=0.02)


@pytest.mark.parametrize("interpolation", ["mean", "cubic"])
@pytest.mark.parametrize("hurst", [0.5, 0.75, 0.9])
def test_measure_hurst_diamond_square(hurst, interpolation):
    fields = [
        diamond_square(9, hurst, 1e-2, 1e-4, seed=s, interpolation=interpolation) for s in range(3)
    ]
    for method in ("structure", "spectrum"):
        est = np.mean([measure_hurst(f, method=method) for f in fields])
        assert est == pytest.approx(hurst, abs=0.1), (method, est)


def _fbm(n: int, hurst: float, rng: np.random.Generator) -> np.ndarray:
    """Exact fractional Brownian motion path of n steps (Davies-Harte circulant embedding)."""
    k = np.arange(n + 1.0)
    g = 0.5 * (np.abs(k + 1) ** (2 * hurst) - 2 * k ** (2 * hurst) + np.abs(k - 1) ** (2 * hurst))
    row = np.concatenate([g, g[-2:0:-1]])  # fGn autocovariance on a circle
    lam = np.maximum(np.fft.fft(row).real, 0.0)
    m = len(row)
    w = np.fft.fft(np.sqrt(lam / m) * (rng.standard_normal(m) + 1j * rng.standard_normal(m)))
    return np.cumsum(w.real[:n])


@pytest.mark.parametrize("hurst", [0.5, 0.75])
def test_measure_hurst_exact_fbm(hurst):
    # z = B1(x) + B2(y) with independent exact fBm profiles: S(delta) = 2 delta^(2 zeta) per axis
    rng = np.random.default_rng(7)
    est = [
        measure_hurst(_fbm(512, hurst, rng)[None, :] + _fbm(512, hurst, rng)[:, None])
        for _ in range(16)
    ]
    assert np.mean(est) == pytest.approx(hurst, abs=0.05)


def test_measure_hurst_rejects_bad_method():
    with pytest.raises(ValueError, match="method"):
        measure_hurst(np.zeros((64, 64)), method="nope")  # type: ignore[arg-type]
