r"""Figures of the fracture study, in the layout of Shigorina et al. (2019).

* :func:`plot_front_positions`: front depth :math:`z_i(t)` of every section (the data of
  Eq 24; a diagnostic, not a figure of the paper).
* :func:`plot_mean_velocity`: paper Fig 3, :math:`\bar v` (Eq 25) against Q.
* :func:`plot_velocity_std`: paper Fig 4, :math:`\sigma_v` against Q.
* :func:`plot_vstar`: paper Fig 7, :math:`v^* = \bar v/b` against :math:`q = Q/(bd)`
  (Eqs 26–27), log-log, with the Nicholl & Glass (2005) points and power-law fits.
* :func:`plot_tip_length`: paper Fig 8, :math:`L_{tip}\cos\varphi` against
  :math:`\hat v = v/(K_s k_r\cos\varphi)` with the curves of Eqs 35 and 36.

matplotlib is an optional dependency (``pip install pysph_frac[plot]``); it is imported
inside the functions, through :class:`matplotlib.figure.Figure` (no pyplot, no global
backend state). Every function writes a PNG atomically and returns its path.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..io.atomic import atomic_path

__all__ = [
    "plot_front_positions",
    "plot_mean_velocity",
    "plot_tip_length",
    "plot_velocity_std",
    "plot_vstar",
    "save_figure",
]

#: series label -> (Q [m³/s], values)
Series = Mapping[str, tuple[Sequence[float] | np.ndarray, Sequence[float] | np.ndarray]]

_MARKERS = {"smooth": "s", "D10": "o", "D20": "^"}


def _figure(figsize: tuple[float, float] = (5.5, 4.0)) -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("plots need matplotlib: pip install 'pysph_frac[plot]'") from exc
    return Figure(figsize=figsize, layout="constrained")


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 150) -> Path:
    """Save a matplotlib figure as PNG, atomically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path
        Destination (its folder is created).
    dpi : int, default 150

    Returns
    -------
    Path
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return p


def _paper_column(label: str) -> str | None:
    from ..paper_data import paper_column

    return paper_column(label)


def _marker(label: str) -> str:
    return _MARKERS.get(_paper_column(label) or "", "D")


def plot_front_positions(times: Sequence[float] | np.ndarray, depths: np.ndarray,
                         path: str | os.PathLike[str], *, title: str | None = None,
                         length: float | None = None, v_sec: Sequence[float] | None = None,
                         ) -> Path:
    r"""Front depth :math:`z_i(t)` of every section against time (the data of Eq 24).

    Parameters
    ----------
    times : (T,) array_like
        Sample times [s].
    depths : (T, n) ndarray
        Front depth per section [m] (NaN: no fluid).
    path : path
        PNG file.
    title : str, optional
    length : float, optional
        Fracture length [m]: drawn as the outlet line.
    v_sec : (n,) array_like, optional
        Section velocities [m/s]; shown in the legend of the fastest and slowest section.

    Returns
    -------
    Path
    """
    t = np.asarray(times, dtype=float)
    z = np.asarray(depths, dtype=float).reshape(len(t), -1)
    fig = _figure()
    ax = fig.subplots()
    n = z.shape[1]
    try:
        from matplotlib import colormaps

        cmap = colormaps["viridis"]
    except (ImportError, KeyError):  # pragma: no cover
        cmap = None
    marked: tuple[int, ...] = ()
    if v_sec is not None and np.isfinite(np.asarray(v_sec, dtype=float)).any():
        marked = (int(np.nanargmax(v_sec)), int(np.nanargmin(v_sec)))
    for i in range(n):
        col = cmap(i / max(n - 1, 1)) if cmap is not None else None
        lab = f"section {i}: v = {v_sec[i]:.3g} m/s" if i in marked else None  # type: ignore[index]
        ax.plot(t, 100 * z[:, i], color=col, lw=1.0, label=lab)
    if length is not None:
        ax.axhline(100 * length, color="k", ls="--", lw=0.8, label="outlet")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("front depth below inlet $z_i$ (cm)")
    ax.invert_yaxis()
    if title:
        ax.set_title(title)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def _vs_Q(series: Series, path: str | os.PathLike[str], what: str, ylabel: str,
          paper: bool, logy: bool, title: str | None, errors: Series | None,
          paper_Q_factor: float, paper_v_factor: float) -> Path:
    from ..paper_data import PAPER_TABLE1

    fig = _figure()
    ax = fig.subplots()
    scaled = paper_Q_factor != 1.0 or paper_v_factor != 1.0
    for k, (label, (Q, y)) in enumerate(series.items()):
        color = f"C{k}"
        Q, y = np.asarray(Q, dtype=float), np.asarray(y, dtype=float)
        o = np.argsort(Q)
        err = None
        if errors is not None and label in errors:
            eQ, ey = (np.asarray(a, dtype=float) for a in errors[label])
            err = np.interp(Q[o], eQ[np.argsort(eQ)], ey[np.argsort(eQ)])
            err = np.where(np.isfinite(err), err, 0.0)
        ax.errorbar(Q[o], y[o], yerr=err, marker=_marker(label), color=color, ls="-",
                    capsize=3 if err is not None else 0, label=f"{label} (sim)")
        pc = _paper_column(label)
        if paper and pc is not None:
            ax.plot(paper_Q_factor * np.asarray(PAPER_TABLE1["Q"]),
                    paper_v_factor * np.asarray(PAPER_TABLE1[pc][what]), marker=_marker(label),
                    mfc="none", color=color, ls=":",
                    label=f"{pc} (paper{', scaled' if scaled else ''})")
    ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel("injection rate Q (m³/s)")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def plot_mean_velocity(series: Series, path: str | os.PathLike[str], *, paper: bool = True,
                       title: str | None = None, errors: Series | None = None,
                       paper_Q_factor: float = 1.0, paper_v_factor: float = 1.0) -> Path:
    r"""Paper Fig 3: mean front velocity :math:`\bar v` (Eq 25) against Q.

    Parameters
    ----------
    series : mapping
        Label (e.g. "smooth", "D10") -> (Q [m³/s], v̄ [m/s]).
    path : path
        PNG file.
    paper : bool, default True
        Overlay the paper's Table 1 (open markers) for labels that match a paper column.
    title : str, optional
    errors : mapping, optional
        Label -> (Q, error bar [m/s]), e.g. the standard deviation over injection seeds.
    paper_Q_factor, paper_v_factor : float, default 1
        The paper's Q and v̄ are drawn multiplied by these: for a dynamically similar set-up,
        the Q at the same q/K_s here, :math:`(K_s b d)_{here}/(K_s b d)_{paper}`, and
        :math:`K_s^{here}/K_s^{paper}`.

    Returns
    -------
    Path
    """
    return _vs_Q(series, path, "v_mean", r"mean front velocity $\bar v$ (m/s)", paper, False,
                 title, errors, paper_Q_factor, paper_v_factor)


def plot_velocity_std(series: Series, path: str | os.PathLike[str], *, paper: bool = True,
                      title: str | None = None, errors: Series | None = None,
                      paper_Q_factor: float = 1.0, paper_v_factor: float = 1.0) -> Path:
    r"""Paper Fig 4: standard deviation :math:`\sigma_v` of the section velocities against Q.

    Parameters
    ----------
    series : mapping
        Label -> (Q [m³/s], σ_v [m/s]).
    path : path
        PNG file.
    paper : bool, default True
        Overlay the paper's Table 1.
    title : str, optional
    errors, paper_Q_factor, paper_v_factor :
        As in :func:`plot_mean_velocity`.

    Returns
    -------
    Path
    """
    return _vs_Q(series, path, "sd", r"standard deviation $\sigma_v$ (m/s)", paper, True, title,
                 errors, paper_Q_factor, paper_v_factor)


def plot_vstar(series: Mapping[str, tuple[Sequence[float], Sequence[float]]],
               path: str | os.PathLike[str], *, paper: bool = True, experiment: bool = True,
               fits: bool = True, title: str | None = None,
               paper_factor: float = 1.0) -> Path:
    r"""Paper Fig 7: :math:`v^* = \bar v/b` against :math:`q = Q/(bd)`, log-log (Eqs 26–27).

    Parameters
    ----------
    series : mapping
        Label -> (q [m/s], v* [1/s]).
    path : path
        PNG file.
    paper : bool, default True
        Overlay the paper's Table 2 for labels that match a paper column.
    experiment : bool, default True
        Nicholl & Glass (2005) :math:`v_f^*` points (Table 2).
    fits : bool, default True
        Power-law fits :math:`v^* = C q^p` (:func:`~pysph_frac.analysis.front.power_law_fit`)
        of every series and of the experiment, with p in the legend.
    title : str, optional
    paper_factor : float, default 1
        The paper's q and v* are drawn multiplied by this (K_s(here)/K_s(paper) for a
        dynamically similar set-up with the paper's aperture); the experiment is not.

    Returns
    -------
    Path
    """
    from ..paper_data import NICHOLL_GLASS_2005, PAPER_TABLE2
    from .front import power_law_fit

    fig = _figure()
    ax = fig.subplots()

    def fit_line(q: np.ndarray, v: np.ndarray, color: str, ls: str) -> str:
        f = power_law_fit(q, v)
        if not np.isfinite(f.p):
            return ""
        qq = np.geomspace(np.nanmin(q), np.nanmax(q), 50)
        ax.plot(qq, f.prefactor * qq**f.p, color=color, ls=ls, lw=0.8)
        return f", p = {f.p:.2f}"

    for k, (label, (q, v)) in enumerate(series.items()):
        color = f"C{k}"
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        extra = fit_line(q, v, color, "-") if fits else ""
        ax.plot(q, v, marker=_marker(label), color=color, ls="none",
                label=f"{label} (sim{extra})")
        pc = _paper_column(label)
        if paper and pc is not None:
            pq = paper_factor * np.asarray(PAPER_TABLE2["q"])
            pv = paper_factor * np.asarray(PAPER_TABLE2[pc])
            extra = fit_line(pq, pv, color, ":") if fits else ""
            ax.plot(pq, pv, marker=_marker(label), mfc="none", color=color, ls="none",
                    label=f"{pc} (paper{', scaled' if paper_factor != 1.0 else ''}{extra})")
    if experiment:
        eq, ev = np.asarray(NICHOLL_GLASS_2005["q"]), np.asarray(NICHOLL_GLASS_2005["vf_star"])
        extra = fit_line(eq, ev, "k", "--") if fits else ""
        ax.plot(eq, ev, marker="x", color="k", ls="none",
                label=f"Nicholl & Glass 2005 $v_f^*${extra}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("specific discharge q = Q/(b d) (m/s)")
    ax.set_ylabel(r"normalised velocity $v^* = \bar v/b$ (1/s)")
    if title:
        ax.set_title(title)
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def plot_tip_length(points: Mapping[str, tuple[Sequence[float], Sequence[float]]],
                    path: str | os.PathLike[str], *, L_bar: Sequence[float] = (0.010, 0.0285),
                    eps: float = 0.1, title: str | None = None) -> Path:
    r"""Paper Fig 8: scaled tip length :math:`L_{tip}\cos\varphi` against :math:`\hat v`.

    Curves: Eq 35, :math:`L_{tip}\cos\varphi = \bar L_{tip}/(1-\hat v)`, and Eq 36 with
    :math:`\psi_d = 0`, :math:`\psi_w = \bar L_{tip}`,
    :math:`L_{tip}\cos\varphi = \bar L_{tip}(1-\hat v)^{\varepsilon-1}`, for each
    :math:`\bar L_{tip}` (paper: 1.0 cm for the simulations, 2.85 cm for the experiment).

    Parameters
    ----------
    points : mapping
        Label -> (v̂ [-], L_tip cos φ [m]) of measured fingertips.
    path : path
        PNG file.
    L_bar : sequence of float
        Stagnant tip lengths [m] of the model curves.
    eps : float, default 0.1
        ε of Eq 36.
    title : str, optional

    Returns
    -------
    Path
    """
    from .fingers import tip_length_model

    fig = _figure()
    ax = fig.subplots()
    vh = np.linspace(0.0, 0.95, 200)
    for j, lb in enumerate(L_bar):
        ax.plot(vh, 100 * tip_length_model(vh, lb, eps=0.0), color=f"C{j}", ls="-", lw=1.0,
                label=f"Eq 35, $\\bar L_{{tip}}$ = {100 * lb:.3g} cm")
        ax.plot(vh, 100 * tip_length_model(vh, lb, eps=eps), color=f"C{j}", ls="--", lw=1.0,
                label=f"Eq 36, ε = {eps:g}")
    for k, (label, (v, L)) in enumerate(points.items()):
        ax.plot(np.asarray(v, dtype=float), 100 * np.asarray(L, dtype=float),
                marker=_marker(label), ls="none", color=f"C{k + len(L_bar)}", label=label)
    ax.set_xlim(0.0, 1.0)
    top = max(10.0, 100 * 4 * max(L_bar))
    ax.set_ylim(0.0, top)
    ax.set_xlabel(r"scaled tip velocity $\hat v = v/(K_s k_r \cos\varphi)$")
    ax.set_ylabel(r"scaled tip length $L_{tip}\cos\varphi$ (cm)")
    if title:
        ax.set_title(title)
    ax.legend(fontsize=7)
    return save_figure(fig, path)
