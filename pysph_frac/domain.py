"""The simulation domain: an axis-aligned box with a periodic flag per axis.

The domain object is the one place that knows the bounds and periodicity; the
neighbour search, the periodic wrap and (later) an MPI halo exchange all ask it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import _core
from .params import ParameterError


@dataclass
class Domain:
    """Box [lo, hi) in metres; ``periodic[a]`` wraps axis a.

    Along open axes particles may leave the box (free surface, outflow); the
    neighbour search stays exact there.  Along periodic axes the box length must
    be at least twice the neighbour cutoff (minimum-image convention).
    """

    lo: Sequence[float]
    hi: Sequence[float]
    periodic: Sequence[bool] = (False, False, False)
    _cbox: _core.CBox | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.lo = np.asarray(self.lo, dtype=float).reshape(3)
        self.hi = np.asarray(self.hi, dtype=float).reshape(3)
        self.periodic = np.asarray(self.periodic, dtype=bool).reshape(3)
        if np.any(self.hi <= self.lo):
            raise ParameterError(f"domain: need hi > lo on every axis, got lo={self.lo.tolist()}"
                                 f" hi={self.hi.tolist()}")
        self._cbox = _core.CBox(self.lo, self.hi, self.periodic)

    @property
    def length(self) -> np.ndarray:
        return self.hi - self.lo

    @property
    def cbox(self) -> _core.CBox:
        """Compiled twin used by the loops."""
        return self._cbox

    def check_cutoff(self, cutoff: float) -> None:
        for a in range(3):
            if self.periodic[a] and self.length[a] < 2.0 * cutoff:
                raise ParameterError(
                    f"domain: periodic axis {a} has length {self.length[a]:g} m, must be >= "
                    f"2 x neighbour cutoff = {2 * cutoff:g} m"
                )

    def minimum_image(self, d: np.ndarray) -> np.ndarray:
        """Minimum-image displacement vectors (NumPy, for analysis)."""
        d = np.array(d, dtype=float, copy=True)
        L = self.length
        for a in range(3):
            if self.periodic[a]:
                d[..., a] -= L[a] * np.round(d[..., a] / L[a])
        return d

    def to_dict(self) -> dict:
        return {"lo": self.lo.tolist(), "hi": self.hi.tolist(),
                "periodic": [bool(p) for p in self.periodic]}
