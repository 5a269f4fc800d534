"""Thread-count independence: every compiled loop is a gather over its own CSR row, so a run
with 2 OpenMP threads is bitwise identical to the serial run (no order-dependent reduction).
"""

from __future__ import annotations

import numpy as np
import pytest

import pysph_frac as pf

pytestmark = pytest.mark.skipif(not pf.openmp_enabled(), reason="built without OpenMP")


def _run(slab, const, n_threads, n_steps=100):
    sim = slab(nxy=8, n_fluid=6, n_solid=4, perturb=0.15, v_sigma=0.3, seed=41, mu=const.MU,
               force=pf.PairwiseForce2019(s_ff=const.S_FF, s_sf=const.S_SF), gravity=const.G,
               wall=pf.NoWall(solid_pressure="clamp"), n_threads=n_threads)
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
