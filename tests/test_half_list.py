"""The half list: each fluid-fluid pair evaluated once (Newton's third law).

The density and momentum loops walk the half rows slab by slab (neighbours.HalfList).
Checked here against brute force and against the full rows: the list holds every
fluid pair exactly once and every solid neighbour; the loops give the full rows'
density and accelerations to round-off, in boxes with 1, 2 and many slabs and across
a periodic z boundary; two threads give the serial run bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

import pysph_frac as pf
from pysph_frac.particles import FLUID

DX = 2e-4                    # m, the test scenes' spacing (conftest)
H = 40.0 ** (1.0 / 3.0) * DX  # m
MASS = 1000.0 * DX**3         # kg


def lattice_points(n, lo=(0.0, 0.0, 0.0)):
    axes = [lo[a] + (np.arange(n[a]) + 0.5) * DX for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _column(nz, n_xy=8, periodic_z=True, solid_layers=0, n_threads=1, half_list=True,
            seed=3, v_sigma=0.2):
    """A perturbed fluid column, n_xy x n_xy x nz cells, periodic in x and y (and z),
    optionally standing on `solid_layers` solid layers (then z is open).  The cells
    along z are half a cutoff (~2 dx) thick and a slab at least two of them."""
    rng = np.random.default_rng(seed)
    ps = pf.ParticleSet.from_arrays(np.zeros((0, 3)), MASS, pf.FLUID)
    z0 = 0.0
    if solid_layers:
        xs = lattice_points((n_xy, n_xy, solid_layers))
        xs += rng.uniform(-0.1, 0.1, xs.shape) * DX
        ps.add(xs, MASS, pf.SOLID)
        z0 = solid_layers * DX
        periodic_z = False
    xf = lattice_points((n_xy, n_xy, nz), lo=(0.0, 0.0, z0))
    xf += rng.uniform(-0.2, 0.2, xf.shape) * DX
    ps.add(xf, MASS, pf.FLUID, v=rng.normal(0.0, v_sigma, xf.shape))
    L = n_xy * DX
    top = z0 + nz * DX + (0.0 if periodic_z else 2 * DX)
    dom = pf.Domain([0.0, 0.0, 0.0], [L, L, top], (True, True, periodic_z))
    return pf.Simulation(ps, dom, pf.WendlandC2(h=H), pf.Tait(c=2.5), mu=1.296e-3,
                         force=pf.PairwiseForce2019(s_ff=1.5e-5, s_sf=1.07e-5),
                         gravity=(0.0, 0.0, -9.81), wall=pf.NoWall(solid_pressure="clamp"),
                         dx=DX, n_threads=n_threads, half_list=half_list)


def _pairs_brute(sim):
    """Unordered fluid pairs and (fluid, solid) pairs within the list cutoff."""
    ps, box = sim.particles, sim.domain.cbox
    rc = sim.nlist.cutoff
    ff, fs = set(), set()
    fluid = np.flatnonzero(ps.phase == FLUID)
    for i in fluid:
        d = ps.x - ps.x[i]
        for a in range(3):
            if sim.domain.periodic[a]:
                L = sim.domain.hi[a] - sim.domain.lo[a]
                d[:, a] -= L * np.round(d[:, a] / L)
        near = np.flatnonzero(np.einsum("ij,ij->i", d, d) < rc * rc)
        for j in near:
            if j == i:
                continue
            if ps.phase[j] == FLUID:
                ff.add((min(i, j), max(i, j)))
            else:
                fs.add((int(i), int(j)))
    assert box is not None
    return ff, fs


@pytest.mark.parametrize("nz,solid", [(24, 0), (10, 4)])
def test_half_list_holds_each_fluid_pair_once(nz, solid):
    sim = _column(nz, solid_layers=solid)
    sim.attach()
    ps, half, fl = sim.particles, sim.nlist.half, sim.nlist.fluid
    ff_ref, fs_ref = _pairs_brute(sim)
    ff, fs = [], set()
    for q, i in enumerate(fl.query):
        for j in half.nbrs[half.offsets[q]:half.offsets[q + 1]]:
            if ps.phase[j] == FLUID:
                assert j > i
                ff.append((int(i), int(j)))
            else:
                fs.add((int(i), int(j)))
    assert len(ff) == len(set(ff)) == len(ff_ref)     # each fluid pair once
    assert set(ff) == ff_ref
    assert fs == fs_ref                               # every solid neighbour kept
    # j > i lies in the slab of i or the next, except the listed wrap-around entries
    sl = half.slab
    wrap = set(half.wrap_k.tolist())
    for q, i in enumerate(fl.query):
        for k in range(half.offsets[q], half.offsets[q + 1]):
            j = half.nbrs[k]
            if ps.phase[j] == FLUID and k not in wrap:
                assert sl[i] <= sl[j] <= sl[i] + 1
    if solid == 0:
        assert half.n_slabs >= 4 and len(half.wrap_k) > 0
        assert np.all(sl[ps.x[:, 2] < 0.5 * H] == 0)


@pytest.mark.parametrize("nz,periodic,solid,n_slabs,n_xy", [
    (24, True, 0, None, 8),   # many slabs, pairs across the periodic z boundary
    (3, False, 0, 1, 8),      # one slab (a free layer, open z)
    (8, True, 0, 2, 8),       # two slabs
    (8, False, 4, None, 8),   # walls below, open z
    # wide enough that many rows are clear of every periodic image (the loops then
    # skip the minimum-image test) beside rows next to the periodic faces
    (16, True, 0, None, 16),
])
def test_half_loops_equal_the_full_rows(nz, periodic, solid, n_slabs, n_xy):
    full = _column(nz, n_xy=n_xy, periodic_z=periodic, solid_layers=solid,
                   half_list=False)
    half = _column(nz, n_xy=n_xy, periodic_z=periodic, solid_layers=solid,
                   half_list=True)
    full.run(n_steps=3)
    half.run(n_steps=3)
    assert full.nlist.half is None and half.nlist.half is not None
    if n_slabs is not None:
        assert half.nlist.half.n_slabs == n_slabs
    pf_, ph = full.particles, half.particles
    assert np.array_equal(pf_.id, ph.id)
    f = pf_.phase == FLUID
    np.testing.assert_allclose(ph.rho[f], pf_.rho[f], rtol=1e-12)
    scale = np.max(np.abs(pf_.a[f]))
    np.testing.assert_allclose(ph.a[f], pf_.a[f], rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(ph.x, pf_.x, rtol=0, atol=1e-12 * DX)
    assert half.n_pairs == full.n_pairs


def test_half_list_momentum_exchange_is_antisymmetric():
    """Without gravity and walls the pair terms cancel: sum m a = 0 to round-off."""
    sim = _column(24)
    sim.gravity[:] = 0.0
    sim.attach()
    ps = sim.particles
    net = (ps.m[:, None] * ps.a).sum(axis=0)
    scale = (ps.m[:, None] * np.abs(ps.a)).sum(axis=0)
    assert np.all(np.abs(net) < 1e-12 * scale)
    assert np.all(scale > 0)


@pytest.mark.skipif(not pf.openmp_enabled(), reason="built without OpenMP")
def test_half_list_threads_bitwise_equal():
    runs = []
    for t in (1, 2):
        sim = _column(24, n_threads=t, v_sigma=0.4)
        sim.run(n_steps=60)
        runs.append(sim)
    s1, s2 = runs
    assert s1.nlist.n_builds > 2 and s1.nlist.half.n_slabs >= 4
    assert len(s1.nlist.half.wrap_k) > 0
    for name in ("x", "v", "a", "rho", "p"):
        assert np.array_equal(getattr(s1.particles, name), getattr(s2.particles, name)), name
    assert s1.time == s2.time


def test_density_pass_gives_the_walls_phase_densities():
    """The wall's n_f, n_s and solid colour gradient from the half-list density pass
    equal `phase_densities` over the full rows (itself checked against the NumPy
    reference in test_compiled_vs_reference)."""
    sim = _column(8, solid_layers=4)
    sim.wall = pf.ProximityRatioWall()
    sim.attach()
    sim.update_density()
    assert sim.phase_densities is not None
    ps, rows = sim.particles, sim.nlist.near_wall_rows()
    q = rows.query
    assert len(q) > 50
    nq = len(q)
    n_f, n_s, g = np.empty(nq), np.empty(nq), np.empty((nq, 3))
    from pysph_frac import _core
    _core.phase_densities(ps.x, ps.m, ps.rho, ps.phase, q, rows.offsets, rows.nbrs,
                          sim.ckernel, sim.domain.cbox, n_f, n_s, g, 1, 1)
    fn_f, fn_s, fg = (a[q] for a in sim.phase_densities)
    np.testing.assert_allclose(fn_f, n_f, rtol=1e-12)
    np.testing.assert_allclose(fn_s, n_s, rtol=1e-12, atol=1e-12 * n_f.max())
    np.testing.assert_allclose(fg, g, rtol=0, atol=1e-12 * np.abs(g).max())
    assert np.mean(n_s > 0) > 0.5 and np.abs(g).max() > 0  # (some only within the skin)
    # the fluid colour normal ("fluid") still walks the rows itself
    sim.wall.normal = "fluid"
    sim.update_density()
    assert sim.phase_densities is None


def test_wall_velocity_reusing_the_density_pass_kernel_is_exact():
    """The no-slip extrapolation takes W from the solids' density pass for the particles
    the bounce-back has not moved: the run is bitwise the one that evaluates W again."""
    class Recompute(pf.Simulation):
        def update_density(self):
            super().update_density()
            self._solid_w_valid = False          # forces the kernel to be evaluated again

    runs = []
    for cls in (pf.Simulation, Recompute):
        sim = _column(8, solid_layers=4, v_sigma=0.6)
        sim.__class__ = cls
        sim.wall = pf.ProximityRatioWall()
        p = sim.particles
        low = (p.phase == pf.FLUID) & (p.x[:, 2] < 4.6 * DX)
        p.x[low, 2] -= 0.4 * DX                  # into the wall: the first steps bounce
        sim.run(n_steps=40)
        runs.append(sim)
    a, b = runs
    assert a.wall.n_bounced > 0 and a.wall.n_bounced == b.wall.n_bounced
    for name in ("x", "v", "vest", "a", "rho"):
        assert np.array_equal(getattr(a.particles, name), getattr(b.particles, name)), name
