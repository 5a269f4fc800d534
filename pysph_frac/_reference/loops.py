r"""Slow, plain NumPy reference of every compiled PF-SPH loop.

Every function here is written straight from the equations of docs/model.md (Shigorina, Tartakovsky
& Kordilla 2019), vectorised over particle pairs, and never optimised. The fast Cython engine is
tested against it. The module deliberately imports nothing from :mod:`pysph_frac`: kernels and
force shapes are passed in as plain callables ``w(r, h)``, ``dwdr(r, h)`` and
``force_shape(r, h)``.

Conventions (SI units throughout)
---------------------------------
* ``x``, ``v``, ``vest``: ``(N, 3)`` float64 positions (m) and velocities (m/s).
* ``m`` (kg), ``rho`` (kg/m^3), ``p`` (Pa): ``(N,)`` float64.
* ``phase``: ``(N,)`` int8, ``0`` = fluid (:data:`FLUID`), ``1`` = solid (:data:`SOLID`).
  Solid particles are fixed and have zero velocity.
* Box: ``lo``, ``hi`` (3,) corners and ``periodic`` (3,) bools. Periodic axes use the minimum
  image convention (box length >= 2 * cutoff is required); other axes use the plain difference.
  ``lo = hi = periodic = None`` means an open (non-periodic) domain.
* Pair displacement :math:`\mathbf r_{ij} = \mathbf x_i - \mathbf x_j` (minimum image),
  :math:`r_{ij} = |\mathbf r_{ij}|`; neighbours of ``i`` are all ``j != i`` with
  :math:`r_{ij} < h`.
* Coincident distinct particles (:math:`r_{ij} = 0`) contribute nothing to any gradient or force
  term, since their direction :math:`\mathbf r_{ij}/r_{ij}` is undefined.

References
----------
.. [1] T. Shigorina, A. M. Tartakovsky, J. Kordilla, "Investigation of gravity-driven infiltration
   instabilities in smooth and rough fractures using a pairwise-force SPH model", Vadose Zone J.
   18 (2019) 180227.
.. [2] J. P. Morris, P. J. Fox, Y. Zhu, "Modeling low Reynolds number incompressible flows using
   SPH", J. Comput. Phys. 136 (1997) 214-226.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "FLUID",
    "SOLID",
    "minimum_image",
    "wrap_positions",
    "neighbour_lists",
    "pairs",
    "wendland_c2_w",
    "wendland_c2_dwdr",
    "cubic_spline_shape",
    "pairwise_force_shape_tartakovsky2019",
    "summation_density",
    "continuity_rate",
    "phase_number_densities",
    "proximity_ratio",
    "colour_function",
    "colour_gradient",
    "tait_pressure",
    "linear_pressure",
    "pressure_acceleration",
    "viscous_acceleration",
    "pairwise_forces",
    "pairwise_acceleration",
    "accelerations",
    "modified_verlet_first_half",
    "modified_verlet_second_half",
    "bounce_back",
    "timestep_limits",
]

#: Phase label of a fluid particle.
FLUID = 0
#: Phase label of a solid (wall) particle.
SOLID = 1

# Number of (row, column) pair entries evaluated at once by the brute-force search; bounds memory
# to roughly 40 * _PAIR_CHUNK bytes.
_PAIR_CHUNK = 2_000_000


# Box and neighbour search.


def _box(lo, hi, periodic):
    """Return ``(lo, length, periodic)`` as arrays; ``periodic`` all False when not given."""
    if periodic is None:
        periodic = np.zeros(3, dtype=bool)
    periodic = np.asarray(periodic, dtype=bool).reshape(3)
    if not periodic.any():
        return np.zeros(3), np.full(3, np.inf), periodic
    if lo is None or hi is None:
        raise ValueError("lo and hi are required when an axis is periodic")
    lo = np.asarray(lo, dtype=np.float64).reshape(3)
    hi = np.asarray(hi, dtype=np.float64).reshape(3)
    length = hi - lo
    if np.any(length[periodic] <= 0.0):
        raise ValueError("periodic axes need hi > lo")
    return lo, length, periodic


def minimum_image(d, lo=None, hi=None, periodic=None):
    r"""Apply the minimum image convention to displacement vectors.

    .. math:: d_a \leftarrow d_a - L_a \,\mathrm{round}(d_a / L_a)
       \quad \text{for every periodic axis } a, \qquad L_a = hi_a - lo_a .

    Parameters
    ----------
    d : (..., 3) array_like
        Displacements (m).
    lo, hi : (3,) array_like, optional
        Box corners (m); needed only if an axis is periodic.
    periodic : (3,) array_like of bool, optional
        Periodic axes; default none.

    Returns
    -------
    (..., 3) ndarray
        The displacements mapped to :math:`[-L_a/2, L_a/2]` on periodic axes, unchanged elsewhere.
    """
    d = np.array(d, dtype=np.float64, copy=True)
    _, length, periodic = _box(lo, hi, periodic)
    for a in np.flatnonzero(periodic):
        d[..., a] -= length[a] * np.round(d[..., a] / length[a])
    return d


def wrap_positions(x, lo=None, hi=None, periodic=None):
    r"""Map positions back into ``[lo, hi)`` along periodic axes (other axes unchanged).

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    lo, hi, periodic
        Box, as in :func:`minimum_image`.

    Returns
    -------
    (N, 3) ndarray
        Wrapped positions.
    """
    x = np.array(x, dtype=np.float64, copy=True)
    lo, length, periodic = _box(lo, hi, periodic)
    for a in np.flatnonzero(periodic):
        x[:, a] = lo[a] + np.mod(x[:, a] - lo[a], length[a])
    return x


def pairs(x, cutoff, lo=None, hi=None, periodic=None):
    r"""All ordered pairs ``(i, j)``, ``i != j``, closer than ``cutoff`` (brute force, O(N^2)).

    Both directions of every pair are returned, sorted by ``i`` and then ``j``, so sums over
    neighbours are ``np.bincount(i, weights=..., minlength=N)``.

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    cutoff : float
        Search radius (m); a pair is kept when :math:`r_{ij} < \text{cutoff}` (strict).
    lo, hi, periodic
        Box, as in :func:`minimum_image`. Every periodic box length must be >= ``2 * cutoff``.

    Returns
    -------
    i, j : (P,) ndarray of int64
        Pair indices.
    rij : (P, 3) ndarray
        Minimum-image displacement :math:`\mathbf r_{ij} = \mathbf x_i - \mathbf x_j` (m).
    r : (P,) ndarray
        Distance :math:`|\mathbf r_{ij}|` (m).
    """
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[0]
    _, length, per = _box(lo, hi, periodic)
    if np.any(length[per] < 2.0 * cutoff):
        raise ValueError("every periodic box length must be >= 2 * cutoff")
    rows = max(1, _PAIR_CHUNK // max(n, 1))
    out_i, out_j, out_d, out_r = [], [], [], []
    for start in range(0, n, rows):
        ii = np.arange(start, min(start + rows, n))
        d = minimum_image(x[ii, None, :] - x[None, :, :], lo, hi, periodic)
        r = np.sqrt(np.sum(d * d, axis=-1))
        keep = r < cutoff
        keep[np.arange(ii.size), ii] = False  # exclude self
        a, b = np.nonzero(keep)
        out_i.append(ii[a])
        out_j.append(b)
        out_d.append(d[a, b])
        out_r.append(r[a, b])
    if not out_i:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy(), np.zeros((0, 3)), np.zeros(0)
    return (
        np.concatenate(out_i).astype(np.int64),
        np.concatenate(out_j).astype(np.int64),
        np.concatenate(out_d),
        np.concatenate(out_r),
    )


def neighbour_lists(x, cutoff, lo=None, hi=None, periodic=None):
    r"""Per-particle sorted neighbour indices (brute force, O(N^2), chunked).

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    cutoff : float
        Search radius (m), strict: :math:`r_{ij} < \text{cutoff}`.
    lo, hi, periodic
        Box, as in :func:`pairs`.

    Returns
    -------
    list of ndarray
        ``lists[i]`` holds the sorted indices ``j != i`` within ``cutoff`` of ``i``.
    """
    n = np.asarray(x).shape[0]
    i, j, _, _ = pairs(x, cutoff, lo, hi, periodic)
    counts = np.bincount(i, minlength=n)
    return np.split(j, np.cumsum(counts)[:-1])


def _sum_scalar(i, values, n):
    r""":math:`S_i = \sum_{\text{pairs } (i,j)} \text{values}_{ij}` for scalar pair values."""
    return np.bincount(i, weights=values, minlength=n)


def _sum_vector(i, values, n):
    r""":math:`\mathbf S_i = \sum_{\text{pairs } (i,j)} \text{values}_{ij}` for (P, 3) values."""
    return np.stack([np.bincount(i, weights=values[:, a], minlength=n) for a in range(3)], axis=1)


def _over_r(values, r):
    r"""``values / r`` with 0 where ``r == 0`` (coincident particles)."""
    out = np.zeros_like(values, dtype=np.float64)
    np.divide(values, r, out=out, where=r > 0.0)
    return out


# Kernel and pairwise force shape.


def wendland_c2_w(r, h):
    r"""Wendland C2 kernel in 3-D with support ``h`` (Eq 10).

    .. math:: W(r, h) = \alpha_k (1 - q)^4 (1 + 4 q), \quad q = r/h < 1, \qquad
       \alpha_k = \frac{21}{2 \pi h^3}; \qquad W = 0 \text{ for } q \ge 1 .

    Parameters
    ----------
    r : array_like
        Distance (m).
    h : float
        Support radius (m).

    Returns
    -------
    ndarray
        :math:`W` (1/m^3).
    """
    q = np.asarray(r, dtype=np.float64) / h
    alpha = 21.0 / (2.0 * np.pi * h**3)
    return np.where(q < 1.0, alpha * (1.0 - q) ** 4 * (1.0 + 4.0 * q), 0.0)


def wendland_c2_dwdr(r, h):
    r"""Radial derivative of the Wendland C2 kernel (Eq 10).

    .. math:: \frac{\partial W}{\partial r} = -20 \alpha_k \frac{r}{h^2} (1 - r/h)^3,
       \quad r < h; \qquad 0 \text{ otherwise}.

    Parameters
    ----------
    r : array_like
        Distance (m).
    h : float
        Support radius (m).

    Returns
    -------
    ndarray
        :math:`\partial W/\partial r` (1/m^4).
    """
    r = np.asarray(r, dtype=np.float64)
    q = r / h
    alpha = 21.0 / (2.0 * np.pi * h**3)
    return np.where(q < 1.0, -20.0 * alpha * r / h**2 * (1.0 - q) ** 3, 0.0)


def cubic_spline_shape(q):
    r"""Unnormalised cubic spline shape :math:`f(q)` of Eq 11 (docs/model.md §5).

    .. math:: f(q) = \begin{cases} 1 - 6 q^2 + 6 q^3 & 0 \le q \le 1/2 \\
       2 (1 - q)^3 & 1/2 < q \le 1 \\ 0 & q > 1 \end{cases}

    Parameters
    ----------
    q : array_like
        Dimensionless distance :math:`r/\ell`.

    Returns
    -------
    ndarray
        :math:`f(q)`, dimensionless, :math:`f(0) = 1`.
    """
    q = np.asarray(q, dtype=np.float64)
    inner = 1.0 - 6.0 * q**2 + 6.0 * q**3
    outer = 2.0 * (1.0 - q) ** 3
    return np.where(q <= 0.5, inner, np.where(q <= 1.0, outer, 0.0))


def pairwise_force_shape_tartakovsky2019(r, h):
    r"""Dimensionless PF-SPH force profile of Eq 11 (A = 8, B = -1, h1 = h/2, h2 = h).

    .. math:: f_{PF}(r) = 8 f(2 r / h) - f(r / h)

    with :math:`f` from :func:`cubic_spline_shape`: repulsive (7) at :math:`r = 0`, zero crossing at
    :math:`r/h \approx 0.338`, minimum :math:`\approx -0.32` near :math:`r/h \approx 0.46`, zero
    at :math:`r = h`. The force on ``i`` is :math:`s_{ij} f_{PF}(r_{ij}) \hat{\mathbf r}_{ij}`.

    Parameters
    ----------
    r : array_like
        Distance (m).
    h : float
        Support radius (m).

    Returns
    -------
    ndarray
        :math:`f_{PF}`, dimensionless.
    """
    r = np.asarray(r, dtype=np.float64)
    return 8.0 * cubic_spline_shape(2.0 * r / h) - cubic_spline_shape(r / h)


# Density, phase and colour fields.


def summation_density(x, m, h, w, lo=None, hi=None, periodic=None):
    r"""Summation density for all particles, fluid and solid (Eq 6).

    .. math:: \rho_i = m_i W(0, h) + \sum_{j \ne i} m_j W(r_{ij}, h)

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    m : (N,) array_like
        Masses (kg).
    h : float
        Kernel support (m).
    w : callable
        Kernel ``w(r, h)`` (1/m^3), vectorised.
    lo, hi, periodic
        Box, as in :func:`pairs`.

    Returns
    -------
    (N,) ndarray
        :math:`\rho` (kg/m^3).
    """
    m = np.asarray(m, dtype=np.float64)
    n = m.size
    i, j, _, r = pairs(x, h, lo, hi, periodic)
    self_term = m * w(np.zeros(n), h)
    return self_term + _sum_scalar(i, m[j] * w(r, h), n)


def phase_number_densities(x, phase, h, w, lo=None, hi=None, periodic=None):
    r"""Phase-specific number densities (Eq 12), self term counted in the particle's own phase.

    .. math:: n_i^\chi = \sum_j \delta_{\chi \psi_j} W(r_{ij}, h), \qquad \chi \in \{f, s\}

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    phase : (N,) array_like of int
        ``0`` fluid, ``1`` solid.
    h : float
        Kernel support (m).
    w : callable
        Kernel ``w(r, h)``.
    lo, hi, periodic
        Box, as in :func:`pairs`.

    Returns
    -------
    n_f, n_s : (N,) ndarray
        Fluid and solid number densities (1/m^3).
    """
    phase = np.asarray(phase)
    n = phase.size
    i, j, _, r = pairs(x, h, lo, hi, periodic)
    wij = w(r, h)
    w0 = w(np.zeros(n), h)
    fluid_i, fluid_j = phase == FLUID, phase[j] == FLUID
    solid_i, solid_j = phase == SOLID, phase[j] == SOLID
    n_f = np.where(fluid_i, w0, 0.0) + _sum_scalar(i, np.where(fluid_j, wij, 0.0), n)
    n_s = np.where(solid_i, w0, 0.0) + _sum_scalar(i, np.where(solid_j, wij, 0.0), n)
    return n_f, n_s


def proximity_ratio(x, phase, h, w, lo=None, hi=None, periodic=None):
    r"""Proximity ratio (Eq 14), computed for every particle (meaningful for fluid).

    .. math:: \varphi_i = \frac{n_i^f}{n_i^f + n_i^s}

    Parameters
    ----------
    x, phase, h, w, lo, hi, periodic
        As in :func:`phase_number_densities`.

    Returns
    -------
    (N,) ndarray
        :math:`\varphi \in [0, 1]`: 1 in the bulk fluid, 0.5 at a wall, 0 deep in a solid.
    """
    n_f, n_s = phase_number_densities(x, phase, h, w, lo, hi, periodic)
    return n_f / (n_f + n_s)


def colour_function(x, m, rho, phase, h, w, lo=None, hi=None, periodic=None):
    r"""Smoothed colour function, a sum over fluid particles only (Eq 17).

    .. math:: c_i = \sum_{j \in \text{fluid}} \frac{m_j}{\rho_j} W(r_{ij}, h)

    (self term included when ``i`` is fluid).

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    m, rho : (N,) array_like
        Masses (kg) and densities (kg/m^3).
    phase : (N,) array_like of int
        ``0`` fluid, ``1`` solid.
    h : float
        Kernel support (m).
    w : callable
        Kernel ``w(r, h)``.
    lo, hi, periodic
        Box, as in :func:`pairs`.

    Returns
    -------
    (N,) ndarray
        :math:`c`, dimensionless.
    """
    m = np.asarray(m, dtype=np.float64)
    rho = np.asarray(rho, dtype=np.float64)
    phase = np.asarray(phase)
    n = m.size
    vol = np.where(phase == FLUID, m / rho, 0.0)
    i, j, _, r = pairs(x, h, lo, hi, periodic)
    return vol * w(np.zeros(n), h) + _sum_scalar(i, vol[j] * w(r, h), n)


def colour_gradient(x, m, rho, phase, h, dwdr, lo=None, hi=None, periodic=None):
    r"""Gradient of the colour function, a sum over fluid particles only (Eq 18).

    .. math:: \nabla c_i = \sum_{j \in \text{fluid}} \frac{m_j}{\rho_j} \nabla_i W_{ij},
       \qquad \nabla_i W_{ij} = \frac{\partial W}{\partial r}(r_{ij})
       \frac{\mathbf r_{ij}}{r_{ij}}

    Near a wall it points from the solid into the fluid.

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    m, rho : (N,) array_like
        Masses (kg) and densities (kg/m^3).
    phase : (N,) array_like of int
        ``0`` fluid, ``1`` solid.
    h : float
        Kernel support (m).
    dwdr : callable
        Kernel derivative ``dwdr(r, h)`` (1/m^4).
    lo, hi, periodic
        Box, as in :func:`pairs`.

    Returns
    -------
    (N, 3) ndarray
        :math:`\nabla c` (1/m).
    """
    m = np.asarray(m, dtype=np.float64)
    rho = np.asarray(rho, dtype=np.float64)
    phase = np.asarray(phase)
    n = m.size
    i, j, rij, r = pairs(x, h, lo, hi, periodic)
    vol_j = np.where(phase[j] == FLUID, m[j] / rho[j], 0.0)
    grad_w = _over_r(dwdr(r, h), r)[:, None] * rij
    return _sum_vector(i, vol_j[:, None] * grad_w, n)


# Equations of state.


def tait_pressure(rho, rho0, c, gamma=7.0, p_min=-np.inf):
    r"""Tait equation of state without background pressure (Eq 7), floored at ``p_min``.

    .. math:: P = \max\Big(\frac{c^2 \rho_0}{\gamma} \left[ (\rho/\rho_0)^\gamma - 1
              \right],\ p_{min}\Big)

    Parameters
    ----------
    rho : array_like
        Density (kg/m^3).
    rho0 : float
        Reference density (kg/m^3).
    c : float
        Speed of sound (m/s).
    gamma : float, optional
        Exponent, default 7.
    p_min : float, optional
        Lowest pressure (Pa): -inf (the EOS's tension, the default) or 0 (no tension).

    Returns
    -------
    ndarray
        Pressure (Pa).
    """
    rho = np.asarray(rho, dtype=np.float64)
    return np.maximum(c**2 * rho0 / gamma * ((rho / rho0) ** gamma - 1.0), p_min)


def linear_pressure(rho, rho0, c, p_min=-np.inf):
    r"""Linear (weakly compressible) equation of state,
    :math:`P = \max(c^2 (\rho - \rho_0), p_{min})`.

    Parameters
    ----------
    rho : array_like
        Density (kg/m^3).
    rho0 : float
        Reference density (kg/m^3).
    c : float
        Speed of sound (m/s).
    p_min : float, optional
        Lowest pressure (Pa), as for :func:`tait_pressure`.

    Returns
    -------
    ndarray
        Pressure (Pa).
    """
    return np.maximum(c**2 * (np.asarray(rho, dtype=np.float64) - rho0), p_min)


# Momentum equation (Eq 5), term by term.


def pressure_acceleration(x, rho, p, m, phase, h, dwdr, lo=None, hi=None, periodic=None,
                          tic=False):
    r"""Pressure part of Eq 5, for fluid particles (solid rows are zero).

    .. math:: \mathbf a^P_i = -\sum_j m_j \left( \frac{P_i}{\rho_i^2}
       + \frac{P_j}{\rho_j^2} \right) \nabla_i W_{ij}

    summed over all ``j`` (fluid and solid) within ``h``.  With ``tic`` (the
    tensile-instability control, Sun et al. 2017) a particle with P_i < 0 takes the
    difference form :math:`-\sum_j m_j (P_j - P_i)/(\rho_i\rho_j) \nabla_i W_{ij}`.

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    rho, p, m : (N,) array_like
        Density (kg/m^3), pressure (Pa), mass (kg).
    phase : (N,) array_like of int
        ``0`` fluid, ``1`` solid.
    h : float
        Kernel support (m).
    dwdr : callable
        Kernel derivative ``dwdr(r, h)``.
    lo, hi, periodic
        Box, as in :func:`pairs`.

    Returns
    -------
    (N, 3) ndarray
        Acceleration (m/s^2).
    """
    rho = np.asarray(rho, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    phase = np.asarray(phase)
    n = m.size
    i, j, rij, r = pairs(x, h, lo, hi, periodic)
    grad_w = _over_r(dwdr(r, h), r)[:, None] * rij
    coeff = -m[j] * (p[i] / rho[i] ** 2 + p[j] / rho[j] ** 2)
    if tic:
        tense = p[i] < 0.0
        coeff[tense] = (-m[j] * (p[j] - p[i]) / (rho[i] * rho[j]))[tense]
    a = _sum_vector(i, coeff[:, None] * grad_w, n)
    a[phase != FLUID] = 0.0
    return a


def continuity_rate(x, u, rho, m, phase, h, dwdr, delta_hc=0.0, lo=None, hi=None,
                    periodic=None, back=0.0, body=None, c2=None, weight=None):
    r"""Rate of the continuity density, for fluid particles (solid rows are zero).

    .. math:: \frac{D\rho_i}{Dt} = \sum_j m_j (\mathbf u_i - \mathbf u_j)\cdot
       \nabla_i W_{ij} + \delta h_s c \sum_{j\ \mathrm{fluid}} 2(\rho_j - \rho_i)
       \frac{\mathbf x_{ji}\cdot\nabla_i W_{ij}}{r_{ij}^2} \frac{m_j}{\rho_j}

    summed over all ``j`` within ``h`` (the second sum, the density diffusion of
    Molteni & Colagrossi 2009, over the fluid ones), with every pair taken at the
    positions ``back`` seconds earlier: a fluid particle at x - back u, a solid at x.

    Parameters
    ----------
    x, u : (N, 3) array_like
        Positions (m) and the velocity each particle moves with (m/s); a solid's is its
        wall velocity (it does not move).
    rho, m : (N,) array_like
        Density (kg/m^3), mass (kg).
    phase : (N,) array_like of int
        ``0`` fluid, ``1`` solid.
    h : float
        Kernel support (m).
    dwdr : callable
        Kernel derivative ``dwdr(r, h)``.
    delta_hc : float
        :math:`\delta h_s c` (m^2/s); 0: no diffusion.
    lo, hi, periodic
        Box, as in :func:`pairs`.
    back : float
        Time (s) by which the fluid positions are taken back along u (half a step for the
        midpoint rule).
    body : (N, 3) array_like, optional
        The balanced form: the non-pressure acceleration :math:`\mathbf b` (m/s^2) that
        the pressure balances at rest; the diffused difference becomes
        :math:`\rho_j - \rho_i - \tfrac12(\rho_i \mathbf b_i + \rho_j \mathbf b_j)
        \cdot \mathbf x_{ji} / c^2`.
    c2 : float
        :math:`dP/d\rho` (m^2/s^2), with ``body``.
    weight : (N,) array_like, optional
        Per particle in [0, 1]: each pair's diffused difference is multiplied by
        :math:`\min(w_i, w_j)` (0 leaves a particle out of the diffusion).

    Returns
    -------
    (N,) ndarray
        :math:`D\rho/Dt` (kg/m^3/s).
    """
    u = np.asarray(u, dtype=np.float64)
    rho = np.asarray(rho, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    phase = np.asarray(phase)
    x = np.asarray(x, dtype=np.float64) - back * np.where((phase == FLUID)[:, None], u, 0.0)
    n = m.size
    i, j, rij, r = pairs(x, h, lo, hi, periodic)
    grad_w = _over_r(dwdr(r, h), r)[:, None] * rij
    terms = m[j] * np.einsum("ij,ij->i", u[i] - u[j], grad_w)
    fluid_j = phase[j] == FLUID
    diff = rho[j] - rho[i]
    if body is not None:
        rb = rho[:, None] * np.asarray(body, dtype=np.float64)
        diff = diff - 0.5 * np.einsum("ij,ij->i", rb[i] + rb[j], -rij) / c2
    if weight is not None:
        w = np.asarray(weight, dtype=np.float64)
        diff = diff * np.minimum(w[i], w[j])
    psi = 2.0 * diff * _over_r(np.einsum("ij,ij->i", -rij, grad_w), r * r)
    vol_j = np.zeros_like(psi)
    np.divide(m[j], rho[j], out=vol_j, where=fluid_j)
    terms = terms + delta_hc * psi * vol_j
    out = _sum_scalar(i, terms, n)
    out[phase != FLUID] = 0.0
    return out


def viscous_acceleration(x, vest, rho, m, phase, mu, h, dwdr, lo=None, hi=None, periodic=None):
    r"""Morris (1997) viscous part of Eq 5 with :math:`\eta = 0`, for fluid particles.

    .. math:: \mathbf a^\nu_i = \sum_j m_j \frac{\mu_i + \mu_j}{\rho_i \rho_j}
       \frac{1}{r_{ij}} \frac{\partial W}{\partial r}(r_{ij})
       \left( \tilde{\mathbf v}_i - \tilde{\mathbf v}_j \right),
       \qquad \mu_i = \mu_j = \mu

    summed over all ``j`` within ``h``; solid ``j`` use their rows of ``vest`` as given (zero for
    fixed walls). Solid rows of the result are zero.

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    vest : (N, 3) array_like
        Extrapolated velocities :math:`\tilde{\mathbf v}` (m/s), Eq 20b.
    rho, m : (N,) array_like
        Density (kg/m^3), mass (kg).
    phase : (N,) array_like of int
        ``0`` fluid, ``1`` solid.
    mu : float
        Dynamic viscosity (Pa s).
    h : float
        Kernel support (m).
    dwdr : callable
        Kernel derivative ``dwdr(r, h)``.
    lo, hi, periodic
        Box, as in :func:`pairs`.

    Returns
    -------
    (N, 3) ndarray
        Acceleration (m/s^2).
    """
    vest = np.asarray(vest, dtype=np.float64)
    rho = np.asarray(rho, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    phase = np.asarray(phase)
    n = m.size
    i, j, _, r = pairs(x, h, lo, hi, periodic)
    coeff = m[j] * (mu + mu) / (rho[i] * rho[j]) * _over_r(dwdr(r, h), r)
    a = _sum_vector(i, coeff[:, None] * (vest[i] - vest[j]), n)
    a[phase != FLUID] = 0.0
    return a


def pairwise_forces(x, phase, s_matrix, h, force_shape=None, lo=None, hi=None, periodic=None,
                    force_shape_sf=None):
    r"""Pairwise interaction force on ``i`` from ``j`` for every ordered pair (Eq 11).

    .. math:: \mathbf F_{ij} = s_{\psi_i \psi_j} f_{PF}(r_{ij}, h)
       \frac{\mathbf r_{ij}}{r_{ij}}, \qquad r_{ij} < h

    With a symmetric ``s_matrix``, :math:`\mathbf F_{ji} = -\mathbf F_{ij}`.

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    phase : (N,) array_like of int
        ``0`` fluid, ``1`` solid.
    s_matrix : (2, 2) array_like
        Interaction strengths :math:`s` (N), indexed ``[phase_i, phase_j]``.
    h : float
        Support (m).
    force_shape : callable, optional
        Dimensionless ``force_shape(r, h)``; default
        :func:`pairwise_force_shape_tartakovsky2019`.
    lo, hi, periodic
        Box, as in :func:`pairs`.
    force_shape_sf : callable, optional
        Shape of the solid-fluid pairs; default ``force_shape``.

    Returns
    -------
    i, j : (P,) ndarray
        Pair indices, as from :func:`pairs`.
    f : (P, 3) ndarray
        :math:`\mathbf F_{ij}` (N).
    """
    if force_shape is None:
        force_shape = pairwise_force_shape_tartakovsky2019
    phase = np.asarray(phase).astype(np.intp)
    s = np.asarray(s_matrix, dtype=np.float64).reshape(2, 2)
    i, j, rij, r = pairs(x, h, lo, hi, periodic)
    shape = np.asarray(force_shape(r, h), dtype=np.float64)
    if force_shape_sf is not None:
        sf = (phase[i] | phase[j]) == 1
        shape = np.where(sf, force_shape_sf(r, h), shape)
    magnitude = s[phase[i], phase[j]] * shape
    return i, j, _over_r(magnitude, r)[:, None] * rij


def pairwise_acceleration(
    x, m, phase, s_matrix, h, force_shape=None, lo=None, hi=None, periodic=None,
    force_shape_sf=None,
):
    r"""Pairwise-force part of Eq 5, :math:`(1/m_i) \sum_j \mathbf F_{ij}`, for fluid particles.

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    m : (N,) array_like
        Masses (kg).
    phase : (N,) array_like of int
        ``0`` fluid, ``1`` solid.
    s_matrix : (2, 2) array_like
        Interaction strengths (N), indexed ``[phase_i, phase_j]``.
    h : float
        Support (m).
    force_shape, force_shape_sf : callable, optional
        As in :func:`pairwise_forces`.
    lo, hi, periodic
        Box, as in :func:`pairs`.

    Returns
    -------
    (N, 3) ndarray
        Acceleration (m/s^2); solid rows are zero.
    """
    m = np.asarray(m, dtype=np.float64)
    phase = np.asarray(phase)
    i, _, f = pairwise_forces(x, phase, s_matrix, h, force_shape, lo, hi, periodic,
                              force_shape_sf)
    a = _sum_vector(i, f, m.size) / m[:, None]
    a[phase != FLUID] = 0.0
    return a


def accelerations(
    x,
    vest,
    rho,
    p,
    m,
    phase,
    mu,
    h,
    dwdr,
    s_matrix=None,
    force_shape=None,
    g=(0.0, 0.0, 0.0),
    lo=None,
    hi=None,
    periodic=None,
    force_shape_sf=None,
    tic=False,
):
    r"""Total PF-SPH acceleration of Eq 5 for fluid particles (solid rows are zero).

    .. math:: \frac{d\mathbf v_i}{dt} = -\sum_j m_j \left(\frac{P_i}{\rho_i^2}
       + \frac{P_j}{\rho_j^2}\right) \nabla_i W_{ij}
       + \sum_j m_j \frac{\mu_i + \mu_j}{\rho_i \rho_j} \frac{1}{r_{ij}}
       \frac{\partial W}{\partial r} \tilde{\mathbf v}_{ij}
       + \frac{1}{m_i} \sum_j \mathbf F_{ij} + \mathbf g

    Parameters
    ----------
    x : (N, 3) array_like
        Positions (m).
    vest : (N, 3) array_like
        Extrapolated velocities (m/s); solid rows zero for fixed walls.
    rho, p, m : (N,) array_like
        Density (kg/m^3), pressure (Pa), mass (kg).
    phase : (N,) array_like of int
        ``0`` fluid, ``1`` solid.
    mu : float
        Dynamic viscosity (Pa s), the same for every particle.
    h : float
        Kernel and pairwise-force support (m).
    dwdr : callable
        Kernel derivative ``dwdr(r, h)``.
    s_matrix : (2, 2) array_like, optional
        Pairwise strengths (N), ``[phase_i, phase_j]``; no pairwise force when None.
    force_shape, force_shape_sf : callable, optional
        As in :func:`pairwise_forces`.
    g : (3,) array_like, optional
        Body acceleration (m/s^2).
    lo, hi, periodic
        Box, as in :func:`pairs`.
    tic : bool, optional
        Tensile-instability control in the pressure term (:func:`pressure_acceleration`).

    Returns
    -------
    (N, 3) ndarray
        Acceleration (m/s^2).
    """
    phase = np.asarray(phase)
    a = pressure_acceleration(x, rho, p, m, phase, h, dwdr, lo, hi, periodic, tic)
    a += viscous_acceleration(x, vest, rho, m, phase, mu, h, dwdr, lo, hi, periodic)
    if s_matrix is not None:
        a += pairwise_acceleration(x, m, phase, s_matrix, h, force_shape, lo, hi, periodic,
                                   force_shape_sf)
    fluid = phase == FLUID
    a[fluid] += np.asarray(g, dtype=np.float64).reshape(3)
    return a


# Time integration and wall treatment.


def _rows(mask, n):
    """Boolean row mask; all True when ``mask`` is None."""
    return np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)


def modified_verlet_first_half(x, v, a, dt, mask=None):
    r"""First half of the modified velocity-Verlet step (Eq 20a-c).

    .. math:: \mathbf v_i(t + \tfrac12\Delta t) = \mathbf v_i + \tfrac12 \Delta t\,
       \mathbf a_i, \quad \tilde{\mathbf v}_i(t+\Delta t) = \mathbf v_i + \Delta t\,
       \mathbf a_i, \quad \mathbf x_i(t+\Delta t) = \mathbf x_i + \Delta t\,
       \mathbf v_i(t+\tfrac12\Delta t)

    Parameters
    ----------
    x, v, a : (N, 3) array_like
        Positions (m), velocities (m/s), accelerations (m/s^2) at time t.
    dt : float
        Time step (s).
    mask : (N,) array_like of bool, optional
        Rows to integrate (the fluid); other rows are returned unchanged. Default all.

    Returns
    -------
    x_new, v_half, v_est : (N, 3) ndarray
        :math:`\mathbf x(t+\Delta t)`, :math:`\mathbf v(t+\Delta t/2)`,
        :math:`\tilde{\mathbf v}(t+\Delta t)`.
    """
    x_new = np.array(x, dtype=np.float64, copy=True)
    v_half = np.array(v, dtype=np.float64, copy=True)
    v_est = np.array(v, dtype=np.float64, copy=True)
    a = np.asarray(a, dtype=np.float64)
    rows = _rows(mask, x_new.shape[0])
    v_half[rows] += 0.5 * dt * a[rows]
    v_est[rows] += dt * a[rows]
    x_new[rows] += dt * v_half[rows]
    return x_new, v_half, v_est


def modified_verlet_second_half(v_half, a_new, dt, mask=None):
    r"""Second half of the modified velocity-Verlet step (Eq 20d).

    .. math:: \mathbf v_i(t+\Delta t) = \mathbf v_i(t+\tfrac12\Delta t)
       + \tfrac12 \Delta t\, \mathbf a_i(t+\Delta t)

    Parameters
    ----------
    v_half : (N, 3) array_like
        Half-step velocities (m/s).
    a_new : (N, 3) array_like
        Accelerations at :math:`t + \Delta t` (m/s^2).
    dt : float
        Time step (s).
    mask : (N,) array_like of bool, optional
        Rows to integrate; default all.

    Returns
    -------
    (N, 3) ndarray
        :math:`\mathbf v(t+\Delta t)` (m/s).
    """
    v = np.array(v_half, dtype=np.float64, copy=True)
    a_new = np.asarray(a_new, dtype=np.float64)
    rows = _rows(mask, v.shape[0])
    v[rows] += 0.5 * dt * a_new[rows]
    return v


def bounce_back(x, v_half, v_est, phi, grad_c, dx, w=1.0, threshold=0.5, mask=None):
    r"""Wall bounce-back of penetrating fluid particles (Eq 19).

    For every particle with :math:`\varphi_i < \text{threshold}` (and ``mask`` True):

    .. math:: \mathbf x_i \leftarrow \mathbf x_i + w (1 - 2 \varphi_i) \Delta x\,
       \hat{\mathbf n}_i, \quad \hat{\mathbf n}_i = \frac{\nabla c_i}{|\nabla c_i|},
       \quad \mathbf v_i \leftarrow -\mathbf v_i, \quad
       \tilde{\mathbf v}_i \leftarrow -\tilde{\mathbf v}_i

    A particle with :math:`\nabla c_i = 0` is not moved but its velocities are still reversed.

    Parameters
    ----------
    x, v_half, v_est : (N, 3) array_like
        Positions (m), half-step and extrapolated velocities (m/s).
    phi : (N,) array_like
        Proximity ratio (Eq 14).
    grad_c : (N, 3) array_like
        Colour gradient (Eq 18), 1/m.
    dx : float
        Initial particle spacing (m).
    w : float, optional
        Return-distance factor, default 1.
    threshold : float, optional
        Penetration criterion on :math:`\varphi`, default 0.5.
    mask : (N,) array_like of bool, optional
        Particles eligible (the fluid); default all.

    Returns
    -------
    x, v_half, v_est : (N, 3) ndarray
        Updated copies.
    flipped : (N,) ndarray of bool
        Particles that were bounced back.
    """
    x = np.array(x, dtype=np.float64, copy=True)
    v_half = np.array(v_half, dtype=np.float64, copy=True)
    v_est = np.array(v_est, dtype=np.float64, copy=True)
    phi = np.asarray(phi, dtype=np.float64)
    grad_c = np.asarray(grad_c, dtype=np.float64)
    flipped = _rows(mask, x.shape[0]) & (phi < threshold)
    norm = np.sqrt(np.sum(grad_c * grad_c, axis=1))
    n_hat = _over_r(grad_c, norm[:, None])
    step = w * (1.0 - 2.0 * phi) * dx
    x[flipped] += step[flipped, None] * n_hat[flipped]
    v_half[flipped] *= -1.0
    v_est[flipped] *= -1.0
    return x, v_half, v_est, flipped


def timestep_limits(h, c, mu, rho0, a, v, safety=1.0):
    r"""Time-step limits of Eq 21 (docs/model.md §8) for a kernel of support ``h``.

    .. math:: \Delta t_c = \frac{0.25 h}{3 (c + |\mathbf v|_{max})}, \quad
       \Delta t_\nu = \frac{0.125 \rho_0 h^2}{9 \mu}, \quad
       \Delta t_a = 0.25 \sqrt{\frac{h}{3 |\mathbf a|_{max}}}

    Parameters
    ----------
    h : float
        Kernel support (m).
    c : float
        Speed of sound (m/s).
    mu : float
        Dynamic viscosity (Pa s); ``0`` gives an infinite viscous limit.
    rho0 : float
        Reference density (kg/m^3).
    a, v : (N, 3) array_like
        Accelerations (m/s^2) and velocities (m/s) of the integrated particles.
    safety : float, optional
        Factor applied to the minimum to give ``"dt"``; default 1.

    Returns
    -------
    dict
        ``"acoustic"``, ``"viscous"``, ``"acceleration"`` (s; ``inf`` where the denominator is
        zero) and ``"dt" = safety * min(...)``.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
    a_max = float(np.max(np.sqrt(np.sum(a * a, axis=1)), initial=0.0))
    v_max = float(np.max(np.sqrt(np.sum(v * v, axis=1)), initial=0.0))
    acoustic = 0.25 * h / (3.0 * (c + v_max)) if c + v_max > 0.0 else np.inf
    viscous = 0.125 * rho0 * h**2 / (9.0 * mu) if mu > 0.0 else np.inf
    acceleration = 0.25 * np.sqrt(h / (3.0 * a_max)) if a_max > 0.0 else np.inf
    limits = {"acoustic": acoustic, "viscous": viscous, "acceleration": acceleration}
    limits["dt"] = safety * min(limits.values())
    return limits
