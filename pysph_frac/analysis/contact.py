r"""Contact angle of a sessile drop from its particle cloud (pure NumPy).

:func:`fit_cap_angle` fits a sphere to the *cross-section profile* of the drop.
The cloud is cut into slabs of thickness Δz (default Δx) parallel to the wall.
Each slab k gives a height z_k (mean height of its particles) and a disc radius
r_k from its second moment about its own centroid,

.. math:: r_k^2 = 2\langle|\boldsymbol\rho - \bar{\boldsymbol\rho}|^2\rangle + \Delta z^2/3

(a uniform disc of radius r has ⟨ρ²⟩ = r²/2; Δz²/3 adds the second moment of
each particle's own lattice cell).  A spherical cap of radius R centred at
height z_c has r² + (z − z_c)² = R², i.e. the *linear* relation

.. math:: r_k^2 + z_k^2 = (R^2 - z_c^2) + 2 z_c z_k ,

fitted by least squares (two parameters); then cos θ = (z_w − z_c)/R.

Why this and not a sphere fit to "surface particles" (the earlier detector,
density < 0.9 × median and z > 1.5 h, found no particles once the drop was
thinner than a few h, where no particle has bulk density):

- it uses every particle and needs no surface detection, so a thin drop still
  gives a fit and single stray particles hardly matter;
- the sphere constraint (coefficient of z² fixed) makes it robust on a lattice:
  on synthetic lattice caps (:func:`pysph_frac.geometry.spherical_cap_lattice`,
  1000-4000 cells, θ = 30°-150°, random sub-cell offsets) it returns the
  construction angle within 1.5°, and within 3° when the slabs closer than h to
  the wall are left out (tests/test_calibration.py); a free quadratic fit of
  the slab areas (no constraint) was off by up to 12° on the same caps;
- it does not need the drop's lateral centre (each slab uses its own
  centroid), so lateral drift does not matter; positions must only be
  contiguous across periodic seams (see
  :func:`pysph_frac.calibration.cap_angle`).

Slabs closer than ``exclude`` to the wall can be left out of the fit: there
the fluid is layered by the wall and the profile need not be a sphere (the
contact-line region).  The angle is that of the sphere through the cap above,
continued to the wall plane, i.e. the apparent (macroscopic) contact angle.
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
    rms_rel: float         #: rms residual of the slab radii relative to R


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
