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


def slab_areas(x: np.ndarray, wall_z: float, dz: float, axis: int = 2,
               area_per_particle: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Slab centres z_k = wall_z + (k + 1/2) dz and areas N_k × area_per_particle.

    With ``area_per_particle`` = v/dz (v the volume per particle) the areas are in
    m²; the angle fit does not need it.
    """
    z = np.asarray(x, dtype=float)[:, axis] - wall_z
    z = z[z >= 0.0]
    if len(z) == 0:
        return np.zeros(0), np.zeros(0)
    nb = int(math.floor(z.max() / dz)) + 1
    counts = np.bincount(np.floor(z / dz).astype(np.int64), minlength=nb)[:nb]
    zc = wall_z + (np.arange(nb) + 0.5) * dz
    return zc, counts.astype(float) * area_per_particle


def fit_cap_angle(x: np.ndarray, wall_z: float, dx: float, exclude: float = 0.0,
                  axis: int = 2, dz: float | None = None, min_slabs: int = 4) -> CapFit:
    """Contact angle [deg] of a sessile drop on the plane ``x[:, axis] = wall_z``.

    Parameters
    ----------
    x : (N, 3) fluid positions [m] of one drop (lying on the + side of the plane).
    wall_z : the wall interface plane [m].
    dx : particle spacing [m]; the slab thickness is ``dz`` (default dx).
    exclude : slabs whose centre is closer than this to the wall are not fitted [m].
    min_slabs : at least this many slabs must remain (3 parameters are fitted).

    Raises ValueError when the drop is too thin for the fit (fewer than
    ``min_slabs`` slabs beyond ``exclude``) or the profile is not cap-like.
    """
    dz = dx if dz is None else dz
    zc, area = slab_areas(x, wall_z, dz, axis)
    use = (zc - wall_z) >= exclude
    # the top of the cloud: drop trailing empty slabs (stray particles) above the
    # first empty slab
    if np.any(area == 0):
        first_empty = int(np.argmax(area == 0))
        use[first_empty:] = False
    n = int(use.sum())
    if n < min_slabs:
        raise ValueError(f"drop too thin for a cap fit: {n} slabs of {dz:.3g} m above "
                         f"{exclude:.3g} m from the wall (need {min_slabs})")
    z, a = zc[use], area[use]
    a2, a1, a0 = np.polyfit(z, a, 2)
    if not a2 < 0:
        raise ValueError("cross-section profile is not cap-like (A(z) not concave)")
    z_center = -a1 / (2.0 * a2)
    r2 = z_center**2 - a0 / a2
    if r2 <= 0:
        raise ValueError("cap fit failed (R^2 <= 0)")
    R = math.sqrt(r2)
    cos_t = float(np.clip((wall_z - z_center) / R, -1.0, 1.0))
    resid = a - np.polyval([a2, a1, a0], z)
    rms = float(np.sqrt(np.mean(resid**2)) / max(a.max(), 1e-300))
    height = z_center + R - wall_z
    base = math.sqrt(max(R**2 - (wall_z - z_center) ** 2, 0.0))
    return CapFit(math.degrees(math.acos(cos_t)), R, float(z_center), float(height),
                  base, n, rms)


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
