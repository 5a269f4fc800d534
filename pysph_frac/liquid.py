r"""Does the model fluid flow like a liquid?  Diagnostics with analytic answers.

Two flows whose answers are known, both run with the pairwise force on:

- :func:`film_flux`: a film of thickness δ on a vertical wall, periodic along the wall,
  driven by gravity g along the wall.  A Newtonian film carries the Nusselt flux per
  unit width

  .. math:: q_N = \frac{g\,\delta^3}{3\nu}

  at a wall shear stress :math:`\tau_w = \rho g \delta`.  A fluid with a yield stress
  :math:`\tau_y` carries less, and nothing for :math:`\tau_w < \tau_y`.  The returned
  ``ratio`` is the measured flux over :math:`q_N` (δ from the film's volume).
- :func:`shear_wave`: :math:`v_x = U\sin(kz)` in a fully periodic box decays as
  :math:`e^{-\nu k^2 t}`.  The box is filled at the lattice spacing of zero mechanical
  pressure (the fluid's equilibrium density with the cohesion on), so the wave starts
  in a stress-free state.

Both take the components they test (force, EOS sound speed and ``tension``, kernel,
wall), so that one harness measures every candidate remedy on the same flows.  Their
defaults (N = 40, c = 2.5 m/s [m/s], ``tension = "full"``) are the paper's settings; the
liquid settings pass those of their preset (:data:`pysph_frac.calibration.WATER_GLASS`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from . import _core
from .domain import Domain
from .eos import Tait
from .forces import InteractionForce
from .geometry import box_lattice, n_wall_layers
from .io.atomic import atomic_write, write_json_atomic
from .kernels import Kernel, WendlandC2, support_from_n
from .particles import FLUID, SOLID, ParticleSet
from .reporters import Reporter
from .simulation import Simulation
from .surface import SURFACE_THRESHOLD, surface_flags
from .walls import ProximityRatioWall, WallBoundary


def _kernel(kernel_cls: type[Kernel], dx: float, n_neighbours: float) -> Kernel:
    return kernel_cls(h=support_from_n(dx, n_neighbours))


def film_flux(force: InteractionForce | None, *, dx: float = 2e-4, thickness: int = 8,
              width: int = 8, g: float = 2.0, mu: float = 0.3, c: float = 2.5,
              rho0: float = 1000.0, tension: str = "full",
              kernel_cls: type[Kernel] = WendlandC2,
              n_neighbours: float = 40.0, wall: WallBoundary | None = None,
              t_end: float | None = None, t_avg: float | None = None,
              threads: int | None = None, sim_kwargs: dict[str, Any] | None = None,
              on_sim: Callable[[Simulation], None] | None = None) -> dict[str, Any]:
    """Gravity-driven film on a vertical wall: measured flux over the Nusselt flux.

    The wall is normal to y (solid at y < 0), gravity is -g along z, x and z are
    periodic over ``width`` cells.  ``thickness`` cells of fluid start at rest on the
    Δx lattice.  After ``t_end`` [s] (default 6 viscous times δ²/ν) the mean fluid
    velocity, averaged over the last ``t_avg`` [s] (default δ²/ν), is compared with
    the Nusselt mean velocity τ_w δ/(3μ) (τ_w the film's weight per wall area, δ its
    volume per wall area at the measured density; ``ratio_rho0`` takes δ at ρ0, the
    thickness of incompressible water of the film's mass).  dx [m], g [m/s²], mu [Pa s], c [m/s],
    rho0 [kg/m³].  ``wall`` defaults to the proximity-ratio wall.  ``on_sim`` is called
    with the Simulation before it runs (to attach a callback).
    """
    t0 = time.perf_counter()
    kern = _kernel(kernel_cls, dx, n_neighbours)
    h = kern.h
    layers = n_wall_layers(h, dx)
    width = max(width, math.ceil(2.4 * h / dx))   # periodic axes >= 2 x (h + skin)
    L = width * dx
    H = thickness * dx
    fluid = box_lattice([0, 0, 0], [L, H, L], dx)
    solid = box_lattice([0, -layers * dx, 0], [L, 0, L], dx)
    m = rho0 * dx**3
    ps = ParticleSet.from_arrays(np.vstack([fluid, solid]), m,
                                 np.r_[np.full(len(fluid), FLUID), np.full(len(solid), SOLID)])
    dom = Domain([0, -layers * dx - 0.5 * h, 0], [L, H + 6 * h, L], [True, False, True])
    nu = mu / rho0
    tv = H * H / nu
    t_end = 6.0 * tv if t_end is None else t_end
    t_avg = tv if t_avg is None else t_avg
    sim = Simulation(ps, dom, kern, Tait(rho0=rho0, c=c, tension=tension), mu=mu, force=force,
                     gravity=[0.0, 0.0, -g],
                     wall=wall if wall is not None else ProximityRatioWall(),
                     n_threads=threads, dx=dx, **(sim_kwargs or {}))
    if on_sim is not None:
        on_sim(sim)
    sim.run(t_end=t_end - t_avg)
    vs = []
    while sim.time < t_end:
        sim.run(n_steps=5)
        f = sim.fluid_idx
        vs.append(-float(np.mean(sim.particles.v[f, 2])))
    f = sim.fluid_idx
    rho = sim.particles.rho[f]
    # Nusselt: mean velocity tau_w delta / (3 mu), with tau_w the weight per wall area and
    # delta the film's volume per area at its measured density
    tau_w = len(f) * m * g / (L * L)
    delta = len(f) * m / float(np.mean(rho)) / (L * L)
    u_mean = float(np.mean(vs))
    u_nusselt = tau_w * delta / (3.0 * mu)
    # the same for incompressible water of the film's mass (delta at rho0): the error of
    # the flux a given mass carries, which counts the film's compression; the mean density
    # is also low by the support cut at the free surface, which thickens a thin film's delta
    delta_rho0 = len(f) * m / rho0 / (L * L)
    u_rho0 = tau_w * delta_rho0 / (3.0 * mu)
    dev = np.abs(rho / rho0 - 1.0)
    return {
        "ratio": u_mean / u_nusselt, "u_mean": u_mean, "u_nusselt": u_nusselt,
        "ratio_rho0": u_mean / u_rho0, "u_nusselt_rho0": u_rho0, "delta_rho0": delta_rho0,
        "tau_wall": tau_w, "delta": delta, "g": g, "mu": mu, "c": c, "dx": dx,
        "rho_p99": float(np.percentile(dev, 99)), "rho_median": float(np.median(dev)),
        "steps": sim.step, "particles": len(ps), "wall_s": time.perf_counter() - t0,
        "u_series": vs, "n_bounced": int(getattr(sim.wall, "n_bounced", 0)),
        "profile": _profile(sim, H, dx),
    }


def _profile(sim: Simulation, H: float, dx: float) -> list[tuple[float, float]]:
    """(y [m], mean -v_z [m/s]) in bins of dx across the film."""
    ps, f = sim.particles, sim.fluid_idx
    y, u = ps.x[f, 1], -ps.v[f, 2]
    edges = np.arange(0.0, H + 2 * dx, dx)
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (y >= a) & (y < b)
        if sel.any():
            out.append((float(0.5 * (a + b)), float(u[sel].mean())))
    return out


def lattice_pressure(force: InteractionForce | None, spacing: float, *, dx: float,
                     c: float = 2.5, rho0: float = 1000.0, tension: str = "full",
                     kernel_cls: type[Kernel] = WendlandC2, n_neighbours: float = 40.0,
                     n: int = 10) -> float:
    """Mechanical pressure [Pa] of a periodic simple cubic lattice of ``spacing`` [m]
    (particle mass ρ0 dx³, support from ``dx``): tr(virial)/3V, a static sum."""
    from .analysis.stress import pair_virial

    n = max(n, math.ceil(2.4 * support_from_n(dx, n_neighbours) / spacing))
    L = n * spacing
    ps = ParticleSet.from_arrays(box_lattice([0, 0, 0], [L, L, L], spacing), rho0 * dx**3)
    sim = Simulation(ps, Domain([0, 0, 0], [L, L, L], [True] * 3),
                     _kernel(kernel_cls, dx, n_neighbours), Tait(rho0=rho0, c=c, tension=tension),
                     force=force, n_threads=1, dx=dx)
    sim.attach()
    return float(np.trace(pair_virial(sim).sum(axis=0)) / (3.0 * L**3))


def equilibrium_spacing(force: InteractionForce | None, *, dx: float, c: float = 2.5,
                        rho0: float = 1000.0, tension: str = "full",
                        kernel_cls: type[Kernel] = WendlandC2,
                        n_neighbours: float = 40.0, rtol: float = 1e-5) -> float:
    """Spacing [m] of the simple cubic lattice of zero mechanical pressure (bisection)."""
    kw = dict(dx=dx, c=c, rho0=rho0, tension=tension, kernel_cls=kernel_cls,
              n_neighbours=n_neighbours)
    lo, hi = 0.8 * dx, 1.05 * dx
    if lattice_pressure(force, hi, **kw) > 0:
        return hi
    while hi - lo > rtol * dx:
        mid = 0.5 * (lo + hi)
        if lattice_pressure(force, mid, **kw) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def shear_wave(force: InteractionForce | None, *, dx: float = 2e-4, nz: int = 20,
               nx: int = 10, nu: float = 1e-4, U: float = 1e-3, c: float = 2.5,
               rho0: float = 1000.0, tension: str = "full",
              kernel_cls: type[Kernel] = WendlandC2,
               n_neighbours: float = 40.0, spacing: float | None = None,
               viscous_times: float = 1.0, threads: int | None = None,
               sim_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Decay of v_x = U sin(kz) in a periodic box with the force on.

    The box is ``nx`` × ``nx`` × ``nz`` cells of the zero-pressure lattice (``spacing``
    [m], default :func:`equilibrium_spacing`); particle mass ρ0 dx³.  Runs for
    ``viscous_times`` × 1/(ν k²) and fits the decay rate of the mode amplitude.
    Returned: ``rate`` and ``analytic`` [1/s], their ratio, the amplitude at the end
    over its start, and the kinetic energy not in the mode at the end [J].
    """
    t0 = time.perf_counter()
    if spacing is None:
        spacing = equilibrium_spacing(force, dx=dx, c=c, rho0=rho0, tension=tension,
                                      kernel_cls=kernel_cls, n_neighbours=n_neighbours)
    nx = max(nx, math.ceil(2.4 * support_from_n(dx, n_neighbours) / spacing))
    L, Lz = nx * spacing, nz * spacing
    x = box_lattice([0, 0, 0], [L, L, Lz], spacing)
    m = rho0 * dx**3
    ps = ParticleSet.from_arrays(x, m)
    k = 2 * math.pi / Lz
    ps.v[:, 0] = U * np.sin(k * x[:, 2])
    sim = Simulation(ps, Domain([0, 0, 0], [L, L, Lz], [True] * 3),
                     _kernel(kernel_cls, dx, n_neighbours), Tait(rho0=rho0, c=c, tension=tension),
                     mu=rho0 * nu, force=force, n_threads=threads, dx=dx,
                     **(sim_kwargs or {}))
    sim.attach()
    # the fluid's kinematic viscosity at its actual density (the lattice may be compressed)
    analytic = rho0 * nu / float(np.mean(sim.particles.rho)) * k * k
    ts, amps = [0.0], [U]
    while sim.time < viscous_times / analytic:
        sim.run(n_steps=5)
        ts.append(sim.time)
        amps.append(2 * float(np.mean(sim.particles.v[:, 0] * np.sin(k * sim.particles.x[:, 2]))))
    a = np.asarray(amps)
    good = a > 0.05 * U
    rate = (-float(np.polyfit(np.asarray(ts)[good], np.log(a[good]), 1)[0])
            if good.sum() > 3 else math.nan)
    v = sim.particles.v
    mode = np.zeros_like(v)
    mode[:, 0] = a[-1] * np.sin(k * sim.particles.x[:, 2])
    return {
        "rate": rate, "analytic": analytic, "rate_ratio": rate / analytic,
        "amp_end": float(a[-1] / U), "amp_expected": math.exp(-viscous_times),
        "noise_ke": float(0.5 * m * np.sum((v - mode) ** 2)),
        "rho_p99": float(np.percentile(np.abs(sim.particles.rho / rho0 - 1), 99)),
        "spacing": spacing, "steps": sim.step, "particles": len(x),
        "wall_s": time.perf_counter() - t0,
    }


def yield_stress(taus: list[float], ratios: list[float], level: float = 0.95) -> float:
    """Smallest wall stress [Pa] at which the film flux reaches ``level`` × Nusselt.

    Linear interpolation in log τ between the two ladder points that bracket it; the
    lowest τ if the first point already reaches it (the yield stress is then below the
    ladder), and inf if no point does.
    """
    t = np.asarray(taus, dtype=float)
    r = np.asarray(ratios, dtype=float)
    order = np.argsort(t)
    t, r = t[order], r[order]
    ok = np.nonzero(r >= level)[0]
    if len(ok) == 0:
        return math.inf
    k = int(ok[0])
    if k == 0:
        return float(t[0])
    f = (level - r[k - 1]) / (r[k] - r[k - 1])
    return float(math.exp(math.log(t[k - 1]) + f * (math.log(t[k]) - math.log(t[k - 1]))))


def lattice_shear_strength(force: InteractionForce, h: float, spacing: float,
                           n_shift: int = 48) -> dict[str, float]:
    r"""Ideal shear strength [Pa] of the pair force on a simple cubic lattice.

    Two half-crystals of the lattice of ``spacing`` a [m] slide rigidly past each other
    along x on a (001) plane.  Their interaction energy per area is

    .. math:: \gamma(u) = \frac{1}{a^2}\sum_{n\ge1} n \sum_{p,q}
              U\Big(\sqrt{(pa+u)^2 + (qa)^2 + (na)^2}\Big),\qquad
              U(r) = s_{ff}\int_r^h f(r')\,dr'

    (n counts the pairs of layers n spacings apart), and the stress that resists the
    slide is dγ/du.  Its maximum over a period is the stress the lattice holds before
    it slips: the scale of the pair force's yield stress.  A structureless force
    (smooth on the scale of a) gives a flat γ(u) and no strength.  The SPH pressure
    is left out (it is a smooth density functional with a negligible corrugation at
    170 neighbours).  Returned: ``tau_max`` [Pa] and the corrugation ``gamma_range``
    [J/m²].
    """
    r = np.linspace(0.0, h, 20001)
    f = force.s_ff * np.asarray(force.shape(r, h), dtype=float)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(r))])
    U = cum[-1] - cum
    n = int(math.ceil(h / spacing)) + 1
    p = np.arange(-n - 1, n + 2) * spacing
    P, Q = np.meshgrid(p, p, indexing="ij")
    us = np.arange(n_shift) * spacing / n_shift
    gam = np.empty(n_shift)
    for k, u in enumerate(us):
        e = 0.0
        for nz in range(1, n + 1):
            d = np.sqrt((P + u) ** 2 + Q**2 + (nz * spacing) ** 2)
            e += nz * float(np.interp(d, r, U, right=0.0).sum())
        gam[k] = e / spacing**2
    # periodic central difference
    tau = (np.roll(gam, -1) - np.roll(gam, 1)) / (2.0 * spacing / n_shift)
    return {"tau_max": float(np.max(np.abs(tau))), "gamma_range": float(gam.max() - gam.min())}


def compressibility(sim: Simulation, surface: float = SURFACE_THRESHOLD) -> dict[str, float]:
    """How weakly compressible the fluid of ``sim`` is now.

    Returned: the median and 99th percentile of |ρ/ρ0 − 1| over all free fluid
    particles and over the *interior* ones, the 99th percentile of the compression
    max(ρ/ρ0 − 1, 0) over all free fluid (a cut support only lowers ρ, so this side
    reads the same with or without an interior: thin rivulets and drops have none),
    the 99th percentile of the dilation max(1 − ρ/ρ0, 0) over the interior (where a
    low density is not a cut support: a tension-free EOS lets a flowing bulk dilate),
    and the Mach number v_max/c.

    Summation density (Eq 6) puts every particle within h of a free surface below ρ0
    (its support is cut), by up to 50 %, whatever the compressibility, and no
    single-particle sum tells a cut support from an expanded one.  The interior is
    therefore geometric: a particle is at a free surface when it has fewer than
    ``surface`` × (the lattice count) neighbours within h, fluid and solid together
    (:mod:`pysph_frac.surface`), and interior when no surface particle lies within h
    of it.  Particles held by an inlet (its kinematic zone) and those past an outlet
    plane (its buffer) are boundary particles, not free fluid, and are left out of every
    statistic.
    """
    ps, fl = sim.particles, sim.nlist.fluid
    held = np.zeros(len(ps), dtype=bool)
    for src in sim.sources:
        if hasattr(src, "in_piston"):
            held |= src.in_piston(sim)
        if hasattr(src, "in_buffer"):
            held |= src.in_buffer(sim)
    free = ~held[fl.query]
    f = fl.query[free]
    empty = {"p99_all": 0.0, "median_all": 0.0, "p99_interior": 0.0,
             "median_interior": 0.0, "interior_fraction": 0.0, "p99_compression": 0.0,
             "p99_dilation_interior": 0.0, "mach": 0.0}
    if len(f) == 0:
        return empty
    at_surface = surface_flags(sim, surface)
    # interior: no surface particle (itself included) within h
    touched = _core.count_within(ps.x, fl.query, fl.offsets, fl.nbrs, sim.domain.cbox,
                                 sim.kernel.h, at_surface.view(np.uint8), sim.n_threads) > 0
    inner_row = ~touched & ~at_surface[fl.query]
    signed = ps.rho[f] / sim.eos.rho0 - 1.0
    dev = np.abs(signed)
    inner = inner_row[free]
    d_in = dev[inner] if inner.any() else np.zeros(1)
    dil_in = np.maximum(-signed[inner], 0.0) if inner.any() else np.zeros(1)
    vmax = float(np.sqrt(np.max(np.einsum("ij,ij->i", ps.v[f], ps.v[f]))))
    return {"p99_all": float(np.percentile(dev, 99)), "median_all": float(np.median(dev)),
            "p99_interior": float(np.percentile(d_in, 99)),
            "median_interior": float(np.median(d_in)),
            "interior_fraction": float(inner.mean()),
            "p99_compression": float(np.percentile(np.maximum(signed, 0.0), 99)),
            "p99_dilation_interior": float(np.percentile(dil_in, 99)),
            "mach": vmax / sim.eos.c}


def summation_reading(sim: Simulation, surface: float = SURFACE_THRESHOLD) -> dict[str, float]:
    """:func:`compressibility` with the summation density (Eq 6) of the current
    state in place of the particles' density (the same for a summation-density run)."""
    ps, fl = sim.particles, sim.nlist.fluid
    rho = ps.rho.copy()
    _core.summation_density(ps.x, ps.m, fl.query, fl.offsets, fl.nbrs, sim.ckernel,
                            sim.domain.cbox, rho, None, True, sim.n_threads)
    saved, ps.rho = ps.rho, rho
    try:
        return compressibility(sim, surface)
    finally:
        ps.rho = saved


class CompressibilityMonitor(Reporter):
    """Samples :func:`compressibility` every ``every_time`` [s] of simulated time.

    Writes ``compressibility.csv`` (one row per sample) and ``compressibility.json``
    (the largest value of each statistic over the samples at t >= ``startup`` [s], and
    over all samples), both atomically at every sample, so a stopped run keeps what it
    measured.  ``startup`` is the time a lattice start needs to stop ringing: the
    released lattice faces snap at speeds that scale with c and die out in about
    15 ms in the default fracture scene (docs/liquid.md).
    """

    FIELDS = ("t", "mach", "p99_compression", "p99_interior", "median_interior",
              "interior_fraction", "p99_all", "median_all", "p99_dilation_interior",
              "p99_interior_summation", "p99_compression_summation",
              "p99_dilation_interior_summation")
    #: the columns of a checkpoint that stores no field count (before the dilation);
    #: new fields are only ever appended
    FIELDS_UNNAMED = FIELDS[:8]

    def __init__(self, out_dir: Any, every_time: float = 2.5e-3, startup: float = 0.015) -> None:
        super().__init__(every_time, None)
        if not (math.isfinite(startup) and startup >= 0):
            raise ValueError(f"startup must be a finite time >= 0 s, got {startup}")
        self.out_dir = Path(out_dir)
        self.startup = float(startup)
        self.rows: list[list[float]] = []

    def due(self, sim: Simulation) -> bool:
        # the statistics read the neighbour list: after a source added or removed
        # particles it is stale until the next step, so the sample waits for that step
        return super().due(sim) and sim.nlist.valid

    def report(self, sim: Simulation) -> None:
        c = compressibility(sim)
        c["t"] = sim.time
        # the *_summation columns read the summation density (Eq 6) of the same state:
        # with the continuity density they show the voids and clusters of the
        # particles' arrangement, which a density that never sees a jump may hide
        cs = summation_reading(sim) if getattr(sim, "density", "") == "continuity" else c
        for k in ("p99_interior", "p99_compression", "p99_dilation_interior"):
            c[f"{k}_summation"] = cs[k]
        self.rows.append([float(c[k]) for k in self.FIELDS])
        self.out_dir.mkdir(parents=True, exist_ok=True)
        with atomic_write(self.out_dir / "compressibility.csv") as f:
            f.write(",".join(self.FIELDS) + "\n")
            for r in self.rows:
                f.write(",".join(f"{v:.6g}" for v in r) + "\n")
        write_json_atomic(self.out_dir / "compressibility.json", self.aggregate(sim))

    def aggregate(self, sim: Simulation) -> dict[str, Any]:
        arr = np.asarray(self.rows, dtype=float).reshape(-1, len(self.FIELDS))
        late = arr[arr[:, 0] >= self.startup * (1 - 1e-9)]
        out: dict[str, Any] = {"c_m_s": sim.eos.c, "startup_s": self.startup,
                               "samples": len(arr), "samples_after_startup": len(late)}
        def top(col):   # NaN: a column a resumed run's earlier samples did not have
            col = col[np.isfinite(col)]
            return float(col.max()) if len(col) else None
        for i, k in enumerate(self.FIELDS[1:], start=1):
            out[f"max_{k}"] = top(arr[:, i])
            out[f"max_{k}_after_startup"] = top(late[:, i])
        return out

    def state(self) -> dict[str, Any]:
        st = super().state()
        st["rows"] = [v for r in self.rows for v in r]   # flat: checkpoint attrs are flat lists
        st["n_fields"] = len(self.FIELDS)   # new fields are appended: a count says which
        return st

    def restore(self, st: dict[str, Any]) -> None:
        super().restore(st)
        flat = [float(v) for v in st.get("rows", [])]
        n = int(st.get("n_fields", len(self.FIELDS_UNNAMED)))
        names = self.FIELDS[:n]
        col = {k: names.index(k) for k in self.FIELDS if k in names}
        self.rows = [[r[col[k]] if k in col else math.nan for k in self.FIELDS]
                     for r in (flat[i:i + n] for i in range(0, len(flat) - n + 1, n))]
