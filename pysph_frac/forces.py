r"""Pairwise interaction forces F_ij that create surface tension and wetting.

A force is a radial shape function times a strength s per pair of phases:

.. math:: \mathbf F_{ij} = s_{\psi_i\psi_j}\, f(r_{ij})\, \hat{\mathbf r}_{ij}, \qquad r_{ij} < h

with f dimensionless (positive = repulsion) and s in newtons.  Solid-fluid pairs
may have their own shape (:meth:`InteractionForce.solid_shape`, by default the
fluid-fluid one).  Built-in shapes have analytic compiled twins; a user subclass
overriding :meth:`shape` or :meth:`solid_shape` is tabulated automatically.
"""

from __future__ import annotations

import logging
import math
from abc import abstractmethod

import numpy as np
from scipy import integrate

from . import _core
from .params import Component, Param
from .registry import register

log = logging.getLogger(__name__)

FLUID, SOLID = 0, 1


class InteractionForce(Component):
    """Base class: dimensionless ``shape(r, h)`` and strengths s_ff, s_sf [N].

    Solid-solid pairs are never evaluated (solids are fixed).  Contract:
    ``Simulation.attach`` calls :meth:`compiled` once (a built-in shape maps to an
    analytic evaluator, any other is tabulated); a strength changed after attach is
    passed on to the compiled twin by the Simulation.
    """

    registry_kind = "force"
    params = (
        Param("s_ff", "N", "fluid-fluid interaction strength", low=0.0),
        Param("s_sf", "N", "solid-fluid interaction strength", default=0.0, low=0.0),
    )
    _compiled_kind: int | None = None

    @abstractmethod
    def shape(self, r: np.ndarray, h: float) -> np.ndarray:
        """Dimensionless f(r) of fluid-fluid pairs (positive: repulsion), vectorised,
        0 for r >= h."""

    def solid_shape(self, r: np.ndarray, h: float) -> np.ndarray:
        """Dimensionless f(r) of solid-fluid pairs; by default :meth:`shape`."""
        return self.shape(r, h)

    def pair_shape(self, r: np.ndarray, h: float, pair: int) -> np.ndarray:
        """f(r) of pair index ``pair`` (0 fluid-fluid, 1 solid-fluid)."""
        return self.solid_shape(r, h) if pair else self.shape(r, h)

    def strength_matrix(self) -> np.ndarray:
        """s indexed [phase_i, phase_j] (0 fluid, 1 solid) [N]."""
        return np.array([[self.s_ff, self.s_sf], [self.s_sf, 0.0]])

    def active(self) -> bool:
        return self.s_ff != 0.0 or self.s_sf != 0.0

    def uses_table(self) -> bool:
        cls = type(self)
        for base in cls.__mro__:
            if base.__dict__.get("_compiled_kind") is not None:
                return cls.shape is not base.shape or cls.solid_shape is not base.solid_shape
        return True

    def compiled(self, h: float, n_table: int = 8193) -> _core.CForce:
        if not self.uses_table():
            return _core.CForce(self._compiled_kind, h, self.strength_matrix())
        r = np.linspace(0.0, h, n_table)
        tabs = [np.asarray(self.pair_shape(r, h, k), dtype=float) for k in (0, 1)]
        ck = _core.CForce(3, h, self.strength_matrix(), tabs[0], 0.0, None, tabs[1])
        rc = np.linspace(0.0, h, 20011, endpoint=False)
        for k in (0, 1):
            ex = self.pair_shape(rc, h, k)
            err = float(np.max(np.abs(ck.shape(rc, k) - ex)) / max(np.max(np.abs(ex)), 1e-300))
            log.info("force %s (%s pairs) tabulated on %d points: max rel. error %.2e",
                     type(self).__name__, ("fluid-fluid", "solid-fluid")[k], n_table, err)
        return ck

    # -- mean-field relations (docs/model.md section 5) --------------------------
    def lambda_coefficient(self, h: float, pair: int = 0) -> float:
        r"""λ in σ = λ s_ff n0²: :math:`\lambda = -\frac{\pi}{8}\int_0^h r^4 f(r)\,dr` [m^5]
        (``pair`` 1: the same integral of the solid-fluid shape)."""
        val, _ = integrate.quad(
            lambda r: r**4 * float(self.pair_shape(np.array([r]), h, pair)[0]),
            0.0, h, limit=200, points=[h / 3, h / 2])
        return -math.pi / 8.0 * val

    def mean_field_contact_angle(self, h: float) -> float:
        r"""θ [deg] of the mean field (Young's law with the pair integrals):
        :math:`\cos\theta = 2\,s_{sf}\lambda_{sf}/(s_{ff}\lambda_{ff}) - 1` (solid and
        fluid at the same number density)."""
        c = 2.0 * self.s_sf * self.lambda_coefficient(h, 1) \
            / (self.s_ff * self.lambda_coefficient(h, 0)) - 1.0
        return math.degrees(math.acos(min(1.0, max(-1.0, c))))

    def s_sf_for_contact_angle(self, h: float, theta_deg: float) -> float:
        """Mean-field s_sf [N] for a static contact angle θ [deg] at this s_ff."""
        return s_sf_for_contact_angle(self.s_ff, theta_deg) \
            * self.lambda_coefficient(h, 0) / self.lambda_coefficient(h, 1)

    def mean_field_surface_tension(self, h: float, n0: float) -> float:
        """σ [N/m] for a sharp interface of uniform number density n0 [m^-3]."""
        return self.lambda_coefficient(h) * self.s_ff * n0**2

    def virial_pressure(self, h: float, n0: float, s: float | None = None) -> float:
        r"""Bulk pressure of the force: :math:`\frac{2\pi}{3} n_0^2 s\int_0^h r^3 f\,dr` [Pa]."""
        s = self.s_ff if s is None else s
        val, _ = integrate.quad(lambda r: r**3 * float(self.shape(np.array([r]), h)[0]),
                                0.0, h, limit=200, points=[h / 3, h / 2])
        return 2.0 * math.pi / 3.0 * n0**2 * s * val


@register("force", "shigorina2019")
class PairwiseForce2019(InteractionForce):
    r"""Pairwise force of Shigorina, Tartakovsky & Kordilla (2019), Eq 11.

    .. math:: f(r) = A\,\tilde W(r, h_1) + B\,\tilde W(r, h_2),\quad A=8,\ B=-1,\
              h_1 = h/2,\ h_2 = h

    with :math:`\tilde W(r,\ell) = f_3(r/\ell)` the *unnormalised* cubic-spline shape
    (f_3 = 1-6q²+6q³ for q ≤ ½, 2(1-q)³ for ½ < q ≤ 1): short-range repulsion,
    long-range attraction, zero crossing at r = 0.338 h (docs/model.md §5, a choice:
    an ℓ-dependent normalisation gives negative surface tension and is rejected).
    ``s_ff``, ``s_sf`` in newtons.
    """

    params = InteractionForce.params + (
        Param("A", "1", "repulsive amplitude", default=8.0),
        Param("B", "1", "attractive amplitude", default=-1.0),
        Param("h1", "1", "repulsive support in units of h", default=0.5, low=0, low_open=True,
              high=1.0),
        Param("h2", "1", "attractive support in units of h", default=1.0, low=0, low_open=True,
              high=1.0),
    )
    _compiled_kind = 1

    def uses_table(self) -> bool:
        default = (self.A, self.B, self.h1, self.h2) == (8.0, -1.0, 0.5, 1.0)
        return super().uses_table() or not default

    @staticmethod
    def _spline(q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        return np.where(q <= 0.5, 1 - 6 * q**2 + 6 * q**3,
                        np.where(q < 1.0, 2 * np.clip(1 - q, 0, None) ** 3, 0.0))

    def shape(self, r: np.ndarray, h: float) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        f = self.A * self._spline(r / (self.h1 * h)) + self.B * self._spline(r / (self.h2 * h))
        return np.where(r < h, f, 0.0)


@register("force", "tartakovsky2016")
class CosineForce2016(InteractionForce):
    r"""Pairwise force of Tartakovsky & Panchenko (2016): :math:`f(r) = \cos(3\pi r/2h)`.

    Mean field: λ = 0.042357 h⁵ (docs/model.md §5).  ``s_ff``, ``s_sf`` in newtons.
    """

    _compiled_kind = 2

    def shape(self, r: np.ndarray, h: float) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        return np.where(r < h, np.cos(1.5 * np.pi * r / h), 0.0)


@register("force", "smooth")
class SmoothPairwiseForce(InteractionForce):
    r"""Smooth pairwise force: short-range repulsion, long-range attraction, no core.

    .. math:: f(q) = q\,(1-q)^3\,(q_0 - q),\qquad q = r/h

    The same role and strengths as Eq 11 (s_ff, s_sf in newtons; positive f =
    repulsion below the zero crossing q0, attraction above it), built so that the
    pair potential is smooth: f vanishes at r = 0 (Eq 11 repels with 7 s there) and
    its features have the scale of h, not of the particle spacing.  Eq 11's core
    (range h/2 ≈ 1.7 Δx) locks the particles into a lattice with a yield stress of
    tens of Pa (docs/liquid.md).

    The factor q(1-q)³ is the shape of the SPH pressure force (the Wendland C2
    gradient): a pair force of that shape alone is absorbed by the EOS (the fluid
    compresses until the pressure cancels it, with no surface tension left).  q0
    sets the bulk virial ∫ r³ f dr ∝ q0 B(5,4) - B(6,4): zero at q0 = 5/9, cohesive
    below.  The default q0 = 0.45 makes the pair force hold the liquid together by
    itself, as it must with the tension-free EOS (``tension = "none"``, the default):
    the bulk then rests at the density where the EOS pressure balances the cohesion
    (1.1 % above ρ0 for water at dx = 0.4 mm, c = 5 m/s).  At q0 = 5/9 the cohesion
    of a liquid comes from the EOS tension of its surface layer instead, which is
    what makes cut supports snap (docs/liquid.md).

    Solid-fluid pairs have their own zero crossing ``q0_sf`` (None: q0).  A solid
    half-space acts on a fluid particle through the integral of the pair force over
    it, and at q0_sf = q0 = 0.45 that potential has no barrier at the wall: its
    minimum lies inside the solid, and only the bounce-back keeps fluid out.  A
    larger q0_sf puts a repulsive shell in front of the wall (docs/liquid.md).

    Mean field: λ = (π/8) h⁵ [B(7,4) - q0 B(6,4)] (σ = λ s_ff n0²); at q0 = 0.45,
    λ = 1.169e-4 h⁵ (at 5/9, 3.463e-5 h⁵); cos θ = 2 s_sf λ_sf/(s_ff λ) - 1, with λ_sf
    the same integral at q0_sf (cos θ = 2 s_sf/s_ff - 1 when q0_sf = q0).
    """

    params = InteractionForce.params + (
        Param("q0", "1", "zero crossing r/h (5/9: no bulk virial; below: cohesive)",
              default=0.45,
              low=0.0, high=1.0),
        Param("q0_sf", "1", "zero crossing r/h of solid-fluid pairs (None: q0)",
              default=None, allow_none=True, low=0.0, high=1.0),
    )
    _compiled_kind = 4

    @property
    def q0_solid(self) -> float:
        """The zero crossing of solid-fluid pairs (q0_sf, or q0 when it is None)."""
        return float(self.q0 if self.q0_sf is None else self.q0_sf)

    def compiled(self, h: float, n_table: int = 8193) -> _core.CForce:
        if not self.uses_table():
            return _core.CForce(self._compiled_kind, h, self.strength_matrix(), None,
                                float(self.q0), self.q0_solid)
        return super().compiled(h, n_table)

    @staticmethod
    def _smooth(r: np.ndarray, h: float, q0: float) -> np.ndarray:
        q = np.asarray(r, dtype=float) / h
        t = np.clip(1.0 - q, 0.0, None)
        return np.where(q < 1.0, q * t**3 * (q0 - q), 0.0)

    def shape(self, r: np.ndarray, h: float) -> np.ndarray:
        return self._smooth(r, h, float(self.q0))

    def solid_shape(self, r: np.ndarray, h: float) -> np.ndarray:
        return self._smooth(r, h, self.q0_solid)


def s_sf_for_contact_angle(s_ff: float, theta_deg: float) -> float:
    """Mean-field s_sf for a static contact angle: s_sf/s_ff = (1 + cos θ)/2 [N]."""
    return s_ff * 0.5 * (1.0 + math.cos(math.radians(theta_deg)))
