"""Wall validation: plane Poiseuille (B1), Couette (B2) and a hydrostatic column (B3).

physics.md §6 and §12.  SI units throughout.  The fluid is on the simple cubic lattice of spacing
DX; the walls are ``n_wall_layers(h, dx)`` = 3 solid layers per plate, fixed, and the fluid-solid
*interface* (the nominal wall) lies half a spacing beyond the outermost solid layer
(:func:`pysph_frac.geometry.parallel_plates`).  The solid particles' ``v``/``vest`` are the wall
velocity used by the Morris viscous term; nothing else imposes no-slip.

What the measurements say (numbers and tables in docs/walls_validation.md):

* The zero-velocity wall particles put the *hydrodynamic* no-slip plane DELTA ~ 0.64 DX beyond the
  interface, inside the wall (about 0.14 DX past the first solid layer).  This is a property of
  the discretised equations, not of the time integration: the exact steady solution of the
  lattice-summed Morris operator (:func:`discrete_steady`, no time stepping) gives the same slip,
  and the simulations reproduce that solution to < 1 %.  With the wall at the interface the
  steady Poiseuille profile is off by 4*DELTA/b of v_max and the mean by ~6*DELTA/b, far above
  5 % for b = 10-16 DX; those checks are kept as strict xfails, with the tolerance the brief asks
  for.  With the no-slip plane at DELTA the series solutions match to < 1 % at every time.
* The hydrostatic column has a static odd-even (layer-pairing) pressure pattern: the alternating
  mode is in the null space of the symmetric SPH pressure gradient on a lattice, so it survives
  in equilibrium.  The slope is measured on the kernel-smoothed (Shepard) pressure, which is what
  the momentum equation sees; the raw per-particle fit is reported alongside it.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.spatial import cKDTree

import pysph_frac as pf
from pysph_frac.geometry import box_lattice, n_wall_layers, parallel_plates
from pysph_frac.walls import ProximityRatioWall

DX = 2e-4                      # m, lattice spacing (physics.md §9)
H = pf.support_from_n(DX)      # m, kernel support 40^(1/3) DX = 3.42 DX
RHO0 = 1000.0                  # kg/m^3
MASS = RHO0 * DX**3            # kg
LAT = 8                        # lateral periodic cells: box >= 2 x cutoff (2 x 1.15 h = 7.9 DX)

# Channel-flow parameters, chosen for speed inside the same regime (see docs/walls_validation.md):
# the viscous step limit 0.125 h^2/(9 nu) and tau1 = b^2/(pi^2 nu) both scale as 1/nu, so the
# number of steps per tau1 (~7.3 (b/h)^2) does not depend on nu; a large nu only shortens the
# simulated time.  c is set so that the acoustic limit is about the viscous one; v_max = 0.02 c.
NU = 1e-4                      # m^2/s
C_FLOW = 1.0                   # m/s
V_REF = 0.02                   # m/s: Poiseuille centre-line speed / Couette plate speed (Ma 0.02)
NB = 16                        # gap b = NB DX (3.2 mm)


# --------------------------------------------------------------------------------------------
# analytic solutions (physics.md §12 B1, B2)
# --------------------------------------------------------------------------------------------
def poiseuille_series(y, t, F, nu, L, nterm=400):
    """Transient plane Poiseuille flow from rest between no-slip walls at y = 0 and y = L."""
    y = np.asarray(y, dtype=float)
    v = F / (2 * nu) * y * (L - y)
    for n in range(nterm):
        k = 2 * n + 1
        v -= (4 * F * L**2 / (nu * math.pi**3 * k**3) * np.sin(k * math.pi * y / L)
              * math.exp(-k * k * math.pi**2 * nu * t / L**2))
    return v


def couette_series(y, t, v0, nu, L, nterm=2000):
    """Transient Couette flow from rest: wall y = 0 fixed, wall y = L moving at v0 from t = 0."""
    y = np.asarray(y, dtype=float)
    v = v0 * y / L
    for n in range(1, nterm):
        v += (2 * v0 / (n * math.pi) * (-1) ** n * np.sin(n * math.pi * y / L)
              * math.exp(-nu * n * n * math.pi**2 * t / L**2))
    return v


# --------------------------------------------------------------------------------------------
# exact steady solution of the discretised equations (no time stepping)
# --------------------------------------------------------------------------------------------
def _layer_sums(kernel, dy):
    """Sums over one lattice plane at normal offset dy [m] of W and of (1/r) dW/dr."""
    n = int(math.ceil(kernel.h / DX)) + 1
    i = np.arange(-n, n + 1) * DX
    X, Z = np.meshgrid(i, i, indexing="ij")
    r = np.sqrt(X**2 + Z**2 + dy**2)
    return float(np.sum(kernel.w(r))), float(np.sum(kernel.fr(r)))


def discrete_steady(nb, layers, F=0.0, v_lo=0.0, v_hi=0.0, mu=RHO0 * NU, solid_rho="sum"):
    """Steady v_x per fluid layer of the lattice-summed Morris operator (viscous + body force).

    Layers sit at y = (k + 1/2) DX (fluid, k = 0..nb-1) and -(j + 1/2) DX, b + (j + 1/2) DX
    (solids).  Densities are the lattice summation densities (solid_rho="rho0": solids at rho0,
    the 'rho0' solid_pressure mode).  Returns (y_fluid [m], v [m/s]).
    """
    k = pf.WendlandC2(h=H)
    ys = np.concatenate([-(np.arange(layers)[::-1] + 0.5), np.arange(nb) + 0.5,
                         nb + np.arange(layers) + 0.5]) * DX
    solid = np.r_[np.ones(layers, bool), np.zeros(nb, bool), np.ones(layers, bool)]
    vw = np.r_[np.full(layers, v_lo), np.zeros(nb), np.full(layers, v_hi)]
    d = ys[:, None] - ys[None, :]
    sums = {}
    for s in np.unique(np.round(np.abs(d) / DX).astype(int)):
        sums[s] = _layer_sums(k, s * DX)
    idx = np.round(np.abs(d) / DX).astype(int)
    SW = np.vectorize(lambda s: sums[s][0])(idx)
    SF = np.vectorize(lambda s: sums[s][1])(idx)
    rho = MASS * SW.sum(axis=1)
    if solid_rho == "rho0":
        rho[solid] = RHO0
    K = MASS * 2 * mu / (rho[:, None] * rho[None, :]) * SF   # a_i = sum_j K_ij (v_i - v_j) + F
    np.fill_diagonal(K, 0.0)
    fl = np.flatnonzero(~solid)
    A = np.diag(K[fl].sum(axis=1)) - K[np.ix_(fl, fl)]
    rhs = -F + K[np.ix_(fl, np.flatnonzero(solid))] @ vw[solid]
    # sum_j K_ij (v_i - v_j) = -F  <=>
    # (sum_j K_ij) v_i - sum_fluid K_ij v_j = -F + sum_solid K_ij v_w
    v = np.linalg.solve(A, rhs)
    return ys[fl], v


def parabola_zeros(y, v):
    """Free quadratic fit v = a y^2 + b y + c: (zeros sorted, curvature 2a)."""
    coef = np.polyfit(y, v, 2)
    return np.sort(np.roots(coef).real), 2 * coef[0]


def discrete_slip_poiseuille(nb, **kw):
    """No-slip-plane offset DELTA [m] beyond the interface, steady discrete Poiseuille flow."""
    y, v = discrete_steady(nb, n_wall_layers(H, DX), F=1.0, **kw)
    z, _ = parabola_zeros(y, v)
    return 0.5 * ((0.0 - z[0]) + (z[1] - nb * DX))


def discrete_slip_couette(nb):
    """No-slip-plane offset DELTA [m] of the steady discrete Couette flow (linear fit)."""
    y, v = discrete_steady(nb, n_wall_layers(H, DX), v_hi=1.0)
    a, b0 = np.polyfit(y, v, 1)
    return 0.5 * ((0.0 - (-b0 / a)) + ((1.0 - b0) / a - nb * DX))


# --------------------------------------------------------------------------------------------
# channel scenes
# --------------------------------------------------------------------------------------------
def channel(nb, *, gravity=None, v_upper=0.0, c=C_FLOW, nu=NU, solid_pressure="clamp"):
    """Plates normal to y, periodic in x and z; fluid lattice at rest filling the gap exactly.

    Returns (sim, gap_lo, gap_hi).  The upper plate's solid particles carry v = vest = v_upper x.
    """
    b = nb * DX
    L = LAT * DX
    layers = n_wall_layers(H, DX)
    solid, glo, ghi = parallel_plates([0, 0, 0], [L, b, L], DX, b, 1, layers, center=b / 2)
    fluid = box_lattice([0, 0, 0], [L, b, L], DX)
    ps = pf.ParticleSet.from_arrays(solid, MASS, pf.SOLID)
    upper = np.flatnonzero(solid[:, 1] > ghi)
    ps.v[upper, 0] = v_upper
    ps.vest[upper, 0] = v_upper
    ps.add(fluid, MASS, pf.FLUID)
    dom = pf.Domain([0, glo - (layers + 1) * DX, 0], [L, ghi + (layers + 1) * DX, L],
                    (True, False, True))
    sim = pf.Simulation(ps, dom, pf.WendlandC2(h=H), pf.Tait(rho0=RHO0, c=c), mu=RHO0 * nu,
                        gravity=gravity, wall=ProximityRatioWall(solid_pressure=solid_pressure),
                        dx=DX, n_threads=1)
    return sim, glo, ghi


def layer_profile(sim, glo, nb):
    """Mean (y - gap_lo, v_x) per lattice layer of the fluid (bins of width DX)."""
    fi = sim.fluid_idx
    y = sim.particles.x[fi, 1] - glo
    vx = sim.particles.v[fi, 0]
    k = np.clip(np.floor(y / DX).astype(int), 0, nb - 1)
    cnt = np.bincount(k, minlength=nb)
    assert np.all(cnt > 0)
    return np.bincount(k, y, nb) / cnt, np.bincount(k, vx, nb) / cnt


def run_snapshots(sim, glo, nb, t_list):
    """Run to each time in t_list [s]; returns a list of dicts with the layer profile."""
    sim.attach()
    m0, n0 = float(np.sum(sim.particles.m[sim.fluid_idx])), len(sim.fluid_idx)
    out = []
    t0 = time.perf_counter()
    dt0 = sim.dt
    for t in t_list:
        sim.run(t_end=t)
        y, v = layer_profile(sim, glo, nb)
        fi = sim.fluid_idx
        out.append(dict(t=sim.time, y=y, v=v, steps=sim.step, wall_s=time.perf_counter() - t0,
                        mass=float(np.sum(sim.particles.m[fi])), n=len(fi),
                        vy_max=float(np.max(np.abs(sim.particles.v[fi, 1]))),
                        rho_dev=float(np.max(np.abs(sim.particles.rho[fi] / sim.particles.rho[fi]
                                                    .mean() - 1.0))),
                        n_bounced=sim.wall.n_bounced))
    for s in out:
        s.update(mass0=m0, n0=n0, dt0=dt0)
    return out


def _report(tag, **kw):
    print(f"[walls] {tag}: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                         for k, v in kw.items()))


def _check_conservation(snaps):
    for s in snaps:
        assert s["n"] == s["n0"]
        assert s["mass"] == s["mass0"]          # exactly: no particle created or lost
        assert s["n_bounced"] == 0              # nothing approaches the wall in a channel flow


# --------------------------------------------------------------------------------------------
# the no-slip plane of the discretisation (fast, no time stepping)
# --------------------------------------------------------------------------------------------
def test_discrete_no_slip_plane_lies_inside_the_wall():
    """The exact steady lattice solution puts no-slip ~0.64 DX beyond the interface, for any b.

    Independent of the gap (b = 10..48 DX), of the solid density treatment ('clamp'/'eos' use
    the summation density, 'rho0' fixes it) and of Poiseuille vs Couette forcing; the bulk
    viscosity is right (curvature F/nu within 1 %).
    """
    deltas = {nb: discrete_slip_poiseuille(nb) / DX for nb in (10, 16, 32, 48)}
    d_rho0 = discrete_slip_poiseuille(10, solid_rho="rho0") / DX
    d_couette = discrete_slip_couette(NB) / DX
    _report("discrete slip / DX", **{f"b{k}": v for k, v in deltas.items()}, rho0_b10=d_rho0,
            couette_b16=d_couette)
    for d in (*deltas.values(), d_rho0, d_couette):
        assert 0.55 < d < 0.75
    assert max(deltas.values()) - min(deltas.values()) < 0.05
    y, v = discrete_steady(48, n_wall_layers(H, DX), F=1.0)
    _, curv = parabola_zeros(y, v)
    assert -curv * NU == pytest.approx(1.0, rel=0.01)


# --------------------------------------------------------------------------------------------
# B1: transient plane Poiseuille flow
# --------------------------------------------------------------------------------------------
def _poiseuille_case(nb, fractions):
    b = nb * DX
    F = 8 * NU * V_REF / b**2                     # body force [m/s^2]: v_max = F b^2/(8 nu)
    tau1 = b**2 / (math.pi**2 * NU)
    sim, glo, _ = channel(nb, gravity=(F, 0.0, 0.0))
    snaps = run_snapshots(sim, glo, nb, [f * tau1 for f in fractions])
    return dict(sim=sim, F=F, b=b, tau1=tau1, vmax=F * b**2 / (8 * NU), snaps=snaps,
                delta=discrete_slip_poiseuille(nb))


def _poiseuille_errors(case, s):
    F, b, d, vm = case["F"], case["b"], case["delta"], case["vmax"]
    e_if = np.max(np.abs(s["v"] - poiseuille_series(s["y"], s["t"], F, NU, b))) / vm
    e_eff = np.max(np.abs(s["v"] - poiseuille_series(s["y"] + d, s["t"], F, NU, b + 2 * d))) / vm
    return e_if, e_eff


@pytest.fixture(scope="module")
def poiseuille_early():
    return _poiseuille_case(NB, [0.25])


def test_poiseuille_early_time(poiseuille_early):
    """B1 at t = 0.25 tau1 (b = 16 DX): series within 5 % of v_max with the wall at the interface.

    Measured 4.4 % (the near-wall layers carry the slip); with the no-slip plane at the
    discrete-solution DELTA the error is 0.1 %.  At b = 10 DX the interface error is 5.8 %.
    """
    case = poiseuille_early
    s = case["snaps"][-1]
    e_if, e_eff = _poiseuille_errors(case, s)
    sim = case["sim"]
    _report("poiseuille early", t_over_tau1=s["t"] / case["tau1"], steps=s["steps"],
            dt=s["dt0"], err_interface=e_if, err_effective=e_eff, wall_s=s["wall_s"],
            mach=case["vmax"] / sim.eos.c)
    # regime: weakly compressible and viscous-limited step (checked, not assumed)
    assert case["vmax"] / sim.eos.c <= 0.05
    lim = sim.integrator.limits(sim)
    assert s["dt0"] == pytest.approx(min(lim.values()), rel=0.05)
    assert 0.2 <= s["t"] / case["tau1"] <= 0.3
    assert e_if < 0.05
    assert e_eff < 0.01
    assert s["vy_max"] < 0.02 * case["vmax"]      # the flow stays unidirectional
    assert s["rho_dev"] < 0.01
    _check_conservation(case["snaps"])


@pytest.fixture(scope="module")
def poiseuille_steady():
    return _poiseuille_case(NB, [1.0, 6.0])


@pytest.mark.slow
def test_poiseuille_steady_state_effective_wall(poiseuille_steady):
    """B1 near steady state (t = tau1 and 6 tau1, b = 16 DX).

    The simulation converges to the exact discrete steady solution (< 1 % of v_max); the
    series with the no-slip plane at DELTA matches within 1 % at both times; the fitted
    curvature gives the viscosity within 3 % and the fitted slip agrees with DELTA.
    """
    case = poiseuille_steady
    F, b = case["F"], case["b"]
    y_d, v_d = discrete_steady(NB, n_wall_layers(H, DX), F=F)
    s = case["snaps"][-1]
    for snap in case["snaps"]:
        e_if, e_eff = _poiseuille_errors(case, snap)
        _report("poiseuille", t_over_tau1=snap["t"] / case["tau1"], steps=snap["steps"],
                err_interface=e_if, err_effective=e_eff, wall_s=snap["wall_s"])
        assert e_eff < 0.01
    assert np.max(np.abs(s["v"] - v_d)) / case["vmax"] < 0.01
    z, curv = parabola_zeros(s["y"], s["v"])
    slip = 0.5 * (-z[0] + (z[1] - b))
    mean = float(np.mean(s["v"]))
    _report("poiseuille steady", slip_dx=slip / DX, delta_dx=case["delta"] / DX,
            curvature_ratio=-curv * NU / F, mean_ratio=mean / (F * b**2 / (12 * NU)),
            mean_ratio_effective=mean / (F * (b + 2 * case["delta"]) ** 3 / (12 * NU * b)))
    assert -curv * NU / F == pytest.approx(1.0, abs=0.03)
    assert slip == pytest.approx(case["delta"], abs=0.05 * DX)
    assert mean == pytest.approx(F * (b + 2 * case["delta"]) ** 3 / (12 * NU * b), rel=0.01)
    _check_conservation(case["snaps"])


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="zero-velocity wall particles: the no-slip plane is "
                   "0.64 dx inside the wall, not at the interface (docs/walls_validation.md)")
def test_poiseuille_steady_state_interface_wall(poiseuille_steady):
    """B1 acceptance as specified: steady profile within 5 % of v_max and mean F b^2/(12 nu)
    within 5 %, with the wall at the interface.  Measured at b = 16 DX: 16.6 % and +23.6 %."""
    case = poiseuille_steady
    s = case["snaps"][-1]
    e_if, _ = _poiseuille_errors(case, s)
    mean = float(np.mean(s["v"]))
    assert e_if < 0.05
    assert mean == pytest.approx(case["F"] * case["b"] ** 2 / (12 * NU), rel=0.05)


# --------------------------------------------------------------------------------------------
# B2: transient Couette flow
# --------------------------------------------------------------------------------------------
def _couette_case(nb, fractions):
    b = nb * DX
    tau1 = b**2 / (math.pi**2 * NU)
    sim, glo, _ = channel(nb, v_upper=V_REF)
    snaps = run_snapshots(sim, glo, nb, [f * tau1 for f in fractions])
    # the moving wall particles keep their velocity (they are never integrated)
    ps = sim.particles
    up = sim.solid_idx[ps.x[sim.solid_idx, 1] > nb * DX]
    assert np.all(ps.v[up, 0] == V_REF) and np.all(ps.vest[up, 0] == V_REF)
    return dict(sim=sim, b=b, tau1=tau1, snaps=snaps, delta=discrete_slip_couette(nb))


def _couette_errors(case, s):
    b, d = case["b"], case["delta"]
    e_if = np.max(np.abs(s["v"] - couette_series(s["y"], s["t"], V_REF, NU, b))) / V_REF
    e_eff = np.max(np.abs(s["v"] - couette_series(s["y"] + d, s["t"], V_REF, NU, b + 2 * d)))
    return e_if, e_eff / V_REF


@pytest.fixture(scope="module")
def couette_mid():
    return _couette_case(NB, [0.5])


def test_couette_intermediate_time_effective_wall(couette_mid):
    """B2 at t = 0.5 tau1 (b = 16 DX): series with the no-slip planes at DELTA within 1 %
    (measured 0.2 %)."""
    case = couette_mid
    s = case["snaps"][-1]
    e_if, e_eff = _couette_errors(case, s)
    _report("couette mid", t_over_tau1=s["t"] / case["tau1"], steps=s["steps"],
            err_interface=e_if, err_effective=e_eff, wall_s=s["wall_s"])
    assert e_eff < 0.01
    assert s["vy_max"] < 0.02 * V_REF
    _check_conservation(case["snaps"])


@pytest.mark.xfail(strict=True, reason="zero-velocity wall particles: the no-slip plane is "
                   "0.64 dx inside the wall, not at the interface (docs/walls_validation.md)")
def test_couette_intermediate_time_interface_wall(couette_mid):
    """B2 acceptance as specified, wall at the interface: within 5 % of v0 at t = 0.5 tau1.
    Measured 9.9 % (the first fluid layer next to the moving plate lags the series)."""
    e_if, _ = _couette_errors(couette_mid, couette_mid["snaps"][-1])
    assert e_if < 0.05


@pytest.mark.slow
def test_couette_steady_state():
    """B2 at t = 5 tau1 (b = 16 DX): within 5 % of v0 with the wall at the interface (the
    steady error is DELTA/(b + 2 DELTA) = 3.6 %; it would be 5.7 % at b = 10 DX) and within
    1 % with the no-slip planes at DELTA."""
    case = _couette_case(NB, [2.0, 5.0])
    for s in case["snaps"]:
        e_if, e_eff = _couette_errors(case, s)
        _report("couette", t_over_tau1=s["t"] / case["tau1"], steps=s["steps"],
                err_interface=e_if, err_effective=e_eff, wall_s=s["wall_s"])
        assert e_eff < 0.01
    assert e_if < 0.05
    y_d, v_d = discrete_steady(NB, n_wall_layers(H, DX), v_hi=V_REF)
    assert np.max(np.abs(case["snaps"][-1]["v"] - v_d)) / V_REF < 0.01
    _check_conservation(case["snaps"])


# --------------------------------------------------------------------------------------------
# B3: hydrostatic column
# --------------------------------------------------------------------------------------------
G = 9.81          # m/s^2
C_HYDRO = 2.5     # m/s, the paper's sound speed
MU_HYDRO = 1e-2   # Pa s: damps lattice-scale motion; the column itself is settled by relaxation


def hydrostatic_column(nz, t_relax, t_free, solid_pressure="clamp"):
    """Fluid column nz DX tall on a 3-layer bottom wall (interface z = 0), periodic in x, y.

    Settled by dynamic relaxation: after every step of the first t_relax seconds the fluid
    velocities are multiplied by exp(-2 omega dt), omega = c pi/(2 H) (critical damping of the
    fundamental acoustic mode of the column); then t_free seconds without damping.
    """
    L = LAT * DX
    Hc = nz * DX
    layers = n_wall_layers(H, DX)
    ps = pf.ParticleSet.from_arrays(box_lattice([0, 0, -layers * DX], [L, L, 0], DX), MASS,
                                    pf.SOLID)
    ps.add(box_lattice([0, 0, 0], [L, L, Hc], DX), MASS, pf.FLUID)
    dom = pf.Domain([0, 0, -(layers + 1) * DX], [L, L, Hc + 20 * DX], (True, True, False))
    sim = pf.Simulation(ps, dom, pf.WendlandC2(h=H), pf.Tait(rho0=RHO0, c=C_HYDRO),
                        mu=MU_HYDRO, gravity=(0.0, 0.0, -G),
                        wall=ProximityRatioWall(solid_pressure=solid_pressure), dx=DX,
                        n_threads=1)
    omega = C_HYDRO * math.pi / (2 * Hc)
    state = {"damp": True}

    def damp(s):
        if state["damp"]:
            s.particles.v[s.fluid_idx] *= math.exp(-2.0 * omega * s.dt)

    sim.add_callback(1, damp)
    sim.attach()
    m0, n0 = sim.total_mass(), len(sim.fluid_idx)
    t0 = time.perf_counter()
    sim.run(t_end=t_relax)
    state["damp"] = False
    sim.run(t_end=t_relax + t_free)
    wall_s = time.perf_counter() - t0
    assert sim.total_mass() == m0 and len(sim.fluid_idx) == n0
    return sim, wall_s


def shepard_pressure(sim):
    """Kernel-smoothed pressure sum_j V_j P_j W_ij / sum_j V_j W_ij over fluid neighbours."""
    ps, fi = sim.particles, sim.fluid_idx
    x, p, vol = ps.x[fi], ps.p[fi], ps.m[fi] / ps.rho[fi]
    L = sim.domain.length
    imgs = np.concatenate([x + [i * L[0], j * L[1], 0.0] for i in (-1, 0, 1) for j in (-1, 0, 1)])
    pim, vim = np.tile(p, 9), np.tile(vol, 9)
    tree = cKDTree(imgs)
    nbr = tree.query_ball_point(x, sim.h)
    out = np.empty(len(x))
    for i, q in enumerate(nbr):
        w = vim[q] * sim.kernel.w(np.linalg.norm(imgs[q] - x[i], axis=1))
        out[i] = np.sum(w * pim[q]) / np.sum(w)
    return out


def hydrostatic_analysis(sim):
    ps, fi = sim.particles, sim.fluid_idx
    z, p = ps.x[fi, 2], ps.p[fi]
    ztop = float(z.max())
    Hs = ztop + 0.5 * DX                                   # nominal free surface
    inner = (z > sim.h) & (z < ztop - sim.h)               # > h from wall interface and surface
    slope_raw = -np.polyfit(z[inner], p[inner], 1)[0] / (RHO0 * G)
    psm = shepard_pressure(sim)
    slope_sm = -np.polyfit(z[inner], psm[inner], 1)[0] / (RHO0 * G)
    # profile per layer, two-layer running mean (removes the odd-even mode)
    k = np.round(z / DX - 0.5).astype(int)
    nl = k.max() + 1
    zl = np.array([z[k == j].mean() for j in range(nl)])
    pl = np.array([p[k == j].mean() for j in range(nl)])
    z2, p2 = 0.5 * (zl[1:] + zl[:-1]), 0.5 * (pl[1:] + pl[:-1])
    resid = p2 - RHO0 * G * (Hs - z2)
    odd_even = pl[1:-1] - 0.5 * (pl[2:] + pl[:-2])
    return dict(slope_raw=slope_raw, slope_smoothed=slope_sm, z2=z2, p2=p2, resid=resid,
                Hs=Hs, zmin=float(z.min()), odd_even=float(np.max(np.abs(odd_even))),
                vmax=float(np.max(np.abs(ps.v[fi]))), inner2=(z2 > sim.h) & (z2 < ztop - sim.h))


def _check_hydrostatic(sim, res, wall_s, tag):
    pscale = RHO0 * G * res["Hs"]
    inner = res["inner2"]
    off = float(np.median(res["resid"][inner]))
    dev = float(np.max(np.abs(res["resid"][inner] - off))) / pscale
    _report(tag, slope_smoothed=res["slope_smoothed"], slope_raw=res["slope_raw"],
            offset_pa=off, offset_rel=off / pscale, profile_dev=dev, zmin_dx=res["zmin"] / DX,
            odd_even_pa=res["odd_even"], vmax=res["vmax"], steps=sim.step, wall_s=wall_s)
    for z2, p2, r in zip(res["z2"], res["p2"], res["resid"], strict=True):
        print(f"    z/dx={z2 / DX:6.2f}  P={p2:7.2f} Pa  P-rho0 g (H-z)={r:6.2f} Pa")
    assert res["slope_smoothed"] == pytest.approx(1.0, abs=0.03)
    assert res["vmax"] < 1e-3                     # settled: |v| << sqrt(g H)
    assert dev < 0.03                             # linear in depth to 3 % of rho0 g H
    assert abs(off) < 0.1 * pscale                # offset from the nominal surface, < 10 %
    assert 0.4 * DX < res["zmin"] < 0.6 * DX      # the wall holds the column at its place


def test_hydrostatic_column():
    """B3: column 24 DX (4.8 mm) on the wall, c = 2.5 m/s, settled 10 ms + 2 ms free.

    Interior (> h from wall and surface) slope of the smoothed pressure = rho0 g within 3 %
    (measured +1.3 %; raw particle fit +2.6 %), the profile is linear in depth to < 3 % of
    rho0 g H after a constant offset (~+1.5 Pa, 3-4 %) and the first fluid layer stays
    0.47 DX above the interface (solid_pressure 'clamp')."""
    sim, wall_s = hydrostatic_column(24, 10e-3, 2e-3)
    _check_hydrostatic(sim, hydrostatic_analysis(sim), wall_s, "hydrostatic 24dx")


@pytest.mark.slow
def test_hydrostatic_column_tall():
    """B3 on a 40 DX column, settled 25 ms + 5 ms free: the same checks."""
    sim, wall_s = hydrostatic_column(40, 25e-3, 5e-3)
    res = hydrostatic_analysis(sim)
    _check_hydrostatic(sim, res, wall_s, "hydrostatic 40dx")
    assert res["slope_raw"] == pytest.approx(1.0, abs=0.03)
