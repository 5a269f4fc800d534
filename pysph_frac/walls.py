"""Wall boundaries: how fluid particles interact with fixed solid particles.

A WallBoundary is asked once per step, after density and pressure and before the
forces, to enforce its condition (e.g. the proximity-ratio bounce-back of Eq 19).
A scene without solid particles gets :class:`NoWall` and does no wall work.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import TYPE_CHECKING, Any

import numpy as np

from . import _core
from .params import Component, Param, ParameterError
from .registry import register

if TYPE_CHECKING:  # pragma: no cover
    from .simulation import Simulation


_SOLID_P = Param(
    "solid_pressure", "", "solid pressure treatment: 'eos' (EOS value), 'clamp' (max(EOS, 0)),"
    " 'rho0' (density fixed to rho0, P = 0)", default="clamp", kind="str",
    choices=("eos", "clamp", "rho0"),
)


_NO_SLIP = Param(
    "no_slip", "", "wall velocity seen by the viscous term: 'zero' (the wall velocity itself,"
    " as in the paper) or 'extrapolated' (2 v_wall - Shepard average of the fluid, Adami et al."
    " 2012)", default="extrapolated", kind="str", choices=("zero", "extrapolated"))


class WallBoundary(Component):
    """Base class.  ``solid_pressure`` chooses how solid particles get a pressure.

    Contract: ``setup(sim)`` once at attach; ``apply(sim)`` every step after the density
    and pressure update and before the accelerations (it may move fluid particles and
    change their velocities); ``state()``/``restore()`` carry its counters through a
    checkpoint.  ``needs_solid_density`` says whether the solids' density is summed.
    ``wants_phase_densities()`` asks the density pass for each fluid particle's n_f,
    n_s and solid colour gradient (``sim.phase_densities``), so that ``apply`` need
    not walk the rows again.

    The outermost layers of a finite wall lack kernel support behind them, so their
    summation density and EOS pressure are too low (docs/model.md §2 caveat).  The
    default 'clamp' uses max(P_EOS, 0), which removes the spurious suction on fluid
    next to the wall while keeping the compression response of the EOS.

    ``no_slip`` chooses the velocity of solid particles in the viscous term.  With
    'zero' (the paper's approach: solids carry the wall velocity) the no-slip plane
    lies 0.64 Δx *inside* the wall, behind the interface (measured in
    docs/walls_validation.md: Poiseuille flux +25 % at b = 16 Δx).  'extrapolated'
    (default) gives each wall particle 2 v_wall minus the Shepard-averaged fluid
    velocity around it, which moves the no-slip plane to the interface.
    """

    registry_kind = "wall"
    params = (_SOLID_P, _NO_SLIP)
    #: does the wall need the solid particles' density (and so active-solid rows)?
    needs_solid_density = True

    def setup(self, sim: Simulation) -> None:
        """Called once by ``Simulation.attach``."""

    def wants_phase_densities(self) -> bool:
        """Whether ``apply`` reads ``sim.phase_densities`` (asked at every step)."""
        return False

    @abstractmethod
    def apply(self, sim: Simulation) -> None:
        """Enforce the boundary after the density/pressure update of a step."""

    def effects(self) -> list[str]:
        return []



@register("wall", "none")
class NoWall(WallBoundary):
    """No wall treatment; solid particles (if any) still enter density and forces."""

    params = (_SOLID_P, _NO_SLIP)

    def apply(self, sim: Simulation) -> None:
        return


@register("wall", "particles")
class PlainParticleWall(NoWall):
    """Plain particle wall: solids enter the density sum, pressure, viscous (no-slip)
    and s_sf pairwise terms, with no bounce-back.  Relies on pressure alone to stop
    penetration; the baseline against which the proximity-ratio wall is judged."""


@register("wall", "proximity_ratio")
class ProximityRatioWall(WallBoundary):
    r"""Proximity-ratio wall of Shigorina et al. (2019), Eqs 12-19.

    For each fluid particle i with solid neighbours:

    .. math::
        n_i^\chi = \sum_j \delta_{\chi\psi_j} W_{ij},\quad
        \varphi_i = \frac{n_i^f}{n_i^f + n_i^s}

    and if :math:`\varphi_i <` ``threshold`` (0.5: the particle has crossed the
    fluid-solid interface) it is returned along the wall normal and reflected:

    .. math:: \mathbf r_i \leftarrow \mathbf r_i + w(1-2\varphi_i)\,\Delta x\,\hat{\mathbf n}_i,
              \qquad \mathbf v_i \leftarrow -\mathbf v_i,\quad \tilde{\mathbf v}_i
              \leftarrow -\tilde{\mathbf v}_i

    Choices where the paper is silent (docs/model.md §6):

    - ``guard_solid_fraction``: bounce only if also :math:`n_i^s > g\,n_0` with
      :math:`n_0 = \rho_0/m` the bulk number density.  A particle outside the wall has
      :math:`n^s < n_0/2` whatever fluid surrounds it, so thin films and contact
      lines (low :math:`n^f`, hence low φ) never trigger falsely.  Default 0.5.
    - ``normal``: "solid" uses :math:`\hat n = -\nabla c_s/|\nabla c_s|` (away from the
      solid, insensitive to missing fluid); "fluid" uses Eq 18, :math:`\nabla c_f`
      (the paper's), which tilts towards the fluid bulk at contact lines.
      Default "solid".
    - ``dx``: the Δx of Eq 19 [m]; default: the Simulation's dx.
    - ``stray_fraction``: a fluid particle near the wall with a fluid number density
      below this fraction of the bulk's (0.2; the contact line of a sessile drop has at
      least 0.36) carries no EOS tension.  Its summation density, half of it from the
      solids, gives it the full Tait tension, which pulls it onto the wall, and every
      bounce-back returns it at full speed: without this a single particle between
      two walls gains speed without bound (docs/stability.md).
    - ``reflect``: "full" inverts the whole velocity, v -> -v (the paper's Eq 19);
      "normal" inverts only the component into the wall, v -> v - 2 min(v.n, 0) n,
      and keeps the tangential motion, so that a bounce at a moving contact line does
      not also reverse the line's advance.  Default "normal": with "full" an advancing
      front in a dry fracture stalls (q = 0.2 K_s: stuck at 5.5-6 mm depth for 10 ms,
      "normal": 0.51 m/s, a plain wall without bounce-back: 0.51 m/s;
      docs/fracture_study.md), and a 4000-cell sessile drop bounces 377 times against
      65 (docs/calibration.md).  No-slip comes from the viscous wall term, not from
      the bounce.
    """

    params = (
        _SOLID_P,
        _NO_SLIP,
        Param("w", "1", "bounce-back return factor", default=1.0, low=0.0, high=2.0),
        Param("threshold", "1", "proximity ratio below which a particle bounces", default=0.5,
              low=0.0, low_open=True, high=1.0),
        Param("guard_solid_fraction", "1", "also require n_s > this x n0", default=0.5,
              low=0.0, high=1.0),
        Param("normal", "", "wall normal: 'solid' or 'fluid' colour gradient", default="solid",
              kind="str", choices=("solid", "fluid")),
        Param("dx", "m", "particle spacing in Eq 19 (None: the Simulation's)", default=None,
              low=0.0, low_open=True, allow_none=True),
        Param("reflect", "", "velocity after a bounce: 'full' (v -> -v, the paper's) or "
              "'normal' (only the component into the wall is inverted)", default="normal",
              kind="str", choices=("full", "normal")),
        Param("stray_fraction", "1", "a fluid particle near a wall with a fluid number "
              "density below this fraction of the bulk's (a stray particle or a cluster of a "
              "few) carries no EOS tension: P = max(P, 0); 0: off", default=0.2, low=0.0,
              high=1.0),
    )

    def setup(self, sim: Simulation) -> None:
        self._dx = self.dx if self.dx is not None else sim.dx
        if self._dx is None:
            raise ParameterError("ProximityRatioWall needs dx (give it, or Simulation(dx=...))")
        if not hasattr(self, "n_bounced"):   # (a restored checkpoint has set it already)
            self.n_bounced = 0    # cumulative count of bounce-backs
        self.last_phi = None

    def wants_phase_densities(self) -> bool:
        return self.normal == "solid"

    def effects(self) -> list[str]:
        return [f"proximity-ratio bounce-back (phi < {self.threshold:g}, "
                f"normal from {self.normal} colour)"]

    def apply(self, sim: Simulation) -> None:
        rows = sim.nlist.near_wall_rows()
        if rows is None or len(rows.query) == 0:
            return
        ps = sim.particles
        fused = sim.phase_densities if self.normal == "solid" else None
        if fused is not None:      # from the density pass of this step (same positions)
            q = rows.query
            n_f, n_s, grad_c = fused[0][q], fused[1][q], fused[2][q]
        else:
            nq = len(rows.query)
            n_f = np.empty(nq)
            n_s = np.empty(nq)
            grad_c = np.empty((nq, 3))
            _core.phase_densities(ps.x, ps.m, ps.rho, ps.phase, rows.query, rows.offsets,
                                  rows.nbrs, sim.ckernel, sim.domain.cbox, n_f, n_s, grad_c,
                                  sim.n_threads, 1 if self.normal == "solid" else 0)
        phi = n_f / (n_f + n_s)
        n0 = sim.eos.rho0 / ps.m[rows.query]
        if self.stray_fraction > 0 and sim.eos.carries_tension:   # (none to remove otherwise)
            # A stray particle at a wall sits at about half the bulk density (its solid
            # neighbours), so the Tait EOS gives it the full tension -rho0 c^2/gamma, and
            # P/rho^2 pulls it onto the wall; each bounce-back then returns it along the
            # normal at its full speed: an energy pump (a single particle between two
            # walls reached 33 m/s in 12 ms).  No EOS tension where there is no liquid.
            stray = rows.query[n_f < self.stray_fraction * n0]
            if len(stray):
                ps.p[stray] = np.maximum(ps.p[stray], 0.0)
        hit = (phi < self.threshold) & (n_s > self.guard_solid_fraction * n0)
        self.last_phi = (rows.query, phi)
        if not np.any(hit):
            return
        i = rows.query[hit]
        g = grad_c[hit]
        if self.normal == "solid":
            g = -g
        norm = np.linalg.norm(g, axis=1)
        nhat = np.divide(g, norm[:, None], out=np.zeros_like(g), where=norm[:, None] > 0)
        ps.x[i] += (self.w * (1.0 - 2.0 * phi[hit]) * self._dx)[:, None] * nhat
        if self.reflect == "full":
            ps.v[i] *= -1.0
            ps.vest[i] *= -1.0
        else:
            for arr in (ps.v, ps.vest):
                vn = np.minimum(np.einsum("ij,ij->i", arr[i], nhat), 0.0)
                arr[i] -= 2.0 * vn[:, None] * nhat
        self.n_bounced += int(len(i))

    def state(self) -> dict[str, Any]:
        return {"n_bounced": int(getattr(self, "n_bounced", 0))}

    def restore(self, st: dict[str, Any]) -> None:
        self.n_bounced = int(st.get("n_bounced", getattr(self, "n_bounced", 0)))
