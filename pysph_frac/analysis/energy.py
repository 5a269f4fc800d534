r"""The energy budget of a run: the conservation law of the inviscid model.

With summation density, the symmetric pressure term and a conservative pair force,
the semi-discrete SPH equations conserve

.. math::
    E = \sum_i \tfrac12 m_i v_i^2 + \sum_i m_i\, e(\rho_i) - \sum_i m_i\,\mathbf g\cdot
        \mathbf r_i + \sum_{i<j} U_{ij}(r_{ij}),\qquad
    e(\rho) = \int_{\rho_0}^{\rho} \frac{P(\rho')}{\rho'^2}\,d\rho',\qquad
    U_{ij}(r) = s_{ij}\int_r^h f(r')\,dr'

(kinetic, EOS internal, gravity and pair potential energy) over the fluid particles
(solid particles are fixed: they enter e through the density sums and U through the
fluid-solid pairs).  Viscosity only dissipates, so in a run E may only fall; a rise
beyond the time-integration error is an instability.  Fixed walls make the account
approximate: the solids' own EOS pressure acts on the fluid without an energy of its
own, and a bounce-back moves particles.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ..particles import FLUID, SOLID

_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)


def internal_energy(eos: Any, rho: np.ndarray) -> np.ndarray:
    r"""e(ρ) = ∫_{ρ0}^{ρ} P/ρ'² dρ' [J/kg] for any EOS (16-point Gauss-Legendre), with
    the fluid's pressure max(P, p_min) of the EOS's ``tension`` setting."""
    rho = np.asarray(rho, dtype=float)
    a, b = eos.rho0, rho
    mid, half = 0.5 * (a + b), 0.5 * (b - a)
    nodes = mid[..., None] + half[..., None] * _GL_X
    p = np.asarray(eos.effective_pressure(nodes.ravel()), dtype=float).reshape(nodes.shape)
    return half * np.sum(_GL_W * p / nodes**2, axis=-1)


def _pair_potential_table(force: Any, h: float, pair: int = 0, n: int = 4097
                          ) -> tuple[np.ndarray, np.ndarray]:
    r = np.linspace(0.0, h, n)
    f = np.asarray(force.pair_shape(r, h, pair), dtype=float)
    # U(r) = ∫_r^h f: cumulative trapezoid from h downwards
    seg = 0.5 * (f[1:] + f[:-1]) * np.diff(r)
    u = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
    return r, u


def _pairs(sim: Any, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, r) of the pairs within h with at least one fluid particle (i < j)."""
    ps, dom = sim.particles, sim.domain
    # periodic axes wrap at the domain length; an open axis gets a box wider than the
    # particles' extent by 2h, so that no pair within h wraps around it
    x = np.array(ps.x, dtype=float) - dom.lo
    box = np.where(dom.periodic, dom.length, np.ptp(x, axis=0) + 2.0 * h)
    x = np.where(dom.periodic, np.mod(x, dom.length), x - x.min(axis=0))
    tree = cKDTree(x, boxsize=box)
    pairs = tree.query_pairs(h, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    i, j = pairs[:, 0], pairs[:, 1]
    keep = (ps.phase[i] == FLUID) | (ps.phase[j] == FLUID)
    i, j = i[keep], j[keep]
    d = dom.minimum_image(ps.x[i] - ps.x[j])
    return i, j, np.sqrt(np.einsum("ij,ij->i", d, d))


def energy_budget(sim: Any) -> dict[str, float]:
    """Kinetic, internal (EOS), gravity and pair potential energy of the fluid [J], and
    their sum ``total``.  O(N log N) with a k-d tree: a diagnostic, not for every step."""
    ps = sim.particles
    f = ps.phase == FLUID
    m = ps.m[f]
    kin = float(0.5 * np.sum(m * np.einsum("ij,ij->i", ps.v[f], ps.v[f])))
    internal = float(np.sum(m * internal_energy(sim.eos, ps.rho[f])))
    grav = float(-np.sum(m * (ps.x[f] @ np.asarray(sim.gravity, dtype=float))))
    pair = 0.0
    if sim.force is not None:
        h = sim.h
        i, j, r = _pairs(sim, h)
        s = sim.force.strength_matrix()
        pi = np.where(ps.phase[i] == SOLID, 1, 0)
        pj = np.where(ps.phase[j] == SOLID, 1, 0)
        sf = (pi | pj) == 1
        for k, sel in ((0, ~sf), (1, sf)):
            r_tab, u_tab = _pair_potential_table(sim.force, h, k)
            pair += float(np.sum(s[pi[sel], pj[sel]] * np.interp(r[sel], r_tab, u_tab)))
    return {"kinetic": kin, "internal": internal, "gravity": grav, "pair": pair,
            "total": kin + internal + grav + pair}


__all__ = ["energy_budget", "internal_energy"]
