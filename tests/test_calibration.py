"""Calibration of s_ff / s_sf: the contact-angle fitter, the secant step, sessile drops.

Physical answers (docs/calibration.md has the measurements behind every number):

* fitter: on synthetic lattice caps it returns the construction angle within 3°;
* sessile drops (slow): for three ratios s_sf/s_ff the angles of two drop sizes agree
  within 5°, θ falls monotonically with the ratio, and a fresh run with the calibrated
  water-on-glass parameters reproduces the requested 65° within 5°.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pysph_frac import calibration as cal
from pysph_frac.analysis.contact import fit_cap_angle, slab_radii
from pysph_frac.geometry import spherical_cap_lattice, spherical_cap_params

DX = 2e-4
H = 40.0 ** (1.0 / 3.0) * DX

#: calibrated water-on-glass parameters at dx = 2e-4 m, N = 40, c = 2.5 m/s
#: (docs/calibration.md; sigma = 0.0728 N/m, theta = 65 deg)
S_FF = cal.WATER_GLASS["s_ff"]
S_SF = cal.WATER_GLASS["s_sf"]


def _cap(volume_dx3, theta_deg, offset=(0.0, 0.0), dx=DX):
    R, Hc = spherical_cap_params(volume_dx3 * dx**3, math.radians(theta_deg))
    x = spherical_cap_lattice([offset[0] * dx, offset[1] * dx, 0.0], R, Hc, 2, dx)
    return x, math.degrees(math.acos(1.0 - Hc / R))


# -- the fitter on synthetic caps -----------------------------------------------------------------
@pytest.mark.parametrize("theta", [45.0, 65.0, 90.0, 120.0])
@pytest.mark.parametrize("volume", [1500.0, 4000.0])
def test_fitter_returns_construction_angle(theta, volume):
    rng = np.random.default_rng(int(theta * volume))
    for offset in rng.uniform(0.0, 1.0, (4, 2)):
        x, th0 = _cap(volume, theta, offset)
        for exclude in (0.0, DX):
            fit = fit_cap_angle(x, 0.0, DX, exclude=exclude)
            assert abs(fit.theta_deg - th0) < 3.0, (theta, volume, offset, exclude, fit)


@pytest.mark.parametrize("theta", [45.0, 65.0, 90.0, 120.0])
def test_fitter_without_contact_line_region(theta):
    """Leaving out the slabs within h of the wall (the layered contact-line zone) still
    gives the angle of the cap above, continued to the wall."""
    x, th0 = _cap(4000.0, theta, (0.3, 0.7))
    fit = fit_cap_angle(x, 0.0, DX, exclude=H)
    assert abs(fit.theta_deg - th0) < 3.0


def test_fitter_geometry_and_invariances():
    x, th0 = _cap(3000.0, 65.0)
    R, Hc = spherical_cap_params(3000.0 * DX**3, math.radians(65.0))
    fit = fit_cap_angle(x, 0.0, DX)
    assert fit.radius == pytest.approx(R, rel=0.03)
    assert fit.height == pytest.approx(Hc, abs=0.5 * DX)
    assert fit.base_radius == pytest.approx(R * math.sin(math.radians(65.0)), rel=0.03)
    assert fit.rms_rel < 0.02
    # lateral translation and a wall plane elsewhere change nothing
    shifted = x + np.array([0.37, -1.21, 0.5]) * 1e-3
    fit2 = fit_cap_angle(shifted, 0.5e-3, DX)
    assert fit2.theta_deg == pytest.approx(fit.theta_deg, abs=1e-6)
    # the same cap on a wall normal to y
    xp = spherical_cap_lattice([0, 0, 0], R, Hc, 1, DX, direction=1)
    assert fit_cap_angle(xp, 0.0, DX, axis=1).theta_deg == pytest.approx(th0, abs=3.0)


def test_fitter_rejects_too_thin_drop():
    x, _ = _cap(1000.0, 20.0)          # about 2 layers
    with pytest.raises(ValueError, match="too thin"):
        fit_cap_angle(x, 0.0, DX, exclude=H)


def test_slab_radii_of_lattice_disc():
    """A one-layer lattice disc gives the radius of the disc covered by its cells."""
    k = np.arange(-30, 31)
    gx, gy = np.meshgrid(k, k, indexing="ij")
    keep = gx**2 + gy**2 <= 20.0**2
    x = np.stack([gx[keep], gy[keep], np.full(keep.sum(), 0.5)], axis=1) * DX
    z, r, n = slab_radii(x, 0.0, DX)
    assert len(z) == 1 and n[0] == keep.sum()
    assert r[0] == pytest.approx(math.sqrt(keep.sum() / math.pi) * DX, rel=0.01)


def test_periodic_unwrap_keeps_the_drop_whole():
    x, th0 = _cap(2000.0, 80.0)
    L = 40 * DX
    wrapped = x.copy()
    wrapped[:, :2] = (wrapped[:, :2] + 0.45 * L) % L      # the drop straddles both seams
    un = cal._unwrap_lateral(wrapped, L)
    assert fit_cap_angle(un, 0.0, DX).theta_deg == pytest.approx(
        fit_cap_angle(x, 0.0, DX).theta_deg, abs=1e-6)


# -- the iteration arithmetic ---------------------------------------------------------------------
def test_secant_log_step_is_exact_for_a_power_law():
    k, A = 1.7, 3.0e7

    def sig(s):
        return A * s**k

    s1 = 5e-6
    s2 = cal.secant_log_step([(s1, sig(s1))], 0.0728, slope_guess=1.0)
    s3 = cal.secant_log_step([(s1, sig(s1)), (s2, sig(s2))], 0.0728)
    assert sig(s3) == pytest.approx(0.0728, rel=1e-9)


def test_interpolate_ratio_mean_field_line():
    pts = [(q, math.degrees(math.acos(2 * q - 1))) for q in (0.6, 0.75, 0.9)]
    assert cal.interpolate_ratio(pts, 65.0) == pytest.approx(
        0.5 * (1 + math.cos(math.radians(65.0))), rel=1e-9)
    with pytest.raises(ValueError):
        cal.interpolate_ratio([(0.6, 40.0), (0.9, 80.0)], 65.0)


def test_mean_field_relations():
    res = cal.Resolution()
    s = cal.mean_field_s_ff(0.0728, res)
    assert s == pytest.approx(1.50e-5, rel=0.02)        # physics.md §5
    assert cal.mean_field_sigma(s, res) == pytest.approx(0.0728, rel=1e-9)


# -- sessile drops ---------------------------------------------------------------------------------
@pytest.mark.slow
def test_sessile_angles_size_independent_and_monotonic():
    """For three ratios the angle of a 2000- and a 4000-cell drop agree within 5 deg
    and theta decreases with s_sf/s_ff."""
    res = cal.Resolution(threads=2)
    ratios = cal.WATER_GLASS["ratios"]
    thetas = []
    for q in ratios:
        small = cal.measure_contact_angle(S_FF, q * S_FF, res, volume_dx3=2000.0)
        large = cal.measure_contact_angle(S_FF, q * S_FF, res, volume_dx3=4000.0)
        assert abs(small["theta"] - large["theta"]) < 5.0, (q, small, large)
        thetas.append(0.5 * (small["theta"] + large["theta"]))
    assert all(a > b for a, b in zip(thetas, thetas[1:], strict=False)), thetas


@pytest.mark.slow
def test_calibrated_parameters_reproduce_65_degrees():
    res = cal.Resolution(threads=2)
    m = cal.measure_contact_angle(S_FF, S_SF, res, volume_dx3=3000.0)
    assert abs(m["theta"] - 65.0) < 5.0, m
