"""Verlet neighbour lists (cell-linked list + skin) over the compiled search.

Only the rows the scene needs are built:
- every fluid particle gets a full row (fluid and solid neighbours) within h + skin;
- a solid particle gets a row (fluid neighbours only) only when some fluid
  particle is within h + skin of it ("active" solids).  These rows are the
  transpose of the fluid rows (no second search).  Solids far from any fluid
  cost nothing beyond one counting-sort pass.
The solid-solid part of a fixed solid's density never changes and is summed once.

A failed displacement test does not force a build when the rows of the few
particles that moved more than skin/2 still hold every particle within h (checked
in the build's cells); the others' pairs are safe by the test itself.

The density and momentum loops run over a *half* list derived from the fluid rows
(`HalfList`: each fluid-fluid pair once, grouped in slabs along z so that threads
never write the same particle); the wall loops use the full rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _core
from .domain import Domain
from .particles import FLUID, SOLID, ParticleSet


@dataclass
class NeighbourList:
    offsets: np.ndarray   # int64 (nq+1)
    nbrs: np.ndarray      # int32
    query: np.ndarray     # int32 particle index of each row

    @property
    def n_pairs(self) -> int:
        return int(self.offsets[-1])


@dataclass
class HalfList:
    """The fluid rows with each fluid-fluid pair once (`_core.half_rows`).

    Row q keeps the solid neighbours of query[q] and its fluid neighbours j > i.
    ``slab`` is each particle's slab (bands of cell planes along z, at least one
    cutoff thick, 1 or an even number of them), ``slab_rows`` the row range of
    each slab; ``wrap_k``/``wrap_q`` the entries that cross a periodic z boundary.
    """
    offsets: np.ndarray    # int64 (nq+1)
    nbrs: np.ndarray       # int32
    slab: np.ndarray       # int32 per particle
    slab_rows: np.ndarray  # int64 (nslab+1)
    wrap_k: np.ndarray     # int64
    wrap_q: np.ndarray     # int64

    @property
    def n_slabs(self) -> int:
        return len(self.slab_rows) - 1

    def args(self) -> tuple:
        """The arguments the compiled half-list loops take after the query."""
        return (self.offsets, self.nbrs, self.slab, self.slab_rows, self.wrap_k, self.wrap_q)


def z_slabs(cz: np.ndarray, nz: int) -> tuple[np.ndarray, int]:
    """Slab of each cell-plane index cz along z, and the number of slabs.

    Slabs are bands of at least `cell_reach` planes (at least one cutoff thick), 1 or
    an even number of them; from 8 slabs on a multiple of 4, with sizes that alternate
    within one plane, so that each colour's slabs are equally thick and share out
    evenly over 2 or 4 threads.  The slabs depend on the geometry only, never on the
    thread count.
    """
    reach = _core.cell_reach()
    nslab = max(1, nz // reach)
    if nslab >= 8:
        nslab -= nslab % 4
    elif nslab > 1:
        nslab -= nslab % 2
    start = (np.arange(nslab + 1) * nz) // nslab
    slab = np.searchsorted(start, cz, side="right") - 1
    return np.clip(slab, 0, nslab - 1).astype(np.int32), nslab


class VerletNeighbours:
    """Rebuilds the lists when the two largest fluid displacements sum to more than skin,
    unless only a few particles moved more than skin/2 and their rows still hold every
    particle within h (``keep_checked``).

    Parameters
    ----------
    h : kernel support [m]; skin : extra search radius [m] (default 0.15 h);
    sort : keep particles in cell order for memory locality.
    half : also build the half list (`HalfList`; needs sort).
    keep_checked : when the displacement test fails, look at the particles that moved
        more than skin/2 (at most ``max_checked``): every pair of two others is safe
        (each moved at most skin/2), so if each of their rows still holds every
        particle now within h, the lists are kept (`_core.rows_hold_all_within`).  A
        bounce-back's jump or a few fast drops then no longer force a build.
    max_checked : the most particles checked so (more: rebuild).
    """

    def __init__(self, h: float, skin: float | None = None, sort: bool = True,
                 half: bool = True, keep_checked: bool = True,
                 max_checked: int = 256) -> None:
        self.h = float(h)
        self.skin = 0.15 * self.h if skin is None else float(skin)
        if self.skin < 0:
            raise ValueError("skin must be >= 0")
        self.cutoff = self.h + self.skin
        self.sort = sort
        if half and not sort:
            raise ValueError("the half list needs the cell-order sort (sort=True)")
        self.half_enabled = half
        self.half: HalfList | None = None
        self.x_build: np.ndarray | None = None
        self.n_builds = 0
        self.fluid: NeighbourList | None = None
        self.solid: NeighbourList | None = None
        self.solid_base: np.ndarray | None = None  # solid-solid density part per active row
        self._near_wall: NeighbourList | None = None
        self._has_solid_nbr: np.ndarray | None = None
        self.keep_checked = bool(keep_checked)
        self.max_checked = int(max_checked)
        self._grid: tuple | None = None   # the last build's cells (coord, start, lst, ...)
        #: steps whose displacement test failed and whose lists were kept, checked
        self.n_kept = 0

    @property
    def valid(self) -> bool:
        """Whether the lists index the present particles (False after an insertion or a
        removal, until the next step rebuilds them)."""
        return self.x_build is not None

    def needs_rebuild(self, ps: ParticleSet, fluid_idx: np.ndarray, domain: Domain) -> bool:
        if self.x_build is None or self.x_build.shape != ps.x.shape:
            return True
        if len(fluid_idx) == 0:
            return False
        d1, d2 = _core.two_largest_displacements(ps.x, self.x_build, fluid_idx, domain.cbox)
        if d1 + d2 <= self.skin:
            return False
        if not self.keep_checked or self._grid is None or self.fluid is None:
            return True
        movers = _core.displaced(ps.x, self.x_build, fluid_idx, domain.cbox,
                                 0.5 * self.skin, self.max_checked)
        if movers is None:
            return True
        coord, start, lst, ncell, size = self._grid
        rows = np.searchsorted(self.fluid.query, movers).astype(np.int64)
        if _core.rows_hold_all_within(ps.x, movers, rows, self.fluid.offsets,
                                      self.fluid.nbrs, coord, start, lst, ncell,
                                      domain.lo, size, domain.cbox, self.h):
            self.n_kept += 1
            return False
        return True

    def build(self, ps: ParticleSet, domain: Domain, kernel: _core.CKernel, n_threads: int,
              x_build: np.ndarray | None = None) -> bool:
        """(Re)build every list from positions `x_build` (default: current positions).

        Particles are first put in cell order (a stable counting sort), so that the
        neighbours of a particle sit close together in memory.  Returns True when
        that reordered the particle arrays (indices held elsewhere are then stale).
        Rebuilding from the same positions again is a no-op reorder, which keeps a
        restart from ``x_build`` exact.
        """
        x = np.ascontiguousarray(ps.x if x_build is None else x_build)
        domain.check_cutoff(self.cutoff)
        ncell, size = _core.cell_grid(domain.lo, domain.hi, domain.periodic, self.cutoff)
        coord, start, lst = _core.bin_particles(x, domain.lo, ncell, size)
        reordered = self.sort and not np.array_equal(lst, np.arange(len(lst), dtype=np.int32))
        if reordered:
            ps.permute(lst)
            x = np.ascontiguousarray(x[lst])
            coord = np.ascontiguousarray(coord[lst])
            lst = np.arange(len(lst), dtype=np.int32)
        fluid_idx = np.flatnonzero(ps.phase == FLUID).astype(np.int32)
        offs, nb = _core.query_neighbours(x, fluid_idx, coord, start, lst, ncell, domain.cbox,
                                          self.cutoff, ps.phase, -1, n_threads)
        self.fluid = NeighbourList(offs, nb, fluid_idx)
        self.half = None
        if self.half_enabled:
            slab, nslab = z_slabs(coord[:, 2], int(ncell[2]))
            hoffs, hnb, slab_rows, wrap_k, wrap_q = _core.half_rows(
                offs, nb, fluid_idx, ps.phase, slab, nslab, n_threads)
            self.half = HalfList(hoffs, hnb, slab, slab_rows, wrap_k, wrap_q)
        has_solid = bool(np.any(ps.phase == SOLID))
        self._has_solid_nbr = None
        if has_solid:
            # the solid rows (fluid neighbours only) are the transpose of the fluid rows
            active, so, sn, self._has_solid_nbr = _core.transpose_rows(
                offs, nb, fluid_idx, ps.phase, SOLID)
            self.solid = NeighbourList(so, sn, active)
            self.solid_base = self._solid_solid_density(ps, domain, kernel, active, x, coord,
                                                        start, lst, ncell, n_threads)
        else:
            self.solid = NeighbourList(np.zeros(1, np.int64), np.zeros(0, np.int32),
                                       np.zeros(0, np.int32))
            self.solid_base = np.zeros(0)
        self._near_wall = None
        self._grid = (coord, start, lst, ncell, np.ascontiguousarray(size, dtype=float))
        self.x_build = x.copy()
        self.n_builds += 1
        return reordered

    def _solid_solid_density(self, ps, domain, kernel, active, x, coord, start, lst, ncell,
                             n_threads) -> np.ndarray:
        """Solid-solid part (self included) of the density of each active solid.

        Summed once per solid particle and kept in ``ps.rho_ss``: solids never move.
        """
        need = active[np.isnan(ps.rho_ss[active])]
        if len(need):
            o, n = _core.query_neighbours(x, need, coord, start, lst, ncell, domain.cbox,
                                          self.h, ps.phase, SOLID, n_threads)
            _core.summation_density(x, ps.m, need, o, n, kernel, domain.cbox, ps.rho_ss, None,
                                    True, n_threads)
        return np.ascontiguousarray(ps.rho_ss[active])

    def near_wall_rows(self) -> NeighbourList | None:
        """Sub-list of the fluid rows that have at least one solid neighbour (cached)."""
        if self._near_wall is None and self.fluid is not None:
            fl = self.fluid
            has = self._has_solid_nbr
            sel = np.flatnonzero(has) if has is not None else np.zeros(0, np.int64)
            offs, nbrs, query = _core.select_rows(fl.offsets, fl.nbrs, fl.query, sel)
            self._near_wall = NeighbourList(offs, nbrs, query)
        return self._near_wall

    def invalidate(self) -> None:
        """Force a rebuild (after insertion or removal of particles)."""
        self.x_build = None

