r"""Mechanical stress from the pair forces (Irving-Kirkwood virial), in NumPy.

The conservative pair forces of the model are the SPH pressure pair force and
the pairwise force of Eq 11:

.. math::
    \mathbf f_{ij} = -m_i m_j\Big(\frac{P_i}{\rho_i^2}+\frac{P_j}{\rho_j^2}\Big)F(r_{ij})\,
    \mathbf r_{ij} + s_{ij} f(r_{ij})\,\hat{\mathbf r}_{ij}

Particle i's share of the virial is :math:`\mathsf W_i = \tfrac12\sum_j \mathbf f_{ij}
\otimes\mathbf r_{ij}` [J].  In a homogeneous bulk :math:`\mathrm{tr}\,\mathsf W_i/(3V_i)`
equals the EOS pressure plus the (negative) cohesive pressure of the pairwise force,
so :math:`P_i = \mathrm{tr}\,\mathsf W_i / (3 V_i)` with :math:`V_i = m_i/\rho_i` is the
*mechanical* pressure, the one Laplace's law constrains: inside a resting drop in
vacuum it equals 2σ/R exactly, with no fitted offset.  For a planar film the
Kirkwood-Buff route gives σ from the stress anisotropy.

Caveats measured in docs/calibration.md: the settled particle fluid is
solid-like (layered packing with residual stresses of ~10 Pa), so a core
average depends on where the core is cut in a small drop, and a film built on
the Δx lattice keeps an interior p_T ≠ p_N that enters the KB integral; the
per-particle assignment W_i also carries a ~-3 Pa artefact in layered regions
(compared with the exact method of planes).  :func:`ball_pressure` is the exact
Irving-Kirkwood volume average over a ball.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..particles import FLUID


def _fluid_pairs(sim: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    fl = sim.nlist.fluid
    counts = np.diff(fl.offsets)
    i = np.repeat(fl.query, counts)
    j = fl.nbrs.astype(np.int64)
    d = sim.domain.minimum_image(sim.particles.x[i] - sim.particles.x[j])
    r = np.sqrt(np.einsum("ij,ij->i", d, d))
    keep = r < sim.h
    return i[keep], j[keep], d[keep], r[keep]


def pair_virial(sim: Any, include_pressure: bool = True,
                include_force: bool = True) -> np.ndarray:
    """Per-particle virial W_i = 1/2 sum_j f_ij (x) r_ij [J], shape (N, 3, 3).

    Rows exist for fluid particles (solid rows are zero).  Uses the current
    neighbour list, so call it after a step (or ``sim.attach()``).
    """
    ps = sim.particles
    i, j, d, r = _fluid_pairs(sim)
    coef = np.zeros_like(r)
    if include_pressure:
        fr = sim.kernel.fr(r)
        coef += -ps.m[i] * ps.m[j] * (ps.p[i] / ps.rho[i] ** 2 + ps.p[j] / ps.rho[j] ** 2) * fr
    if include_force and sim.force is not None:
        s = sim.force.strength_matrix()[ps.phase[i], ps.phase[j]]
        coef += s * sim.force.shape(r, sim.h) / np.maximum(r, 1e-300)
    f = coef[:, None] * d
    w = 0.5 * f[:, :, None] * d[:, None, :]
    out = np.zeros((len(ps), 3, 3))
    np.add.at(out, i, w)
    return out


def _pair_forces(sim: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, r_ij, f_ij) for every (i, j) row entry with r < h: f_ij is the
    conservative force on i from j [N] (pressure + pairwise force)."""
    ps = sim.particles
    i, j, d, r = _fluid_pairs(sim)
    coef = -ps.m[i] * ps.m[j] * (ps.p[i] / ps.rho[i] ** 2 + ps.p[j] / ps.rho[j] ** 2) \
        * sim.kernel.fr(r)
    if sim.force is not None:
        s = sim.force.strength_matrix()[ps.phase[i], ps.phase[j]]
        coef += s * sim.force.shape(r, sim.h) / np.maximum(r, 1e-300)
    return i, j, d, coef[:, None] * d


def ball_pressure(sim: Any, center: np.ndarray, radii: np.ndarray) -> np.ndarray:
    r"""Irving-Kirkwood mechanical pressure averaged over balls of the given radii [Pa].

    Each pair contributes :math:`\tfrac12\,\mathbf f_{ij}\cdot\mathbf r_{ij}` times
    the fraction of the segment x_j→x_i that lies inside the ball (the exact
    volume average of the IK stress with a sharp window), plus the kinetic term of
    the particles inside.  Unlike a per-particle average this has no boundary
    artefact at the ball surface; by the divergence theorem it equals the mean
    radial pressure on the sphere of that radius, so for a drop at rest
    :math:`p(r_c)` is flat in r_c inside a fluid core.  Fluid pairs only.
    """
    ps = sim.particles
    i, j, d, f = _pair_forces(sim)
    c = np.asarray(center, dtype=float)
    xj = ps.x[i] - d - c          # segment start (j), unwrapped next to i
    fr = np.einsum("ij,ij->i", f, d)
    a = np.einsum("ij,ij->i", d, d)
    b = 2.0 * np.einsum("ij,ij->i", xj, d)
    c0 = np.einsum("ij,ij->i", xj, xj)
    fl = ps.phase == FLUID
    xr = np.linalg.norm(ps.x - c, axis=1)
    ke = ps.m * np.einsum("ij,ij->i", ps.v, ps.v)
    out = np.empty(len(radii))
    for k, rc in enumerate(np.atleast_1d(radii)):
        disc = b * b - 4.0 * a * (c0 - rc * rc)
        sq = np.sqrt(np.maximum(disc, 0.0))
        t1 = np.clip((-b - sq) / (2.0 * a), 0.0, 1.0)
        t2 = np.clip((-b + sq) / (2.0 * a), 0.0, 1.0)
        frac = np.where(disc > 0, t2 - t1, 0.0)
        vir = 0.5 * np.sum(frac * fr) + np.sum(ke[fl & (xr < rc)])
        out[k] = vir / (3.0 * (4.0 / 3.0) * np.pi * rc**3)
    return out


def particle_pressure(sim: Any) -> np.ndarray:
    """Mechanical pressure tr(W_i)/(3 V_i) [Pa] per particle (0 for solids)."""
    ps = sim.particles
    w = pair_virial(sim)
    vol = ps.m / ps.rho
    p = np.trace(w, axis1=1, axis2=2) / (3.0 * vol)
    p[ps.phase != FLUID] = 0.0
    return p


def slab_surface_tension(sim: Any, normal_axis: int = 2) -> float:
    r"""σ [N/m] of a planar film with two free surfaces normal to `normal_axis`.

    .. math:: \sigma = \frac{1}{2A}\Big[W_{nn} - \tfrac12(W_{t_1t_1}+W_{t_2t_2})\Big]

    summed over all fluid particles (Kirkwood-Buff; A = box cross-section; the
    factor 2 counts both surfaces).  The box must be periodic along the two
    tangential axes.
    """
    t = [a for a in range(3) if a != normal_axis]
    if not all(sim.domain.periodic[a] for a in t):
        raise ValueError("slab_surface_tension needs periodic tangential axes")
    w = pair_virial(sim)[sim.particles.phase == FLUID].sum(axis=0)
    area = sim.domain.length[t[0]] * sim.domain.length[t[1]]
    return float((w[normal_axis, normal_axis] - 0.5 * (w[t[0], t[0]] + w[t[1], t[1]]))
                 / (2.0 * area))


def droplet_state(sim: Any, core_margin: float | None = None) -> dict[str, float]:
    """Radius, interior pressures and shape of a free droplet.

    R is the volume-equivalent radius (3 M / (4 π ρ_core))^(1/3) with ρ_core the mean
    density of the core (particles deeper than `core_margin`, default h, below R).
    Returns R [m], mechanical and EOS pressure of the core [Pa], their standard
    errors, centre of mass [m] and asphericity (ratio of largest to smallest
    principal radius of gyration).
    """
    ps = sim.particles
    f = ps.phase == FLUID
    x, m = ps.x[f], ps.m[f]
    com = np.average(x, axis=0, weights=m)
    rr = np.linalg.norm(x - com, axis=1)
    margin = sim.h if core_margin is None else core_margin
    r_guess = np.sqrt(5.0 / 3.0 * np.average(rr**2, weights=m))
    core = rr < r_guess - margin
    rho_core = float(np.mean(ps.rho[f][core]))
    R = (3.0 * m.sum() / (4.0 * np.pi * rho_core)) ** (1.0 / 3.0)
    core = rr < R - margin
    pm = particle_pressure(sim)[f][core]
    pe = ps.p[f][core]
    dx = x - com
    gyr = np.linalg.eigvalsh((m[:, None, None] * dx[:, :, None] * dx[:, None, :]).sum(0) / m.sum())
    return {
        "R": float(R), "p_mech": float(pm.mean()), "p_eos": float(pe.mean()),
        "p_mech_sem": float(pm.std() / np.sqrt(max(len(pm), 1))), "n_core": int(core.sum()),
        "rho_core": rho_core, "com": com.tolist(),
        "asphericity": float(np.sqrt(gyr.max() / gyr.min())),
    }
