"""Equations of state P(rho) for weakly compressible SPH.

Built-in EOS map to compiled per-particle loops.  A user subclass that overrides
:meth:`EquationOfState.pressure` is called once per step on the whole array
(vectorised NumPy, per particle, never per pair).
"""

from __future__ import annotations

import math
from abc import abstractmethod

import numpy as np

from . import _core
from .params import Component, Param, ParameterError
from .registry import register

_RHO0 = Param("rho0", "kg/m^3", "reference density", default=1000.0, low=0.0, low_open=True)
_C = Param("c", "m/s", "numerical speed of sound", default=2.5, low=0.0, low_open=True)
_TENSION = Param("tension", "", "'none': the fluid's P = max(P(rho), 0), no tension; "
                 "'full': P(rho) as written (the paper's); 'bulk': tension only where the "
                 "kernel support is complete (away from free surfaces)", default="none",
                 kind="str", choices=("full", "none", "bulk"))
_TIC = Param("tic", "", "tensile-instability control (Sun et al. 2017): a particle under "
             "tension takes its pressure term in the difference form "
             "-sum_j m_j (P_j - P_i)/(rho_i rho_j) grad W, in which a uniform pressure "
             "exerts no force (momentum is then not exactly conserved)", default=False,
             kind="bool")
_BULK_FROM = Param("bulk_from", "1", "with tension = 'bulk': no tension within this distance "
                   "of a free-surface particle, in units of h", default=0.4, low=0.0,
                   high=1.0, high_open=True)
_BULK_TO = Param("bulk_to", "1", "with tension = 'bulk': the full tension beyond this "
                 "distance of a free-surface particle, in units of h (linear from "
                 "bulk_from)", default=0.8, low=0.0, low_open=True, high=1.0)
_BULK_COUNT = Param("bulk_count", "1", "with tension = 'bulk': a particle with fewer than this "
                    "fraction of the lattice count of neighbours within h is at a free "
                    "surface", default=0.9, low=0.0, low_open=True, high=1.0)


class EquationOfState(Component):
    """Base class: ``pressure(rho)`` [Pa] from density [kg/m^3]; ``c`` [m/s] sets the CFL.

    Contract: P(ρ0) = 0 and dP/dρ > 0 at ρ0 (checked when the Simulation is made).
    ``tension`` chooses whether the fluid carries negative pressures: ``"none"``
    (the default) uses max(P(ρ), 0) (:attr:`p_min`), ``"full"`` P(ρ) as written (the
    paper's Eq 7).  Summation density falls by 20-50 % within h of a free surface, so
    with ``"full"`` every cut support is under a tension of order ρ0c²/γ, which is not
    a physical stress: a freshly cut surface stores about ten times its surface energy
    σA in it and snaps, at speeds that grow with c (docs/liquid.md).  With ``"none"``
    the cohesion comes from the pairwise force alone, and σ hardly depends on c.
    ``"bulk"`` carries the full tension only where the kernel support is complete:
    none within ``bulk_from`` h of a free-surface particle (fewer than ``bulk_count`` ×
    the lattice count of neighbours within h, :mod:`pysph_frac.surface`), all of it
    beyond ``bulk_to`` h, linear between.  ``tic`` applies the tensile-instability
    control to every fluid particle under tension; without it a stretched bulk clumps
    (docs/liquid.md measures both).
    Solid particles are not affected (``WallBoundary.solid_pressure``).
    :meth:`apply` is called once per step on the whole array of fluid (and active solid)
    densities; a subclass that overrides only :meth:`pressure` is evaluated vectorised in
    NumPy, per particle, never per pair.  Parameters are read at every call, so they may
    be changed between steps.
    """

    registry_kind = "eos"
    params = (_RHO0, _C, _TENSION, _BULK_FROM, _BULK_TO, _BULK_COUNT, _TIC)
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

    @property
    def p_min(self) -> float:
        """Lowest pressure a free-surface particle carries [Pa]: -inf (``tension =
        "full"``) or 0 (``"none"``, ``"bulk"``)."""
        # a subclass whose own ``params`` leave ``tension`` out keeps the full EOS
        return -math.inf if getattr(self, "tension", "full") == "full" else 0.0

    def effective_pressure(self, rho: np.ndarray) -> np.ndarray:
        """The pressure max(P(ρ), p_min) [Pa] of a free-surface particle, vectorised."""
        return np.maximum(self.pressure(rho), self.p_min)

    @property
    def carries_tension(self) -> bool:
        """Whether any fluid particle may get a negative pressure ("full", "bulk")."""
        return getattr(self, "tension", "full") != "none"

    @property
    def bulk_tension(self) -> bool:
        """Whether the tension depends on the distance to the free surface (``"bulk"``)."""
        return getattr(self, "tension", "full") == "bulk"

    @property
    def bulk_range(self) -> tuple[float, float]:
        """(bulk_from, bulk_to) in units of h (defaults for a subclass without them)."""
        return (float(getattr(self, "bulk_from", _BULK_FROM.default)),
                float(getattr(self, "bulk_to", _BULK_TO.default)))

    @property
    def bulk_surface_count(self) -> float:
        """``bulk_count``: the free-surface threshold of the neighbour count [1]."""
        return float(getattr(self, "bulk_count", _BULK_COUNT.default))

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
    [kg/m^3], ``c`` [m/s], ``gamma`` [1], ``tension`` ("full", "none" or "bulk", with
    ``bulk_from``, ``bulk_to`` [h] and ``bulk_count`` [1]) and ``tic``
    (:class:`EquationOfState`).
    """

    params = (_RHO0, _C, Param("gamma", "1", "Tait exponent", default=7.0, low=1.0), _TENSION,
              _BULK_FROM, _BULK_TO, _BULK_COUNT, _TIC)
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

    Parameters: ``rho0`` [kg/m^3], ``c`` [m/s], ``tension`` ("full", "none" or "bulk",
    with ``bulk_from``, ``bulk_to`` [h] and ``bulk_count`` [1]) and ``tic``.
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
    if eos.bulk_tension:
        lo, hi = eos.bulk_range
        if not lo < hi:
            raise ParameterError(f"{type(eos).__name__}: eos.bulk_from = {lo} must be below "
                                 f"eos.bulk_to = {hi} (both in units of h, "
                                 "0 <= bulk_from < bulk_to <= 1)")
