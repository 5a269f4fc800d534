"""Smoothing kernels W(r, h) with compact support h.

Each kernel is a Python class (parameters, maths, vectorised NumPy evaluation)
with a compiled twin (:class:`pysph_frac._core.CKernel`).  Built-in kernels map
to analytic compiled evaluators.  A user subclass that overrides :meth:`Kernel.w`
and :meth:`Kernel.dwdr` in pure Python is *tabulated* on a uniform grid over
[0, h] and interpolated linearly inside the compiled loops: it runs at compiled
speed and never costs a Python call per pair.  :meth:`Kernel.tabulation_error`
reports the interpolation error.
"""

from __future__ import annotations

import logging
import math
from abc import abstractmethod

import numpy as np

from . import _core
from .params import Component, Param, ParameterError
from .registry import register


def _simpson(y: np.ndarray, x: np.ndarray) -> float:
    from scipy.integrate import simpson

    return float(simpson(y, x=x))

log = logging.getLogger(__name__)

_H = Param("h", "m", "kernel support radius (W = 0 for r >= h)", low=0.0, low_open=True)


class Kernel(Component):
    r"""Base class of radially symmetric 3-D kernels with support h.

    Subclasses implement ``w(r)`` [m^-3] and ``dwdr(r)`` [m^-4] as vectorised NumPy
    functions that vanish for :math:`r \ge h`, with :math:`\int W\,dV = 1`.
    The compiled loops use W and :math:`F(r) = \frac{1}{r}\frac{\partial W}{\partial r}`
    (finite at r = 0), so that :math:`\nabla_i W_{ij} = F(r_{ij})\,\mathbf r_{ij}`.

    Contract: ``Simulation.attach`` calls :meth:`check` (normalisation and a gradient that
    belongs to W, each within 1e-3) and :meth:`compiled` once; nothing is called per step
    or per pair.  ``h`` [m] cannot change after attach (the neighbour lists depend on it).
    """

    registry_kind = "kernel"
    params = (_H,)
    #: compiled analytic twin (``_core`` kind id) of this exact class, or None
    _compiled_kind: int | None = None

    @abstractmethod
    def w(self, r: np.ndarray) -> np.ndarray:
        """W(r) [m^-3], vectorised, 0 for r >= h."""

    @abstractmethod
    def dwdr(self, r: np.ndarray) -> np.ndarray:
        """dW/dr [m^-4], vectorised, 0 for r >= h; the derivative of :meth:`w`."""

    def fr(self, r: np.ndarray) -> np.ndarray:
        """(1/r) dW/dr, with the r -> 0 limit taken one part in 1e6 of h away."""
        r = np.asarray(r, dtype=float)
        eps = 1e-6 * self.h
        rr = np.maximum(r, eps)
        return np.where(r < self.h, self.dwdr(rr) / rr, 0.0)

    def _fr_for_table(self, r: np.ndarray) -> np.ndarray:
        """F = (1/r) dW/dr from this class's own maths.  A closed-form ``fr`` is used only
        if it is defined with (or after) the ``dwdr`` in use: a subclass of a built-in
        kernel that overrides ``w`` and ``dwdr`` must not inherit the built-in F."""
        mro = type(self).__mro__
        owner_d = next(c for c in mro if "dwdr" in c.__dict__)
        owner_f = next(c for c in mro if "fr" in c.__dict__)
        if owner_f is not Kernel and issubclass(owner_f, owner_d):
            return self.fr(r)
        return Kernel.fr(self, r)

    def check(self) -> None:
        """The contract, checked at attach: ∫ W dV = 1 and ∫_0^h dW/dr dr = −W(0), each
        within 1e-3 (a gradient that does not belong to W fails the second)."""
        r = np.linspace(0.0, self.h, 4001)
        w = np.asarray(self.w(r), dtype=float)
        d = np.asarray(self.dwdr(r), dtype=float)
        name = type(self).__name__
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(d))):
            raise ParameterError(f"kernel {name}: w or dwdr is not finite on [0, h]")
        norm = float(_simpson(4.0 * math.pi * r * r * w, r))
        if abs(norm - 1.0) > 1e-3:
            raise ParameterError(f"kernel {name}: the integral of W over its support is "
                                 f"{norm:.6g}, must be 1 within 1e-3 (normalise w)")
        jump = float(_simpson(d, r)) + float(w[0])
        if abs(jump) > 1e-3 * abs(float(w[0])):
            raise ParameterError(
                f"kernel {name}: dwdr is not the derivative of w (the integral of dwdr over "
                f"[0, h] is {jump - float(w[0]):.6g}, -W(0) = {-float(w[0]):.6g})")

    # -- compiled twin -------------------------------------------------------
    def uses_table(self) -> bool:
        """True when this object's class overrides the maths of its compiled twin."""
        cls = type(self)
        for base in cls.__mro__:
            kind = base.__dict__.get("_compiled_kind")
            if kind is not None:
                return cls.w is not base.w or cls.dwdr is not base.dwdr or (
                    cls.fr is not base.fr
                )
        return True

    def compiled(self, n_table: int = 8193) -> _core.CKernel:
        """The compiled twin: analytic where available, else a table of n_table points."""
        if not self.uses_table():
            return _core.CKernel(self._compiled_kind, self.h, self.alpha())
        r = np.linspace(0.0, self.h, n_table)
        w_tab = np.asarray(self.w(r), dtype=float)
        fr_tab = np.asarray(self._fr_for_table(r), dtype=float)
        if not (np.all(np.isfinite(w_tab)) and np.all(np.isfinite(fr_tab))):
            raise ValueError(f"{type(self).__name__}: w or dwdr is not finite on [0, h]")
        err = self.tabulation_error(n_table)
        log.info(
            "kernel %s tabulated on %d points: max rel. error W %.2e, dW/dr %.2e",
            type(self).__name__, n_table, err["w"], err["fr"],
        )
        return _core.CKernel(2, self.h, 0.0, w_tab, fr_tab)

    def alpha(self) -> float:
        """Normalisation constant of the analytic form [m^-3]."""
        raise NotImplementedError

    def tabulation_error(self, n_table: int = 8193, n_check: int = 20011) -> dict[str, float]:
        """Max error of the linear table relative to max|W| and max|F| on [0, h)."""
        grid = np.linspace(0, self.h, n_table)
        ck = _core.CKernel(2, self.h, 0.0, self.w(grid), self._fr_for_table(grid))
        r = np.linspace(0.0, self.h, n_check, endpoint=False)
        w_ex, f_ex = self.w(r), self._fr_for_table(r)
        return {
            "w": float(np.max(np.abs(ck.w(r) - w_ex)) / np.max(np.abs(w_ex))),
            "fr": float(np.max(np.abs(ck.fr(r) - f_ex)) / np.max(np.abs(f_ex))),
        }

    def neighbours_per_particle(self, dx: float) -> float:
        """Continuum neighbour count 4/3 pi (h/dx)^3 on a lattice of spacing dx."""
        return 4.0 / 3.0 * math.pi * (self.h / dx) ** 3


@register("kernel", "wendland_c2")
class WendlandC2(Kernel):
    r"""Wendland C2 kernel in 3-D with support h (Eq 10 of Shigorina et al. 2019).

    .. math:: W(r,h) = \frac{21}{2\pi h^3}\,(1-q)^4(1+4q), \quad q = r/h < 1

    .. math:: \frac{\partial W}{\partial r} = -\frac{210}{\pi h^5}\,r\,(1-q)^3

    References: Wendland (1995), Adv. Comput. Math. 4:389.
    """

    _compiled_kind = 0

    def alpha(self) -> float:
        return 21.0 / (2.0 * math.pi * self.h**3)

    def w(self, r: np.ndarray) -> np.ndarray:
        q = np.asarray(r, dtype=float) / self.h
        return np.where(q < 1.0, self.alpha() * (1 - q) ** 4 * (1 + 4 * q), 0.0)

    def dwdr(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        q = r / self.h
        return np.where(q < 1.0, -20.0 * self.alpha() * r * (1 - q) ** 3 / self.h**2, 0.0)

    def fr(self, r: np.ndarray) -> np.ndarray:
        q = np.asarray(r, dtype=float) / self.h
        return np.where(q < 1.0, -20.0 * self.alpha() * (1 - q) ** 3 / self.h**2, 0.0)


@register("kernel", "cubic_spline")
class CubicSpline(Kernel):
    r"""M4 cubic spline in 3-D with support h (Monaghan & Lattanzio 1985).

    .. math:: W = \frac{8}{\pi h^3} f(q),\quad f = 1-6q^2+6q^3\ (q\le\tfrac12),\ 2(1-q)^3\
              (\tfrac12<q<1)
    """

    _compiled_kind = 1

    def alpha(self) -> float:
        return 8.0 / (math.pi * self.h**3)

    def w(self, r: np.ndarray) -> np.ndarray:
        q = np.asarray(r, dtype=float) / self.h
        f = np.where(q <= 0.5, 1 - 6 * q**2 + 6 * q**3, 2 * np.clip(1 - q, 0, None) ** 3)
        return np.where(q < 1.0, self.alpha() * f, 0.0)

    def dwdr(self, r: np.ndarray) -> np.ndarray:
        q = np.asarray(r, dtype=float) / self.h
        df = np.where(q <= 0.5, -12 * q + 18 * q**2, -6 * np.clip(1 - q, 0, None) ** 2)
        return np.where(q < 1.0, self.alpha() * df / self.h, 0.0)

    def fr(self, r: np.ndarray) -> np.ndarray:
        q = np.asarray(r, dtype=float) / self.h
        qs = np.maximum(q, 1e-300)
        g = np.where(q <= 0.5, -12 + 18 * q, -6 * np.clip(1 - q, 0, None) ** 2 / qs)
        return np.where(q < 1.0, self.alpha() * g / self.h**2, 0.0)


def support_from_n(dx: float, n_neighbours: float = 40.0) -> float:
    """h = N^(1/3) dx: N particles in a volume h^3 (paper: N = 40, h = 3.42 dx) [m]."""
    return n_neighbours ** (1.0 / 3.0) * dx
