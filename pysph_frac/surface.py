"""Where the free surface is: which fluid particles have a cut kernel support.

Summation density (Eq 6) is low both where the liquid is stretched and where a
particle's support is cut by a free surface, and no single sum over the neighbours
tells the two apart.  The free surface is therefore found geometrically, from the
neighbour counts within h (fluid and solid together, so that a wall completes a
support): a fluid particle is *at the surface* when it has fewer than ``threshold`` ×
the lattice count of neighbours within h.  On the Δx lattice at N = 90 a particle on a
flat free surface has 0.59 of it, one 0.3 h deep 0.75, one 0.5 h deep 0.87, and one
0.9 h deep all of it.  Used by the weak-compressibility monitor
(:func:`pysph_frac.liquid.compressibility`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import _core

#: default fraction of the lattice count below which a particle is at the surface
SURFACE_THRESHOLD = 0.8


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
