"""Front tracking (Eqs 24-25), stability and normalisation (Eqs 22-27), fingertips (Eqs 35-36).

Analytic answers: synthetic fronts advancing at known speeds, the paper's K_s and Q_crit,
power laws with known exponents, and the limits of the tip-length model.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from pysph_frac.analysis.fingers import (
    fingertips,
    fluid_clusters,
    tip_length_eq35,
    tip_length_model,
)
from pysph_frac.analysis.front import (
    FrontTracker,
    critical_flux,
    front_depths,
    front_statistics,
    is_stable,
    load_front_csv,
    normalised_velocity,
    power_law_fit,
    saturated_conductivity,
    scaled_velocity,
    section_velocities,
    specific_discharge,
)

# the paper's set-up (docs/model.md §9)
B, D, L = 2e-3, 0.1, 0.3
RHO, G, MU = 1000.0, 9.81, 1.296e-3


def synthetic_front(v, t, z0=0.0, noise=0.0, L=L, seed=0):
    """depth_i(t) = min(z0 + v_i t, L) (+ noise): a front stopping at the outlet."""
    rng = np.random.default_rng(seed)
    z = z0 + np.outer(t, v)
    z += noise * rng.standard_normal(z.shape)
    return np.minimum(z, L)


# -- Eqs 24-25 ----------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["arrival", "window", "increments", "lsq"])
def test_constant_velocities_recovered_exactly(method):
    v = np.linspace(0.1, 0.4, 20)
    t = np.arange(0.0, 1.0, 0.005)
    z = synthetic_front(v, t)
    got = section_velocities(t, z, method=method, end_depth=0.25)
    np.testing.assert_allclose(got, v, rtol=1e-9)
    st = front_statistics(got)
    assert st.n == 20
    assert st.mean == pytest.approx(v.mean(), rel=1e-9)
    assert st.std == pytest.approx(np.sqrt(np.mean((v - v.mean()) ** 2)), rel=1e-9)


def test_window_counts_late_and_dry_strips():
    """Drops sliding at one speed u that enter the strips at different times: "arrival" gives
    u everywhere; "window" (the leading front's transit, dry time counting as zero) gives the
    displacement each strip makes inside that window, computed here by hand."""
    u, zs, ze = 0.4, 0.002, 0.014
    t = np.linspace(0.0, 0.1, 2001)
    delay = np.array([0.0, 0.005, 0.02, 0.05, np.inf])   # entry time at depth 0
    z = np.where(t[:, None] >= delay, u * (t[:, None] - delay), np.nan)
    z = np.minimum(z, 0.024)
    np.testing.assert_allclose(section_velocities(t, z, method="arrival", start_depth=zs,
                                                  end_depth=ze)[:4], u, rtol=1e-9)
    got = section_velocities(t, z, method="window", start_depth=zs, end_depth=ze)
    ta, tb = zs / u, ze / u                                # the leading strip (no delay)
    zhat = np.clip(u * (np.array([tb]) - delay[:4]), zs, ze)
    np.testing.assert_allclose(got[:4], (zhat - zs) / (tb - ta), rtol=1e-6, atol=1e-12)
    assert got[0] == pytest.approx(u) and got[3] == 0.0 and got[4] == 0.0
    assert 0 < got[2] < got[1] < u
    nan_dry = section_velocities(t, z, method="window", start_depth=zs, end_depth=ze,
                                 dry_as_zero=False)
    assert np.isnan(nan_dry[4]) and nan_dry[3] == 0.0
    # a flat front: both methods agree
    flat = np.minimum(np.outer(t, np.full(3, u)), 0.024)
    np.testing.assert_allclose(section_velocities(t, flat, method="window", start_depth=zs,
                                                  end_depth=ze), u, rtol=1e-9)


def test_without_end_depth_the_outlet_plateau_biases_the_paper_average():
    """The front sits at the outlet after t = L/v: averaging to the end of the run halves v."""
    v = np.full(20, 0.3)
    t = np.linspace(0.0, 2.0, 401)  # reaches L at 1 s, then a 1 s plateau
    z = synthetic_front(v, t)
    np.testing.assert_allclose(section_velocities(t, z, method="arrival"), 0.15, rtol=1e-9)
    np.testing.assert_allclose(section_velocities(t, z, method="arrival", end_depth=0.9 * L),
                               0.3, rtol=1e-9)
    # the deepest particle never quite reaches the outlet (deleted beyond it): with
    # end_depth = L the window runs on over the plateau
    z = np.minimum(z, L - 1e-4)
    v_at_L = section_velocities(t, z, end_depth=L)
    np.testing.assert_allclose(v_at_L, (L - 1e-4) / 2.0, rtol=1e-9)


@pytest.mark.parametrize("method,tol", [("arrival", 0.02), ("lsq", 0.01)])
def test_noisy_fronts(method, tol):
    rng = np.random.default_rng(3)
    v = rng.uniform(0.2, 0.6, 20)
    t = np.arange(0.0, 0.6, 0.002)
    z = synthetic_front(v, t, noise=5e-4, seed=1)  # 0.5 mm noise ~ 2.5 dx
    got = section_velocities(t, z, method=method, end_depth=0.25, start_depth=0.01)
    np.testing.assert_allclose(got, v, rtol=tol)
    st = front_statistics(got)
    assert st.mean == pytest.approx(v.mean(), rel=tol)
    assert st.std == pytest.approx(v.std(), abs=tol * v.mean())


def test_arrival_uses_the_running_maximum_and_interpolated_crossings():
    """A droplet leaves the strip at the end: the raw front recedes, the running max does not.

    ``increments`` telescopes to the net raw displacement over the window; ``arrival`` uses
    first-passage times, exact for a straight front even on an irregular sampling.
    """
    t = np.arange(0.0, 1.0, 0.01)
    z = 0.2 * t
    z[95:] -= 0.03  # the deepest droplet drifted out of the strip at t = 0.95 s
    z = z[:, None]
    arr = section_velocities(t, z, method="arrival")[0]
    inc = section_velocities(t, z, method="increments")[0]
    assert arr == pytest.approx(0.2 * 0.94 / 0.99, rel=1e-9)  # stalls after 0.94 s
    assert inc == pytest.approx((0.2 * 0.99 - 0.03) / 0.99, rel=1e-9)
    rng = np.random.default_rng(5)
    t = np.sort(rng.uniform(0.0, 1.0, 60))
    z = np.minimum(0.3 * t, 0.25)[:, None]
    assert section_velocities(t, z, end_depth=0.2)[0] == pytest.approx(0.3, rel=1e-9)


def test_stalling_and_dry_sections():
    t = np.arange(0.0, 1.0, 0.01)
    z = np.empty((len(t), 3))
    z[:, 0] = 0.25 * t                   # steady
    z[:, 1] = np.minimum(0.25 * t, 0.02)  # stalls at 2 cm after 0.08 s
    z[:, 2] = np.nan                      # never wetted
    for m in ("arrival", "increments", "lsq"):
        v = section_velocities(t, z, method=m)
        assert v[0] == pytest.approx(0.25, rel=1e-9)
        assert abs(v[1]) < 0.03, m
        assert v[2] == 0.0
    v = section_velocities(t, z, method="arrival", dry_as_zero=False)
    assert math.isnan(v[2])
    st = front_statistics(v)
    assert st.n == 2 and st.mean == pytest.approx((0.25 + v[1]) / 2)
    # a start depth never reached counts as dry
    assert section_velocities(t, z, start_depth=0.05)[1] == 0.0


def test_time_window_and_validation():
    t = np.arange(0.0, 1.0, 0.01)
    z = np.where(t < 0.5, 0.1 * t, 0.05 + 0.3 * (t - 0.5))[:, None]
    assert section_velocities(t, z, t_start=0.5)[0] == pytest.approx(0.3, rel=1e-9)
    assert section_velocities(t, z, t_end=0.45)[0] == pytest.approx(0.1, rel=1e-9)
    with pytest.raises(ValueError, match="method"):
        section_velocities(t, z, method="bogus")
    with pytest.raises(ValueError, match="increasing"):
        section_velocities(t[::-1], z)
    with pytest.raises(ValueError, match="end_depth"):
        section_velocities(t, z, start_depth=0.1, end_depth=0.05)
    assert front_statistics([np.nan, np.nan]).n == 0


# -- Eqs 22, 23, 26, 27 ---------------------------------------------------------------------
def test_paper_conductivity_and_critical_flux():
    ks = saturated_conductivity(B, RHO, G, MU)
    assert ks == pytest.approx(2.52, abs=0.005)
    assert ks == pytest.approx(RHO * G * B**2 / (12 * MU), rel=1e-12)
    qc = critical_flux(B, D, RHO, G, MU, phi=0.0)
    assert qc == pytest.approx(5.05e-4, rel=5e-3)
    assert critical_flux(B, D, RHO, G, MU, phi=math.radians(60)) == pytest.approx(qc / 2)
    q = specific_discharge(qc, B, D)
    assert q == pytest.approx(ks, rel=1e-12)
    assert is_stable(q, ks) and not is_stable(0.99 * q, ks)
    assert is_stable(0.6 * ks, ks, phi=math.radians(60))
    np.testing.assert_array_equal(is_stable(np.array([1.0, 3.0]), ks), [False, True])
    # Table 2 of the paper: q = 0.02 m/s at Q = 4e-6, v* = 76 1/s from v = 0.15 m/s
    assert specific_discharge(4e-6, B, D) == pytest.approx(0.02)
    assert normalised_velocity(0.15, B) == pytest.approx(75.0)
    np.testing.assert_allclose(normalised_velocity(np.array([0.15, 2.53]), B), [75, 1265])
    assert scaled_velocity(ks / 2, ks) == pytest.approx(0.5)


@pytest.mark.parametrize("p", [0.48, 0.5, 0.55])
def test_power_law_fit(p):
    q = np.geomspace(0.02, 4.0, 9)
    fit = power_law_fit(q, 600.0 * q**p)
    assert fit.p == pytest.approx(p, abs=1e-12)
    assert fit.prefactor == pytest.approx(600.0, rel=1e-10)
    assert fit.r2 == pytest.approx(1.0)
    noisy = 600.0 * q**p * np.exp(0.05 * np.random.default_rng(0).standard_normal(9))
    f2 = power_law_fit(q, noisy)
    assert f2.p == pytest.approx(p, abs=0.05) and 0.95 < f2.r2 < 1.0
    assert math.isnan(power_law_fit([1.0], [2.0]).p)
    # non-positive and NaN points are left out
    assert power_law_fit([*q, 0.0, 1.0], [*(600.0 * q**p), 5.0, np.nan]).p == pytest.approx(p)


# -- FrontTracker ---------------------------------------------------------------------------
def fake_sim(x, phase, time=0.0, step=0):
    return SimpleNamespace(particles=SimpleNamespace(x=np.asarray(x, float),
                                                     phase=np.asarray(phase, np.int8)),
                           time=time, step=step)


def test_front_depths_strips_periodic_wrap_and_filters():
    # width 0.1 m, 4 strips of 2.5 cm; inlet at z = 0, flow towards -z
    x = np.array([[0.01, 0, -0.05], [0.02, 0, -0.07], [0.03, 0, -0.01],
                  [0.11, 0, -0.02],   # wraps to x = 0.01: strip 0, shallower than 0.07
                  [-0.01, 0, -0.09],  # wraps to x = 0.09: strip 3
                  [0.06, 0, 0.004]])  # above the inlet (piston zone): depth < 0
    d = front_depths(x, n_sections=4, width=0.1, z_inlet=0.0)
    np.testing.assert_allclose(d[[0, 1, 3]], [0.07, 0.01, 0.09])
    assert math.isnan(d[2])
    d = front_depths(x, n_sections=4, width=0.1, z_inlet=0.0, min_depth=0.02)
    assert math.isnan(d[1])
    d = front_depths(x, n_sections=4, width=0.1, z_inlet=0.0, periodic=False)
    assert math.isnan(d[3])
    # flow towards +z from an inlet at z = -1
    d = front_depths([[0.01, 0.0, -0.8]], n_sections=1, width=0.1, z_inlet=-1.0, flow_sign=1)
    np.testing.assert_allclose(d, [0.2])


def test_front_of_resolved_fluid_ignores_isolated_particles():
    """min_neighbours: only particles with enough fluid neighbours within the radius count.
    A lattice body (width 10 cells, straddling the periodic seam, 3 cells thick, down to
    9 cells deep), a lone particle and a 3-particle cluster below it; the neighbour counts
    agree with a brute-force periodic count."""
    dx, W = 1e-3, 0.04
    i, j, k = np.meshgrid(np.arange(-5, 5), np.arange(3), np.arange(1, 10), indexing="ij")
    body = np.stack([(i.ravel() + 0.5) * dx, j.ravel() * dx, -k.ravel() * dx], axis=1)
    lone = [[0.01, 0.001, -0.03]]
    cluster = [[0.035, 0.001, -0.02], [0.036, 0.001, -0.02], [0.035, 0.002, -0.02]]
    x = np.concatenate([body, lone, cluster])
    kw = dict(n_sections=4, width=W, z_inlet=0.0)
    raw = front_depths(x, **kw)
    np.testing.assert_allclose(raw, [0.009, 0.03, np.nan, 0.02])
    res = front_depths(x, min_neighbours=6, radius=1.5 * dx, **kw)
    np.testing.assert_allclose(res, [0.009, np.nan, np.nan, 0.009])   # body on both sides
    # brute-force periodic neighbour counts
    from pysph_frac.analysis.front import _neighbour_counts

    u = np.mod(x[:, 0], W)
    d = x[:, None, :] - x[None, :, :]
    d[..., 0] = (np.mod(u[:, None] - u[None, :] + W / 2, W)) - W / 2
    brute = (np.sqrt((d**2).sum(-1)) <= 1.5 * dx).sum(1) - 1
    np.testing.assert_array_equal(_neighbour_counts(x, 0, W, True, 1.5 * dx), brute)
    with pytest.raises(ValueError, match="radius"):
        front_depths(x, min_neighbours=3, **kw)


def test_front_tracker_csv_and_restart(tmp_path):
    n = 5
    xs = (np.arange(n) + 0.5) * 0.02  # one column of particles per strip

    def state_at(t):
        z = -0.1 * t * (1 + np.arange(n))  # strip i advances at 0.1 (i + 1) m/s
        x = np.column_stack([xs, np.zeros(n), z])
        x = np.vstack([x, [[0.05, 0.0, -1.0]]])  # a solid particle, deep: ignored
        return x, np.array([0] * n + [1])

    def drive(tr, sim, t_stop, dt=0.01):
        tr.start(sim, t_stop, None)
        while sim.time < t_stop - 1e-12:
            sim.step += 1
            sim.time = round(sim.step * dt, 12)
            sim.particles.x, sim.particles.phase = state_at(sim.time)
            tr.after_step(sim)
        tr.finish(sim)

    x, ph = state_at(0.0)
    sim = fake_sim(x, ph)
    tr = FrontTracker(tmp_path, every_time=0.05, n_sections=n, x0=0.0, width=0.1, z_inlet=0.0)
    drive(tr, sim, 0.3)
    t, z = load_front_csv(tmp_path / "front.csv")
    np.testing.assert_allclose(t, np.arange(7) * 0.05, atol=1e-12)
    np.testing.assert_allclose(z, np.outer(t, 0.1 * (1 + np.arange(n))), atol=1e-12)
    assert (tmp_path / "front.csv").read_text().splitlines()[0] == \
        "time_s,depth_0,depth_1,depth_2,depth_3,depth_4"
    assert (tmp_path / "front.json").exists()
    np.testing.assert_allclose(section_velocities(t, z), 0.1 * (1 + np.arange(n)), rtol=1e-9)

    # checkpoint at t = 0.15 s (4 rows), then the run went on to 0.3 s and was killed
    ref_t, ref_z = t.copy(), z.copy()
    tr2 = FrontTracker(tmp_path / "b", every_time=0.05, n_sections=n, width=0.1, z_inlet=0.0)
    x, ph = state_at(0.0)
    sim2 = fake_sim(x, ph)
    drive(tr2, sim2, 0.15)
    st, t_ck, step_ck = tr2.state(), sim2.time, sim2.step
    assert st["rows"] == 4 and all(isinstance(v, int | float) for v in st.values())
    drive(tr2, sim2, 0.3)  # rows after the checkpoint, to be dropped on restart
    tr3 = FrontTracker(tmp_path / "b", every_time=0.05, n_sections=n, width=0.1, z_inlet=0.0)
    tr3.restore(st)
    x, ph = state_at(t_ck)
    sim3 = fake_sim(x, ph, time=t_ck, step=step_ck)
    tr3.start(sim3, 0.3, None)
    t3, _ = load_front_csv(tmp_path / "b" / "front.csv")
    np.testing.assert_allclose(t3, ref_t[:4], atol=1e-12)  # truncated at the checkpoint
    tr3.start = lambda *a: None  # already started
    drive(tr3, sim3, 0.3)
    t3, z3 = load_front_csv(tmp_path / "b" / "front.csv")
    np.testing.assert_allclose(t3, ref_t, atol=1e-12)
    np.testing.assert_allclose(z3, ref_z, atol=1e-12)

    # the checkpoint reporter ran first at the checkpoint's step: the tracker's state is from
    # before its report of that step, which the restart then writes from the restored state
    tr5 = FrontTracker(tmp_path / "b", every_time=0.05, n_sections=n, width=0.1, z_inlet=0.0)
    tr5.restore({"index": 3, "next_time": 0.15, "rows": 3})
    x, ph = state_at(t_ck)
    tr5.start(fake_sim(x, ph, time=t_ck, step=step_ck), 0.3, None)
    t5, z5 = load_front_csv(tmp_path / "b" / "front.csv")
    np.testing.assert_allclose(t5, ref_t[:4], atol=1e-12)
    np.testing.assert_allclose(z5, ref_z[:4], atol=1e-12)
    assert tr5.state()["rows"] == 4 and tr5.next_time == pytest.approx(0.2)

    # a fresh tracker (nothing restored) starts a new file
    tr4 = FrontTracker(tmp_path / "b", every_time=0.05, n_sections=n, width=0.1, z_inlet=0.0)
    x, ph = state_at(0.0)
    tr4.start(fake_sim(x, ph), 0.3, None)
    assert len(load_front_csv(tmp_path / "b" / "front.csv")[0]) == 1


def test_front_tracker_select_and_errors(tmp_path):
    x = np.array([[0.01, 0, -0.05], [0.01, 0, -0.08]])
    sim = fake_sim(x, [0, 0])
    tr = FrontTracker(tmp_path, every_steps=1, n_sections=1, width=0.1, z_inlet=0.0,
                      select=lambda s: s.particles.x[:, 2] > -0.06)
    assert tr.depths(sim)[0] == pytest.approx(0.05)
    with pytest.raises(ValueError, match="every_time"):
        FrontTracker(tmp_path, width=0.1, z_inlet=0.0)
    with pytest.raises(ValueError, match="flow_sign"):
        FrontTracker(tmp_path, 0.1, width=0.1, z_inlet=0.0, flow_sign=0)


# -- fingertips (Eqs 35-36) -----------------------------------------------------------------
def test_tip_length_model_limits():
    Lb = 0.01
    assert tip_length_model(0.0, Lb, eps=0.0) == pytest.approx(Lb)
    assert tip_length_eq35(0.0, Lb, phi=math.radians(60)) == pytest.approx(2 * Lb)
    assert tip_length_eq35(0.5, Lb) == pytest.approx(2 * Lb)
    vh = 1 - np.logspace(-1, -6, 6)
    L35 = tip_length_eq35(vh, Lb)
    np.testing.assert_allclose(L35 * (1 - vh), Lb)  # diverges like 1/(1 - v)
    assert np.all(np.diff(L35) > 0) and L35[-1] > 1e3
    assert tip_length_eq35(1.0, Lb) == math.inf
    # Eq 36: the same stagnant limit; diverges like (1 - v)^(eps - 1)
    assert tip_length_model(0.0, Lb) == pytest.approx(Lb)
    L36 = tip_length_model(vh, Lb, eps=0.1)
    np.testing.assert_allclose(L36 * (1 - vh) ** 0.9, Lb)
    assert np.all(L36 < L35)
    # explicit heads: (psi_w (1-v)^eps - psi_d) / ((1-v) cos phi)
    got = tip_length_model(0.3, None, eps=0.1, psi_w=0.02, psi_d=0.005, phi=0.2)
    assert got == pytest.approx((0.02 * 0.7**0.1 - 0.005) / (0.7 * math.cos(0.2)))
    assert tip_length_model(0.0, None, psi_w=0.02, psi_d=0.005) == pytest.approx(0.015)
    with pytest.raises(ValueError):
        tip_length_model(0.1, None)


def _lattice_box(lo, n, dx):
    axes = [lo[a] + (np.arange(n[a]) + 0.5) * dx for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def test_fingertips_on_synthetic_fingers():
    """A finger: a 4 mm tip of width 6 mm on a 1 mm wide tail; and a detached slug."""
    dx = 2e-4
    b = 10 * dx
    tail = _lattice_box((0.020, 0.0, -0.040), (5, 10, 200), dx)   # z in [-0.040, 0)
    tip = _lattice_box((0.0175, 0.0, -0.044), (30, 10, 20), dx)  # z in [-0.044, -0.040)
    slug = _lattice_box((0.070, 0.0, -0.120), (25, 10, 40), dx)  # 8 mm long, detached
    x = np.vstack([tail, tip, slug])
    v = np.zeros_like(x)
    v[:, 2] = -0.3
    v[len(tail):len(tail) + len(tip), 2] = -0.5
    lab = fluid_clusters(x, 1.5 * dx, periodic_axis=0, period=0.1)
    assert lab.max() == 1 and np.all(lab[:len(tail) + len(tip)] == 0)
    f = fingertips(x, v=v, dx=dx, z_inlet=0.0, width=0.1, aperture=b)
    assert len(f) == 2
    slug_f, fin = f  # sorted by depth
    assert slug_f.detached and not fin.detached
    assert fin.necked
    assert fin.length == pytest.approx(0.004, abs=1e-12)
    assert fin.width == pytest.approx(0.006, rel=0.05)
    assert fin.velocity == pytest.approx(0.5, rel=1e-9)  # flow_sign * v_z, v_z = -0.5
    assert fin.front_depth == pytest.approx(0.044 - 0.5 * dx)
    assert fin.section == int(0.02 / 0.005)
    assert slug_f.length == pytest.approx(0.008, abs=1e-12)  # no neck: whole slug
    assert slug_f.velocity == pytest.approx(0.3)
    # periodic across the width: a finger straddling x = 0 is one cluster
    wrap = _lattice_box((-0.002, 0.0, -0.01), (20, 10, 10), dx) % np.array([0.1, 1, 1]) \
        - np.array([0, 0, 1])
    assert fluid_clusters(wrap, 1.5 * dx, periodic_axis=0, period=0.1).max() == 0
    assert fingertips(np.zeros((0, 3)), dx=dx, z_inlet=0.0, width=0.1) == []


# -- figures --------------------------------------------------------------------------------
def test_plots_write_png(tmp_path):
    pytest.importorskip("matplotlib")
    from pysph_frac.analysis import plots

    t = np.linspace(0.0, 1.0, 50)
    z = synthetic_front(np.linspace(0.2, 0.4, 20), t)
    v = section_velocities(t, z, end_depth=0.27)
    Q = np.array([4e-6, 2e-5, 1e-4])
    vm = {"smooth": (Q, [0.15, 0.4, 0.9]), "D10": (Q, [0.13, 0.36, 0.7])}
    sd = {"smooth": (Q, [0.03, 0.03, 0.002]), "D10": (Q, [0.04, 0.04, 0.004])}
    vs = {k: (Q / (B * D), np.asarray(y) / B) for k, (_, y) in vm.items()}
    paths = [
        plots.plot_front_positions(t, z, tmp_path / "front.png", length=L, v_sec=v, title="x"),
        plots.plot_mean_velocity(vm, tmp_path / "fig3.png"),
        plots.plot_velocity_std(sd, tmp_path / "fig4.png"),
        plots.plot_vstar(vs, tmp_path / "fig7.png"),
        # replicates as error bars, the paper drawn at the same q/K_s of a reduced set-up
        plots.plot_mean_velocity(vm, tmp_path / "fig3e.png", errors=sd, paper_Q_factor=0.1,
                                 paper_v_factor=0.28),
        plots.plot_velocity_std(sd, tmp_path / "fig4e.png", errors=sd, paper_Q_factor=0.1,
                                paper_v_factor=0.28),
        plots.plot_vstar(vs, tmp_path / "fig7s.png", paper_factor=0.28),
        plots.plot_tip_length({"smooth": ([0.1, 0.5], [0.011, 0.02])}, tmp_path / "fig8.png"),
    ]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*.tmp"))


def test_front_record_is_made_durable_at_each_checkpoint(tmp_path, monkeypatch):
    """The front record is rewritten at every sample without an fsync; every checkpoint
    (and the run's end) fsyncs it first, so the rows a checkpoint counts are on disk."""
    from pathlib import Path

    import pysph_frac.io.atomic as atomic
    import pysph_frac.reporters as reporters
    from pysph_frac.bench import build_case
    from pysph_frac.reporters import CheckpointReporter

    events = []
    inside = []       # fsyncs are expected only inside sync_file and save_checkpoint
    sims = []
    real_fsync, real_sync, real_save = atomic.os.fsync, reporters.sync_file, \
        reporters.save_checkpoint

    def fsync(fd):   # (front.json, written once at the start, is durable)
        if not inside and sims and sims[0].step > 0:
            events.append("stray fsync")
        return real_fsync(fd)

    def sync(p):
        events.append(("sync", Path(p).name, len(load_front_csv(p)[0])))
        inside.append(1)
        try:
            return real_sync(p)
        finally:
            inside.pop()

    def save(p, st):
        events.append(("checkpoint", st["attrs"]["FrontTracker.rows"]))
        inside.append(1)
        try:
            return real_save(p, st)
        finally:
            inside.pop()

    monkeypatch.setattr(atomic.os, "fsync", fsync)
    monkeypatch.setattr(reporters, "sync_file", sync)
    monkeypatch.setattr(reporters, "save_checkpoint", save)
    sim = build_case(8, pf=False)
    sims.append(sim)
    tr = FrontTracker(tmp_path, every_steps=1, n_sections=2, width=sim.domain.hi[0],
                      z_inlet=sim.domain.hi[2])
    sim.add_reporter(tr)
    sim.add_reporter(CheckpointReporter(tmp_path, every_steps=3, keep=5, at_finish=False))
    sim.run(n_steps=4)
    # 5 samples (steps 0-4) written without an fsync; the checkpoint at step 3 synced
    # the record of its 4 rows just before it was saved, the run's end all 5
    assert events == [("sync", "front.csv", 4), ("checkpoint", 4), ("sync", "front.csv", 5)]
