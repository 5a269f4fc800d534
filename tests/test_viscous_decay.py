"""Viscous decay of a periodic shear wave against the analytic rate (issue 2)."""

import numpy as np
import pytest

import pysph_frac as pf

DX = 2e-4
NU = 1e-4  # m^2/s


def decay_rate(nz: int, kernel_cls=pf.WendlandC2, n_threads: int = 2) -> tuple[float, float]:
    """Measured and analytic decay rate [1/s] of v_x = U sin(k z) over one e-folding time."""
    nx = 8
    L = nz * DX
    g = lambda n: (np.arange(n) + 0.5) * DX  # noqa: E731
    x = np.stack(np.meshgrid(g(nx), g(nx), g(nz), indexing="ij"), -1).reshape(-1, 3)
    ps = pf.ParticleSet.from_arrays(x, 1000 * DX**3)
    k = 2 * np.pi / L
    ps.v[:, 0] = 1e-3 * np.sin(k * x[:, 2])
    sim = pf.Simulation(ps, pf.Domain([0, 0, 0], [nx * DX, nx * DX, L], [True] * 3),
                        kernel_cls(h=pf.support_from_n(DX)), pf.Tait(c=0.2), mu=1000 * NU,
                        n_threads=n_threads)
    sim.attach()
    analytic = NU * k * k
    ts, amps = [], []
    while sim.time < 1.0 / analytic:
        sim.run(n_steps=5)
        xx, vv = sim.particles.x, sim.particles.v
        ts.append(sim.time)
        amps.append(2 * np.mean(vv[:, 0] * np.sin(k * xx[:, 2])))
    rate = -np.polyfit(ts, np.log(amps), 1)[0]
    return rate, analytic


def test_shear_wave_decays_at_the_analytic_rate():
    """Morris viscosity: rate nu k^2 within 5 % at L = 20 dx (measured -2.5 %)."""
    rate, analytic = decay_rate(20)
    assert rate == pytest.approx(analytic, rel=0.05)


@pytest.mark.slow
def test_shear_wave_converges_with_resolution():
    errs = []
    for n in (20, 30):
        rate, analytic = decay_rate(n)
        errs.append(abs(rate / analytic - 1))
    assert errs[1] < errs[0] < 0.05
