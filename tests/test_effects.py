"""Only the physics a scene declares is evaluated (and reported by Simulation.effects()).

A uniform lattice at rest in a fully periodic box is an exact equilibrium of every pair term
(by symmetry each neighbour is matched by its mirror image), so without gravity a = 0 to
round-off relative to the scale of the individual pair contributions; with gravity a = g.
"""

from __future__ import annotations

import numpy as np
import pytest

import pysph_frac as pf
import pysph_frac._reference as ref


def _has(effects, word):
    return any(word in e for e in effects)


def _resting_lattice(periodic_box, **kw):
    sim = periodic_box(n=10, perturb=0.0, v_sigma=0.0, **kw)
    sim.attach()
    return sim


def _pair_scales(sim):
    """Sum over pairs of |pressure| and |pairwise-force| contributions to a_i (max over i)."""
    ps, d = sim.particles, sim.domain
    i, j, rij, r = ref.pairs(ps.x, sim.h, d.lo, d.hi, d.periodic)
    gw = np.abs(ref.wendland_c2_dwdr(r, sim.h))
    cp = ps.m[j] * np.abs(ps.p[i] / ps.rho[i] ** 2 + ps.p[j] / ps.rho[j] ** 2) * gw
    a_p = np.bincount(i, weights=cp, minlength=len(ps.m)).max()
    a_f = 0.0
    if sim.force is not None:
        cf = np.abs(sim.force.s_ff * sim.force.shape(r, sim.h)) / ps.m[i]
        a_f = np.bincount(i, weights=cf, minlength=len(ps.m)).max()
    return a_p, a_f


def test_no_force_declared(periodic_box):
    sim = _resting_lattice(periodic_box)
    assert sim.force is None and sim.cforce is None
    assert not _has(sim.effects(), "pairwise force")
    assert sim.components()["force"] == "none"


def test_zero_strength_force_is_absent(periodic_box, const):
    off = _resting_lattice(periodic_box, force=pf.PairwiseForce2019(s_ff=0.0))
    assert off.force is None and off.cforce is None
    assert not _has(off.effects(), "pairwise force")
    on = _resting_lattice(periodic_box, force=pf.PairwiseForce2019(s_ff=const.S_FF))
    assert on.cforce is not None and _has(on.effects(), "pairwise force")
    # s_sf alone (no fluid-fluid cohesion) is still a declared force
    sf = pf.PairwiseForce2019(s_ff=0.0, s_sf=const.S_SF)
    assert sf.active()


def test_zero_strength_force_gives_same_accelerations_as_none(periodic_box, const):
    kw = dict(perturb=0.2, v_sigma=0.1, seed=61, mu=const.MU)
    a = periodic_box(force=None, **kw)
    b = periodic_box(force=pf.PairwiseForce2019(s_ff=0.0, s_sf=0.0), **kw)
    a.run(n_steps=3)
    b.run(n_steps=3)
    assert np.array_equal(a.particles.a, b.particles.a)
    assert np.array_equal(a.particles.x, b.particles.x)


def test_resting_lattice_without_gravity_is_in_equilibrium(periodic_box, const):
    sim = _resting_lattice(periodic_box, mu=const.MU,
                           force=pf.PairwiseForce2019(s_ff=const.S_FF), gravity=None)
    assert not _has(sim.effects(), "gravity")
    assert np.all(sim.gravity == 0.0)
    ps = sim.particles
    # the lattice density of docs/model.md §2: 1001.95 kg/m^3 (1001.9524) and P = +12.3 Pa
    np.testing.assert_allclose(ps.rho, 1001.95, atol=0.005)
    np.testing.assert_allclose(ps.p, 12.27, atol=0.01)
    a_p, a_f = _pair_scales(sim)
    assert a_p > 1.0 and a_f > 100.0  # m/s^2: large individual contributions ...
    assert np.max(np.abs(ps.a)) < 1e-10 * (a_p + a_f)  # ... that cancel to round-off


def test_gravity_adds_exactly_g(periodic_box, const):
    sim0 = _resting_lattice(periodic_box, force=pf.PairwiseForce2019(s_ff=const.S_FF))
    sim = _resting_lattice(periodic_box, force=pf.PairwiseForce2019(s_ff=const.S_FF),
                           gravity=const.G)
    assert _has(sim.effects(), "gravity")
    a_p, a_f = _pair_scales(sim)
    ps = sim.particles
    assert np.max(np.abs(ps.a - const.G)) < 1e-10 * (a_p + a_f)
    # gravity is a pure body force: the difference to the g = 0 run is exactly g per particle
    np.testing.assert_allclose(ps.a - sim0.particles.a, np.broadcast_to(const.G, ps.a.shape),
                               rtol=0, atol=1e-12 * (a_p + a_f))


def test_zero_gravity_vector_is_no_gravity(periodic_box):
    sim = _resting_lattice(periodic_box, gravity=(0.0, 0.0, 0.0))
    assert not _has(sim.effects(), "gravity")


def test_viscosity_only_when_mu_positive(periodic_box, const):
    kw = dict(perturb=0.2, v_sigma=0.1, seed=62, force=pf.PairwiseForce2019(s_ff=const.S_FF))
    inviscid = periodic_box(mu=0.0, **kw)
    inviscid.attach()
    assert not _has(inviscid.effects(), "viscosity")
    assert inviscid.integrator.limits(inviscid)["viscous"] == np.inf
    viscous = periodic_box(mu=const.MU, **kw)
    viscous.attach()
    assert _has(viscous.effects(), "viscosity")
    # mu = 0: the accelerations do not depend on the velocities at all
    ps = inviscid.particles
    a0 = ps.a.copy()
    ps.vest[:] = np.random.default_rng(1).normal(0.0, 1.0, ps.vest.shape)
    inviscid.update_accelerations()
    assert np.array_equal(ps.a, a0)
    # mu > 0: the difference is the Morris term of the reference
    d = viscous.domain
    vp = viscous.particles
    a_visc = ref.viscous_acceleration(vp.x, vp.vest, vp.rho, vp.m, vp.phase, const.MU,
                                      viscous.h, ref.wendland_c2_dwdr, d.lo, d.hi, d.periodic)
    assert np.array_equal(vp.id, ps.id)
    da = vp.a - a0
    assert np.max(np.abs(da - a_visc)) < 1e-9 * np.max(np.abs(a_visc))


def test_fluid_only_scene_builds_no_solid_rows(periodic_box, const):
    sim = _resting_lattice(periodic_box, force=pf.PairwiseForce2019(s_ff=const.S_FF,
                                                                      s_sf=const.S_SF))
    nl = sim.nlist
    assert len(sim.solid_idx) == 0
    assert len(nl.solid.query) == 0 and nl.solid.n_pairs == 0 and len(nl.solid_base) == 0
    assert not _has(sim.effects(), "solid")
    # the fluid rows are complete: on the lattice each particle has 170 neighbours within h
    ps = sim.particles
    d = sim.domain
    i, _, _, _ = ref.pairs(ps.x, sim.h, d.lo, d.hi, d.periodic)
    assert np.all(np.bincount(i, minlength=len(ps.m)) == 170)
    assert sim.n_pairs == len(i)


@pytest.mark.parametrize("mode", ["eos", "clamp", "rho0"])
def test_solid_scene_declares_its_wall(slab, mode):
    sim = slab(nxy=8, n_fluid=4, n_solid=4, wall=pf.NoWall(solid_pressure=mode))
    sim.attach()
    assert _has(sim.effects(), "solid particles")
    assert len(sim.nlist.solid.query) > 0


def _wall_scene(slab, const, **kw):
    base = dict(mu=const.MU, force=pf.PairwiseForce2019(s_ff=const.S_FF, s_sf=const.S_SF),
                gravity=const.G, wall=pf.NoWall(solid_pressure="clamp"))
    base.update(kw)
    sim = slab(nxy=8, n_fluid=5, n_solid=4, perturb=0.15, v_sigma=0.2, seed=77, **base)
    sim.attach()
    return sim


def test_switching_each_effect_off_removes_exactly_its_term(slab, const):
    """Fluid on a wall with every effect on; each one switched off in turn.

    The density and pressure do not change at all, and the accelerations lose exactly
    the term of the NumPy reference (pressure + viscosity + pairwise force + g)."""
    full = _wall_scene(slab, const)
    ps = full.particles
    d = full.domain
    box = (d.lo, d.hi, d.periodic)
    s = np.array([[const.S_FF, const.S_SF], [const.S_SF, 0.0]])
    rho = ps.rho.copy()
    rho[~np.isfinite(rho) | (rho <= 0)] = const.RHO0   # solids far from fluid: never read
    terms = {
        "viscosity": ref.viscous_acceleration(ps.x, ps.vest, rho, ps.m, ps.phase, const.MU,
                                              full.h, ref.wendland_c2_dwdr, *box),
        "force": ref.pairwise_acceleration(ps.x, ps.m, ps.phase, s, full.h, None, *box),
        "gravity": np.broadcast_to(const.G, ps.a.shape),
    }
    off = {"viscosity": {"mu": 0.0}, "force": {"force": None}, "gravity": {"gravity": None}}
    f = ps.phase == pf.FLUID
    for name, kw in off.items():
        sim = _wall_scene(slab, const, **kw)
        q = sim.particles
        assert np.array_equal(q.id, ps.id)
        assert np.array_equal(q.rho, ps.rho) and np.array_equal(q.p, ps.p), name
        term = terms[name][f]
        scale = np.max(np.abs(term))
        assert scale > 0, name
        diff = (ps.a - q.a)[f]
        assert np.max(np.abs(diff - term)) < 1e-9 * max(scale, np.max(np.abs(ps.a[f]))), name
        # and the effect list says it is gone
        word = {"viscosity": "viscosity", "force": "pairwise force", "gravity": "gravity"}[name]
        assert not _has(sim.effects(), word) and _has(full.effects(), word)


def test_switching_the_bounce_back_off_changes_only_the_bounced(slab, const):
    """The proximity-ratio wall acts after the density: rho and p are the same without it,
    and the positions and velocities differ only for the particles it returned."""
    kw = dict(perturb=0.15, v_sigma=0.2, seed=78, mu=const.MU, gravity=const.G,
              force=pf.PairwiseForce2019(s_ff=const.S_FF, s_sf=const.S_SF))
    sims = {}
    for name, wall in (("plain", pf.NoWall(solid_pressure="clamp")),
                       ("bounce", pf.ProximityRatioWall(solid_pressure="clamp"))):
        sim = slab(nxy=8, n_fluid=5, n_solid=4, wall=wall, **kw)
        sim.attach()
        # push the lowest fluid layer into the wall, then take one step's forces
        p = sim.particles
        low = (p.phase == pf.FLUID) & (p.x[:, 2] < 4.6 * const.DX)
        p.x[low, 2] -= 0.45 * const.DX
        sim.update_forces()
        sims[name] = sim
    a, b = sims["plain"].particles, sims["bounce"].particles
    assert np.array_equal(a.id, b.id)
    assert np.array_equal(a.rho, b.rho) and np.array_equal(a.p, b.p)
    moved = np.any(a.x != b.x, axis=1)
    n = sims["bounce"].wall.n_bounced
    assert n > 0 and int(moved.sum()) == n
    assert np.array_equal(np.any(a.v != b.v, axis=1) & ~moved,
                          np.zeros(len(moved), dtype=bool))
