"""The same benchmark in LAMMPS (SPH package), run beside `pysph-frac bench`.

Case: the periodic box of `pysph_frac.bench` (n^3 particles, dx = 0.2 mm, support
h = 40^(1/3) dx, about 170 neighbours within h, Tait c = 10 m/s, Morris viscosity
mu = 1.296e-3 Pa s), with the same positions, velocities, mass, support, list skin
(0.15 h, rebuilt when a particle has moved half of it) and time step.  LAMMPS runs
it with

- ``continuity``: pair_style sph/taitwater/morris (Lucy kernel; one pair loop per
  step, the density integrated by the continuity equation), the SPH package's
  standard water deck;
- ``summation``: hybrid/overlay sph/rhosum 1 + sph/taitwater/morris: the density
  summed every step, as pysph_frac does (two pair loops);
- ``continuity5``: the standard deck with the list rebuilt every 5 steps whether
  needed or not (``neigh_modify every 5 check no``, as LAMMPS's SPH examples do).

pysph_frac runs its full step (Tait, Morris, and the pairwise force, which LAMMPS
does not have) with the summation density over the half list and over the full rows,
and with the continuity density over the half list without diffusion (LAMMPS's deck
has none), integrated two ways: ``continuity`` (the midpoint rule: a pass for the
density rate, then the momentum pass) and ``continuity-verlet`` (the rate in the
momentum pass and the density advanced like the velocity, as LAMMPS's deck does: one
pair pass per step), plus its pairwise force; and the Verlet variant without the
pairwise force, which is LAMMPS's deck term for term.
Everything is timed in this one process, one after the other, in alternating rounds
(the best round of each case is compared, so a slow spell of a shared machine does
not pick a winner), and the ratios are printed with the machine and the thread/rank
counts.

Needs the optional extra ``bench`` (``pip install .[bench]``: the lammps and mpich
wheels).  Two ranks run LAMMPS under the wheel's mpiexec in a child process.

    python benchmarks/peers/lammps.py [--n 40] [--steps 20] [--ranks 1 2] [--shear U]
                                      [--repeat 3] [--json F]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time


def _load_lammps():
    """Import the lammps module, preloading the mpich wheel's libmpi if it is not
    on the loader path (the wheel puts it in <prefix>/lib)."""
    for name in ("libmpi.so.12", "libmpi.so"):
        path = os.path.join(sys.prefix, "lib", name)
        if os.path.exists(path):
            ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
            break
    # this file is itself called lammps.py: import the package, not the script
    here = os.path.dirname(os.path.abspath(__file__))
    saved = sys.path[:]
    sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != here]
    mod = sys.modules.pop("lammps", None)
    try:
        import lammps
    except ImportError as exc:
        raise SystemExit("benchmarks/peers/lammps.py needs the 'bench' extra: "
                         "pip install .[bench]  (the lammps and mpich wheels)") from exc
    finally:
        sys.path[:] = saved
        if mod is not None and "lammps" not in sys.modules:
            sys.modules["lammps"] = mod
    return lammps


def case(n: int, shear: float = 0.0):
    """Positions, velocities and constants of the bench case (pysph_frac.bench)."""
    from pysph_frac.bench import build_case
    sim = build_case(n, threads=1, shear=shear)
    sim.attach()
    ps = sim.particles
    return {
        "x": ps.x.copy(), "v": ps.v.copy(), "m": float(ps.m[0]), "L": float(sim.domain.hi[0]),
        "h": sim.h, "skin": sim.nlist.skin, "c": sim.eos.c, "rho0": sim.eos.rho0,
        "mu": sim.mu, "dt": float(sim.dt),
    }


def run_lammps(n: int, steps: int, variant: str, shear: float = 0.0, warm: int = 5) -> dict:
    lammps = _load_lammps()
    cs = case(n, shear)
    log = tempfile.NamedTemporaryFile(suffix=".log", delete=False).name
    lmp = lammps.lammps(cmdargs=["-log", log, "-screen", "none", "-nocite"])
    L, h = cs["L"], cs["h"]
    lmp.commands_string(f"""
units si
atom_style sph
dimension 3
boundary p p p
atom_modify map array
region box block 0 {L!r} 0 {L!r} 0 {L!r} units box
create_box 1 box
mass 1 {cs['m']!r}
""")
    N = len(cs["x"])
    lmp.create_atoms(N, list(range(1, N + 1)), [1] * N, cs["x"].ravel().tolist(),
                     cs["v"].ravel().tolist())
    if variant in ("continuity", "continuity5"):
        pair = (f"pair_style sph/taitwater/morris\n"
                f"pair_coeff * * {cs['rho0']!r} {cs['c']!r} {cs['mu']!r} {h!r}")
    elif variant == "summation":
        pair = (f"pair_style hybrid/overlay sph/rhosum 1 sph/taitwater/morris\n"
                f"pair_coeff * * sph/rhosum {h!r}\n"
                f"pair_coeff * * sph/taitwater/morris {cs['rho0']!r} {cs['c']!r} "
                f"{cs['mu']!r} {h!r}")
    else:
        raise ValueError(variant)
    policy = ("every 5 delay 0 check no" if variant == "continuity5"
              else "every 1 delay 0 check yes")
    lmp.commands_string(f"""
set group all sph/rho {cs['rho0']!r}
{pair}
neighbor {cs['skin']!r} bin
neigh_modify {policy}
fix 1 all sph
timestep {cs['dt']!r}
thermo 0
run {warm}
""")
    t0 = time.perf_counter()
    lmp.command(f"run {steps}")
    wall = time.perf_counter() - t0
    nranks = lmp.extract_setting("world_size")
    rank = lmp.extract_setting("world_rank")
    lmp.close()
    text = open(log).read()
    os.unlink(log)
    builds = [int(b) for b in re.findall(r"Neighbor list builds = (\d+)", text)]
    return {"code": "lammps", "variant": variant, "ranks": nranks, "particles": N,
            "shear_m_s": shear,
            "steps": steps, "wall_s": wall, "particle_steps_per_s": N * steps / wall,
            "list_rebuilds": builds[-1] if builds else None, "rank": rank}


def run_lammps_ranks(n: int, steps: int, variant: str, ranks: int,
                     shear: float = 0.0) -> dict:
    """LAMMPS on `ranks` MPI ranks, in a child process under mpiexec."""
    if ranks == 1:
        return run_lammps(n, steps, variant, shear)
    mpiexec = shutil.which("mpiexec") or os.path.join(sys.prefix, "bin", "mpiexec")
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "r.json")
        env = dict(os.environ, OMP_NUM_THREADS="1")
        subprocess.run([mpiexec, "-n", str(ranks), sys.executable, __file__, "--child",
                        "--n", str(n), "--steps", str(steps), "--variant", variant,
                        "--shear", repr(shear), "--json", out], check=True, env=env)
        with open(out) as fh:
            return json.load(fh)


#: pysph_frac's variants: (label, half list, density model, its integration, pair force)
OURS = (("half list", True, "summation", "midpoint", True),
        ("full rows", False, "summation", "midpoint", True),
        ("continuity", True, "continuity", "midpoint", True),
        ("continuity-verlet", True, "continuity", "verlet", True),
        # LAMMPS's deck term for term: Tait, Morris, the continuity density in the
        # force loop, no pairwise force
        ("verlet, no pair force", True, "continuity", "verlet", False))


def run_ours(n: int, steps: int, threads: int, label: str, shear: float = 0.0) -> dict:
    from pysph_frac.bench import run_case
    half, density, integration, pf = next(v[1:] for v in OURS if v[0] == label)
    r = run_case(n, threads, steps, pf=pf, half_list=half, shear=shear, density=density,
                 diffusion=0.0, integration=integration)
    r.update(code="pysph_frac", variant=label)
    return r


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=40, help="lattice points per axis")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2],
                    help="thread counts for pysph_frac and rank counts for LAMMPS")
    ap.add_argument("--variant", choices=["continuity", "summation", "continuity5"],
                    default=None)
    ap.add_argument("--shear", type=float, default=0.0,
                    help="shear-flow amplitude U [m/s] (pysph_frac.bench 'flow': 1.0); "
                         "0: the still box")
    ap.add_argument("--repeat", type=int, default=3,
                    help="alternating rounds of every case; the best of each is compared")
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        r = run_lammps(a.n, a.steps, a.variant, a.shear)
        if r["rank"] == 0:
            with open(a.json, "w") as fh:
                json.dump(r, fh)
        return 0
    variants = [a.variant] if a.variant else ["continuity", "summation", "continuity5"]
    print(f"machine: {platform.machine()} {platform.processor()}, "
          f"{os.cpu_count()} cores; OMP_NUM_THREADS per process = thread count below; "
          f"best of {a.repeat} alternating rounds")
    rows = []
    for t in a.ranks:
        # every round runs every case once, one after the other: a slow spell of a
        # shared machine then slows one round of each, and the best round of each
        # case is compared (the spread is printed beside it)
        runs: dict[str, list[dict]] = {}
        for _ in range(a.repeat):
            for v in OURS:
                runs.setdefault(v[0], []).append(run_ours(a.n, a.steps, t, v[0], a.shear))
            for v in variants:
                runs.setdefault("LAMMPS " + v, []).append(
                    run_lammps_ranks(a.n, a.steps, v, t, a.shear))
        best = {}
        for key, rs in runs.items():
            b = max(rs, key=lambda r: r["particle_steps_per_s"])
            b["rounds"] = [r["particle_steps_per_s"] for r in rs]
            best[key] = b
            rows.append(b)
            lo, hi = min(b["rounds"]), max(b["rounds"])
            name = key if key.startswith("LAMMPS") else f"pysph_frac {key}"
            print(f"{name:30s} threads/ranks={t}: {b['particle_steps_per_s']:.3e} "
                  f"particle-steps/s (rounds {lo:.3e}-{hi:.3e}; "
                  f"{b['list_rebuilds']} list builds)")
        for v in variants:
            lr = best["LAMMPS " + v]
            for lab, *_ in OURS:
                print(f"  ratio pysph_frac ({lab}) / LAMMPS {v}: "
                      f"{best[lab]['particle_steps_per_s'] / lr['particle_steps_per_s']:.2f}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
