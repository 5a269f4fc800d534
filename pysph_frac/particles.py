"""Particle data as plain structure-of-arrays NumPy storage.

Plain contiguous arrays keep the compiled loops simple and leave room for an MPI
halo exchange: a rank would own a ParticleSet and append ghost copies.
"""

from __future__ import annotations

import numpy as np

FLUID: int = 0
SOLID: int = 1

#: name -> (trailing shape, dtype) of every per-particle array
FIELDS: dict[str, tuple[tuple[int, ...], type]] = {
    "x": ((3,), np.float64),      # position [m]
    "v": ((3,), np.float64),      # velocity [m/s] (half-step velocity inside a step)
    "vest": ((3,), np.float64),   # extrapolated velocity of Eq 20b [m/s]
    "a": ((3,), np.float64),      # acceleration [m/s^2]
    "rho": ((), np.float64),      # density [kg/m^3]
    "p": ((), np.float64),        # pressure [Pa]
    "m": ((), np.float64),        # mass [kg]
    "phase": ((), np.int8),       # FLUID or SOLID
    "id": ((), np.int64),         # persistent particle id
    "rho_ss": ((), np.float64),   # solid-solid density part of a fixed solid (NaN: unknown)
    "drho": ((), np.float64),     # continuity density's rate D rho/Dt [kg/m^3/s]
    "body": ((3,), np.float64),   # g + pairwise-force acceleration of the last pass [m/s^2]
}
#: fields an older checkpoint may lack, and the value they start from
OPTIONAL_FIELDS: dict[str, float] = {"drho": 0.0, "body": 0.0}


class ParticleSet:
    """All particles, fluid and solid, in one set of arrays (see :data:`FIELDS`).

    Solid particles are fixed; their ``v``/``vest`` is the wall velocity used by
    the viscous term (zero for a resting wall).
    """

    def __init__(self, n: int = 0) -> None:
        for name, (shape, dtype) in FIELDS.items():
            setattr(self, name, np.zeros((n, *shape), dtype=dtype))
        self.next_id = 0

    def __len__(self) -> int:
        return self.x.shape[0]

    @classmethod
    def from_arrays(cls, x: np.ndarray, m: float | np.ndarray, phase: int | np.ndarray = FLUID,
                    v: np.ndarray | None = None, rho: float | np.ndarray = 0.0) -> ParticleSet:
        ps = cls(0)
        ps.add(x, m, phase, v, rho)
        return ps

    def add(self, x: np.ndarray, m: float | np.ndarray, phase: int | np.ndarray = FLUID,
            v: np.ndarray | None = None, rho: float | np.ndarray = 0.0) -> np.ndarray:
        """Append particles; returns their indices.  New ids continue the sequence."""
        x = np.ascontiguousarray(x, dtype=float).reshape(-1, 3)
        n = x.shape[0]
        new = {
            "x": x,
            "v": np.zeros((n, 3)) if v is None else np.broadcast_to(v, (n, 3)),
            "vest": np.zeros((n, 3)) if v is None else np.broadcast_to(v, (n, 3)),
            "a": np.zeros((n, 3)),
            "rho": np.broadcast_to(rho, (n,)),
            "p": np.zeros(n),
            "m": np.broadcast_to(m, (n,)),
            "phase": np.broadcast_to(phase, (n,)),
            "id": np.arange(self.next_id, self.next_id + n, dtype=np.int64),
            "rho_ss": np.full(n, np.nan),
            "drho": np.zeros(n),
            "body": np.zeros((n, 3)),
        }
        start = len(self)
        for name, (_, dtype) in FIELDS.items():
            setattr(self, name, np.ascontiguousarray(
                np.concatenate([getattr(self, name), np.asarray(new[name], dtype=dtype)])))
        self.next_id += n
        return np.arange(start, start + n)

    def remove(self, mask: np.ndarray) -> None:
        """Delete the particles where mask is True (ids are never reused)."""
        keep = ~np.asarray(mask, dtype=bool)
        for name in FIELDS:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[keep]))

    def permute(self, order: np.ndarray) -> None:
        """Reorder every array: new particle k is old particle order[k]."""
        for name in FIELDS:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[order]))

    def indices(self, phase: int) -> np.ndarray:
        return np.flatnonzero(self.phase == phase).astype(np.int32)

    @property
    def n_fluid(self) -> int:
        return int(np.count_nonzero(self.phase == FLUID))

    @property
    def n_solid(self) -> int:
        return int(np.count_nonzero(self.phase == SOLID))

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in FIELDS}

    def set_arrays(self, arrays: dict[str, np.ndarray], next_id: int) -> None:
        n = len(arrays["x"])
        for name, (shape, dtype) in FIELDS.items():
            if name not in arrays and name in OPTIONAL_FIELDS:
                setattr(self, name, np.full((n, *shape), OPTIONAL_FIELDS[name], dtype=dtype))
                continue
            arr = np.array(arrays[name], dtype=dtype, order="C", copy=True)
            if arr.shape != (n, *shape):
                raise ValueError(f"particle array {name!r} has shape {arr.shape}")
            setattr(self, name, arr)
        self.next_id = int(next_id)
