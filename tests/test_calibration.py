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
    assert seen["tier"] == "quick" and seen["contact_kw"] == {}
    assert isinstance(seen["tracker"], cal.CalibrationProgress)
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


# -- progress and ETA ----------------------------------------------------------------------------
class _Clock:
    """A settable wall clock [s]."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _plan(tk, n_films=3):
    for it in range(n_films):
        tk.add(("film", it), f"film {it + 1}/{n_films}", 10.0)
    tk.add(("film", "final"), "film (final)", 10.0)
    for i in range(3):
        tk.add(("contact", i), f"contact angle {i + 1}/3", 20.0)
    tk.add("verification", "verification", 20.0)


def test_progress_fraction_eta_and_plan_shrink():
    """The weighted fraction grows monotonically, dropping the films not needed only
    raises it, it ends at 1, and the ETA is elapsed (1 - f)/f."""
    clock = _Clock()
    tk = cal.CalibrationProgress(quiet=True, clock=clock)
    _plan(tk)                                   # 4 films x 10 + 4 drops x 20 = 120
    assert tk.fraction == 0.0 and tk.eta() == math.inf
    seen = [tk.fraction]
    hook = tk.start(("film", 0))
    for frac in np.linspace(0.0, 1.0, 11):
        clock.t += 1.0
        hook(frac, "seed 1" if frac < 0.5 else "seed 2")
        hook(frac * 0.5, "late, smaller report")         # never moves back
        seen.append(tk.fraction)
    assert tk.fraction == pytest.approx(10.0 / 120.0)
    assert tk.elapsed() == pytest.approx(11.0)
    assert tk.eta() == pytest.approx(11.0 * (1 - 10 / 120) / (10 / 120))
    tk.finish(("film", 0))
    # converged after the first film, at a measured point: the rest of the films go
    before = tk.fraction
    for key in [("film", 1), ("film", 2), ("film", "final")]:
        tk.drop(key)
        seen.append(tk.fraction)
    assert tk.fraction == pytest.approx(10.0 / 90.0) and tk.fraction > before
    with pytest.raises(ValueError, match="cannot be dropped"):
        tk.drop(("film", 0))
    for key in [("contact", 0), ("contact", 1), ("contact", 2), "verification"]:
        h = tk.start(key)
        for frac in (0.25, 0.5, 1.0):
            clock.t += 5.0
            h(frac, "start 100 deg")
            seen.append(tk.fraction)
        tk.finish(key)
    assert all(b >= a for a, b in zip(seen, seen[1:], strict=False))
    assert tk.fraction == 1.0 and tk.eta() == 0.0
    tk.close()
    assert tk.elapsed() == pytest.approx(71.0)
    clock.t += 50.0                             # closed: the elapsed time stays
    assert tk.elapsed() == pytest.approx(71.0)


def test_progress_text_lines_without_a_terminal():
    """Not a terminal: one line every log_every_s wall seconds with the unit, the run,
    the elapsed time and the ETA, and a last line at close."""
    import io

    clock = _Clock()
    buf = io.StringIO()
    tk = cal.CalibrationProgress(stream=buf, log_every_s=20.0, clock=clock)
    _plan(tk, 2)                                # 3 films x 10 + 80 = 110
    hook = tk.start(("film", 0))
    for _ in range(12):                         # 5 s between updates, 60 s in all
        clock.t += 5.0
        hook(min(1.0, (clock.t - 100.0) / 60.0), "seed 2")
    lines = buf.getvalue().splitlines()
    assert len(lines) == 3, lines               # at 20, 40 and 60 s
    f = 40.0 / 60.0 * 10.0 / 110.0
    eta = cal.format_duration(40.0 * (1 - f) / f)
    assert lines[1] == f"calibrate: {100 * f:.0f} % (film 1/2, seed 2), elapsed 40s, ETA {eta}"
    tk.write("film 0: done")                    # messages go to stdout, not the stream
    tk.close()
    assert buf.getvalue().splitlines()[-1] == "calibrate: stopped at 9 %, elapsed 1m00s"


def test_progress_bar_on_request():
    """With bar=True (a terminal) and tqdm installed the progress is a bar whose postfix
    names the unit and carries the ETA."""
    import io

    pytest.importorskip("tqdm")
    clock = _Clock()
    buf = io.StringIO()
    tk = cal.CalibrationProgress(stream=buf, bar=True, clock=clock)
    tk.add("a", "film 1/1", 1.0)
    tk.add("b", "verification", 3.0)
    hook = tk.start("a")
    clock.t += 10.0
    hook(1.0, "seed 1")
    tk.finish("a")
    tk.start("b")
    tk.close()
    text = buf.getvalue()
    assert "calibrate" in text and "ETA 30s" in text and "film 1/1" in text


def test_format_duration():
    assert [cal.format_duration(s) for s in (0.4, 45, 190, 3725, math.inf, math.nan)] == [
        "0s", "45s", "3m10s", "1h02m", "?", "?"]


def test_runs_report_their_progress():
    """A film's run reports its simulated time every PROGRESS_EVERY steps: fractions
    that grow to 1 over the seeds (a tiny film, a few dozen steps)."""
    res = cal.Resolution(threads=1)
    got = []
    dt = 2.2e-5
    cal.measure_slab_sigma(1.5e-5, res, thickness=4, width=10, seeds=(1, 2),
                           t_settle=30 * dt, t_avg=10 * dt, spacing=res.dx,
                           on_progress=lambda f, d: got.append((f, d)))
    fr = [f for f, _ in got]
    assert len(got) >= 6 and fr[-1] == pytest.approx(1.0)
    assert all(b >= a - 1e-12 for a, b in zip(fr, fr[1:], strict=False))
    assert {d for _, d in got} == {"seed 1", "seed 2"}
    assert max(f for f, d in got if d == "seed 1") == pytest.approx(0.5)


def test_planned_costs_scale_with_runs_and_time():
    """Costs are fluid particles x steps x runs: twice the seeds or the time, twice the
    cost; the quick tier plans less than the full one."""
    res = cal.Resolution()
    assert cal.film_cost(res, seeds=(1, 2)) == pytest.approx(2 / 3 * cal.film_cost(res))
    assert cal.contact_cost(res, theta_init=(100, 35)) == pytest.approx(
        2 * cal.contact_cost(res))
    assert cal.contact_cost(res, t_settle=0.8, t_avg=0.06) == pytest.approx(
        2 * cal.contact_cost(res))
    q = cal.tier_protocol("quick", res)
    assert cal.film_cost(res, **q["film_kw"]) < cal.film_cost(res)
    assert cal.contact_cost(res, **q["contact_kw"]) < cal.contact_cost(res)
    assert cal.droplet_cost(9, res) > cal.droplet_cost(7, res)


# -- tiers and uncertainty -----------------------------------------------------------------------
def test_tier_protocol_scales_quick_times():
    ref, coarse = cal.Resolution(), cal.Resolution(dx=4e-4)
    q, qc = cal.tier_protocol("quick", ref), cal.tier_protocol("quick", coarse)
    assert q["film_kw"]["seeds"] == (1, 2) and len(q["film_kw"]["seeds"]) >= 2
    assert qc["contact_kw"]["t_settle"] == pytest.approx(2 * q["contact_kw"]["t_settle"])
    assert qc["drop_kw"] == q["drop_kw"]                 # the free drops' times are absolute
    assert cal.tier_protocol("full", ref)["film_kw"] == {}
    with pytest.raises(ValueError, match="tier"):
        cal.tier_protocol("medium", ref)


_TABLE = [
    {"settings": {"force": "shigorina2019", "dx": 2e-4, "n_neighbours": 40.0, "c": 2.5,
                  "tension": "full", "density": "summation", "annealed": True},
     "sigma_sys_rel": 0.02, "theta_sys_deg": 4.0, "s_ff_rel": 0.0, "s_sf_rel": 0.05},
    {"settings": {"force": "smooth", "dx": 4e-4, "n_neighbours": 90.0, "c": 5.0,
                  "tension": "none", "density": "summation", "annealed": False},
     "sigma_sys_rel": 0.01, "theta_sys_deg": 2.0, "s_ff_rel": 0.0, "s_sf_rel": 0.01},
]


def test_quick_error_model_exact_and_nearest():
    paper = cal.quick_error_model(cal.Resolution(), True, _TABLE)
    assert paper["exact"] and paper["sigma_sys_rel"] == 0.02
    liquid = cal.Resolution(dx=4e-4, n_neighbours=90, c=5.0, force_model="smooth",
                            tension="none")
    assert cal.quick_error_model(liquid, False, _TABLE)["exact"]
    # the same liquid at dx = 2e-4: the nearest entry of the same force, as a relative value
    fine = cal.quick_error_model(cal.Resolution(n_neighbours=90, c=5.0, force_model="smooth",
                                                tension="none"), False, _TABLE)
    assert not fine["exact"] and fine["settings"]["force"] == "smooth"
    # the shipped table covers the CLI's default settings and the liquid ones at 0.4 mm
    assert cal.quick_error_model(cal.Resolution())["exact"]
    assert cal.quick_error_model(liquid, annealed=False)["exact"]


_BARE_ZERO = r"\+-\s*0(?:\.0*)?(?![\d.eE])"


def _result(tier, seeds_sigma, theta_err=2.0):
    res = cal.Resolution()
    film = {"sigma": float(np.mean(seeds_sigma)),
            "sigma_err": cal._mean_err(seeds_sigma)[1],
            "seeds": [{"sigma": v} for v in seeds_sigma]}
    out = cal.CalibrationResult(0.0728, 65.0, res.dx, res.h, res.c, res.n_neighbours,
                                1.5e-5, 1.0e-5, 1.5e-5, 1.07e-5, film["sigma"],
                                film["sigma_err"], 65.5, theta_err, tier=tier)
    out.verification = {"theta": 65.5, "theta_err": theta_err, "runs": [{}]}
    return out, film, res


@pytest.mark.parametrize("seeds", [[0.0711, 0.0711], [0.0711]])
def test_quick_zero_spread_gets_the_error_model(seeds):
    """A quick result whose seeds agree to round-off (or that has one seed) reports the
    measured quick-vs-full difference as its uncertainty and says so."""
    import re

    out, film, res = _result("quick", seeds)
    cal._set_uncertainties(out, film, res, annealed=True)
    model = cal.quick_error_model(res)
    assert out.sigma_err_within == 0.0
    assert out.sigma_err == pytest.approx(model["sigma_sys_rel"] * 0.0711) and out.sigma_err > 0
    assert ("round-off" if len(seeds) > 1 else "one seed") in out.sigma_err_basis
    assert "full tier" in out.sigma_err_basis
    assert out.theta_err == pytest.approx(math.hypot(2.0, model["theta_sys_deg"]))
    text = out.summary()
    assert "tier: quick" in text and "sigma uncertainty" in text
    assert not re.search(_BARE_ZERO, text), text


def test_quick_seed_scatter_adds_in_quadrature():
    out, film, res = _result("quick", [0.0700, 0.0720])
    cal._set_uncertainties(out, film, res, annealed=True)
    rel = cal.quick_error_model(res)["sigma_sys_rel"]
    assert out.sigma_err == pytest.approx(math.hypot(0.001, rel * 0.071))
    assert out.sigma_err_within == pytest.approx(0.001)
    assert "standard error over 2 seeds" in out.sigma_err_basis


def test_full_tier_without_scatter_never_prints_zero():
    """The full tier reports its within-run errors; a zero one is named, not printed."""
    import re

    out, film, res = _result("full", [0.0730, 0.0730], theta_err=0.0)
    cal._set_uncertainties(out, film, res, annealed=True)
    assert out.error_model is None and out.sigma_err == 0.0
    text = out.summary()
    assert "uncertainty not estimated" in text and "round-off" in text
    assert not re.search(_BARE_ZERO, text), text
    assert re.search(_BARE_ZERO, "sigma = 0.07 +- 0 N/m")           # the pattern works
    assert not re.search(_BARE_ZERO, "sigma = 0.07 +- 0.0021 N/m")


def test_calibrate_plans_and_shrinks(monkeypatch):
    """calibrate() with the measurements stubbed: the films after convergence are
    dropped from the plan, every unit ends done, and the quick result carries its tier
    and the error-model uncertainty."""
    import io

    calls = []

    def film(s_ff, res, on_progress=None, **kw):
        calls.append(("film", kw["seeds"]))
        for f in (0.3, 0.7, 1.0):
            on_progress(f, "seed 1")
        return {"s_ff": s_ff, "sigma": 0.0711, "sigma_err": 0.0, "p_aniso": 0.0,
                "seeds": [{"sigma": 0.0711}, {"sigma": 0.0711}], "wall_s": 1.0}

    def drop(s_ff, s_sf, res, on_progress=None, **kw):
        calls.append(("drop", kw["t_settle"]))
        on_progress(1.0, "start 100 deg")
        q = s_sf / s_ff
        th = math.degrees(math.acos(2 * q - 1))
        return {"ratio": q, "theta": th, "theta_err": 1.0, "runs": [{}], "wall_s": 1.0}

    monkeypatch.setattr(cal, "measure_slab_sigma", film)
    monkeypatch.setattr(cal, "measure_contact_angle", drop)
    tk = cal.CalibrationProgress(stream=io.StringIO(), log_every_s=1e9)
    out = cal.calibrate(0.0728, 65.0, cal.Resolution(), tier="quick", tracker=tk)
    assert calls[0] == ("film", (1, 2)) and len([c for c in calls if c[0] == "film"]) == 1
    assert tk.planned == [("film", 0), ("contact", 0), ("contact", 1), ("contact", 2),
                          "verification"]
    assert tk.fraction == 1.0
    assert out.tier == "quick" and out.sigma_err > 0 and out.error_model["exact"]
    assert out.theta_err > 1.0 and "full tier" in out.theta_err_basis
    assert calls[1][1] == pytest.approx(0.1)            # the quick sessile settling
