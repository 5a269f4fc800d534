"""The compiled engine against the NumPy reference loops, term by term.

Scene: a perturbed fluid lattice (6 layers, random velocities) on a slightly rough solid
slab of 5 layers (phase 1, v = 0), periodic in x and y, open in z; Tait EOS, Morris
viscosity, pairwise force with s_ff and s_sf nonzero, gravity.  Equations: docs/model.md §1
(Eq 5), §2 (Eq 6), §3 (Eq 7), §6 (Eq 12, 17-18), §7 (Eq 20), §8 (Eq 21).
"""

from __future__ import annotations

import numpy as np
import pytest

import pysph_frac as pf
import pysph_frac._reference as ref
from pysph_frac import _core
from pysph_frac.geometry import box_lattice
from pysph_frac.particles import FLUID


def _scene(slab, const, mode="eos", **kw):
    kw.setdefault("mu", const.MU)
    kw.setdefault("force", pf.PairwiseForce2019(s_ff=const.S_FF, s_sf=const.S_SF))
    kw.setdefault("gravity", const.G)
    sim = slab(nxy=10, n_fluid=6, n_solid=5, perturb=0.15, solid_perturb=0.15, v_sigma=0.1,
               seed=21, wall=pf.NoWall(solid_pressure=mode), **kw)
    sim.attach()
    return sim


def _box(sim):
    d = sim.domain
    return d.lo, d.hi, d.periodic


def _ref_fields(sim):
    """Reference rho (every particle), fluid Tait pressure (floored at the EOS's p_min)
    and solid 'eos' pressure (the plain formula)."""
    ps = sim.particles
    rho = ref.summation_density(ps.x, ps.m, sim.h, ref.wendland_c2_w, *_box(sim))
    eos = sim.eos
    p = ref.tait_pressure(rho, eos.rho0, eos.c, eos.gamma)
    f = ps.phase == FLUID
    p[f] = ref.tait_pressure(rho[f], eos.rho0, eos.c, eos.gamma, eos.p_min)
    return rho, p


@pytest.fixture(scope="module")
def scene(slab, const):
    return _scene(slab, const, "eos")


def test_scene_has_active_and_inactive_solids(scene):
    ps, nl = scene.particles, scene.nlist
    n_solid = ps.n_solid
    assert 0 < len(nl.solid.query) < n_solid
    # the lowest layer (z < dx) is farther than h + skin from every fluid particle
    z = ps.x[nl.solid.query, 2]
    assert z.min() > 1.0 * scene.dx


def test_fluid_density_equals_reference(scene):
    rho_ref, _ = _ref_fields(scene)
    f = scene.fluid_idx
    np.testing.assert_allclose(scene.particles.rho[f], rho_ref[f], rtol=1e-12)
    # sanity of the physics: a perturbed lattice of m = rho0 dx^3 is near 1002 kg/m^3
    assert 950.0 < np.median(rho_ref[f]) < 1050.0


def test_active_solid_density_and_pressure_equal_reference(scene):
    rho_ref, p_ref = _ref_fields(scene)
    s = scene.nlist.solid.query
    np.testing.assert_allclose(scene.particles.rho[s], rho_ref[s], rtol=1e-12)
    # solid_pressure = "eos": the plain Tait formula, negative where support is missing
    B = scene.eos.B
    np.testing.assert_allclose(scene.particles.p[s], p_ref[s], rtol=1e-10, atol=1e-10 * B)
    assert np.any(p_ref[s] < 0.0) and np.any(p_ref[s] > 0.0)


def test_fluid_pressure_equals_tait(scene):
    rho_ref, p_ref = _ref_fields(scene)
    f = scene.fluid_idx
    np.testing.assert_allclose(scene.particles.p[f], p_ref[f], rtol=1e-10,
                               atol=1e-10 * scene.eos.B)


def test_solid_pressure_clamp_and_rho0(slab, const, scene):
    rho_ref, p_ref = _ref_fields(scene)
    clamp = _scene(slab, const, "clamp")
    s = clamp.nlist.solid.query
    # same particles in the same order (same input, deterministic sort)
    assert np.array_equal(clamp.particles.id, scene.particles.id)
    np.testing.assert_allclose(clamp.particles.rho[s], rho_ref[s], rtol=1e-12)
    np.testing.assert_allclose(clamp.particles.p[s], np.maximum(p_ref[s], 0.0), rtol=1e-10,
                               atol=1e-10 * clamp.eos.B)
    assert np.all(clamp.particles.p[s] >= 0.0)
    fixed = _scene(slab, const, "rho0")
    s = fixed.nlist.solid.query
    assert np.all(fixed.particles.rho[s] == const.RHO0) and np.all(fixed.particles.p[s] == 0.0)


def _ref_acc(sim, rho, p, vest=None):
    ps = sim.particles
    force = sim.force
    s = force.strength_matrix() if force is not None else None
    shape = (lambda r, h: force.shape(r, h)) if force is not None else None
    shape_sf = (lambda r, h: force.solid_shape(r, h)) if force is not None else None
    return ref.accelerations(ps.x, ps.vest if vest is None else vest, rho, p, ps.m, ps.phase,
                             sim.mu, sim.h, ref.wendland_c2_dwdr, s, shape, sim.gravity,
                             *_box(sim), force_shape_sf=shape_sf)


def _p_for_mode(sim, rho, p_eos):
    p = p_eos.copy()
    solid = sim.particles.phase == pf.SOLID
    mode = sim.wall.solid_pressure
    if mode == "clamp":
        p[solid] = np.maximum(p[solid], 0.0)
    elif mode == "rho0":
        rho = rho.copy()
        rho[solid] = sim.eos.rho0
        p[solid] = 0.0
    return rho, p


@pytest.mark.parametrize("mode", ["eos", "clamp", "rho0"])
def test_accelerations_equal_reference(slab, const, mode):
    sim = _scene(slab, const, mode)
    rho, p = _p_for_mode(sim, *_ref_fields(sim))
    a_ref = _ref_acc(sim, rho, p)
    f = sim.fluid_idx
    amax = np.max(np.abs(a_ref[f]))
    assert np.max(np.abs(sim.particles.a[f] - a_ref[f])) < 1e-10 * amax
    # every term is present and matters at this scale
    ps = sim.particles
    a_visc = ref.viscous_acceleration(ps.x, ps.vest, rho, ps.m, ps.phase, sim.mu, sim.h,
                                      ref.wendland_c2_dwdr, *_box(sim))
    a_pf = ref.pairwise_acceleration(ps.x, ps.m, ps.phase, sim.force.strength_matrix(), sim.h,
                                     lambda r, h: sim.force.shape(r, h), *_box(sim))
    assert np.max(np.abs(a_visc[f])) > 1e-4 * amax
    assert np.max(np.abs(a_pf[f])) > 1e-2 * amax


def test_accelerations_sf_term_is_used(slab, const):
    """s_sf enters only fluid-solid pairs: changing it changes exactly the near-wall rows."""
    base = _scene(slab, const, "eos")
    other = _scene(slab, const, "eos", force=pf.PairwiseForce2019(s_ff=const.S_FF, s_sf=0.0))
    f = base.fluid_idx
    da = base.particles.a[f] - other.particles.a[f]
    rho, p = _ref_fields(base)
    ps = base.particles
    s_only = np.array([[0.0, const.S_SF], [const.S_SF, 0.0]])
    a_sf = ref.pairwise_acceleration(ps.x, ps.m, ps.phase, s_only, base.h,
                                     lambda r, h: base.force.shape(r, h), *_box(base))
    assert np.max(np.abs(da - a_sf[f])) < 1e-10 * np.max(np.abs(base.particles.a[f]))
    far = ps.x[f, 2] > 5 * const.DX + 1.2 * base.h
    assert np.all(da[far] == 0.0) and np.any(da[~far] != 0.0)


class _OwnSolidShape(pf.SmoothPairwiseForce):
    """A user subclass with its own solid-fluid shape: the compiled twin tabulates it."""

    def solid_shape(self, r, h):
        return 1.5 * super().solid_shape(r, h)


@pytest.mark.parametrize("force_cls", [pf.SmoothPairwiseForce, _OwnSolidShape])
def test_solid_fluid_shape_of_its_own(slab, const, force_cls):
    """A solid-fluid zero crossing q0_sf != q0 (and a user's own solid shape) enters only
    the solid-fluid pairs, in the compiled loop as in the reference."""
    force = force_cls(s_ff=const.S_FF, s_sf=const.S_SF, q0=0.45, q0_sf=0.6)
    assert force.uses_table() == (force_cls is _OwnSolidShape)
    sim = _scene(slab, const, "eos", force=force)
    rho, p = _p_for_mode(sim, *_ref_fields(sim))
    a_ref = _ref_acc(sim, rho, p)
    f = sim.fluid_idx
    amax = np.max(np.abs(a_ref[f]))
    tol = 1e-10 if force_cls is pf.SmoothPairwiseForce else 1e-6
    assert np.max(np.abs(sim.particles.a[f] - a_ref[f])) < tol * amax
    # against the same force with q0_sf = q0: only rows within h of a solid change
    same = _scene(slab, const, "eos", force=force_cls(s_ff=const.S_FF, s_sf=const.S_SF,
                                                      q0=0.45))
    da = np.abs(sim.particles.a[f] - same.particles.a[f]).max(axis=1)
    far = sim.particles.x[f, 2] > 5 * const.DX + 1.2 * sim.h
    assert np.all(da[far] == 0.0) and np.any(da[~far] > 0.0)


def test_phase_densities_equal_reference(scene):
    ps, fl = scene.particles, scene.nlist.fluid
    nq = len(fl.query)
    n_f, n_s, grad = np.zeros(nq), np.zeros(nq), np.zeros((nq, 3))
    _core.phase_densities(ps.x, ps.m, ps.rho, ps.phase, fl.query, fl.offsets, fl.nbrs,
                          scene.ckernel, scene.domain.cbox, n_f, n_s, grad, 1)
    rho_ref, _ = _ref_fields(scene)
    nf_ref, ns_ref = ref.phase_number_densities(ps.x, ps.phase, scene.h, ref.wendland_c2_w,
                                                *_box(scene))
    gc_ref = ref.colour_gradient(ps.x, ps.m, rho_ref, ps.phase, scene.h, ref.wendland_c2_dwdr,
                                 *_box(scene))
    q = fl.query
    np.testing.assert_allclose(n_f, nf_ref[q], rtol=1e-12)
    np.testing.assert_allclose(n_s, ns_ref[q], rtol=1e-12, atol=1e-12 * nf_ref.max())
    gscale = np.max(np.abs(gc_ref[q]))
    assert np.max(np.abs(grad - gc_ref[q])) < 1e-10 * gscale
    # physics: n_f + n_s = rho/m (Eq 15/16); phi = n_f/n < 1 only next to the wall;
    # the colour gradient at the wall points from the solid into the fluid (+z)
    np.testing.assert_allclose((n_f + n_s) * ps.m[q], ps.rho[q], rtol=1e-12)
    near = n_s > 0
    assert np.any(near) and np.all(n_s[~near] == 0.0)
    phi = n_f / (n_f + n_s)
    first = ps.x[q, 2] < 6 * scene.dx  # first fluid layer above the slab
    assert np.all(phi[first] < 0.9) and np.all(phi[first] > 0.5)


def test_solid_colour_gradient_equals_reference(scene):
    """grad_phase = 1: sum over solid j of (m_j/rho_j) grad_i W (the solid colour)."""
    ps, fl = scene.particles, scene.nlist.fluid
    nq = len(fl.query)
    n_f, n_s, grad = np.zeros(nq), np.zeros(nq), np.zeros((nq, 3))
    _core.phase_densities(ps.x, ps.m, ps.rho, ps.phase, fl.query, fl.offsets, fl.nbrs,
                          scene.ckernel, scene.domain.cbox, n_f, n_s, grad, 1, 1)
    rho_ref, _ = _ref_fields(scene)
    flipped = (1 - ps.phase).astype(np.int8)  # the reference sums "fluid": make solids fluid
    gs_ref = ref.colour_gradient(ps.x, ps.m, rho_ref, flipped, scene.h, ref.wendland_c2_dwdr,
                                 *_box(scene))[fl.query]
    assert np.max(np.abs(grad - gs_ref)) < 1e-10 * np.max(np.abs(gs_ref))
    # next to the slab the solid colour increases downwards (into the solid): grad_z < 0
    near = n_s > 0.05 * n_f
    assert np.any(near) and np.all(grad[near, 2] < 0.0)


def test_verlet_predict_correct_equal_reference(slab, const):
    sim = _scene(slab, const, "clamp")
    ps = sim.particles
    dt = sim.dt
    fluid = ps.phase == pf.FLUID
    x0, v0, a0 = ps.x.copy(), ps.v.copy(), ps.a.copy()
    x_ref, vh_ref, vest_ref = ref.modified_verlet_first_half(x0, v0, a0, dt, fluid)
    sim.integrator.predict(sim, dt)
    scale_x = np.max(np.abs(x0))
    np.testing.assert_allclose(ps.x, x_ref, rtol=0, atol=1e-15 * scale_x)
    np.testing.assert_allclose(ps.v, vh_ref, rtol=0, atol=1e-15 * np.abs(v0).max())
    np.testing.assert_allclose(ps.vest[fluid], vest_ref[fluid], rtol=0,
                               atol=1e-15 * np.abs(v0).max())
    assert np.all(ps.x[~fluid] == x0[~fluid]) and np.all(ps.v[~fluid] == 0.0)
    # forces at t + dt from the predicted state (the order may change at a rebuild)
    vest_by_id = np.empty_like(vest_ref)
    vest_by_id[ps.id] = vest_ref
    sim.update_forces()
    ps = sim.particles
    vh = ps.v.copy()
    a_new = ps.a.copy()
    v_ref = ref.modified_verlet_second_half(vh, a_new, dt, ps.phase == pf.FLUID)
    sim.integrator.correct(sim, dt)
    np.testing.assert_allclose(ps.v, v_ref, rtol=0, atol=1e-15 * np.abs(v_ref).max())
    # the acceleration used is the reference acceleration of the predicted state
    rho, p = _p_for_mode(sim, *_ref_fields(sim))
    a_ref = _ref_acc(sim, rho, p)
    f = sim.fluid_idx
    assert np.max(np.abs(a_new[f] - a_ref[f])) < 1e-10 * np.max(np.abs(a_ref[f]))
    # and the viscous term used the extrapolated velocity vest = v(t) + dt a(t)
    np.testing.assert_allclose(ps.vest[f], vest_by_id[ps.id[f]], rtol=0,
                               atol=1e-15 * np.abs(v0).max())


def test_timestep_limits_equal_reference(scene):
    ps, f = scene.particles, scene.fluid_idx
    lim = scene.integrator.limits(scene)
    r = ref.timestep_limits(scene.h, scene.eos.c, scene.mu, scene.eos.rho0, ps.a[f], ps.v[f])
    for k in ("acoustic", "viscous", "acceleration"):
        assert lim[k] == pytest.approx(r[k], rel=1e-14), k
    assert scene.dt == pytest.approx(r["dt"], rel=1e-14)
    # docs/model.md §8 numbers for c = 2.5 m/s, h = 6.84e-4 m, mu = 1.296e-3 Pa s
    assert lim["viscous"] == pytest.approx(5.0e-3, rel=0.02)
    vmax = np.max(np.linalg.norm(ps.v[f], axis=1))
    assert lim["acoustic"] == pytest.approx(0.25 * scene.h / (3 * (2.5 + vmax)), rel=1e-14)


@pytest.mark.parametrize("n_threads", [1, 2])
@pytest.mark.parametrize("n", [200, 20])   # more and fewer particles than chunks
def test_state_extrema_equal_numpy(n_threads, n):
    """The one-pass extrema behind the time step and the health checks (exact: the
    same on any thread count)."""
    rng = np.random.default_rng(5)
    x, v, a = (rng.normal(size=(n, 3)) for _ in range(3))
    rho = rng.uniform(900.0, 1100.0, n)
    idx = np.arange(0, n, 3, dtype=np.int32)
    vmax, amax, rmax, bad = _core.state_extrema(x, v, a, rho, idx, n_threads)
    assert vmax == np.sqrt(np.max(np.einsum("ij,ij->i", v[idx], v[idx])))
    assert amax == np.sqrt(np.max(np.einsum("ij,ij->i", a[idx], a[idx])))
    assert rmax == rho[idx].max() and bad == 0
    # non-finite values: counted per particle; a NaN makes its maximum NaN
    v[idx[1], 2] = np.nan
    x[idx[2], 0] = np.inf
    rho[idx[3]] = np.nan
    a[idx[4], 1] = np.nan
    a[1, 1] = np.nan                       # not in idx: ignored
    vmax, amax, _, bad = _core.state_extrema(x, v, a, rho, idx, n_threads)
    assert np.isnan(vmax) and np.isnan(amax) and bad == 3
    assert _core.state_extrema(x, v, a, rho, idx[:0], n_threads) == (0.0, 0.0, -np.inf, 0)


def test_count_within_equals_numpy(scene):
    """Neighbour counts within a radius over CSR rows (the compressibility monitor's
    surface test), with and without a mask on the neighbours."""
    ps, fl, d = scene.particles, scene.nlist.fluid, scene.domain
    r = 0.8 * scene.h
    rows = np.repeat(np.arange(len(fl.query)), np.diff(fl.offsets))
    dd = ref.minimum_image(ps.x[fl.nbrs] - ps.x[fl.query[rows]], d.lo, d.hi, d.periodic)
    near = np.einsum("ij,ij->i", dd, dd) < r * r
    want = np.bincount(rows[near], minlength=len(fl.query))
    got = _core.count_within(ps.x, fl.query, fl.offsets, fl.nbrs, d.cbox, r, None, 2)
    assert np.array_equal(got, want) and want.max() > 10
    mask = (ps.phase == FLUID)
    want_f = np.bincount(rows[near & mask[fl.nbrs]], minlength=len(fl.query))
    got_f = _core.count_within(ps.x, fl.query, fl.offsets, fl.nbrs, d.cbox, r,
                               mask.view(np.uint8), 1)
    assert np.array_equal(got_f, want_f) and np.any(want_f < want)


def test_tensile_control_equals_reference(slab, const):
    """eos.tic: the rows under tension take the difference form (P_j - P_i)/(rho_i rho_j);
    the compiled engine (the symmetric pair loop, then a gather over the rows under
    tension) equals the reference's pair sum, and every row not under tension is what
    it is without the control."""
    kw = dict(eos=pf.Tait(rho0=const.RHO0, c=const.C, tension="full", tic=True))
    sim = _scene(slab, const, "eos", **kw)
    plain = _scene(slab, const, "eos",
                   eos=pf.Tait(rho0=const.RHO0, c=const.C, tension="full", tic=False))
    rho, p = _p_for_mode(sim, *_ref_fields(sim))
    ps = sim.particles
    force = sim.force
    a_ref = ref.accelerations(ps.x, ps.vest, rho, p, ps.m, ps.phase, sim.mu, sim.h,
                              ref.wendland_c2_dwdr, force.strength_matrix(),
                              lambda r, h: force.shape(r, h), sim.gravity, *_box(sim),
                              force_shape_sf=lambda r, h: force.solid_shape(r, h), tic=True)
    f = sim.fluid_idx
    tense = f[ps.p[f] < 0.0]
    assert 0 < len(tense) < len(f)          # the cut top of the layer is under tension
    amax = np.max(np.abs(a_ref[f]))
    assert np.max(np.abs(ps.a[f] - a_ref[f])) < 1e-10 * amax
    calm = np.setdiff1d(f, tense)
    assert np.array_equal(ps.a[calm], plain.particles.a[calm])
    assert np.max(np.abs(ps.a[tense] - plain.particles.a[tense])) > 1e-2 * amax


def test_tensile_control_exerts_no_force_under_uniform_tension():
    """With the control a uniform tension exerts no force on a particle, however
    disordered its neighbours; the symmetric sum does (the spurious attraction behind
    the tensile instability)."""
    rng = np.random.default_rng(4)
    dx, n = 1e-3, 12
    L = n * dx
    box = ([0.0] * 3, [L] * 3, [True] * 3)
    x = box_lattice([0, 0, 0], [L, L, L], dx)
    x = (x + 0.2 * dx * rng.standard_normal(x.shape)) % L
    m = np.full(len(x), 1000.0 * dx**3)
    h = 3.0 * dx
    rho = ref.summation_density(x, m, h, ref.wendland_c2_w, *box)
    phase = np.zeros(len(x), dtype=int)
    scale = 500.0 / (1000.0 * dx)          # |P| / (rho dx)
    acc = {}
    p = np.full(len(x), -500.0)
    for tic in (True, False):
        acc[tic] = np.linalg.norm(ref.pressure_acceleration(
            x, rho, p, m, phase, h, ref.wendland_c2_dwdr, *box, tic=tic), axis=1)
    assert np.max(acc[True]) < 1e-12 * scale
    assert np.median(acc[False]) > 0.1 * scale
