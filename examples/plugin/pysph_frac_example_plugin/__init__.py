"""An example pysph_frac plugin: importing it registers two components.

- ``[kernel] model = "example_quartic"``: W = 105/(4 pi h^3) (1 - r/h)^4, a pure-Python
  kernel that the Simulation tabulates at attach (compiled speed in the loops);
- ``[force] model = "example_cosine"``: f(r) = cos(3 pi r / 2h) with a tunable range
  factor ``k`` (f = cos(k pi r / 2h)), strengths s_ff, s_sf [N].
"""

from __future__ import annotations

import math

import numpy as np

from pysph_frac.forces import InteractionForce
from pysph_frac.kernels import Kernel
from pysph_frac.params import Param
from pysph_frac.registry import register


@register("kernel", "example_quartic")
class Quartic(Kernel):
    r"""W(r, h) = 105/(4 π h³) (1 − q)⁴, q = r/h < 1 (normalised: ∫ W dV = 1)."""

    def w(self, r):
        q = np.asarray(r, dtype=float) / self.h
        return np.where(q < 1.0, 105.0 / (4.0 * math.pi * self.h**3) * (1.0 - q) ** 4, 0.0)

    def dwdr(self, r):
        q = np.asarray(r, dtype=float) / self.h
        return np.where(q < 1.0, -105.0 / (math.pi * self.h**4) * (1.0 - q) ** 3, 0.0)


@register("force", "example_cosine")
class TunableCosine(InteractionForce):
    r"""f(r) = cos(k π r / 2h) for r < h (k = 3: Tartakovsky & Panchenko 2016)."""

    params = (*InteractionForce.params,
              Param("k", "1", "range factor of the cosine", default=3.0, low=1.0, high=5.0))

    def shape(self, r, h):
        r = np.asarray(r, dtype=float)
        return np.where(r < h, np.cos(0.5 * self.k * np.pi * r / h), 0.0)
