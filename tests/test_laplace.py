"""Static droplet (g = 0): Laplace's law, shape and drift (physics.md §12 B4).

Issue requirement: "the pressure jump follows Laplace's law across at least two radii
and gives one consistent σ.  The droplet stays round and does not drift."

The drop starts at rest in vacuum, so Laplace's law for the *mechanical* (virial)
pressure of the core is p_mech = 2σ/R with no fitted offset: σ_R = p_mech R/2 per
radius.  The water-on-glass s_ff calibrated on planar films (docs/calibration.md) is
used, so σ_R must also match the film σ.

Tolerances come from the measured scatter (docs/calibration.md, "Laplace"): the
settled particle fluid is solid-like and carries residual stresses of order 10 Pa,
so σ_R of one configuration (seed) scatters by about 8 % (standard deviation over
seeds at R = 6-10 dx); averaging over time does not reduce it.  With two seeds per
radius the standard error of each σ_R is about 6 %, of a difference of two radii
about 8 %: the radii must agree within 20 % (2.5 standard errors) and each must
match the film σ within 20 %.  The slow version uses three radii and three seeds.
"""

from __future__ import annotations

import pytest

from pysph_frac import calibration as cal

S_FF = cal.WATER_GLASS["s_ff"]
SIGMA_FILM = cal.WATER_GLASS["sigma"]
DX = 2e-4


def _check(results, tol_between, tol_film, max_asph):
    sig = [r["sigma"] for r in results]
    mean = sum(sig) / len(sig)
    for r in results:
        # one consistent sigma across radii ...
        assert abs(r["sigma"] / mean - 1.0) < tol_between, [(x["R"], x["sigma"]) for x in results]
        # ... equal to the planar-film sigma
        assert abs(r["sigma"] / SIGMA_FILM - 1.0) < tol_film, (r["R"], r["sigma"], SIGMA_FILM)
        # round: largest/smallest principal radius of gyration
        assert r["asphericity"] < max_asph, r["seeds"]
        # no drift: the drop starts at rest and momentum is conserved
        assert r["com_drift"] < 1e-3 * DX, r["com_drift"]
        for s in r["seeds"]:
            assert s["momentum"] < 1e-12
    # the Laplace pressure falls with radius
    by_r = sorted(results, key=lambda r: r["R"])
    assert all(a["p_mech"] > b["p_mech"] for a, b in zip(by_r, by_r[1:]))


def test_laplace_two_radii():
    res = cal.Resolution(threads=2)
    results = [cal.measure_droplet(r, S_FF, res, seeds=(1, 2), t_settle=0.03, t_avg=0.005)
               for r in (5.0, 7.0)]
    _check(results, tol_between=0.10, tol_film=0.20, max_asph=1.08)


@pytest.mark.slow
def test_laplace_three_radii():
    res = cal.Resolution(threads=2)
    results = [cal.measure_droplet(r, S_FF, res, seeds=(1, 2, 3)) for r in (6.0, 8.0, 10.0)]
    _check(results, tol_between=0.10, tol_film=0.15, max_asph=1.08)
