"""The Simulation: composes particles, domain, components and reporters.

At construction every component is *attached*: its compiled twin is built once
(a user's Python kernel or force becomes a table), the scene's effects are
decided, and nothing is resolved per step.  A step is a fixed sequence of
compiled calls (see ARCHITECTURE.md):

    predict (Eq 20a-c) -> wrap / Verlet-list check -> density (Eq 6) -> EOS (Eq 7)
    -> wall (Eq 19) -> accelerations (Eq 5) -> correct (Eq 20d) -> sources -> dt
"""

from __future__ import annotations

import logging
import math
import signal
import threading
import time as _time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from . import _core, surface
from .domain import Domain
from .eos import EquationOfState, check_eos
from .forces import InteractionForce
from .health import HealthMonitor
from .integrators import Integrator, ModifiedVelocityVerlet
from .kernels import Kernel
from .neighbours import VerletNeighbours
from .params import ParameterError
from .particles import FLUID, SOLID, ParticleSet
from .walls import NoWall, WallBoundary

log = logging.getLogger(__name__)


#: where ``Simulation(density_diffusion_near_surface=...)`` diffuses
DIFFUSION_NEAR_SURFACE = ("diffuse", "bulk")
#: the forms of ``Simulation(density_diffusion_form=...)``
DIFFUSION_FORMS = ("uniform", "balanced")
#: the density models of ``Simulation(density=...)``
DENSITY_MODELS = ("summation", "continuity")
#: how the continuity density is advanced in time (``Simulation(density_integration=)``)
DENSITY_INTEGRATIONS = ("midpoint", "verlet")


def resolve_threads(n_threads: int | None) -> int:
    """None or -1: OpenMP's default (honours OMP_NUM_THREADS); otherwise n >= 1."""
    if n_threads is None or n_threads == -1:
        return max(1, _core.max_threads())
    if n_threads < 1:
        raise ParameterError(f"threads: must be >= 1 or -1, got {n_threads}")
    if not _core.openmp_enabled() and n_threads > 1:
        log.warning("built without OpenMP: running on 1 thread instead of %d", n_threads)
        return 1
    return int(n_threads)


class _StepBoundarySignals:
    """Defers SIGINT and SIGTERM to the end of the running step.

    A Ctrl-C that interrupts a step in its middle (after the predictor, before the
    corrector) leaves a state that no uninterrupted run passes through, and the final
    checkpoint of it does not resume bitwise.  While a run is in progress the first
    SIGINT or SIGTERM only sets ``pending``; the loop raises KeyboardInterrupt once the
    step is complete.  A second signal interrupts at once (``mid_step``).  Installed only
    in the main thread and only over Python's default handlers.
    """

    def __init__(self) -> None:
        self.pending: str | None = None
        self.mid_step = False
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.pending is not None:
            self.mid_step = True
            raise KeyboardInterrupt(signal.Signals(signum).name)
        self.pending = signal.Signals(signum).name

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            cur = signal.getsignal(sig)
            if cur in (signal.default_int_handler, signal.SIG_DFL):
                self._old[sig] = signal.signal(sig, self._handler)

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


class Simulation:
    """A PF-SPH simulation.

    Parameters
    ----------
    particles : fluid and solid particles (kg, m, m/s).
    domain : box and periodic axes.
    kernel : smoothing kernel with support h [m].
    eos : equation of state (rho0 [kg/m^3], c [m/s]).
    mu : dynamic viscosity [Pa s] of the fluid (Morris 1997 term); 0 disables it.
    force : pairwise interaction force (surface tension, wetting); None disables it.
    gravity : body acceleration [m/s^2]; None or zeros disables it.
    wall : wall boundary for solid particles (default NoWall).
    integrator : default ModifiedVelocityVerlet() (adaptive dt).
    skin : Verlet-list skin [m] (default 0.15 h).
    keep_checked_lists : when the list's displacement test fails, check the rows of
        the few particles that moved more than skin/2 (a bounce-back's jump, the
        fastest drops) and keep the lists if they still hold every particle within h
        (default; :class:`~pysph_frac.neighbours.VerletNeighbours`).  False: rebuild
        whenever the test fails.  Either way the loops see every pair within h; the
        builds fall at other steps, so the particle order, and with it the order of
        the sums, differs: trajectories agree to round-off, not to the bit.
    n_threads : OpenMP threads (None: OMP_NUM_THREADS or all cores).
    dx : initial particle spacing [m] (used by walls and reports).
    health : the run-health monitor, asked after every step (default HealthMonitor():
        stops on non-finite values and on lost mass, warns on the rest).
    half_list : evaluate each fluid-fluid pair once in the density and momentum loops
        (Newton's third law; default).  False: every pair from both sides (the full
        rows), which is slower and equal to round-off.  Either way the results are
        bitwise independent of the thread count.
    density : how the fluid's density is found.  ``"summation"`` (Eq 6, the paper's):
        rho_i = sum_j m_j W_ij at every step; a particle whose support is cut (a free
        surface, the rim of a cavity) reads a deficit.  ``"continuity"``: rho is a
        state variable, integrated from D rho_i/Dt = sum_j m_j (v_i - v_j) . grad_i
        W_ij (fluid and solid neighbours, a solid moving with its wall velocity) plus
        the density diffusion below; it changes only where the flow compresses or
        stretches the fluid.  Integrated by the midpoint rule: the rate is taken with
        the velocity the particles moved with over the step (``particles.v`` between
        the integrator's predict and correct) at the pair positions of mid-step, so the
        density follows the actual move, whatever set the velocity (an inlet, a
        piston).
    density_integration : how the continuity density is advanced (only with
        ``"continuity"``).  ``"midpoint"`` (default): as above, its rate in a pass of
        its own over the pairs before the momentum pass, so the pressure of a step sees
        the density of the move it made.  ``"verlet"``: the rate is computed in the
        momentum pass, at the new positions with the velocities of the viscous term
        (vest; a solid's wall velocity), and the density is advanced as Eq 20 advances
        the velocity: predicted rho~ = rho^n + dt R^n before the pass (its pressure is
        the pass's), corrected to rho^{n+1} = rho^n + dt (R^n + R^{n+1})/2 after it
        (LAMMPS's ``fix sph`` does the same with a half-step prediction).  One pair
        pass per step instead of two (three with the balanced form: its body
        acceleration is the one the last momentum pass wrote, ``particles.body``, one
        step old); the pressure lags the move by the predictor's error, O(dt^2) per
        step.  The rate R and the body are particle arrays, carried through
        reorderings, insertions (a new particle starts with 0) and checkpoints.
    density_diffusion : delta of the density diffusion term of Molteni & Colagrossi
        (2009), delta h_s c sum_j 2 (rho_j - rho_i) (x_ji . grad_i W_ij)/r^2 m_j/rho_j
        over the fluid neighbours, with h_s = h/2 the smoothing length of a support h
        [dimensionless, >= 0; 0.1 is the usual value]; only with ``"continuity"``.
    density_diffusion_form : what the diffusion drives the density towards.
        ``"uniform"``: the term above, towards a uniform density; it drives the
        cohesive fluid's equilibrium density structure at walls towards uniform too,
        so a contact line grows a foot, faster for larger delta (docs/liquid.md).
        ``"balanced"``: the diffused difference is rho_j - rho_i - (rho_i b_i +
        rho_j b_j)/2 . x_ji / c^2, with b = g + the pairwise-force acceleration (fluid
        and solid neighbours), the non-pressure acceleration that the pressure
        balances at rest (grad P = rho b): the density structure the body forces hold
        is left alone and only the rest is diffused (Fourtakas et al. 2019 do this for
        gravity), so the diffusion has a fixed point that is a mechanical equilibrium
        and a contact line comes to rest (the default).  It costs one more pass over
        the fluid pairs per step (1.2 x a step of a filled fracture), and sigma and
        theta are the form's own (docs/liquid.md).
    density_diffusion_near_surface : ``"diffuse"``: every fluid pair is diffused.
        ``"bulk"``: each pair's diffused difference is weighted by the smaller of the
        two particles' bulk weights (the bulk tension's: 0 within ``eos.bulk_from`` h
        of a free surface, 1 beyond ``eos.bulk_to`` h, linear between).  A particle
        that the flow brings to a free surface loses continuity density with its cut
        support, as the summation does; diffusing that deficit fills it from the
        liquid behind, whose density then falls and whose particles draw together, so
        a flow that keeps making new surface (drops, rivulets) packs its interior
        tighter than its density says.  Costs the surface test (two passes over the
        full rows) per step (docs/liquid.md).
    """

    def __init__(
        self,
        particles: ParticleSet,
        domain: Domain,
        kernel: Kernel,
        eos: EquationOfState,
        *,
        mu: float = 0.0,
        force: InteractionForce | None = None,
        gravity: Sequence[float] | None = None,
        wall: WallBoundary | None = None,
        integrator: Integrator | None = None,
        skin: float | None = None,
        n_threads: int | None = None,
        dx: float | None = None,
        n_table: int = 8193,
        health: HealthMonitor | None = None,
        half_list: bool = True,
        density: str = "summation",
        density_diffusion: float = 0.1,
        density_diffusion_form: str = "balanced",
        density_diffusion_near_surface: str = "diffuse",
        density_integration: str = "midpoint",
        keep_checked_lists: bool = True,
    ) -> None:
        if mu < 0 or not math.isfinite(mu):
            raise ParameterError(f"mu: must be >= 0 Pa s, got {mu!r}")
        if density not in DENSITY_MODELS:
            raise ParameterError(f"density: must be one of {', '.join(DENSITY_MODELS)}, "
                                 f"got {density!r}")
        if density_diffusion_form not in DIFFUSION_FORMS:
            raise ParameterError("density_diffusion_form: must be one of "
                                 f"{', '.join(DIFFUSION_FORMS)}, got "
                                 f"{density_diffusion_form!r}")
        if density_diffusion_near_surface not in DIFFUSION_NEAR_SURFACE:
            raise ParameterError("density_diffusion_near_surface: must be one of "
                                 f"{', '.join(DIFFUSION_NEAR_SURFACE)}, got "
                                 f"{density_diffusion_near_surface!r}")
        if density_integration not in DENSITY_INTEGRATIONS:
            raise ParameterError("density_integration: must be one of "
                                 f"{', '.join(DENSITY_INTEGRATIONS)}, got "
                                 f"{density_integration!r}")
        if not (density_diffusion >= 0 and math.isfinite(density_diffusion)):
            raise ParameterError("density_diffusion: must be a finite number >= 0, got "
                                 f"{density_diffusion!r}")
        self.density = density
        self.density_diffusion = float(density_diffusion)
        self.density_diffusion_form = density_diffusion_form
        self.density_diffusion_near_surface = density_diffusion_near_surface
        self.density_integration = density_integration
        #: the continuity density's rate rides in the momentum pass
        self._rate_in_force_pass = density == "continuity" and density_integration == "verlet"
        self._drho_new: np.ndarray | None = None  # this pass's rate, "verlet" [kg/m^3/s]
        self._rate_jump: np.ndarray | None = None  # its change by the wall's jumps
        # "verlet" with the balanced form: particles.body holds the body acceleration
        # of the last momentum pass (False: not yet, it is found by its own pass)
        self._body_valid = False
        self._body_new: np.ndarray | None = None
        self._diff_weight: np.ndarray | None = None   # per particle, near_surface "bulk"
        self._bulk_w_rows: np.ndarray | None = None   # this density update's bulk weights
        self._body: np.ndarray | None = None     # g + pairwise acceleration [m/s^2]
        self._rho_scratch: np.ndarray | None = None   # the walls' summation, continuity
        self._step_dt: float | None = None       # dt of the step in progress [s]
        self.particles = particles
        self.domain = domain
        self.kernel = kernel
        self.eos = eos
        self.mu = float(mu)
        self.force = force if (force is not None and force.active()) else None
        g = np.zeros(3) if gravity is None else np.asarray(gravity, dtype=float).reshape(3)
        self.gravity = g
        self.wall = wall if wall is not None else NoWall()
        self.integrator = integrator if integrator is not None else ModifiedVelocityVerlet()
        self.n_threads = resolve_threads(n_threads)
        self.h = float(kernel.h)
        self.dx = float(dx) if dx is not None else None
        self.n_table = n_table
        self.skin = skin
        self.half_list = bool(half_list)
        self.keep_checked_lists = bool(keep_checked_lists)
        #: per particle (n_f, n_s, solid colour gradient) from this step's density pass
        #: when the wall asks for them (WallBoundary.wants_phase_densities), else None
        self.phase_densities: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._phase_buf: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._solid_w: np.ndarray | None = None   # W per solid-row entry, this step
        self._solid_w_valid = False
        self.time = 0.0
        self.step = 0
        self.dt = math.nan
        self.n_pairs = 0
        self.reporters: list[Any] = []
        self.sources: list[Any] = []
        self.callbacks: list[tuple[int, Callable[[Simulation], None]]] = []
        self.wall_time = 0.0
        self.health = health if health is not None else HealthMonitor()
        #: why the last run() ended early (an exception's type and message), else None
        self.failed: str | None = None
        self._attached = False
        check_eos(eos)

    # -- set-up ----------------------------------------------------------------
    def effects(self) -> list[str]:
        """The physics this scene evaluates, for the run log and summary."""
        eff = [f"pressure ({self.eos.describe()})"]
        if self.density == "continuity":
            where = ("" if self.density_diffusion_near_surface == "diffuse"
                     else ", in the bulk only")
            eff.append(f"continuity density ({self.density_integration}, diffusion "
                       f"delta={self.density_diffusion:g}, {self.density_diffusion_form}"
                       f"{where})")
        if self.mu > 0:
            eff.append(f"viscosity (Morris 1997, mu={self.mu:g} Pa s)")
        if self.force is not None:
            eff.append(f"pairwise force ({self.force.describe()})")
        if np.any(self.gravity != 0):
            eff.append(f"gravity {self.gravity.tolist()} m/s^2")
        if self.particles.n_solid:
            eff.append(f"solid particles ({self.particles.n_solid}), wall {self.wall.describe()}")
            eff.extend(self.wall.effects())
        return eff

    def components(self) -> dict[str, str]:
        return {
            "kernel": self.kernel.describe() + (" [tabulated]" if self.kernel.uses_table() else ""),
            "eos": self.eos.describe(),
            "force": self.force.describe() if self.force is not None else "none",
            "wall": self.wall.describe(),
            "integrator": self.integrator.describe(),
            "health": self.health.describe(),
        }

    def attach(self) -> None:
        """Build compiled twins and the first neighbour list; compute a(t=0)."""
        if self._attached:
            return
        self.kernel.check()
        self.ckernel = self.kernel.compiled(self.n_table)
        for comp in (self.kernel, self.eos, self.force, self.wall, self.integrator, self.health):
            if comp is not None:
                object.__setattr__(comp, "_owner", self)
        self.cforce = self.force.compiled(self.h, self.n_table) if self.force else None
        self.nlist = VerletNeighbours(self.h, self.skin, half=self.half_list,
                                      keep_checked=self.keep_checked_lists)
        self.domain.check_cutoff(self.nlist.cutoff)
        self._index()
        self.wall.setup(self)
        log.info("threads: %d (OpenMP %s)", self.n_threads,
                 "on" if _core.openmp_enabled() else "off")
        for k, v in self.components().items():
            log.info("%s: %s", k, v)
        for e in self.effects():
            log.info("effect: %s", e)
        self._attached = True
        if not getattr(self, "_restored", False):
            if self.density == "continuity":
                # a state variable now: an unset (zero) density starts at rho0
                ps, f = self.particles, self.moving_idx
                unset = f[~(ps.rho[f] > 0.0)]
                if len(unset):
                    ps.rho[unset] = self.eos.rho0
                    log.info("continuity density: %d fluid particles start at rho0",
                             len(unset))
            self.update_forces()
            self.dt = self.integrator.next_dt(self)
        else:
            self._rebuild_from(self._restored_x_build)

    def _index(self) -> None:
        ps = self.particles
        self.fluid_idx = ps.indices(FLUID)
        self.solid_idx = ps.indices(SOLID)
        self.moving_idx = self.fluid_idx

    def _param_changed(self, comp: Any, name: str) -> None:
        """A component's parameter was assigned after attach: pass it on or refuse it."""
        if comp is self.force:
            self.cforce = self.force.compiled(self.h, self.n_table)
        elif comp is self.kernel:
            raise ParameterError(f"{type(comp).__name__}.{name}: the kernel cannot change "
                                 "after the Simulation is attached (the neighbour lists and "
                                 "the time step depend on it); build a new Simulation")
        elif comp is self.eos:
            check_eos(self.eos)          # read at every step: takes effect at the next one
        elif comp is self.wall and name == "dx":
            raise ParameterError(f"{type(comp).__name__}.dx cannot change after attach")
        # integrator, wall and health parameters are read at every step

    def rebuild_due(self) -> bool:
        """Whether the next step rebuilds the neighbour list (at the current positions)."""
        return self.nlist.needs_rebuild(self.particles, self.moving_idx, self.domain)

    def particles_changed(self) -> None:
        """Call after adding or removing particles (sources, outlets)."""
        self._index()
        self.nlist.invalidate()

    # -- one step ---------------------------------------------------------------
    def update_density(self) -> None:
        """Wrap, refresh the neighbour list if needed, then Eq 6 and Eq 7.

        The solids first (their density depends on positions only), so that the
        fluid pass can also give the wall its phase densities and solid colour
        gradient, which divide by the solids' density (``phase_densities``).
        """
        ps, nl = self.particles, self.nlist
        self._bulk_w_rows = None
        _core.wrap_periodic(ps.x, self.moving_idx, self.domain.cbox)
        if nl.needs_rebuild(ps, self.moving_idx, self.domain):
            if nl.build(ps, self.domain, self.ckernel, self.n_threads):
                self._index()
        sl = nl.solid
        if len(sl.query):
            mode = self.wall.solid_pressure
            if mode == "rho0":
                ps.rho[sl.query] = self.eos.rho0
                ps.p[sl.query] = 0.0
            else:
                nnz = len(sl.nbrs)
                if self._solid_w is None or len(self._solid_w) < nnz:
                    self._solid_w = np.empty(max(nnz, 1))
                _core.summation_density(ps.x, ps.m, sl.query, sl.offsets, sl.nbrs, self.ckernel,
                                        self.domain.cbox, ps.rho, nl.solid_base, False,
                                        self.n_threads, self._solid_w)
                self._solid_w_valid = True
                self.eos.apply(ps.rho, sl.query, ps.p, 0.0 if mode == "clamp" else -math.inf,
                               self.n_threads)
        fl = nl.fluid
        self.phase_densities = None
        wants_phase = bool(len(sl.query)) and self.wall.wants_phase_densities()
        continuity = self.density == "continuity"
        # with the continuity density the fluid's summation is needed only for the
        # wall's phase densities, and written to a scratch copy
        if nl.half is not None and (wants_phase or not continuity):
            rho_out = ps.rho
            if continuity:     # a scratch copy, whose solid rows the phase pass reads
                if self._rho_scratch is None or len(self._rho_scratch) != len(ps):
                    self._rho_scratch = np.empty(len(ps))
                rho_out = self._rho_scratch
                rho_out[:] = ps.rho
            phase = None
            if wants_phase:
                n = len(ps)
                if self._phase_buf is None or len(self._phase_buf[0]) != n:
                    self._phase_buf = (np.empty(n), np.empty(n), np.empty((n, 3)))
                phase = self._phase_buf
            _core.summation_density_half(ps.x, ps.m, ps.phase, fl.query, *nl.half.args(),
                                         self.ckernel, self.domain.cbox, rho_out,
                                         self.n_threads, *(phase or (None, None, None)))
            self.phase_densities = phase
        elif not continuity:
            _core.summation_density(ps.x, ps.m, fl.query, fl.offsets, fl.nbrs, self.ckernel,
                                    self.domain.cbox, ps.rho, None, True, self.n_threads)
        if continuity and self._step_dt is not None:
            if self._rate_in_force_pass:   # the predictor; the pass gives the new rate
                _core.continuity_predict(ps.rho, ps.drho, fl.query, self._step_dt,
                                         self.n_threads)
            else:
                self._continuity_step(self._step_dt)
        if self.eos.bulk_tension:
            self._bulk_tension_pressure()
        else:
            self.eos.apply(ps.rho, fl.query, ps.p, self.eos.p_min, self.n_threads)
        for src in self.sources:  # e.g. an outlet's tension-free buffer
            hook = getattr(src, "adjust_pressure", None)
            if hook is not None:
                hook(self)

    def _continuity_step(self, dt: float) -> None:
        """rho^{n+1} = rho^n + dt D rho/Dt, the rate taken at the middle of the step
        (positions back by dt/2 along v, the velocity the particles moved with over the
        step: the midpoint rule, consistent with the move whatever set v)."""
        ps, fl = self.particles, self.nlist.fluid
        dhc, body, weight = self._diffusion_terms()
        half = self.nlist.half
        if half is not None:
            _core.continuity_rate_half(ps.x, ps.v, ps.rho, ps.m, ps.phase, fl.query,
                                       *half.args(), self.ckernel, self.domain.cbox,
                                       0.5 * dt, dhc, ps.drho, self.n_threads, body,
                                       self.eos.c ** 2, weight)
        else:
            _core.continuity_rate(ps.x, ps.v, ps.rho, ps.m, ps.phase, fl.query, fl.offsets,
                                  fl.nbrs, self.ckernel, self.domain.cbox, 0.5 * dt, dhc,
                                  ps.drho, self.n_threads, body, self.eos.c ** 2,
                                  weight)
        ps.rho[fl.query] += dt * ps.drho[fl.query]

    def _diffusion_terms(self) -> tuple[float, np.ndarray | None, np.ndarray | None]:
        """delta h_s c [m^2/s] of the density diffusion, the balanced form's body
        acceleration (None: uniform) and the per-particle weight (None: every pair), at
        the current positions."""
        ps, fl = self.particles, self.nlist.fluid
        n = len(ps)
        dhc = self.density_diffusion * 0.5 * self.h * self.eos.c
        body = None
        if dhc > 0 and self.density_diffusion_form != "uniform":
            if self._rate_in_force_pass:
                # the Verlet scheme: the body of the last momentum pass (one step old);
                # only its first pass finds it here
                body = ps.body
                if self._body_valid:
                    return dhc, body, self._diffusion_weight_or_none(dhc)
                self._body_valid = True
            else:
                if self._body is None or len(self._body) != n:
                    self._body = np.zeros((n, 3))
                body = self._body
            half = self.nlist.half
            if half is not None:
                _core.body_acceleration_half(ps.x, ps.m, ps.phase, fl.query, *half.args(),
                                             self.ckernel, self.domain.cbox, self.cforce,
                                             self.gravity, body, self.n_threads)
            else:
                _core.body_acceleration(ps.x, ps.m, ps.phase, fl.query, fl.offsets,
                                        fl.nbrs, self.ckernel, self.domain.cbox,
                                        self.cforce, self.gravity, body, self.n_threads)
        return dhc, body, self._diffusion_weight_or_none(dhc)

    def _diffusion_weight_or_none(self, dhc: float) -> np.ndarray | None:
        if dhc > 0 and self.density_diffusion_near_surface == "bulk":
            return self._diffusion_weight()
        return None

    def _bulk_weight(self, rows: np.ndarray | None = None) -> np.ndarray:
        """The bulk tension's weight of the distance to the free surface (0 there, 1 in
        the bulk, :mod:`pysph_frac.surface`) of the fluid rows, or of the rows indexed
        by ``rows``.  Found for all rows, it is kept for the rest of the density update,
        so the diffusion and the bulk tension share one surface test."""
        if self._bulk_w_rows is not None:
            return self._bulk_w_rows if rows is None else self._bulk_w_rows[rows]
        eos = self.eos
        flags = surface.surface_flags(self, eos.bulk_surface_count)
        lo, hi = eos.bulk_range
        w = surface.bulk_weight(surface.surface_distance(self, flags, rows), self.kernel.h,
                                lo, hi)
        if rows is None:
            self._bulk_w_rows = w
        return w

    def _diffusion_weight(self) -> np.ndarray:
        """Per particle: the bulk weight of the fluid rows, 0 for the solids (which the
        diffusion leaves out anyway)."""
        n = len(self.particles)
        if self._diff_weight is None or len(self._diff_weight) != n:
            self._diff_weight = np.zeros(n)
        w = self._diff_weight
        w[:] = 0.0
        w[self.nlist.fluid.query] = self._bulk_weight()
        return w

    def _moved_pairs(self, moved_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(i, j) of every full-row entry of the fluid particles the wall moved
        (``moved_mask``, per particle), or None when it moved none."""
        fl = self.nlist.fluid
        moved = np.flatnonzero(moved_mask[fl.query])
        if len(moved) == 0:
            return None
        k0, k1 = fl.offsets[moved], fl.offsets[moved + 1]
        counts = k1 - k0
        i = np.repeat(fl.query[moved], counts)
        ks = np.repeat(k0 - (counts.cumsum() - counts), counts) + np.arange(counts.sum())
        return i, fl.nbrs[ks]

    def _add_pair_changes(self, out: np.ndarray, i: np.ndarray, j: np.ndarray,
                          change: np.ndarray, moved_mask: np.ndarray) -> None:
        """out_i += m_j change and, for a fluid j the wall did not move (a moved j sums
        its own row), out_j += m_i change: each pair once."""
        m = self.particles.m
        np.add.at(out, i, m[j] * change)
        other = (self.particles.phase[j] == FLUID) & ~moved_mask[j]
        np.add.at(out, j[other], m[i[other]] * change[other])

    def _continuity_jumps(self, x_old: np.ndarray, moved_mask: np.ndarray) -> None:
        """A wall that moves fluid particles without a velocity (a bounce-back) changes
        the continuity density as it changes the summation density: the moved particle
        (``moved_mask``, per particle) and each fluid neighbour take the change of W
        between the old positions ``x_old`` and the new ones (each pair once).  The
        next pressure sees it, as with Eq 6."""
        pairs = self._moved_pairs(moved_mask)
        if pairs is None:
            return
        i, j = pairs
        ps, box = self.particles, self.domain
        r_new = np.linalg.norm(box.minimum_image(ps.x[i] - ps.x[j]), axis=1)
        r_old = np.linalg.norm(box.minimum_image(x_old[i] - x_old[j]), axis=1)
        dw = self.ckernel.w(r_new) - self.ckernel.w(r_old)
        self._add_pair_changes(ps.rho, i, j, dw, moved_mask)

    def _continuity_rate_jumps(self, x_old: np.ndarray, vest_old: np.ndarray,
                               moved_mask: np.ndarray) -> None:
        """``density_integration = "verlet"``: the pass after the wall takes the rate at
        the positions and velocities the wall gave (a bounce-back moves a particle and
        reverses its velocity), but the step's trapezoid needs the rate at the end of
        the move, before the jump.  The change of each convective pair term of a moved
        particle between the two states (its own row and each fluid neighbour's part)
        is kept in ``_rate_jump`` and taken off the new rate in the corrector (else
        every bounce costs an O(1) error in dt/2 R, a first-order error over a run).
        The diffusion's part is left at the new positions."""
        pairs = self._moved_pairs(moved_mask)
        if pairs is None:
            return
        i, j = pairs
        ps, box = self.particles, self.domain
        solid_j = (ps.phase[j] != FLUID)[:, None]

        def conv(x: np.ndarray, vest: np.ndarray) -> np.ndarray:
            d = box.minimum_image(x[i] - x[j])
            uj = np.where(solid_j, ps.v[j], vest[j])
            fr = self.ckernel.fr(np.linalg.norm(d, axis=1))
            return fr * np.einsum("ij,ij->i", vest[i] - uj, d)

        jump = np.zeros(len(ps))
        self._add_pair_changes(jump, i, j, conv(ps.x, ps.vest) - conv(x_old, vest_old),
                               moved_mask)
        self._rate_jump = jump

    def _bulk_tension_pressure(self) -> None:
        """``tension = "bulk"``: the Tait pressure, its tension weighted by the distance
        to the free surface (:mod:`pysph_frac.surface`).  The surface is looked for only
        when some particle is under tension, so a liquid at rest (compressed by its
        cohesion) pays for nothing more than the plain EOS."""
        ps, fl, eos = self.particles, self.nlist.fluid, self.eos
        eos.apply(ps.rho, fl.query, ps.p, -math.inf, self.n_threads)
        neg = np.flatnonzero(ps.p[fl.query] < 0.0)
        if len(neg) == 0:
            return
        ps.p[fl.query[neg]] *= self._bulk_weight(neg)

    def update_accelerations(self) -> None:
        ps, fl, half = self.particles, self.nlist.fluid, self.nlist.half
        rate = self._rate_in_force_pass
        if rate:
            n = len(ps)
            if self._drho_new is None or len(self._drho_new) != n:
                self._drho_new = np.zeros(n)
            dhc, body, weight = self._diffusion_terms()
        if half is not None:
            drho = body_out = None
            if rate:
                drho = self._drho_new
                if body is not None:   # the balanced form: the next step's body too
                    if self._body_new is None or self._body_new.shape != ps.body.shape:
                        self._body_new = np.zeros_like(ps.body)
                    body_out = self._body_new
            else:
                dhc, body, weight = 0.0, None, None
            self.n_pairs = _core.accelerations_half(
                ps.x, ps.vest, ps.rho, ps.p, ps.m, ps.phase, fl.query, *half.args(),
                self.ckernel, self.domain.cbox, self.mu, self.cforce, self.gravity, ps.a,
                self.n_threads, drho, ps.v, dhc, body, self.eos.c ** 2, weight, body_out)
            if body_out is not None:   # the solids' rows stay zero in both
                ps.body, self._body_new = body_out, ps.body
        else:
            self.n_pairs = _core.accelerations(
                ps.x, ps.vest, ps.rho, ps.p, ps.m, ps.phase, fl.query, fl.offsets, fl.nbrs,
                self.ckernel, self.domain.cbox, self.mu, self.cforce, self.gravity, ps.a,
                self.n_threads)
            if rate:    # the full rows: the rate's own gather, at the same state
                u = ps.vest.copy()
                u[self.solid_idx] = ps.v[self.solid_idx]
                _core.continuity_rate(ps.x, u, ps.rho, ps.m, ps.phase, fl.query, fl.offsets,
                                      fl.nbrs, self.ckernel, self.domain.cbox, 0.0, dhc,
                                      self._drho_new, self.n_threads, body,
                                      self.eos.c ** 2, weight)
                if body is not None:   # the next step's body, as the half list's pass
                    _core.body_acceleration(ps.x, ps.m, ps.phase, fl.query, fl.offsets,
                                            fl.nbrs, self.ckernel, self.domain.cbox,
                                            self.cforce, self.gravity, ps.body,
                                            self.n_threads)
        if rate and self._step_dt is None:   # set-up: the first rate, nothing to correct
            ps.drho[fl.query] = self._drho_new[fl.query]
        if getattr(self.eos, "tic", False):
            self._tensile_control()

    def _tensile_control(self) -> None:
        """``eos.tic``: every fluid particle under tension (P_i < 0) takes its pressure
        term in the difference form -sum_j m_j (P_j - P_i)/(rho_i rho_j) grad W (Sun et
        al. 2017), in which a uniform pressure exerts no force; the pair loop gave it
        the symmetric form, and a gather over the rows under tension swaps one for the
        other.  Nothing is visited where no particle is under tension."""
        ps, fl = self.particles, self.nlist.fluid
        rows = np.flatnonzero(ps.p[fl.query] < 0.0)
        if len(rows) == 0:
            return
        g = np.empty((len(rows), 3))
        _core.tensile_correction(ps.x, ps.rho, ps.p, ps.m, fl.query, fl.offsets, fl.nbrs,
                                 rows.astype(np.int64, copy=False), self.ckernel,
                                 self.domain.cbox, g, self.n_threads)
        ps.a[fl.query[rows]] += g

    def update_forces(self) -> None:
        """Everything between the predictor and the corrector."""
        self._solid_w_valid = False
        self.update_density()
        sl = self.nlist.solid
        extrapolate = len(sl.query) and self.mu > 0 and self.wall.no_slip == "extrapolated"
        ps = self.particles
        # the wall velocity reuses W of the solids' density pass for every particle
        # the wall has not moved (a bounce-back moves a few)
        reuse = extrapolate and self._solid_w_valid
        jumps = self.density == "continuity" and len(sl.query) > 0
        rate_jumps = jumps and self._rate_in_force_pass and self._step_dt is not None
        # the fluid's positions (and velocities) before the wall: solids never move, so
        # only the fluid is compared (a dry fracture's solids cost nothing per step)
        fq = self.nlist.fluid.query
        n_before = len(ps)
        x_before = ps.x[fq] if (reuse or jumps) else None
        vest_before = ps.vest[fq] if rate_jumps else None
        self._rate_jump = None
        self.wall.apply(self)
        # which particles the wall moved (one comparison, for both uses below)
        moved = None
        if x_before is not None and len(ps) == n_before:
            moved_f = (ps.x[fq] != x_before).any(axis=1)
            moved = np.zeros(n_before, dtype=bool)
            moved[fq] = moved_f
            if jumps and moved_f.any():
                x_old = ps.x.copy()
                x_old[fq] = x_before
                self._continuity_jumps(x_old, moved)
                if rate_jumps:
                    vest_old = ps.vest.copy()
                    vest_old[fq] = vest_before
                    self._continuity_rate_jumps(x_old, vest_old, moved)
        if extrapolate:
            if reuse and moved is not None:
                _core.wall_velocity(ps.x, ps.vest, ps.v, sl.query, sl.offsets, sl.nbrs,
                                    self.ckernel, self.domain.cbox, self.n_threads,
                                    self._solid_w, moved.view(np.uint8))
            else:
                _core.wall_velocity(ps.x, ps.vest, ps.v, sl.query, sl.offsets, sl.nbrs,
                                    self.ckernel, self.domain.cbox, self.n_threads)
        self.update_accelerations()

    def advance(self) -> None:
        """One time step of Eq 20."""
        if not self._attached:
            self.attach()
        dt = self.dt
        self.integrator.predict(self, dt)
        self._step_dt = dt          # the continuity density integrates over this step
        try:
            self.update_forces()
        finally:
            self._step_dt = None
        self.integrator.correct(self, dt)
        if self._rate_in_force_pass:
            self._continuity_correct(dt)
        self.time += dt
        self.step += 1
        for src in self.sources:
            src.apply(self)
        self.dt = self.integrator.next_dt(self)
        if not math.isfinite(self.dt) or self.dt <= 0:
            raise FloatingPointError(f"time step became {self.dt!r} at step {self.step}")

    def _continuity_correct(self, dt: float) -> None:
        """``density_integration = "verlet"``: rho^{n+1} = rho~ + dt (R^{n+1} - R^n)/2
        (= rho^n + dt (R^n + R^{n+1})/2, plus whatever the wall's jumps added), and the
        new rate becomes the state's."""
        ps = self.particles
        _core.continuity_correct(ps.rho, ps.drho, self._drho_new, self._rate_jump,
                                 self.nlist.fluid.query, dt, self.n_threads)

    # -- running ------------------------------------------------------------------
    def add_reporter(self, reporter: Any) -> None:
        self.reporters.append(reporter)

    def add_callback(self, every_steps: int, fn: Callable[[Simulation], None]) -> None:
        """Call fn(sim) every `every_steps` steps (analysis hooks)."""
        if every_steps < 1:
            raise ValueError("every_steps must be >= 1")
        self.callbacks.append((int(every_steps), fn))

    def run(self, t_end: float | None = None, n_steps: int | None = None) -> None:
        """Advance until simulated time t_end [s] and/or for n_steps more steps."""
        if t_end is None and n_steps is None:
            raise ValueError("give t_end and/or n_steps")
        self.attach()
        stop_step = self.step + n_steps if n_steps is not None else None
        for r in self.reporters:
            r.start(self, t_end, stop_step)
        t0 = _time.perf_counter()
        wall0 = self.wall_time
        steps0 = self.step
        self.last_run_steps, self.last_run_wall = 0, 0.0
        self.failed = None
        self.health.start(self, t_end, stop_step)
        signals = _StepBoundarySignals()
        try:
            signals.install()
            while True:
                if t_end is not None and self.time >= t_end * (1 - 1e-12):
                    break
                if stop_step is not None and self.step >= stop_step:
                    break
                try:
                    self.advance()
                except FloatingPointError:
                    self.health.check(self)   # a non-finite state: flagged, stops
                    raise
                self.last_run_wall = _time.perf_counter() - t0
                self.last_run_steps = self.step - steps0
                self.wall_time = wall0 + self.last_run_wall
                # before any reporter: a broken state never reaches a file
                self.health.check(self)
                for every, fn in self.callbacks:
                    if self.step % every == 0:
                        fn(self)
                for r in self.reporters:
                    r.after_step(self)
                if signals.pending:
                    raise KeyboardInterrupt(f"{signals.pending} at step {self.step}")
        except KeyboardInterrupt:
            if signals.mid_step:   # a second signal cut a step short: not a whole state
                self.failed = "interrupted twice, in the middle of a step"
            raise            # else the state is whole: the reporters' finish may checkpoint it
        except Exception as exc:
            self.failed = f"{type(exc).__name__}: {exc}"
            raise
        finally:
            signals.restore()
            self.last_run_wall = _time.perf_counter() - t0
            self.wall_time = wall0 + self.last_run_wall
            self.last_run_steps = self.step - steps0
            for r in self.reporters:
                r.finish(self)

    def state_is_finite(self) -> bool:
        """Whether the positions, velocities and densities of the moving particles are."""
        ps, i = self.particles, self.moving_idx
        return bool(np.isfinite(ps.x[i]).all() and np.isfinite(ps.v[i]).all()
                    and np.isfinite(ps.rho[i]).all() and math.isfinite(self.dt))

    # -- diagnostics ----------------------------------------------------------------
    def total_mass(self) -> float:
        return float(np.sum(self.particles.m[self.fluid_idx]))

    def total_momentum(self) -> np.ndarray:
        ps = self.particles
        return np.sum(ps.m[self.fluid_idx, None] * ps.v[self.fluid_idx], axis=0)

    def kinetic_energy(self) -> float:
        ps, i = self.particles, self.fluid_idx
        return float(0.5 * np.sum(ps.m[i] * np.einsum("ij,ij->i", ps.v[i], ps.v[i])))

    def max_density_error(self) -> float:
        i = self.fluid_idx
        if len(i) == 0:
            return 0.0
        return float(np.max(np.abs(self.particles.rho[i] / self.eos.rho0 - 1.0)))

    # -- checkpoint state --------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Complete state for an exact restart (a snapshot: arrays are copies)."""
        arrays = {k: v.copy() for k, v in self.particles.arrays().items()}
        # positions the neighbour list was built from; (0, 3) when the list is invalid
        # (particles were just added or removed): the next step rebuilds it anyway
        xb = self.nlist.x_build
        arrays["x_build"] = xb.copy() if xb is not None else np.zeros((0, 3))
        attrs: dict[str, Any] = {
            "time": self.time, "step": self.step, "dt": self.dt,
            "next_id": self.particles.next_id, "wall_time": self.wall_time,
        }
        for key, obj in self._stateful():
            for k, v in obj.state().items():
                attrs[f"{key}.{k}"] = v
        return {"arrays": arrays, "attrs": attrs}

    def _stateful(self) -> list[tuple[str, Any]]:
        """(key, object) of reporters/sources with state; keys are stable across runs."""
        comps = [("health", self.health), ("kernel", self.kernel), ("eos", self.eos),
                 ("force", self.force), ("wall", self.wall), ("integrator", self.integrator)]
        out: list[tuple[str, Any]] = [(k, c) for k, c in comps if c is not None]
        seen: dict[str, int] = {k: 1 for k, _ in comps}
        for obj in self.reporters + self.sources:
            if getattr(obj, "state", None) is None:
                continue
            base = getattr(obj, "state_key", None) or type(obj).__name__
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.append((base if n == 0 else f"{base}{n}", obj))
        return out

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state from get_state(); call before run()."""
        a, attrs = state["arrays"], state["attrs"]
        self.particles.set_arrays(a, attrs["next_id"])
        self.time = float(attrs["time"])
        self.step = int(attrs["step"])
        self.dt = float(attrs["dt"])
        self.wall_time = float(attrs.get("wall_time", 0.0))
        for key, obj in self._stateful():
            pre = f"{key}."
            obj.restore({k[len(pre):]: v for k, v in attrs.items() if k.startswith(pre)})
        self._restored = True
        # a checkpoint of the Verlet scheme holds the body of its last pass
        self._body_valid = "body" in a
        self._restored_x_build = np.array(a["x_build"], dtype=float, order="C", copy=True)
        if self._attached:
            self._rebuild_from(self._restored_x_build)

    def _rebuild_from(self, x_build: np.ndarray) -> None:
        self._index()
        if len(x_build) != len(self.particles):
            self.nlist.invalidate()
            return
        self.nlist.build(self.particles, self.domain, self.ckernel, self.n_threads,
                         x_build=x_build)
        self._index()
