"""Reporters: output and monitoring hooks called by Simulation.run.

Protocol (all optional except ``after_step``): ``start(sim, t_end, stop_step)``,
``after_step(sim)``, ``finish(sim)``, ``state()``/``restore(dict)`` so a
restarted run continues the output schedule exactly, and ``sync()``, called before
each checkpoint is written: a reporter that rewrites a record every few steps
without fsync (atomic, but not durable against a power cut) makes it durable there,
so that what a checkpoint refers to is on disk with it.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import sys
import time as _time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, _core
from .analysis.front import (
    FRONT_CSV,
    FRONT_META,
    front_depths,
    load_front_csv,
)
from .io.atomic import atomic_write, sync_file, write_json_atomic
from .io.checkpoint import checkpoint_name, save_checkpoint
from .io.vtu import PVDCollection, write_vtu
from .particles import FLUID as _FLUID

log = logging.getLogger(__name__)


class Reporter:
    """Base: fires every `every_steps` steps or every `every_time` seconds of simulated time."""

    def __init__(self, every_time: float | None = None, every_steps: int | None = None) -> None:
        if every_time is not None and not every_time > 0:
            raise ValueError(f"every_time must be > 0 s, got {every_time}")
        if every_steps is not None and every_steps < 1:
            raise ValueError(f"every_steps must be >= 1, got {every_steps}")
        self.every_time = every_time
        self.every_steps = every_steps
        self.index = 0          # number of reports written
        self.next_time = 0.0

    def start(self, sim: Any, t_end: float | None, stop_step: int | None) -> None:
        if self.index == 0 and sim.step == 0:
            self._fire(sim)

    def due(self, sim: Any) -> bool:
        if self.every_steps is not None and sim.step % self.every_steps == 0:
            return True
        return self.every_time is not None and sim.time >= self.next_time * (1 - 1e-9)

    def after_step(self, sim: Any) -> None:
        if self.due(sim):
            self._fire(sim)

    def _fire(self, sim: Any) -> None:
        self.report(sim)
        self.index += 1
        self._schedule_after(sim.time)

    def _schedule_after(self, t: float) -> None:
        """Next report at the first multiple of every_time strictly after t."""
        if self.every_time is not None:
            self.next_time = (math.floor(t / self.every_time * (1 + 1e-9)) + 1) \
                * self.every_time

    def report(self, sim: Any) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def finish(self, sim: Any) -> None:
        pass

    def state(self) -> dict[str, Any]:
        return {"index": self.index, "next_time": self.next_time}

    def restore(self, st: dict[str, Any]) -> None:
        self.index = int(st.get("index", self.index))
        self.next_time = float(st.get("next_time", self.next_time))


class VTKReporter(Reporter):
    """VTU frames of the fluid plus a PVD collection (ParaView: open ``fluid.pvd``).

    Solid particles are written once to ``solid.vtu`` (they never move).  Arrays:
    velocity [m/s], density [kg/m^3], pressure [Pa], phase, id, acceleration [m/s^2].
    """

    def __init__(self, out_dir: str | os.PathLike, every_time: float | None = None,
                 every_steps: int | None = None, prefix: str = "fluid",
                 compression: str | None = None) -> None:
        super().__init__(every_time, every_steps)
        self.out_dir = Path(out_dir)
        self.prefix = prefix
        self.compression = compression

    def start(self, sim: Any, t_end: float | None, stop_step: int | None) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.pvd = PVDCollection(self.out_dir / f"{self.prefix}.pvd")
        self.pvd.truncate_after(sim.time)
        ps = sim.particles
        solid = sim.solid_idx
        if len(solid) and not (self.out_dir / "solid.vtu").exists():
            write_vtu(self.out_dir / "solid.vtu", ps.x[solid],
                      {"phase": ps.phase[solid], "id": ps.id[solid]}, sim.time,
                      self.compression)
        super().start(sim, t_end, stop_step)

    def report(self, sim: Any) -> None:
        ps, i = sim.particles, sim.fluid_idx
        path = self.out_dir / f"{self.prefix}_{self.index:06d}.vtu"
        write_vtu(path, ps.x[i], {
            "velocity": ps.v[i], "density": ps.rho[i], "pressure": ps.p[i],
            "phase": ps.phase[i], "id": ps.id[i], "acceleration": ps.a[i],
        }, sim.time, self.compression)
        self.pvd.add(sim.time, path)


class CheckpointReporter(Reporter):
    """Exact-restart HDF5 checkpoints ``checkpoint_<step>.h5``; keeps the newest `keep`."""

    def __init__(self, out_dir: str | os.PathLike, every_time: float | None = None,
                 every_steps: int | None = None, keep: int = 2, scene_toml: str = "",
                 at_finish: bool = True) -> None:
        super().__init__(every_time, every_steps)
        self.out_dir = Path(out_dir)
        self.keep = keep
        self.scene_toml = scene_toml
        self.at_finish = at_finish
        self.last_step = -1

    def start(self, sim: Any, t_end: float | None, stop_step: int | None) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self.index == 0:  # no checkpoint of the initial state: first one at every_time
            self.index = 1
            self._schedule_after(sim.time)

    def report(self, sim: Any) -> None:
        self.write(sim)

    def write(self, sim: Any) -> Path | None:
        """Write a checkpoint of the present state; None (nothing written) if the state is
        broken (non-finite): the last good checkpoint stays the newest."""
        if not sim.state_is_finite():
            log.error("checkpoint at step %d skipped: the state is not finite (the last "
                      "good checkpoint is kept)", sim.step)
            return None
        self._schedule_after(sim.time)  # the checkpoint stores the schedule after it
        for r in sim.reporters:   # the records the checkpoint refers to, made durable
            sync = getattr(r, "sync", None)
            if sync is not None:
                sync()
        st = sim.get_state()
        st["scene_toml"] = self.scene_toml
        path = self.out_dir / checkpoint_name(sim.step)
        save_checkpoint(path, st)
        self.last_step = sim.step
        olds = sorted(self.out_dir.glob("checkpoint_*.h5"))
        for old in olds[: max(0, len(olds) - self.keep)]:
            old.unlink(missing_ok=True)
        log.info("checkpoint %s (t=%.6g s)", path.name, sim.time)
        return path

    def finish(self, sim: Any) -> None:
        # a run that failed (an exception, a health stop) keeps its last good checkpoint
        if (self.at_finish and sim.step != self.last_step and sim.step > 0
                and getattr(sim, "failed", None) is None):
            self.write(sim)


class SummaryReporter(Reporter):
    """Writes ``summary.json`` at the end of a run (and every `every_steps` steps)."""

    def __init__(self, out_dir: str | os.PathLike, every_steps: int | None = None,
                 extra: dict[str, Any] | None = None) -> None:
        super().__init__(None, every_steps)
        self.out_dir = Path(out_dir)
        self.extra = extra or {}

    def start(self, sim: Any, t_end: float | None, stop_step: int | None) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.steps0, self.wall0 = sim.step, sim.wall_time
        self.t_wall = _time.perf_counter()

    def report(self, sim: Any) -> None:
        self.write(sim)

    def write(self, sim: Any) -> None:
        write_json_atomic(self.out_dir / "summary.json", summary(sim, self.extra))

    def finish(self, sim: Any) -> None:
        self.write(sim)


def summary(sim: Any, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run summary: counts, rates, conservation and the components used."""
    n = len(sim.particles)
    wall = sim.wall_time
    steps = sim.step
    nf = sim.particles.n_fluid
    run_steps = getattr(sim, "last_run_steps", steps)
    run_wall = getattr(sim, "last_run_wall", wall)
    out = {
        "pysph_frac_version": __version__,
        "steps": steps,
        "simulated_time_s": sim.time,
        "dt_s": sim.dt if math.isfinite(sim.dt) else None,
        "wall_time_s": wall,
        "particles": n,
        "fluid_particles": nf,
        "solid_particles": sim.particles.n_solid,
        "particle_steps_per_s": (nf * run_steps / run_wall) if run_wall > 0 else None,
        "pairs_last_step": sim.n_pairs,
        "total_mass_kg": sim.total_mass(),
        "total_momentum_kg_m_s": sim.total_momentum().tolist(),
        "kinetic_energy_J": sim.kinetic_energy(),
        "max_abs_rho_over_rho0_minus_1": sim.max_density_error(),
        "threads": sim.n_threads,
        "openmp": _core.openmp_enabled(),
        "neighbour_list_builds": sim.nlist.n_builds,
        # the failed displacement tests after which the check kept the lists (the
        # outlet asks too, so a step may count twice)
        "neighbour_list_checks_kept": getattr(sim.nlist, "n_kept", 0),
        "components": sim.components(),
        "effects": sim.effects(),
        "failure": getattr(sim, "failed", None),
    }
    health = getattr(sim, "health", None)
    if health is not None:
        out["health"] = health.summary()
    est = getattr(sim, "cost_estimate", None)
    if est is not None:     # the wall time predicted from the first steps, and the actual
        out["estimate"] = est
    if extra:
        out.update(extra)
    return out


class ProgressReporter(Reporter):
    """Progress bar (tqdm on a terminal) or a log line every `log_every_s` wall seconds.

    Shows steps, simulated time, dt and the ETA; also max |rho/rho0 - 1| so a
    blow-up is visible early.
    """

    def __init__(self, log_every_s: float = 10.0, stream: Any = None,
                 bar: bool | None = None) -> None:
        super().__init__(None, 1)
        self.log_every_s = log_every_s
        self.stream = stream or sys.stderr
        self.bar_wanted = bar

    def start(self, sim: Any, t_end: float | None, stop_step: int | None) -> None:
        self.t_end, self.stop_step = t_end, stop_step
        self.t0 = _time.perf_counter()
        self.last_log = self.t0
        self.time0, self.step0 = sim.time, sim.step
        use_bar = self.bar_wanted if self.bar_wanted is not None else self.stream.isatty()
        self.bar = None
        if use_bar:
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                total = t_end if t_end is not None else None
                self.bar = tqdm(total=total, initial=sim.time, file=self.stream,
                                unit="s(sim)", dynamic_ncols=True,
                                bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} s "
                                           "[{elapsed}<{remaining}] {postfix}")

    def _fraction(self, sim: Any) -> float:
        fr = []
        if self.t_end is not None and self.t_end > self.time0:
            fr.append((sim.time - self.time0) / (self.t_end - self.time0))
        if self.stop_step is not None and self.stop_step > self.step0:
            fr.append((sim.step - self.step0) / (self.stop_step - self.step0))
        return max(fr) if fr else 0.0

    def report(self, sim: Any) -> None:
        now = _time.perf_counter()
        if self.bar is not None:
            self.bar.n = min(sim.time, self.bar.total or sim.time)
            if sim.step % 10 == 0:
                self.bar.set_postfix_str(f"step {sim.step} dt {sim.dt:.2e}", refresh=False)
            self.bar.refresh() if now - self.last_log > 0.2 else None
            self.last_log = now if now - self.last_log > 0.2 else self.last_log
            return
        if now - self.last_log >= self.log_every_s:
            self.last_log = now
            f = self._fraction(sim)
            el = now - self.t0
            eta = el * (1 - f) / f if f > 0 else math.nan
            log.info("step %d  t=%.5g s  dt=%.3g s  %5.1f%%  ETA %.0f s  max|rho/rho0-1|=%.3g",
                     sim.step, sim.time, sim.dt, 100 * f, eta, sim.max_density_error())

    def finish(self, sim: Any) -> None:
        if self.bar is not None:
            self.bar.n = sim.time
            self.bar.close()


class FrontTracker(Reporter):
    """Reporter writing the front position of every strip to ``front.csv``.

    Columns ``time_s, depth_0, ..., depth_{n-1}`` (metres, NaN: no fluid in the strip);
    see :func:`pysph_frac.analysis.front.front_depths` for the definition.  Sampling
    follows the :class:`Reporter`
    schedule (`every_time` s of simulated time, or `every_steps`); the first row is the
    state at the start of a fresh run. The whole file is rewritten atomically at each report,
    so a killed run leaves a complete file. ``front.json`` beside it records the geometry.

    Restart: :meth:`state` stores the number of rows written; after :meth:`restore` the next
    :meth:`start` keeps only those rows of the existing file (rows written after the
    checkpoint are dropped) and, if a report was due at the checkpoint's step (the checkpoint
    reporter ran first), writes it from the restored state; so the resumed file is the one
    an uninterrupted run writes. A fresh tracker (nothing restored) starts a new file.

    Parameters
    ----------
    out_dir : path
        Folder of ``front.csv``.
    every_time : float, optional
        Sampling interval [s of simulated time].
    n_sections, width_axis, flow_axis, x0, width, z_inlet, flow_sign, min_depth, max_depth,
    periodic
        As in :func:`front_depths`.
    every_steps : int, optional
        Sampling interval in steps (instead of, or as well as, `every_time`).
    select : callable, optional
        ``select(sim) -> bool mask`` over all particles, ANDed with ``phase == 0`` (fluid),
        to exclude further particles (e.g. those held by the inlet).
    filename : str, default "front.csv"
    """

    state_key = "FrontTracker"

    def __init__(self, out_dir: str | os.PathLike[str], every_time: float | None = None,
                 n_sections: int = 20, width_axis: int = 0, flow_axis: int = 2, *,
                 x0: float = 0.0, width: float, z_inlet: float, flow_sign: int = -1,
                 min_depth: float = 0.0, max_depth: float | None = None,
                 periodic: bool = True, every_steps: int | None = None,
                 select: Callable[[Any], np.ndarray] | None = None,
                 filename: str = FRONT_CSV, min_neighbours: int = 0,
                 radius: float = 0.0) -> None:
        if every_time is None and every_steps is None:
            raise ValueError("FrontTracker: give every_time (s) and/or every_steps")
        super().__init__(every_time, every_steps)
        if flow_sign not in (-1, 1):
            raise ValueError(f"flow_sign must be -1 or +1, got {flow_sign!r}")
        if not width > 0:
            raise ValueError(f"width must be > 0 m, got {width!r}")
        if n_sections < 1:
            raise ValueError(f"n_sections must be >= 1, got {n_sections!r}")
        if len({width_axis, flow_axis}) != 2 or not {width_axis, flow_axis} <= {0, 1, 2}:
            raise ValueError("width_axis and flow_axis must be two different axes in 0..2")
        self.out_dir = Path(out_dir)
        self.path = self.out_dir / filename
        self.n_sections = int(n_sections)
        self.width_axis, self.flow_axis = int(width_axis), int(flow_axis)
        self.x0, self.width, self.z_inlet = float(x0), float(width), float(z_inlet)
        self.flow_sign = int(flow_sign)
        self.min_depth = float(min_depth)
        self.max_depth = None if max_depth is None else float(max_depth)
        self.periodic = bool(periodic)
        if min_neighbours < 0 or (min_neighbours > 0 and not radius > 0):
            raise ValueError(f"FrontTracker: need min_neighbours >= 0 and radius > 0 m, got "
                             f"{min_neighbours}, {radius}")
        self.min_neighbours, self.radius = int(min_neighbours), float(radius)
        self.select = select
        self.rows: list[list[float]] = []
        self._restored_rows: int | None = None

    @property
    def columns(self) -> list[str]:
        """CSV header: ``time_s, depth_0, ..., depth_{n-1}``."""
        return ["time_s"] + [f"depth_{i}" for i in range(self.n_sections)]

    def depths(self, sim: Any) -> np.ndarray:
        """Front depth per strip [m] of the current state of `sim`."""
        ps = sim.particles
        mask = np.asarray(ps.phase) == _FLUID
        if self.select is not None:
            mask &= np.asarray(self.select(sim), dtype=bool)
        return front_depths(np.asarray(ps.x)[mask], n_sections=self.n_sections,
                            width_axis=self.width_axis, flow_axis=self.flow_axis, x0=self.x0,
                            width=self.width, z_inlet=self.z_inlet, flow_sign=self.flow_sign,
                            min_depth=self.min_depth, max_depth=self.max_depth,
                            periodic=self.periodic, min_neighbours=self.min_neighbours,
                            radius=self.radius)

    def start(self, sim: Any, t_end: float | None, stop_step: int | None) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self._restored_rows is not None:
            keep = self._restored_rows
            rows: list[list[float]] = []
            if self.path.exists():
                t, d = load_front_csv(self.path)
                if d.shape[1] == self.n_sections:
                    rows = [[float(ti), *map(float, di)] for ti, di in zip(t, d, strict=True)]
            # rows after the checkpoint's time are dropped as well (belt and braces)
            tol = 1e-12 * max(abs(sim.time), 1e-300)
            self.rows = [r for r in rows[:keep] if r[0] <= sim.time + tol]
            self._restored_rows = None
            self._write()
            write_json_atomic(self.out_dir / FRONT_META, self.meta())
            # A checkpoint written by a reporter placed before this one, at a step where both
            # fire, holds this tracker's state from before its report of that step: report
            # the restored state now, as the uninterrupted run did.
            if self.due(sim) and (not self.rows or self.rows[-1][0] < sim.time):
                self._fire(sim)
            return
        if self.index == 0:
            self.rows = []
        write_json_atomic(self.out_dir / FRONT_META, self.meta())
        super().start(sim, t_end, stop_step)

    def meta(self) -> dict[str, Any]:
        """The geometry of the strips (written to ``front.json``)."""
        return {"n_sections": self.n_sections, "width_axis": self.width_axis,
                "flow_axis": self.flow_axis, "x0_m": self.x0, "width_m": self.width,
                "z_inlet_m": self.z_inlet, "flow_sign": self.flow_sign,
                "min_depth_m": self.min_depth, "max_depth_m": self.max_depth,
                "periodic": self.periodic, "min_neighbours": self.min_neighbours,
                "radius_m": self.radius, "every_time_s": self.every_time,
                "every_steps": self.every_steps, "columns": self.columns}

    def report(self, sim: Any) -> None:
        self.rows.append([float(sim.time), *map(float, self.depths(sim))])
        self._write()

    def sync(self) -> None:
        """fsync the record: it is rewritten at every sample without one (an fsync of
        the file and its folder per sample is a noticeable share of a low-flux
        fracture run, docs/performance.md)."""
        sync_file(self.path)

    def finish(self, sim: Any) -> None:
        self.sync()

    def _write(self) -> None:
        with atomic_write(self.path, "w", durable=False) as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(self.columns)
            for r in self.rows:
                w.writerow([repr(v) for v in r])

    def state(self) -> dict[str, Any]:
        st = super().state()
        st["rows"] = len(self.rows)
        return st

    def restore(self, st: dict[str, Any]) -> None:
        super().restore(st)
        self._restored_rows = int(st.get("rows", self.index))


__all__ = ["Reporter", "VTKReporter", "CheckpointReporter", "SummaryReporter",
           "ProgressReporter", "FrontTracker", "summary"]
