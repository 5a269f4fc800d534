"""`pysph-frac bench`: particle-steps and pair interactions per second.

Case: a periodic box of n^3 fluid particles on a perturbed cubic lattice (default
n = 40: 64,000 particles, N = 40 -> ~170 neighbours), full PF physics (pressure,
Morris viscosity, pairwise force, gravity off), 1 and 2 threads, two flows:

- ``still``: velocities ~1 cm/s, no list rebuild in the timed window (the pair loops);
- ``flow``: a shear flow v_x = U sin(2 pi z / L) with U = 1 m/s (the speeds of the
  fracture runs), which rebuilds the list every few steps.

The half list (each fluid pair once, the default) is timed beside the full rows in
the same run.  The timed loop excludes set-up; the list builds it triggers are
included and their share is printed.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from . import _core
from .domain import Domain
from .eos import Tait
from .forces import PairwiseForce2019
from .kernels import WendlandC2, support_from_n
from .particles import ParticleSet
from .simulation import Simulation


def build_case(n: int = 40, dx: float = 2e-4, threads: int = 1, seed: int = 0,
               pf: bool = True, half_list: bool = True, shear: float = 0.0,
               density: str = "summation", diffusion: float = 0.1,
               diffusion_form: str = "uniform", integration: str = "midpoint") -> Simulation:
    """The bench box; `shear` [m/s] adds v_x = shear sin(2 pi z / L); `density`,
    `diffusion`, `diffusion_form` and `integration` (the continuity density's) as in
    :class:`Simulation`."""
    rng = np.random.default_rng(seed)
    g = (np.arange(n) + 0.5) * dx
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x += rng.normal(0.0, 0.02 * dx, x.shape)
    ps = ParticleSet.from_arrays(x, 1000.0 * dx**3)
    ps.v[:] = rng.normal(0.0, 0.01, ps.v.shape)
    L = n * dx
    if shear:
        ps.v[:, 0] += shear * np.sin(2 * np.pi * x[:, 2] / L)
    force = PairwiseForce2019(s_ff=1.5e-5, s_sf=0.0) if pf else None
    return Simulation(ps, Domain([0, 0, 0], [L, L, L], [True] * 3),
                      WendlandC2(h=support_from_n(dx)), Tait(c=10.0), mu=1.296e-3,
                      force=force, n_threads=threads, half_list=half_list, density=density,
                      density_diffusion=diffusion, density_diffusion_form=diffusion_form,
                      density_integration=integration)


def run_case(n: int, threads: int, steps: int, pf: bool = True,
             half_list: bool = True, shear: float = 0.0, density: str = "summation",
             diffusion: float = 0.1, diffusion_form: str = "uniform",
             integration: str = "midpoint") -> dict:
    sim = build_case(n, threads=threads, pf=pf, half_list=half_list, shear=shear,
                     density=density, diffusion=diffusion, diffusion_form=diffusion_form,
                     integration=integration)
    sim.attach()
    sim.run(n_steps=5)  # warm-up
    b0 = sim.nlist.n_builds
    build_s = [0.0]
    build = sim.nlist.build

    def timed_build(*args, **kw):
        t = time.perf_counter()
        try:
            return build(*args, **kw)
        finally:
            build_s[0] += time.perf_counter() - t

    sim.nlist.build = timed_build
    t0 = time.perf_counter()
    pairs = 0
    for _ in range(steps):
        sim.advance()
        pairs += sim.n_pairs
    wall = time.perf_counter() - t0
    nf = sim.particles.n_fluid
    return {
        "particles": nf, "threads": threads, "steps": steps, "pf": pf, "wall_s": wall,
        "half_list": half_list, "shear_m_s": shear, "list_build_s": build_s[0],
        "density": density, "diffusion": diffusion if density == "continuity" else None,
        "diffusion_form": diffusion_form if density == "continuity" else None,
        "integration": integration if density == "continuity" else None,
        "particle_steps_per_s": nf * steps / wall,
        "particle_steps_per_s_per_thread": nf * steps / wall / threads,
        "pairs_per_s": pairs / wall,
        "neighbours_per_particle": pairs / steps / nf,
        "list_rebuilds": sim.nlist.n_builds - b0,
    }


def shear_wave_decay(nz: int, threads: int = 1, nu: float = 1e-4, c: float = 0.2,
                     U: float = 1e-3, dx: float = 2e-4, kernel_cls: type = WendlandC2) -> dict:
    """Viscous decay of v_x = U sin(k z) in a periodic box, L = nz dx, over 1/(nu k^2):
    :func:`pysph_frac.accuracy.shear_wave` (dx = 2e-4 m only; nu [m^2/s], c and U
    [m/s]).  Returns the measured and analytic decay rates [1/s], particle and step
    counts and the wall time [s]."""
    from .accuracy.cases import DX, KERNELS, shear_wave

    if dx != DX:
        raise ValueError(f"shear_wave_decay: dx must be {DX} m, got {dx}")
    name = {cls: n for n, cls in KERNELS.items()}.get(kernel_cls)
    if name is None:
        raise ValueError(f"shear_wave_decay: kernel_cls must be one of {sorted(KERNELS)}")
    r = shear_wave(res=nz, c=c, kernel=name, threads=threads, nu=nu, U=U)
    return {"n": nz, "particles": r["particles"], "steps": r["steps"], "rate": r["rate_1_s"],
            "analytic": r["analytic_1_s"], "wall_s": r["wall_s"],
            "particle_steps": r["particle_steps"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="pysph-frac bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=40, help="lattice points per axis (n^3 particles)")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--no-pf", action="store_true", help="switch the pairwise force off")
    ap.add_argument("--shear", type=float, default=1.0,
                    help="amplitude U [m/s] of the 'flow' case (0: leave it out)")
    ap.add_argument("--no-full", action="store_true",
                    help="leave out the full-row runs (the half list's peer)")
    ap.add_argument("--density", choices=("summation", "continuity"), default="summation",
                    help="density model (default summation, Eq 6; continuity: one pair "
                    "pass for the density rate, as LAMMPS's SPH water deck)")
    ap.add_argument("--diffusion", type=float, default=0.1, metavar="DELTA",
                    help="with --density continuity: the density diffusion's delta "
                    "(default 0.1; 0: none)")
    ap.add_argument("--diffusion-form", choices=("uniform", "balanced"), default="uniform",
                    help="with --density continuity (default uniform; balanced costs "
                    "one more pair pass)")
    ap.add_argument("--integration", choices=("midpoint", "verlet"), default="midpoint",
                    help="with --density continuity: 'midpoint' (default; the rate in a "
                    "pass of its own) or 'verlet' (the rate in the momentum pass: one "
                    "pair pass per step, as LAMMPS's deck)")
    ap.add_argument("--repeat", type=int, default=1, metavar="R",
                    help="run every case R times in alternating rounds and report the "
                    "best round of each, with the spread (on a shared machine; default 1)")
    ap.add_argument("--json", help="write results to this file")
    ap.add_argument("--effects", action="store_true",
                    help="the cost per step of each effect of a scene instead "
                         "(pysph-frac bench --effects --help)")
    args = list(argv) if argv is not None else None
    if args is None:
        import sys
        args = sys.argv[1:]
    if "--effects" in args:
        from .bench_effects import main as effects_main
        return effects_main([x for x in args if x != "--effects"])
    a = ap.parse_args(args)
    print(f"machine: {platform.processor() or platform.machine()}, "
          f"{_core.max_threads()} OpenMP threads available, OpenMP={_core.openmp_enabled()}")
    if a.density == "continuity":
        print(f"density: continuity ({a.integration}), diffusion delta = {a.diffusion:g} "
              f"({a.diffusion_form})")
    if a.repeat < 1:
        ap.error(f"--repeat: must be >= 1, got {a.repeat}")
    results = []
    flows = [("still", 0.0)] + ([("flow", a.shear)] if a.shear > 0 else [])
    halves = (True,) if a.no_full else (True, False)
    for t in a.threads:
        # every round runs each case once, one after the other, so a slow spell of a
        # shared machine slows one round of each; the best round of each is reported
        rounds: dict[tuple[str, bool], list[dict]] = {}
        for _ in range(a.repeat):
            for flow, u in flows:
                for half in halves:
                    r = run_case(a.n, t, a.steps, pf=not a.no_pf, half_list=half, shear=u,
                                 density=a.density, diffusion=a.diffusion,
                                 diffusion_form=a.diffusion_form,
                                 integration=a.integration)
                    r["flow"] = flow
                    rounds.setdefault((flow, half), []).append(r)
        for flow, _ in flows:
            runs = {}
            for half in halves:
                rs = rounds[(flow, half)]
                r = max(rs, key=lambda x: x["particle_steps_per_s"])
                r["rounds_particle_steps_per_s"] = [x["particle_steps_per_s"] for x in rs]
                runs[half] = r
                results.append(r)
                spread = ("" if len(rs) == 1 else
                          f" (best of {len(rs)} rounds: "
                          f"{min(r['rounds_particle_steps_per_s']):.3e}-"
                          f"{max(r['rounds_particle_steps_per_s']):.3e})")
                print(f"threads={t} {flow:5s} {'half list' if half else 'full rows'}: "
                      f"{r['particles']} particles, {r['neighbours_per_particle']:.1f} "
                      f"neighbours, {r['particle_steps_per_s']:.3e} particle-steps/s"
                      f"{spread} "
                      f"({r['particle_steps_per_s_per_thread']:.3e} per thread), "
                      f"{r['pairs_per_s']:.3e} pairs/s, {r['list_rebuilds']} list builds "
                      f"({100 * r['list_build_s'] / r['wall_s']:.0f} % of the time)")
            if len(runs) == 2:
                gain = runs[True]["particle_steps_per_s"] / runs[False]["particle_steps_per_s"]
                print(f"threads={t} {flow:5s} half list / full rows: {gain:.2f}x")
    one = {(r["flow"], r["half_list"]): r for r in results if r["threads"] == 1}
    for r in results:
        base = one.get((r["flow"], r["half_list"]))
        if r["threads"] > 1 and base is not None:
            print(f"threads={r['threads']} {r['flow']:5s} "
                  f"{'half list' if r['half_list'] else 'full rows'}: "
                  f"{r['particle_steps_per_s'] / base['particle_steps_per_s']:.2f}x one thread")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0

if __name__ == "__main__":
    raise SystemExit(main())
