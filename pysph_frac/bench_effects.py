"""`pysph-frac bench --effects`: the cost per step of each effect of a scene.

The scene (default: the built-in fracture scene) runs to ``--start`` with everything
on, so that the fluid is in the fracture; then the same state is run on for
``--window`` of simulated time once with everything on and once with each effect
switched off in turn.  The cost of an effect is the difference of the process CPU
time per step (robust against time the virtual machine loses to its neighbours);
the run with everything on is repeated between the others, and the spread of its
repeats is the noise against which an effect that costs nothing shows as zero.

Effects: viscosity (mu = 0), the pairwise force (none), the wall model and its
bounce-back (a plain wall with the same solid pressure and no-slip), gravity (0), the
injection and the outlet (the sources removed), and the reporters one by one (front
tracker, weak-compressibility monitor, VTU frames, checkpoints).  The pressure term,
the lists and the integration are what is left with all of them off.

``--dry`` instead runs the scene with the fracture 1, 2 and 4 times as long and the
same injection: the fluid is the same, the dry walls grow, and a scene that costs
in proportion to its wet particles gives the same time per step.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from typing import Any

from . import _core
from .reporters import CheckpointReporter, FrontTracker, VTKReporter
from .walls import NoWall

try:
    from .liquid import CompressibilityMonitor
except ImportError:  # pragma: no cover
    CompressibilityMonitor = None


def _off_viscosity(sim, reps):
    sim.mu = 0.0


def _off_force(sim, reps):
    sim.force = None
    sim.cforce = None


def _off_wall(sim, reps):
    w = sim.wall
    sim.wall = NoWall(solid_pressure=w.solid_pressure, no_slip=w.no_slip)
    sim.wall.setup(sim)


def _off_gravity(sim, reps):
    sim.gravity[:] = 0.0


def _off_sources(sim, reps):
    sim.sources = []
    sim.health.mass = "off"   # its account counts the removed sources' mass


def _drop(cls):
    def off(sim, reps):
        reps[:] = [r for r in reps if not (cls is not None and isinstance(r, cls))]
    return off


EFFECTS: dict[str, Any] = {
    "viscosity": _off_viscosity,
    "pairwise force": _off_force,
    "walls and bounce-back": _off_wall,
    "gravity": _off_gravity,
    "injection and outlet": _off_sources,
    "front analysis": _drop(FrontTracker),
    "compressibility monitor": _drop(CompressibilityMonitor),
    "VTU output": _drop(VTKReporter),
    "checkpoints": _drop(CheckpointReporter),
}


def time_window(scene, threads: int, start: float, window: float,
                off: str | None = None) -> dict:
    """Run `scene` to `start` with everything on, switch `off` off, time `window` [s]."""
    with tempfile.TemporaryDirectory() as tmp:
        sim, reps = scene.build(out_dir=tmp, threads=threads, progress=False)
        sim.run(t_end=start)
        reps = list(sim.reporters)
        if off is not None:
            EFFECTS[off](sim, reps)
        sim.reporters = reps
        s0, b0 = sim.step, sim.nlist.n_builds
        t0, c0 = time.perf_counter(), time.process_time()
        sim.run(t_end=start + window)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        steps = sim.step - s0
        return {"off": off, "steps": steps, "wall_s": wall, "cpu_s": cpu,
                "s_per_step": cpu / steps,
                "list_builds": sim.nlist.n_builds - b0, "fluid": sim.particles.n_fluid,
                "solid": sim.particles.n_solid}


def dry_scaling(scene, threads: int, start: float, window: float,
                factors=(1, 2, 4)) -> list[dict]:
    """The same fluid in fractures `factors` times as long (fracture.length)."""
    L = scene.config["fracture"]["length"]
    out = []
    for f in factors:
        r = time_window(scene.with_overrides({"fracture.length": f * L}), threads, start,
                        window)
        r["length_factor"] = f
        out.append(r)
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
    ap.add_argument("--repeats", type=int, default=5,
                    help="runs with everything on, between the others (their spread "
                         "is the noise)")
    ap.add_argument("--dry", action="store_true", help="instead: the same scene with a "
                    "fracture 1, 2 and 4 times as long (the cost of dry walls)")
    ap.add_argument("--json", help="write the results to this file")
    a = ap.parse_args(argv)
    scene = load_scene(a.scene) if a.scene else load_default_scene()
    if a.dry:
        rows = dry_scaling(scene, a.threads, a.start, a.window)
        base = rows[0]["s_per_step"]
        for r in rows:
            print(f"length x{r['length_factor']}: {1e3 * r['s_per_step']:.2f} ms/step CPU "
                  f"({r['s_per_step'] / base:.2f} x length 1), {r['fluid']} fluid, "
                  f"{r['solid']} solid particles, {r['steps']} steps, "
                  f"{r['list_builds']} list builds")
        if a.json:
            with open(a.json, "w") as fh:
                json.dump(rows, fh, indent=2)
        return 0
    print(f"machine: {platform.processor() or platform.machine()}, threads={a.threads}, "
          f"OpenMP={_core.openmp_enabled()}; scene {scene.name}: window "
          f"{a.start:g} s + {a.window:g} s")
    full, rows = [time_window(scene, a.threads, a.start, a.window)], []
    for name in EFFECTS:       # the full run between the others: drifts show as noise
        rows.append(time_window(scene, a.threads, a.start, a.window, off=name))
        if len(full) < a.repeats:
            full.append(time_window(scene, a.threads, a.start, a.window))
    t_full = min(r["s_per_step"] for r in full)
    noise = max(r["s_per_step"] for r in full) - t_full
    print(f"everything on: {1e3 * t_full:.2f} ms/step of CPU time ({full[0]['steps']} steps, "
          f"{full[0]['list_builds']} list builds, {full[0]['fluid']} fluid and "
          f"{full[0]['solid']} solid particles); spread of {len(full)} repeats "
          f"{1e3 * noise:.2f} ms/step")
    for name, r in zip(EFFECTS, rows, strict=True):
        cost = t_full - r["s_per_step"]
        r["cost_s_per_step"] = cost
        print(f"  {name:26s} {1e3 * cost:+7.2f} ms/step  {100 * cost / t_full:+5.1f} %  "
              f"(without it {1e3 * r['s_per_step']:.2f} ms/step, {r['steps']} steps, "
              f"{r['list_builds']} list builds)")
    rest = t_full - sum(max(r["cost_s_per_step"], 0.0) for r in rows)
    print(f"  {'pressure, lists, rest':26s} {1e3 * rest:+7.2f} ms/step  "
          f"{100 * rest / t_full:+5.1f} %")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"full": full, "off": rows, "noise_s_per_step": noise}, fh, indent=2)
    return 0
