r"""Calibration of the pairwise-force strengths s_ff and s_sf (physics.md §5, §12 B4/B6).

The mean-field relations

.. math:: \sigma = \lambda\, s_{ff}\, n_0^2, \qquad
          \cos\theta_0 = 2\frac{s_{sf}}{s_{ff}} - 1

assume a structureless fluid (g(r) = 1).  The SPH particle fluid is strongly
structured at the scale of the force range (h ≈ 3.4 Δx), so both are only
starting points: this module *measures* σ and θ at the chosen resolution and
corrects s_ff and s_sf.

- σ is measured mechanically on a planar film (Kirkwood-Buff stress anisotropy,
  :func:`pysph_frac.analysis.slab_surface_tension`) and checked against Laplace's
  law in free droplets, where the interior mechanical pressure must be 2σ/R.
- θ is measured on sessile drops on a flat particle wall by fitting a sphere to
  the free-surface particles away from the wall.

Relaxation runs use a large "settling" viscosity: equilibrium (σ, θ) does not
depend on μ, and a large μ damps capillary oscillations in a few capillary times.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .analysis import droplet_state, slab_surface_tension
from .domain import Domain
from .eos import Tait
from .forces import PairwiseForce2019, s_sf_for_contact_angle
from .geometry import box_lattice, n_wall_layers, parallel_plates, sphere_lattice
from .geometry.lattice import spherical_cap_lattice, spherical_cap_params
from .kernels import WendlandC2, support_from_n
from .particles import FLUID, SOLID, ParticleSet
from .simulation import Simulation
from .walls import ProximityRatioWall

log = logging.getLogger(__name__)


@dataclass
class Resolution:
    """Numerical set-up shared by calibration runs.

    dx [m], n_neighbours (h = n^(1/3) dx), c [m/s], rho0 [kg/m^3], mu_settle [Pa s]
    (relaxation viscosity), threads.
    """

    dx: float = 2e-4
    n_neighbours: float = 40.0
    c: float = 2.5
    rho0: float = 1000.0
    mu_settle: float = 0.3
    threads: int | None = None

    @property
    def h(self) -> float:
        return support_from_n(self.dx, self.n_neighbours)

    @property
    def n0(self) -> float:
        return 1.0 / self.dx**3

    @property
    def mass(self) -> float:
        return self.rho0 * self.dx**3


def mean_field_s_ff(sigma: float, res: Resolution) -> float:
    """s_ff [N] from σ = λ s_ff n0² for the 2019 force shape."""
    lam = PairwiseForce2019(s_ff=1.0).lambda_coefficient(res.h)
    return sigma / (lam * res.n0**2)


def _settle_time(length: float, sigma_guess: float, rho0: float) -> float:
    """A capillary time sqrt(rho L^3 / sigma) [s]."""
    return math.sqrt(rho0 * length**3 / max(sigma_guess, 1e-6))


def _run_average(sim: Simulation, t_settle: float, t_avg: float, every: int,
                 measure) -> np.ndarray:
    sim.run(t_end=t_settle)
    vals = []
    t_stop = t_settle + t_avg
    while sim.time < t_stop:
        sim.run(n_steps=every)
        vals.append(measure(sim))
    return np.asarray(vals, dtype=float)


def measure_slab_sigma(s_ff: float, res: Resolution, thickness: int = 16, width: int = 10,
                       n_capillary: float = 6.0) -> tuple[float, float]:
    """σ [N/m] and its standard error on a periodic planar film.

    The film (``thickness`` lattice layers, ``width``² cross-section) relaxes for
    half of ``n_capillary`` capillary times of its thickness, then the
    Kirkwood-Buff σ is averaged over the other half.  The error is the standard
    error from 4 consecutive blocks of samples (block averaging absorbs the
    correlation between neighbouring samples).
    """
    dx, h = res.dx, res.h
    L = width * dx
    H = thickness * dx
    x = box_lattice([0, 0, 0], [L, L, H], dx)
    ps = ParticleSet.from_arrays(x, res.mass)
    dom = Domain([0, 0, -4 * h], [L, L, H + 4 * h], [True, True, False])
    sim = Simulation(ps, dom, WendlandC2(h=h), Tait(rho0=res.rho0, c=res.c), mu=res.mu_settle,
                     force=PairwiseForce2019(s_ff=s_ff), n_threads=res.threads, dx=dx)
    tc = _settle_time(H, 0.1, res.rho0)
    vals = _run_average(sim, 0.5 * n_capillary * tc, 0.5 * n_capillary * tc, 10,
                        lambda s: slab_surface_tension(s, 2))
    blocks = np.array([b.mean() for b in np.array_split(vals, 4)])
    return float(vals.mean()), float(blocks.std(ddof=1) / 2.0)


def measure_droplet(radius_dx: float, s_ff: float, res: Resolution,
                    n_capillary: float = 5.0) -> dict[str, float]:
    """Free droplet (g = 0) of initial radius ``radius_dx`` lattice spacings.

    Returns :func:`pysph_frac.analysis.droplet_state` time-averaged over the second
    half of the run, plus ``sigma_laplace`` = p_mech R / 2 [N/m] (Laplace's law
    with zero outside pressure) and its standard error.
    """
    dx, h = res.dx, res.h
    R0 = radius_dx * dx
    x = sphere_lattice([0, 0, 0], R0, dx)
    ps = ParticleSet.from_arrays(x, res.mass)
    L = R0 + 6 * h
    sim = Simulation(ps, Domain([-L] * 3, [L] * 3, [False] * 3), WendlandC2(h=h),
                     Tait(rho0=res.rho0, c=res.c), mu=res.mu_settle,
                     force=PairwiseForce2019(s_ff=s_ff), n_threads=res.threads, dx=dx)
    tc = _settle_time(R0, 0.1, res.rho0)
    states: list[dict[str, Any]] = []

    def measure(s: Simulation) -> float:
        st = droplet_state(s)
        states.append(st)
        return st["p_mech"] * st["R"] / 2.0

    sig = _run_average(sim, 0.5 * n_capillary * tc, 0.5 * n_capillary * tc, 20, measure)
    blocks = np.array([b.mean() for b in np.array_split(sig, 4)])
    out = {k: float(np.mean([s[k] for s in states]))
           for k in ("R", "p_mech", "p_eos", "rho_core", "asphericity")}
    out["sigma_laplace"] = float(sig.mean())
    out["sigma_laplace_err"] = float(blocks.std(ddof=1) / 2.0)
    out["com_drift"] = float(np.linalg.norm(np.asarray(states[-1]["com"])))
    out["radius_dx"] = radius_dx
    return out


def fit_cap_angle(x: np.ndarray, rho: np.ndarray, wall_z: float, h: float,
                  surface_fraction: float = 0.9) -> tuple[float, float, float]:
    """Contact angle [deg] of a sessile drop from a sphere fit to its free surface.

    Surface particles are those with density below ``surface_fraction`` × the
    median; only those farther than 1.5 h from the wall plane ``wall_z`` are fitted
    (the contact-line region is diffuse).  Returns (θ, sphere radius, centre z).
    cos θ = (wall_z − z_c)/R_s for a cap above the plane.
    """
    surf = (rho < surface_fraction * np.median(rho)) & (x[:, 2] > wall_z + 1.5 * h)
    p = x[surf]
    if len(p) < 10:
        raise ValueError("too few surface particles to fit a cap")
    A = np.hstack([2 * p, np.ones((len(p), 1))])
    b = np.einsum("ij,ij->i", p, p)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = sol[:3]
    Rs = math.sqrt(sol[3] + c @ c)
    cos_t = np.clip((wall_z - c[2]) / Rs, -1.0, 1.0)
    return math.degrees(math.acos(cos_t)), Rs, float(c[2])


def measure_contact_angle(s_ff: float, s_sf: float, res: Resolution, volume_dx3: float = 1500.0,
                          theta_init: float | None = None, n_capillary: float = 6.0
                          ) -> dict[str, float]:
    """Static contact angle [deg] of a sessile drop on a flat 3-layer particle wall, g = 0.

    The drop (``volume_dx3`` lattice cells of fluid) starts as a spherical cap at
    ``theta_init`` (default: the mean-field angle) and relaxes for n_capillary/2
    capillary times; θ is averaged over the second half.
    """
    dx, h = res.dx, res.h
    if theta_init is None:
        ratio = min(max(s_sf / s_ff, 0.0), 1.0)
        theta_init = math.degrees(math.acos(min(max(2 * ratio - 1, -0.95), 0.95)))
    V = volume_dx3 * dx**3
    Rs, Hc = spherical_cap_params(V, math.radians(theta_init))
    # lateral size: room for the base of the flattest drop expected (25 deg) plus
    # more than h between the drop and its periodic image
    r25, _ = spherical_cap_params(V, math.radians(25.0))
    n_lat = int(math.ceil((2 * r25 * math.sin(math.radians(25.0)) + 3 * h) / dx))
    Lx = n_lat * dx
    layers = n_wall_layers(h, dx)
    top = Hc + 4 * h + 2 * Rs
    solid, gap_lo, _ = parallel_plates([0, 0, 0], [Lx, Lx, 1.0], dx, dx, 2, layers,
                                       center=0.5 * dx)
    solid = solid[solid[:, 2] < gap_lo]  # lower plate only; interface at z = 0
    cap = spherical_cap_lattice([0.5 * Lx + 0.5 * dx, 0.5 * Lx + 0.5 * dx, 0.0], Rs, Hc, 2, dx)
    ps = ParticleSet.from_arrays(cap, res.mass)
    ps.add(solid, res.mass, SOLID)
    dom = Domain([0, 0, -layers * dx - h], [Lx, Lx, top], [True, True, False])
    sim = Simulation(ps, dom, WendlandC2(h=h), Tait(rho0=res.rho0, c=res.c), mu=res.mu_settle,
                     force=PairwiseForce2019(s_ff=s_ff, s_sf=s_sf), wall=ProximityRatioWall(),
                     n_threads=res.threads, dx=dx)
    tc = _settle_time(Rs, 0.1, res.rho0)

    def measure(s: Simulation) -> float:
        f = s.particles.phase == FLUID
        return fit_cap_angle(s.particles.x[f], s.particles.rho[f], 0.0, h)[0]

    th = _run_average(sim, 0.5 * n_capillary * tc, 0.5 * n_capillary * tc, 20, measure)
    blocks = np.array([b.mean() for b in np.array_split(th, 4)])
    return {"theta_deg": float(th.mean()), "theta_err_deg": float(blocks.std(ddof=1) / 2.0),
            "s_ff": s_ff, "s_sf": s_sf, "ratio": s_sf / s_ff, "volume_dx3": volume_dx3,
            "n_fluid": int(sim.particles.n_fluid), "bounced": int(sim.wall.n_bounced)}


@dataclass
class CalibrationResult:
    """Calibrated strengths with the measurements behind them (SI units)."""

    sigma_target: float
    theta_target: float
    dx: float
    h: float
    c: float
    s_ff: float
    s_sf: float
    s_ff_mean_field: float
    s_sf_mean_field: float
    sigma_measured: float
    sigma_err: float
    theta_measured: float | None = None
    theta_err: float | None = None
    iterations: list[dict[str, Any]] = field(default_factory=list)
    laplace: list[dict[str, Any]] = field(default_factory=list)
    contact: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)


def calibrate(sigma: float = 0.0728, theta: float = 65.0, res: Resolution | None = None,
              ratios: tuple[float, ...] = (0.6, 0.75, 0.9), laplace_radii: tuple[float, ...]
              = (), verify: bool = True, sigma_rtol: float = 0.03, max_iter: int = 4
              ) -> CalibrationResult:
    """Find s_ff [N] giving σ [N/m] and s_sf [N] giving θ [deg] at resolution `res`.

    1. s_ff: start from the mean field, measure σ on a film, update s_ff by the
       secant rule on log σ(log s_ff) until |σ/σ_target − 1| < sigma_rtol.
    2. Optional Laplace check on free droplets of the given radii (in dx).
    3. s_sf: measure θ on sessile drops for s_sf/s_ff in `ratios`, interpolate
       cos θ linearly in the ratio to the target, and (verify=True) measure θ again
       with the interpolated ratio.
    """
    res = res or Resolution()
    s0 = mean_field_s_ff(sigma, res)
    out = CalibrationResult(sigma, theta, res.dx, res.h, res.c, s0, 0.0, s0,
                            s_sf_for_contact_angle(s0, theta), math.nan, math.nan)
    pts: list[tuple[float, float]] = []
    s = s0
    for _ in range(max_iter):
        sig, err = measure_slab_sigma(s, res)
        pts.append((s, sig))
        out.iterations.append({"s_ff": s, "sigma": sig, "sigma_err": err})
        log.info("calibration: s_ff=%.4g N -> sigma=%.4g +- %.2g N/m", s, sig, err)
        out.s_ff, out.sigma_measured, out.sigma_err = s, sig, err
        if abs(sig / sigma - 1.0) < sigma_rtol:
            break
        if len(pts) == 1:
            s = s * sigma / sig
        else:
            (s1, g1), (s2, g2) = pts[-2], pts[-1]
            slope = (math.log(g2) - math.log(g1)) / (math.log(s2) - math.log(s1))
            s = math.exp(math.log(s2) + (math.log(sigma) - math.log(g2)) / slope)
    for r in laplace_radii:
        d = measure_droplet(r, out.s_ff, res)
        out.laplace.append(d)
        log.info("Laplace: R=%.3g m p_mech=%.4g Pa -> sigma=%.4g", d["R"], d["p_mech"],
                 d["sigma_laplace"])
    if ratios:
        cos_pts = []
        for q in ratios:
            m = measure_contact_angle(out.s_ff, q * out.s_ff, res)
            out.contact.append(m)
            cos_pts.append((q, math.cos(math.radians(m["theta_deg"]))))
            log.info("contact angle: s_sf/s_ff=%.3f -> theta=%.1f +- %.1f deg", q,
                     m["theta_deg"], m["theta_err_deg"])
        q_arr = np.array([p[0] for p in cos_pts])
        c_arr = np.array([p[1] for p in cos_pts])
        slope, icpt = np.polyfit(q_arr, c_arr, 1)
        q_star = (math.cos(math.radians(theta)) - icpt) / slope
        out.s_sf = float(q_star * out.s_ff)
        if verify:
            m = measure_contact_angle(out.s_ff, out.s_sf, res)
            m["verification"] = True
            out.contact.append(m)
            out.theta_measured, out.theta_err = m["theta_deg"], m["theta_err_deg"]
    return out
