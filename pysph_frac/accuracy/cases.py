"""Benchmarks with known answers, each run at given numerical settings.

Every runner returns a dict with the benchmark's ``error`` (a relative error against
the analytic answer, signed), the ``wall_s`` it took (set-up excluded), its
``particles``, ``steps``, ``particle_steps`` and ``pair_steps`` (the pair interactions
the momentum pass evaluated, summed over the steps: the cost independent of the
machine), and its own measured quantities.
SI units throughout.

Numerical settings (the study's knobs), shared by the runners:

- ``res``: the resolution, in lattice spacings across the benchmark's length scale
  (the wavelength, the aperture, the column height);
- ``n_neigh``: the neighbour number N, support h = N^(1/3) dx;
- ``c`` [m/s]: the Tait sound speed (sets the Mach number and the acoustic step);
- ``kernel``: "wendland_c2" (the paper's) or "cubic_spline";
- ``safety``: the factor on the adaptive time step (1 = the default limits).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ..domain import Domain
from ..eos import Tait
from ..geometry import box_lattice, n_wall_layers, parallel_plates
from ..integrators import ModifiedVelocityVerlet
from ..kernels import CubicSpline, Kernel, WendlandC2, support_from_n
from ..particles import FLUID, SOLID, ParticleSet
from ..simulation import Simulation
from ..walls import ProximityRatioWall

DX = 2e-4          # m: the lattice spacing of every benchmark (the paper's)
RHO0 = 1000.0      # kg/m^3
KERNELS: dict[str, type[Kernel]] = {"wendland_c2": WendlandC2, "cubic_spline": CubicSpline}


def _kernel(name: str, n_neigh: float) -> Kernel:
    try:
        cls = KERNELS[name]
    except KeyError:
        raise ValueError(f"kernel: {name!r} is not one of {sorted(KERNELS)}") from None
    return cls(h=support_from_n(DX, n_neigh))


def _lateral_cells(h: float) -> int:
    """Lattice cells across a periodic lateral axis: at least 2 x the list's cutoff
    (1.15 h) and at least 8."""
    return max(8, math.ceil(2.4 * h / DX))


def _count_pairs(sim: Simulation) -> list[int]:
    """A counter of the pair interactions the momentum pass evaluates (the machine-
    independent cost: wall times on a shared machine vary from run to run)."""
    total = [0]

    def add(s: Simulation) -> None:
        total[0] += int(s.n_pairs)

    sim.add_callback(1, add)
    return total


def _result(sim: Simulation, wall_s: float, error: float, pairs: list[int],
            **extra: Any) -> dict[str, Any]:
    n = len(sim.particles)
    return {"error": float(error), "wall_s": float(wall_s), "particles": n,
            "fluid_particles": int(sim.particles.n_fluid), "steps": int(sim.step),
            "particle_steps": int(n * sim.step), "pair_steps": int(pairs[0]), **extra}


def shear_wave(res: int = 30, n_neigh: float = 40.0, c: float = 0.2,
               kernel: str = "wendland_c2", safety: float = 1.0, threads: int = 1,
               nu: float = 1e-4, U: float = 1e-3) -> dict[str, Any]:
    """Viscous decay of v_x = U sin(k z) in a periodic box, wavelength L = res dx, over
    one e-folding time 1/(nu k^2): error = the decay rate's relative error against
    nu k^2 (nu [m^2/s], U [m/s])."""
    kern = _kernel(kernel, n_neigh)
    nx = _lateral_cells(kern.h)
    L = res * DX
    gx, gz = (np.arange(nx) + 0.5) * DX, (np.arange(res) + 0.5) * DX
    x = np.stack(np.meshgrid(gx, gx, gz, indexing="ij"), -1).reshape(-1, 3)
    ps = ParticleSet.from_arrays(x, RHO0 * DX**3)
    k = 2 * math.pi / L
    ps.v[:, 0] = U * np.sin(k * x[:, 2])
    sim = Simulation(ps, Domain([0, 0, 0], [nx * DX, nx * DX, L], [True] * 3), kern,
                     Tait(rho0=RHO0, c=c), mu=RHO0 * nu,
                     integrator=ModifiedVelocityVerlet(safety=safety), n_threads=threads)
    sim.attach()
    pairs = _count_pairs(sim)
    analytic = nu * k * k
    ts, amps = [], []
    t0 = time.perf_counter()
    while sim.time < 1.0 / analytic:
        sim.run(n_steps=5)
        ts.append(sim.time)
        amps.append(2 * np.mean(sim.particles.v[:, 0] * np.sin(k * sim.particles.x[:, 2])))
    wall = time.perf_counter() - t0
    rate = -np.polyfit(ts, np.log(amps), 1)[0]
    return _result(sim, wall, rate / analytic - 1.0, pairs, rate_1_s=float(rate),
                   analytic_1_s=float(analytic), mach=U / c)


def poiseuille(res: int = 10, n_neigh: float = 40.0, c: float = 1.0,
               kernel: str = "wendland_c2", safety: float = 1.0, threads: int = 1,
               nu: float = 1e-4, v_max: float = 0.02) -> dict[str, Any]:
    """Body-force-driven flow between two proximity-ratio walls of aperture b = res dx
    (the fracture's hydraulics), run for 0.6 b^2/nu (the slowest transient decays as
    exp(-pi^2 nu t/b^2): 0.3 % left): error = the mean velocity's relative error
    against the parallel-plate value F b^2/(12 nu), F = 8 nu v_max / b^2 [m/s^2]."""
    kern = _kernel(kernel, n_neigh)
    b = res * DX
    nl = _lateral_cells(kern.h)
    L = nl * DX
    layers = n_wall_layers(kern.h, DX)
    solid, glo, ghi = parallel_plates([0, 0, 0], [L, b, L], DX, b, 1, layers, center=b / 2)
    ps = ParticleSet.from_arrays(solid, RHO0 * DX**3, SOLID)
    ps.add(box_lattice([0, 0, 0], [L, b, L], DX), RHO0 * DX**3, FLUID)
    F = 8.0 * nu * v_max / b**2
    dom = Domain([0, glo - (layers + 1) * DX, 0], [L, ghi + (layers + 1) * DX, L],
                 (True, False, True))
    sim = Simulation(ps, dom, kern, Tait(rho0=RHO0, c=c), mu=RHO0 * nu,
                     gravity=(F, 0.0, 0.0), wall=ProximityRatioWall(), dx=DX,
                     integrator=ModifiedVelocityVerlet(safety=safety), n_threads=threads)
    sim.attach()
    pairs = _count_pairs(sim)
    t0 = time.perf_counter()
    sim.run(t_end=0.6 * b * b / nu)
    wall = time.perf_counter() - t0
    mean = float(np.mean(sim.particles.v[sim.fluid_idx, 0]))
    analytic = F * b * b / (12.0 * nu)
    return _result(sim, wall, mean / analytic - 1.0, pairs, mean_velocity_m_s=mean,
                   analytic_m_s=analytic, mach=v_max / c)


def _column_gradient(sim: Simulation, h: float, n_layers: int) -> float:
    """-dP/dz / (rho g) of the column's interior (more than h from the wall and the
    surface): a least-squares fit of the layers' mean pressure against z, over the
    means of each two neighbouring layers (the column keeps a static odd-even pressure
    pattern, a null mode of the symmetric SPH gradient on a lattice, which the pairs
    average out), divided by g times the mean density of the same layers (the
    equilibrium of a weakly compressible column, compressed by rho0 g H / c^2 at its
    foot).  The layers are the column's own: `n_layers` bands between its lowest and
    highest particle (it has settled, compressed, away from the lattice's planes)."""
    fi = sim.fluid_idx
    ps = sim.particles
    z, p, rho = ps.x[fi, 2], ps.p[fi], ps.rho[fi]
    spacing = (z.max() - z.min()) / (n_layers - 1)
    layer = np.clip(np.round((z - z.min()) / spacing).astype(int), 0, n_layers - 1)
    zl = np.array([z[layer == j].mean() for j in range(n_layers)])
    pl = np.array([p[layer == j].mean() for j in range(n_layers)])
    rl = np.array([rho[layer == j].mean() for j in range(n_layers)])
    z2, p2 = 0.5 * (zl[1:] + zl[:-1]), 0.5 * (pl[1:] + pl[:-1])
    inner = (z2 > h) & (z2 < zl.max() - h)
    rho_in = float(np.mean(0.5 * (rl[1:] + rl[:-1])[inner]))
    g = float(np.linalg.norm(sim.gravity))
    return float(-np.polyfit(z2[inner], p2[inner], 1)[0]) / (rho_in * g)


def hydrostatic(res: int = 24, n_neigh: float = 40.0, c: float = 2.5,
                kernel: str = "wendland_c2", safety: float = 1.0, threads: int = 1,
                g: float = 9.81, mu: float = 1e-2) -> dict[str, Any]:
    """A fluid column res dx tall on a proximity-ratio wall, periodic sideways, settled
    by damping its fundamental acoustic mode (omega = c pi / 2H) until it has decayed
    by e^-8 (at least 10 ms), then 2 ms free: error = the
    relative error of the interior pressure gradient against rho g
    (:func:`_column_gradient`, the mean of 8 samples over the free 2 ms; g [m/s^2],
    mu [Pa s])."""
    kern = _kernel(kernel, n_neigh)
    nl = _lateral_cells(kern.h)
    L = nl * DX
    Hc = res * DX
    layers = n_wall_layers(kern.h, DX)
    ps = ParticleSet.from_arrays(box_lattice([0, 0, -layers * DX], [L, L, 0], DX),
                                 RHO0 * DX**3, SOLID)
    ps.add(box_lattice([0, 0, 0], [L, L, Hc], DX), RHO0 * DX**3, FLUID)
    dom = Domain([0, 0, -(layers + 1) * DX], [L, L, Hc + 20 * DX], (True, True, False))
    sim = Simulation(ps, dom, kern, Tait(rho0=RHO0, c=c), mu=mu, gravity=(0.0, 0.0, -g),
                     wall=ProximityRatioWall(), dx=DX,
                     integrator=ModifiedVelocityVerlet(safety=safety), n_threads=threads)
    omega = c * math.pi / (2 * Hc)
    damping = {"on": True}

    def damp(s: Simulation) -> None:
        if damping["on"]:
            s.particles.v[s.fluid_idx] *= math.exp(-2.0 * omega * s.dt)

    sim.add_callback(1, damp)
    sim.attach()
    pairs = _count_pairs(sim)
    # damped until the fundamental has decayed by e^-8 (at least 10 ms), then 2 ms free
    t_relax = max(0.010, 8.0 / omega)
    t_free = 0.002
    t0 = time.perf_counter()
    sim.run(t_end=t_relax)
    damping["on"] = False
    slopes = []
    for t in t_relax + t_free * np.arange(1, 9) / 8:
        sim.run(t_end=float(t))
        slopes.append(_column_gradient(sim, kern.h, res))
    wall = time.perf_counter() - t0
    slope = float(np.mean(slopes))
    return _result(sim, wall, slope - 1.0, pairs, gradient_over_rho_g=slope,
                   gradient_spread=float(np.std(slopes)),
                   mach=math.sqrt(g * Hc) / c)


def _liquid_force(n_neigh: float, kern: Kernel, wetting: bool) -> Any:
    """The liquid settings' smooth pairwise force at N = n_neigh: the strength calibrated
    at N = 90 (calibration.WATER_GLASS, σ = 0.0727 N/m on films at this dx) carried to
    other N by the mean field's λ(h); s_sf = s_ff (complete wetting) or 0."""
    from .. import calibration as cal
    from ..forces import SmoothPairwiseForce

    p = cal.WATER_GLASS
    lam = SmoothPairwiseForce(s_ff=1.0).lambda_coefficient
    s_ff = p["s_ff"] * lam(support_from_n(DX, p["n_neighbours"])) / lam(kern.h)
    return SmoothPairwiseForce(s_ff=s_ff, s_sf=s_ff if wetting else 0.0)


def film(res: int = 6, n_neigh: float = 90.0, c: float = 5.0, kernel: str = "wendland_c2",
         safety: float = 1.0, threads: int = 1, nu: float = 4e-4,
         u_mean: float = 0.01) -> dict[str, Any]:
    """A liquid film of thickness δ = res dx flowing down a proximity-ratio wall
    (:func:`pysph_frac.liquid.film_flux`: the liquid settings' pairwise force with
    complete wetting, the tension-free EOS), driven by the gravity g = 3 ν u_mean / δ²
    [m/s²] along the wall (ν [m²/s], u_mean [m/s]) for 2.4 δ²/ν (the slowest
    transient, of wavenumber π/2δ, has decayed to 0.3 %), the mean velocity averaged
    over a further 0.6 δ²/ν: error = its relative error against Nusselt's g δ²/(3ν)
    for incompressible water of the film's mass, δ = mass / (ρ0 × the wall's area) (so
    the film's compression counts; ``error_mean_density`` takes δ at the film's mean
    density, which the support cut at the free surface lowers: 6 % thicker at 4 dx)."""
    from ..liquid import film_flux

    kern = _kernel(kernel, n_neigh)
    delta = res * DX
    tv = delta * delta / nu
    counter: list[list[int]] = []
    t0 = time.perf_counter()
    r = film_flux(_liquid_force(n_neigh, kern, wetting=True), dx=DX, thickness=res,
                  width=_lateral_cells(kern.h), g=3.0 * nu * u_mean / delta**2,
                  mu=RHO0 * nu, c=c, rho0=RHO0, tension="none", kernel_cls=KERNELS[kernel],
                  n_neighbours=n_neigh, t_end=3.0 * tv, t_avg=0.6 * tv, threads=threads,
                  sim_kwargs={"integrator": ModifiedVelocityVerlet(safety=safety)},
                  on_sim=lambda sim: counter.append(_count_pairs(sim)))
    wall = time.perf_counter() - t0
    n = int(r["particles"])
    return {"error": float(r["ratio_rho0"]) - 1.0, "wall_s": wall, "particles": n,
            "steps": int(r["steps"]), "particle_steps": n * int(r["steps"]),
            "pair_steps": int(counter[0][0]), "mean_velocity_m_s": r["u_mean"],
            "analytic_m_s": r["u_nusselt_rho0"], "thickness_m": r["delta_rho0"],
            "error_mean_density": float(r["ratio"]) - 1.0,
            "velocity_spread": float(np.std(r["u_series"])) / r["u_nusselt"],
            "rho_median": r["rho_median"], "mach": 1.5 * u_mean / c}


def laplace(res: int = 8, n_neigh: float = 90.0, c: float = 5.0, kernel: str = "wendland_c2",
            safety: float = 1.0, threads: int = 1, seeds: tuple[int, ...] = (1,),
            mu: float = 0.3, t_settle: float = 0.03, t_avg: float = 0.01) -> dict[str, Any]:
    """Laplace's law for a free drop (g = 0) of initial radius R0 = res dx, the liquid
    settings' pairwise force at the strength whose planar films give σ_film (calibration.
    WATER_GLASS: 0.0727 N/m, Kirkwood-Buff, at N = 90 and this dx), the tension-free EOS,
    settled under the relaxation viscosity `mu` [Pa s] for `t_settle` [s] and averaged over
    `t_avg` [s]: error = σ_R / σ_film − 1 with σ_R = p_mech R / 2 (the core's virial
    pressure, zero outside, R the volume-equivalent radius), the mean over `seeds`
    (lattice orientations; each is a different configuration of the same drop).  At N
    other than 90 the strength is carried by the mean field and σ_film is not measured:
    the error then mixes the two."""
    from .. import calibration as cal
    from ..analysis.stress import droplet_state

    kern = _kernel(kernel, n_neigh)
    force = _liquid_force(n_neigh, kern, wetting=False)
    sigmas, radii, per_seed = [], [], []
    wall, steps, particles, pair_total = 0.0, 0, 0, 0
    sim = None
    for seed in seeds:
        R0 = res * DX
        ps = ParticleSet.from_arrays(cal.rotated_ball(R0, DX, seed), RHO0 * DX**3)
        L = R0 + 6 * kern.h
        sim = Simulation(ps, Domain([-L] * 3, [L] * 3, [False] * 3), kern,
                         Tait(rho0=RHO0, c=c, tension="none"), mu=mu, force=force,
                         integrator=ModifiedVelocityVerlet(safety=safety), n_threads=threads)
        sim.attach()
        pairs = _count_pairs(sim)
        t0 = time.perf_counter()
        sim.run(t_end=t_settle)
        states = []
        for t in t_settle + t_avg * np.arange(1, 6) / 5:
            sim.run(t_end=float(t))
            states.append(droplet_state(sim))
        wall += time.perf_counter() - t0
        sig = float(np.mean([st["p_mech"] * st["R"] / 2.0 for st in states]))
        sigmas.append(sig)
        radii.append(float(np.mean([st["R"] for st in states])))
        per_seed.append({"seed": int(seed), "sigma": sig, "R": radii[-1],
                         "asphericity": float(states[-1]["asphericity"]),
                         "n_core": int(states[-1]["n_core"])})
        steps += sim.step
        particles = len(sim.particles)
        pair_total += pairs[0]
    sigma_film = cal.WATER_GLASS["sigma"]
    out = _result(sim, wall, float(np.mean(sigmas)) / sigma_film - 1.0, [pair_total],
                  sigma_R=float(np.mean(sigmas)), sigma_film=sigma_film,
                  sigma_seed_spread=float(np.std(sigmas)) if len(sigmas) > 1 else None,
                  R_m=float(np.mean(radii)), seeds=per_seed,
                  mach=0.0)
    out["steps"], out["particles"] = steps, particles
    out["particle_steps"] = particles * steps
    return out


#: name -> (runner, the length scale res counts, what the error measures)
BENCHMARKS: dict[str, tuple[Any, str, str]] = {
    "shear_wave": (shear_wave, "wavelength L/dx", "viscous decay rate"),
    "poiseuille": (poiseuille, "aperture b/dx", "mean velocity (flux) between walls"),
    "hydrostatic": (hydrostatic, "column height H/dx", "interior pressure gradient"),
    "film": (film, "film thickness delta/dx", "mean velocity of a film on a wall (Nusselt)"),
    "laplace": (laplace, "drop radius R0/dx", "Laplace sigma p R/2 against the films' sigma"),
}
