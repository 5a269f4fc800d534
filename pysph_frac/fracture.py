"""Fracture scenes: smooth or self-affine rough walls, constant-flux inlet, outlet.

Coordinates (docs/model.md §9-11): x across the width d (periodic), y across the
aperture b (normal to the mean wall plane), z along the fracture length L.  The
fracture occupies -L <= z < 0; fluid enters at the top (z = 0) and flows towards
-z.  Above the top, the walls continue over a *buffer* that holds the inlet's
piston zone.  Gravity acts along -z for a vertical fracture; an inclination φ
(from the vertical) tilts it towards -y:  g = g (0, -sin φ, -cos φ).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .domain import Domain
from .geometry.rough import HeightField, diamond_square, spectral_surface
from .geometry.walls import n_wall_layers, rough_fracture_walls
from .hydraulics import critical_flux, saturated_conductivity
from .params import ParameterError
from .sources import ConstantFluxInlet, Outlet


@dataclass
class FractureSpec:
    """Geometry of a fracture (SI units).

    width d [m] (x, periodic), length L [m] (z), aperture b [m] (y), inclination
    φ [deg] from the vertical, roughness "smooth" or "self_affine" with Hurst
    exponent ζ, initial maximum displacement D [m] and seed; generator
    "spectral" or "diamond_square"; wall layers (0: the minimum for full kernel
    support); buffer [m] above the top for the inlet (0: 2 h); tail [m], the walls'
    length below the outlet plane z = -L (None: 0 here; a scene with an outlet makes it
    the outlet's buffer plus slack, so the outflow leaves between walls); overhang [m],
    the walls' length above the buffer, where the inlet inserts its fluid (None: 0 here;
    a scene with the continuity density makes it h).
    """

    width: float
    length: float
    aperture: float
    inclination: float = 0.0
    roughness: str = "smooth"
    hurst: float = 0.75
    rough_D: float = 0.0
    seed: int = 1
    generator: str = "spectral"
    layers: int = 0
    buffer: float = 0.0
    tail: float | None = None
    overhang: float | None = None
    g: float = 9.81

    def gravity(self) -> np.ndarray:
        phi = math.radians(self.inclination)
        return self.g * np.array([0.0, -math.sin(phi), -math.cos(phi)])


def _snap(v: float, dx: float, name: str) -> int:
    n = v / dx
    if abs(n - round(n)) > 1e-6 or round(n) < 1:
        raise ParameterError(f"fracture.{name}: must be a positive multiple of dx = {dx:g} m, "
                             f"got {v:g} m ({n:.4g} dx)")
    return int(round(n))


def height_field(spec: FractureSpec, dx: float, z_span: tuple[float, float]) -> HeightField:
    """Wall-0 surface y = f(x, z) [m]: zero for smooth walls, self-affine otherwise.

    Periodic across the width (period d); along z it spans the fracture plus buffer.
    """
    nx = _snap(spec.width, dx, "width")
    span = z_span[1] - z_span[0]
    if spec.roughness == "smooth" or spec.rough_D == 0.0:
        return HeightField(np.zeros((2, nx)), spec.width / nx, True, False,
                           origin=(0.0, z_span[0]))
    if spec.generator == "spectral":
        nz = int(math.ceil(span / dx)) + 1
        f = spectral_surface((nz, nx), dx, spec.hurst, spec.rough_D, spec.seed)
    else:
        # square 2^n grid over the width, repeated tiles: periodic in x and z
        n = int(math.ceil(math.log2(nx)))
        tiles = int(math.ceil(span / spec.width)) + 1
        f = diamond_square(n, spec.hurst, spec.rough_D, spec.width / 2**n, spec.seed,
                           base_shape=(tiles, 1))
    f.origin = (0.0, z_span[0])
    # flat walls across the inlet buffer (z >= 0), so the piston zone's straight
    # lattice columns never cut into a sloping wall
    iz0 = int(math.floor((0.0 - z_span[0]) / f.spacing))
    if 0 <= iz0 < f.z.shape[0]:
        f.z[iz0:, :] = f.z[iz0, :]
    # both generators tile along the flow; outside z_span the walls (the overhang above
    # the insertion plane, the tail below the outlet) must carry the edge profiles,
    # not the relief of the other end wrapped round
    f.periodic_y = False
    return f


def build_fracture(spec: FractureSpec, dx: float, h: float):
    """Solid wall particles, the wall surface, the domain and the z range.

    The walls go on below z = -L by ``spec.tail`` (None: 0; rounded up to whole dx),
    flat with the surface's profile at -L, so that fluid past an outlet plane there
    still flows between walls.  The surface above -L does not depend on it.  Returns
    (solid (N,3), wall_id (N,), field, domain, z_top): z_top is the buffer's top, where
    an inlet inserts its fluid; the walls go on above it by ``spec.overhang`` (None: 0;
    rounded up to whole dx).
    """
    nx = _snap(spec.width, dx, "width")
    _snap(spec.length, dx, "length")
    _snap(spec.aperture, dx, "aperture")
    layers = spec.layers or n_wall_layers(h, dx)
    buffer = spec.buffer if spec.buffer > 0 else 2.0 * h
    nb = int(math.ceil(buffer / dx))
    buffer = nb * dx
    z_lo, z_hi = -spec.length, buffer
    tail = 0.0 if spec.tail is None else spec.tail
    if not (math.isfinite(tail) and tail >= 0):
        raise ParameterError(f"fracture.tail: must be a finite length >= 0 m, got {tail}")
    z_end = z_lo - math.ceil(tail / dx - 1e-9) * dx
    over = 0.0 if spec.overhang is None else spec.overhang
    if not (math.isfinite(over) and over >= 0):
        raise ParameterError(f"fracture.overhang: must be a finite length >= 0 m, got {over}")
    z_wall = z_hi + math.ceil(over / dx - 1e-9) * dx
    # the field spans [-L, top]: below -L it is evaluated at its edge (a flat tail)
    field = height_field(spec, dx, (z_lo, z_hi))   # flat above z_hi (clamped)
    solid, wall_id = rough_fracture_walls(field, spec.aperture, dx, layers,
                                          ((0.0, nx * dx), (z_end, z_wall)), normal_axis=1)
    y_lo = float(solid[:, 1].min()) - h
    y_hi = float(solid[:, 1].max()) + h
    dom = Domain([0.0, y_lo, z_end - 2.0 * h], [nx * dx, y_hi, z_wall + 2.0 * h],
                 [True, False, False])
    return solid, wall_id, field, dom, z_hi


def inlet_cells(field: HeightField, spec: FractureSpec, dx: float, z: float) -> np.ndarray:
    """(x, y) of the lattice cells between the walls at height z (same lattice as walls)."""
    nx = _snap(spec.width, dx, "width")
    nb = _snap(spec.aperture, dx, "aperture")
    xs = (np.arange(nx) + 0.5) * dx
    f = field(xs, np.full(nx, z))
    # the wall lattice along y is y = (k + 1/2) dx; fluid cells satisfy f <= y < f + b
    k0 = np.ceil(f / dx - 0.5 - 1e-9)
    ys = (k0[:, None] + 0.5 + np.arange(nb)[None, :]) * dx
    return np.column_stack([np.repeat(xs, nb), ys.ravel()])


def make_inlet_outlet(spec: FractureSpec, field: HeightField, Q: float, dx: float, mass: float,
                      z_top: float, rho0: float, jitter: float = 0.1, seed: int = 0,
                      piston: float | None = None, mode: str = "push",
                      outlet_slack: float = 0.0, feed: str = "layers",
                      prefill: bool = True, parcel: int = 4, hold: float = 0.0,
                      relax: bool = False, outlet_buffer: float = 0.0,
                      fill_gaps: bool = False) -> tuple[ConstantFluxInlet, Outlet]:
    """Inlet at the top of the buffer and the outlet at z = -L.

    ``piston`` [m]: length of the kinematic zone below the insertion plane (None:
    the whole buffer, down to the fracture top z = 0; 0: particles are free as soon
    as the next layer is inserted, one dx below).  ``outlet_slack`` and
    ``outlet_buffer`` [m]: see :class:`pysph_frac.sources.Outlet`.  ``feed``,
    ``prefill``, ``parcel``, ``hold``, ``relax``, ``fill_gaps``: see
    :class:`pysph_frac.sources.ConstantFluxInlet`.
    """
    cells = inlet_cells(field, spec, dx, 0.0)
    top = z_top - 0.5 * dx
    release = 0.0 if piston is None else top - max(piston, dx)
    inlet = ConstantFluxInlet(Q, cells, (0, 1), 2, top=top, release=release, dx=dx,
                              mass=mass, flow_sign=-1, rho0=rho0, jitter=jitter, seed=seed,
                              mode=mode, feed=feed, prefill=prefill, parcel=parcel,
                              hold=hold, relax=relax, fill_gaps=fill_gaps)
    return inlet, Outlet(2, -spec.length, flow_sign=-1, slack=outlet_slack,
                         buffer=outlet_buffer)


def beyond_walls(spec: FractureSpec, field: HeightField, z_top: float, depth: float
                 ) -> Callable[[np.ndarray], np.ndarray]:
    """Mask function of the points more than ``depth`` [m] beyond a wall surface (below
    the lower wall y = f(x, z) or above the upper one y = f + b), within the walls'
    length -L <= z <= z_top.  Used by the health monitor: fluid there has gone into or
    through a wall."""
    b, L = spec.aperture, spec.length

    def outside(x: np.ndarray) -> np.ndarray:
        inside_z = (x[:, 2] >= -L) & (x[:, 2] <= z_top)
        if not inside_z.any():
            return np.zeros(len(x), dtype=bool)
        f = np.asarray(field(x[:, 0], x[:, 2]))
        y = x[:, 1]
        return inside_z & ((y < f - depth) | (y > f + b + depth))

    return outside


def hydraulics(spec: FractureSpec, rho: float, mu: float) -> dict[str, float]:
    """K_s = ρ g b²/(12 μ) [m/s] (Eq 23) and Q_crit = K_s cos φ b d [m^3/s] (Eq 22)."""
    return {"K_s": saturated_conductivity(spec.aperture, rho, spec.g, mu),
            "Q_crit": critical_flux(spec.aperture, spec.width, rho, spec.g, mu,
                                    math.radians(spec.inclination))}
