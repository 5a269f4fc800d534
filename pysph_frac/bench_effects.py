"""`pysph-frac bench --effects`: the cost per step of each effect of a scene.

The scene (default: the built-in fracture scene) runs to ``--start`` with everything
on, so that the fluid is in the fracture, and then for ``--window`` of simulated time
with every effect's own code timed where it runs (one run: a slow spell of the
machine slows every part alike):

- the wall model: the proximity-ratio pass (bounce-back), the wall-velocity
  extrapolation (no-slip) and the active solids' density and pressure;
- the injection and the outlet (their ``apply`` and pressure hooks, and the list
  builds their insertions and removals force, at the window's mean build time);
- each reporter (front tracker, weak-compressibility monitor, VTU frames, checkpoints,
  summary) and the health monitor;
- the list builds, and the pair loops as a whole (the continuity density's pass, the
  balanced diffusion's body-force pass and the tensile-instability control's gather
  apart, when a scene declares them).

The terms inside the pair loops (viscosity, the pairwise force, gravity, and the
wall's phase densities in the density pass) cannot be timed where they run; they are
measured on the window's final state by calling the compiled loop with and without
the term, alternately, ``--calls`` times, and the best of each counts.  An effect a
scene does not declare is not called at all, so it costs nothing; the alternate calls
show what a declared one costs against the noise of the same call repeated.

``--dry`` instead runs the scene with the fracture 1, 2 and 4 times as long and the
same injection: the fluid is the same, the dry walls grow, and a scene that costs in
proportion to its wet particles gives the same time per step.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from collections import defaultdict
from typing import Any

import numpy as np

from . import _core
from .estimate import CORE_PARTS, PartTimer


def _patch(obj: Any, name: str, label: str, timer: PartTimer) -> None:
    """Time obj.name (an instance attribute shadows the method: this run only)."""
    object.__setattr__(obj, name, timer.wrap(label, getattr(obj, name)))


def window_costs(scene, threads: int, start: float, window: float) -> dict:
    """Direct attribution of one window's time per step (see the module docstring)."""
    timer = PartTimer()
    with tempfile.TemporaryDirectory() as tmp:
        sim, _ = scene.build(out_dir=tmp, threads=threads, progress=False)
        sim.run(t_end=start)
        _patch(sim.wall, "apply", "walls: proximity-ratio pass", timer)
        _patch(sim.health, "check", "health monitor", timer)
        for src in sim.sources:
            label = f"sources: {type(src).__name__}"
            _patch(src, "apply", label, timer)
            if hasattr(src, "adjust_pressure"):
                _patch(src, "adjust_pressure", label, timer)
        for r in sim.reporters:
            _patch(r, "after_step", f"reporter: {type(r).__name__}", timer)
        nl = sim.nlist
        builds = {"due": 0, "forced": 0}
        build = nl.build

        def counted_build(*a, **k):
            forced = nl.x_build is None or nl.x_build.shape != sim.particles.x.shape
            builds["forced" if forced else "due"] += 1
            t = time.perf_counter()
            try:
                return build(*a, **k)
            finally:
                timer.s["list builds"] += time.perf_counter() - t
        nl.build = counted_build
        # the compiled wall loops, through the module the Simulation calls them from
        core_fns = {**CORE_PARTS, "tensile_correction": "eos: tensile-instability control"}
        saved = {n: getattr(_core, n) for n in core_fns}
        for n, label in core_fns.items():
            setattr(_core, n, timer.wrap(label, saved[n]))
        s0 = sim.step
        t0 = time.perf_counter()
        try:
            sim.run(t_end=start + window)
        finally:
            wall = time.perf_counter() - t0
            for n, fn in saved.items():
                setattr(_core, n, fn)
            nl.build = build
        steps = sim.step - s0
        n_builds = builds["due"] + builds["forced"]
        if n_builds and builds["forced"]:
            share = timer.s["list builds"] * builds["forced"] / n_builds
            timer.s["sources: forced list builds"] = share
            timer.s["list builds"] -= share
        loops = in_loop_costs(sim)
        return {"steps": steps, "wall_s": wall, "s_per_step": wall / steps,
                "parts": {k: v / steps for k, v in timer.s.items()},
                "builds": builds, "in_loop": loops, "fluid": sim.particles.n_fluid,
                "solid": sim.particles.n_solid}


def in_loop_costs(sim, calls: int = 12) -> dict:
    """Cost [s per call] of each term inside the pair loops, on the current state."""
    ps, nl = sim.particles, sim.nlist
    if nl.half is None or len(nl.fluid.query) == 0:
        return {}
    fl, half = nl.fluid, nl.half
    a = np.empty_like(ps.a)
    g0 = np.zeros(3)

    def accel(mu, force, g):
        return lambda: _core.accelerations_half(
            ps.x, ps.vest, ps.rho, ps.p, ps.m, ps.phase, fl.query, *half.args(),
            sim.ckernel, sim.domain.cbox, mu, force, g, a, sim.n_threads)

    rho = ps.rho.copy()
    n = len(ps)
    bufs = (np.empty(n), np.empty(n), np.empty((n, 3)))

    def density(phase):
        return lambda: _core.summation_density_half(
            ps.x, ps.m, ps.phase, fl.query, *half.args(), sim.ckernel, sim.domain.cbox,
            rho, sim.n_threads, *(bufs if phase else (None, None, None)))

    variants = {"full": accel(sim.mu, sim.cforce, sim.gravity)}
    if sim.mu > 0:
        variants["viscosity"] = accel(0.0, sim.cforce, sim.gravity)
    if sim.cforce is not None:
        variants["pairwise force"] = accel(sim.mu, None, sim.gravity)
    if np.any(sim.gravity != 0):
        variants["gravity"] = accel(sim.mu, sim.cforce, g0)
    dens = {"density": density(False)}
    if sim.phase_densities is not None:
        dens["walls: phase densities"] = density(True)
    best: dict[str, float] = {}
    reps: dict[str, list[float]] = defaultdict(list)
    for _ in range(calls):                     # alternate the variants
        for name, fn in [*variants.items(), *dens.items()]:
            t = time.perf_counter()
            fn()
            reps[name].append(time.perf_counter() - t)
    best = {k: min(v) for k, v in reps.items()}
    out = {"momentum pass": best["full"], "density pass": best["density"],
           "noise": max(sorted(v)[len(v) // 2] - min(v) for v in reps.values())}
    for name in ("viscosity", "pairwise force", "gravity"):
        if name in best:
            out[name] = best["full"] - best[name]
    if "walls: phase densities" in best:
        out["walls: phase densities"] = best["walls: phase densities"] - best["density"]
    return out


def dry_scaling(scene, threads: int, start: float, window: float,
                factors=(1, 2, 4)) -> list[dict]:
    """The same fluid in fractures `factors` times as long (fracture.length)."""
    L = scene.config["fracture"]["length"]
    out = []
    for f in factors:
        with tempfile.TemporaryDirectory() as tmp:
            sim, _ = scene.with_overrides({"fracture.length": f * L}).build(
                out_dir=tmp, threads=threads, progress=False)
            sim.run(t_end=start)
            s0, b0 = sim.step, sim.nlist.n_builds
            t0, c0 = time.perf_counter(), time.process_time()
            sim.run(t_end=start + window)
            steps = sim.step - s0
            out.append({"length_factor": f, "steps": steps,
                        "s_per_step": (time.perf_counter() - t0) / steps,
                        "cpu_s_per_step": (time.process_time() - c0) / steps,
                        "list_builds": sim.nlist.n_builds - b0,
                        "fluid": sim.particles.n_fluid, "solid": sim.particles.n_solid})
    return out


def main(argv: list[str] | None = None) -> int:
    from .scene import load_scene
    from .scene.build import load_default_scene
    ap = argparse.ArgumentParser(prog="pysph-frac bench --effects", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", nargs="?", help="scene file (default: the built-in scene)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--start", type=float, default=0.006, help="simulated time [s] to "
                    "run with everything on before the timed window")
    ap.add_argument("--window", type=float, default=0.003, help="timed simulated time [s]")
    ap.add_argument("--dry", action="store_true", help="instead: the same scene with a "
                    "fracture 1, 2 and 4 times as long (the cost of dry walls)")
    ap.add_argument("--json", help="write the results to this file")
    a = ap.parse_args(argv)
    scene = load_scene(a.scene) if a.scene else load_default_scene()
    print(f"machine: {platform.processor() or platform.machine()}, threads={a.threads}, "
          f"OpenMP={_core.openmp_enabled()}; scene {scene.name}: "
          f"{a.start:g} s, then {a.window:g} s timed")
    if a.dry:
        rows = dry_scaling(scene, a.threads, a.start, a.window)
        base = rows[0]["s_per_step"]
        for r in rows:
            print(f"length x{r['length_factor']}: {1e3 * r['s_per_step']:.2f} ms/step "
                  f"({r['s_per_step'] / base:.2f} x length 1), {r['fluid']} fluid, "
                  f"{r['solid']} solid particles, {r['steps']} steps, "
                  f"{r['list_builds']} list builds")
        result: Any = rows
    else:
        result = window_costs(scene, a.threads, a.start, a.window)
        t = result["s_per_step"]
        b = result["builds"]
        print(f"{1e3 * t:.2f} ms/step ({result['steps']} steps, {b['due']} list builds due "
              f"to motion, {b['forced']} forced by insertions or removals; "
              f"{result['fluid']} fluid, {result['solid']} solid particles)")
        rest = t
        for k, v in sorted(result["parts"].items(), key=lambda kv: -kv[1]):
            rest -= v
            print(f"  {k:36s} {1e3 * v:7.2f} ms/step  {100 * v / t:5.1f} %")
        print(f"  {'rest (EOS, integration, dt, Python)':36s} {1e3 * rest:7.2f} ms/step  "
              f"{100 * rest / t:5.1f} %")
        loops = result["in_loop"]
        if loops:
            print(f"inside the pair loops (best of alternate calls on the final state; "
                  f"noise {1e3 * loops['noise']:.2f} ms):")
            for k in ("viscosity", "pairwise force", "gravity", "walls: phase densities"):
                if k in loops:
                    print(f"  {k:36s} {1e3 * loops[k]:+7.2f} ms/step")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0
