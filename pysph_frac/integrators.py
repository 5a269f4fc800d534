"""Time integration: the modified velocity-Verlet scheme and its time-step control."""

from __future__ import annotations

import math
from abc import abstractmethod
from typing import TYPE_CHECKING

from . import _core
from .params import Component, Param
from .registry import register

if TYPE_CHECKING:  # pragma: no cover
    from .simulation import Simulation


class Integrator(Component):
    """Base class: ``predict`` before the force update, ``correct`` after, ``next_dt``.

    Contract, per step (``Simulation.advance``): ``predict(sim, dt)`` moves the particles
    ``sim.moving_idx`` (the fluid) and must set ``sim.particles.vest``, the velocity the
    viscous term reads at the new positions; then the Simulation updates densities,
    walls and accelerations ``sim.particles.a`` [m/s^2]; ``correct(sim, dt)`` completes
    the velocities; ``next_dt(sim)`` [s] returns the next step (finite, > 0).  Between
    ``predict`` and ``correct``, ``sim.particles.v`` must be the velocity the particles
    moved with over the step (x^{n+1} = x^n + dt v): the continuity density integrates
    with it.  Its parameters are read at every call.
    """

    registry_kind = "integrator"

    @abstractmethod
    def predict(self, sim: Simulation, dt: float) -> None:
        """Positions and the estimated velocity ``vest`` before the force update."""

    @abstractmethod
    def correct(self, sim: Simulation, dt: float) -> None:
        """Velocities after the force update."""

    @abstractmethod
    def next_dt(self, sim: Simulation) -> float:
        """The next time step [s]."""


@register("integrator", "verlet")
class ModifiedVelocityVerlet(Integrator):
    r"""Modified velocity Verlet of Shigorina et al. (2019), Eq 20 (LAMMPS ``fix sph``).

    .. math::
        v^{n+1/2} = v^n + \tfrac{\Delta t}{2} a^n,\quad
        \tilde v^{n+1} = v^n + \Delta t\, a^n,\quad
        r^{n+1} = r^n + \Delta t\, v^{n+1/2}

    then :math:`a^{n+1}` from Eq 5 with the extrapolated :math:`\tilde v` in the viscous
    term, and :math:`v^{n+1} = v^{n+1/2} + \tfrac{\Delta t}{2} a^{n+1}`.

    Time step (§8, Morris 1997 rewritten for support h = ``h_scale`` × smoothing
    length) unless ``dt`` is fixed:

    .. math::
        \Delta t = s\,\min\Big(C_a\frac{h}{k(c+|v|_{max})},\ C_\nu\frac{\rho_0 h^2}{k^2\mu},\
        C_f\sqrt{\frac{h}{k|a|_{max}}}\Big)

    with s = ``safety``, k = ``h_scale``.
    """

    params = (
        Param("dt", "s", "fixed time step (None: adaptive)", default=None, low=0.0,
              low_open=True, allow_none=True),
        Param("safety", "1", "factor on the adaptive limit", default=1.0, low=0.0,
              low_open=True, high=2.0),
        Param("cfl_acoustic", "1", "acoustic CFL number C_a", default=0.25, low=0.0,
              low_open=True),
        Param("cfl_viscous", "1", "viscous number C_nu", default=0.125, low=0.0, low_open=True),
        Param("cfl_force", "1", "acceleration number C_f", default=0.25, low=0.0, low_open=True),
        Param("h_scale", "1", "support / smoothing length k in the limits", default=3.0,
              low=1.0),
        Param("dt_max", "s", "upper bound on the adaptive step", default=None, low=0.0,
              low_open=True, allow_none=True),
    )

    def predict(self, sim: Simulation, dt: float) -> None:
        ps = sim.particles
        _core.verlet_predict(ps.x, ps.v, ps.a, ps.vest, sim.moving_idx, dt, sim.n_threads)

    def correct(self, sim: Simulation, dt: float) -> None:
        ps = sim.particles
        _core.verlet_correct(ps.v, ps.a, sim.moving_idx, dt, sim.n_threads)

    def limits(self, sim: Simulation) -> dict[str, float]:
        """The three limits [s] at the current state."""
        ps, idx = sim.particles, sim.moving_idx
        if len(idx):
            vmax, amax, _, _ = _core.state_extrema(ps.x, ps.v, ps.a, ps.rho, idx,
                                                   sim.n_threads)
        else:
            vmax = amax = 0.0
        return self.limit_values(sim.h, sim.eos.c, sim.eos.rho0, sim.mu, vmax, amax)

    def limit_values(self, h: float, c: float, rho0: float, mu: float, vmax: float,
                     amax: float) -> dict[str, float]:
        """The three limits [s] for support h [m], sound speed c [m/s], density rho0
        [kg/m^3], viscosity mu [Pa s], largest speed [m/s] and acceleration [m/s^2]."""
        k = self.h_scale
        out = {"acoustic": self.cfl_acoustic * h / (k * (c + vmax))}
        out["viscous"] = (self.cfl_viscous * rho0 * h * h / (k * k * mu)
                          if mu > 0 else math.inf)
        out["acceleration"] = (self.cfl_force * math.sqrt(h / (k * amax))
                               if amax > 0 else math.inf)
        return out

    def step_for(self, limits: dict[str, float]) -> float:
        """The step [s] these limits allow: the fixed dt, or safety x the smallest
        limit, capped at dt_max."""
        if self.dt is not None:
            return self.dt
        dt = self.safety * min(limits.values())
        return dt if self.dt_max is None else min(dt, self.dt_max)

    def next_dt(self, sim: Simulation) -> float:
        if self.dt is not None:
            return self.dt
        return self.step_for(self.limits(sim))
