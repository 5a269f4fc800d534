"""Tension in the bulk: the ``tension = "bulk"`` EOS, which keeps free surfaces
tension-free but lets a complete support carry the Tait tension, and the
tensile-instability control ``eos.tic`` (docs/liquid.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pysph_frac as pf
from pysph_frac import calibration as cal
from pysph_frac import surface
from pysph_frac.geometry import box_lattice
from pysph_frac.kernels import WendlandC2, support_from_n
from pysph_frac.params import ParameterError

P = cal.WATER_GLASS_COARSE
DX = P["dx"]
H = support_from_n(DX, 90.0)


def _force():
    return pf.registry.lookup("force", P["force"])(s_ff=P["s_ff"], s_sf=P["s_sf"])


def _sim(x, periodic, lo, hi, tension, c=14.0):
    ps = pf.ParticleSet.from_arrays(x, 1000.0 * DX**3)
    sim = pf.Simulation(ps, pf.Domain(lo, hi, periodic), WendlandC2(h=H),
                        pf.Tait(rho0=1000.0, c=c, tension=tension), mu=1e-3, force=_force(),
                        n_threads=1, dx=DX)
    sim.attach()
    sim.update_density()
    return sim


def test_bulk_tension_equals_full_tension_without_a_free_surface():
    """A periodic lattice stretched by 2 %: no particle is at a surface, so the bulk EOS
    gives every particle its full Tait pressure (here a tension)."""
    s = DX * 0.98 ** (-1 / 3)
    n = math.ceil(2.4 * H / s)
    L = n * s
    x = box_lattice([0, 0, 0], [L, L, L], s)
    bulk = _sim(x, [True] * 3, [0, 0, 0], [L, L, L], "bulk")
    full = _sim(x, [True] * 3, [0, 0, 0], [L, L, L], "full")
    none = _sim(x, [True] * 3, [0, 0, 0], [L, L, L], "none")
    assert np.all(full.particles.p < 0)
    assert np.array_equal(bulk.particles.p, full.particles.p)
    assert np.all(none.particles.p == 0)


def _slab(spacing, nz=16, void=0.0):
    n = math.ceil(2.4 * H / spacing)
    L, Lz = n * spacing, nz * spacing
    x = box_lattice([0, 0, 0], [L, L, Lz], spacing)
    centre = np.array([L / 2, L / 2, Lz / 2]) + 0.37 * spacing
    if void > 0:
        x = x[np.linalg.norm(x - centre, axis=1) > void]
    x[:, 2] += 2 * H
    return x, L, Lz + 4 * H, centre + [0, 0, 2 * H]


def test_bulk_tension_leaves_the_free_surface_tension_free():
    """A stretched slab with two free surfaces: the particles within bulk_from h of a
    surface particle carry no tension, those beyond bulk_to h the full Tait tension,
    and the weight is linear between."""
    x, L, Lz, _ = _slab(DX * 0.98 ** (-1 / 3))
    sim = _sim(x, [True, True, False], [0, 0, 0], [L, L, Lz], "bulk")
    full = _sim(x, [True, True, False], [0, 0, 0], [L, L, Lz], "full")
    fl = sim.nlist.fluid.query
    flags = surface.surface_flags(sim, sim.eos.bulk_surface_count)
    d = surface.surface_distance(sim, flags) / H
    p, pf_ = sim.particles.p[fl], full.particles.p[fl]
    lo, hi = sim.eos.bulk_range
    near, deep = d <= lo, d >= hi
    assert flags[fl].any() and near.any() and deep.any()
    assert np.all(p[near] == np.maximum(pf_[near], 0.0))
    assert np.all(pf_[deep] < 0) and np.array_equal(p[deep], pf_[deep])
    mid = ~near & ~deep & (pf_ < 0)
    assert mid.any()
    assert np.allclose(p[mid], (d[mid] - lo) / (hi - lo) * pf_[mid], rtol=1e-12)
    # the surface layer: count below the threshold, at the top and bottom of the slab
    z = sim.particles.x[fl, 2]
    assert np.all(np.minimum(z - z.min(), z.max() - z)[flags[fl]] < 0.5 * H)


def test_bulk_count_marks_the_rim_of_a_void_smaller_than_h():
    """A void of 2.5 dx (< h) cuts the support of its rim by 17 %: the default
    bulk_count = 0.9 puts the rim at a surface (so its cut support carries no tension);
    the monitor's 0.8 does not."""
    x, L, Lz, centre = _slab(DX, nz=18, void=2.5 * DX)
    sim = _sim(x, [True, True, False], [0, 0, 0], [L, L, Lz], "bulk")
    fl = sim.nlist.fluid.query
    r = np.linalg.norm(sim.particles.x[fl] - centre, axis=1)
    rim = r < 2.5 * DX + 1.01 * DX
    assert rim.sum() > 20
    assert surface.surface_flags(sim, 0.9)[fl][rim].all()
    assert not surface.surface_flags(sim, 0.8)[fl][rim].any()


def test_bulk_range_is_validated():
    eos = pf.Tait(rho0=1000.0, c=10.0, tension="bulk", bulk_from=0.8, bulk_to=0.5)
    with pytest.raises(ParameterError, match="bulk_from"):
        pf.eos.check_eos(eos)
    with pytest.raises(ParameterError):
        pf.Tait(tension="partial")


def _stretched_box(tic, eps=0.03, n=12, t_end=0.004, c=14.0, seed=0):
    """A periodic box of WATER_GLASS_COARSE held 3 % below its rest density (jittered
    by 0.05 dx), tension = "bulk" (no particle is at a surface: all of it carries the
    Tait tension).  Returns the 1st percentile of rho/rho0 - 1 and v_max at t_end."""
    from pysph_frac.liquid import equilibrium_spacing
    f = _force()
    s = equilibrium_spacing(f, dx=DX, c=c, tension="none", n_neighbours=90.0)
    s *= (1 - eps) ** (-1 / 3)
    L = n * s
    x = box_lattice([0, 0, 0], [L, L, L], s)
    x = (x + 0.05 * DX * np.random.default_rng(seed).standard_normal(x.shape)) % L
    ps = pf.ParticleSet.from_arrays(x, 1000.0 * DX**3)
    sim = pf.Simulation(ps, pf.Domain([0, 0, 0], [L, L, L], [True] * 3), WendlandC2(h=H),
                        pf.Tait(rho0=1000.0, c=c, tension="bulk", tic=tic), mu=4.6e-3,
                        force=f, n_threads=1, dx=DX)
    sim.run(t_end=t_end)
    r = sim.particles.rho / 1000.0 - 1.0
    return float(np.percentile(r, 1)), float(np.sqrt((sim.particles.v**2).sum(1)).max())


def test_tensile_control_keeps_a_stretched_bulk_uniform():
    """Held 3 % below its rest density, the liquid with the tensile-instability control
    stays a uniform stretched liquid (its 1st percentile near -3 %, particles as slow as
    the jitter's relaxation); without it the tension clumps the particles, and voids
    open within a few ms (docs/liquid.md: p1 -26 % at 3 ms, 1 m/s)."""
    p1, vmax = _stretched_box(tic=True)
    assert p1 > -0.05 and vmax < 0.3
    p1_plain, vmax_plain = _stretched_box(tic=False)
    assert p1_plain < -0.10 and vmax_plain > 3 * vmax
