r"""Front tracking and the fracture-flow relations of Shigorina et al. (2019), §11 of docs/model.md.

The fracture has its width ``d`` along ``width_axis`` (periodic, x), its length ``L`` along
``flow_axis`` (z, gravity along ``flow_sign``) and its aperture ``b`` across the third axis.
The width is split into ``n = 20`` longitudinal strips ("sections") of ``d/n = 0.5`` cm.
In strip *i* the front position :math:`z_i(t)` is the penetration depth (distance travelled
from the inlet along the flow) of the deepest fluid particle in the strip.

Relations (SI units)
--------------------
======  ======================================================================================
Eq 24   :math:`v_{sec}^i = [z_i(t+\Delta t) - z_i(t)]/\Delta t`  (per strip, averaged over the run)
Eq 25   :math:`\bar v = \frac1n\sum_i v_{sec}^i`,
        :math:`\sigma_v = [\frac1n\sum_i (v_{sec}^i-\bar v)^2]^{1/2}` (absolute, m/s)
Eq 22   unstable if :math:`q < K_s\cos\varphi`
Eq 23   :math:`K_s = k\rho g/\mu`, :math:`k = b^2/12`
Eq 26   :math:`q = Q/(b d)`
Eq 27   :math:`v^* = \bar v / b`;  power law :math:`v^* = C q^p`
======  ======================================================================================

:class:`FrontTracker` records :math:`z_i(t)` during a run into ``front.csv``; the remaining
functions work on plain arrays (``front.csv`` read back with :func:`load_front_csv`), so the
analysis needs no simulation.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from ..hydraulics import (  # noqa: F401 - part of this module's interface
    critical_flux,
    is_stable,
    normalised_velocity,
    saturated_conductivity,
    scaled_velocity,
    specific_discharge,
)

__all__ = [
    "FRONT_CSV",
    "FRONT_META",
    "VELOCITY_METHODS",
    "FrontStatistics",
    "PowerLawFit",
    "critical_flux",
    "front_depths",
    "front_statistics",
    "is_stable",
    "load_front_csv",
    "normalised_velocity",
    "power_law_fit",
    "saturated_conductivity",
    "scaled_velocity",
    "section_velocities",
    "specific_discharge",
]

FRONT_CSV = "front.csv"
FRONT_META = "front.json"
#: ``method`` values of :func:`section_velocities`
VELOCITY_METHODS = ("arrival", "window", "increments", "lsq")
_FLUID = 0


# -- front positions ----------------------------------------------------------------------------
def front_depths(x: np.ndarray, *, n_sections: int = 20, width_axis: int = 0,
                 flow_axis: int = 2, x0: float = 0.0, width: float, z_inlet: float,
                 flow_sign: int = -1, min_depth: float = 0.0, max_depth: float | None = None,
                 periodic: bool = True, min_neighbours: int = 0,
                 radius: float = 0.0) -> np.ndarray:
    r"""Front position per strip: the depth of the deepest fluid particle [m].

    .. math:: z_i = \max_{p \in \text{strip } i} \; s\,(x_{p,f} - z_{in}),

    with :math:`s` = `flow_sign` and :math:`f` = `flow_axis`, so that the depth is the
    distance travelled from the inlet along the flow (for ``flow_sign = -1``,
    :math:`z_{in} - z_p`).

    Parameters
    ----------
    x : (N, 3) ndarray
        Positions of the fluid particles [m] (select them before calling).
    n_sections : int, default 20
        Number of strips of equal width ``width / n_sections``.
    width_axis, flow_axis : int
        Axis across the fracture width (strips) and along the flow.
    x0, width : float
        The width spans ``[x0, x0 + width)`` [m].
    z_inlet : float
        Coordinate of the inlet along `flow_axis` [m].
    flow_sign : {-1, +1}
        Direction of the flow along `flow_axis` (-1: towards decreasing coordinate).
    min_depth : float, default 0
        Particles shallower than this are ignored [m], e.g. the inlet piston zone.
    max_depth : float, optional
        Particles deeper than this are ignored [m] (e.g. beyond the outlet).
    periodic : bool, default True
        Wrap positions along `width_axis` into ``[x0, x0 + width)``; when False, particles
        outside the width are ignored.
    min_neighbours : int, default 0
        Count only particles with at least this many other fluid particles of `x` within
        `radius` (periodic across the width when `periodic`): the front of the resolved
        fluid, ignoring isolated particles and small clusters that run ahead of it.
    radius : float
        Neighbour radius [m]; must be > 0 when `min_neighbours` > 0.

    Returns
    -------
    (n_sections,) ndarray
        Depth [m] per strip; NaN where the strip holds no (selected) fluid particle.
    """
    if flow_sign not in (-1, 1):
        raise ValueError(f"flow_sign must be -1 or +1, got {flow_sign!r}")
    if not width > 0:
        raise ValueError(f"width must be > 0 m, got {width!r}")
    if n_sections < 1:
        raise ValueError(f"n_sections must be >= 1, got {n_sections!r}")
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    out = np.full(n_sections, -np.inf)
    if len(x):
        u = x[:, width_axis] - x0
        if periodic:
            u = np.mod(u, width)
        depth = flow_sign * (x[:, flow_axis] - z_inlet)
        keep = (u >= 0.0) & (u < width) & (depth >= min_depth)
        if max_depth is not None:
            keep &= depth <= max_depth
        if min_neighbours > 0:
            keep &= _neighbour_counts(x, width_axis, width, periodic, radius) >= min_neighbours
        strip = np.minimum((u[keep] / width * n_sections).astype(np.int64), n_sections - 1)
        np.maximum.at(out, strip, depth[keep])
    out[np.isneginf(out)] = np.nan
    return out


def _neighbour_counts(x: np.ndarray, width_axis: int, width: float, periodic: bool,
                      radius: float) -> np.ndarray:
    """Number of other points of `x` within `radius` of each (periodic across the width)."""
    from .fingers import periodic_tree

    if not radius > 0:
        raise ValueError(f"radius must be > 0 m when min_neighbours > 0, got {radius!r}")
    tree = periodic_tree(x, radius, width_axis if periodic else None, width)
    return np.asarray(tree.query_ball_point(tree.data, radius, return_length=True)) - 1


def load_front_csv(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Read a ``front.csv`` written by :class:`FrontTracker`.

    Parameters
    ----------
    path : path
        The CSV file (header ``time_s, depth_0, ...``).

    Returns
    -------
    times : (T,) ndarray
        Sample times [s].
    depths : (T, n) ndarray
        Front depth per strip [m] (NaN: no fluid in the strip).
    """
    with open(path, encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or not header or header[0] != "time_s":
            raise ValueError(f"{path}: not a front.csv file (header must start with time_s)")
        data = [[float(v) for v in row] for row in reader if row]
    n = len(header) - 1
    arr = np.asarray(data, dtype=float).reshape(-1, n + 1)
    return arr[:, 0].copy(), arr[:, 1:].copy()


# -- velocities -----------------------------------------------------------------------------
def _first_passage(t: np.ndarray, r: np.ndarray, level: float) -> float:
    """First time the non-decreasing series r(t) reaches `level` (linear interpolation)."""
    k = int(np.argmax(r >= level))
    if not r[k] >= level:
        return math.nan
    if k == 0 or not np.isfinite(r[k - 1]):
        return float(t[k])
    return float(t[k - 1] + (level - r[k - 1]) * (t[k] - t[k - 1]) / (r[k] - r[k - 1]))


def section_velocities(times: Sequence[float] | np.ndarray, depths: np.ndarray,
                       t_start: float | None = None, t_end: float | None = None,
                       method: str = "arrival", *, start_depth: float = 0.0,
                       end_depth: float | None = None, dry_as_zero: bool = True) -> np.ndarray:
    r"""Front velocity of every strip, :math:`v_{sec}^i` of Eq 24 [m/s].

    The paper defines, per strip, :math:`v_{sec}^i = [z_i(t+\Delta t) - z_i(t)]/\Delta t`
    between successive samples and averages it "over the run". Four estimators:

    ``"arrival"`` (default)
        The front-arrival velocity over the measurement window,

        .. math:: v_{sec}^i = \frac{z_1 - z_0}{t_1 - t_0},

        where :math:`z^+_i(t) = \max_{t'\le t} z_i(t')` is the furthest the front has got,
        :math:`(t_0, z_0)` is when :math:`z^+_i` first reaches `start_depth` (or the window
        start, if it is already deeper then) and :math:`(t_1, z_1)` when it first reaches
        `end_depth` (the outlet; else the last sample of the window). First-passage times are
        interpolated linearly between samples. This is Eq 24 averaged over the window with
        time weights (the increments telescope), evaluated on the running maximum.
    ``"window"``
        Eq 24 averaged over one window common to all strips, the transit of the leading
        front through the measurement zone: :math:`t_a` and :math:`t_b` are when the
        deepest front of all strips, :math:`\max_i z^+_i`, first reaches `start_depth`
        and `end_depth` (the last sample of the window if it never does), and

        .. math:: v_{sec}^i = \frac{\hat z_i(t_b) - \hat z_i(t_a)}{t_b - t_a}, \qquad
                  \hat z_i = \min(\max(z^+_i, z_s), z_e),

        with :math:`z_s, z_e` = `start_depth`, `end_depth`. Time a strip spends dry or
        behind `start_depth` counts as zero velocity, as in the paper; so a strip whose
        fluid arrives late gets a lower velocity. This separates a stream of drops that
        reach the strips at different times from a flat front, which ``"arrival"`` cannot:
        it times each strip from its own first passage, so drops that slide at one speed
        give one v_sec whenever they arrive.
    ``"increments"``
        Eq 24 literally: the unweighted mean over successive sample pairs of
        :math:`\Delta z_i/\Delta t`, using pairs inside the window with both depths finite,
        from the first sample with :math:`z_i \ge` `start_depth` up to the first sample with
        :math:`z_i \ge` `end_depth`.
    ``"lsq"``
        The least-squares slope of :math:`z_i(t)` over the same samples as ``"increments"``
        (at least two).

    Why ``"arrival"`` is the default: it is what "averaged over the run" amounts to without
    its artefacts. The increments of Eq 24 telescope, so for uniform sampling
    ``"increments"`` is just the raw net displacement between the first and last sample of
    the window over its duration: its value depends on where the raw series happens to be at
    those two samples (a detached droplet that has just drifted into the next strip or left
    the domain makes :math:`z_i` jump back) and on the sampling interval (the crossing of
    `end_depth` is resolved only to one interval). ``"arrival"`` interpolates the crossing
    times and uses the running maximum, which never recedes, and needs no uniform sampling.
    In every method the window stops at `end_depth`: after the front reaches the outlet,
    :math:`z_i` stalls (particles are deleted there), which would bias an average taken to
    the end of the run towards zero. Set `end_depth` somewhat above the outlet (the deepest
    particle never quite reaches it). ``"lsq"`` uses every sample and so is the least
    sensitive to sampling noise of a front that advances steadily, but it follows the raw
    series and assumes a straight :math:`z_i(t)`.

    A strip whose front stalls gets :math:`v \approx 0` from every method; a strip that
    never holds fluid (all NaN), or whose front never reaches `start_depth` inside the window,
    gets 0 if `dry_as_zero` (the paper counts dry parts of the fracture as "flow velocities
    close to zero") and NaN otherwise. A window with a single usable sample gives NaN.

    Parameters
    ----------
    times : (T,) array_like
        Sample times [s], increasing.
    depths : (T, n) array_like
        Front depth per strip [m] (NaN: no fluid), e.g. from :func:`load_front_csv`.
    t_start, t_end : float, optional
        Time window [s]; default: all samples.
    method : {"arrival", "window", "increments", "lsq"}
    start_depth : float, default 0
        Depth [m] where the measurement starts (e.g. below the inlet piston zone).
    end_depth : float, optional
        Depth [m] where it ends (the outlet, or somewhat above it); default: no limit.
    dry_as_zero : bool, default True
        Velocity of strips the front never reaches (see above).

    Returns
    -------
    (n,) ndarray
        :math:`v_{sec}^i` [m/s].
    """
    if method not in VELOCITY_METHODS:
        raise ValueError(f"method must be one of {VELOCITY_METHODS}, got {method!r}")
    t = np.asarray(times, dtype=float).ravel()
    z = np.asarray(depths, dtype=float)
    if z.ndim == 1:
        z = z[:, None]
    if z.shape[0] != t.shape[0]:
        raise ValueError(f"depths has {z.shape[0]} rows but times has {t.shape[0]} samples")
    if np.any(np.diff(t) <= 0):
        raise ValueError("times must be strictly increasing")
    win = np.ones(t.shape, dtype=bool)
    if t_start is not None:
        win &= t >= t_start
    if t_end is not None:
        win &= t <= t_end
    t, z = t[win], z[win]
    zb = math.inf if end_depth is None else float(end_depth)
    if not zb > start_depth:
        raise ValueError(f"end_depth ({end_depth}) must be > start_depth ({start_depth})")
    dry = 0.0 if dry_as_zero else math.nan
    if method == "window":
        return _window_velocities(t, z, float(start_depth), zb, dry)
    out = np.full(z.shape[1], math.nan)
    for i in range(z.shape[1]):
        zi = z[:, i]
        fin = np.isfinite(zi)
        if not fin.any() or not np.nanmax(zi) >= start_depth:
            out[i] = dry
            continue
        if method == "arrival":
            r = np.fmax.accumulate(np.where(fin, zi, -np.inf))
            if r[0] >= start_depth:
                t0, z0 = float(t[0]), float(r[0])
            else:
                t0, z0 = _first_passage(t, r, start_depth), float(start_depth)
            if r[-1] >= zb:
                t1, z1 = _first_passage(t, r, zb), zb
            else:
                t1, z1 = float(t[-1]), float(r[-1])
            out[i] = (z1 - z0) / (t1 - t0) if t1 > t0 else math.nan
            continue
        k0 = int(np.argmax(fin & (zi >= start_depth)))
        reached = np.nonzero(fin & (zi >= zb))[0]
        k1 = int(reached[0]) if len(reached) else len(zi) - 1
        idx = np.arange(k0, k1 + 1)
        idx = idx[fin[idx]]
        if len(idx) < 2:
            continue
        ts, zs = t[idx], zi[idx]
        if method == "increments":
            out[i] = float(np.mean(np.diff(zs) / np.diff(ts)))
        else:
            tc = ts - ts.mean()
            out[i] = float(np.dot(tc, zs - zs.mean()) / np.dot(tc, tc))
    return out


def _window_velocities(t: np.ndarray, z: np.ndarray, zs: float, ze: float,
                       dry: float) -> np.ndarray:
    """The "window" method of :func:`section_velocities` (see there)."""
    fin = np.isfinite(z)
    r = np.fmax.accumulate(np.where(fin, z, -np.inf), axis=0)   # running max per strip
    lead = r.max(axis=1) if r.shape[1] else np.full(len(t), -np.inf)
    out = np.full(z.shape[1], dry)
    if len(t) < 2 or not lead[-1] >= zs:
        return out  # the front never enters the measurement zone
    ta = float(t[0]) if lead[0] >= zs else _first_passage(t, lead, zs)
    tb = _first_passage(t, lead, ze) if lead[-1] >= ze else float(t[-1])
    if not tb > ta:
        return np.full(z.shape[1], math.nan)
    zc = np.clip(r, zs, ze if math.isfinite(ze) else np.inf)
    for i in range(z.shape[1]):
        if not fin[:, i].any():
            continue
        out[i] = (np.interp(tb, t, zc[:, i]) - np.interp(ta, t, zc[:, i])) / (tb - ta)
    return out


class FrontStatistics(NamedTuple):
    """Mean front velocity v̄ [m/s] (Eq 25), its standard deviation σ_v [m/s], strips used."""

    mean: float
    std: float
    n: int


def front_statistics(v_sec: Sequence[float] | np.ndarray) -> FrontStatistics:
    r"""Mean front velocity and its spread over the strips (Eq 25).

    .. math::
        \bar v = \frac1n\sum_{i=1}^n v_{sec}^i, \qquad
        \sigma_v = \Big[\frac1n\sum_{i=1}^n (v_{sec}^i - \bar v)^2\Big]^{1/2}

    σ_v is the population standard deviation in m/s (absolute, not σ/v̄: Table 1's floor of
    about 0.002 for Q ≥ 3e-4 m³/s does not scale with v̄; docs/model.md §11).

    Parameters
    ----------
    v_sec : (n,) array_like
        Velocities per strip [m/s]; NaN entries are left out.

    Returns
    -------
    FrontStatistics
        ``(mean, std, n)``; NaN, NaN, 0 if no strip has a finite velocity.
    """
    v = np.asarray(v_sec, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return FrontStatistics(math.nan, math.nan, 0)
    return FrontStatistics(float(v.mean()), float(v.std()), len(v))


class PowerLawFit(NamedTuple):
    """``vstar = prefactor * q**p``; ``r2`` is the coefficient of determination in log-log."""

    p: float
    prefactor: float
    r2: float


def power_law_fit(q: Sequence[float] | np.ndarray,
                  vstar: Sequence[float] | np.ndarray) -> PowerLawFit:
    r"""Fit :math:`v^* = C q^p` by least squares in log-log (Eq 27 scaling).

    .. math:: \ln v^* = \ln C + p \ln q

    The paper reports p = 0.50–0.55 (simulations) and 0.48 (Nicholl & Glass 2005).

    Parameters
    ----------
    q : array_like
        Specific discharge [m/s].
    vstar : array_like
        Normalised velocity [1/s]. Pairs with a non-positive or non-finite entry are left out.

    Returns
    -------
    PowerLawFit
        ``(p, prefactor, r2)``: exponent, C in the units of v* for q in m/s, and R² of the
        log-log regression. NaNs if fewer than two usable points.
    """
    x = np.asarray(q, dtype=float).ravel()
    y = np.asarray(vstar, dtype=float).ravel()
    if x.shape != y.shape:
        raise ValueError(f"q and vstar differ in length ({len(x)} vs {len(y)})")
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    lx, ly = np.log(x[ok]), np.log(y[ok])
    if len(lx) < 2 or np.ptp(lx) == 0:
        return PowerLawFit(math.nan, math.nan, math.nan)
    xc = lx - lx.mean()
    p = float(np.dot(xc, ly - ly.mean()) / np.dot(xc, xc))
    c = float(ly.mean() - p * lx.mean())
    res = ly - (c + p * lx)
    ss_tot = float(np.sum((ly - ly.mean()) ** 2))
    r2 = 1.0 - float(np.sum(res**2)) / ss_tot if ss_tot > 0 else 1.0
    return PowerLawFit(p, math.exp(c), r2)


def __getattr__(name: str) -> Any:
    # FrontTracker is a reporter and lives in pysph_frac.reporters; kept importable here
    if name == "FrontTracker":
        from ..reporters import FrontTracker

        return FrontTracker
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
