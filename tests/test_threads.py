"""Thread-count independence: every compiled loop is a gather over its own CSR row, so a run
with 2 OpenMP threads is bitwise identical to the serial run (no order-dependent reduction).
"""

from __future__ import annotations

import numpy as np
import pytest

import pysph_frac as pf

pytestmark = pytest.mark.skipif(not pf.openmp_enabled(), reason="built without OpenMP")


def _run(slab, const, n_threads, n_steps=100, **kw):
    sim = slab(nxy=8, n_fluid=6, n_solid=4, perturb=0.15, v_sigma=0.3, seed=41, mu=const.MU,
               force=pf.PairwiseForce2019(s_ff=const.S_FF, s_sf=const.S_SF), gravity=const.G,
               wall=pf.NoWall(solid_pressure="clamp"), n_threads=n_threads, **kw)
    sim.run(n_steps=n_steps)
    return sim


def test_two_threads_bitwise_equal_to_one(slab, const):
    s1 = _run(slab, const, 1)
    s2 = _run(slab, const, 2)
    assert s1.n_threads == 1 and s2.n_threads == 2
    # the run did real work: the Verlet list was rebuilt (particles re-sorted) several times
    assert s1.nlist.n_builds > 3 and s1.nlist.n_builds == s2.nlist.n_builds
    p1, p2 = s1.particles, s2.particles
    assert np.array_equal(p1.id, p2.id)
    for name in ("x", "v", "vest", "a", "rho", "p"):
        assert np.array_equal(getattr(p1, name), getattr(p2, name)), name
    assert s1.time == s2.time and s1.dt == s2.dt and s1.n_pairs == s2.n_pairs
    # and the particles moved by many neighbour-list skins
    assert np.max(np.abs(p1.v)) > 0.1


def test_bulk_tension_with_tensile_control_is_thread_independent(slab, const):
    """The bulk-tension EOS (neighbour counts and distances to the free
    surface) and the tensile-instability control (a gather over the rows under
    tension) keep the run bitwise independent of the thread count."""
    runs = [_run(slab, const, n, n_steps=60,
                 eos=pf.Tait(rho0=const.RHO0, c=const.C, tension="bulk", tic=True,
                             bulk_count=0.8, bulk_from=0.2, bulk_to=0.4))
            for n in (1, 2)]
    p1, p2 = runs[0].particles, runs[1].particles
    assert np.array_equal(p1.id, p2.id)
    for name in ("x", "v", "a", "rho", "p"):
        assert np.array_equal(getattr(p1, name), getattr(p2, name)), name
    assert np.any(p1.p < 0.0)           # some of the bulk carried a tension
