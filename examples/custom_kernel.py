"""Plug a user-defined kernel into pysph_frac (pure Python, runs at compiled speed).

The Wendland C4 kernel below overrides ``w`` and ``dwdr`` only.  The Simulation
detects that the maths is not a built-in compiled twin and tabulates it once, at
set-up (8193 samples over [0, h] by default), then the compiled loops
interpolate the table: no Python call per pair.  The log reports the table error.

Run:  python examples/custom_kernel.py
"""

import logging
import math

import numpy as np

import pysph_frac as pf
from pysph_frac.geometry import sphere_lattice


class WendlandC4(pf.Kernel):
    r"""Wendland C4 in 3-D, support h: W = 495/(32 pi h^3) (1-q)^6 (1 + 6q + 35/3 q^2)."""

    def w(self, r):
        q = np.asarray(r, dtype=float) / self.h
        a = 495.0 / (32.0 * math.pi * self.h**3)
        return np.where(q < 1, a * (1 - q) ** 6 * (1 + 6 * q + 35 / 3 * q**2), 0.0)

    def dwdr(self, r):
        q = np.asarray(r, dtype=float) / self.h
        a = 495.0 / (32.0 * math.pi * self.h**3)
        # d/dq [(1-q)^6 (1 + 6q + 35/3 q^2)] = -56/3 q (1-q)^5 (1 + 5q)
        return np.where(q < 1, a * (-56.0 / 3.0) * q * (1 - q) ** 5 * (1 + 5 * q) / self.h, 0.0)


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s: %(message)s")
    dx = 2e-4
    kernel = WendlandC4(h=pf.support_from_n(dx))
    print("tabulation error:", kernel.tabulation_error())
    x = sphere_lattice([0, 0, 0], 6 * dx, dx)
    ps = pf.ParticleSet.from_arrays(x, 1000 * dx**3)
    L = 3e-3
    sim = pf.Simulation(ps, pf.Domain([-L] * 3, [L] * 3), kernel, pf.Tait(c=5.0), mu=0.05,
                        force=pf.PairwiseForce2019(s_ff=6e-6), dx=dx)
    sim.run(n_steps=200)
    print(f"{sim.step} steps, t = {sim.time:.3e} s, kernel tabulated: {kernel.uses_table()}, "
          f"max |rho/rho0 - 1| = {sim.max_density_error():.3f}")


if __name__ == "__main__":
    main()
