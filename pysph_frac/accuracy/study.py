"""The error-against-cost study behind ``pysph-frac accuracy``.

Each benchmark of :mod:`pysph_frac.accuracy.cases` is run at its base settings and
with one knob changed at a time: the resolution (the convergence series), the
neighbour number N, the sound speed c (the Mach number), the kernel and the time
step's safety factor.  Every finished case is stored as one JSON file in
``DIR/cases/`` (atomically), so an interrupted study resumes where it stopped.  From
the cases the study writes ``results.csv``, ``results.md``, ``fits.json`` (the
convergence order of each resolution series and the Pareto front of each benchmark)
and, with matplotlib, ``error_vs_time.png`` and ``error_vs_resolution.png``.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..io.atomic import atomic_write, write_json_atomic
from .cases import BENCHMARKS

log = logging.getLogger(__name__)

#: the base settings of each benchmark (the knobs not varied in a case)
BASE: dict[str, dict[str, Any]] = {
    "shear_wave": {"res": 30, "n_neigh": 40.0, "c": 0.2, "kernel": "wendland_c2",
                   "safety": 1.0},
    "poiseuille": {"res": 8, "n_neigh": 40.0, "c": 1.0, "kernel": "wendland_c2",
                   "safety": 1.0},
    "hydrostatic": {"res": 24, "n_neigh": 40.0, "c": 2.5, "kernel": "wendland_c2",
                    "safety": 1.0},
    # the liquid settings' pairwise force (N = 90, the tension-free EOS at c = 5 m/s)
    "film": {"res": 6, "n_neigh": 90.0, "c": 5.0, "kernel": "wendland_c2", "safety": 1.0},
    "laplace": {"res": 8, "n_neigh": 90.0, "c": 5.0, "kernel": "wendland_c2",
                "safety": 1.0},
}

#: tier -> benchmark -> knob -> the values besides the base one
PLANS: dict[str, dict[str, dict[str, list[Any]]]] = {
    "quick": {
        "shear_wave": {"res": [20, 40], "n_neigh": [30.0, 60.0], "c": [0.1, 0.4],
                       "kernel": ["cubic_spline"], "safety": [0.5, 2.0]},
        "poiseuille": {"res": [5, 10], "n_neigh": [60.0], "c": [0.5, 2.0]},
        "hydrostatic": {"res": [16, 32], "c": [5.0]},
        "film": {"res": [4, 8]},
        "laplace": {},
    },
    "full": {
        "shear_wave": {"res": [20, 40, 60, 80, 120], "n_neigh": [30.0, 60.0, 90.0],
                       "c": [0.1, 0.4, 0.8], "kernel": ["cubic_spline"],
                       "safety": [0.5, 1.5, 2.0]},
        "poiseuille": {"res": [5, 10, 16, 20, 32], "n_neigh": [30.0, 60.0, 90.0],
                       "c": [0.5, 2.0], "kernel": ["cubic_spline"], "safety": [0.5, 2.0]},
        "hydrostatic": {"res": [16, 32, 48, 64], "n_neigh": [60.0, 90.0], "c": [5.0, 10.0],
                        "kernel": ["cubic_spline"], "safety": [0.5, 2.0]},
        "film": {"res": [4, 8, 12], "n_neigh": [60.0], "c": [2.5, 10.0],
                 "kernel": ["cubic_spline"], "safety": [0.5, 2.0]},
        "laplace": {"res": [10, 12, 16]},
    },
}

COLUMNS = ("benchmark", "knob", "res", "n_neigh", "c", "kernel", "safety", "status",
           "error", "wall_s", "particles", "steps", "particle_steps", "pair_steps", "mach",
           "pareto")


@dataclass(frozen=True)
class Case:
    """One run: a benchmark at `settings`, `knob` naming what differs from the base."""

    benchmark: str
    knob: str
    settings: dict[str, Any] = field(hash=False)

    @property
    def name(self) -> str:
        if self.knob == "base":
            return f"{self.benchmark}__base"
        return f"{self.benchmark}__{self.knob}={self.settings[self.knob]}"


def plan(tier: str) -> list[Case]:
    """The cases of a tier ("quick" or "full"): every benchmark's base case, then one
    knob changed at a time."""
    if tier not in PLANS:
        raise ValueError(f"tier: {tier!r} is not one of {sorted(PLANS)}")
    out = []
    for bench, knobs in PLANS[tier].items():
        base = BASE[bench]
        out.append(Case(bench, "base", dict(base)))
        for knob, values in knobs.items():
            for v in values:
                out.append(Case(bench, knob, {**base, knob: v}))
    return out


def pareto(cost: Sequence[float], error: Sequence[float]) -> np.ndarray:
    """Mask of the points no other point beats on both cost and |error| (ties kept).
    NaN errors (failed runs) are never on the front."""
    c = np.asarray(cost, float)
    e = np.abs(np.asarray(error, float))
    ok = np.isfinite(c) & np.isfinite(e)
    front = np.zeros(len(c), bool)
    for i in np.flatnonzero(ok):
        beaten = ok & (c <= c[i]) & (e <= e[i]) & ((c < c[i]) | (e < e[i]))
        front[i] = not beaten.any()
    return front


def convergence_order(res: Sequence[float], error: Sequence[float]) -> float | None:
    """p of |error| ~ res^-p, the least-squares slope in log-log; None with fewer than
    two finite non-zero errors."""
    r = np.asarray(res, float)
    e = np.abs(np.asarray(error, float))
    ok = np.isfinite(e) & (e > 0) & (r > 0)
    if ok.sum() < 2:
        return None
    return float(-np.polyfit(np.log(r[ok]), np.log(e[ok]), 1)[0])


def _run_case(case: Case, threads: int) -> dict[str, Any]:
    runner = BENCHMARKS[case.benchmark][0]
    try:
        out = runner(threads=threads, **case.settings)
        out["status"] = "ok"
    except Exception as exc:   # a setting beyond the stable range: record it
        log.warning("%s failed: %s: %s", case.name, type(exc).__name__, exc)
        out = {"status": f"failed: {type(exc).__name__}", "error": math.nan,
               "wall_s": math.nan}
    return {"benchmark": case.benchmark, "knob": case.knob, **case.settings, **out}


def run_study(out_dir: str | Path, tier: str = "quick", threads: int = 1,
              progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run (or resume) a tier's cases into `out_dir`, then write its tables, fits and
    figures; returns the records, in the plan's order."""
    out = Path(out_dir)
    (out / "cases").mkdir(parents=True, exist_ok=True)
    cases = plan(tier)
    say = progress or log.info
    records: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    ran = 0
    for k, case in enumerate(cases, start=1):
        path = out / "cases" / f"{case.name}.json"
        rec = _load_record(path, case, threads)
        if rec is None:
            rec = _run_case(case, threads)
            rec["threads"] = threads
            write_json_atomic(path, rec)
            ran += 1
            spent = time.perf_counter() - t_start
            left = len(cases) - k
            eta = f", about {spent / ran * left:.0f} s left" if left else ""
            say(f"[{k}/{len(cases)}] {case.name}: error {_pct(rec['error'])}, "
                f"{rec['wall_s']:.1f} s{eta}")
        else:
            say(f"[{k}/{len(cases)}] {case.name}: done before (kept)")
        records.append(rec)
    write_outputs(out, records)
    return records


def _load_record(path: Path, case: Case, threads: int) -> dict[str, Any] | None:
    """A finished case's record, or None if absent or run with other settings."""
    if not path.exists():
        return None
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    same = all(rec.get(k) == v for k, v in case.settings.items())
    return rec if same and rec.get("threads") == threads else None


def _pct(e: Any) -> str:
    return "n/a" if e is None or not math.isfinite(float(e)) else f"{100 * float(e):+.2f} %"


def write_outputs(out: Path, records: list[dict[str, Any]]) -> dict[str, Any]:
    """results.csv, results.md, fits.json and (with matplotlib) the two figures."""
    fits: dict[str, Any] = {}
    for bench in dict.fromkeys(r["benchmark"] for r in records):
        rows = [r for r in records if r["benchmark"] == bench]
        front = pareto([_num(r.get("wall_s")) for r in rows],
                       [_num(r.get("error")) for r in rows])
        for r, f in zip(rows, front, strict=True):
            r["pareto"] = bool(f)
        series = [r for r in rows if r["knob"] in ("base", "res")]
        series.sort(key=lambda r: r["res"])
        fits[bench] = {
            "resolution": BENCHMARKS[bench][1], "error_of": BENCHMARKS[bench][2],
            "res": [r["res"] for r in series],
            "error": [_num(r.get("error")) for r in series],
            "order": convergence_order([r["res"] for r in series],
                                       [_num(r.get("error")) for r in series]),
            "pareto": [_label(r) for r in rows if r["pareto"]],
        }
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in records:
        w.writerow([r.get(c, "") for c in COLUMNS])
    with atomic_write(out / "results.csv") as f:
        f.write(buf.getvalue())
    with atomic_write(out / "results.md") as f:
        f.write(markdown(records, fits))
    write_json_atomic(out / "fits.json", fits)
    try:
        _figures(out, records, fits)
    except ImportError:
        log.info("matplotlib not installed: no figures (pip install 'pysph_frac[plot]')")
    return fits


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _label(r: dict[str, Any]) -> str:
    return "base" if r["knob"] == "base" else f"{r['knob']}={r[r['knob']]}"


def markdown(records: list[dict[str, Any]], fits: dict[str, Any]) -> str:
    """One table per benchmark (P: on the Pareto front of error against wall time)."""
    lines = []
    for bench, fit in fits.items():
        order = fit["order"]
        lines += [f"### {bench}: {fit['error_of']} (resolution: {fit['resolution']})", "",
                  "convergence order over the resolution series: "
                  + ("n/a" if order is None else f"{order:.2f}"), "",
                  "| case | res | N | c [m/s] | kernel | safety | error | wall [s] | "
                  "particle-steps | pair-steps | P |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in records:
            if r["benchmark"] != bench:
                continue
            wall = _num(r.get("wall_s"))
            err = _pct(r.get("error")) if r["status"] == "ok" else r["status"]
            lines.append(
                f"| {_label(r)} | {r['res']} | {r['n_neigh']:g} | {r['c']:g} | {r['kernel']} "
                f"| {r['safety']:g} | {err} "
                f"| {'' if not math.isfinite(wall) else f'{wall:.2f}'} "
                f"| {r.get('particle_steps', '')} | {r.get('pair_steps', '')} "
                f"| {'P' if r.get('pareto') else ''} |")
        lines.append("")
    return "\n".join(lines)


def _figures(out: Path, records: list[dict[str, Any]], fits: dict[str, Any]) -> None:
    from ..analysis.plots import _figure, save_figure

    fig = _figure((6.5, 4.5))
    ax = fig.add_subplot()
    for bench in fits:
        rows = [r for r in records if r["benchmark"] == bench and r["status"] == "ok"
                and _num(r["error"]) != 0.0]
        if not rows:
            continue
        t = np.array([r["wall_s"] for r in rows])
        e = np.abs([r["error"] for r in rows])
        pts = ax.plot(t, e, "o", label=bench, alpha=0.6)[0]
        fr = np.array([bool(r.get("pareto")) for r in rows])
        order = np.argsort(t[fr])
        ax.plot(t[fr][order], e[fr][order], "-", color=pts.get_color())
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("|relative error|")
    ax.set_title("error against wall time (lines: the Pareto fronts)")
    ax.legend()
    save_figure(fig, out / "error_vs_time.png")

    fig = _figure((6.5, 4.5))
    ax = fig.add_subplot()
    for bench, fit in fits.items():
        r = np.array(fit["res"], float)
        e = np.abs(np.array(fit["error"], float))
        ok = np.isfinite(e) & (e > 0)
        if ok.sum() == 0:
            continue
        label = bench if fit["order"] is None else f"{bench} (order {fit['order']:.2f})"
        ax.plot(r[ok], e[ok], "o-", label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("resolution (spacings across the length scale)")
    ax.set_ylabel("|relative error|")
    ax.legend()
    save_figure(fig, out / "error_vs_resolution.png")
