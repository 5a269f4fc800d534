"""The continuity density (``Simulation(density="continuity")``).

D rho_i/Dt = sum_j m_j (u_i - u_j) . grad_i W_ij, with u the extrapolated velocity of a
fluid particle and the wall velocity of a solid, plus a density diffusion (the uniform
form of Molteni & Colagrossi 2009, or the balanced form).  Checked against the NumPy
reference, against the analytic rate of linear velocity fields, against the summation
density it is the time derivative of (second order in dt; in a periodic box and next to
a wall), for a rest state that does not depend on the diffusion's strength, and for
thread independence and exact restarts.
"""

from __future__ import annotations

import numpy as np
import pytest

import pysph_frac as pf
import pysph_frac._reference as ref
from pysph_frac.geometry import n_wall_layers, parallel_plates
from pysph_frac.io.checkpoint import load_checkpoint, save_checkpoint
from pysph_frac.params import ParameterError


def _box(sim):
    d = sim.domain
    return d.lo, d.hi, d.periodic


def _slab_sim(slab, const, delta=0.1, **kw):
    kw.setdefault("eos", pf.Tait(rho0=const.RHO0, c=const.C, tension="full"))
    return slab(nxy=10, n_fluid=6, n_solid=5, perturb=0.15, solid_perturb=0.15, v_sigma=0.2,
                seed=23, mu=const.MU, gravity=const.G, wall=pf.NoWall(solid_pressure="clamp"),
                force=pf.PairwiseForce2019(s_ff=const.S_FF, s_sf=const.S_SF),
                density="continuity", density_diffusion=delta, **kw)


def _perturbed(sim, const, seed):
    """Attach `sim` and give its fluid a density that is not uniform (2 % noise), so the
    diffusion term is not zero; returns (particles, fluid rows, the densities)."""
    sim.attach()
    ps = sim.particles
    f = sim.fluid_idx
    rng = np.random.default_rng(seed)
    ps.rho[f] = const.RHO0 * (1.0 + 0.02 * rng.standard_normal(len(f)))
    return ps, f, ps.rho.copy()


def test_rate_equals_reference_with_walls_and_diffusion(slab, const):
    """One step's density change over dt is the reference rate with the velocities the
    particles moved with, at the pair positions of mid-step."""
    sim = _slab_sim(slab, const, density_diffusion_form="uniform")
    ps, f, rho0 = _perturbed(sim, const, 2)
    dt = 2e-5
    n_builds = sim.nlist.n_builds
    sim._step_dt = dt
    sim.update_density()
    assert sim.nlist.n_builds == n_builds          # same order: nothing moved
    got = (ps.rho[f] - rho0[f]) / dt
    dhc = 0.1 * 0.5 * sim.h * sim.eos.c
    want = ref.continuity_rate(ps.x, ps.v, rho0, ps.m, ps.phase, sim.h, ref.wendland_c2_dwdr,
                               dhc, *_box(sim), back=0.5 * dt)[f]
    scale = np.max(np.abs(want))
    assert scale > 0
    assert np.max(np.abs(got - want)) < 1e-8 * scale
    # the diffusion and the mid-step positions are real parts of it
    plain = ref.continuity_rate(ps.x, ps.v, rho0, ps.m, ps.phase, sim.h,
                                ref.wendland_c2_dwdr, 0.0, *_box(sim), back=0.5 * dt)[f]
    assert np.max(np.abs(plain - want)) > 1e-2 * scale
    now = ref.continuity_rate(ps.x, ps.v, rho0, ps.m, ps.phase, sim.h, ref.wendland_c2_dwdr,
                              dhc, *_box(sim))[f]
    assert np.max(np.abs(now - want)) > 1e-6 * scale


@pytest.mark.parametrize("half_list", [True, False])
def test_balanced_rate_equals_reference(slab, const, half_list):
    """The balanced diffusion: the reference rate with b = g + the pairwise
    acceleration (fluid and solid neighbours) and c^2 = dP/drho at rho0, with b found
    over the half list or over the full rows."""
    sim = _slab_sim(slab, const, density_diffusion_form="balanced", half_list=half_list)
    ps, f, rho0 = _perturbed(sim, const, 2)
    dt = 2e-5
    sim._step_dt = dt
    sim.update_density()
    got = (ps.rho[f] - rho0[f]) / dt
    dhc = 0.1 * 0.5 * sim.h * sim.eos.c
    body = ref.pairwise_acceleration(ps.x, ps.m, ps.phase, sim.force.strength_matrix(),
                                     sim.h, lambda r, h: sim.force.shape(r, h), *_box(sim))
    body = body + np.asarray(const.G)
    want = ref.continuity_rate(ps.x, ps.v, rho0, ps.m, ps.phase, sim.h, ref.wendland_c2_dwdr,
                               dhc, *_box(sim), back=0.5 * dt, body=body,
                               c2=sim.eos.c ** 2)[f]
    scale = np.max(np.abs(want))
    assert np.max(np.abs(got - want)) < 1e-8 * scale
    uniform = ref.continuity_rate(ps.x, ps.v, rho0, ps.m, ps.phase, sim.h,
                                  ref.wendland_c2_dwdr, dhc, *_box(sim), back=0.5 * dt)[f]
    assert np.max(np.abs(uniform - want)) > 1e-3 * scale


def test_balanced_diffusion_leaves_the_hydrostatic_column_alone(lattice, const):
    """A block at rest under gravity with the hydrostatic density of a linear EOS
    (d rho/dz = rho g/c^2: rho0 exp(g.x/c^2)), no neighbours above its top or below its
    bottom: the uniform form moves density at the cut faces (its sum is one-sided
    there); the balanced form (b = g) leaves every particle, edges included, to third
    order in g h / c^2."""
    n = 10
    L = n * const.DX
    x = lattice((n, n, n))
    box = ([0.0] * 3, [L] * 3, [True, True, False])
    g = np.array([0.0, 0.0, -9.81e3])            # strong, so the profile is not tiny
    c = 10.0
    rho = const.RHO0 * np.exp(x @ g / c ** 2)
    zero = np.zeros_like(x)
    m = np.full(len(x), const.MASS)
    phase = np.zeros(len(x), dtype=int)
    dhc = 0.05 * const.H * c
    plain = ref.continuity_rate(x, zero, rho, m, phase, const.H, ref.wendland_c2_dwdr, dhc,
                                *box)
    bal = ref.continuity_rate(x, zero, rho, m, phase, const.H, ref.wendland_c2_dwdr, dhc,
                              *box, body=np.broadcast_to(g, x.shape), c2=c ** 2)
    edge = (x[:, 2] < const.H) | (x[:, 2] > L - const.H)
    big = np.max(np.abs(plain[edge]))
    assert big > 0.0
    assert np.max(np.abs(bal)) < 5e-4 * big


def _lattice_rate(lattice, const, grad_v):
    """Reference rate of a cubic lattice block moving with v = grad_v x, at its centre."""
    n = 14
    x = lattice((n, n, n))
    x -= x.mean(axis=0)
    v = x @ np.asarray(grad_v).T
    m = np.full(len(x), const.MASS)
    rho = np.full(len(x), const.RHO0)
    rate = ref.continuity_rate(x, v, rho, m, np.zeros(len(x), dtype=int), const.H,
                               ref.wendland_c2_dwdr)
    centre = np.linalg.norm(x, axis=1) < 0.6 * const.DX * 1.8
    return rate[centre], x


def test_rate_of_a_uniform_compression_is_minus_rho_div_v(lattice, const):
    """v = -alpha x: D rho/Dt = rho0 div v = 3 alpha rho0 away from the block's edges (to
    the lattice's discretisation error of the kernel moment, 0.5 %)."""
    alpha = 50.0
    rate, _ = _lattice_rate(lattice, const, -alpha * np.eye(3))
    want = 3.0 * alpha * const.RHO0
    assert len(rate) > 0
    assert np.max(np.abs(rate / want - 1.0)) < 5e-3


def test_a_rigid_motion_leaves_the_density_unchanged(lattice, const):
    """A rotation (antisymmetric velocity gradient) compresses nothing: every pair term
    vanishes, at every particle, edges included."""
    omega = np.array([[0.0, -30.0, 10.0], [30.0, 0.0, -20.0], [-10.0, 20.0, 0.0]])
    n = 8
    x = lattice((n, n, n))
    v = x @ omega.T + np.array([0.3, -0.1, 0.2])
    m = np.full(len(x), const.MASS)
    rate = ref.continuity_rate(x, v, np.full(len(x), const.RHO0), m,
                               np.zeros(len(x), dtype=int), const.H, ref.wendland_c2_dwdr)
    assert np.max(np.abs(rate)) < 1e-9 * const.RHO0 * 30.0


def test_the_diffusion_smooths_a_density_bump(lattice, const):
    """A Gaussian bump of density (width w) in a periodic box at rest: the diffusion
    takes mass out of its centre and puts it beyond its inflection (r > sqrt(3) w);
    a uniform density it leaves alone."""
    n, w = 14, 1.5 * const.DX
    L = n * const.DX
    box = ([0.0] * 3, [L] * 3, [True] * 3)
    x = lattice((n, n, n))
    c = np.full(3, 0.5 * L)
    r = np.linalg.norm(x - c, axis=1)
    rho = const.RHO0 * (1.0 + 0.01 * np.exp(-r**2 / (2 * w**2)))
    zero = np.zeros_like(x)
    m = np.full(len(x), const.MASS)
    phase = np.zeros(len(x), dtype=int)
    rate = ref.continuity_rate(x, zero, rho, m, phase, const.H, ref.wendland_c2_dwdr, 1e-4,
                               *box)
    assert np.all(rate[r < w] < 0.0)
    ring = np.abs(r - 3.0 * w) < 0.5 * const.DX
    assert np.any(ring) and np.all(rate[ring] > 0.0)
    uniform = ref.continuity_rate(x, zero, np.full(len(x), const.RHO0), m, phase, const.H,
                                  ref.wendland_c2_dwdr, 1e-4, *box)
    assert np.all(uniform == 0.0)


def _tracking_error(periodic_box, const, dt, integration="midpoint"):
    """Largest |change of the continuity density - change of the summation density| over
    1 ms of a disordered periodic box at Mach 0.4, relative to the largest change."""
    sim = periodic_box(n=10, perturb=0.1, v_sigma=0.3, seed=3, mu=1e-3,
                       eos=pf.Tait(rho0=const.RHO0, c=const.C, tension="full"),
                       density="continuity", density_diffusion=0.0,
                       density_integration=integration,
                       integrator=pf.ModifiedVelocityVerlet(dt=dt))
    sim.attach()
    ps = sim.particles
    box = _box(sim)
    order = np.argsort(ps.id)
    s0 = ref.summation_density(ps.x, ps.m, const.H, ref.wendland_c2_w, *box)[order]
    c0 = ps.rho[order].copy()
    sim.run(t_end=1e-3)
    ps = sim.particles
    order = np.argsort(ps.id)
    s1 = ref.summation_density(ps.x, ps.m, const.H, ref.wendland_c2_w, *box)[order]
    ds, dc = s1 - s0, ps.rho[order] - c0
    return np.max(np.abs(dc - ds)) / np.max(np.abs(ds)), np.max(np.abs(ds))


@pytest.mark.parametrize("integration", ["midpoint", "verlet"])
def test_tracks_the_summation_density_to_second_order_in_dt(periodic_box, const,
                                                            integration):
    """Without diffusion the continuity equation is the time derivative of the summation
    density, so the two change alike, and the difference is the time integration's error:
    it falls 4x when dt is halved (the Verlet scheme's too: its rates at both ends of a
    step take vest, which errs by -dt a/2 and +dt a/2 from the move's velocity, and the
    errors cancel in the trapezoid)."""
    e1, change = _tracking_error(periodic_box, const, 2e-5, integration)
    e2, _ = _tracking_error(periodic_box, const, 1e-5, integration)
    assert change > 0.1 * const.RHO0          # the box was compressed and stretched by 14 %
    # measured 0.17 % (midpoint), 0.99 % (Verlet: the same order, a constant 6x larger)
    assert e1 < {"midpoint": 0.004, "verlet": 0.02}[integration]
    assert 3.0 < e1 / e2 < 5.0


def test_a_box_at_rest_keeps_its_density(periodic_box, const):
    sim = periodic_box(n=8, perturb=0.0, v_sigma=0.0, density="continuity",
                       eos=pf.Tait(rho0=const.RHO0, c=const.C, tension="full"))
    sim.run(n_steps=20)
    f = sim.fluid_idx
    assert np.all(sim.particles.rho[f] == const.RHO0)     # started at rho0 (it was unset)
    assert np.max(np.abs(sim.particles.v)) < 1e-12


@pytest.mark.parametrize("integration", ["midpoint", "verlet"])
def test_two_threads_bitwise_equal_to_one(slab, const, integration):
    if not pf.openmp_enabled():
        pytest.skip("built without OpenMP")
    runs = []
    for n in (1, 2):
        sim = _slab_sim(slab, const, n_threads=n, density_integration=integration)
        sim.run(n_steps=60)
        runs.append(sim)
    p1, p2 = runs[0].particles, runs[1].particles
    assert runs[0].nlist.n_builds > 2
    assert np.array_equal(p1.id, p2.id)
    for name in ("x", "v", "rho", "p", "drho"):
        assert np.array_equal(getattr(p1, name), getattr(p2, name)), name


@pytest.mark.parametrize("form", ["uniform", "balanced", "bulk weight"])
def test_half_list_rate_equals_the_full_rows(lattice, const, form):
    """`continuity_rate_half` (each fluid pair once, in z slabs) against the full-row
    gather on a box periodic in z tall enough for several slabs and wrap-around pairs,
    with moving fluid, a solid wall in it and a density that is not uniform: equal to
    round-off, and bitwise the same on 1 and 2 threads."""
    from pysph_frac import _core

    rng = np.random.default_rng(11)
    n, nz = 8, 28
    x = lattice((n, n, nz)) + rng.uniform(-0.1, 0.1, (n * n * nz, 3)) * const.DX
    phase = np.where(lattice((n, n, nz))[:, 0] < 2 * const.DX, pf.SOLID, pf.FLUID)
    ps = pf.ParticleSet.from_arrays(x, const.MASS, phase.astype(np.int8))
    ps.v[:] = rng.normal(0.0, 0.3, ps.v.shape)
    ps.v[ps.phase != pf.FLUID] = 0.0
    L = n * const.DX
    dom = pf.Domain([0.0, 0.0, 0.0], [L, L, nz * const.DX], (True, True, True))
    sim = pf.Simulation(ps, dom, pf.WendlandC2(h=const.H), pf.Tait(rho0=const.RHO0, c=const.C),
                        dx=const.DX, n_threads=1, density="continuity",
                        force=pf.PairwiseForce2019(s_ff=const.S_FF, s_sf=const.S_SF))
    sim.attach()
    ps, fl, half = sim.particles, sim.nlist.fluid, sim.nlist.half
    assert half.n_slabs >= 4 and len(half.wrap_k) > 0
    ps.rho[:] = const.RHO0 * (1.0 + 0.02 * rng.standard_normal(len(ps)))
    body = weight = None
    if form != "uniform":
        body = rng.normal(0.0, 50.0, ps.v.shape)
    if form == "bulk weight":
        weight = rng.uniform(0.0, 1.0, len(ps))
    dhc, back, c2 = 0.1 * 0.5 * sim.h * const.C, 1e-5, const.C ** 2
    full = np.zeros(len(ps))
    _core.continuity_rate(ps.x, ps.v, ps.rho, ps.m, ps.phase, fl.query, fl.offsets, fl.nbrs,
                          sim.ckernel, sim.domain.cbox, back, dhc, full, 1, body, c2, weight)
    halves = []
    for threads in (1, 2):
        out = np.zeros(len(ps))
        _core.continuity_rate_half(ps.x, ps.v, ps.rho, ps.m, ps.phase, fl.query,
                                   *half.args(), sim.ckernel, sim.domain.cbox, back, dhc,
                                   out, threads, body, c2, weight)
        halves.append(out)
    f = fl.query
    scale = np.max(np.abs(full[f]))
    assert scale > 0
    assert np.max(np.abs(halves[0][f] - full[f])) < 1e-12 * scale
    if pf.openmp_enabled():
        assert np.array_equal(halves[0], halves[1])


@pytest.mark.parametrize("form", ["none", "uniform", "balanced", "bulk weight"])
def test_the_momentum_pass_rate_equals_the_full_rows(lattice, const, form):
    """``density_integration = "verlet"``: the rate that `accelerations_half` writes in
    the momentum pass is `continuity_rate` over the full rows at the same positions
    (back = 0) with the velocities vest (a solid's wall velocity v), to round-off, and
    the NumPy reference's; the accelerations are bitwise those of the pass without the
    rate; bitwise the same on 1 and 2 threads.  A periodic z tall enough for several
    slabs and wrap-around pairs, moving fluid, a solid wall, a density not uniform."""
    from pysph_frac import _core

    rng = np.random.default_rng(12)
    n, nz = 8, 28
    x = lattice((n, n, nz)) + rng.uniform(-0.1, 0.1, (n * n * nz, 3)) * const.DX
    phase = np.where(lattice((n, n, nz))[:, 0] < 2 * const.DX, pf.SOLID, pf.FLUID)
    ps = pf.ParticleSet.from_arrays(x, const.MASS, phase.astype(np.int8))
    solid = ps.phase != pf.FLUID
    ps.v[:] = rng.normal(0.0, 0.3, ps.v.shape)
    ps.v[solid] = [0.05, 0.0, -0.02]                    # a moving wall
    L = n * const.DX
    dom = pf.Domain([0.0, 0.0, 0.0], [L, L, nz * const.DX], (True, True, True))
    sim = pf.Simulation(ps, dom, pf.WendlandC2(h=const.H), pf.Tait(rho0=const.RHO0, c=const.C),
                        dx=const.DX, n_threads=1, density="continuity", mu=const.MU,
                        force=pf.PairwiseForce2019(s_ff=const.S_FF, s_sf=const.S_SF))
    sim.attach()
    ps, fl, half = sim.particles, sim.nlist.fluid, sim.nlist.half
    solid = ps.phase != pf.FLUID                       # (attach reordered the particles)
    assert half.n_slabs >= 4 and len(half.wrap_k) > 0
    ps.rho[:] = const.RHO0 * (1.0 + 0.02 * rng.standard_normal(len(ps)))
    ps.p[:] = rng.normal(0.0, 100.0, len(ps))
    ps.vest[:] = ps.v + rng.normal(0.0, 0.05, ps.v.shape)
    ps.vest[solid] = rng.normal(0.0, 0.2, (int(solid.sum()), 3))   # a ghost velocity
    body = weight = None
    dhc = 0.0 if form == "none" else 0.1 * 0.5 * sim.h * const.C
    if form in ("balanced", "bulk weight"):
        body = rng.normal(0.0, 50.0, ps.v.shape)
    if form == "bulk weight":
        weight = rng.uniform(0.0, 1.0, len(ps))
    c2 = const.C ** 2
    u = np.where(solid[:, None], ps.v, ps.vest)
    full = np.zeros(len(ps))
    _core.continuity_rate(ps.x, u, ps.rho, ps.m, ps.phase, fl.query, fl.offsets, fl.nbrs,
                          sim.ckernel, sim.domain.cbox, 0.0, dhc, full, 1, body, c2, weight)
    args = (ps.x, ps.vest, ps.rho, ps.p, ps.m, ps.phase, fl.query, *half.args(),
            sim.ckernel, sim.domain.cbox, const.MU, sim.cforce, np.zeros(3))
    plain = np.zeros_like(ps.a)
    _core.accelerations_half(*args, plain, 1)
    rates, accs, bodies = [], [], []
    for threads in (1, 2):
        acc, out = np.zeros_like(ps.a), np.full(len(ps), np.nan)
        bout = None if body is None else np.zeros_like(ps.a)
        _core.accelerations_half(*args, acc, threads, out, ps.v, dhc, body, c2, weight,
                                 bout)
        rates.append(out)
        accs.append(acc)
        bodies.append(bout)
    f = fl.query
    scale = np.max(np.abs(full[f]))
    assert scale > 0
    assert np.max(np.abs(rates[0][f] - full[f])) < 1e-12 * scale
    assert np.array_equal(accs[0], plain)
    want = ref.continuity_rate(ps.x, u, ps.rho, ps.m, ps.phase, sim.h, ref.wendland_c2_dwdr,
                               dhc, *_box(sim), body=body, c2=c2, weight=weight)
    assert np.max(np.abs(rates[0][f] - want[f])) < 1e-9 * scale
    if body is not None:
        # the balanced form's next body, written by the same pass: bitwise the body pass
        want_b = np.zeros_like(ps.a)
        _core.body_acceleration_half(ps.x, ps.m, ps.phase, fl.query, *half.args(),
                                     sim.ckernel, sim.domain.cbox, sim.cforce, np.zeros(3),
                                     want_b, 1)
        assert np.array_equal(bodies[0][f], want_b[f]) and np.any(want_b[f] != 0.0)
    if pf.openmp_enabled():
        assert np.array_equal(rates[0], rates[1], equal_nan=True)   # solids: untouched
        assert np.array_equal(accs[0], accs[1])
        if body is not None:
            assert np.array_equal(bodies[0], bodies[1])


def test_the_verlet_step_is_the_trapezoid(slab, const):
    """One step of the Verlet scheme: the pass's pressure is the EOS of the predicted
    density rho^n + dt R^n, the stored rate is the reference rate at the new positions
    with vest, and rho^{n+1} = rho^n + dt (R^n + R^{n+1})/2 (no wall jumps here)."""
    sim = _slab_sim(slab, const, density_diffusion_form="uniform",
                    density_integration="verlet")
    sim.run(n_steps=3)
    ps = sim.particles
    order = np.argsort(ps.id)
    rho_n, r_n = ps.rho[order].copy(), ps.drho[order].copy()
    dt = sim.dt
    sim.run(n_steps=1)
    ps = sim.particles
    order = np.argsort(ps.id)
    f = ps.phase[order] == pf.FLUID
    pred = rho_n + dt * r_n
    p_want = np.empty(len(ps))
    sim.eos.apply(pred, np.flatnonzero(f).astype(np.int32), p_want, sim.eos.p_min, 1)
    assert np.array_equal(ps.p[order][f], p_want[f])
    r_new = ps.drho[order]
    np.testing.assert_allclose(ps.rho[order][f], (rho_n + 0.5 * dt * (r_n + r_new))[f],
                               rtol=1e-15, atol=0)
    dhc = 0.1 * 0.5 * sim.h * sim.eos.c
    u = np.where((ps.phase == pf.FLUID)[:, None], ps.vest, ps.v)
    want = ref.continuity_rate(ps.x, u, pred[np.argsort(order)], ps.m, ps.phase, sim.h,
                               ref.wendland_c2_dwdr, dhc, *_box(sim))[order]
    scale = np.max(np.abs(want[f]))
    assert scale > 0
    assert np.max(np.abs(r_new[f] - want[f])) < 1e-9 * scale


def test_the_verlet_balanced_form_takes_the_last_pass_s_body(slab, const):
    """The Verlet scheme with the balanced diffusion: the momentum pass also writes the
    body acceleration (g + the pairwise force's) at its positions, which the next
    step's diffusion takes (one step old: no body pass of its own); the first step
    finds it by the body pass."""
    from pysph_frac import _core

    sim = _slab_sim(slab, const, density_integration="verlet")
    assert sim.density_diffusion_form == "balanced"
    calls = {"n": 0}
    real = _core.body_acceleration_half

    def counted(*a, **k):
        calls["n"] += 1
        return real(*a, **k)

    _core.body_acceleration_half = counted
    try:
        sim.run(n_steps=4)
    finally:
        _core.body_acceleration_half = real
    assert calls["n"] == 1                    # the first pass only
    ps, fl, half = sim.particles, sim.nlist.fluid, sim.nlist.half
    f = fl.query
    now = np.zeros_like(ps.a)
    _core.body_acceleration_half(ps.x, ps.m, ps.phase, f, *half.args(), sim.ckernel,
                                 sim.domain.cbox, sim.cforce, sim.gravity, now, 1)
    assert np.array_equal(ps.body[f], now[f])         # the state carries this pass's body
    body_n = ps.body.copy()
    order = np.argsort(ps.id)
    rho_n, r_n = ps.rho[order].copy(), ps.drho[order].copy()
    dt = sim.dt
    sim.run(n_steps=1)
    ps = sim.particles
    order2 = np.argsort(ps.id)
    assert np.array_equal(order, order2)      # no reordering in this step (checked)
    pred = rho_n + dt * r_n
    u = np.where((ps.phase == pf.FLUID)[:, None], ps.vest, ps.v)
    dhc = 0.1 * 0.5 * sim.h * sim.eos.c
    want = ref.continuity_rate(ps.x, u, pred[np.argsort(order)], ps.m, ps.phase, sim.h,
                               ref.wendland_c2_dwdr, dhc, *_box(sim), body=body_n,
                               c2=sim.eos.c ** 2)
    fluid = ps.phase == pf.FLUID
    scale = np.max(np.abs(want[fluid]))
    assert np.max(np.abs(ps.drho[fluid] - want[fluid])) < 1e-9 * scale


def test_an_old_checkpoint_without_the_rate_restarts(slab, const, tmp_path):
    """A checkpoint written before the rate and the body were particle arrays lacks
    them: it loads, the rate starts from zero, and the Verlet scheme's balanced form
    finds the body by its own pass at the first step."""
    sim = _slab_sim(slab, const)
    sim.run(n_steps=5)
    state = sim.get_state()
    del state["arrays"]["drho"]
    del state["arrays"]["body"]
    path = tmp_path / "old.h5"
    save_checkpoint(path, state)
    fresh = _slab_sim(slab, const)
    fresh.set_state(load_checkpoint(path))
    assert np.all(fresh.particles.drho == 0.0)
    fresh.run(n_steps=2)
    assert fresh.state_is_finite()


@pytest.mark.parametrize("integration", ["midpoint", "verlet"])
def test_checkpoint_restart_is_bitwise(slab, const, tmp_path, integration):
    n = 25
    full = _slab_sim(slab, const, density_integration=integration)
    full.run(n_steps=2 * n)
    first = _slab_sim(slab, const, density_integration=integration)
    first.run(n_steps=n)
    path = tmp_path / "c.h5"
    save_checkpoint(path, first.get_state())
    fresh = _slab_sim(slab, const, density_integration=integration)
    fresh.set_state(load_checkpoint(path))
    fresh.run(n_steps=n)
    a, b = full.particles, fresh.particles
    assert np.array_equal(a.id, b.id)
    for name in ("x", "v", "rho", "p", "drho"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    f = full.fluid_idx
    assert np.ptp(a.rho[f]) > 1.0            # the density did evolve


def test_a_jump_changes_the_density_as_it_changes_the_summation(slab, const):
    """A wall that moves particles without a velocity (a bounce-back) changes every
    continuity density by exactly what it changes the summation density."""
    sim = _slab_sim(slab, const)
    sim.attach()
    ps = sim.particles
    f = sim.fluid_idx
    box = _box(sim)
    before = ref.summation_density(ps.x, ps.m, sim.h, ref.wendland_c2_w, *box)
    rho_c = ps.rho.copy()
    x_old = ps.x.copy()
    rng = np.random.default_rng(5)
    moved = rng.choice(f, 6, replace=False)
    ps.x[moved] += 0.1 * const.DX * rng.standard_normal((6, 3))    # within the skin
    sim._continuity_jumps(x_old, np.any(ps.x != x_old, axis=1))
    after = ref.summation_density(ps.x, ps.m, sim.h, ref.wendland_c2_w, *box)
    want = (after - before)[f]
    assert np.count_nonzero(np.abs(want) > 1e-6) > 6        # the neighbours changed too
    np.testing.assert_allclose((ps.rho - rho_c)[f], want, rtol=0, atol=1e-9 * const.RHO0)


def test_each_density_model_runs_only_its_own_pass(periodic_box, const, monkeypatch):
    """The summation density never calls the continuity pass; the continuity density
    of a scene without walls never calls the fluid's summation pass."""
    from pysph_frac import _core

    calls = {"continuity_rate_half": 0, "summation_density_half": 0}
    for name in calls:
        fn = getattr(_core, name)

        def counted(*a, _fn=fn, _name=name, **k):
            calls[_name] += 1
            return _fn(*a, **k)
        monkeypatch.setattr(_core, name, counted)
    periodic_box(n=8, v_sigma=0.1).run(n_steps=5)
    assert calls == {"continuity_rate_half": 0, "summation_density_half": 6}
    calls.update(continuity_rate_half=0, summation_density_half=0)
    periodic_box(n=8, v_sigma=0.1, density="continuity").run(n_steps=5)
    assert calls == {"continuity_rate_half": 5, "summation_density_half": 0}
    # the Verlet scheme's rate rides in the momentum pass: no pass of its own
    calls.update(continuity_rate_half=0, summation_density_half=0)
    periodic_box(n=8, v_sigma=0.1, density="continuity",
                 density_integration="verlet").run(n_steps=5)
    assert calls == {"continuity_rate_half": 0, "summation_density_half": 0}


def test_bad_density_options_are_refused(periodic_box):
    with pytest.raises(ParameterError, match="density: must be one of summation, continuity"):
        periodic_box(n=6, density="sum")
    with pytest.raises(ParameterError, match="density_diffusion"):
        periodic_box(n=6, density="continuity", density_diffusion=-0.1)
    with pytest.raises(ParameterError, match="density_diffusion_near_surface: must be one "
                       "of diffuse, bulk"):
        periodic_box(n=6, density="continuity", density_diffusion_near_surface="none")
    with pytest.raises(ParameterError, match="density_integration: must be one of "
                       "midpoint, verlet"):
        periodic_box(n=6, density="continuity", density_integration="euler")


def test_bulk_only_diffusion_equals_reference(slab, const):
    """``density_diffusion_near_surface = "bulk"``: the reference rate with each pair's
    diffused difference weighted by min(w_i, w_j), w the bulk weight of the distance to
    the free surface (0 at the slab's top, 1 in its lower layers)."""
    sim = _slab_sim(slab, const, density_diffusion_form="uniform",
                    density_diffusion_near_surface="bulk")
    ps, f, rho0 = _perturbed(sim, const, 5)
    w = sim._diffusion_weight().copy()
    assert np.any(w[f] == 0.0) and np.any(w[f] == 1.0) and np.any((w[f] > 0) & (w[f] < 1))
    dt = 2e-5
    sim._step_dt = dt
    sim.update_density()
    got = (ps.rho[f] - rho0[f]) / dt
    dhc = 0.1 * 0.5 * sim.h * sim.eos.c
    want = ref.continuity_rate(ps.x, ps.v, rho0, ps.m, ps.phase, sim.h, ref.wendland_c2_dwdr,
                               dhc, *_box(sim), back=0.5 * dt, weight=w)[f]
    scale = np.max(np.abs(want))
    assert np.max(np.abs(got - want)) < 1e-8 * scale
    everywhere = ref.continuity_rate(ps.x, ps.v, rho0, ps.m, ps.phase, sim.h,
                                     ref.wendland_c2_dwdr, dhc, *_box(sim), back=0.5 * dt)[f]
    assert np.max(np.abs(everywhere - want)) > 1e-2 * scale


@pytest.mark.parametrize("near_surface", ["diffuse", "bulk"])
def test_a_free_surface_deficit_is_not_drawn_from_the_bulk(lattice, const, near_surface):
    """A free block at rest (periodic in x and y, open at top and bottom) whose top two
    layers carry the continuity density a flow leaves at a new free surface, 20 % below
    the liquid's (their supports were cut as they came there).  Diffused everywhere, the
    deficit is filled from the layers below, which lose the same amount (the diffusion
    conserves sum_i V_i rho_i): the liquid behind the surface is drawn below its density
    and, under the EOS's tension, packs tighter.  With "bulk" the diffusion leaves the
    surface layers out, and no particle's density changes at all."""
    n, nz = 8, 12
    x = lattice((n, n, nz))
    L = n * const.DX
    ps = pf.ParticleSet.from_arrays(x, const.MASS, pf.FLUID)
    dom = pf.Domain([0.0, 0.0, -const.DX], [L, L, (nz + 1) * const.DX], (True, True, False))
    sim = pf.Simulation(ps, dom, pf.WendlandC2(h=const.H), pf.Tait(rho0=const.RHO0, c=const.C),
                        dx=const.DX, n_threads=1, density="continuity",
                        density_diffusion=0.1, density_diffusion_near_surface=near_surface)
    sim.attach()
    ps = sim.particles
    top = ps.x[:, 2] > (nz - 2) * const.DX
    ps.rho[:] = const.RHO0
    ps.rho[top] = 0.8 * const.RHO0
    rho0 = ps.rho.copy()
    dt = 1e-5
    sim._step_dt = dt
    sim.update_density()
    rate = (ps.rho - rho0) / dt
    vol = ps.m / rho0
    gain = np.sum(vol[top] * rate[top])
    loss = np.sum(vol[~top] * rate[~top])
    if near_surface == "diffuse":
        assert gain > 0.0
        assert loss == pytest.approx(-gain, rel=1e-9)       # conserved: drawn from below
        assert np.all(rate[~top] <= 1e-9 * gain)             # no layer below gains
    else:
        assert np.max(np.abs(rate)) == 0.0


def _fluid_densities_by_id(sim, h):
    """(summation reading over all neighbours, state density) of the fluid, by id."""
    ps = sim.particles
    summ = ref.summation_density(ps.x, ps.m, h, ref.wendland_c2_w, *_box(sim))
    f = sim.fluid_idx
    o = np.argsort(ps.id[f])
    return summ[f][o], ps.rho[f][o]


@pytest.mark.parametrize("integration", ["midpoint", "verlet"])
def test_tracks_the_summation_density_next_to_a_wall(slab, const, integration):
    """Without diffusion the continuity density is the time derivative of the summation
    over fluid and solid neighbours also next to a wall, under a free surface and with
    the pair force on: the two change alike to the time integration's error (second
    order in dt).  So a departure of the state from the summation reading comes from
    the diffusion alone."""
    errs = []
    for dt in (2e-5, 1e-5):
        sim = slab(nxy=10, n_fluid=6, perturb=0.1, v_sigma=0.3, seed=5, mu=1e-3,
                   eos=pf.Tait(rho0=const.RHO0, c=const.C, tension="full"),
                   force=pf.PairwiseForce2019(s_ff=const.S_FF, s_sf=const.S_SF),
                   wall=pf.ProximityRatioWall(), gravity=const.G,
                   density="continuity", density_diffusion=0.0,
                   density_integration=integration,
                   integrator=pf.ModifiedVelocityVerlet(dt=dt))
        sim.attach()
        ids0 = np.sort(sim.particles.id[sim.fluid_idx])
        s0, c0 = _fluid_densities_by_id(sim, const.H)
        sim.run(t_end=1e-3)
        assert np.array_equal(np.sort(sim.particles.id[sim.fluid_idx]), ids0)
        s1, c1 = _fluid_densities_by_id(sim, const.H)
        ds, dc = s1 - s0, c1 - c0
        errs.append(np.max(np.abs(dc - ds)) / np.max(np.abs(ds)))
    assert np.max(np.abs(ds)) > 0.02 * const.RHO0
    # measured 5.2e-4 (dt 2e-5), 1.3e-4 (1e-5) midpoint; 9.5e-3, 2.3e-3 Verlet (its
    # rates at the ends of a step take vest, whose error is the acceleration's change
    # over a step: large in this Mach 0.4 box run at its stability limit).  Without
    # the bounce-back's rate correction the Verlet error is of first order (1.65e-2,
    # 7.9e-3)
    assert errs[0] < {"midpoint": 0.002, "verlet": 0.02}[integration]
    assert 3.0 < errs[0] / errs[1] < 5.0


def _wetted_channel_at_rest(delta, t_end):
    """A lattice of 5 layers between two flat plates (the liquid settings of the reduced
    fracture: dx = 0.4 mm, N = 90, c = 14 m/s, the smooth force at s_ff = 2.35e-4 N,
    s_sf/s_ff = 0.6), at rest, run with the balanced diffusion δ to t_end.  Returns the
    fluid's state density, summation reading and normal coordinate (by id) and the
    largest speed."""
    dx, nb, lat = 4e-4, 5, 11
    h = pf.support_from_n(dx, 90.0)
    b, L = nb * dx, lat * dx
    layers = n_wall_layers(h, dx)
    solid, lo, hi = parallel_plates([0, 0, 0], [L, L, b], dx, b, 2, layers, center=0.5 * b)
    g = (np.arange(lat) + 0.5) * dx
    x = np.stack(np.meshgrid(g, g, lo + (np.arange(nb) + 0.5) * dx, indexing="ij"),
                 axis=-1).reshape(-1, 3)
    m = 1000.0 * dx**3
    ps = pf.ParticleSet.from_arrays(x, m, pf.FLUID, rho=1000.0)
    ps.add(solid, m, pf.SOLID)
    dom = pf.Domain([0, 0, lo - layers * dx - h], [L, L, hi + layers * dx + h],
                    (True, True, False))
    sim = pf.Simulation(ps, dom, pf.WendlandC2(h=h), pf.Tait(rho0=1000.0, c=14.0, tension="full"),
                        mu=4.6e-3, force=pf.SmoothPairwiseForce(s_ff=2.35e-4, s_sf=1.41e-4),
                        wall=pf.ProximityRatioWall(), n_threads=1, dx=dx,
                        density="continuity", density_diffusion=delta,
                        density_diffusion_form="balanced")
    sim.run(t_end=t_end)
    summ, rho = _fluid_densities_by_id(sim, h)
    ps, f = sim.particles, sim.fluid_idx
    z = ps.x[f][np.argsort(ps.id[f]), 2]
    return rho, summ, (z - lo) / dx, float(np.max(np.abs(ps.v[f])))


def test_the_balanced_rest_state_does_not_depend_on_the_diffusion_strength():
    """δ sets how fast the balanced diffusion relaxes, not where it ends: a wetted
    channel comes to the same rest state (densities and positions) at δ = 0.1 and 0.2.
    In that state the layers next to the walls have moved, the state density is flat
    across the aperture, and the summation reading departs from it by about 1 %: the
    arrangement's layering, which the state density, moved by the diffusion without
    moving particles, does not follow."""
    r1, s1, z1, v1 = _wetted_channel_at_rest(0.1, 0.012)
    r2, s2, z2, v2 = _wetted_channel_at_rest(0.2, 0.006)     # twice as fast: half the time
    assert max(v1, v2) < 1e-4                                 # at rest (measured 9e-6)
    moved = np.max(np.abs(z1 - (np.floor(z1) + 0.5)))
    assert moved > 0.03                                       # layers shifted (0.053 dx)
    assert np.max(np.abs(z1 - z2)) < 1e-3                     # dx; measured 3e-5
    assert np.max(np.abs(r1 - r2)) < 1e-5 * 1000.0            # measured 1.2e-6 rho0
    assert np.ptp(r1) < 1e-3 * 1000.0                         # flat: measured 5e-4 rho0
    assert np.ptp(s1 / r1) > 0.01                             # measured 1.9 %
