"""A background pressure as a remedy for the paper's yield stress (docs/liquid.md).

The paper's settings (Eq 11 at N = 40, c = 2.5 m/s, the full EOS tension,
calibration.WATER_GLASS_PAPER, dx = 0.2 mm) with a constant P_b added to the Tait
pressure: the periodic shear wave on the lattice at rho0 (no free surface, where a
background pressure is the usual guard against the tensile instability) and the film
on a vertical wall at 3 and 30 Pa (pysph_frac.liquid).  `Tait` refuses P(rho0) != 0,
so a subclass adds P_b and this script lifts the check for its own runs.

Usage: python benchmarks/background_pressure.py [--pb 0 300 600 1000 2000]
"""

from __future__ import annotations

import argparse

import pysph_frac.liquid as liquid
import pysph_frac.simulation as simulation
from pysph_frac.calibration import WATER_GLASS_PAPER as PAPER
from pysph_frac.eos import Tait
from pysph_frac.registry import lookup

DX = 2e-4


def with_background(p_b: float) -> type[Tait]:
    class TaitPB(Tait):
        def pressure(self, rho):
            return super().pressure(rho) + p_b
    return TaitPB


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pb", type=float, nargs="+", default=[0.0, 300.0, 600.0, 1000.0, 2000.0],
                    help="background pressures [Pa]")
    a = ap.parse_args(argv)
    force = lookup("force", PAPER["force"])(s_ff=PAPER["s_ff"], s_sf=PAPER["s_sf"])
    simulation.check_eos = lambda eos: None      # P(rho0) = P_b here, on purpose
    for p_b in a.pb:
        liquid.Tait = with_background(p_b)
        w = liquid.shear_wave(force, dx=DX, c=2.5, tension="full", n_neighbours=40.0,
                              spacing=DX, threads=1)
        print(f"P_b = {p_b:g} Pa: shear wave at rho0, rate/analytic "
              f"{w['rate'] / w['analytic']:.3f}, amplitude at the end {w['amp_end']:.2f} U")
        for tau in (3.0, 30.0):
            f = liquid.film_flux(force, dx=DX, g=tau / (1000.0 * 8 * DX), c=2.5,
                                 tension="full", n_neighbours=40.0, threads=1)
            print(f"P_b = {p_b:g} Pa: film at {tau:g} Pa, flux/Nusselt {f['ratio']:.3f}, "
                  f"thickness {f['delta'] * 1e3:.3f} mm")
    liquid.Tait = Tait
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
