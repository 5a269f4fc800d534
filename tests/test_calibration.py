"""Calibration of s_ff / s_sf: the contact-angle fitter, the secant step, sessile drops.

Physical answers (docs/calibration.md has the measurements behind every number):

* fitter: on synthetic lattice caps it returns the construction angle within 3°;
* sessile drops (slow, annealed protocol): for three ratios s_sf/s_ff the angles of two
  drop sizes agree within 5°, θ falls monotonically with the ratio, and a fresh run with
  the calibrated water-on-glass parameters reproduces the requested 65° within 5°.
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

#: the paper settings' calibrated water-on-glass parameters at dx = 2e-4 m, N = 40, c = 2.5 m/s
#: (docs/calibration.md; sigma = 0.0728 N/m, theta = 65 deg)
S_FF = cal.WATER_GLASS_PAPER["s_ff"]
S_SF = cal.WATER_GLASS_PAPER["s_sf"]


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
    assert s == pytest.approx(1.50e-5, rel=0.02)        # docs/model.md §5
    assert cal.mean_field_sigma(s, res) == pytest.approx(0.0728, rel=1e-9)


# -- sessile drops ---------------------------------------------------------------------------------
# Annealed protocol (measure_contact_angle defaults: settle 0.4 s, kicks of 0.03 m/s falling to
# zero at 0.25 s; docs/calibration.md §4.7-4.8), s_ff = 1.5e-5 N, advancing from 100°.
# Measured by these tests (87 min on 2 shared cores): 0.7: 63.2° / 64.7°
# (V = 2000 / 4000), 0.8: 51.0° / 53.2°, 0.9: 41.7° / 44.5°; verification 65.1 ± 2.8°.
# Without annealing the drops stop 7-11° higher and the angle grows by about 5° per
# doubling of the volume (6.5° apart at 0.7).
VERIFY = "verify"


@pytest.fixture(scope="module")
def sessile_drops():
    """The six sweep drops (three ratios, 2000 and 4000 cells) and the verification drop
    (3000 cells, calibrated s_sf), two at a time in spawned processes with one thread each:
    about 55 min on 2 cores.  The core is bitwise independent of the thread count, so this
    gives the same angles as a serial run."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    res = cal.Resolution(threads=1)
    ratios = cal.WATER_GLASS_PAPER["ratios"]
    jobs = {(q, 4000.0): (q * S_FF, 4000.0) for q in ratios}      # longest first
    jobs[VERIFY] = (S_SF, 3000.0)
    jobs.update({(q, 2000.0): (q * S_FF, 2000.0) for q in ratios})
    with ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("spawn")) as ex:
        futs = {k: ex.submit(cal.measure_contact_angle, S_FF, s_sf, res, volume_dx3=v)
                for k, (s_sf, v) in jobs.items()}
        out = {k: f.result() for k, f in futs.items()}
    for k, m in out.items():
        print(f"sessile drop {k}: theta = {m['theta']:.2f} +- {m['theta_err']:.2f} deg "
              f"({m['wall_s']:.0f} s)")
    return out


@pytest.mark.slow
@pytest.mark.parametrize("q", cal.WATER_GLASS_PAPER["ratios"])
def test_sessile_angle_size_independent(sessile_drops, q):
    """The angles of a 2000- and a 4000-cell drop agree within 5 deg."""
    small, large = sessile_drops[q, 2000.0], sessile_drops[q, 4000.0]
    assert abs(small["theta"] - large["theta"]) < 5.0, (q, small["theta"], large["theta"])


@pytest.mark.slow
def test_sessile_angle_falls_with_ratio(sessile_drops):
    for v in (2000.0, 4000.0):
        th = [sessile_drops[q, v]["theta"] for q in cal.WATER_GLASS_PAPER["ratios"]]
        assert all(a > b for a, b in zip(th, th[1:], strict=False)), (v, th)


@pytest.mark.slow
def test_calibrated_parameters_reproduce_65_degrees(sessile_drops):
    """A fresh drop of a size not used in the sweep, with the calibrated s_ff and s_sf."""
    m = sessile_drops[VERIFY]
    assert abs(m["theta"] - 65.0) < 5.0, m


# -- the CLI -------------------------------------------------------------------------------------
def test_cli_calibrate_bad_input():
    from pysph_frac.cli import main

    assert main(["calibrate", "--theta", "200"]) == 2
    assert main(["calibrate", "--ratios", "0.7,abc"]) == 2
    assert main(["calibrate", "--sigma", "-1"]) == 2
    assert main(["calibrate", "--density-diffusion", "-0.1"]) == 2


def test_cli_calibrate_writes_json(tmp_path, monkeypatch, capsys):
    """The handler passes the options on and writes the result (the physics is stubbed)."""
    import json

    from pysph_frac.cli import main

    seen = {}

    def fake(sigma, theta, res, **kw):
        seen.update(sigma=sigma, theta=theta, dx=res.dx, c=res.c, n=res.n_neighbours,
                    tension=res.tension,
                    density=(res.density, res.density_diffusion, res.density_diffusion_form),
                    **kw)
        return cal.CalibrationResult(sigma, theta, res.dx, res.h, res.c, res.n_neighbours,
                                     1.5e-5, 1.1e-5, 1.5e-5, 1.07e-5, 0.072, 0.001, 65.5, 2.0,
                                     converged=True)

    monkeypatch.setattr(cal, "calibrate", fake)
    out = tmp_path / "sub" / "cal.json"
    rc = main(["calibrate", "--sigma", "0.05", "--theta", "70", "--dx", "1e-4", "--c", "5",
               "--ratios", "0.6,0.7", "--laplace", "7,9", "--quick", "--out", str(out),
               "--density", "continuity", "--density-diffusion", "0.05",
               "--force", "smooth", "--tension", "bulk"])
    assert rc == 0
    assert seen["density"] == ("continuity", 0.05, "balanced") and seen["tension"] == "bulk"
    assert seen["sigma"] == 0.05 and seen["theta"] == 70 and seen["dx"] == 1e-4
    assert seen["c"] == 5 and seen["ratios"] == [0.6, 0.7] and seen["laplace_radii"] == [7, 9]
    assert seen["film_kw"]["seeds"] == (1,)
    data = json.loads(out.read_text())
    assert data["s_ff"] == 1.5e-5 and data["theta_measured"] == 65.5
    assert "s_ff = 1.5e-05 N" in capsys.readouterr().out


def test_sessile_drop_seeds_change_the_registry_not_the_drop():
    """seed > 0 turns and shifts the cap on the wall lattice: same particles, same height
    above the wall, no particle closer than dx to a solid, another lateral registry."""
    from scipy.spatial import cKDTree

    res = cal.Resolution(threads=1)
    caps = []
    for seed in (0, 1, 2):
        sim, _ = cal.sessile_sim(1.5e-5, 1.1e-5, res, 2000, 100.0, mu=0.05, seed=seed)
        ps = sim.particles
        f = ps.phase == 0
        d, _ = cKDTree(ps.x[~f]).query(ps.x[f])
        assert d.min() >= res.dx * (1 - 1e-9)
        assert ps.x[f, 2].min() == pytest.approx(0.5 * res.dx)
        caps.append(ps.x[f])
    assert len(caps[0]) == len(caps[1]) == len(caps[2])
    frac = [np.mod(c[:, 0] / res.dx, 1.0) for c in caps]
    assert np.ptp(frac[0]) < 1e-9 and np.ptp(frac[1]) > 0.1   # seed 0: columns on the lattice


def test_annealer_kicks_keep_momentum_and_stop():
    """The annealing kicks have the requested rms, no net momentum, and end at t_anneal."""
    res = cal.Resolution(threads=1)
    sim, _ = cal.sessile_sim(1.5e-5, 1.1e-5, res, 500, 100.0, mu=0.05)
    sim.attach()
    kick = cal._annealer(0.02, 1e-3, seed=3)
    i = sim.fluid_idx
    v0 = sim.particles.v[i].copy()
    kick(sim)                                  # t = 0: full amplitude
    d = sim.particles.v[i] - v0
    assert np.allclose(d.sum(axis=0), 0.0, atol=1e-15)
    assert np.std(d) == pytest.approx(0.02, rel=0.1)
    sim.time = 1e-3                            # at t_anneal: nothing
    v1 = sim.particles.v[i].copy()
    kick(sim)
    assert np.array_equal(sim.particles.v[i], v1)
    with pytest.raises(ValueError, match="anneal"):
        cal._annealer(0.01, 0.0, 0)


def test_protocol_scales_with_resolution():
    """Protocol times scale with dx (same number of steps) and are exactly the measured
    protocol at the reference resolution; a kick that outlasts the settling is refused."""
    ref, coarse = cal.Resolution(), cal.Resolution(dx=4e-4)
    assert cal.protocol_time(0.4, ref) == 0.4 and cal.protocol_time(0.25, ref) == 0.25
    assert cal.protocol_time(0.4, coarse) == pytest.approx(0.8, rel=1e-12)
    with pytest.raises(ValueError, match="t_anneal"):
        cal.measure_contact_angle(S_FF, S_SF, ref, volume_dx3=500.0, t_settle=0.1,
                                  t_anneal=0.2)


def test_resolution_carries_the_density_model_and_its_diffusion():
    """Every calibration run is built with the Resolution's density model and, for the
    continuity density, its diffusion delta (the drops and films of the stable row's
    settings are measured at delta = 0.02)."""
    res = cal.Resolution(dx=4e-4, n_neighbours=90, c=14.0, force_model="smooth",
                         density="continuity", density_diffusion=0.02, threads=1)
    sim, _ = cal.sessile_sim(3.8e-4, 2.39e-4, res, 500, 100.0, mu=0.05)
    assert sim.density == "continuity" and sim.density_diffusion == 0.02
    assert cal.Resolution().density_diffusion == 0.1
