"""What accuracy costs: viscous decay of a periodic shear wave against resolution.

v_x = U sin(2 pi z / L) decays as exp(-nu k^2 t) (analytic).  For L = n dx with
n = 20, 30, 40 lattice spacings the script runs one e-folding time and prints
the relative error of the measured decay rate, the steps, particle-steps and
wall time.  Usage: python benchmarks/accuracy_cost.py [--threads N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import pysph_frac as pf


def shear_wave(nz: int, threads: int, nu: float = 1e-4, c: float = 0.2, U: float = 1e-3,
               dx: float = 2e-4) -> dict:
    nx = 8
    L = nz * dx
    g = lambda n: (np.arange(n) + 0.5) * dx  # noqa: E731
    x = np.stack(np.meshgrid(g(nx), g(nx), g(nz), indexing="ij"), -1).reshape(-1, 3)
    ps = pf.ParticleSet.from_arrays(x, 1000 * dx**3)
    k = 2 * np.pi / L
    ps.v[:, 0] = U * np.sin(k * x[:, 2])
    sim = pf.Simulation(ps, pf.Domain([0, 0, 0], [nx * dx, nx * dx, L], [True] * 3),
                        pf.WendlandC2(h=pf.support_from_n(dx)), pf.Tait(c=c), mu=1000 * nu,
                        n_threads=threads)
    sim.attach()
    tau = 1 / (nu * k * k)
    ts, amps = [], []
    t0 = time.perf_counter()
    while sim.time < tau:
        sim.run(n_steps=5)
        ts.append(sim.time)
        amps.append(2 * np.mean(sim.particles.v[:, 0] * np.sin(k * sim.particles.x[:, 2])))
    wall = time.perf_counter() - t0
    rate = -np.polyfit(ts, np.log(amps), 1)[0]
    return {"n": nz, "particles": len(x), "steps": sim.step, "wall_s": wall,
            "rate_error": rate / (nu * k * k) - 1.0,
            "particle_steps": len(x) * sim.step}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    print("L/dx  particles  steps  particle-steps  wall [s]  decay-rate error")
    for n in (20, 30, 40):
        r = shear_wave(n, a.threads)
        print(f"{r['n']:4d}  {r['particles']:9d}  {r['steps']:5d}  {r['particle_steps']:14d}  "
              f"{r['wall_s']:8.2f}  {100 * r['rate_error']:+.2f} %")


if __name__ == "__main__":
    main()
