r"""Contact angle of a sessile drop from its particle cloud (pure NumPy).

Primary estimator, :func:`fit_cap_angle`: the *cross-section profile* fit.  A
spherical cap of sphere radius R and centre height z_c above the wall has the
horizontal cross-section area

.. math:: A(z) = \pi\,[R^2 - (z - z_c)^2],

a parabola in z.  The particle cloud is cut into slabs of thickness Δz (default
Δx) parallel to the wall, the area of each slab is its particle count (the
volume per particle cancels, see below), and a quadratic
:math:`A(z) = a_0 + a_1 z + a_2 z^2` is fitted by least squares.  Then

.. math:: z_c = -\frac{a_1}{2a_2},\qquad R^2 = z_c^2 - \frac{a_0}{a_2},\qquad
          \cos\theta = \frac{z_w - z_c}{R}.

Why this and not a fit to "surface particles":

- it uses every particle, so it needs no surface detection (the old detector,
  density < 0.9 × median, fails when the drop is thin compared with h, where no
  particle has bulk density) and it is insensitive to single stray particles;
- z_c and R are invariant to a common factor on all areas, so neither the
  particle volume nor the bulk compression of the drop enters;
- on a lattice the count of a layer is the Gauss-circle count of its disc, an
  unbiased estimate of the disc area; the "surface is dx/2 beyond the last
  particle" correction is built in;
- it does not need the lateral centre, so lateral drift and periodic wrapping do
  not matter (only the lateral period must exceed the drop).

Slabs closer than ``exclude`` to the wall are left out of the fit: there the
fluid is layered by the wall and the profile is not a sphere (contact-line
region).  The angle is that of the sphere through the cap above, continued to
the wall plane, i.e. the apparent (macroscopic) static contact angle.

A second, independent estimator, :func:`cap_angle_height_base`, uses
tan(θ/2) = H/a with the cap height H and the volume (exact for a spherical cap);
it serves as a cross-check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class CapFit:
    """Result of :func:`fit_cap_angle` (lengths in m, angle in degrees)."""

    theta_deg: float
    radius: float          #: sphere radius R
    z_center: float        #: sphere centre height (absolute coordinate)
    height: float          #: apex height above the wall, z_c + R - z_w
    base_radius: float     #: contact radius a at the wall plane
    n_slabs: int           #: slabs used in the fit
    rms_rel: float         #: rms residual of A(z) relative to the largest slab area


def slab_radii(x: np.ndarray, wall_z: float, dz: float, axis: int = 2,
               min_count: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-slab (z_k, r_k, N_k): slab k is ``wall_z + [k, k+1) dz``.

    z_k is the mean height of the slab's particles, r_k the radius of the uniform
    disc with the slab's second moment about its own centroid,
    r_k² = 2⟨|ρ - ρ̄|²⟩ + dz²/3 (the dz²/3 is the second moment of each particle's
    own lattice cell, so a lattice disc gives the disc radius of its cells).
    Slabs with fewer than ``min_count`` particles are dropped, and so is
    everything above the first such slab (stray particles above the apex).
    """
    xa = np.asarray(x, dtype=float)
    z = xa[:, axis] - wall_z
    keep = z >= 0.0
    xa, z = xa[keep], z[keep]
    tang = [d for d in range(3) if d != axis]
    if len(z) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)
    k = np.floor(z / dz).astype(np.int64)
    zs, rs, ns = [], [], []
    for kk in range(int(k.max()) + 1):
        sel = k == kk
        n = int(sel.sum())
        if n < min_count:
            break
        p = xa[sel][:, tang]
        p = p - p.mean(axis=0)
        zs.append(wall_z + float(z[sel].mean()))
        rs.append(math.sqrt(2.0 * float(np.mean(np.einsum("ij,ij->i", p, p))) + dz * dz / 3.0))
        ns.append(n)
    return np.asarray(zs), np.asarray(rs), np.asarray(ns, dtype=np.int64)


def fit_cap_angle(x: np.ndarray, wall_z: float, dx: float, exclude: float = 0.0,
                  axis: int = 2, dz: float | None = None, min_slabs: int = 3) -> CapFit:
    """Contact angle [deg] of a sessile drop on the plane ``x[:, axis] = wall_z``.

    Each slab of thickness ``dz`` (default dx) parallel to the wall gives a disc
    radius r_k (:func:`slab_radii`); the sphere r² + (z − z_c)² = R² is fitted
    to the points (z_k, r_k) as the linear relation r_k² + z_k² = (R² − z_c²) +
    2 z_c z_k (least squares, two parameters), and cos θ = (z_w − z_c)/R.

    Parameters
    ----------
    x : (N, 3) fluid positions [m] of one drop (on the + side of the plane).
    wall_z : the wall interface plane [m].
    dx : particle spacing [m].
    exclude : slabs whose lower edge is closer than this to the wall are not
        fitted [m] (the layered contact-line region).
    min_slabs : at least this many slabs must remain.

    Raises ValueError when the drop is too thin for the fit.
    """
    dz = dx if dz is None else dz
    z, r, n = slab_radii(x, wall_z, dz, axis)
    lower = wall_z + np.floor((z - wall_z) / dz) * dz
    use = (lower - wall_z) >= exclude - 1e-12 * dz
    if int(use.sum()) < min_slabs:
        raise ValueError(f"drop too thin for a cap fit: {int(use.sum())} slabs of {dz:.3g} m "
                         f"beyond {exclude:.3g} m from the wall (need {min_slabs})")
    zz, rr = z[use] - wall_z, r[use]
    b1, b0 = np.polyfit(zz, rr**2 + zz**2, 1)
    zc = 0.5 * b1
    r2 = b0 + zc * zc
    if r2 <= 0:
        raise ValueError("cap fit failed (R^2 <= 0)")
    R = math.sqrt(r2)
    cos_t = float(np.clip(-zc / R, -1.0, 1.0))
    resid = np.sqrt(np.maximum(R * R - (zz - zc) ** 2, 0.0)) - rr
    return CapFit(math.degrees(math.acos(cos_t)), R, float(wall_z + zc), float(zc + R),
                  math.sqrt(max(R * R - zc * zc, 0.0)), int(use.sum()),
                  float(np.sqrt(np.mean(resid**2)) / R))


def cap_angle_height_base(x: np.ndarray, wall_z: float, dx: float, volume: float,
                          axis: int = 2, top_fraction: float = 0.0) -> float:
    r"""Contact angle [deg] from the cap height and the drop volume.

    H is the mean position of the highest particles plus dx/2 (the surface lies
    half a spacing beyond the last particle layer); the number averaged is about
    the count of the top lattice layer (the ``top_fraction`` of all particles,
    default: N^(1/3)).  The base radius a follows from V = πH(3a² + H²)/6 and
    θ = 2 arctan(H/a).  Sensitive to the wall position and to particles lifted off
    the apex; a cross-check only.
    """
    z = np.sort(np.asarray(x, dtype=float)[:, axis] - wall_z)[::-1]
    k = max(1, int(round(top_fraction * len(z))) if top_fraction > 0 else
            int(round(len(z) ** (1.0 / 3.0))))
    H = float(z[:k].mean()) + 0.5 * dx
    a2 = (6.0 * volume / (math.pi * H) - H * H) / 3.0
    if a2 <= 0:
        return 180.0
    return math.degrees(2.0 * math.atan(H / math.sqrt(a2)))
