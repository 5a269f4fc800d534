"""What accuracy costs: viscous decay of a periodic shear wave against resolution.

v_x = U sin(2 pi z / L) decays as exp(-nu k^2 t) (analytic).  For L = n dx with
n = 20, 30, 40 lattice spacings the script runs one e-folding time and prints
the relative error of the measured decay rate, the steps, particle-steps and
wall time.  Usage: python benchmarks/accuracy_cost.py [--threads N]
"""

from __future__ import annotations

import argparse

from pysph_frac.bench import shear_wave_decay


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    print("L/dx  particles  steps  particle-steps  wall [s]  decay-rate error")
    for n in (20, 30, 40):
        r = shear_wave_decay(n, a.threads)
        print(f"{r['n']:4d}  {r['particles']:9d}  {r['steps']:5d}  {r['particle_steps']:14d}  "
              f"{r['wall_s']:8.2f}  {100 * (r['rate'] / r['analytic'] - 1):+.2f} %")


if __name__ == "__main__":
    main()
