"""How long a run will take, before it runs: a short probe of the scene itself.

The cost of a step is measured, not modelled from constants of another machine: the
scene's own Simulation runs a few steps (``probe``; nothing is written) with each
part of the step timed where it runs, as ``pysph-frac bench --effects`` does.

A step costs a + b n_f with n_f fluid particles: b from the time in the loops over
the fluid's rows and the wet walls' rows (pair loops, the active solids' density, the
no-slip extrapolation) and in the list builds the fluid's motion asks for, per fluid
particle (solids far from any fluid cost nothing); a is the rest of a step: the
builds an inlet's insertions force (at its rate, whatever the fluid), the EOS and the
integration, sources, Python.  The run's wall time is then

    T = (the probe's steps, as timed) + (steps left) x (a + b x their mean fluid count),

with the steps from the probe's mean dt, and the fluid count growing at the inlet's
rate Q / dx^3 from the probe's count until the fracture is full (its pore volume /
dx^3; the outlet then removes what comes in).  A probe of a scene that starts
without fluid runs until the inlet has inserted some (at least 100 particles, or a
tenth of the run's predicted mean; at most 30 s), so that b is measured.

What it does not see: a step grows dearer when the flow speeds up (more list
builds) and cheaper or dearer as dt adapts to the fastest particle.  `run` logs the
same estimate from its own first steps, and summary.json holds it beside the actual
wall time (``estimate``), so the model is checked on every run.
"""

from __future__ import annotations

import logging
import math
import time
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from . import _core

log = logging.getLogger(__name__)

#: the compiled loops of a step timed where they run (here and in ``pysph-frac bench
#: --effects``), and the part of the step each belongs to
CORE_PARTS = {"wall_velocity": "walls: no-slip extrapolation",
              "summation_density": "walls: active solids' density",
              "summation_density_half": "pair loops: density",
              "accelerations_half": "pair loops: momentum",
              "accelerations": "pair loops: momentum",
              "continuity_rate": "pair loops: continuity density",
              "continuity_rate_half": "pair loops: continuity density",
              "body_acceleration": "pair loops: balanced diffusion's body forces",
              "body_acceleration_half": "pair loops: balanced diffusion's body forces"}


class PartTimer:
    """Accumulates the wall time [s] of wrapped callables by label (``s``)."""

    def __init__(self) -> None:
        self.s: dict[str, float] = defaultdict(float)

    def wrap(self, label: str, fn: Any) -> Any:
        def timed(*a: Any, **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.s[label] += time.perf_counter() - t
        return timed


class _CoreTimer(PartTimer):
    """Times the compiled loops of `CORE_PARTS` (patched into the module the
    Simulation calls them from) and the list builds of `nlist` until `stop()`."""

    def __init__(self, nlist: Any) -> None:
        super().__init__()
        self._saved = {n: getattr(_core, n) for n in CORE_PARTS}
        for n, fn in self._saved.items():
            setattr(_core, n, self.wrap(CORE_PARTS[n], fn))
        self._nlist, self._build = nlist, nlist.build
        due = self.wrap("list builds", self._build)
        forced = self.wrap("list builds forced by insertions", self._build)

        def build(*a: Any, **k: Any) -> Any:
            # after an insertion or a removal the lists are invalid: that build comes at
            # the inlet's rate, not with the fluid's motion
            return (due if nlist.valid else forced)(*a, **k)
        nlist.build = build

    def stop(self) -> None:
        for n, fn in self._saved.items():
            setattr(_core, n, fn)
        self._saved = {}
        if self._nlist is not None:
            self._nlist.build = self._build
            self._nlist = None

    def proportional(self) -> float:
        """The time [s] of the loops over the fluid's rows and the wet walls' rows and
        of the list builds the motion asks for, which grow with the fluid."""
        return sum(v for k, v in self.s.items()
                   if k.startswith(("pair loops", "walls")) or k == "list builds")


@dataclass
class CostEstimate:
    """A run's predicted wall time [s] and what it rests on."""

    wall_s: float             #: predicted wall time of the steps left [s]
    steps: int                #: steps left, at the probe's mean dt
    step_s: float             #: probe's wall time per step [s]
    dt_s: float               #: probe's mean time step [s]
    probe_steps: int
    threads: int
    fluid_probe: float        #: mean fluid count in the probe
    fluid_mean: float         #: predicted mean fluid count over the steps left
    shares: dict[str, float] = field(default_factory=dict)   #: part -> share of a step
    v_max: float | None = None             #: largest fluid speed in the probe [m/s]
    compression_max: float | None = None   #: largest max(ρ/ρ0 − 1) in the probe
    limits: dict[str, float] = field(default_factory=dict)  #: dt limits at the end [s]
    fixed_s: float | None = None           #: the part a of a step [s] (not per fluid)

    def lines(self) -> list[str]:
        out = [f"estimated wall time: {self.wall_s:.0f} s on {self.threads} thread(s) "
               f"({self.steps} steps at {1e3 * self.step_s:.2f} ms per step, measured over "
               f"{self.probe_steps} steps; fluid {self.fluid_probe:.0f} -> mean "
               f"{self.fluid_mean:.0f} over the run)"]
        for part, share in sorted(self.shares.items(), key=lambda kv: -kv[1]):
            out.append(f"  cost share: {part} {100 * share:.0f} %")
        return out

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def mean_fluid(n0: float, rate: float, cap: float, duration: float) -> float:
    """Mean of min(n0 + rate t, max(cap, n0)) over t in [0, duration] (particles;
    rate [1/s])."""
    cap = max(cap, n0)
    if duration <= 0 or rate <= 0 or n0 >= cap:
        return float(n0)
    t_full = (cap - n0) / rate
    if duration <= t_full:
        return n0 + 0.5 * rate * duration
    return ((n0 + 0.5 * rate * t_full) * t_full + cap * (duration - t_full)) / duration


def _growth(sim: Any, fracture: dict[str, Any] | None) -> tuple[float, float]:
    """(particles per second the inlet adds, the fluid count of a full fracture)."""
    rate, cap = 0.0, math.inf
    for src in sim.sources:
        q, dx = getattr(src, "Q", None), getattr(src, "dx", None)
        if q is not None and dx:
            rate += float(q) / dx**3
    if fracture is not None and rate > 0:
        spec = fracture["spec"]
        cap = spec.width * spec.length * spec.aperture / sim.dx**3
    return rate, cap


def predict(step_s: float, dt: float, fluid_probe: float, t_now: float,
            t_end: float | None, steps_left: int | None, rate: float, cap: float,
            fixed_s: float = 0.0) -> tuple[float, int, float]:
    """(wall time [s], steps, mean fluid count) of the rest of a run from a probe:
    `step_s` [s] the probe's mean time per step at `fluid_probe` fluid particles, of
    which `fixed_s` [s] does not depend on the fluid count."""
    n = math.inf
    if t_end is not None:
        n = max(0.0, (t_end - t_now) / dt)
    if steps_left is not None:
        n = min(n, steps_left)
    if not math.isfinite(n):
        raise ValueError("give t_end and/or steps")
    n = int(math.ceil(n))
    fm = mean_fluid(fluid_probe, rate, cap, n * dt)
    per_fluid = (step_s - fixed_s) / fluid_probe if fluid_probe > 0 else 0.0
    return n * (fixed_s + per_fluid * fm), n, fm


class _Window:
    """The probe's steps: the wall time, the fluid count and the time in the loops
    that grow with the fluid (`_CoreTimer.proportional`) of each.  Enough once it
    holds `min_steps` steps and `seconds` of wall time and, where the run will hold
    fluid (`expect_fluid`, its predicted mean), some fluid; or at the caps."""

    def __init__(self, min_steps: int = 10, seconds: float = 3.0, max_steps: int = 5000,
                 max_seconds: float = 30.0) -> None:
        self.min_steps, self.seconds = min_steps, seconds
        self.max_steps, self.max_seconds = max_steps, max_seconds
        self.t: list[float] = []
        self.n: list[int] = []
        self.p: list[float] = []

    def add(self, wall_s: float, n_fluid: int, proportional_s: float = 0.0) -> None:
        self.t.append(wall_s)
        self.n.append(int(n_fluid))
        self.p.append(proportional_s)

    def enough(self, expect_fluid: float) -> bool:
        k, wall = len(self.t), sum(self.t)
        if k >= self.max_steps or wall >= self.max_seconds:
            return True
        if k < self.min_steps or wall < self.seconds:
            return False
        return self.n[-1] >= min(100.0, 0.1 * expect_fluid)

    def fit(self) -> tuple[float, float, float]:
        """(wall time per step [s] at the window's last fluid count, that count, the
        fixed part a [s] per step): b = the loops' time per fluid particle-step, a the
        rest of a step."""
        t, n, p = np.asarray(self.t), np.asarray(self.n, float), np.asarray(self.p)
        p = np.minimum(p, t)
        if n.sum() <= 0:
            return float(t.mean()), 0.0, float(t.mean())
        b = float(p.sum() / n.sum())
        fixed = float((t - p).mean())
        return fixed + b * float(n[-1]), float(n[-1]), fixed


def _expected_mean_fluid(sim: Any, fracture: Any, t_end: float | None) -> float:
    rate, cap = _growth(sim, fracture)
    if t_end is None:
        return float(sim.particles.n_fluid)
    return mean_fluid(sim.particles.n_fluid, rate, cap, max(0.0, t_end - sim.time))


def probe(scene: Any, threads: int | None = None, window: _Window | None = None
          ) -> CostEstimate:
    """Run the scene's Simulation (no reporters, nothing written) for a few seconds
    after two warm-up steps (`_Window`), each part timed, and predict the run."""
    sim = scene.make_simulation(threads)
    sim.attach()
    sim.run(n_steps=2)     # the first steps build the lists and settle the pressure
    win = window or _Window()
    timer = _CoreTimer(sim.nlist)
    s0, t_sim0 = sim.step, sim.time
    expect = _expected_mean_fluid(sim, scene.fracture, scene.t_end)
    v_max, comp = 0.0, -math.inf
    try:
        while not win.enough(expect):
            t, p = time.perf_counter(), timer.proportional()
            sim.advance()
            win.add(time.perf_counter() - t, sim.particles.n_fluid, timer.proportional() - p)
            f = sim.fluid_idx       # (outside the timed step)
            if len(f):
                ps = sim.particles
                v_max = max(v_max, float(np.sqrt(np.max(np.einsum("ij,ij->i", ps.v[f],
                                                                  ps.v[f])))))
                comp = max(comp, float(np.max(ps.rho[f])) / sim.eos.rho0 - 1.0)
    finally:
        timer.stop()
    k, wall = sim.step - s0, sum(win.t)
    step_s, fluid, fixed = win.fit()
    dt = (sim.time - t_sim0) / k
    shares = {p: v / wall for p, v in timer.s.items()}
    shares["the rest (EOS, integration, sources, health, Python)"] = max(
        0.0, 1.0 - sum(shares.values()))
    rate, cap = _growth(sim, scene.fracture)
    # the run = the probe's steps (as measured) + the rest, from the probe's end
    rest, n, fm = predict(step_s, dt, fluid, sim.time, scene.t_end,
                          None if scene.steps is None else scene.steps - sim.step, rate,
                          cap, fixed)
    lims = getattr(sim.integrator, "limits", None)
    limits = dict(lims(sim)) if callable(lims) else {}
    return CostEstimate(wall + rest, n + k, step_s, dt, k, sim.n_threads, fluid, fm, shares,
                        v_max, None if comp == -math.inf else comp, limits, fixed)


class CostReporter:
    """In a run: the estimate from the run's own steps (after `skip` steps, over a
    `_Window` of them), logged once and kept as ``sim.cost_estimate`` for summary.json,
    with the actual wall time at the end."""

    def __init__(self, t_end: float | None, stop_step: int | None, fracture: Any = None,
                 skip: int = 2, steps: int = 10, seconds: float = 3.0) -> None:
        self.t_end, self.stop_step, self.fracture = t_end, stop_step, fracture
        self.skip, self.steps, self.seconds = skip, steps, seconds
        self.done = False

    def start(self, sim: Any, t_end: float | None, stop_step: int | None) -> None:
        if self.done:      # a later run() of the same Simulation: the estimate stands
            return
        self.t_end = t_end if t_end is not None else self.t_end
        self.stop_step = stop_step if stop_step is not None else self.stop_step
        self._first = sim.step
        self._wall0 = self._last = time.perf_counter()
        self._win = _Window(self.steps, self.seconds)
        self._t_sim0: float | None = None
        self._s0 = sim.step
        self._timer: _CoreTimer | None = None

    def after_step(self, sim: Any) -> None:
        now = time.perf_counter()
        last, self._last = self._last, now
        if self.done:
            return
        if sim.step - self._first <= self.skip:
            self._t_sim0, self._s0 = sim.time, sim.step
            if sim.step - self._first == self.skip:
                self._timer, self._prop = _CoreTimer(sim.nlist), 0.0
            return
        prop = self._timer.proportional()
        self._win.add(now - last, sim.particles.n_fluid, prop - self._prop)
        self._prop = prop
        if not self._win.enough(_expected_mean_fluid(sim, self.fracture, self.t_end)):
            return
        self.done = True
        self._timer.stop()
        step_s, fluid, fixed = self._win.fit()
        k = sim.step - self._s0
        dt = (sim.time - self._t_sim0) / k
        rate, cap = _growth(sim, self.fracture)
        left = None if self.stop_step is None else self.stop_step - sim.step
        try:
            rest, n, fm = predict(step_s, dt, fluid, sim.time, self.t_end, left, rate, cap,
                                  fixed)
        except ValueError:
            return
        spent = now - self._wall0
        est = CostEstimate(spent + rest, n + sim.step - self._first, step_s, dt, k,
                           sim.n_threads, fluid, fm)
        for line in est.lines():
            log.info("%s", line)
        sim.cost_estimate = {**est.as_dict(), "measured_after_s": spent,
                             "steps_before_probe": self._s0 - self._first}

    def finish(self, sim: Any) -> None:
        if self._timer is not None:
            self._timer.stop()      # (a run shorter than the window)
        est = getattr(sim, "cost_estimate", None)
        if est is not None:
            actual = time.perf_counter() - self._wall0
            est["actual_wall_s"] = actual
            est["actual_over_predicted"] = actual / est["wall_s"] if est["wall_s"] else None
