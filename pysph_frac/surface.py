"""Where the free surface is: which fluid particles have a cut kernel support.

Summation density (Eq 6) is low both where the liquid is stretched and where a
particle's support is cut by a free surface, and no single sum over the neighbours
tells the two apart.  The free surface is therefore found geometrically, with the
neighbour counts within h (fluid and solid together, so a wall completes a support):

- a fluid particle is *at the surface* when it has fewer than ``threshold`` × the
  lattice count of neighbours within h (on the Δx lattice a particle on a flat free
  surface has 0.59 of it, one 0.3 h deep 0.75, one 0.5 h deep 0.87);
- its *surface distance* is the distance to the nearest surface particle (0 for a
  surface particle, h when none is within h).

A particle whose surface distance exceeds about 0.8 h lies 1.2 h or more below the
surface: its support is complete, so a low density there is a real dilation.  Used by
the ``tension = "bulk"`` EOS (:class:`pysph_frac.eos.EquationOfState`) and by the
weak-compressibility monitor (:func:`pysph_frac.liquid.compressibility`).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

from . import _core

#: default fraction of the lattice count below which a particle is at the surface
SURFACE_THRESHOLD = 0.8


@lru_cache(maxsize=16)
def lattice_count(h: float, dx: float) -> int:
    """Neighbours within h [m] of a particle of the simple cubic Δx lattice, dx [m]."""
    n = int(math.ceil(h / dx))
    g = np.arange(-n, n + 1) * dx
    r2 = g[:, None, None] ** 2 + g[None, :, None] ** 2 + g[None, None, :] ** 2
    return int(np.sum(r2 < h * h)) - 1


def surface_flags(sim: Any, threshold: float = SURFACE_THRESHOLD) -> np.ndarray:
    """(n_particles,) bool: the fluid particles at a free surface (solids: False)."""
    ps, fl = sim.particles, sim.nlist.fluid
    h = sim.kernel.h
    count = _core.count_within(ps.x, fl.query, fl.offsets, fl.nbrs, sim.domain.cbox, h,
                               None, sim.n_threads)
    flags = np.zeros(len(ps), dtype=bool)
    flags[fl.query] = count < threshold * lattice_count(h, sim.dx)
    return flags


def surface_distance(sim: Any, flags: np.ndarray | None = None,
                     rows: np.ndarray | None = None) -> np.ndarray:
    """Per fluid row (``sim.nlist.fluid.query``, or the rows indexed by ``rows``):
    distance [m] to the nearest surface particle, 0 at the surface, h [m] where none is
    within h."""
    ps, fl = sim.particles, sim.nlist.fluid
    if flags is None:
        flags = surface_flags(sim)
    r = None if rows is None else np.ascontiguousarray(rows, dtype=np.int64)
    return _core.nearest_within(ps.x, fl.query, fl.offsets, fl.nbrs, sim.domain.cbox,
                                sim.kernel.h, flags.view(np.uint8), r, sim.n_threads)


def bulk_weight(distance: np.ndarray, h: float, start: float, full: float) -> np.ndarray:
    """0 within ``start`` h of the surface, 1 beyond ``full`` h, linear between."""
    return np.clip((np.asarray(distance) / h - start) / (full - start), 0.0, 1.0)
