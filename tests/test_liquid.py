"""Does the model fluid flow like a liquid?  Films against the Nusselt flux and shear
waves against their analytic decay, with the pairwise force on (docs/liquid.md).

The liquid settings (smooth force shape, N = 90) are checked with the calibrated water
strengths; the paper's settings (Eq 11 at N = 40) are checked to fail the same
diagnostics, which documents their flaw and keeps the diagnostics able to see it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate
from scipy.special import beta

import pysph_frac as pf
from pysph_frac import calibration as cal
from pysph_frac.kernels import support_from_n
from pysph_frac.liquid import (
    film_flux,
    lattice_pressure,
    lattice_shear_strength,
    shear_wave,
    yield_stress,
)

LIQ = cal.WATER_GLASS
LIQ_COARSE = cal.WATER_GLASS_COARSE
PAPER = cal.WATER_GLASS_PAPER


def _force(preset, s_sf=True):
    cls = pf.registry.lookup("force", preset["force"])
    return cls(s_ff=preset["s_ff"], s_sf=preset["s_sf"] if s_sf else 0.0)


def test_presets_name_their_settings():
    assert LIQ["force"] == LIQ_COARSE["force"] == "smooth"
    assert LIQ["n_neighbours"] == LIQ_COARSE["n_neighbours"] == 90.0
    assert PAPER["force"] == "shigorina2019" and PAPER["n_neighbours"] == 40.0


def test_the_liquid_sweep_s_stable_row_runs_the_continuity_preset():
    """The stable row of examples/reduced_sweep_liquid.toml runs the continuity density
    with the strengths and settings of WATER_GLASS_COARSE_CONTINUITY, and the preset's
    Resolution carries its density model."""
    from pathlib import Path

    from pysph_frac.sweep import load_sweep

    path = Path(__file__).resolve().parents[1] / "examples" / "reduced_sweep_liquid.toml"
    if not path.exists():
        pytest.skip("examples/ not available")
    p = cal.WATER_GLASS_COARSE_CONTINUITY
    res = cal.resolution_of(p)
    assert (res.density, res.density_diffusion, res.density_diffusion_form) == (
        "continuity", 0.1, "balanced")
    stable = [c for c in load_sweep(path).cases if c.values["injection.Q"] == 8.1e-5]
    assert len(stable) == 6
    for case in stable:
        o = case.overrides
        assert o["density.model"] == p["density"] and o["eos.tension"] == p["tension"]
        assert o["density.diffusion"] == p["density_diffusion"]
        assert o["density.diffusion_form"] == p["density_diffusion_form"]
        assert o["force.s_ff"] == p["s_ff"] and o["force.s_sf"] == p["s_sf"]
        assert o["eos.c"] == p["c"]


def test_liquid_example_scene_uses_the_preset():
    from pathlib import Path

    from pysph_frac.scene import load_scene

    path = Path(__file__).resolve().parents[1] / "examples" / "reduced_fracture_liquid.toml"
    if not path.exists():
        pytest.skip("examples/ not available")
    c = load_scene(path).config
    assert c["force"]["model"] == LIQ_COARSE["force"]
    assert c["force"]["s_ff"] == LIQ_COARSE["s_ff"] and c["force"]["s_sf"] == LIQ_COARSE["s_sf"]
    assert c["particles"]["dx"] == LIQ_COARSE["dx"] and c["eos"]["tension"] == "none"
    # calibrated at c = 5 m/s; the fracture takes c = 10 m/s for its weak compressibility,
    # which with the tension-free EOS needs no recalibration (sigma: 7 % from 2.5 to 5 m/s)
    assert LIQ_COARSE["c"] == 5.0 and c["eos"]["c"] == 10.0
    assert c["kernel"]["h"] == pytest.approx(support_from_n(LIQ_COARSE["dx"], 90.0))


@pytest.mark.parametrize("c", [5.0, 14.0])
def test_tension_free_liquid_has_no_tensile_strength_below_rho0(c):
    """The static mechanical pressure (EOS plus the pair force's virial) of a periodic
    lattice of calibrated water (dx = 0.4 mm): with the tension-free EOS it stops falling
    at rho0, at about -7 sigma/h (the cohesive virial: the liquid's tensile strength),
    and rises again as the lattice is stretched further (dP/drho < 0: a stretched bulk
    separates into liquid and voids).  With the EOS tension it keeps falling, by the
    Tait tension of the stretch."""
    f = _force(LIQ_COARSE)
    dx = LIQ_COARSE["dx"]
    h = support_from_n(dx, 90.0)
    kw = dict(dx=dx, c=c, n_neighbours=90.0)
    rhos = [1.0, 0.99, 0.97, 0.95]
    p_none = [lattice_pressure(f, dx * r ** (-1 / 3), tension="none", **kw) for r in rhos]
    p_full = [lattice_pressure(f, dx * r ** (-1 / 3), tension="full", **kw) for r in rhos]
    strength = -min(p_none)
    assert 0.5 * 7 * LIQ_COARSE["sigma"] / h < strength < 1.5 * 7 * LIQ_COARSE["sigma"] / h
    assert p_none[1] < p_none[2] < p_none[3]            # negative compressibility
    assert all(np.diff(p_full) < 0)                      # stiffens as it is stretched
    # the same pair part, plus the Tait tension of a 5 % stretch (-1.1 kPa at c = 5 m/s)
    assert p_full[-1] - p_none[-1] < 0.9 * pf.Tait(rho0=1000.0, c=c).pressure(950.0)


def test_lattice_count():
    from pysph_frac import surface

    assert surface.lattice_count(1.5, 1.0) == 6 + 12     # faces and edges, not corners
    h, dx = support_from_n(4e-4, 90.0), 4e-4
    q = h / dx
    n = int(q) + 1
    direct = sum(1 for i in range(-n, n + 1) for j in range(-n, n + 1) for k in range(-n, n + 1)
                 if 0 < i * i + j * j + k * k < q * q)
    assert surface.lattice_count(h, dx) == direct == 388


def test_smooth_force_shape_and_mean_field():
    f = pf.SmoothPairwiseForce(s_ff=1.0)
    h = support_from_n(2e-4, 90.0)
    q0 = 0.45
    assert not f.uses_table()
    assert f.q0 == q0
    r = np.linspace(0.0, 1.2 * h, 2001)
    q = r / h
    exact = np.where(q < 1, q * np.clip(1 - q, 0, None) ** 3 * (q0 - q), 0.0)
    np.testing.assert_allclose(f.compiled(h).shape(r), exact, rtol=0, atol=1e-15)
    # smooth at the origin (Eq 11 repels with 7 s there) and at the support
    assert f.shape(np.array([0.0]), h)[0] == 0.0
    # repulsive below q0, attractive above
    assert np.all(exact[(q > 0) & (q < q0)] > 0) and np.all(exact[(q > q0) & (q < 1)] < 0)
    # lambda = (pi/8) h^5 [B(7,4) - q0 B(6,4)] with the sign of -int r^4 f
    lam = math.pi / 8 * h**5 * (beta(7, 4) - q0 * beta(6, 4))
    val, _ = integrate.quad(lambda t: t**4 * float(f.shape(np.array([t]), h)[0]), 0, h)
    assert f.lambda_coefficient(h) == pytest.approx(-math.pi / 8 * val, rel=1e-10)
    assert f.lambda_coefficient(h) == pytest.approx(-lam, rel=1e-10)
    # the bulk virial is proportional to q0 B(5,4) - B(6,4): zero at q0 = B(6,4)/B(5,4)
    # = 5/9, cohesive below (the default, which holds the liquid without EOS tension)
    neutral = pf.SmoothPairwiseForce(s_ff=1.0, q0=beta(6, 4) / beta(5, 4))
    assert neutral.q0 == pytest.approx(5 / 9)
    assert abs(neutral.virial_pressure(h, 1.0)) < 1e-12 * h**4
    half = pf.SmoothPairwiseForce(s_ff=1.0, q0=0.5)
    ratio = f.virial_pressure(h, 1.0) / half.virial_pressure(h, 1.0)
    assert f.virial_pressure(h, 1.0) < 0
    assert ratio == pytest.approx((q0 * beta(5, 4) - beta(6, 4)) / (0.5 * beta(5, 4) - beta(6, 4)),
                                  rel=1e-6)



def test_solid_fluid_zero_crossing_and_its_mean_field_angle():
    """q0_sf changes the solid-fluid shape only; the mean-field angle follows Young's law
    with the pair integrals, and reduces to cos(theta) = 2 s_sf/s_ff - 1 at q0_sf = q0."""
    h = support_from_n(4e-4, 90.0)
    r = np.linspace(0.0, h, 501)
    same = pf.SmoothPairwiseForce(s_ff=1.0, s_sf=0.63)
    assert same.q0_sf is None and same.q0_solid == same.q0
    assert same.mean_field_contact_angle(h) == pytest.approx(
        math.degrees(math.acos(2 * 0.63 - 1)), rel=1e-9)
    barrier = pf.SmoothPairwiseForce(s_ff=1.0, s_sf=0.63, q0_sf=5 / 9)
    np.testing.assert_array_equal(barrier.shape(r, h), same.shape(r, h))
    q = r / h
    np.testing.assert_allclose(barrier.solid_shape(r, h),
                               q * (1 - q) ** 3 * (5 / 9 - q), rtol=0, atol=1e-15)
    ck = barrier.compiled(h)
    np.testing.assert_allclose(ck.shape(r, 0), same.shape(r, h), rtol=0, atol=1e-15)
    np.testing.assert_allclose(ck.shape(r, 1), barrier.solid_shape(r, h), rtol=0, atol=1e-15)
    lam_sf = math.pi / 8 * h**5 * (beta(7, 4) - 5 / 9 * beta(6, 4))
    assert barrier.lambda_coefficient(h, 1) == pytest.approx(-lam_sf, rel=1e-9)
    # the same mean-field angle needs s_sf larger by lambda / lambda_sf
    s_sf = barrier.s_sf_for_contact_angle(h, 65.0)
    assert s_sf == pytest.approx(0.5 * (1 + math.cos(math.radians(65.0)))
                                 * beta_ratio(), rel=1e-9)
    assert pf.SmoothPairwiseForce(s_ff=1.0, s_sf=s_sf, q0_sf=5 / 9) \
        .mean_field_contact_angle(h) == pytest.approx(65.0, rel=1e-9)


def beta_ratio() -> float:
    """lambda(q0 = 0.45) / lambda(q0 = 5/9) of the smooth shape."""
    return (beta(7, 4) - 0.45 * beta(6, 4)) / (beta(7, 4) - 5 / 9 * beta(6, 4))

def test_lattice_shear_strength_equals_a_direct_sum():
    """The layer sum against a brute-force pair sum between two slabs of a laterally
    periodic simple cubic lattice, the upper slab shifted by u along x."""
    from pysph_frac._reference import loops as ref

    a, h = 1.0, 3.42
    force = pf.PairwiseForce2019(s_ff=1.0)
    rr = np.linspace(0.0, h, 20001)
    f = force.shape(rr, h)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(rr))])
    U = cum[-1] - cum
    n, L = 5, 8 * a                                    # layers per slab, lateral period
    g = (np.arange(8) + 0.5) * a
    X, Y, Z = (v.ravel() for v in np.meshgrid(g, g, np.arange(n) * a, indexing="ij"))

    def gamma(u):
        lower = np.stack([X, Y, -Z], 1)
        upper = np.stack([(X + u) % L, Y, Z + a], 1)
        x = np.vstack([lower, upper])
        i, j, _, r = ref.pairs(x, h, [0, 0, -50], [L, L, 50], [True, True, False])
        cross = (i < len(X)) & (j >= len(X))
        return float(np.interp(r[cross], rr, U, right=0.0).sum()) / L**2

    layer = lattice_shear_strength(force, h, a, n_shift=48)
    g0, g_half = gamma(0.0), gamma(0.5 * a)
    assert layer["gamma_range"] == pytest.approx(abs(g_half - g0), rel=1e-6)
    du = a / 48
    slope = max(abs(gamma((k + 1) * du) - gamma((k - 1) * du)) / (2 * du) for k in range(24))
    assert layer["tau_max"] == pytest.approx(slope, rel=1e-6)


def test_smooth_force_lattice_is_far_weaker_than_the_paper_force():
    """The pair force's ideal shear strength: the scale of the yield stress."""
    paper = lattice_shear_strength(_force(PAPER), support_from_n(2e-4, 40.0), 2e-4)
    liquid = lattice_shear_strength(_force(LIQ), support_from_n(2e-4, 90.0), 2e-4)
    assert 20.0 < paper["tau_max"] < 40.0            # measured 28 Pa: tens of Pa
    assert liquid["tau_max"] < 0.05 * paper["tau_max"]


def test_yield_stress_interpolates_on_the_ladder():
    assert yield_stress([3, 10, 30], [0.5, 0.9, 1.0]) == pytest.approx(
        math.exp(math.log(10) + 0.5 * (math.log(30) - math.log(10))))
    assert yield_stress([3, 10], [0.97, 1.0]) == 3.0
    assert yield_stress([3, 10], [0.1, 0.2]) == math.inf


@pytest.mark.parametrize("g", [2.0, 20.0], ids=["3Pa", "30Pa"])
def test_film_flows_like_a_liquid(g):
    """Calibrated water, dx = 0.2 mm: the Nusselt flux within 5 % at 3 and at 30 Pa."""
    r = film_flux(_force(LIQ), dx=LIQ["dx"], g=g, n_neighbours=LIQ["n_neighbours"],
                  c=LIQ["c"], tension=LIQ["tension"], threads=2)
    assert r["tau_wall"] == pytest.approx(1000 * g * 8 * 2e-4, rel=1e-3)
    assert r["ratio"] == pytest.approx(1.0, abs=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("tau", [3.0, 30.0], ids=["3Pa", "30Pa"])
def test_coarse_film_flows_like_a_liquid(tau):
    """Calibrated water, dx = 0.4 mm (the fracture scenes): the same at 3 and 30 Pa."""
    dx = LIQ_COARSE["dx"]
    r = film_flux(_force(LIQ_COARSE), dx=dx, g=tau / (1000 * 8 * dx),
                  n_neighbours=LIQ_COARSE["n_neighbours"], c=LIQ_COARSE["c"],
                  tension=LIQ_COARSE["tension"], threads=2)
    assert r["ratio"] == pytest.approx(1.0, abs=0.05)


def test_film_with_the_paper_settings_does_not_flow():
    """Eq 11 at N = 40 with its calibrated strengths: a film under 3 Pa carries no flux
    (measured -0.005 of Nusselt): the yield stress the liquid settings remove."""
    r = film_flux(_force(PAPER), g=2.0, threads=2)
    assert abs(r["ratio"]) < 0.1


def test_shear_wave_decays_at_the_viscous_rate():
    r = shear_wave(_force(LIQ, s_sf=False), n_neighbours=LIQ["n_neighbours"], c=LIQ["c"],
                   tension=LIQ["tension"], U=0.02, threads=2)
    assert r["rate_ratio"] == pytest.approx(1.0, abs=0.05)
    assert r["rho_p99"] < 0.03


def test_shear_wave_with_the_paper_settings_grows():
    """Eq 11 at N = 40: the sheared lattice gives way and the wave grows."""
    r = shear_wave(_force(PAPER, s_sf=False), U=0.02, threads=2)
    assert r["amp_end"] > 1.0 and r["rate_ratio"] < 0


@pytest.mark.slow
@pytest.mark.parametrize("preset,t_settle", [(LIQ_COARSE, 0.3), (LIQ, 0.15)],
                         ids=["0.4mm", "0.2mm"])
def test_contact_angle_from_both_sides_without_annealing(preset, t_settle):
    """A 2000-cell sessile drop reaches the preset's theta within 5 deg from a spreading
    (100 deg) and from a dewetting (35 deg) start, without annealing (liquid settings;
    the times scale with dx).  Measured: 68.4 and 62.1 deg at dx = 0.4 mm, 68.8 and
    63.1 deg at 0.2 mm (docs/liquid.md)."""
    res = cal.resolution_of(preset, threads=2)
    m = cal.measure_contact_angle(preset["s_ff"], preset["s_sf"], res,
                                  theta_init=(100.0, 35.0), t_settle=t_settle,
                                  t_avg=t_settle / 6, mu=0.05, anneal_dv=0.0)
    for run in m["runs"]:
        assert run["theta"] == pytest.approx(preset["theta"], abs=5.0), m["runs"]


@pytest.mark.slow
def test_free_drops_round_up_and_obey_laplace():
    """Free drops of the liquid settings (dx = 0.2 mm, R = 9 and 11 dx = 2-2.5 h): every
    configuration rounds up (the paper's settings freeze one rotated-lattice drop at an
    asphericity of 1.07-1.11), and the Laplace sigma p_mech R/2 approaches the film sigma
    from below as R grows (measured 0.0597 and 0.0647 N/m against 0.0734 on films: a
    curvature correction of about one dx, docs/liquid.md)."""
    res = cal.resolution_of(LIQ, threads=2)
    r9 = cal.measure_droplet(9.0, LIQ["s_ff"], res, seeds=(1, 2, 3), t_settle=0.04,
                             t_avg=0.005)
    r11 = cal.measure_droplet(11.0, LIQ["s_ff"], res, seeds=(2,), t_settle=0.04, t_avg=0.005)
    assert r9["asphericity_max"] < 1.02
    assert r9["sigma"] < r11["sigma"] < LIQ["sigma"]
    assert r11["sigma"] == pytest.approx(LIQ["sigma"], rel=0.2)
    assert r9["com_drift"] < 1e-3 * LIQ["dx"]


def _block(n, mass_factor=1.0):
    dx = 4e-4
    x = pf.geometry.box_lattice([0, 0, 0], [n * dx] * 3, dx)
    ps = pf.ParticleSet()
    ps.add(x, 1000.0 * dx**3 * mass_factor, pf.particles.FLUID)
    dom = pf.Domain(lo=[-10 * dx] * 3, hi=[(n + 10) * dx] * 3)
    sim = pf.Simulation(ps, dom, pf.WendlandC2(h=support_from_n(dx, 90.0)),
                        pf.Tait(rho0=1000.0, c=2.5), dx=dx, n_threads=1)
    sim.attach()
    sim.update_density()
    return sim


@pytest.mark.parametrize("mass_factor", [1.0, 1.05, 0.95])
def test_compressibility_sees_compression_not_cut_supports(mass_factor):
    """A lattice cube at rest, 20^3 cells, N = 90: every particle within h of its faces has
    a cut support (summation density down to ~0.3 rho0), yet the interior sits at the
    lattice sum dx^3 sum W; with 5 % more mass per particle it is 5 % denser."""
    from pysph_frac.liquid import compressibility

    sim = _block(20, mass_factor)
    dx, h = 4e-4, sim.kernel.h
    g = np.arange(-5, 6) * dx
    r = np.sqrt(g[:, None, None] ** 2 + g[None, :, None] ** 2 + g[None, None, :] ** 2)
    lattice = dx**3 * float(np.sum(sim.kernel.w(np.minimum(r, h)) * (r < h)))
    c = compressibility(sim)
    assert c["p99_all"] > 0.3                       # the faces: cut supports
    assert 0.02 < c["interior_fraction"] < 0.3     # a core more than h from every face
    assert c["p99_interior"] == pytest.approx(abs(mass_factor * lattice - 1), abs=1e-9)
    assert c["median_interior"] == pytest.approx(abs(mass_factor * lattice - 1), abs=1e-9)
    # the interior's dilation (a lighter lattice reads lighter; cut supports do not count)
    assert c["p99_dilation_interior"] == pytest.approx(max(1 - mass_factor * lattice, 0.0),
                                                       abs=1e-9)
    assert c["mach"] == 0.0


def _compressibility_of(scene, tmp_path, threads=1):
    """Run a scene with its weak-compressibility monitor (every 2.5 ms) and return the
    monitor's aggregate (maxima over the samples after the start-up, 15 ms)."""
    import json

    sc = scene.with_overrides({"output.dir": str(tmp_path), "output.vtu_every": 0.0,
                               "output.checkpoint_every": 0.0, "run.threads": threads,
                               "analysis.compressibility_every": 2.5e-3})
    sim, _ = sc.build(progress=False)
    sim.run(**sc.run_kwargs(sim))
    return json.loads((tmp_path / "compressibility.json").read_text())


@pytest.mark.slow
def test_default_scene_is_weakly_compressible(tmp_path):
    """The paper's criterion in the built-in default scene (c = 5 m/s), after the
    start-up: p99 |rho/rho0 - 1| of the interior and p99 compression of all free fluid at
    most 3 %, v_max/c at most 0.3 (measured: 1.8 %, 2.7 %, 0.15; c = 2.5 m/s gives up to
    5.5 % and Mach 0.38)."""
    from pysph_frac.scene import load_default_scene

    agg = _compressibility_of(load_default_scene(), tmp_path, threads=2)
    assert agg["samples_after_startup"] >= 6
    assert agg["max_interior_fraction_after_startup"] > 0.3
    assert agg["max_p99_interior_after_startup"] <= 0.03
    assert agg["max_p99_compression_after_startup"] <= 0.03
    assert agg["max_mach_after_startup"] <= 0.3


@pytest.mark.slow
def test_reduced_fracture_liquid_is_weakly_compressible(tmp_path):
    """examples/reduced_fracture_liquid.toml as it is (Q = 1e-5 m^3/s, c = 10 m/s, to
    0.065 s; about 6 min on one core): the rivulets' p99 compression after the start-up at
    most 3 % and v_max/c at most 0.3 (measured: 2.3 %, 0.11; at 7 m/s 3.3 %)."""
    from pathlib import Path

    from pysph_frac.scene import load_scene

    path = Path(__file__).resolve().parents[1] / "examples" / "reduced_fracture_liquid.toml"
    if not path.exists():
        pytest.skip("examples/ not available")
    agg = _compressibility_of(load_scene(path), tmp_path)
    assert agg["samples_after_startup"] >= 15
    assert agg["max_p99_compression_after_startup"] <= 0.03
    assert agg["max_mach_after_startup"] <= 0.3
