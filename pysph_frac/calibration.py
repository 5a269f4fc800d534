r"""Calibration of the pairwise-force strengths s_ff and s_sf (docs/model.md §5, §12 B4/B6).

The mean-field relations

.. math:: \sigma = \lambda\, s_{ff}\, n_0^2, \qquad
          \cos\theta_0 = 2\frac{s_{sf}}{s_{ff}} - 1

assume a structureless fluid (g(r) = 1).  At rest the PF-SPH particles are
strongly ordered at the scale of the force range (h ≈ 3.4 Δx), so both
relations are only starting points: this module *measures* σ and θ at the
chosen resolution and corrects s_ff and s_sf.  docs/calibration.md has the
numbers.

What the measurements found, and how the protocols below deal with it:

- **The settled particle fluid is solid-like.**  With the large settling
  viscosity the particles freeze into a layered, lattice-like packing that can
  carry a residual (elastic) stress of order 10 Pa, comparable to the Laplace
  pressure 2σ/R of a drop of 10 Δx.  Time averages of a settled state therefore
  do not reduce the scatter; independent *configurations* do.  Every
  measurement is repeated over seeds (random lattice orientation / offset /
  jitter) and its error is the standard error over seeds.
- **Film (Kirkwood-Buff).**  A film cut from the Δx lattice is compressed only
  along its normal (the periodic cross-section is fixed), so its interior keeps
  an anisotropic stress p_T - p_N ≈ +10 Pa that enters the KB integral times the
  film thickness (σ then depends on the thickness and on the start: 0.015-0.12
  N/m for one s_ff).  :func:`measure_slab_sigma` therefore builds the film on
  the simple cubic lattice of zero mechanical pressure, so the interior is
  stress-free (checked: p_T - p_N is returned), and σ no longer depends on the
  thickness.
- **Laplace (free drops).**  σ_R = p_mech R/2 with the mechanical (virial)
  pressure of the core and zero outside pressure; rotated lattice balls give
  independent configurations.
- **Contact angle.**  Contact lines on the particle wall show a wide
  hysteresis (a drop started below its angle stays pinned), so the calibrated
  angle is the advancing static angle of a drop that spreads from 100°; see
  :func:`measure_contact_angle`.

Tiers (:func:`calibrate`'s ``tier``): the full tier runs these protocols at their
defaults; the quick tier (QUICK_TIER) runs them shorter, so its uncertainties add the
quick-vs-full difference measured at the same settings (:func:`quick_error_model`).
:class:`CalibrationProgress` shows the progress of either with an ETA
(docs/calibration.md §5).
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import asdict, dataclass, field
from functools import cache
from importlib import resources
from typing import Any, TextIO

import numpy as np

from . import liquid
from .analysis.contact import fit_cap_angle
from .analysis.stress import droplet_state, pair_virial
from .domain import Domain
from .eos import Tait
from .forces import InteractionForce, s_sf_for_contact_angle
from .geometry import box_lattice, n_wall_layers, parallel_plates
from .geometry.lattice import spherical_cap_lattice, spherical_cap_params
from .integrators import ModifiedVelocityVerlet
from .kernels import WendlandC2, support_from_n
from .particles import FLUID, SOLID, ParticleSet
from .registry import lookup
from .simulation import Simulation
from .walls import ProximityRatioWall

log = logging.getLogger(__name__)


@dataclass
class Resolution:
    """Numerical set-up shared by calibration runs.

    dx [m], n_neighbours (h = n^(1/3) dx), c [m/s], rho0 [kg/m^3], mu_settle [Pa s]
    (relaxation viscosity of films and free drops), threads, the registry name of
    the pairwise-force shape (``force_model``) whose strengths are calibrated, and the
    EOS's ``tension`` ("none", "full" or "bulk", :class:`pysph_frac.eos.Tait`), the
    ``density`` model (``Simulation(density=...)``) and, with the continuity density,
    its ``density_diffusion`` δ and ``density_diffusion_form``.  The defaults are the
    paper's settings; :func:`resolution_of` gives a preset's.
    """

    dx: float = 2e-4
    n_neighbours: float = 40.0
    c: float = 2.5
    rho0: float = 1000.0
    mu_settle: float = 0.3
    threads: int | None = None
    force_model: str = "shigorina2019"
    tension: str = "full"
    density: str = "summation"
    density_diffusion: float = 0.1
    density_diffusion_form: str = "balanced"

    def force(self, s_ff: float, s_sf: float = 0.0) -> InteractionForce:
        """The calibrated force shape with strengths s_ff, s_sf [N]."""
        return lookup("force", self.force_model, "force.model")(s_ff=s_ff, s_sf=s_sf)

    @property
    def h(self) -> float:
        return support_from_n(self.dx, self.n_neighbours)

    @property
    def n0(self) -> float:
        return 1.0 / self.dx**3

    @property
    def mass(self) -> float:
        return self.rho0 * self.dx**3


#: resolution [m] and fluid strength [N] at which the protocol times and the annealing kick
#: were chosen (water, docs/calibration.md).  At another dx every protocol time is scaled by
#: dx / REF_DX, so that a protocol takes the same number of steps (dt ∝ h/c ∝ dx) and a
#: contact line moving at ~σ/μ crosses the same number of cells; the kick is scaled with the
#: cohesion velocity sqrt(s_ff / (ρ0 dx²)).  At REF_DX the factors are exactly 1.
REF_DX = 2e-4
REF_S_FF = 1.5e-5
REF_RHO0 = 1000.0


def protocol_time(t: float, res: Resolution) -> float:
    """A protocol time [s] chosen at REF_DX, scaled to the resolution ``res``."""
    return t * (res.dx / REF_DX)


def mean_field_s_ff(sigma: float, res: Resolution) -> float:
    """s_ff [N] from σ = λ s_ff n0² for the resolution's force shape (docs/model.md §5)."""
    lam = res.force(1.0).lambda_coefficient(res.h)
    return sigma / (lam * res.n0**2)


def mean_field_sigma(s_ff: float, res: Resolution) -> float:
    """σ [N/m] of the mean field for s_ff [N]."""
    return res.force(s_ff).mean_field_surface_tension(res.h, res.n0)


def _sim(ps: ParticleSet, dom: Domain, res: Resolution, s_ff: float, s_sf: float = 0.0,
         mu: float | None = None, wall: Any = None) -> Simulation:
    eos = Tait(rho0=res.rho0, c=res.c, tension=res.tension)
    return Simulation(ps, dom, WendlandC2(h=res.h), eos,
                      mu=res.mu_settle if mu is None else mu,
                      force=res.force(s_ff, s_sf), wall=wall,
                      n_threads=res.threads, dx=res.dx, density=res.density,
                      density_diffusion=res.density_diffusion,
                      density_diffusion_form=res.density_diffusion_form)


def _mean_err(vals: Sequence[float]) -> tuple[float, float]:
    """Mean and standard error over independent samples (seeds); 0 for one sample."""
    v = np.asarray(vals, dtype=float)
    if len(v) < 2:
        return float(v.mean()), 0.0
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v)))


#: steps between two progress updates from inside a calibration run (a float division and
#: a clock read: negligible against a step of milliseconds)
PROGRESS_EVERY = 10

#: a measurement's progress hook: (fraction of the measurement done, what runs now)
ProgressHook = Callable[[float, str], None]


def _sample(sim: Simulation, t_settle: float, t_avg: float, every: int,
            measure: Callable[[Simulation], Any],
            on_time: Callable[[float], None] | None = None) -> list[Any]:
    """Run to t_settle, then call measure every `every` steps until t_settle + t_avg;
    ``on_time(sim.time)`` every PROGRESS_EVERY steps and once at the end."""
    if on_time is not None:
        sim.add_callback(PROGRESS_EVERY, lambda s: on_time(s.time))
    sim.run(t_end=t_settle)
    out = [measure(sim)]
    while sim.time < t_settle + t_avg:
        sim.run(n_steps=every)
        out.append(measure(sim))
    if on_time is not None:
        on_time(sim.time)
    return out


def _run_hook(on_progress: ProgressHook | None, k: int, n: int, t_end: float,
              detail: str) -> Callable[[float], None] | None:
    """The _sample hook of run k of n (equal costs) of a measurement, each to t_end [s]."""
    if on_progress is None:
        return None

    def hook(t: float) -> None:
        on_progress((k + min(t / t_end, 1.0)) / n, detail)
    return hook


# -- film: Kirkwood-Buff ------------------------------------------------------------------
def _film_state(sim: Simulation, area: float, margin: float) -> dict[str, float]:
    """KB σ of the whole film and the stress / density of its interior."""
    ps = sim.particles
    f = ps.phase == FLUID
    w = pair_virial(sim)[f]
    z = ps.x[f, 2]
    wt = w.sum(axis=0)
    sigma = (wt[2, 2] - 0.5 * (wt[0, 0] + wt[1, 1])) / (2.0 * area)
    zc = 0.5 * (z.max() + z.min())
    core = np.abs(z - zc) < 0.5 * (z.max() - z.min()) - margin
    vol = (ps.m / ps.rho)[f]
    if core.sum() == 0:
        return {"sigma": float(sigma), "p_n": math.nan, "p_t": math.nan,
                "rho_core": math.nan, "thickness": math.nan}
    vc = vol[core].sum()
    return {
        "sigma": float(sigma),
        "p_n": float(w[core, 2, 2].sum() / vc),
        "p_t": float(0.5 * (w[core, 0, 0] + w[core, 1, 1]).sum() / vc),
        "rho_core": float(ps.rho[f][core].mean()),
        # Gibbs thickness: fluid volume at the core density over the area
        "thickness": float(f.sum() * ps.m[f].mean() / ps.rho[f][core].mean() / area),
    }


def _film_sim(s_ff: float, res: Resolution, thickness: int, width: int, spacing: float,
              perturb: float, seed: int) -> tuple[Simulation, float]:
    L = width * spacing
    H = thickness * spacing
    x = box_lattice([0, 0, 0], [L, L, H], spacing)
    if perturb > 0:
        x += np.random.default_rng(seed).uniform(-perturb, perturb, x.shape) * spacing
    # a continuity density starts at the lattice's own density (its zero-pressure
    # state), surface layers included: a cut support is no deficit there
    ps = ParticleSet.from_arrays(x, res.mass, rho=res.mass / spacing**3)
    h = res.h
    dom = Domain([0, 0, -4 * h], [L, L, H + 4 * h], [True, True, False])
    return _sim(ps, dom, res, s_ff), L * L


def lattice_pressure(s_ff: float, res: Resolution, spacing: float, n: int = 10) -> float:
    """Mechanical pressure [Pa] of the perfect simple cubic lattice of ``spacing`` [m]
    with the resolution's force at strength s_ff [N]
    (:func:`pysph_frac.liquid.lattice_pressure`)."""
    return liquid.lattice_pressure(res.force(s_ff), spacing, dx=res.dx, c=res.c, rho0=res.rho0,
                                   tension=res.tension, n_neighbours=res.n_neighbours, n=n)


def zero_pressure_spacing(s_ff: float, res: Resolution, rtol: float = 1e-5) -> float:
    """Spacing [m] of the simple cubic lattice whose mechanical pressure is zero.

    The cohesion of the pairwise force compresses the fluid until the EOS
    pressure balances it (5.5 % at s_ff = 6e-6 N, 12.5 % at 1.5e-5 N for
    c = 2.5 m/s); a settled film interior is this lattice
    (:func:`pysph_frac.liquid.equilibrium_spacing`, a bisection on static sums).
    """
    return liquid.equilibrium_spacing(res.force(s_ff), dx=res.dx, c=res.c, rho0=res.rho0,
                                      tension=res.tension, n_neighbours=res.n_neighbours, rtol=rtol)


#: film protocol times [s] at REF_DX (measure_slab_sigma): settle, then average
FILM_T_SETTLE = 0.06
FILM_T_AVG = 0.02


def measure_slab_sigma(s_ff: float, res: Resolution, thickness: int = 16, width: int = 10,
                       seeds: Sequence[int] = (1, 2, 3), t_settle: float | None = None,
                       t_avg: float | None = None, perturb: float = 0.1,
                       spacing: float | None = None,
                       on_progress: ProgressHook | None = None) -> dict[str, Any]:
    """σ [N/m] of a periodic planar film (Kirkwood-Buff), mean ± standard error over seeds.

    .. math:: \\sigma = \\frac{1}{2A}\\sum_i \\Big[W_{i,zz} - \\tfrac12(W_{i,xx}+W_{i,yy})\\Big]

    The film (``thickness`` × ``width``² particles) is built on the simple cubic
    lattice of zero mechanical pressure (:func:`zero_pressure_spacing`, unless
    ``spacing`` [m] is given), so that its interior ends stress-free and
    isotropic; each seed jitters the lattice by ±``perturb`` spacings.  (On the
    Δx lattice the film can only contract along its normal and keeps an
    interior p_T − p_N of ±10-25 Pa, which moves the KB σ by up to a factor 3.)
    After ``t_settle`` [s] (default 0.06 s × dx/REF_DX) the KB σ is averaged over
    ``t_avg`` [s] (default 0.02 s × dx/REF_DX).  Returned: ``sigma``,
    ``sigma_err`` (standard error over seeds),
    per-seed values, ``p_aniso`` = p_T − p_N of the interior [Pa] (≈ 0 when the
    interior is stress-free; ½ p_aniso × thickness, returned as ``aniso_bias``,
    is the size of the error it could cause), ``rho_bulk`` = ρ0 Δx³/a³, the
    spacing a and the wall time.  ``on_progress(fraction, detail)`` is called every
    PROGRESS_EVERY steps (:class:`CalibrationProgress`).
    """
    t0 = time.perf_counter()
    t_settle = protocol_time(FILM_T_SETTLE, res) if t_settle is None else t_settle
    t_avg = protocol_time(FILM_T_AVG, res) if t_avg is None else t_avg
    a = zero_pressure_spacing(s_ff, res) if spacing is None else spacing
    rho_bulk = res.mass / a**3
    width = max(width, math.ceil(2.4 * res.h / a))   # periodic sides >= 2 (h + skin)
    per_seed = []
    for i, seed in enumerate(seeds):
        sim, area = _film_sim(s_ff, res, thickness, width, a, perturb, seed)
        vals = _sample(sim, t_settle, t_avg, 20,
                       lambda s, area=area: _film_state(s, area, 1.5 * res.h),
                       _run_hook(on_progress, i, len(seeds), t_settle + t_avg, f"seed {seed}"))
        per_seed.append({k: float(np.mean([v[k] for v in vals])) for k in vals[0]}
                        | {"seed": int(seed), "n_samples": len(vals)})
        log.info("film s_ff=%.4g N seed %d: sigma=%.4g N/m, p_T-p_N=%.3g Pa", s_ff, seed,
                 per_seed[-1]["sigma"], per_seed[-1]["p_t"] - per_seed[-1]["p_n"])
    sig, err = _mean_err([p["sigma"] for p in per_seed])
    aniso = float(np.mean([p["p_t"] - p["p_n"] for p in per_seed]))
    thick = float(np.mean([p["thickness"] for p in per_seed]))
    return {"s_ff": s_ff, "sigma": sig, "sigma_err": err, "p_aniso": aniso,
            "aniso_bias": 0.5 * aniso * thick, "rho_bulk": float(rho_bulk),
            "thickness_layers": thickness, "width_layers": width, "spacing": a,
            "t_settle": t_settle, "t_avg": t_avg, "seeds": per_seed,
            "wall_s": time.perf_counter() - t0}


# -- free drops: Laplace ------------------------------------------------------------------------
def rotated_ball(radius: float, dx: float, seed: int) -> np.ndarray:
    """Lattice points within ``radius`` of the origin [m].

    seed 0: the axis-aligned lattice with a node at the centre
    (:func:`pysph_frac.geometry.sphere_lattice`); seed > 0: the lattice shifted by a
    random sub-cell offset and turned by a random rotation (scipy), so each seed
    is a different configuration of the same drop.
    """
    rng = np.random.default_rng(seed)
    m = int(math.ceil(1.8 * radius / dx)) + 2
    k = np.arange(-m, m + 1) * dx
    g = np.stack(np.meshgrid(k, k, k, indexing="ij"), axis=-1).reshape(-1, 3)
    if seed:
        from scipy.spatial.transform import Rotation

        g = g + rng.uniform(-0.5, 0.5, 3) * dx
        g = Rotation.random(random_state=seed).apply(g)
    return g[np.einsum("ij,ij->i", g, g) <= radius * radius * (1 + 1e-9)]


def droplet_sim(radius_dx: float, s_ff: float, res: Resolution, seed: int = 0) -> Simulation:
    """A free drop (g = 0) of radius ``radius_dx`` Δx in an open box (see :func:`rotated_ball`)."""
    dx, h = res.dx, res.h
    R0 = radius_dx * dx
    ps = ParticleSet.from_arrays(rotated_ball(R0, dx, seed), res.mass)
    L = R0 + 6 * h
    return _sim(ps, Domain([-L] * 3, [L] * 3, [False] * 3), res, s_ff)


def measure_droplet(radius_dx: float, s_ff: float, res: Resolution,
                    seeds: Sequence[int] = (1, 2, 3), t_settle: float = 0.04,
                    t_avg: float = 0.01,
                    on_progress: ProgressHook | None = None) -> dict[str, Any]:
    """Laplace σ of a free drop (g = 0) of initial radius ``radius_dx`` Δx.

    σ_R = p_mech R/2: Laplace's law with zero outside pressure and p_mech the
    mechanical (virial) pressure of the core (particles deeper than h below the
    surface, :func:`pysph_frac.analysis.droplet_state`), R the volume-equivalent
    radius.  Averaged over ``t_avg`` after ``t_settle``, then over seeds
    (configurations, :func:`rotated_ball`).  Also returned: asphericity
    (largest/smallest principal radius of gyration; mean and max over seeds),
    the centre-of-mass displacement [m] (the drop starts at rest, so momentum
    conservation keeps it at 0) and the EOS pressure of the core.  ``on_progress``: as
    for :func:`measure_slab_sigma`.
    """
    t0 = time.perf_counter()
    per_seed = []
    for i, seed in enumerate(seeds):
        sim = droplet_sim(radius_dx, s_ff, res, seed)
        x0 = np.average(sim.particles.x, axis=0, weights=sim.particles.m)
        states = _sample(sim, t_settle, t_avg, 20, droplet_state,
                         _run_hook(on_progress, i, len(seeds), t_settle + t_avg,
                                   f"seed {seed}"))
        sig = [s["p_mech"] * s["R"] / 2.0 for s in states]
        com = np.asarray(states[-1]["com"]) - x0
        per_seed.append({
            "seed": int(seed), "n": int(len(sim.particles)),
            "sigma": float(np.mean(sig)),
            "R": float(np.mean([s["R"] for s in states])),
            "p_mech": float(np.mean([s["p_mech"] for s in states])),
            "p_eos": float(np.mean([s["p_eos"] for s in states])),
            "rho_core": float(np.mean([s["rho_core"] for s in states])),
            "asphericity": float(states[-1]["asphericity"]),
            "com_drift": float(np.linalg.norm(com)),
            "momentum": float(np.linalg.norm(sim.total_momentum())),
            "kinetic_energy": sim.kinetic_energy(),
        })
        log.info("drop R0=%g dx seed %d: R=%.4g m p_mech=%.4g Pa sigma=%.4g N/m asph=%.3f",
                 radius_dx, seed, per_seed[-1]["R"], per_seed[-1]["p_mech"],
                 per_seed[-1]["sigma"], per_seed[-1]["asphericity"])
    sig, err = _mean_err([p["sigma"] for p in per_seed])
    return {
        "radius_dx": radius_dx, "s_ff": s_ff, "sigma": sig, "sigma_err": err,
        "R": float(np.mean([p["R"] for p in per_seed])),
        "p_mech": float(np.mean([p["p_mech"] for p in per_seed])),
        "asphericity": float(np.mean([p["asphericity"] for p in per_seed])),
        "asphericity_max": float(np.max([p["asphericity"] for p in per_seed])),
        "com_drift": float(np.max([p["com_drift"] for p in per_seed])),
        "t_settle": t_settle, "t_avg": t_avg, "seeds": per_seed,
        "wall_s": time.perf_counter() - t0,
    }


# -- sessile drops: contact angle ----------------------------------------------------------------
def _unwrap_lateral(x: np.ndarray, L: float) -> np.ndarray:
    """Positions made contiguous across the periodic x and y seams (circular mean)."""
    out = x.copy()
    for ax in (0, 1):
        ang = x[:, ax] / L * 2.0 * math.pi
        c = math.atan2(np.sin(ang).mean(), np.cos(ang).mean()) / (2.0 * math.pi) * L
        out[:, ax] = (x[:, ax] - c + 0.5 * L) % L - 0.5 * L
    return out


def sessile_sim(s_ff: float, s_sf: float, res: Resolution, volume_dx3: float,
                theta_init: float, mu: float | None = None, theta_min: float = 30.0,
                seed: int = 0) -> tuple[Simulation, float]:
    """A sessile drop: a lattice spherical cap at ``theta_init`` [deg] of ``volume_dx3`` cells
    on a flat wall of n_wall_layers(h, dx) particle layers (interface z = 0), periodic
    laterally with room for the base of a cap at ``theta_min`` plus 3 h.  ``seed`` 0: the
    cap's lattice columns stand on the wall's; seed > 0: the cap is turned about the
    vertical by a random angle and shifted by a random sub-cell offset, so each seed
    gives the drop another registry with the wall lattice.  Returns (simulation,
    lateral period [m])."""
    dx, h = res.dx, res.h
    V = volume_dx3 * dx**3
    Rs, Hc = spherical_cap_params(V, math.radians(theta_init))
    t_lo = min(theta_init, theta_min)
    r_lo, _ = spherical_cap_params(V, math.radians(t_lo))
    n_lat = int(math.ceil((2 * r_lo * math.sin(math.radians(min(t_lo, 90.0))) + 3 * h) / dx))
    Lx = n_lat * dx
    layers = n_wall_layers(h, dx)
    top = max(Hc, 2 * Rs) + 4 * h
    solid, gap_lo, _ = parallel_plates([0, 0, 0], [Lx, Lx, 1.0], dx, dx, 2, layers,
                                       center=0.5 * dx)
    solid = solid[solid[:, 2] < gap_lo]  # lower plate only; interface at z = 0
    c0 = 0.5 * Lx + 0.5 * dx
    cap = spherical_cap_lattice([c0, c0, 0.0], Rs, Hc, 2, dx)
    if seed:
        rng = np.random.default_rng(seed)
        a = rng.uniform(0.0, 0.5 * math.pi)
        rel = cap[:, :2] - c0
        cap[:, 0] = c0 + math.cos(a) * rel[:, 0] - math.sin(a) * rel[:, 1]
        cap[:, 1] = c0 + math.sin(a) * rel[:, 0] + math.cos(a) * rel[:, 1]
        cap[:, :2] += rng.uniform(-0.5, 0.5, 2) * dx
    ps = ParticleSet.from_arrays(cap, res.mass)
    ps.add(solid, res.mass, SOLID)
    dom = Domain([0, 0, -layers * dx - h], [Lx, Lx, top], [True, True, False])
    return _sim(ps, dom, res, s_ff, s_sf, mu=mu, wall=ProximityRatioWall()), Lx


def cap_angle_fits(sim: Simulation, L: float,
                   excludes_dx: Sequence[float] = (1.0, 2.0, 3.0)) -> list[float]:
    """Contact angles [deg] of the sessile drop of a :func:`sessile_sim` (wall plane z = 0)
    from :func:`pysph_frac.analysis.contact.fit_cap_angle` with the slabs closer than
    each of ``excludes_dx`` (in Δx) to the wall left out; only fits that keep at
    least 3 slabs (all slabs if none does)."""
    f = sim.particles.phase == FLUID
    x = _unwrap_lateral(sim.particles.x[f], L)
    vals = []
    for e in excludes_dx:
        try:
            vals.append(fit_cap_angle(x, 0.0, sim.dx, exclude=e * sim.dx).theta_deg)
        except ValueError:
            pass
    if not vals:
        vals.append(fit_cap_angle(x, 0.0, sim.dx).theta_deg)
    return vals


def cap_angle(sim: Simulation, L: float) -> float:
    """Contact angle [deg] of the sessile drop of a :func:`sessile_sim`: the mean of
    :func:`cap_angle_fits` with the slabs closer than 1, 2 and 3 Δx to the wall left out.

    The first fluid layer spreads beyond the cap (a one-layer foot at the contact
    line) and the next layers are still ordered by the wall, so a single choice of
    the cut moves θ by about ±2° on settled drops; the mean over three cuts is
    steadier, and their scatter is returned by :func:`measure_contact_angle` as a
    systematic error.
    """
    return float(np.mean(cap_angle_fits(sim, L)))


#: default annealing of the sessile drops (measure_contact_angle): rms velocity kick [m/s]
#: per component at t = 0, falling linearly to zero at T_ANNEAL [s] (docs/calibration.md §4.7)
ANNEAL_DV = 0.03
T_ANNEAL = 0.25
#: default settling time [s] of a sessile drop at REF_DX (docs/calibration.md §4.5), and the
#: averaging time after it
T_SETTLE = 0.4
T_AVG = 0.03


def _annealer(dv: float, t_anneal: float, seed: int) -> Any:
    """Step callback: zero-mean Gaussian velocity kicks of rms dv (1 - t/t_anneal) [m/s]
    per component on every fluid particle until t_anneal [s] (momentum unchanged)."""
    if not (dv >= 0 and t_anneal > 0):
        raise ValueError(f"anneal: need anneal_dv >= 0 m/s and t_anneal > 0 s, got {dv}, "
                         f"{t_anneal}")
    rng = np.random.default_rng([seed, 8191])

    def kick(sim: Simulation) -> None:
        a = dv * (1.0 - sim.time / t_anneal)
        if a <= 0:
            return
        i = sim.fluid_idx
        d = rng.normal(0.0, a, (len(i), 3))
        d -= d.mean(axis=0)          # equal masses: zero net momentum
        sim.particles.v[i] += d
        sim.particles.vest[i] += d
    return kick


def measure_contact_angle(s_ff: float, s_sf: float, res: Resolution, volume_dx3: float = 2000.0,
                          theta_init: float | Sequence[float] = 100.0,
                          t_settle: float | None = None, t_avg: float | None = None,
                          mu: float = 0.05, seed: int = 0, anneal_dv: float | None = None,
                          t_anneal: float | None = None,
                          on_progress: ProgressHook | None = None) -> dict[str, Any]:
    """Static (advancing) contact angle [deg] of a sessile drop (g = 0) on a flat particle wall.

    Contact lines on the particle wall show a wide hysteresis: without annealing a
    drop started *below* its angle hardly recedes (at s_sf/s_ff = 0.8 a 35° cap stays
    at 34° while a 100° cap spreads to 61°, docs/calibration.md).  The drop therefore
    advances to its angle: it starts as a lattice cap at ``theta_init``
    (default 100°, above the angles calibrated) and spreads with viscosity
    ``mu`` [Pa s] (lower than the film/drop settling viscosity, since the contact
    line moves at a speed ∝ σ/μ) until ``t_settle`` [s] (default 0.4 s × dx/REF_DX: at
    0.15 s the drops still spread by ~30 °/s, at 0.4 s they have stopped,
    docs/calibration.md §4.5); θ (:func:`cap_angle`) is then averaged over ``t_avg``
    [s] (default 0.03 s × dx/REF_DX).  Several starts may be
    given (e.g. (100, 35) to bracket the hysteresis); ``theta`` is then their mean
    and ``theta_spread`` half their difference.  ``theta_err`` combines the time
    scatter, the spread, the creep still present (``creep_deg_per_s`` × t_avg) and
    the scatter of the fits with different wall cuts (``fit_sys``, :func:`cap_angle`).
    ``seed`` sets the drop's registry with the wall lattice (:func:`sessile_sim`).

    The drop is annealed: every step until ``t_anneal`` [s] (default 0.25 s ×
    dx/REF_DX) each fluid velocity gets a zero-mean Gaussian kick of rms
    ``anneal_dv (1 - t/t_anneal)`` [m/s] per component (default ``anneal_dv`` =
    ANNEAL_DV = 0.03 m/s × sqrt(s_ff/REF_S_FF × ρ0/REF_RHO0) × REF_DX/dx, i.e. 0.049 of
    the cohesion velocity sqrt(s_ff/(ρ0 dx²)); ``anneal_dv=0`` switches it off), so the
    solid-like packing can rearrange while the drop spreads; θ is measured after the
    kicks have ended (``t_anneal`` < ``t_settle``).  Without it (``anneal_dv=0``) the
    drops stop 7-11° higher and the angle grows by about 5° per doubling of the drop
    volume; annealed, the 2000- and 4000-cell drops agree within 3° at s_sf/s_ff =
    0.7, 0.8, 0.9 (docs/calibration.md §4.7-4.8).  ``on_progress``: as for
    :func:`measure_slab_sigma`.
    """
    t_settle = protocol_time(T_SETTLE, res) if t_settle is None else t_settle
    t_avg = protocol_time(T_AVG, res) if t_avg is None else t_avg
    t_anneal = protocol_time(T_ANNEAL, res) if t_anneal is None else t_anneal
    if anneal_dv is None:
        anneal_dv = ANNEAL_DV * math.sqrt(s_ff / REF_S_FF * REF_RHO0 / res.rho0) * (
            REF_DX / res.dx)
    if anneal_dv > 0 and not 0.0 < t_anneal < t_settle:
        raise ValueError(f"measure_contact_angle: t_anneal must be in (0, t_settle = "
                         f"{t_settle}) s so that the drop is measured after the kicks, "
                         f"got {t_anneal}")
    t0 = time.perf_counter()
    inits = [theta_init] if isinstance(theta_init, (int, float)) else list(theta_init)
    runs = []
    for i, th0 in enumerate(inits):
        sim, L = sessile_sim(s_ff, s_sf, res, volume_dx3, th0, mu=mu, seed=seed)
        if anneal_dv > 0:
            sim.add_callback(1, _annealer(anneal_dv, t_anneal, seed))
        times: list[float] = []

        def measure(s: Simulation, L: float = L, times: list[float] = times) -> float:
            times.append(s.time)
            return cap_angle(s, L)

        vals = np.asarray(_sample(sim, t_settle, t_avg, 50, measure,
                                  _run_hook(on_progress, i, len(inits), t_settle + t_avg,
                                            f"start {th0:g} deg")))
        fits = cap_angle_fits(sim, L)
        fit_sys = float(np.std(fits, ddof=1)) if len(fits) > 1 else 0.0
        blocks = [b.mean() for b in np.array_split(vals, min(4, len(vals)))]
        creep = float(np.polyfit(times, vals, 1)[0]) if len(vals) > 2 else 0.0
        runs.append({"theta_init": float(th0), "theta": float(vals.mean()),
                     "theta_time_err": float(np.std(blocks, ddof=1) / math.sqrt(len(blocks)))
                     if len(blocks) > 1 else 0.0,
                     "creep_deg_per_s": creep, "fit_sys": fit_sys,
                     "fits_exclude_1_2_3_dx": [float(v) for v in fits],
                     "n_fluid": int(sim.particles.n_fluid),
                     "bounced": int(sim.wall.n_bounced),
                     "kinetic_energy": sim.kinetic_energy()})
        log.info("contact angle s_sf/s_ff=%.3f, start %.0f deg -> %.1f deg (creep %.1f deg/s)",
                 s_sf / s_ff, th0, runs[-1]["theta"], creep)
    th = [r["theta"] for r in runs]
    spread = 0.5 * (max(th) - min(th))
    terr = math.sqrt(spread**2 + float(np.mean([r["theta_time_err"] ** 2
                                                  + (r["creep_deg_per_s"] * t_avg) ** 2
                                                  + r["fit_sys"] ** 2 for r in runs])))
    return {"s_ff": s_ff, "s_sf": s_sf, "ratio": s_sf / s_ff, "volume_dx3": volume_dx3,
            "seed": seed, "anneal_dv": anneal_dv, "t_anneal": t_anneal,
            "theta": float(np.mean(th)), "theta_err": terr, "theta_spread": spread,
            "runs": runs, "t_settle": t_settle, "t_avg": t_avg, "mu": mu,
            "wall_s": time.perf_counter() - t0}


# -- progress -----------------------------------------------------------------------------------
def format_duration(seconds: float) -> str:
    """A wall time [s] as 45s, 3m10s or 1h02m; '?' when not known."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    m, s = divmod(s, 60)
    if m < 60:
        return f"{m}m{s:02d}s"
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m"


class CalibrationProgress:
    """Progress of a calibration against its plan, with an ETA.

    The plan lists the measurements to run (units: the films, Laplace drops, sessile
    drops, the verification drop), each weighted by its cost, fluid particles × time
    steps (:func:`film_cost`, :func:`droplet_cost`, :func:`contact_cost`).  The runs
    report their simulated time every PROGRESS_EVERY steps, so a unit's part done d_i is
    its simulated time over the time planned, the fraction done is
    f = Σ w_i d_i / Σ w_i and the ETA = elapsed (1 − f)/f.  How many films the s_ff
    iteration needs is not known in advance: the plan holds the most it can take and
    :meth:`drop` removes those not needed, which only raises f (f never falls).

    Rendered as a tqdm bar on ``stream`` when it is a terminal and tqdm is installed
    (the ``progress`` extra; ``bar`` forces it on or off), otherwise as a line every
    ``log_every_s`` wall seconds such as
    ``calibrate: 37 % (film 2/3, seed 1), elapsed 1m52s, ETA 3m10s``; ``quiet`` renders
    nothing.  :meth:`write` prints a message (to ``out``, default stdout) without breaking
    the bar.
    """

    def __init__(self, stream: TextIO | None = None, bar: bool | None = None,
                 log_every_s: float = 20.0, quiet: bool = False, out: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = stream
        self.out = out
        self.bar_wanted = bar
        self.log_every_s = log_every_s
        self.quiet = quiet
        self.clock = clock
        self._units: dict[Hashable, list[Any]] = {}    # key -> [label, weight, done]
        self._t0: float | None = None
        self._t_end: float | None = None
        self._last = -math.inf
        self._label = ""
        self._detail = ""
        self._bar: Any = None
        self._bar_checked = False

    # -- the plan
    def add(self, key: Hashable, label: str, weight: float) -> None:
        """Plan a unit of cost ``weight`` (any unit common to the plan, > 0)."""
        if key in self._units:
            raise ValueError(f"progress: unit {key!r} planned twice")
        if not weight > 0:
            raise ValueError(f"progress: unit {key!r} needs a weight > 0, got {weight}")
        self._units[key] = [label, float(weight), 0.0]

    def drop(self, key: Hashable) -> None:
        """Remove a planned unit that will not run (it must not have started)."""
        u = self._units.get(key)
        if u is None:
            return
        if u[2] > 0:
            raise ValueError(f"progress: unit {key!r} has started and cannot be dropped")
        del self._units[key]
        self._tick()

    @property
    def planned(self) -> list[Hashable]:
        return list(self._units)

    # -- updates
    def start(self, key: Hashable) -> ProgressHook:
        """Begin unit ``key``; returns the hook its runs call with (fraction, detail)."""
        u = self._units[key]
        if self._t0 is None:
            self._t0 = self._last = self.clock()
        self._label, self._detail = u[0], ""

        def update(frac: float, detail: str = "") -> None:
            if frac > u[2]:
                u[2] = min(frac, 1.0)
            self._detail = detail
            self._tick()
        return update

    def finish(self, key: Hashable) -> None:
        """Unit ``key`` is done (whatever its runs reported)."""
        self._units[key][2] = 1.0
        self._detail = ""
        self._tick()

    @property
    def fraction(self) -> float:
        """Cost-weighted fraction of the plan done, in [0, 1] (1 for an empty plan)."""
        tot = sum(u[1] for u in self._units.values())
        if tot <= 0:
            return 1.0
        return min(1.0, sum(u[1] * u[2] for u in self._units.values()) / tot)

    def elapsed(self) -> float:
        """Wall time [s] since the first unit started (up to :meth:`close`)."""
        if self._t0 is None:
            return 0.0
        return (self._t_end if self._t_end is not None else self.clock()) - self._t0

    def eta(self) -> float:
        """Wall time [s] still needed, elapsed (1 − f)/f; inf before any progress."""
        f = self.fraction
        if f <= 0:
            return math.inf
        return self.elapsed() * (1.0 - f) / f

    def _eta_text(self) -> str:
        # below 1 % the first steps (neighbour lists, the film spacing's bisection) say
        # little about the rate
        return format_duration(self.eta() if self.fraction >= 0.01 else math.inf)

    def status(self) -> str:
        """e.g. '37 % (film 2/3, seed 1), elapsed 1m52s, ETA 3m10s'."""
        what = ", ".join(t for t in (self._label, self._detail) if t)
        return (f"{100 * self.fraction:.0f} %" + (f" ({what})" if what else "")
                + f", elapsed {format_duration(self.elapsed())}, ETA {self._eta_text()}")

    # -- rendering
    def _stream(self) -> TextIO:
        return self.stream if self.stream is not None else sys.stderr

    def _open_bar(self) -> None:
        self._bar_checked = True
        st = self._stream()
        want = self.bar_wanted
        if want is None:
            isatty = getattr(st, "isatty", None)
            want = bool(isatty and isatty())
        if not want:
            return
        try:
            from tqdm import tqdm
        except ImportError:
            return
        self._bar = tqdm(total=1000, file=st, dynamic_ncols=True, leave=True,
                         bar_format="calibrate {percentage:3.0f}%|{bar}| {desc}")

    def _tick(self, force: bool = False) -> None:
        if self.quiet or self._t0 is None:
            return
        if not self._bar_checked:
            self._open_bar()
        now = self.clock()
        if self._bar is not None:
            if force or now - self._last >= 0.5:
                self._last = now
                self._bar.n = int(round(1000 * self.fraction))
                what = ", ".join(t for t in (self._label, self._detail) if t)
                self._bar.set_description_str(f"{what} | elapsed "
                                              f"{format_duration(self.elapsed())}, ETA "
                                              f"{self._eta_text()}", refresh=False)
                self._bar.refresh()
            return
        if force or now - self._last >= self.log_every_s:
            self._last = now
            print(f"calibrate: {self.status()}", file=self._stream(), flush=True)

    def write(self, msg: str) -> None:
        """Print a message (one line per finished measurement) without breaking the bar."""
        out = self.out if self.out is not None else sys.stdout
        if self._bar is not None:
            self._bar.write(msg, file=out)
        else:
            print(msg, file=out, flush=True)

    def close(self) -> None:
        """End of the calibration: the last state, the bar closed (idempotent)."""
        if self._t_end is not None:
            return
        if self._t0 is not None:
            self._t_end = self.clock()
        if self._bar is not None:
            self._tick(force=True)
            self._bar.close()
            self._bar = None
        elif not self.quiet and self._t0 is not None:
            f = self.fraction
            what = "done" if f >= 1.0 else f"stopped at {100 * f:.0f} %"
            print(f"calibrate: {what}, elapsed {format_duration(self.elapsed())}",
                  file=self._stream(), flush=True)


def _dt_rest(res: Resolution, mu: float) -> float:
    """The adaptive time step [s] at rest for viscosity ``mu`` [Pa s]: the acoustic and
    viscous limits of the default integrator (the films' 0.3 Pa s set it at the paper's
    settings, the acoustic limit elsewhere)."""
    integ = ModifiedVelocityVerlet()
    return integ.step_for(integ.limit_values(res.h, res.c, res.rho0, mu, 0.0, 0.0))


#: cost of a film per fluid particle-step over a sessile drop's, its Kirkwood-Buff samples
#: and the spacing's bisection included (CPU time of one thread: 1.08 at the paper's
#: settings, 1.14 at the liquid settings at dx = 4e-4 m; a film step alone is 0.86 ×, the
#: drop's wall particles cost too)
FILM_COST_FACTOR = 1.1


def film_cost(res: Resolution, thickness: int = 16, width: int = 10,
              seeds: Sequence[int] = (1, 2, 3), t_settle: float | None = None,
              t_avg: float | None = None, **_: Any) -> float:
    """Planned cost of :func:`measure_slab_sigma` (same arguments): fluid particles ×
    time steps × seeds.  The zero-pressure spacing is within 4 % of dx, so dx gives the
    film's particle count without the bisection."""
    t = (protocol_time(FILM_T_SETTLE, res) if t_settle is None else t_settle) + (
        protocol_time(FILM_T_AVG, res) if t_avg is None else t_avg)
    n = thickness * max(width, math.ceil(2.4 * res.h / res.dx)) ** 2
    return FILM_COST_FACTOR * n * t / _dt_rest(res, res.mu_settle) * len(seeds)


def droplet_cost(radius_dx: float, res: Resolution, seeds: Sequence[int] = (1, 2, 3),
                 t_settle: float = 0.04, t_avg: float = 0.01, **_: Any) -> float:
    """Planned cost of :func:`measure_droplet` (same arguments)."""
    n = 4.0 / 3.0 * math.pi * radius_dx**3
    return n * (t_settle + t_avg) / _dt_rest(res, res.mu_settle) * len(seeds)


def contact_cost(res: Resolution, volume_dx3: float = 2000.0,
                 theta_init: float | Sequence[float] = 100.0, t_settle: float | None = None,
                 t_avg: float | None = None, mu: float = 0.05, **_: Any) -> float:
    """Planned cost of :func:`measure_contact_angle` (same arguments): fluid particles ×
    time steps × starts (the wall particles' share is in FILM_COST_FACTOR)."""
    t = (protocol_time(T_SETTLE, res) if t_settle is None else t_settle) + (
        protocol_time(T_AVG, res) if t_avg is None else t_avg)
    starts = 1 if isinstance(theta_init, (int, float)) else len(theta_init)
    return volume_dx3 * t / _dt_rest(res, mu) * starts


# -- tiers and their uncertainty ------------------------------------------------------------------
#: the full tier: every protocol at its default (the measurements of docs/calibration.md)
FULL_TIER: dict[str, Any] = {"film_kw": {}, "contact_kw": {}, "drop_kw": {}, "max_iter": 5,
                             "sigma_rtol": 0.05}

#: the quick tier (docs/calibration.md §5): 2 film seeds, shorter films and sessile drops,
#: at most 2 film iterations (+ the final film) and a 10 % σ tolerance.  Film and sessile
#: times [s] are at REF_DX and scaled by protocol_time; the free drops' are not (as
#: measure_droplet's defaults).  Its uncertainties include the quick-vs-full difference
#: (quick_error_model).
QUICK_TIER: dict[str, Any] = {
    "film_kw": {"seeds": (1, 2), "t_settle": 0.04, "t_avg": 0.01},
    "contact_kw": {"t_settle": 0.1, "t_avg": 0.01, "t_anneal": 0.06},
    "drop_kw": {"seeds": (1, 2), "t_settle": 0.03, "t_avg": 0.01},
    "max_iter": 2, "sigma_rtol": 0.1,
}
TIERS = {"full": FULL_TIER, "quick": QUICK_TIER}
_SCALED_TIMES = {"film_kw": ("t_settle", "t_avg"),
                 "contact_kw": ("t_settle", "t_avg", "t_anneal")}


def tier_protocol(tier: str, res: Resolution) -> dict[str, Any]:
    """The :func:`calibrate` keyword arguments of a tier ("quick" or "full") at ``res``:
    film_kw, contact_kw, drop_kw (times [s] scaled to res.dx), max_iter, sigma_rtol."""
    if tier not in TIERS:
        raise ValueError(f"calibrate: tier must be one of {sorted(TIERS)}, got {tier!r}")
    out: dict[str, Any] = {}
    for k, v in TIERS[tier].items():
        if isinstance(v, dict):
            out[k] = {kk: protocol_time(vv, res) if kk in _SCALED_TIMES.get(k, ()) else vv
                      for kk, vv in v.items()}
        else:
            out[k] = v
    return out


@cache
def _tier_table() -> dict[str, Any]:
    text = resources.files(__package__).joinpath("calibration_tiers.json").read_text("utf-8")
    return json.loads(text)


_SETTING_KEYS = ("force", "dx", "n_neighbours", "c", "tension", "density", "annealed")


def tier_settings(res: Resolution, annealed: bool = True) -> dict[str, Any]:
    """The settings an entry of the quick-vs-full table is keyed by."""
    return {"force": res.force_model, "dx": res.dx, "n_neighbours": res.n_neighbours,
            "c": res.c, "tension": res.tension, "density": res.density,
            "annealed": bool(annealed)}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(
            a, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9)
    return a == b


def quick_error_model(res: Resolution, annealed: bool = True,
                      table: Sequence[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The quick tier's measured difference from the full tier for these settings.

    An entry of ``calibration_tiers.json`` (or ``table``) gives, at one set of settings,
    ``sigma_sys_rel``, the relative systematic of the quick σ (√(δ² + e²) of the measured
    relative difference δ of the quick films' σ from the full films' at the same s_ff
    and its standard error e), and ``theta_sys_deg`` [deg], the rms of θ_quick − θ_full
    at the same strengths.  Returned is the entry measured at exactly these settings
    (``exact`` True), else the nearest one (same force shape and annealing first, then
    the nearest dx; ``exact`` False: its relative σ and its θ in degrees stand in for
    these settings, which were not measured).
    """
    entries = list(table if table is not None else _tier_table()["quick_vs_full"])
    if not entries:
        raise ValueError("quick_error_model: the quick-vs-full table is empty")
    want = tier_settings(res, annealed)
    for e in entries:
        if all(_same(e["settings"].get(k), want[k]) for k in _SETTING_KEYS):
            return {**e, "exact": True}

    def distance(e: dict[str, Any]) -> tuple[Any, ...]:
        st = e["settings"]
        return (st["force"] != want["force"], st["annealed"] != want["annealed"],
                st["tension"] != want["tension"], abs(math.log(st["dx"] / want["dx"])))
    return {**min(entries, key=distance), "exact": False}


def describe_settings(st: dict[str, Any]) -> str:
    """One line for a settings dict of the quick-vs-full table."""
    return (f"force {st['force']}, dx = {st['dx']:g} m, N = {st['n_neighbours']:g}, "
            f"c = {st['c']:g} m/s, tension {st['tension']}, density {st['density']}, "
            + ("annealed" if st["annealed"] else "unannealed") + " drops")


def _seed_basis(film: dict[str, Any]) -> tuple[float, str]:
    """Within-run σ uncertainty [N/m] of a film measurement and what it is based on."""
    n = len(film["seeds"])
    err = float(film["sigma_err"])
    if n < 2:
        return 0.0, "one seed (no scatter measured)"
    vals = [p["sigma"] for p in film["seeds"]]
    if max(vals) - min(vals) <= 1e-9 * max(abs(v) for v in vals):
        return 0.0, (f"{n} seeds agree to round-off (the jittered starts relax to the "
                     "same film; no scatter measured)")
    return err, f"standard error over {n} seeds"


def _theta_basis(m: dict[str, Any]) -> tuple[float, str]:
    """Within-run θ uncertainty [deg] of a sessile measurement and what it is based on."""
    err = float(m["theta_err"])
    what = "time scatter, creep and wall-cut fits of one drop"
    if len(m["runs"]) > 1:
        what += f", and the spread of its {len(m['runs'])} starts"
    return (err, what) if err > 0 else (0.0, "one drop (no scatter measured)")


def _pm(value: float, err: float | None, fmt: str, unit: str, efmt: str = ".2g") -> str:
    """'value +- err unit', or, without a positive uncertainty, a note in its place
    (never '+- 0')."""
    v = format(value, fmt)
    if err is None or not math.isfinite(err) or err <= 0:
        return f"{v} {unit} (uncertainty not estimated)"
    e = format(err, efmt)
    if float(e) == 0.0:
        e = format(err, ".2g")
    return f"{v} +- {e} {unit}"


# -- the calibration ----------------------------------------------------------------------------
#: exponent of σ ∝ s_ff^k used for the first secant step (measured on stress-free films at
#: c = 2.5 m/s: k = 0.69 between 6e-6 and 9.5e-6 N, 0.81 between 9.5e-6 and 1.5e-5 N)
SIGMA_EXPONENT_GUESS = 0.8


@dataclass
class CalibrationResult:
    """Calibrated strengths with the measurements behind them (SI units).

    ``tier``: "full" or "quick".  ``sigma_err`` [N/m] and ``theta_err`` [deg] are the
    uncertainties reported; ``sigma_err_within`` / ``theta_err_within`` their within-run
    parts (seeds; one drop's scatter), ``sigma_err_basis`` / ``theta_err_basis`` say
    what they are based on, and ``error_model`` is the quick-vs-full entry used (quick
    tier only, :func:`quick_error_model`).
    """

    sigma_target: float
    theta_target: float
    dx: float
    h: float
    c: float
    n_neighbours: float
    s_ff: float
    s_sf: float
    s_ff_mean_field: float
    s_sf_mean_field: float
    sigma_measured: float
    sigma_err: float
    theta_measured: float | None = None
    theta_err: float | None = None
    converged: bool = False
    film: list[dict[str, Any]] = field(default_factory=list)
    laplace: list[dict[str, Any]] = field(default_factory=list)
    contact: list[dict[str, Any]] = field(default_factory=list)
    verification: dict[str, Any] | None = None
    wall_s: float = 0.0
    tier: str = "full"
    sigma_err_within: float | None = None
    theta_err_within: float | None = None
    sigma_err_basis: str = ""
    theta_err_basis: str = ""
    error_model: dict[str, Any] | None = None

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    def summary(self) -> str:
        th = ("n/a" if self.theta_measured is None
              else _pm(self.theta_measured, self.theta_err, ".1f", "deg", ".1f"))
        lines = [f"tier: {self.tier}",
                 f"dx = {self.dx:g} m, h = {self.h:.4g} m, c = {self.c:g} m/s",
                 f"s_ff = {self.s_ff:.4g} N  (mean field {self.s_ff_mean_field:.4g} N): "
                 f"sigma = {_pm(self.sigma_measured, self.sigma_err, '.4g', 'N/m')} "
                 f"(target {self.sigma_target:g})",
                 f"s_sf = {self.s_sf:.4g} N  (s_sf/s_ff = {self.s_sf / self.s_ff:.4f}; mean "
                 f"field {self.s_sf_mean_field / self.s_ff_mean_field:.4f}): theta = {th} "
                 f"(target {self.theta_target:g} deg)"]
        if self.sigma_err_basis:
            lines.append(f"  sigma uncertainty: {self.sigma_err_basis}")
        if self.theta_err_basis and self.theta_measured is not None:
            lines.append(f"  theta uncertainty: {self.theta_err_basis}")
        m = self.error_model
        if m and m.get("s_ff_rel") is not None:
            lines.append(f"  quick tier against the full tier at "
                         f"{'these settings' if m.get('exact') else 'the settings measured'}: "
                         f"s_ff {100 * m['s_ff_rel']:+.1f} %, s_sf {100 * m['s_sf_rel']:+.1f} % "
                         "(docs/calibration.md §5)")
        lines.append(f"wall time {self.wall_s:.0f} s")
        return "\n".join(lines)


def _set_uncertainties(out: CalibrationResult, film: dict[str, Any], res: Resolution,
                       annealed: bool) -> None:
    """Reported σ and θ uncertainties of ``out`` and their basis: the within-run parts,
    and for the quick tier combined in quadrature with the quick-vs-full systematic."""
    sw, sb = _seed_basis(film)
    out.sigma_err_within = sw
    tw: float | None = None
    tb = ""
    if out.verification is not None:
        tw, tb = _theta_basis(out.verification)
    out.theta_err_within = tw
    if out.tier != "quick":
        out.sigma_err, out.sigma_err_basis = sw, sb
        if tw is not None:
            out.theta_err, out.theta_err_basis = tw, "within-run: " + tb
        return
    model = quick_error_model(res, annealed)
    out.error_model = model
    where = ("measured at these settings" if model["exact"] else
             f"measured at {describe_settings(model['settings'])}, not at these settings: "
             "taken as a relative value")
    rel = float(model["sigma_sys_rel"])
    sys_s = rel * abs(out.sigma_measured)
    out.sigma_err = math.hypot(sw, sys_s)
    out.sigma_err_basis = (f"{sb}{f' ({sw:.2g} N/m)' if sw > 0 else ''} combined with the "
                           f"quick tier's difference from the full tier, {100 * rel:.1f} % "
                           f"({where})")
    if tw is not None:
        sys_t = float(model["theta_sys_deg"])
        out.theta_err = math.hypot(tw, sys_t)
        where_t = where.replace("taken as a relative value", "taken in degrees")
        out.theta_err_basis = (f"{tb}{f' ({tw:.2g} deg)' if tw > 0 else ''} combined with "
                               f"the quick tier's difference from the full tier, "
                               f"{sys_t:.1f} deg rms ({where_t})")


def secant_log_step(points: Sequence[tuple[float, float]], target: float,
                    slope_guess: float = SIGMA_EXPONENT_GUESS) -> float:
    """Next s from (s, σ) points: secant on log σ(log s) through the last two points
    (the slope clamped to [0.5, 4]); with one point the slope is ``slope_guess``."""
    if len(points) == 1:
        (s, g), k = points[0], slope_guess
    else:
        (s1, g1), (s, g) = points[-2], points[-1]
        k = (math.log(g) - math.log(g1)) / (math.log(s) - math.log(s1))
        k = min(max(k, 0.5), 4.0)
    return math.exp(math.log(s) + (math.log(target) - math.log(g)) / k)


def calibrate(sigma: float = 0.0728, theta: float = 65.0, res: Resolution | None = None,
              ratios: Sequence[float] = (0.7, 0.8, 0.9), laplace_radii: Sequence[float] = (),
              verify: bool = True, sigma_rtol: float | None = None, max_iter: int | None = None,
              s_ff_start: float | None = None, film_kw: dict[str, Any] | None = None,
              contact_kw: dict[str, Any] | None = None, drop_kw: dict[str, Any] | None = None,
              progress: Callable[[str], None] | None = None, tier: str = "full",
              tracker: CalibrationProgress | None = None) -> CalibrationResult:
    """Find s_ff [N] giving σ [N/m] and s_sf [N] giving θ [deg] at resolution `res`.

    ``tier`` ("full" or "quick", :func:`tier_protocol`) sets the protocols' defaults;
    ``film_kw``, ``contact_kw``, ``drop_kw``, ``max_iter`` and ``sigma_rtol`` given here
    override them.

    1. s_ff: from ``s_ff_start`` (default: the mean field, which at c = 2.5 m/s is
       within 10 % of the answer) measure σ on films (:func:`measure_slab_sigma`) and
       update s_ff by the secant rule on log σ(log s_ff) until
       |σ/σ_target − 1| < max(``sigma_rtol``, 2 σ_err/σ) (the tolerance cannot
       be tighter than the measurement), at most ``max_iter`` films.  The s_ff
       returned is the secant interpolate through the two measurements that
       bracket (or are nearest to) the target, not merely the last one measured.
    2. Optional Laplace check on free drops of the given radii (Δx).
    3. s_sf: θ on annealed sessile drops (:func:`measure_contact_angle`, options in
       ``contact_kw``) for s_sf/s_ff in ``ratios``; cos θ is fitted linearly in the
       ratio and solved for the target; ``verify`` measures θ again with that ratio.

    ``progress`` gets one line per finished measurement; ``tracker`` (a
    :class:`CalibrationProgress`) is given the plan and the runs' progress.  The
    uncertainties reported: the full tier's are within-run (seeds, one drop's scatter);
    the quick tier's add the quick-vs-full difference (:func:`quick_error_model`), so a
    zero seed spread is never reported as a zero uncertainty.
    """
    t0 = time.perf_counter()
    res = res or Resolution()
    proto = tier_protocol(tier, res)
    film_kw = {**proto["film_kw"], **(film_kw or {})}
    contact_kw = {**proto["contact_kw"], **(contact_kw or {})}
    drop_kw = {**proto["drop_kw"], **(drop_kw or {})}
    max_iter = proto["max_iter"] if max_iter is None else max_iter
    sigma_rtol = proto["sigma_rtol"] if sigma_rtol is None else sigma_rtol
    say = progress or (lambda msg: log.info("%s", msg))
    tk = tracker if tracker is not None else CalibrationProgress(quiet=True)
    # the plan: the most films the iteration can take, then what follows them
    w_film = film_cost(res, **film_kw)
    for it in range(max_iter):
        tk.add(("film", it), f"film {it + 1}/{max_iter}", w_film)
    tk.add(("film", "final"), "film (final)", w_film)
    for r in laplace_radii:
        tk.add(("laplace", r), f"Laplace R = {r:g} dx", droplet_cost(r, res, **drop_kw))
    w_drop = contact_cost(res, **contact_kw)
    for i, q in enumerate(ratios):
        tk.add(("contact", i), f"contact angle {i + 1}/{len(ratios)} (s_sf/s_ff = {q:g})",
               w_drop)
    if ratios and verify:
        tk.add("verification", "verification", w_drop)

    s_mf = mean_field_s_ff(sigma, res)
    out = CalibrationResult(sigma, theta, res.dx, res.h, res.c, res.n_neighbours, s_mf, 0.0,
                            s_mf, s_sf_for_contact_angle(s_mf, theta), math.nan, math.nan,
                            tier=tier)
    s = s_ff_start if s_ff_start is not None else s_mf
    pts: list[tuple[float, float]] = []
    for it in range(max_iter):
        m = measure_slab_sigma(s, res, on_progress=tk.start(("film", it)), **film_kw)
        tk.finish(("film", it))
        m["iteration"] = it
        out.film.append(m)
        pts.append((s, m["sigma"]))
        say(f"film {it}: s_ff = {s:.4g} N -> sigma = "
            f"{_pm(m['sigma'], m['sigma_err'], '.4g', 'N/m')} "
            f"(p_T-p_N = {m['p_aniso']:.2g} Pa, {m['wall_s']:.0f} s)")
        tol = max(sigma_rtol, 2.0 * m["sigma_err"] / m["sigma"])
        if abs(m["sigma"] / sigma - 1.0) < tol:
            out.converged = True
            break
        s = secant_log_step(pts, sigma)
    for j in range(len(out.film), max_iter):
        tk.drop(("film", j))
    # best estimate: interpolate between the two points nearest to the target in log σ
    near = sorted(pts, key=lambda p: abs(math.log(p[1] / sigma)))[:2]
    near.sort()
    if len(near) == 2 and near[0][1] != near[1][1]:
        s_best = secant_log_step(near, sigma)
        lo, hi = min(p[0] for p in pts), max(p[0] for p in pts)
        s_best = min(max(s_best, 0.8 * lo), 1.25 * hi)
    else:
        s_best = near[0][0]
    best = min(out.film, key=lambda mm: abs(mm["s_ff"] - s_best))
    out.s_ff = s_best
    if abs(best["s_ff"] / s_best - 1.0) < 1e-9:
        tk.drop(("film", "final"))
    else:
        best = measure_slab_sigma(s_best, res, on_progress=tk.start(("film", "final")),
                                  **film_kw)
        tk.finish(("film", "final"))
        best["iteration"] = len(out.film)
        best["final"] = True
        out.film.append(best)
        say(f"film (final): s_ff = {s_best:.4g} N -> sigma = "
            f"{_pm(best['sigma'], best['sigma_err'], '.4g', 'N/m')}")
    out.sigma_measured, out.sigma_err = best["sigma"], best["sigma_err"]
    out.converged = abs(out.sigma_measured / sigma - 1.0) < max(
        sigma_rtol, 2.0 * out.sigma_err / max(out.sigma_measured, 1e-300))
    out.s_ff_mean_field = s_mf
    for r in laplace_radii:
        d = measure_droplet(r, out.s_ff, res, on_progress=tk.start(("laplace", r)), **drop_kw)
        tk.finish(("laplace", r))
        out.laplace.append(d)
        say(f"Laplace: R = {d['R'] / res.dx:.2f} dx -> sigma = "
            f"{_pm(d['sigma'], d['sigma_err'], '.4g', 'N/m')} "
            f"(asphericity {d['asphericity_max']:.3f})")
    if ratios:
        for i, q in enumerate(ratios):
            m = measure_contact_angle(out.s_ff, q * out.s_ff, res,
                                      on_progress=tk.start(("contact", i)), **contact_kw)
            tk.finish(("contact", i))
            out.contact.append(m)
            say(f"contact angle: s_sf/s_ff = {q:.3f} -> theta = "
                f"{_pm(m['theta'], m['theta_err'], '.1f', 'deg', '.1f')} ({m['wall_s']:.0f} s)")
        q_star = interpolate_ratio([(m["ratio"], m["theta"]) for m in out.contact], theta)
        out.s_sf = float(q_star * out.s_ff)
        if verify:
            m = measure_contact_angle(out.s_ff, out.s_sf, res,
                                      on_progress=tk.start("verification"), **contact_kw)
            tk.finish("verification")
            m["verification"] = True
            out.verification = m
            out.theta_measured = m["theta"]
            say(f"verification: s_sf/s_ff = {q_star:.4f} -> theta = "
                f"{_pm(m['theta'], m['theta_err'], '.1f', 'deg', '.1f')}")
    annealed = contact_kw.get("anneal_dv") is None or contact_kw["anneal_dv"] > 0
    _set_uncertainties(out, best, res, annealed)
    tk.close()
    out.wall_s = time.perf_counter() - t0
    return out


def interpolate_ratio(points: Sequence[tuple[float, float]], theta: float) -> float:
    """s_sf/s_ff for the angle ``theta`` [deg] from (ratio, θ) points: least-squares line
    of cos θ against the ratio (the mean-field relation is such a line)."""
    q = np.array([p[0] for p in points], dtype=float)
    c = np.cos(np.radians([p[1] for p in points]))
    if len(q) == 1:
        # one point: the mean-field slope dcosθ/dq = 2
        return float(q[0] + (math.cos(math.radians(theta)) - c[0]) / 2.0)
    slope, icpt = np.polyfit(q, c, 1)
    if slope <= 0:
        raise ValueError(f"cos(theta) does not increase with s_sf/s_ff: {list(points)}")
    return float((math.cos(math.radians(theta)) - icpt) / slope)


#: Calibrated water-on-glass strengths for the liquid settings (the default): the smooth
#: pairwise force (``force = "smooth"``, q0 = 0.45) with N = 90 neighbours (h = 4.48 dx),
#: the tension-free Tait EOS (``tension = "none"``) at c = 5 m/s, rho0 = 1000 kg/m^3, at
#: dx = 2e-4 m: s_ff [N], s_sf [N], the measured sigma [N/m] and theta [deg] with their
#: uncertainties (docs/liquid.md).  s_sf/s_ff = 0.63 as calibrated at dx = 4e-4 m
#: (below); verified here on fresh 2000-cell drops without annealing (mu = 0.05 Pa s,
#: 0.15 s): 68.8 deg from a 100 deg start, 63.1 deg from a 35 deg start.
WATER_GLASS: dict[str, Any] = {
    "force": "smooth", "dx": 2e-4, "n_neighbours": 90.0, "c": 5.0, "tension": "none",
    "s_ff": 7.05e-5, "s_sf": 4.44e-5,
    "sigma": 0.0727, "sigma_err": 0.0001, "theta": 65.9, "theta_err": 2.8,
    "ratios": (0.55, 0.6, 0.65),
}

#: The same at dx = 4e-4 m (the default and reduced fracture scenes).  With the
#: tension-free EOS sigma hardly depends on c (0.0333 and 0.0309 N/m at c = 2.5 and
#: 5 m/s for s_ff = 6.5e-5 N), so a scene may take a stiffer EOS with the same strengths:
#: c = 5 m/s keeps the default scene weakly compressible, the reduced fracture's rivulets
#: take 10 m/s (docs/liquid.md).
#: theta: 2000-cell sessile drops without annealing (mu = 0.05 Pa s, 0.3 s) stop at
#: 68.4 deg from a 100 deg start and at 62.1 deg from a 35 deg start; theta is their
#: mean and theta_err half their difference.
WATER_GLASS_COARSE: dict[str, Any] = {
    "force": "smooth", "dx": 4e-4, "n_neighbours": 90.0, "c": 5.0, "tension": "none",
    "s_ff": 1.38e-4, "s_sf": 8.69e-5,
    "sigma": 0.0730, "sigma_err": 0.0003, "theta": 65.3, "theta_err": 3.2,
    "ratios": (0.55, 0.6, 0.65),
}

#: The same liquid with the continuity density (``density = "continuity"``, the balanced
#: diffusion at delta = 0.1) and the full EOS tension at c = 14 m/s, dx = 4e-4 m: the
#: model of the reduced sweep's stable row (examples/reduced_sweep_liquid.toml), which
#: carries the suction of a filled rough fracture.  For filled fractures only: in drops
#: and rivulets a few dx thick its full tension pairs the particles (docs/liquid.md).
#: sigma: Kirkwood-Buff films of 16 layers; jittered starts relax to the same film (the
#: two seeds agree to round-off), so sigma_err is the change from 16 to 24 layers
#: (0.0731 -> 0.0734 N/m).  theta:
#: 2000-cell sessile drops without annealing (mu = 0.05 Pa s) at 0.2 s: 64.2 deg from a
#: 100 deg start, 57.2 deg from a 35 deg start (docs/liquid.md).
WATER_GLASS_COARSE_CONTINUITY: dict[str, Any] = {
    "force": "smooth", "dx": 4e-4, "n_neighbours": 90.0, "c": 14.0, "tension": "full",
    "density": "continuity", "density_diffusion": 0.1, "density_diffusion_form": "balanced",
    "s_ff": 2.35e-4, "s_sf": 1.41e-4,
    "sigma": 0.0731, "sigma_err": 0.0003, "theta": 60.7, "theta_err": 3.5,
    "ratios": (0.55, 0.6, 0.65),
}

#: The paper's settings: Eq 11 (``force = "shigorina2019"``) with N = 40 (h = 3.42 dx),
#: c = 2.5 m/s, at dx = 2e-4 m (annealed contact-angle protocol, fresh 3000-cell drop).
#: Kept for comparison with the paper: this fluid has a yield stress of tens of Pa
#: (docs/liquid.md).
WATER_GLASS_PAPER: dict[str, Any] = {
    "force": "shigorina2019", "dx": 2e-4, "n_neighbours": 40.0, "c": 2.5, "tension": "full",
    "s_ff": 1.50e-5, "s_sf": 1.011e-5,
    "sigma": 0.0718, "sigma_err": 0.0010, "theta": 65.1, "theta_err": 2.8,
    "ratios": (0.7, 0.8, 0.9),
}

#: The paper's settings at dx = 4e-4 m, from one run of :func:`calibrate`
#: (docs/calibration.md §7).
WATER_GLASS_PAPER_COARSE: dict[str, Any] = {
    "force": "shigorina2019", "dx": 4e-4, "n_neighbours": 40.0, "c": 2.5, "tension": "full",
    "s_ff": 2.73e-5, "s_sf": 1.885e-5,
    "sigma": 0.0726, "sigma_err": 0.0010, "theta": 64.7, "theta_err": 0.6,
    "ratios": (0.6, 0.7, 0.8),
}


def resolution_of(preset: dict[str, Any], **kw: Any) -> Resolution:
    """The calibration :class:`Resolution` a preset was calibrated at (``kw`` overrides)."""
    args = {"dx": preset["dx"], "n_neighbours": preset["n_neighbours"], "c": preset["c"],
            "force_model": preset["force"], "tension": preset["tension"]}
    for k in ("density", "density_diffusion", "density_diffusion_form"):
        if k in preset:
            args[k] = preset[k]
    args.update(kw)
    return Resolution(**args)
