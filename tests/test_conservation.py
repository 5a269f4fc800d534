"""Conservation laws of the full PF-SPH scheme in a periodic box without gravity.

* Mass: summation density and fixed particle masses (docs/model.md §2) -> exactly constant.
* Momentum: every pair term of Eq 5 (pressure, Morris viscosity, pairwise force) is
  antisymmetric, so sum_i m_i a_i = 0 and the Verlet update (Eq 20) keeps sum m v to round-off.
* Energy (mu = 0): the symmetric pressure form with summation density is the Euler-Lagrange
  equation of L = sum m v^2/2 - sum m e(rho_i) - sum_{i<j} U(r_ij), with de/drho = P/rho^2
  and the pair potential U(r) = s int_r^h f(r') dr' (docs/model.md §5).  E = KE + IE + U is
  then conserved up to the O(dt^2) error of the (symplectic) velocity Verlet.

Measured on this scene (1000 particles, 2 ms, s_ff = 1.5e-5 N, c = 2.5 m/s):
max |E(t) - E(0)| / KE(0) = 1.2e-3 at dt = 1e-5 s and 4.7e-3 at dt = 2e-5 s (ratio 4.0: second
order), while KE grows by a factor 3 as cohesion pulls the perturbed lattice together;
relative to |E| (dominated by the pair potential) the drift is 4e-6.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson, quad

import pysph_frac as pf
import pysph_frac._reference as ref


def test_mass_and_momentum_conserved(periodic_box, const):
    sim = periodic_box(n=10, perturb=0.1, v_sigma=0.1, seed=31, mu=const.MU,
                       force=pf.PairwiseForce2019(s_ff=const.S_FF))
    sim.attach()
    ps = sim.particles
    m0 = sim.total_mass()
    n0 = ps.n_fluid
    p0 = sim.total_momentum()
    scale = float(np.sum(ps.m * np.linalg.norm(ps.v, axis=1)))
    assert np.linalg.norm(p0) > 1e-3 * scale  # a nonzero net momentum to conserve
    ke0 = sim.kinetic_energy()
    worst = 0.0
    for _ in range(10):
        sim.run(n_steps=20)
        assert sim.total_mass() == m0 and sim.particles.n_fluid == n0
        worst = max(worst, float(np.linalg.norm(sim.total_momentum() - p0)))
    assert sim.step == 200 and sim.nlist.n_builds > 3  # particles moved through the lists
    assert worst < 1e-10 * scale
    # the momentum is not trivially frozen: the particles really exchanged momentum
    assert abs(sim.kinetic_energy() - ke0) > 1e-3 * ke0
    # the net force vanishes at the last step (sum_i m_i a_i = 0)
    ps = sim.particles
    f = np.sum(ps.m[:, None] * ps.a, axis=0)
    assert np.linalg.norm(f) < 1e-10 * float(np.sum(ps.m * np.linalg.norm(ps.a, axis=1)))


def test_net_force_vanishes_on_a_disordered_state(periodic_box, const):
    """sum_i m_i a_i = 0 for the compiled Eq 5 on a strongly perturbed lattice (g = 0)."""
    sim = periodic_box(n=10, perturb=0.2, v_sigma=0.1, seed=32, mu=const.MU,
                       force=pf.PairwiseForce2019(s_ff=const.S_FF))
    sim.attach()
    ps = sim.particles
    net = np.sum(ps.m[:, None] * ps.a, axis=0)
    tot = float(np.sum(ps.m * np.linalg.norm(ps.a, axis=1)))
    assert np.linalg.norm(net) < 1e-12 * tot


def _pair_potential(force, h, s):
    """U(r) = s int_r^h f(r') dr' on a fine grid (cumulative Simpson), interpolated."""
    rg = np.linspace(0.0, h, 40001)
    f = force.shape(rg, h)
    tail = cumulative_simpson(f[::-1], x=-rg[::-1], initial=0.0)[::-1]
    return lambda r: s * np.interp(r, rg, tail)


def _internal_energy(eos, rho):
    r"""e(rho) = int_{rho0}^{rho} P/rho'^2 drho' for the Tait EOS (e(rho0) = 0), closed
    form; with ``tension = "none"`` P = max(P, 0) is zero below rho0, and so is e."""
    B, g, r0 = eos.B, eos.gamma, eos.rho0
    e = B * ((rho ** (g - 1) - r0 ** (g - 1)) / ((g - 1) * r0**g) + 1.0 / rho - 1.0 / r0)
    return np.where(rho < r0, 0.0, e) if eos.tension == "none" else e


def _energy_run(periodic_box, const, dt, n_steps, every, tension="none", **kw):
    force = pf.PairwiseForce2019(s_ff=const.S_FF)
    sim = periodic_box(n=10, perturb=0.05, v_sigma=0.05, seed=1, mu=0.0, force=force,
                       eos=pf.Tait(rho0=const.RHO0, c=const.C, tension=tension),
                       integrator=pf.ModifiedVelocityVerlet(dt=dt), **kw)
    sim.attach()
    U = _pair_potential(force, sim.h, const.S_FF)
    dom = sim.domain

    def energy():
        ps = sim.particles
        _, _, _, r = ref.pairs(ps.x, sim.h, dom.lo, dom.hi, dom.periodic)
        ke = sim.kinetic_energy()
        ie = float(np.sum(ps.m * _internal_energy(sim.eos, ps.rho)))
        return ke, ie, 0.5 * float(np.sum(U(r)))  # each pair appears twice

    ke0, ie0, pe0 = energy()
    e0 = ke0 + ie0 + pe0
    drift, kes = [], []
    for _ in range(n_steps // every):
        sim.run(n_steps=every)
        ke, ie, pe = energy()
        drift.append(ke + ie + pe - e0)
        kes.append(ke)
    return np.array(drift), ke0, e0, np.array(kes), sim


@pytest.mark.parametrize("tension", ["none", "full"])
def test_energy_conserved_without_viscosity(periodic_box, const, tension):
    """With the tension-free EOS the fluid's P = max(P, 0) is still a function of rho
    alone, so the inviscid model conserves E with e(rho) of the floored EOS."""
    t_end = 2e-3  # s
    d1, ke0, e0, kes, sim = _energy_run(periodic_box, const, 1e-5, 200, 25, tension)
    assert sim.eos.tension == tension
    assert sim.nlist.n_builds > 2
    # the run exchanges real energy between pair potential and motion ...
    assert np.max(kes) > 2.0 * ke0
    err1 = np.max(np.abs(d1))
    # ... yet the total energy is conserved to a small fraction of the kinetic energy
    assert err1 < 1e-2 * ke0  # measured 1.2e-3
    assert err1 < 1e-2 * abs(e0)  # the bound quoted in the brief (loose here: 4e-6)
    # second order in dt: doubling dt multiplies the drift by about 4
    d2, *_ = _energy_run(periodic_box, const, 2e-5, int(round(t_end / 2e-5)), 25, tension)
    ratio = np.max(np.abs(d2)) / err1
    assert 2.5 < ratio < 6.0


@pytest.mark.parametrize("integration", ["midpoint", "verlet"])
def test_energy_conserved_with_the_continuity_density(periodic_box, const, integration):
    """The continuity rate sum_j m_j v_ij . grad W is the pairing of the symmetric
    pressure term, so the inviscid model with the continuity density (no diffusion)
    conserves E = KE + sum m e(rho) + the pair potential too, to second order in dt,
    whether the rate has its own pass (midpoint) or rides in the momentum pass
    (Verlet)."""
    t_end = 2e-3  # s
    kw = dict(density="continuity", density_diffusion=0.0, density_integration=integration)
    d1, ke0, e0, kes, sim = _energy_run(periodic_box, const, 1e-5, 200, 25, "full", **kw)
    assert sim.nlist.n_builds > 2
    assert np.max(kes) > 2.0 * ke0
    err1 = np.max(np.abs(d1))
    assert err1 < 1e-2 * ke0            # measured 1.1e-3 (midpoint), 4.8e-4 (Verlet)
    d2, *_ = _energy_run(periodic_box, const, 2e-5, int(round(t_end / 2e-5)), 25, "full",
                         **kw)
    ratio = np.max(np.abs(d2)) / err1
    assert 2.5 < ratio < 6.0            # measured 3.98, 3.92


@pytest.mark.parametrize("shape", ["shigorina2019", "tartakovsky2016"])
def test_pair_potential_is_minus_integral_of_force(shape):
    """U(r) = s int_r^h f: the potential used above belongs to the force of Eq 11."""
    h = 6.84e-4
    force = pf.registry.lookup("force", shape)(s_ff=1.0)
    U = _pair_potential(force, h, 1.0)
    r = np.linspace(0.0, h, 23)
    exact = [quad(lambda t: float(force.shape(np.array([t]), h)[0]), ri, h,
                  points=[p for p in (h / 3, h / 2) if ri < p], epsabs=1e-16)[0] for ri in r]
    np.testing.assert_allclose(U(r), exact, rtol=0, atol=1e-8 * np.max(np.abs(exact)))
    assert U(np.array([h]))[0] == 0.0


def test_energy_budget_matches_the_independent_sums(periodic_box, const):
    """pysph_frac.analysis.energy_budget (Gauss-Legendre e(rho), trapezoid U, k-d tree
    pairs) against the closed-form Tait energy, Simpson's U and the reference pairs."""
    from pysph_frac.analysis.energy import energy_budget

    force = pf.PairwiseForce2019(s_ff=const.S_FF)
    sim = periodic_box(n=10, perturb=0.05, v_sigma=0.05, seed=1, mu=0.0, force=force)
    sim.attach()
    sim.run(n_steps=5)
    ps, dom = sim.particles, sim.domain
    U = _pair_potential(force, sim.h, const.S_FF)
    _, _, _, r = ref.pairs(ps.x, sim.h, dom.lo, dom.hi, dom.periodic)
    e = energy_budget(sim)
    assert e["kinetic"] == pytest.approx(sim.kinetic_energy(), rel=1e-12)
    assert e["internal"] == pytest.approx(
        float(np.sum(ps.m * _internal_energy(sim.eos, ps.rho))), rel=1e-9)
    assert e["pair"] == pytest.approx(0.5 * float(np.sum(U(r))), rel=1e-5)
    assert e["gravity"] == 0.0
