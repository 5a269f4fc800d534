"""Equations of state P(rho) for weakly compressible SPH.

Built-in EOS map to compiled per-particle loops.  A user subclass that overrides
:meth:`EquationOfState.pressure` is called once per step on the whole array
(vectorised NumPy, per particle, never per pair).
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np

from . import _core
from .params import Component, Param, ParameterError
from .registry import register

_RHO0 = Param("rho0", "kg/m^3", "reference density", default=1000.0, low=0.0, low_open=True)
_C = Param("c", "m/s", "numerical speed of sound", default=2.5, low=0.0, low_open=True)


class EquationOfState(Component):
    """Base class: ``pressure(rho)`` [Pa] from density [kg/m^3]; ``c`` [m/s] sets the CFL.

    Contract: P(ρ0) = 0 and dP/dρ > 0 at ρ0 (checked when the Simulation is made).
    :meth:`apply` is called once per step on the whole array of fluid (and active solid)
    densities; a subclass that overrides only :meth:`pressure` is evaluated vectorised in
    NumPy, per particle, never per pair.  Parameters are read at every call, so they may
    be changed between steps.
    """

    registry_kind = "eos"
    params = (_RHO0, _C)
    _compiled = False

    @abstractmethod
    def pressure(self, rho: np.ndarray) -> np.ndarray:
        """P(ρ) [Pa], vectorised."""

    def density(self, p: np.ndarray) -> np.ndarray:
        """Inverse of pressure(), by Newton iteration (override for closed forms)."""
        p = np.asarray(p, dtype=float)
        rho = np.full_like(p, self.rho0)
        for _ in range(50):
            dp = (self.pressure(rho + 1e-6 * self.rho0) - self.pressure(rho)) / (1e-6 * self.rho0)
            rho = rho - (self.pressure(rho) - p) / dp
        return rho

    def uses_python(self) -> bool:
        cls = type(self)
        for base in cls.__mro__:
            if base.__dict__.get("_compiled"):
                return cls.pressure is not base.pressure
        return True

    def apply(self, rho: np.ndarray, idx: np.ndarray, p: np.ndarray, p_min: float,
              n_threads: int) -> None:
        """p[idx] = max(P(rho[idx]), p_min)."""
        if len(idx) == 0:
            return
        if self.uses_python():
            p[idx] = np.maximum(self.pressure(rho[idx]), p_min)
        else:
            self._apply_compiled(rho, idx, p, p_min, n_threads)

    def _apply_compiled(self, rho, idx, p, p_min, n_threads):  # pragma: no cover
        raise NotImplementedError


@register("eos", "tait")
class Tait(EquationOfState):
    r"""Tait (Batchelor 1967) equation of state, Eq 7 of Shigorina et al. (2019).

    .. math:: P = \frac{c^2\rho_0}{\gamma}\left[\left(\frac{\rho}{\rho_0}\right)^\gamma - 1\right]

    No background pressure (as in LAMMPS ``sph/taitwater``).  Parameters: ``rho0``
    [kg/m^3], ``c`` [m/s], ``gamma`` [1].
    """

    params = (_RHO0, _C, Param("gamma", "1", "Tait exponent", default=7.0, low=1.0))
    _compiled = True

    @property
    def B(self) -> float:
        """Stiffness c^2 rho0 / gamma [Pa]."""
        return self.c**2 * self.rho0 / self.gamma

    def pressure(self, rho: np.ndarray) -> np.ndarray:
        return self.B * ((np.asarray(rho, dtype=float) / self.rho0) ** self.gamma - 1.0)

    def density(self, p: np.ndarray) -> np.ndarray:
        return self.rho0 * (1.0 + np.asarray(p, dtype=float) / self.B) ** (1.0 / self.gamma)

    def _apply_compiled(self, rho, idx, p, p_min, n_threads):
        _core.tait_pressure(rho, idx, self.rho0, self.c, self.gamma, p, p_min, n_threads)


@register("eos", "linear")
class Linear(EquationOfState):
    r"""Linear (Cole-free, isothermal) equation of state :math:`P = c^2(\rho-\rho_0)`.

    Parameters: ``rho0`` [kg/m^3], ``c`` [m/s].
    """

    _compiled = True

    def pressure(self, rho: np.ndarray) -> np.ndarray:
        return self.c**2 * (np.asarray(rho, dtype=float) - self.rho0)

    def density(self, p: np.ndarray) -> np.ndarray:
        return self.rho0 + np.asarray(p, dtype=float) / self.c**2

    def _apply_compiled(self, rho, idx, p, p_min, n_threads):
        _core.linear_pressure(rho, idx, self.rho0, self.c, p, p_min, n_threads)


def check_eos(eos: EquationOfState) -> None:
    """Sanity: P(rho0) = 0 and dP/drho > 0 at rho0."""
    p0 = float(np.asarray(eos.pressure(np.array([eos.rho0])))[0])
    d = float(np.asarray(eos.pressure(np.array([1.001 * eos.rho0])))[0]) - p0
    if abs(p0) > 1e-9 * max(1.0, eos.c**2 * eos.rho0) or d <= 0:
        raise ParameterError(f"{type(eos).__name__}: need P(rho0) = 0 and dP/drho > 0")
