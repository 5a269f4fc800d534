"""Results of a finished sweep: Tables 1 and 2 beside the paper's, and the fits."""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.front import (
    FRONT_CSV,
    FRONT_META,
    front_statistics,
    load_front_csv,
    power_law_fit,
    section_velocities,
)
from ..io.atomic import atomic_write, write_json_atomic
from ..paper_data import (
    NICHOLL_GLASS_2005,
    PAPER_POWER_LAW,
    PAPER_SETUP,
    PAPER_TABLE1,
    PAPER_TABLE2,
    paper_column,
)
from .spec import DONE, END_FRACTION, Case, Sweep, _is_number, _short_names

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

log = logging.getLogger(__name__)



def _case_geometry(case_dir: Path) -> dict[str, float]:
    """Aperture, width, length, inclination of a case from its scene_resolved.toml."""
    from ..scene import RESOLVED_NAME

    p = case_dir / RESOLVED_NAME
    try:
        fr = tomllib.loads(p.read_text(encoding="utf-8")).get("fracture", {})
    except (OSError, tomllib.TOMLDecodeError):
        return {}
    out = {}
    for k in ("aperture", "width", "length", "inclination", "g"):
        if _is_number(fr.get(k)):
            out[k] = float(fr[k])
    return out


def _json_clean(x: Any) -> Any:
    """NaN/inf -> None, recursively (strict JSON)."""
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.ndarray):
        return [_json_clean(v) for v in x.tolist()]
    if isinstance(x, Mapping):
        return {str(k): _json_clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_clean(v) for v in x]
    return x


def case_front(sw: Sweep, case_dir: Path) -> dict[str, Any] | None:
    """Front velocities (Eq 24) and statistics (Eq 25) of a case from its ``front.csv``.

    Parameters
    ----------
    sw : Sweep
        Its ``analysis`` settings choose the method and window; ``end_depth`` defaults to
        :data:`END_FRACTION` (0.9) times the case's fracture length: the deepest particle
        never quite reaches the outlet, where particles are deleted, so a window ending at
        the outlet itself would run on over the stalled front.
    case_dir : Path

    Returns
    -------
    dict or None
        ``method, start_depth, end_depth, t_start, t_end, v_sec, v_mean, v_std, n,
        t_last``; None if there is no ``front.csv``.
    """
    path = case_dir / FRONT_CSV
    if not path.exists():
        return None
    t, z = load_front_csv(path)
    an = sw.analysis
    geo = _case_geometry(case_dir)
    end = an.get("end_depth")
    if end is None and "length" in geo:
        end = END_FRACTION * geo["length"]
    meta_p = case_dir / FRONT_META
    if end is None and meta_p.exists():
        end = json.loads(meta_p.read_text(encoding="utf-8")).get("max_depth_m")
    method = an.get("method", "arrival")
    res: dict[str, Any] = {"method": method, "start_depth": float(an.get("start_depth", 0.0)),
                           "end_depth": None if end is None else float(end),
                           "t_start": an.get("t_start"), "t_end": an.get("t_end"),
                           "t_last": float(t[-1]) if len(t) else None, "samples": len(t)}
    if len(t) == 0:
        res.update(v_sec=[], v_mean=math.nan, v_std=math.nan, n=0)
        return res
    v = section_velocities(t, z, an.get("t_start"), an.get("t_end"), method,
                           start_depth=res["start_depth"], end_depth=res["end_depth"],
                           dry_as_zero=bool(an.get("dry_as_zero", True)))
    st = front_statistics(v)
    res.update(v_sec=v.tolist(), v_mean=st.mean, v_std=st.std, n=st.n)
    return res


# -- results and tables -------------------------------------------------------------------------
@dataclass
class CaseResult:
    """Front statistics of one finished case."""

    case: Case
    v_mean: float
    v_std: float
    n: int
    v_sec: list[float]
    geometry: dict[str, float]


def collect_results(sw: Sweep, out: str | os.PathLike[str], *,
                    include_partial: bool = False) -> list[CaseResult]:
    """Front statistics of the finished cases (recomputed from ``front.csv`` if present).

    Recomputing means a change of the sweep's ``[analysis]`` settings takes effect in
    ``--report-only`` without running anything again; a case without ``front.csv`` uses the
    statistics stored in its ``done.json``.

    Parameters
    ----------
    sw : Sweep
    out : path
        The sweep folder.
    include_partial : bool
        Also cases without ``done.json`` that have a ``front.csv`` (an unfinished run).

    Returns
    -------
    list of CaseResult
    """
    out = Path(out)
    res = []
    for c in sw.cases:
        d = out / c.name
        done = d / DONE
        if not done.exists() and not (include_partial and (d / FRONT_CSV).exists()):
            continue
        front = case_front(sw, d)
        if front is None and done.exists():
            front = json.loads(done.read_text(encoding="utf-8")).get("front")
        if front is None:
            continue
        f = {k: (math.nan if front.get(k) is None else front[k]) for k in ("v_mean", "v_std")}
        res.append(CaseResult(c, float(f["v_mean"]), float(f["v_std"]), int(front.get("n", 0)),
                              [math.nan if v is None else float(v)
                               for v in front.get("v_sec", [])],
                              _case_geometry(d)))
    return res


def _paper_row(q: float, tol: float = 0.02, scale: float = 1.0) -> int | None:
    """Row of the paper's tables with specific discharge q [m/s] (within `tol`), the
    paper's q multiplied by ``scale`` (a dynamically similar set-up with another K_s)."""
    area = PAPER_SETUP["aperture_m"] * PAPER_SETUP["width_m"]
    qs = [scale * Q / area for Q in PAPER_TABLE1["Q"]]
    best = min(range(len(qs)), key=lambda i: abs(q / qs[i] - 1.0))
    return best if abs(q / qs[best] - 1.0) <= tol else None


def _col_label(case: Case, keys: Sequence[str]) -> str:
    if not keys:
        return "sim"
    if len(keys) == 1:
        return case.labels[keys[0]]
    short = _short_names(list(keys))
    return ",".join(f"{short[k]}={case.labels[k]}" for k in keys)


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "–"
    return f"{x:.{digits}g}"


def assemble_tables(sw: Sweep, out: str | os.PathLike[str], *,
                    results: Sequence[CaseResult] | None = None) -> dict[str, Path]:
    r"""Write Tables 1 and 2 of the paper for the sweep, beside the paper's values.

    * ``table1.csv``: ``Q_m3_per_s``, ``q_m_per_s`` (Eq 26), ``paper_Q_m3_per_s`` (the
      paper's row), then per column ``c``: ``c_v_mean``, ``c_sd`` (m/s, Eq 25), ``c_n``
      (sections), and ``paper_c_v_mean``, ``paper_c_sd`` where the column maps to one of the
      paper's (:func:`paper_column`). Rows are matched to the paper's by the specific
      discharge q = Q/(bd) within 2 % (the paper's q = Q/(2 mm x 10 cm)), so that a reduced
      fracture (smaller d at the paper's q) is compared at the same flux per unit width;
      for the paper's own geometry this is matching by Q.
    * ``table1.md``: the same as Markdown, cells "sim (paper)".
    * ``table2.csv``/``table2.md``: ``Q``, :math:`q = Q/(bd)` (Eq 26) and
      :math:`v^* = \bar v/b` (Eq 27) per column, with the paper's v*; the power-law fits
      :math:`v^* = C q^p` per column (sim and paper) at the end of the Markdown.
    * ``fits.json``: those fits, the paper's stated exponents and the Nicholl & Glass fit.

    b and d come from the sweep's ``[table]`` (``aperture``, ``width``), else from the cases'
    ``fracture`` section, else the paper's 2 mm and 0.1 m.

    Parameters
    ----------
    sw : Sweep
    out : path
        The sweep folder.
    results : sequence of CaseResult, optional
        Default: :func:`collect_results`.

    Returns
    -------
    dict
        Name -> path of each file written.
    """
    out = Path(out)
    results = collect_results(sw, out) if results is None else list(results)
    rk, ck = sw.row_key, sw.column_keys
    mapping = sw.table.get("paper")
    # every planned row (a case not finished yet shows "–"), beside the paper's values
    rows: list[float] = sorted({float(v) for v in sw.vary[rk]}) if rk else []
    cols: list[str] = []
    for c in sw.cases:
        lab = _col_label(c, ck)
        if lab not in cols:
            cols.append(lab)
    # a cell holds one result per replicate (one without table.replicates)
    cell: dict[tuple[float, str], list[CaseResult]] = {}
    for r in results:
        if rk is None:
            continue
        cell.setdefault((float(r.case.values[rk]), _col_label(r.case, ck)), []).append(r)
    reps = sw.replicate_key is not None

    def geo(key: str, tkey: str, default: float) -> float:
        if tkey in sw.table:
            return float(sw.table[tkey])
        vals = [r.geometry[key] for r in results if key in r.geometry]
        return float(vals[0]) if vals else default

    b = geo("aperture", "aperture", PAPER_SETUP["aperture_m"])
    d = geo("width", "width", PAPER_SETUP["width_m"])
    # a dynamically similar set-up (other viscosity): compare at the same q/K_s, the
    # paper's velocities times K_s(sweep)/K_s(paper)
    pscale = float(sw.table.get("paper_velocity_scale", 1.0))

    def paper1(Q: float, col: str, what: str) -> float:
        pc = paper_column(col, mapping)
        i = _paper_row(Q / (b * d), scale=pscale)
        if pc is None or i is None:
            return math.nan
        return pscale * float(PAPER_TABLE1[pc][what][i])

    def paper2(Q: float, col: str) -> float:
        pc = paper_column(col, mapping)
        i = _paper_row(Q / (b * d), scale=pscale)
        if pc is None or i is None:
            return math.nan
        return pscale * float(PAPER_TABLE2[pc][i])

    def values(Q: float, col: str, what: str) -> np.ndarray:
        v = np.array([float(getattr(r, what)) for r in cell.get((Q, col), [])])
        return v[np.isfinite(v)]

    def sim(Q: float, col: str, what: str) -> float:
        """The cell's value: the mean over its replicates."""
        v = values(Q, col, what)
        return float(v.mean()) if len(v) else math.nan

    def spread(Q: float, col: str, what: str) -> float:
        """Sample standard deviation over the replicates (NaN below two)."""
        v = values(Q, col, what)
        return float(v.std(ddof=1)) if len(v) >= 2 else math.nan

    def shown(Q: float, col: str, what: str) -> str:
        txt = _fmt(sim(Q, col, what))
        if reps and math.isfinite(spread(Q, col, what)):
            txt += f" ± {_fmt(spread(Q, col, what), 2)}"
        return txt

    written: dict[str, Path] = {}
    # Table 1
    hdr = ["Q_m3_per_s", "q_m_per_s", "paper_Q_m3_per_s"]
    for c in cols:
        hdr += [f"{c}_v_mean", f"{c}_sd", f"{c}_n", f"paper_{c}_v_mean", f"paper_{c}_sd"]
        if reps:
            hdr += [f"{c}_replicates", f"{c}_v_mean_spread", f"{c}_sd_spread"]
    lines = []
    for Q in rows:
        i = _paper_row(Q / (b * d), scale=pscale)
        line: list[Any] = [Q, Q / (b * d), math.nan if i is None else PAPER_TABLE1["Q"][i]]
        for c in cols:
            rs = cell.get((Q, c), [])
            line += [sim(Q, c, "v_mean"), sim(Q, c, "v_std"),
                     "" if not rs else sum(r.n for r in rs) // len(rs),
                     paper1(Q, c, "v_mean"), paper1(Q, c, "sd")]
            if reps:
                line += [len(rs), spread(Q, c, "v_mean"), spread(Q, c, "v_std")]
        lines.append(line)
    written["table1.csv"] = _write_csv(out / "table1.csv", hdr, lines)
    md = ["| Q (m³/s) | q (m/s) | "
          + " | ".join(f"{c} v̄ (m/s) | {c} σ_v (m/s)" for c in cols) + " |",
          "|---|---|" + "---|---|" * len(cols)]
    for Q in rows:
        cells = [f"{Q:g}", f"{Q / (b * d):.3g}"]
        for c in cols:
            cells.append(f"{shown(Q, c, 'v_mean')} ({_fmt(paper1(Q, c, 'v_mean'))})")
            cells.append(f"{shown(Q, c, 'v_std')} ({_fmt(paper1(Q, c, 'sd'))})")
        md.append("| " + " | ".join(cells) + " |")
    md += ["", f"Simulated (paper, Table 1 of Shigorina et al. 2019). v̄: mean over the "
           f"sections of the front velocity v_sec (Eq 24, method "
           f"\"{sw.analysis.get('method', 'arrival')}\"); σ_v: its standard deviation "
           f"over the sections (m/s). Paper rows matched by q = Q/(b d) (b = {b:g} m, "
           f"d = {d:g} m here; the paper's Q = q x {PAPER_SETUP['aperture_m']:g} m x "
           f"{PAPER_SETUP['width_m']:g} m)."]
    if reps:
        n_rep = len(sw.vary[sw.replicate_key])
        md += ["", f"Each cell: mean ± sample standard deviation over the {n_rep} values of "
               f"{sw.replicate_key} (v̄ and σ_v of each realisation, averaged)."]
    if pscale != 1.0:
        md += ["", f"Dynamically similar comparison: the paper's q, v̄, σ_v (and v* in "
               f"Table 2) are multiplied by paper_velocity_scale = {pscale:g} = K_s(here) / "
               f"K_s(paper), i.e. rows are matched at the same q/K_s."]
    written["table1.md"] = _write_text(out / "table1.md", "\n".join(md) + "\n")

    # Table 2
    hdr2 = ["Q_m3_per_s", "q_m_per_s"]
    for c in cols:
        hdr2 += [f"{c}_vstar", f"paper_{c}_vstar"]
    lines2, md2 = [], ["| Q (m³/s) | q (m/s) | " + " | ".join(f"{c} v* (1/s)" for c in cols)
                       + " |", "|---|---|" + "---|" * len(cols)]
    for Q in rows:
        q = Q / (b * d)
        line = [Q, q]
        cells = [f"{Q:g}", f"{q:.3g}"]
        for c in cols:
            vs = sim(Q, c, "v_mean") / b
            line += [vs, paper2(Q, c)]
            cells.append(f"{_fmt(vs)} ({_fmt(paper2(Q, c))})")
        lines2.append(line)
        md2.append("| " + " | ".join(cells) + " |")
    written["table2.csv"] = _write_csv(out / "table2.csv", hdr2, lines2)

    fits: dict[str, Any] = {"aperture_m": b, "width_m": d, "columns": {},
                            "paper_stated_p": PAPER_POWER_LAW}
    md2 += ["", "Power law v* = C q^p (log-log least squares):", "",
            "| column | p | C (1/s at q = 1 m/s) | R² | paper p (fit of Table 2) |",
            "|---|---|---|---|---|"]
    for c in cols:
        qs = np.array([Q / (b * d) for Q in rows])
        vs = np.array([sim(Q, c, "v_mean") / b for Q in rows])
        fit = power_law_fit(qs, vs) if len(rows) else power_law_fit([], [])
        pc = paper_column(c, mapping)
        pfit = power_law_fit(PAPER_TABLE2["q"], PAPER_TABLE2[pc]) if pc else None
        fits["columns"][c] = {"sim": fit._asdict(), "paper_column": pc,
                              "paper_fit": None if pfit is None else pfit._asdict()}
        md2.append(f"| {c} | {_fmt(fit.p)} | {_fmt(fit.prefactor)} | {_fmt(fit.r2, 4)} | "
                   f"{_fmt(pfit.p) if pfit else '–'} |")
    ng = power_law_fit(NICHOLL_GLASS_2005["q"], NICHOLL_GLASS_2005["vf_star"])
    fits["nicholl_glass_2005"] = ng._asdict()
    md2 += ["", f"Paper: p = {PAPER_POWER_LAW['simulation'][0]}–"
            f"{PAPER_POWER_LAW['simulation'][1]} (simulations, stated), "
            f"{PAPER_POWER_LAW['experiment']} (Nicholl & Glass 2005; fit of their Table 2 "
            f"points: {ng.p:.3g}). q = Q/(b d) with b = {b:g} m, d = {d:g} m; "
            "v* = v̄/b; cells \"sim (paper)\"."]
    written["table2.md"] = _write_text(out / "table2.md", "\n".join(md2) + "\n")
    write_json_atomic(out / "fits.json", _json_clean(fits))
    written["fits.json"] = out / "fits.json"
    return written


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    with atomic_write(path, "w") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            w.writerow(["" if (isinstance(v, float) and not math.isfinite(v)) else
                        (repr(v) if isinstance(v, float) else v) for v in r])
    return path


def _write_text(path: Path, text: str) -> Path:
    with atomic_write(path, "w") as f:
        f.write(text)
    return path
