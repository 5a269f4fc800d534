"""Neighbour search: compiled cell lists / Verlet lists vs the brute-force reference.

A pair (i, j), i != j, is a neighbour when the minimum-image distance is < cutoff (strict),
as in ``pysph_frac._reference.neighbour_lists``.  Every row must equal the reference as a set
and hold no duplicate (periodic axes with 2 cells see the same cell from both sides).
"""

from __future__ import annotations

import numpy as np
import pytest

import pysph_frac as pf
import pysph_frac._reference as ref
from pysph_frac import _core
from pysph_frac.neighbours import VerletNeighbours

DX = 2e-4
H = 40.0 ** (1.0 / 3.0) * DX
SKIN = 0.15 * H
CUT = H + SKIN
MASS = 1000.0 * DX**3


def _rows(offsets, nbrs):
    return [nbrs[offsets[q]:offsets[q + 1]] for q in range(len(offsets) - 1)]


def _check_rows(offsets, nbrs, query, ref_lists, keep=None):
    """Each CSR row equals the reference list of its particle (optionally filtered)."""
    assert offsets[0] == 0 and np.all(np.diff(offsets) >= 0)
    assert offsets[-1] == len(nbrs)
    n_total = 0
    for q, row in enumerate(_rows(offsets, nbrs)):
        i = int(query[q])
        expected = ref_lists[i] if keep is None else ref_lists[i][keep[ref_lists[i]]]
        # the reference list is sorted and duplicate-free, so equal sorted rows mean equal
        # sets with no duplicate (and no self entry) in the compiled row
        assert np.array_equal(np.sort(row), expected), f"row of particle {i}"
        n_total += len(row)
    return n_total


def _compiled_lists(x, domain, cutoff, query=None, phase=None, phase_filter=-1, n_threads=1):
    x = np.ascontiguousarray(x, dtype=float)
    ncell, size = _core.cell_grid(domain.lo, domain.hi, domain.periodic, cutoff)
    coord, start, lst = _core.bin_particles(x, domain.lo, ncell, size)
    if query is None:
        query = np.arange(len(x), dtype=np.int32)
    if phase is None:
        phase = np.zeros(len(x), dtype=np.int8)
    offs, nb = _core.query_neighbours(x, np.asarray(query, dtype=np.int32), coord, start, lst,
                                      ncell, domain.cbox, cutoff, phase, phase_filter,
                                      n_threads)
    return offs, nb, ncell


def _random_cloud(lo, hi, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, (n, 3))


# (name, lo, hi, periodic, positions builder) -- lengths in units of the cutoff
def _case(name):
    c = CUT
    if name == "periodic_random":
        lo, hi, per = np.zeros(3), np.full(3, 4.6 * c), (True, True, True)
        x = _random_cloud(lo, hi, 1500, 1)
    elif name == "mixed_lattice":
        lo, hi, per = np.zeros(3), np.array([2.6 * c, 3.3 * c, 2.1 * c]), (True, False, True)
        rng = np.random.default_rng(2)
        n = np.floor((hi - lo) / DX).astype(int)
        axes = [(np.arange(k) + 0.5) * DX for k in n]
        x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        x += rng.uniform(-0.2, 0.2, x.shape) * DX
        x = ref.wrap_positions(x, lo, hi, per)
    elif name == "open_outside":
        # open box; a third of the particles lie outside [lo, hi) on both sides (clamped cells)
        lo, hi, per = np.zeros(3), np.full(3, 3.3 * c), (False, False, False)
        x = _random_cloud(lo - 2.5 * c, hi + 2.5 * c, 1500, 3)
    elif name == "mixed_outside":
        # x, y periodic; z open with particles far beyond both z faces
        lo, hi, per = np.zeros(3), np.array([3.4 * c, 4.5 * c, 2.0 * c]), (True, True, False)
        x = _random_cloud(lo, hi, 1200, 4)
        x[:, 2] = np.random.default_rng(5).uniform(-3.0 * c, 5.0 * c, len(x))
    elif name == "periodic_2cells":
        lo, hi, per = np.zeros(3), np.array([2.3 * c, 2.7 * c, 3.5 * c]), (True, True, True)
        x = _random_cloud(lo, hi, 1200, 6)
    elif name == "periodic_3cells":
        lo, hi, per = np.zeros(3), np.array([3.2 * c, 3.9 * c, 3.05 * c]), (True, True, True)
        x = _random_cloud(lo, hi, 1200, 7)
    elif name == "periodic_exactly_2x":
        # box length exactly 2 cutoffs on every axis (the smallest allowed), 2 cells each
        lo, hi, per = np.zeros(3), np.full(3, 2.0 * c), (True, True, True)
        x = _random_cloud(lo, hi, 800, 8)
    else:  # pragma: no cover
        raise KeyError(name)
    return lo, hi, np.array(per), x


CASES = ["periodic_random", "mixed_lattice", "open_outside", "mixed_outside", "periodic_2cells",
         "periodic_3cells", "periodic_exactly_2x"]


def test_cell_counts_of_small_periodic_boxes():
    # cells are >= cutoff / reach wide; these boxes hold fewer cells than the
    # (2 reach + 1)-wide stencil along some axis, which exercises the deduplication
    reach = _core.cell_reach()
    small = False
    for name in ("periodic_2cells", "periodic_3cells", "periodic_exactly_2x"):
        lo, hi, per, _ = _case(name)
        ncell, size = _core.cell_grid(lo, hi, per, CUT)
        expected = np.floor((hi - lo) * reach / CUT * (1 + 1e-12)).astype(int)
        assert list(ncell) == list(expected), name
        small |= bool(np.any(ncell < 2 * reach + 1))
        assert np.all(size >= CUT / reach * (1 - 1e-12))
        np.testing.assert_allclose(size * ncell, hi - lo, rtol=1e-14)
    assert small


@pytest.mark.parametrize("name", CASES)
def test_query_neighbours_equals_brute_force(name):
    lo, hi, per, x = _case(name)
    dom = pf.Domain(lo, hi, per)
    expected = ref.neighbour_lists(x, CUT, lo, hi, per)
    offs, nb, _ = _compiled_lists(x, dom, CUT)
    n_pairs = _check_rows(offs, nb, np.arange(len(x)), expected)
    assert n_pairs == sum(len(e) for e in expected) > 0
    # a second cutoff below the cell size (h instead of h + skin): same grid, shorter rows
    offs_h, nb_h, _ = _compiled_lists(x, pf.Domain(lo, hi, per), H)
    _check_rows(offs_h, nb_h, np.arange(len(x)), ref.neighbour_lists(x, H, lo, hi, per))


@pytest.mark.parametrize("name", ["periodic_random", "periodic_2cells", "open_outside"])
def test_query_subset_and_phase_filter(name):
    lo, hi, per, x = _case(name)
    dom = pf.Domain(lo, hi, per)
    rng = np.random.default_rng(11)
    phase = (rng.uniform(size=len(x)) < 0.3).astype(np.int8)
    query = np.flatnonzero(rng.uniform(size=len(x)) < 0.5).astype(np.int32)
    expected = ref.neighbour_lists(x, CUT, lo, hi, per)
    for flt in (-1, 0, 1):
        offs, nb, _ = _compiled_lists(x, dom, CUT, query, phase, flt)
        keep = None if flt < 0 else (phase == flt)
        _check_rows(offs, nb, query, expected, keep)


def test_query_is_thread_count_independent():
    lo, hi, per, x = _case("periodic_random")
    dom = pf.Domain(lo, hi, per)
    o1, n1, _ = _compiled_lists(x, dom, CUT, n_threads=1)
    o2, n2, _ = _compiled_lists(x, dom, CUT, n_threads=2)
    assert np.array_equal(o1, o2) and np.array_equal(n1, n2)


def _particles(x, phase):
    ps = pf.ParticleSet.from_arrays(x, MASS, np.asarray(phase, dtype=np.int8))
    ps.v[:] = np.arange(3 * len(x), dtype=float).reshape(-1, 3)  # tag data to follow sorting
    return ps


@pytest.mark.parametrize("name", CASES)
def test_verlet_lists_fluid_and_solid_rows(name):
    """Fluid rows: fluid + solid neighbours; rows only for active solids, with fluid only."""
    lo, hi, per, x = _case(name)
    rng = np.random.default_rng(12)
    phase = (rng.uniform(size=len(x)) < 0.35).astype(np.int8)
    has_open = not np.all(per)
    if has_open:
        # a solid cluster far beyond the box along an open axis: clamped into the edge cells,
        # never within the cutoff of a fluid particle, so these solids are inactive
        a = int(np.flatnonzero(~per)[0])
        cl = rng.uniform(lo, hi, (60, 3))
        cl[:, a] = rng.uniform(hi[a] + 5.0 * CUT, hi[a] + 6.0 * CUT, 60)
        x = np.concatenate([x, cl])
        phase = np.concatenate([phase, np.ones(60, dtype=np.int8)])
    ps = _particles(x, phase)
    x_in, v_in = x.copy(), ps.v.copy()
    dom = pf.Domain(lo, hi, per)
    nl = VerletNeighbours(H, SKIN)
    kern = pf.WendlandC2(h=H).compiled()
    nl.build(ps, dom, kern, 1)
    # the sort is a consistent permutation of every array
    assert np.array_equal(ps.x, x_in[ps.id]) and np.array_equal(ps.v, v_in[ps.id])
    assert np.array_equal(ps.phase, phase[ps.id])
    assert np.array_equal(nl.x_build, ps.x)
    xs, ph = ps.x, ps.phase
    expected = ref.neighbour_lists(xs, CUT, lo, hi, per)
    fluid = np.flatnonzero(ph == pf.FLUID)
    assert np.array_equal(np.sort(nl.fluid.query), fluid)
    _check_rows(nl.fluid.offsets, nl.fluid.nbrs, nl.fluid.query, expected)
    # active solids: those with a fluid particle within the cutoff
    is_fluid = ph == pf.FLUID
    active = np.array([i for i in np.flatnonzero(ph == pf.SOLID) if is_fluid[expected[i]].any()],
                      dtype=np.int64)
    assert len(active) > 0
    if has_open:
        assert len(active) <= np.count_nonzero(ph == pf.SOLID) - 60
    assert np.array_equal(np.sort(nl.solid.query), active)
    _check_rows(nl.solid.offsets, nl.solid.nbrs, nl.solid.query, expected, keep=is_fluid)
    # solid-solid density part of each active solid (self included): Eq 6 over solids only
    solid = ph == pf.SOLID
    rho_ss = ref.summation_density(xs[solid], ps.m[solid], H, ref.wendland_c2_w, lo, hi, per)
    full = np.full(len(xs), np.nan)
    full[solid] = rho_ss
    np.testing.assert_allclose(nl.solid_base, full[nl.solid.query], rtol=1e-12)


def test_verlet_list_fluid_only_has_no_solid_rows():
    lo, hi, per, x = _case("periodic_random")
    ps = _particles(x, np.zeros(len(x)))
    nl = VerletNeighbours(H, SKIN)
    nl.build(ps, pf.Domain(lo, hi, per), pf.WendlandC2(h=H).compiled(), 1)
    assert len(nl.solid.query) == 0 and nl.solid.n_pairs == 0 and len(nl.solid_base) == 0
    _check_rows(nl.fluid.offsets, nl.fluid.nbrs, nl.fluid.query,
                ref.neighbour_lists(ps.x, CUT, lo, hi, per))


def test_rebuild_from_same_positions_keeps_order():
    """A second build from the same positions is a no-op reorder (exact restarts rely on it)."""
    lo, hi, per, x = _case("mixed_lattice")
    ps = _particles(x, np.zeros(len(x)))
    dom = pf.Domain(lo, hi, per)
    nl = VerletNeighbours(H, SKIN)
    kern = pf.WendlandC2(h=H).compiled()
    nl.build(ps, dom, kern, 1)
    ids, offs, nbrs = ps.id.copy(), nl.fluid.offsets.copy(), nl.fluid.nbrs.copy()
    assert nl.build(ps, dom, kern, 1) is False
    assert np.array_equal(ps.id, ids)
    assert np.array_equal(nl.fluid.offsets, offs) and np.array_equal(nl.fluid.nbrs, nbrs)


def test_verlet_rebuild_criterion():
    """Rebuild exactly when the two largest fluid displacements sum to more than the skin
    (the plain test, without the check of the rows that moved most)."""
    lo, hi, per, x = _case("periodic_random")
    ps = _particles(x, np.zeros(len(x)))
    dom = pf.Domain(lo, hi, per)
    nl = VerletNeighbours(H, SKIN, keep_checked=False)
    nl.build(ps, dom, pf.WendlandC2(h=H).compiled(), 1)
    fluid = ps.indices(pf.FLUID)
    assert not nl.needs_rebuild(ps, fluid, dom)
    ps.x[7, 0] += 0.99 * SKIN          # one fast particle alone may use the whole skin
    assert not nl.needs_rebuild(ps, fluid, dom)
    ps.x[7, 0] += 0.02 * SKIN
    assert nl.needs_rebuild(ps, fluid, dom)
    ps.x[7] = nl.x_build[7] + [0.0, 0.0, 0.6 * SKIN]
    ps.x[11] = nl.x_build[11] - [0.0, 0.0, 0.39 * SKIN]
    assert not nl.needs_rebuild(ps, fluid, dom)
    ps.x[11] = nl.x_build[11] - [0.0, 0.0, 0.41 * SKIN]
    assert nl.needs_rebuild(ps, fluid, dom)
    ps.x[11] = nl.x_build[11]
    # a move across the periodic seam counts by its minimum image
    ps.x[7] = nl.x_build[7]
    L = hi[1] - lo[1]
    ps.x[9, 1] = nl.x_build[9, 1] + L  # same point, one period away
    assert not nl.needs_rebuild(ps, fluid, dom)


def _built_with_directions(x, phase, dom, rng):
    """Particles at x with these phases, their Verlet lists built, the fluid indices
    and a random unit direction per fluid particle."""
    ps = _particles(x, np.zeros(len(x)))
    ps.phase[:] = phase
    nl = VerletNeighbours(H, SKIN)
    nl.build(ps, dom, pf.WendlandC2(h=H).compiled(), 1)
    fluid = ps.indices(pf.FLUID)
    d = rng.normal(size=(len(fluid), 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    return ps, nl, fluid, d


def _assert_rows_hold_every_pair_within_h(nl, ps, fluid, lo, hi, per):
    """Brute force: every pair now within h is in the fluid rows, and every fluid
    particle within h of a solid is in that solid's row."""
    ref_lists = ref.neighbour_lists(ps.x, H, lo, hi, per)
    rows = {int(q): set(r.tolist()) for q, r in
            zip(nl.fluid.query, _rows(nl.fluid.offsets, nl.fluid.nbrs), strict=True)}
    srows = {int(q): set(r.tolist()) for q, r in
             zip(nl.solid.query, _rows(nl.solid.offsets, nl.solid.nbrs), strict=True)}
    for a in fluid:
        assert set(ref_lists[a].tolist()) <= rows[int(a)], f"fluid row {a} misses a pair"
    for a in np.flatnonzero(ps.phase == pf.SOLID):
        need = {int(b) for b in ref_lists[a] if ps.phase[b] == pf.FLUID}
        assert need <= srows.get(int(a), set()), f"solid row {a} misses a fluid pair"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_verlet_list_complete_while_no_rebuild_is_due(seed):
    """Moves that the criterion accepts never bring a pair within h that the list lacks
    (brute force, fluid-fluid and fluid-solid), including the worst case of two
    particles moving straight at each other."""
    lo, hi, per, x = _case("mixed_lattice")
    rng = np.random.default_rng(seed)
    ph = np.where(rng.random(len(x)) < 0.4, pf.SOLID, pf.FLUID).astype(np.int8)
    dom = pf.Domain(lo, hi, per)
    ps, nl, fluid, d = _built_with_directions(x, ph, dom, rng)
    xb = nl.x_build
    # random directions, lengths scaled so that the two largest sum to 0.999 skin
    mag = rng.random(len(fluid)) * 0.3 * SKIN
    i, j = rng.choice(len(fluid), 2, replace=False)
    mag[i], mag[j] = 0.5 * SKIN, 0.499 * SKIN
    # the pair (i, j) moves straight at each other
    u = xb[fluid[j]] - xb[fluid[i]]
    d[i], d[j] = u / np.linalg.norm(u), -u / np.linalg.norm(u)
    ps.x[fluid] = xb[fluid] + d * mag[:, None]
    assert not nl.needs_rebuild(ps, fluid, dom)
    _assert_rows_hold_every_pair_within_h(nl, ps, fluid, lo, hi, per)


@pytest.mark.parametrize("case", ["mixed_lattice", "periodic_random", "mixed_outside",
                                  "periodic_2cells"])
def test_a_list_kept_after_the_check_holds_every_pair(case):
    """When the displacement test fails, the lists are kept only if the rows of the
    particles that moved more than skin/2 hold every particle now within h: brute
    force over many random moves (a few particles up to 1.5 skins, one straight at a
    neighbour, the rest up to skin/2), with solids; both outcomes occur, and a kept
    list never misses a pair within h (fluid-fluid or fluid-solid, rows of both)."""
    lo, hi, per, x0 = _case(case)
    rng = np.random.default_rng(7)
    ph = np.where(rng.random(len(x0)) < 0.3, pf.SOLID, pf.FLUID).astype(np.int8)
    dom = pf.Domain(lo, hi, per)
    kept = rebuilt = 0
    for trial in range(40):
        ps, nl, fluid, d = _built_with_directions(x0, ph, dom, rng)
        xb = nl.x_build
        mag = rng.random(len(fluid)) * 0.5 * SKIN
        fast = rng.choice(len(fluid), int(rng.integers(1, 6)), replace=False)
        mag[fast] = rng.uniform(0.5, 1.5, len(fast)) * SKIN
        if trial % 2:     # one fast particle heads straight at a particle beyond the cutoff
            a = fast[0]
            dist = np.linalg.norm(dom.minimum_image(xb - xb[fluid[a]]), axis=1)
            far = np.flatnonzero((dist > CUT) & (dist < CUT + 0.5 * SKIN))
            if len(far):
                u = dom.minimum_image(xb[far[0]] - xb[fluid[a]])
                d[a] = u / np.linalg.norm(u)
                mag[a] = dist[far[0]] - 0.9 * H
        ps.x[fluid] = xb[fluid] + d * mag[:, None]
        ps.x[:] = ref.wrap_positions(ps.x, lo, hi, per)
        if nl.needs_rebuild(ps, fluid, dom):
            rebuilt += 1
            continue
        kept += 1
        _assert_rows_hold_every_pair_within_h(nl, ps, fluid, lo, hi, per)
    assert kept >= 5 and rebuilt >= 5, (kept, rebuilt)


def test_the_check_gives_up_beyond_max_checked():
    """More particles beyond skin/2 than max_checked: rebuild without looking."""
    lo, hi, per, x = _case("periodic_random")
    ps = _particles(x, np.zeros(len(x)))
    dom = pf.Domain(lo, hi, per)
    nl = VerletNeighbours(H, SKIN, max_checked=3)
    nl.build(ps, dom, pf.WendlandC2(h=H).compiled(), 1)
    fluid = ps.indices(pf.FLUID)
    ps.x[:] = nl.x_build
    ps.x[[3, 5], 0] += 0.6 * SKIN          # two movers: checked, nothing came within h
    assert not nl.needs_rebuild(ps, fluid, dom) and nl.n_kept == 1
    ps.x[[3, 5, 8, 13], 0] = nl.x_build[[3, 5, 8, 13], 0] + 0.6 * SKIN   # four: give up
    assert nl.needs_rebuild(ps, fluid, dom) and nl.n_kept == 1
