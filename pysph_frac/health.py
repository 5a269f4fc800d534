"""Run health: the conditions under which a run leaves the model's range.

A :class:`HealthMonitor` is part of every :class:`~pysph_frac.simulation.Simulation`
and is asked after every step, before any reporter sees the state, so a broken state
never reaches a VTU frame or a checkpoint.  Each class of condition is logged once
(step, time, value and the scene key to change), counted, and either tolerated
(``"warn"``) or ends the run (``"stop"``: :class:`HealthStop`).

Classes:

- ``nonfinite``: a position, velocity or density of a moving particle is not finite.
- ``mass``: the fluid mass differs from the initial mass plus what the sources added
  minus what they removed (an outlet), by more than ``mass_rtol``.
- ``density``: the largest compression max(ρ/ρ0 − 1) beyond ``max_compression``.  Only
  compression is watched: a cut support at a free surface lowers a particle's summation
  density by up to half whatever the flow does, so a low density proves nothing.
- ``mach``: v_max/c beyond ``max_mach``; the message gives the c the flow needs and the
  cost in steps (the acoustic step limit scales as 1/c).
- ``wall``: a fluid particle inside a wall: its solid number density Σ_solid W above
  ``wall_solid_fraction`` × the bulk number density ρ0/m (one half at the interface,
  one deep inside), or, where the scene knows its walls' geometry (a fracture), a fluid
  particle beyond a wall surface by more than ``wall_depth`` × h.  Checked every
  ``wall_every`` steps.
- ``dt``: the time step fell below ``dt_collapse`` × its first value, a fixed step is
  above the adaptive stability limit, the fastest particle moves more than
  ``max_step_dx`` × dx in a step (it can tunnel through a wall), or the steps still
  needed to reach t_end at the present dt exceed ``max_steps``.

Cost (measured, docs/stability.md): the per-step checks are a few NumPy passes over the
fluid arrays; the wall check is a density pass over the near-wall rows.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from . import _core
from .params import Component, Param

log = logging.getLogger(__name__)

#: condition class -> (what it means, the scene keys that change it)
CLASSES: dict[str, tuple[str, str]] = {
    "nonfinite": ("non-finite position, velocity or density",
                  "integrator.dt / integrator.safety, eos.c"),
    "mass": ("fluid mass not conserved (net of inlets and outlets)",
             "none: this is a defect, please report it"),
    "density": ("compression beyond the weakly compressible range",
                "eos.c (a stiffer EOS), or health.max_compression"),
    "mach": ("Mach number v_max/c above the limit", "eos.c, or health.max_mach"),
    "wall": ("fluid inside or through a wall",
             "eos.c, integrator.dt / integrator.safety, wall.model, particles.dx"),
    "dt": ("time step collapsed, above its stability limit, or too many steps to t_end",
           "integrator.dt, eos.c, run.t_end, or health.max_steps"),
}
ACTIONS = ("warn", "stop", "off")
DEFAULT_ACTIONS = {"nonfinite": "stop", "mass": "stop", "density": "warn", "mach": "warn",
                   "wall": "warn", "dt": "warn"}


class HealthStop(RuntimeError):
    """A condition whose action is "stop" was met; the run ends (CLI exit code 3)."""

    def __init__(self, condition: str, message: str) -> None:
        super().__init__(message)
        self.condition = condition
        self.message = message

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        # rebuilt from its own arguments when unpickled (a sweep worker's error crosses
        # processes; the default rebuilds from the message alone and fails)
        return type(self), (self.condition, self.message)


def _action(name: str) -> Param:
    return Param(name, "", f"on {CLASSES[name][0]}: 'warn', 'stop' or 'off'",
                 default=DEFAULT_ACTIONS[name], kind="str", choices=ACTIONS)


class HealthMonitor(Component):
    """Watches a run every step; see the module docstring for the conditions.

    ``outside`` (optional): a function of the positions (n, 3) returning a boolean mask
    of the points beyond the walls' surfaces by more than ``wall_depth`` × h (set by
    fracture scenes from their height field).
    """

    params = (
        *(_action(k) for k in CLASSES),
        Param("max_compression", "1", "largest max(rho/rho0 - 1) tolerated", default=0.1,
              low=0.0, low_open=True),
        Param("max_mach", "1", "largest v_max/c tolerated", default=0.3, low=0.0,
              low_open=True),
        Param("mass_rtol", "1", "relative tolerance of the mass account", default=1e-9,
              low=0.0, low_open=True),
        Param("wall_solid_fraction", "1", "a fluid particle whose solid number density "
              "exceeds this fraction of rho0/m is inside a wall", default=0.75, low=0.5,
              high=1.0),
        Param("wall_depth", "1", "depth beyond a known wall surface, in h, that counts as "
              "through the wall", default=1.0, low=0.0, low_open=True),
        Param("wall_every", "", "steps between wall checks", default=10, kind="int", low=1),
        Param("dt_collapse", "1", "a dt below this fraction of the first dt has collapsed",
              default=1e-3, low=0.0, low_open=True, high=1.0),
        Param("max_steps", "", "most steps a run may still need at its present dt",
              default=1e8, low=1.0),
        Param("max_step_dx", "1", "largest displacement per step of the fastest particle, "
              "in dx", default=0.5, low=0.0, low_open=True),
    )

    def __init__(self, outside: Callable[[np.ndarray], np.ndarray] | None = None,
                 **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.outside = outside
        self.reset()

    def reset(self) -> None:
        self.first: dict[str, dict[str, Any]] = {}
        self.counts: dict[str, int] = {}
        self.worst: dict[str, float] = {}
        self.mass0: float | None = None
        self.dt0: float | None = None
        self.checked = 0
        self._wall_due = False
        self.stopped: str | None = None
        self._t_end: float | None = None
        self._stop_step: int | None = None

    def strict(self) -> None:
        """Stop on every condition (the CLI's ``--strict``)."""
        for k in CLASSES:
            setattr(self, k, "stop")

    # -- bookkeeping -------------------------------------------------------------------
    @staticmethod
    def _source_masses(sim: Any) -> tuple[float, float]:
        """Mass added and mass removed by the sources [kg]."""
        added = sum(float(getattr(src, "added_mass", 0.0)) for src in sim.sources)
        removed = sum(float(getattr(src, "removed_mass", 0.0)) for src in sim.sources)
        return added, removed

    @classmethod
    def _source_mass(cls, sim: Any) -> float:
        """Mass added minus mass removed by the sources [kg]."""
        added, removed = cls._source_masses(sim)
        return added - removed

    def start(self, sim: Any, t_end: float | None, stop_step: int | None) -> None:
        self._t_end, self._stop_step = t_end, stop_step
        if self.mass0 is None:
            self.mass0 = sim.total_mass() - self._source_mass(sim)
        if self.dt0 is None:
            self.dt0 = float(sim.dt)

    def _flag(self, sim: Any, cls: str, value: float, detail: str) -> None:
        action = getattr(self, cls)
        if action == "off":
            return
        self.counts[cls] = self.counts.get(cls, 0) + 1
        w = self.worst.get(cls)
        self.worst[cls] = value if w is None or not value <= w else w
        if cls in self.first:
            if action == "stop":   # pragma: no cover - a stop ends the run at its first flag
                raise HealthStop(cls, self.first[cls]["message"])
            return
        msg = (f"health: {CLASSES[cls][0]} at step {sim.step}, t = {sim.time:.6g} s: {detail}"
               f" (change: {CLASSES[cls][1]})")
        self.first[cls] = {"step": int(sim.step), "time_s": float(sim.time),
                           "value": float(value), "message": msg, "action": action}
        if action == "stop":
            self.stopped = cls
            log.error("%s; stopping (health.%s = 'stop')", msg, cls)
            raise HealthStop(cls, msg)
        log.warning("%s", msg)

    # -- the checks --------------------------------------------------------------------
    def check(self, sim: Any) -> None:
        """All conditions at the current state; raises HealthStop on a 'stop' condition."""
        self.checked += 1
        ps = sim.particles
        idx = sim.moving_idx
        vmax, _, rho_max, n_bad = (_core.state_extrema(ps.x, ps.v, ps.a, ps.rho, idx,
                                                         sim.n_threads)
                                   if len(idx) else (0.0, 0.0, -math.inf, 0))
        if self.nonfinite != "off":
            if n_bad or not math.isfinite(sim.dt):
                self._flag(sim, "nonfinite", float(n_bad),
                           f"{n_bad} particle(s) with non-finite x, v or rho, dt = {sim.dt!r}")
        if self.mass != "off" and self.mass0 is not None:
            m = sim.total_mass()
            added, removed = self._source_masses(sim)
            expected = self.mass0 + added - removed
            # relative to all the mass that has been in play: once an outlet has drained
            # the fluid, `expected` is a round-off remainder (1e-21 kg), not a scale
            scale = max(abs(expected), abs(self.mass0) + added + removed)
            err = abs(m - expected) / max(scale, 1e-300)
            if not err <= self.mass_rtol:
                self._flag(sim, "mass", err, f"fluid mass {m:.9g} kg, expected {expected:.9g}"
                           f" kg (relative error {err:.3g} > {self.mass_rtol:g})")
        f = sim.fluid_idx
        if len(f) == 0:
            return
        rho0, c = sim.eos.rho0, sim.eos.c
        if self.density != "off":
            comp = float(rho_max) / rho0 - 1.0
            if comp > self.max_compression:
                self._flag(sim, "density", comp, f"max(rho/rho0 - 1) = {comp:.3g} > "
                           f"{self.max_compression:g}")
        if self.mach != "off":
            ma = vmax / c
            if ma > self.max_mach:
                need = vmax / self.max_mach
                self._flag(sim, "mach", ma,
                           f"v_max = {vmax:.3g} m/s, v_max/c = {ma:.3g} > {self.max_mach:g}; "
                           f"this flow needs c >= {need:.3g} m/s (eos.c = {c:g}), which costs "
                           f"about {need / c:.2g} x the steps where the acoustic limit sets dt")
        if self.dt != "off":
            self._check_dt(sim, vmax)
        if self.wall != "off" and (sim.step % self.wall_every == 0 or self._wall_due):
            # the check reads the neighbour list; after an insertion or a removal it is
            # stale until the next step, so the check waits for that step
            self._wall_due = not sim.nlist.valid
            if not self._wall_due:
                self._check_wall(sim)

    def _check_dt(self, sim: Any, vmax: float) -> None:
        dt = float(sim.dt)
        if not math.isfinite(dt):
            return   # the nonfinite class reports it
        if self.dt0 and dt < self.dt_collapse * self.dt0:
            self._flag(sim, "dt", dt, f"dt = {dt:.3g} s < {self.dt_collapse:g} x its first "
                       f"value {self.dt0:.3g} s")
        fixed = getattr(sim.integrator, "dt", None)
        limits = getattr(sim.integrator, "limits", None)
        if fixed is not None and limits is not None:
            lim = min(limits(sim).values())
            if fixed > lim:
                self._flag(sim, "dt", fixed / lim, f"the fixed dt = {fixed:.3g} s is "
                           f"{fixed / lim:.3g} x the stability limit {lim:.3g} s")
        if sim.dx:
            if vmax * dt > self.max_step_dx * sim.dx:
                self._flag(sim, "dt", vmax * dt / sim.dx,
                           f"the fastest particle moves {vmax * dt / sim.dx:.3g} dx per step "
                           f"(> {self.max_step_dx:g} dx: it can pass through a wall)")
        left = math.inf if self._t_end is None else (self._t_end - sim.time) / dt
        if self._stop_step is not None:
            left = min(left, self._stop_step - sim.step)
        if left > self.max_steps:
            self._flag(sim, "dt", left, f"{left:.3g} steps still to go at dt = {dt:.3g} s "
                       f"(limit health.max_steps = {self.max_steps:g})")

    def _check_wall(self, sim: Any) -> None:
        ps = sim.particles
        if self.outside is not None:
            f = sim.fluid_idx
            out = f[self.outside(ps.x[f])]
            if len(out):
                self._flag(sim, "wall", float(len(out)), f"{len(out)} fluid particle(s) more "
                           f"than {self.wall_depth:g} h beyond a wall surface")
                return
        if sim.particles.n_solid == 0:
            return
        rows = sim.nlist.near_wall_rows()
        if rows is None or len(rows.query) == 0:
            return
        nq = len(rows.query)
        n_f, n_s, grad = np.empty(nq), np.empty(nq), np.empty((nq, 3))
        _core.phase_densities(ps.x, ps.m, ps.rho, ps.phase, rows.query, rows.offsets,
                              rows.nbrs, sim.ckernel, sim.domain.cbox, n_f, n_s, grad,
                              sim.n_threads, 1)
        frac = n_s * ps.m[rows.query] / sim.eos.rho0
        deep = frac > self.wall_solid_fraction
        if deep.any():
            self._flag(sim, "wall", float(frac.max()),
                       f"{int(deep.sum())} fluid particle(s) inside a wall (solid number "
                       f"density up to {frac.max():.3g} x rho0/m > {self.wall_solid_fraction:g})")

    # -- results -----------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """The ``health`` table of summary.json."""
        return {
            "checked_steps": self.checked,
            "stopped_on": self.stopped,
            "actions": {k: getattr(self, k) for k in CLASSES},
            "conditions": {k: {"count": self.counts[k], "first_step": v["step"],
                               "first_time_s": v["time_s"], "first_value": v["value"],
                               "worst_value": self.worst[k], "message": v["message"]}
                           for k, v in self.first.items()},
        }

    def state(self) -> dict[str, Any]:
        # checkpoint attributes are flat: the whole record as one JSON string
        return {"json": json.dumps({"counts": self.counts, "worst": self.worst,
                                    "first": self.first, "mass0": self.mass0,
                                    "dt0": self.dt0, "checked": self.checked,
                                    "wall_due": self._wall_due})}

    def restore(self, st: dict[str, Any]) -> None:
        if "json" not in st:      # a checkpoint written before the monitor existed
            return
        d = json.loads(st["json"])
        self.counts = {k: int(v) for k, v in d.get("counts", {}).items()}
        self.worst = {k: float(v) for k, v in d.get("worst", {}).items()}
        self.first = {k: dict(v) for k, v in d.get("first", {}).items()}
        self.mass0 = d.get("mass0")
        self.dt0 = d.get("dt0")
        self.checked = int(d.get("checked", 0))
        self._wall_due = bool(d.get("wall_due", False))


__all__ = ["HealthMonitor", "HealthStop", "CLASSES", "ACTIONS", "DEFAULT_ACTIONS"]
