"""Simple cubic particle lattices (pure NumPy).

All lengths are in metres. Particles sit on simple cubic lattices of spacing ``dx``. A box
``[lo, hi)`` is filled *cell-centred*: the points are ``lo + (i + 1/2) dx`` per axis, so a periodic
box of length ``L = n dx`` holds exactly ``n`` points per axis and tiles seamlessly (the distance
across the periodic seam is ``dx``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

__all__ = [
    "box_lattice",
    "remove_overlap",
    "sphere_lattice",
    "spherical_cap_lattice",
    "spherical_cap_params",
]

#: Relative tolerance (in units of ``dx``) used to absorb round-off in lattice counts.
_EPS = 1e-9


def _check_dx(dx: float) -> float:
    dx = float(dx)
    if not (dx > 0.0 and math.isfinite(dx)):
        raise ValueError(f"lattice spacing dx must be a positive finite number, got dx={dx!r}")
    return dx


def _as_vec3(v: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector, got shape {a.shape}")
    return a


def _centred_axis(lo: float, hi: float, dx: float) -> NDArray[np.float64]:
    """Cell-centred coordinates ``lo + (i + 1/2) dx`` that are ``< hi`` (round-off tolerant)."""
    n = max(math.ceil((hi - lo) / dx - 0.5 - _EPS), 0)
    return lo + (np.arange(n) + 0.5) * dx


def box_lattice(lo: ArrayLike, hi: ArrayLike, dx: float) -> NDArray[np.float64]:
    """Cell-centred simple cubic lattice filling the box ``[lo, hi)``.

    Parameters
    ----------
    lo, hi : array_like, shape (3,)
        Lower and upper corners of the box (m); ``hi > lo`` on every axis.
    dx : float
        Lattice spacing (m).

    Returns
    -------
    ndarray, shape (N, 3)
        Points ``lo + (i + 1/2) dx`` (per axis) with coordinate ``< hi``. If ``hi - lo = n dx``
        the box holds exactly ``n`` points along that axis. Ordering is C order over (x, y, z).

    Raises
    ------
    ValueError
        If ``dx <= 0`` or ``hi <= lo`` on any axis.
    """
    dx = _check_dx(dx)
    lo_a = _as_vec3(lo, "lo")
    hi_a = _as_vec3(hi, "hi")
    if np.any(hi_a <= lo_a):
        raise ValueError(f"box must have hi > lo on every axis, got lo={lo_a}, hi={hi_a}")
    axes = [_centred_axis(lo_a[d], hi_a[d], dx) for d in range(3)]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def sphere_lattice(center: ArrayLike, radius: float, dx: float) -> NDArray[np.float64]:
    """Lattice points inside a ball, on a lattice that has a node at the centre.

    Parameters
    ----------
    center : array_like, shape (3,)
        Ball centre ``c`` (m); it is itself a lattice point.
    radius : float
        Ball radius ``R`` (m), ``R >= 0``.
    dx : float
        Lattice spacing (m).

    Returns
    -------
    ndarray, shape (N, 3)
        Points ``c + k dx`` (``k`` integer 3-vector) with ``|k dx| <= R``;
        ``N ~ (4/3) pi R^3 / dx^3`` for ``R >> dx``.
    """
    dx = _check_dx(dx)
    c = _as_vec3(center, "center")
    radius = float(radius)
    if radius < 0.0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    m = math.floor(radius / dx + _EPS)
    k = np.arange(-m, m + 1, dtype=np.float64)
    kx, ky, kz = np.meshgrid(k, k, k, indexing="ij")
    r2 = kx * kx + ky * ky + kz * kz
    keep = r2 <= (radius / dx) ** 2 * (1.0 + _EPS) + _EPS
    pts = np.stack([kx[keep], ky[keep], kz[keep]], axis=1) * dx
    return pts + c


def spherical_cap_params(volume: float, contact_angle: float) -> tuple[float, float]:
    """Sphere radius and cap height of a sessile drop of given volume and contact angle.

    For a spherical cap of sphere radius ``R``, height ``H`` and base radius ``a``:
    ``a = R sin(theta)``, ``H = R (1 - cos(theta))``, ``tan(theta / 2) = H / a`` and
    ``V = pi H^2 (3 R - H) / 3 = pi H (3 a^2 + H^2) / 6``.

    Parameters
    ----------
    volume : float
        Drop volume ``V`` (m^3), > 0.
    contact_angle : float
        Contact angle ``theta`` (radians), in (0, pi).

    Returns
    -------
    radius, height : float
        ``R`` and ``H`` (m), suitable for :func:`spherical_cap_lattice`.
    """
    theta = float(contact_angle)
    if not (0.0 < theta < math.pi) or volume <= 0.0:
        raise ValueError(f"need volume > 0 and 0 < theta < pi, got V={volume}, theta={theta}")
    g = (1.0 - math.cos(theta)) ** 2 * (2.0 + math.cos(theta))  # V = pi R^3 g / 3
    radius = (3.0 * volume / (math.pi * g)) ** (1.0 / 3.0)
    return radius, radius * (1.0 - math.cos(theta))


def spherical_cap_lattice(
    base_center: ArrayLike,
    radius: float,
    height: float,
    axis: int,
    dx: float,
    direction: int = 1,
) -> NDArray[np.float64]:
    """Lattice points of a sessile-drop spherical cap resting on a plane.

    Parametrisation: the base plane is normal to ``axis`` and passes through ``base_center``
    (``b``); the cap belongs to a sphere of radius ``R`` whose centre is
    ``c = b + direction (H - R) e_axis``, so the cap apex is at ``b + direction H e_axis`` and the
    contact angle is ``theta = arccos(1 - H/R)`` (``H < R``: hydrophilic, ``H > R``: hydrophobic).
    The lattice is cell-centred with respect to the plane: layers at
    ``b + direction (j + 1/2) dx e_axis`` (``j >= 0``), i.e. the first fluid layer sits ``dx/2``
    beyond the plane, matching walls whose interface is the plane (:mod:`.walls`); the tangential
    coordinates are ``b + k dx`` (a lattice column passes through the base centre). Points with
    ``|r - c| <= R`` are kept.

    Parameters
    ----------
    base_center : array_like, shape (3,)
        Centre of the contact disc, on the base plane (m).
    radius : float
        Sphere radius ``R`` (m).
    height : float
        Cap height ``H`` (m), ``0 < H <= 2R``.
    axis : int
        Axis (0, 1, 2) normal to the base plane.
    dx : float
        Lattice spacing (m).
    direction : {1, -1}, optional
        ``+1``: the drop lies on the positive side of the plane (default); ``-1``: pendant drop.

    Returns
    -------
    ndarray, shape (N, 3)
        Cap points; ``N dx^3 ~ pi H^2 (3R - H) / 3`` for ``R >> dx``.
    """
    dx = _check_dx(dx)
    b = _as_vec3(base_center, "base_center")
    radius, height = float(radius), float(height)
    if axis not in (0, 1, 2):
        raise ValueError(f"axis must be 0, 1 or 2, got {axis}")
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction}")
    if not (radius > 0.0 and 0.0 < height <= 2.0 * radius * (1.0 + _EPS)):
        raise ValueError(f"need R > 0 and 0 < H <= 2R, got R={radius}, H={height}")
    zc = height - radius  # sphere centre along the normal, relative to the plane
    # base radius in the plane (largest cross-section when the centre is above the plane)
    rmax = radius if zc > 0.0 else math.sqrt(max(radius**2 - zc**2, 0.0))
    m = math.floor(rmax / dx + _EPS)
    kt = np.arange(-m, m + 1, dtype=np.float64) * dx
    nz = max(math.floor(height / dx - 0.5 + _EPS) + 1, 0)
    zn = (np.arange(nz) + 0.5) * dx
    t1, t2, zz = np.meshgrid(kt, kt, zn, indexing="ij")
    keep = t1**2 + t2**2 + (zz - zc) ** 2 <= radius**2 * (1.0 + _EPS)
    tang = [d for d in range(3) if d != axis]
    pts = np.empty((int(keep.sum()), 3))
    pts[:, tang[0]] = t1[keep]
    pts[:, tang[1]] = t2[keep]
    pts[:, axis] = direction * zz[keep]
    return pts + b


def remove_overlap(
    points: ArrayLike,
    others: ArrayLike,
    min_dist: float,
    boxsize: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Drop the points that lie closer than ``min_dist`` to any of ``others``.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Candidate points (m).
    others : array_like, shape (M, 3)
        Obstacles (m), e.g. wall particles.
    min_dist : float
        Points with nearest-obstacle distance ``< min_dist`` (m) are removed.
    boxsize : array_like, optional
        Periodic box lengths passed to :class:`scipy.spatial.cKDTree` (coordinates must then lie
        in ``[0, boxsize)``; use ``np.inf`` for non-periodic axes).

    Returns
    -------
    ndarray, shape (K, 3)
        The kept points, in their original order.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    obs = np.asarray(others, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0 or len(obs) == 0 or min_dist <= 0.0:
        return pts.copy()
    tree = cKDTree(obs, boxsize=boxsize)
    dist, _ = tree.query(pts, k=1, distance_upper_bound=float(min_dist))
    return pts[dist >= min_dist]
