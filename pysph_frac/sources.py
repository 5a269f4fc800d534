"""Particle sources and sinks: constant-flux inlet and outlet (docs/model.md §11).

Sources are called by the Simulation at the end of every step (after the
corrector); they may add or remove particles and then call
``sim.particles_changed()``.  Their schedule state is checkpointed so a restarted
run injects exactly the same particles.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from .particles import FLUID

_log = logging.getLogger(__name__)

FEEDS = ("layers", "random", "parcels")


class ConstantFluxInlet:
    r"""Inject fluid at volumetric flux Q [m^3/s] by inserting lattice layers.

    The inlet cross-section is a fixed set of lattice cells (``cells``: their two
    coordinates across the flow).  A *piston zone* of length ``piston`` [m] below
    the insertion plane moves kinematically at :math:`\mathbf v = -q\,\hat{\mathbf e}`
    along the flow with :math:`q = Q / (n_{cells}\Delta x^2)`, so the mass flux is
    exactly :math:`\rho_0 Q`: after time t, :math:`\lfloor q t/\Delta x\rfloor` layers
    have been inserted, each of :math:`n_{cells}` particles of mass :math:`\rho_0
    \Delta x^3`.  Particles leave the piston zone and are released to the dynamics
    when they cross ``release`` (the fracture top).

    Parameters
    ----------
    Q : volumetric flux [m^3/s].
    cells : (n, 2) positions across the flow of the inlet lattice cells [m].
    cross_axes : the two axes of ``cells``; flow_axis : the third.
    top : coordinate of the first (upper) layer at t = 0 [m]; release : [m].
    flow_sign : -1 if the flow goes towards decreasing coordinate.
    dx : lattice spacing [m]; mass : particle mass [kg].
    jitter : random displacement of inserted particles across the flow, as a
        fraction of dx (uniform in [-jitter, jitter] dx per coordinate).  A perfect
        lattice fed into a periodic fracture is exactly translation-invariant, so
        no instability could ever pick a wavelength; the jitter is the seed noise.
        It is drawn from a generator keyed by (seed, layer index): a restarted run
        inserts identical particles without storing generator state.
    seed : seed of the jitter (and of the places chosen by the "random" and "parcels"
        feeds).
    feed : "layers" (default) inserts a whole lattice layer of all cells every dx/q.
        "random" inserts single particles at randomly chosen free cells of the insertion
        plane (no fluid particle within 0.9 dx there), as soon as the injected volume
        falls behind Q t by a particle: the feed is then continuous in time and
        uncorrelated across the width (at low flux a layer feed releases full-width
        lattice sheets, docs/fracture_study.md).  If no cell is free the insertion waits,
        and catches up when cells free.  "parcels" inserts resolved blocks instead of
        single particles: ``parcel`` consecutive columns of cells across the width (the
        first cross axis, periodic; a column is every cell at one position along it, so
        the block spans the aperture) by ``parcel`` layers along the flow, at a randomly
        chosen free place, whenever the injected volume falls a parcel behind Q t.  A
        single SPH particle has no cohesion and no contact line and falls freely, so a
        random single-particle feed at low flux produces noise, not drops; a parcel of
        a kernel size is a drop (slug) bridging both walls, the way a dripping line
        source feeds a fracture.
    parcel : edge of a parcel in lattice cells (``feed = "parcels"`` only), >= 1.
    fill_gaps : ``feed = "parcels"``: when a parcel's volume is still owed after the
        due parcels are placed (no whole parcel fits, or, on rough walls, the one drawn
        holds more cells than is owed), fill every free run of columns narrower than a
        parcel with a block of its width (``parcel`` layers deep, unrelaxed: it lies between fluid).
        Parcels dropped at random places cover only about three quarters of a line
        (random sequential packing), so a flux that fills the inlet would otherwise
        enter with gaps of 1 to ``parcel`` - 1 columns, voids smaller than the kernel
        support that a tension-free liquid keeps (docs/liquid.md).  On smooth walls a
        low flux never fills the inlet, and nothing changes (measured at 1e-5 m^3/s).
    relax : insert relaxed parcels (``feed = "parcels"``; default False here, True in
        scenes).  A lattice block has a cut support on every face, so the EOS puts its
        surface under a tension of order rho0 c^2/gamma and the released block snaps
        at speeds of about 0.3 c.  With ``relax`` the first insertion relaxes one parcel
        between flat walls of the aperture, without gravity, under a heavy viscosity
        (:func:`relaxed_parcel_shift`), and every parcel is then inserted as the lattice
        block plus that displacement field.  It is recomputed, identically, after a
        restart.
    hold : depth below the insertion plane [m] in which ``mode = "push"`` holds every
        particle at the inlet velocity, not only the slow ones (default 0).  The
        insertion plane is a free surface of freshly inserted lattice layers, whose
        summation density is low (about 0.66 rho0 at N = 90), so the EOS puts them
        under a tension of the order of rho0 c^2/gamma; left free, the top layers snap
        onto the column below at ~1500 m/s^2 and send the start-up's fastest particles
        (1.4-2.6 m/s at c = 2.5 m/s) down the fracture.  A held layer of one kernel
        support (the scene's default for the "layers" feed) keeps the free fluid below
        out of the insertion plane's reach.  The "random" and "parcels" feeds insert
        particles and blocks that must fall free of the plane, and default to 0.
    prefill : fill the piston zone with lattice layers at t = 0 (default True); False
        starts with an empty inlet, so that all the fluid in the fracture was injected.
    mode : "push" (default) holds a piston-zone particle at the inlet velocity only
        while it moves slower than q along the flow: the inlet pushes but never
        pulls, like a supply at atmospheric pressure, so fluid below may fall
        faster than q and desaturate.  Within ``hold`` of the insertion plane every
        particle is held, fast or slow (see ``hold``).  "piston": the zone moves rigidly at q; a
        saturated column then hangs from it under tension (the EOS and the
        cohesion sustain it) and cannot move faster than q.
    """

    state_key = "inlet"

    def __init__(self, Q: float, cells: np.ndarray, cross_axes: tuple[int, int],
                 flow_axis: int, top: float, release: float, dx: float, mass: float,
                 flow_sign: int = -1, rho0: float = 1000.0, jitter: float = 0.1,
                 seed: int = 0, mode: str = "push", feed: str = "layers",
                 prefill: bool = True, parcel: int = 4, hold: float = 0.0,
                 relax: bool = False, fill_gaps: bool = False) -> None:
        if not Q > 0:
            raise ValueError(f"injection.Q: must be > 0 m^3/s, got {Q}")
        self.Q = float(Q)
        self.cells = np.asarray(cells, dtype=float).reshape(-1, 2)
        if len(self.cells) == 0:
            raise ValueError("inlet has no lattice cells")
        self.cross_axes = cross_axes
        self.flow_axis = flow_axis
        self.top = float(top)
        self.release = float(release)
        self.dx = float(dx)
        self.mass = float(mass)
        self.flow_sign = int(flow_sign)
        self.rho0 = rho0
        self.q_cells = self.Q / (len(self.cells) * self.dx**2)  # piston speed [m/s]
        if not 0.0 <= jitter < 0.5:
            raise ValueError(f"injection.jitter: must be in [0, 0.5) dx, got {jitter}")
        self.jitter = float(jitter)
        self.seed = int(seed)
        if mode not in ("push", "piston"):
            raise ValueError(f"injection.mode: must be 'push' or 'piston', got {mode!r}")
        self.mode = mode
        if feed not in FEEDS:
            raise ValueError(f"injection.feed: must be one of {FEEDS}, got {feed!r}")
        self.feed = feed
        self.prefill = bool(prefill)
        if not (math.isfinite(hold) and hold >= 0):
            raise ValueError(f"injection.hold: must be a finite depth >= 0 m, got {hold}")
        self.hold = float(hold)
        self.relax = bool(relax)
        self.fill_gaps = bool(fill_gaps)
        self._shift: np.ndarray | None = None   # (parcel, aperture cells, parcel, 3) [m]
        # columns: the cells grouped by their coordinate along the first cross axis,
        # in increasing order (periodic neighbours wrap around)
        xs, self._col_of = np.unique(np.round(self.cells[:, 0] / self.dx, 6),
                                     return_inverse=True)
        self.n_columns = len(xs)
        self.parcel = int(parcel)
        if feed == "parcels" and not 1 <= self.parcel <= self.n_columns:
            raise ValueError(f"injection.parcel: must be in [1, {self.n_columns}] cells (the "
                             f"inlet's columns across the width), got {parcel}")
        if feed == "parcels" and (self.parcel - 1) * self.dx > abs(self.top - self.release):
            raise ValueError(f"injection.parcel: {parcel} layers do not fit in the inlet zone "
                             f"of {abs(self.top - self.release):.3g} m (raise fracture.buffer "
                             f"or injection.piston, or lower parcel)")
        counts = np.bincount(self._col_of, minlength=self.n_columns)
        self._min_parcel = self.parcel * min(  # cells of the smallest parcel
            int(np.roll(counts, -s)[:self.parcel].sum()) for s in range(self.n_columns)) \
            if self.parcel <= self.n_columns else 0
        self.n_layers = 0          # layers inserted so far (beyond the initial piston)
        self.n_inserted = 0        # particles inserted so far by the "random"/"parcels" feed
        self.n_gap_filled = 0      # of those, inserted to fill gaps (``fill_gaps``)
        self._told_full = False    # the full-inlet notice is logged once per run

    @property
    def velocity(self) -> np.ndarray:
        v = np.zeros(3)
        v[self.flow_axis] = self.flow_sign * self.q_cells
        return v

    def initial_particles(self) -> np.ndarray:
        """Lattice layers filling the piston zone at t = 0 (top layer at ``top``); none
        without ``prefill``."""
        if not self.prefill:
            return np.empty((0, 3))
        n = int(math.floor(abs(self.top - self.release) / self.dx + 1e-9))
        return np.concatenate([self._layer(self.top + self.flow_sign * k * self.dx, -k)
                               for k in range(max(n, 1))])

    def _layer(self, coord: float, index: int) -> np.ndarray:
        x = np.empty((len(self.cells), 3))
        x[:, self.cross_axes[0]] = self.cells[:, 0]
        x[:, self.cross_axes[1]] = self.cells[:, 1]
        x[:, self.flow_axis] = coord
        if self.jitter > 0:
            rng = np.random.default_rng([self.seed, index + 2**31])
            x[:, list(self.cross_axes)] += rng.uniform(-self.jitter, self.jitter,
                                                       (len(x), 2)) * self.dx
        return x

    def injected_volume(self) -> float:
        """Volume inserted after t = 0 [m^3] (lattice cells x dx^3)."""
        if self.feed != "layers":
            return self.n_inserted * self.dx**3
        return self.n_layers * len(self.cells) * self.dx**3

    @property
    def added_mass(self) -> float:
        """Mass inserted after t = 0 [kg] (the health monitor's mass account)."""
        n = self.n_inserted if self.feed != "layers" else self.n_layers * len(self.cells)
        return n * self.mass

    def _piston_idx(self, sim: Any) -> np.ndarray:
        """The fluid particles not yet past the release plane (fluid only: the cost
        does not grow with the dry walls)."""
        f = sim.fluid_idx
        z = sim.particles.x[f, self.flow_axis]
        return f[(z - self.release) * self.flow_sign < 0]

    def in_piston(self, sim: Any) -> np.ndarray:
        """Mask of the fluid particles not yet past the release plane."""
        mask = np.zeros(len(sim.particles), dtype=bool)
        mask[self._piston_idx(sim)] = True
        return mask

    def apply(self, sim: Any) -> None:
        ps = sim.particles
        pis = self._piston_idx(sim)
        v = self.velocity
        if self.mode == "push":
            # a pushing (not pulling) inlet: only particles slower than q along the
            # flow are held at the inlet velocity; faster ones move freely
            along = ps.v[pis, self.flow_axis] * self.flow_sign
            depth = (ps.x[pis, self.flow_axis] - self.top) * self.flow_sign
            pis = pis[(along < self.q_cells) | (depth < self.hold)]
        ps.v[pis] = v
        ps.vest[pis] = v
        ps.a[pis] = 0.0
        if self.feed == "random":
            self._insert_random(sim, v)
            return
        if self.feed == "parcels":
            self._insert_parcels(sim, v)
            return
        due = int(math.floor(self.q_cells * sim.time / self.dx + 1e-9))
        if due > self.n_layers:
            new = []
            for k in range(self.n_layers + 1, due + 1):
                # layer k entered at t_k = k dx / q; it has since moved q (t - t_k)
                lag = self.q_cells * sim.time - k * self.dx
                new.append(self._layer(self.top + self.flow_sign * lag, k))
            x = np.concatenate(new)
            ps.add(x, self.mass, FLUID, v, self.rho0)
            self.n_layers = due
            sim.particles_changed()

    def _free_cells(self, sim: Any, n_layers: int) -> np.ndarray:
        """(n_layers, n_cells) bool: no fluid particle within 0.9 dx of the cell in layer k
        (k dx below the insertion plane), by the domain's minimum image across periodic
        axes.  Only particles near these layers are checked: few, so a dense check is cheap."""
        ps = sim.particles
        ax = list(self.cross_axes)
        free = np.ones((n_layers, len(self.cells)), dtype=bool)
        f = sim.fluid_idx
        depth = (ps.x[f, self.flow_axis] - self.top) * self.flow_sign  # >= 0 below the plane
        keep = (depth > -self.dx) & (depth < n_layers * self.dx)
        if not keep.any():
            return free
        near, depth = f[keep], depth[keep]
        cell3 = np.zeros((len(self.cells), 3))
        cell3[:, ax] = self.cells
        for k in range(n_layers):
            sel = near[np.abs(depth - k * self.dx) < self.dx]
            if not len(sel):
                continue
            xn = ps.x[sel].copy()
            xn[:, self.flow_axis] = 0.0
            for j0 in range(0, len(xn), 256):
                d = sim.domain.minimum_image(cell3[:, None, :] - xn[None, j0:j0 + 256, :])
                free[k] &= ((d**2).sum(axis=-1) > (0.9 * self.dx) ** 2).all(axis=1)
        return free

    def _insert_random(self, sim: Any, v: np.ndarray) -> None:
        """The "random" feed: single particles at free cells until Q t is matched."""
        due = int(math.floor(self.Q * sim.time / self.dx**3 + 1e-9)) - self.n_inserted
        if due <= 0:
            return
        ax = list(self.cross_axes)
        idx = np.flatnonzero(self._free_cells(sim, 1)[0])
        k = min(due, len(idx))
        if k == 0:
            return
        # keyed by the count so far: a restart draws the same cells
        rng = np.random.default_rng([self.seed, self.n_inserted, 2**30])
        pick = rng.choice(idx, size=k, replace=False)
        x = np.empty((k, 3))
        x[:, ax[0]] = self.cells[pick, 0]
        x[:, ax[1]] = self.cells[pick, 1]
        x[:, self.flow_axis] = self.top
        if self.jitter > 0:
            x[:, ax] += rng.uniform(-self.jitter, self.jitter, (k, 2)) * self.dx
        sim.particles.add(x, self.mass, FLUID, v, self.rho0)
        self.n_inserted += k
        sim.particles_changed()

    def parcel_cells(self, start: int) -> np.ndarray:
        """Indices of the cells in the ``parcel`` columns from column ``start`` (wrapping)."""
        cols = (start + np.arange(self.parcel)) % self.n_columns
        return np.flatnonzero(np.isin(self._col_of, cols))

    def _insert_parcels(self, sim: Any, v: np.ndarray) -> None:
        """The "parcels" feed: blocks of parcel x (aperture) x parcel cells at random free
        places, one whenever the injected volume falls a parcel behind Q t."""
        n = self.parcel
        owed = self.Q * sim.time - self.n_inserted * self.dx**3   # [m^3]
        if owed < self._min_parcel * self.dx**3 * (1 - 1e-9):
            return
        # Each insertion forces a neighbour-list rebuild; parcels are still inserted as
        # soon as they are due.  Waiting for a rebuild that is due anyway saved 20 % of
        # the rebuilds at Q = 8.1e-5 m^3/s, but in an empty fracture no rebuild falls
        # due, and the parcels then came in bunches of a layer's volume (measured).
        free = self._free_cells(sim, n).all(axis=0)
        ax = list(self.cross_axes)
        placed = []
        while True:
            col_free = np.bincount(self._col_of, weights=~free, minlength=self.n_columns) == 0
            starts = np.flatnonzero(np.all([np.roll(col_free, -j) for j in range(n)], axis=0))
            if len(starts) == 0:
                self._tell_full(sim)
                break  # the inlet is full: the volume owed is carried over
            # keyed by the count so far: a restart draws the same places
            rng = np.random.default_rng([self.seed, self.n_inserted, 2**29])
            start_col = int(rng.choice(starts))
            cells = self.parcel_cells(start_col)
            size = n * len(cells)
            if owed < size * self.dx**3 * (1 - 1e-9):
                break
            x = self._block(cells)
            shift = self._parcel_shift(sim, cells, start_col)
            if shift is not None:
                x += shift        # relaxed: the random places are the seed noise
            elif self.jitter > 0:
                x[:, ax] += rng.uniform(-self.jitter, self.jitter, (size, 2)) * self.dx
            placed.append(x)
            self.n_inserted += size
            owed -= size * self.dx**3
            free[cells] = False
        if self.fill_gaps and owed >= self._min_parcel * self.dx**3 * (1 - 1e-9):
            placed += self._fill_gaps(free, owed)
        if placed:
            sim.particles.add(np.concatenate(placed), self.mass, FLUID, v, self.rho0)
            sim.particles_changed()

    def _tell_full(self, sim: Any) -> None:
        if not self._told_full:
            self._told_full = True
            _log.warning(
                "injection: the parcel inlet is full at t = %.4g s (Q = %.3g m^3/s): parcels "
                "dropped into a full inlet leave gaps and seams in the inflow; a flux that "
                "keeps the inlet full is a continuous inflow, which injection.feed = "
                "\"layers\" feeds without them (docs/liquid.md)", sim.time, self.Q)

    def _block(self, cells: np.ndarray) -> np.ndarray:
        """Lattice places of ``parcel`` layers over ``cells``, from the insertion plane."""
        n, ax = self.parcel, list(self.cross_axes)
        x = np.empty((n * len(cells), 3))
        x[:, ax[0]] = np.tile(self.cells[cells, 0], n)
        x[:, ax[1]] = np.tile(self.cells[cells, 1], n)
        x[:, self.flow_axis] = self.top + self.flow_sign * self.dx * np.repeat(
            np.arange(n), len(cells))
        return x

    def _fill_gaps(self, free: np.ndarray, owed: float) -> list[np.ndarray]:
        """Blocks filling the free runs of columns (each narrower than a parcel, since no
        parcel fits), in column order, while the volume owed lasts."""
        n = self.parcel
        col_free = np.bincount(self._col_of, weights=~free, minlength=self.n_columns) == 0
        if col_free.all() or not col_free.any():
            return []
        # runs of free columns, on the periodic line, starting after a blocked column
        first = int(np.flatnonzero(~col_free)[0])
        order = (first + 1 + np.arange(self.n_columns)) % self.n_columns
        runs: list[list[int]] = [[]]
        for c in order:
            if col_free[c]:
                runs[-1].append(int(c))
            elif runs[-1]:
                runs.append([])
        placed = []
        for run in runs:
            if not run:
                continue
            cells = np.flatnonzero(np.isin(self._col_of, run))
            size = n * len(cells)
            if owed < size * self.dx**3 * (1 - 1e-9):
                break
            x = self._block(cells)
            placed.append(x)
            self.n_inserted += size
            self.n_gap_filled += size
            owed -= size * self.dx**3
        return placed

    def _parcel_shift(self, sim: Any, cells: np.ndarray, start: int) -> np.ndarray | None:
        """Displacements [m] of the parcel's particles (ordered as inserted) from their
        lattice places, or None without ``relax`` or where the columns differ in size."""
        if not self.relax:
            return None
        counts = np.bincount(self._col_of[cells], minlength=self.n_columns)
        nb = int(counts[counts > 0].min())
        if np.any(counts[counts > 0] != nb):
            return None
        if self._shift is None or self._shift.shape[2] != nb:   # (layer, column, cell, 3)
            self._shift = relaxed_parcel_shift(sim, self.parcel, nb, self.dx, self.mass,
                                               self.cross_axes, self.flow_axis,
                                               self.flow_sign)
        col = (self._col_of[cells] - start) % self.n_columns          # column rank in the parcel
        yrank = np.empty(len(cells), dtype=int)                         # rank across the aperture
        for c in np.unique(col):
            sel = np.flatnonzero(col == c)
            yrank[sel[np.argsort(self.cells[cells[sel], 1])]] = np.arange(len(sel))
        layer = np.repeat(np.arange(self.parcel), len(cells))
        return self._shift[layer, np.tile(col, self.parcel), np.tile(yrank, self.parcel)]

    def state(self) -> dict[str, Any]:
        return {"n_layers": self.n_layers, "n_inserted": self.n_inserted,
                "n_gap_filled": self.n_gap_filled}

    def restore(self, st: dict[str, Any]) -> None:
        self.n_layers = int(st.get("n_layers", self.n_layers))
        self.n_inserted = int(st.get("n_inserted", self.n_inserted))
        self.n_gap_filled = int(st.get("n_gap_filled", self.n_gap_filled))


def relaxed_parcel_shift(sim: Any, n: int, nb: int, dx: float, mass: float,
                         cross_axes: tuple[int, int],
                         flow_axis: int, flow_sign: int, mu: float = 0.3,
                         t_relax: float = 0.01) -> np.ndarray:
    """Relax one parcel (n columns x nb cells across the aperture x n layers, a lattice
    block of particles of ``mass`` [kg]) between two flat walls nb dx apart, periodic
    along the wall, without gravity,
    with the kernel, EOS, pairwise force and wall of ``sim`` and viscosity ``mu``
    [Pa s] for ``t_relax`` [s].  At 0.3 Pa s a 1.6 mm parcel is overdamped (viscous
    time rho L^2/mu = 9 ms against a capillary period of 7 ms; at 0.05 Pa s it rings and
    is still moving at 0.09 m/s after 30 ms), and after 10 ms it moves at 0.02 m/s.  Returns
    the displacements [m] from the lattice places, shape (n, n, nb, 3), indexed by
    (layer along the flow, column, cell across the aperture), with the parcel's centre
    of mass kept.  Deterministic: the same inputs give the same field."""
    from .domain import Domain
    from .geometry import n_wall_layers, parallel_plates
    from .particles import SOLID, ParticleSet
    from .simulation import Simulation

    h = sim.kernel.h
    layers = n_wall_layers(h, dx)
    cells = n + 3 * int(math.ceil(h / dx)) + 2
    cells += (cells - n) % 2      # the block on the walls' registry, (k + 1/2) dx, as in a fracture
    span = cells * dx
    b = nb * dx
    # local frame: x = first cross axis (columns), y = aperture, z = flow
    solid, _, _ = parallel_plates([0.0, 0.0, 0.0], [span, b, span], dx, b, 1, layers,
                                  center=0.5 * b)
    lay, colm, cell = np.meshgrid(np.arange(n), np.arange(n), np.arange(nb), indexing="ij")
    o = 0.5 * (span - n * dx)
    lattice = np.stack([o + (colm + 0.5) * dx, (cell + 0.5) * dx,
                        0.5 * span + (0.5 * (n - 1) - lay) * dx], axis=-1)
    ps = ParticleSet()
    ps.add(lattice.reshape(-1, 3), mass, FLUID, rho=sim.eos.rho0)
    ps.add(solid, sim.eos.rho0 * dx**3, SOLID, rho=sim.eos.rho0)
    pad = (layers + 1) * dx + h
    dom = Domain([0.0, -pad, 0.0], [span, b + pad, span], [True, False, True])

    def clone(c: Any) -> Any:
        return None if c is None else type(c)(**c.parameters())

    mini = Simulation(ps, dom, clone(sim.kernel), clone(sim.eos), mu=mu, force=clone(sim.force),
                      wall=clone(sim.wall), n_threads=sim.n_threads, dx=dx)
    mini.run(t_end=t_relax)
    f = mini.particles.phase == FLUID
    xr = mini.particles.x[f][np.argsort(mini.particles.id[f])]  # back to the lattice order
    d = mini.domain.minimum_image(xr - lattice.reshape(-1, 3))
    d -= d.mean(axis=0)
    local = d.reshape(n, n, nb, 3)
    out = np.empty_like(local)
    out[..., cross_axes[0]] = local[..., 0]
    out[..., cross_axes[1]] = local[..., 1]
    out[..., flow_axis] = -flow_sign * local[..., 2]  # local layers run towards -z
    return out


class Outlet:
    """Delete fluid particles beyond ``position`` [m] along ``axis`` (flow_sign -1: below it).

    Deleting particles cuts the kernel support of the fluid left behind: its
    summation density drops (to about ρ0/2 at a cut through a drop), and the Tait
    EOS turns that into a tension of order ρ0c²/γ that snaps the remnant back
    at metres per second.  With ``buffer`` [m] > 0 (h in fracture scenes) the
    particles that have crossed the plane stay, as ordinary fluid but with their
    pressure floored at 0, until they are more than ``buffer`` past it: the fluid
    upstream of the plane keeps its full support, and the cut, one buffer further
    on, meets particles that carry no EOS tension.

    A removal renumbers the particles and so forces a neighbour-list rebuild.  With
    ``slack`` [m] > 0 the particles due for removal wait, still moving, until a
    rebuild is due anyway, or until one of them is more than ``slack`` beyond the
    buffer: in a fracture particles reach the outlet every few steps, and removing
    them at once made most of the list builds (measured, docs/performance.md).
    The wait is decided from the positions alone, so a restart repeats it.
    """

    state_key = "outlet"

    def __init__(self, axis: int, position: float, flow_sign: int = -1,
                 slack: float = 0.0, buffer: float = 0.0) -> None:
        if not slack >= 0 or not math.isfinite(slack):
            raise ValueError(f"outlet slack: must be finite and >= 0 m, got {slack}")
        if not buffer >= 0 or not math.isfinite(buffer):
            raise ValueError(f"outlet buffer: must be finite and >= 0 m, got {buffer}")
        self.axis = axis
        self.position = float(position)
        self.flow_sign = int(flow_sign)
        self.slack = float(slack)
        self.buffer = float(buffer)
        self.removed_mass = 0.0
        self.removed = 0

    def _beyond(self, sim: Any) -> tuple[np.ndarray, np.ndarray]:
        """The fluid particles and their distance past the plane [m] (fluid only: the
        cost does not grow with the dry walls)."""
        f = sim.fluid_idx
        return f, (sim.particles.x[f, self.axis] - self.position) * self.flow_sign

    def apply(self, sim: Any) -> None:
        ps = sim.particles
        f, beyond = self._beyond(sim)
        beyond = beyond - self.buffer
        past = beyond > 0
        if not np.any(past):
            return
        if (self.slack > 0 and float(beyond[past].max()) <= self.slack
                and not sim.rebuild_due()):
            return
        out = np.zeros(len(ps), dtype=bool)
        out[f[past]] = True
        self.removed_mass += float(ps.m[out].sum())
        self.removed += int(out.sum())
        ps.remove(out)
        sim.particles_changed()

    def in_buffer(self, sim: Any) -> np.ndarray:
        """Mask of the fluid particles past the plane (outflow, not the fluid studied)."""
        f, beyond = self._beyond(sim)
        mask = np.zeros(len(sim.particles), dtype=bool)
        mask[f[beyond > 0]] = True
        return mask

    def adjust_pressure(self, sim: Any) -> None:
        """Floor the pressure of the particles past the plane at 0 (no EOS tension)."""
        if self.buffer <= 0 or not sim.eos.carries_tension:   # a tension-free EOS floored it
            return
        f, beyond = self._beyond(sim)
        idx = f[beyond > 0]
        if len(idx):
            p = sim.particles.p
            p[idx] = np.maximum(p[idx], 0.0)

    def state(self) -> dict[str, Any]:
        return {"removed_mass": self.removed_mass, "removed": self.removed}

    def restore(self, st: dict[str, Any]) -> None:
        self.removed_mass = float(st.get("removed_mass", 0.0))
        self.removed = int(st.get("removed", 0))
