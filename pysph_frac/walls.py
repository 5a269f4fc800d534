"""Wall boundaries: how fluid particles interact with fixed solid particles.

A WallBoundary is asked once per step, after density and pressure and before the
forces, to enforce its condition (e.g. the proximity-ratio bounce-back of Eq 19).
A scene without solid particles gets :class:`NoWall` and does no wall work.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .params import Component, Param
from .registry import register

if TYPE_CHECKING:  # pragma: no cover
    from .simulation import Simulation


_SOLID_P = Param(
    "solid_pressure", "", "solid pressure treatment: 'eos' (EOS value), 'clamp' (max(EOS, 0)),"
    " 'rho0' (density fixed to rho0, P = 0)", default="clamp", kind="str",
    choices=("eos", "clamp", "rho0"),
)


class WallBoundary(Component):
    """Base class.  ``solid_pressure`` chooses how solid particles get a pressure.

    The outermost layers of a finite wall lack kernel support behind them, so their
    summation density and EOS pressure are too low (physics.md §2 caveat).  The
    default 'clamp' uses max(P_EOS, 0), which removes the spurious suction on fluid
    next to the wall while keeping the compression response of the EOS.
    """

    registry_kind = "wall"
    params = (_SOLID_P,)
    #: does the wall need the solid particles' density (and so active-solid rows)?
    needs_solid_density = True

    def setup(self, sim: Simulation) -> None:
        """Called once when the Simulation is assembled."""

    def apply(self, sim: Simulation) -> None:
        """Enforce the boundary after the density/pressure update of a step."""

    def effects(self) -> list[str]:
        return []


@register("wall", "none")
class NoWall(WallBoundary):
    """No wall treatment; solid particles (if any) still enter density and forces."""

    params = (_SOLID_P,)
