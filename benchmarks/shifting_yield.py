"""Particle shifting as a remedy for the paper's yield stress (docs/liquid.md).

The paper's settings (Eq 11 at N = 40, c = 2.5 m/s, the full EOS tension,
calibration.WATER_GLASS_PAPER, dx = 0.2 mm) on the film on a vertical wall (3 and
30 Pa) and the periodic shear wave (pysph_frac.liquid), with the shifting of Lind et al.
(2012) after every step: dr_i = -D grad C_i, grad C_i = sum_j (m_j/rho_j) grad W_ij over
fluid and solid neighbours, D = A (h/2)^2 per step, and at a free surface (a fluid
particle with fewer than 0.9 x the lattice count of neighbours within h, or within h of
one) only the component along the surface (Lind's projection with n = grad C/|grad C|).
The transport-velocity formulation (Adami, Hu & Adams 2013) is the same kind of
correction, driven by a background pressure.  A NumPy prototype (a scipy cKDTree per
step): a diagnostic, not a scene option.

Usage: python benchmarks/shifting_yield.py [--A 0.0 0.05 0.2]
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.spatial import cKDTree

import pysph_frac.liquid as liquid
from pysph_frac.calibration import WATER_GLASS_PAPER as PAPER
from pysph_frac.particles import FLUID
from pysph_frac.registry import lookup
from pysph_frac.simulation import Simulation
from pysph_frac.surface import lattice_count

DX = 2e-4


def shift(sim: Simulation, A: float) -> None:
    """One shifting correction of the fluid positions (see the module docstring)."""
    ps, dom = sim.particles, sim.domain
    lo, hi = np.asarray(dom.lo, float), np.asarray(dom.hi, float)
    per = np.asarray(dom.periodic, bool)
    size = np.where(per, hi - lo, 1e3)
    X = np.where(per, np.mod(ps.x - lo, size), ps.x - lo + 1.0)
    h = sim.kernel.h
    pairs = cKDTree(X, boxsize=size).query_pairs(h, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d = X[i] - X[j]
    d -= size * np.round(d / size) * per
    r = np.linalg.norm(d, axis=1)
    keep = r > 0
    i, j, d, r = i[keep], j[keep], d[keep], r[keep]
    g = (sim.kernel.dwdr(r) / r)[:, None] * d            # grad_i W_ij
    vol = ps.m / ps.rho
    n = len(ps)
    grad = np.zeros((n, 3))
    np.add.at(grad, i, vol[j][:, None] * g)
    np.add.at(grad, j, -vol[i][:, None] * g)
    count = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    fluid = ps.phase == FLUID
    surf = fluid & (count < 0.9 * lattice_count(h, sim.dx))
    near = surf.copy()
    near[i[surf[j]]] = True
    near[j[surf[i]]] = True
    near &= fluid
    dr = -A * (0.5 * h) ** 2 * grad
    nrm = grad / np.maximum(np.linalg.norm(grad, axis=1), 1e-30)[:, None]
    dr[near] -= np.sum(dr[near] * nrm[near], axis=1)[:, None] * nrm[near]
    ps.x[fluid] += dr[fluid]


def shifted_simulation(A: float) -> type[Simulation]:
    """A Simulation that shifts its fluid after every step (A = 0: none)."""
    class Shifted(Simulation):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            if A > 0:
                self.add_callback(1, lambda sim: shift(sim, A))
    return Shifted


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--A", type=float, nargs="+", default=[0.0, 0.05, 0.2],
                    help="shifting coefficients A (D = A (h/2)^2 per step)")
    a = ap.parse_args(argv)
    force = lookup("force", PAPER["force"])(s_ff=PAPER["s_ff"], s_sf=PAPER["s_sf"])
    for A in a.A:
        liquid.Simulation = shifted_simulation(A)
        try:
            w = liquid.shear_wave(force, dx=DX, c=2.5, tension="full", n_neighbours=40.0,
                                  threads=1)
            print(f"A = {A:g}: shear wave, rate/analytic {w['rate'] / w['analytic']:.3f}, "
                  f"amplitude at the end {w['amp_end']:.2f} U", flush=True)
            for tau in (3.0, 30.0):
                f = liquid.film_flux(force, dx=DX, g=tau / (1000.0 * 8 * DX), c=2.5,
                                     tension="full", n_neighbours=40.0, threads=1)
                print(f"A = {A:g}: film at {tau:g} Pa, flux/Nusselt {f['ratio']:.3f}, "
                      f"rho p99 {f['rho_p99']:.3f}, thickness {f['delta'] * 1e3:.3f} mm",
                      flush=True)
        finally:
            liquid.Simulation = Simulation
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
