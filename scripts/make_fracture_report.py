#!/usr/bin/env python
"""Figures and a Markdown fragment (for docs/fracture_study.md) from a finished sweep folder.

Usage::

    python scripts/make_fracture_report.py SWEEP_DIR [--out DIR] [--include-partial]
                                           [--no-fingers] [--fingers-min-depth M]
                                           [--fingers-max-depth F] [--export-tips DIR]

SWEEP_DIR is the folder written by ``pysph-frac sweep`` (it holds ``sweep.json`` and one
folder per case). The script

1. re-assembles ``table1.*``, ``table2.*`` and ``fits.json`` in SWEEP_DIR (front statistics
   recomputed from each case's ``front.csv`` with the sweep's ``[analysis]`` settings);
2. draws, into DIR (default ``SWEEP_DIR/report``): ``front_<case>.png`` (front depth of every
   section against time), ``fig3_mean_velocity.png``, ``fig4_velocity_std.png``,
   ``fig7_vstar.png`` and, if the cases have checkpoints (h5py), ``fig8_tip_length.png`` with
   ``fingertips.csv`` (fingertips of each case's last checkpoint,
   :func:`pysph_frac.analysis.fingers.fingertips`; a case kept without checkpoints uses
   the ``fingertips.csv`` in its folder, which ``--export-tips DIR`` writes);
3. writes ``fracture_report.md``: the tables and the figures, with links relative to DIR.

Figure numbers follow Shigorina et al. (2019): Fig 3 v̄(Q), Fig 4 σ_v(Q), Fig 7 v*(q),
Fig 8 L_tip cos φ (v̂).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import numpy as np

from pysph_frac.analysis.fingers import fingertips
from pysph_frac.analysis.front import (
    FRONT_CSV,
    FRONT_META,
    load_front_csv,
    saturated_conductivity,
    scaled_velocity,
)
from pysph_frac.analysis.plots import (
    plot_front_positions,
    plot_mean_velocity,
    plot_tip_length,
    plot_velocity_std,
    plot_vstar,
)
from pysph_frac.io.atomic import atomic_write
from pysph_frac.paper_data import PAPER_SETUP, PAPER_TIP
from pysph_frac.sweep import (
    MANIFEST,
    CaseResult,
    Sweep,
    assemble_tables,
    collect_results,
    load_manifest,
)


def _column(sw: Sweep, r: CaseResult) -> str:
    keys = sw.column_keys
    if not keys:
        return "sim"
    return ",".join(r.case.labels[k] for k in keys)


def _scene(case_dir: Path) -> dict[str, Any]:
    try:
        return tomllib.loads((case_dir / "scene_resolved.toml").read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError):
        return {}


def case_fingertips(case_dir: Path, min_depth: float, max_depth_fraction: float = 0.9
                    ) -> list[dict[str, Any]]:
    """Fingertips of the last checkpoint of a case, with v̂ and L_tip cos φ (Eq 35).

    Tips deeper than ``max_depth_fraction`` x the fracture length are left out: the outlet
    deletes the lower part of a drop there, and what is left recoils (measured: drops
    within 2 mm of the outlet of the reduced set-up move upwards at up to 0.2 m/s)."""
    from pysph_frac.io.checkpoint import latest_checkpoint, load_checkpoint

    ck = latest_checkpoint(case_dir)
    meta_p = case_dir / FRONT_META
    if ck is None and (case_dir / TIPS_NAME).exists():
        return [r for r in read_fingertips(case_dir / TIPS_NAME)
                if r["front_depth"] >= min_depth
                and r["front_depth"] <= max_depth_fraction * r["length_fracture_m"]]
    if ck is None or not meta_p.exists():
        return []
    meta = json.loads(meta_p.read_text(encoding="utf-8"))
    sc = _scene(case_dir)
    fr = sc.get("fracture", {})
    dx = float(sc.get("particles", {}).get("dx", 2e-4))
    b = float(fr.get("aperture", PAPER_SETUP["aperture_m"]))
    phi = math.radians(float(fr.get("inclination", 0.0)))
    g = float(fr.get("g", PAPER_SETUP["g_m_s2"]))
    rho = float(sc.get("eos", {}).get("rho0", PAPER_SETUP["rho_kg_m3"]))
    mu = float(sc.get("viscosity", {}).get("mu", PAPER_SETUP["mu_Pa_s"]))
    ks = saturated_conductivity(b, rho, g, mu)
    st = load_checkpoint(ck)
    a = st["arrays"]
    fluid = np.asarray(a["phase"]) == 0
    tips = fingertips(np.asarray(a["x"])[fluid], v=np.asarray(a["v"])[fluid], dx=dx,
                      z_inlet=meta["z_inlet_m"], width=meta["width_m"], x0=meta["x0_m"],
                      aperture=b, n_sections=meta["n_sections"],
                      width_axis=meta["width_axis"], flow_axis=meta["flow_axis"],
                      flow_sign=meta["flow_sign"], min_depth=max(min_depth, meta["min_depth_m"]))
    out = []
    length = float(fr.get("length", math.inf))
    for f in tips:
        if f.front_depth > max_depth_fraction * length:
            continue
        d = f.as_dict()
        d.update(time_s=float(st["attrs"]["time"]), K_s=ks,
                 v_hat=float(scaled_velocity(f.velocity, ks, phi)),
                 L_cos_phi=f.length * math.cos(phi), length_fracture_m=length)
        out.append(d)
    return out


#: a case's fingertips, kept beside its front record when its checkpoints are not
TIPS_NAME = "fingertips.csv"


def write_fingertips(rows: list[dict[str, Any]], path: Path) -> None:
    """Fingertip rows (:func:`case_fingertips`) as CSV, atomically."""
    from pysph_frac.io.atomic import atomic_write

    cols = list(rows[0]) if rows else ["front_depth"]
    with atomic_write(path, "w") as f:
        w = csv.DictWriter(f, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def read_fingertips(path: Path) -> list[dict[str, Any]]:
    """Rows written by :func:`write_fingertips`, with numbers and booleans restored."""
    def value(v: str) -> Any:
        if v in ("True", "False"):
            return v == "True"
        try:
            return float(v)
        except ValueError:
            return v

    with open(path, encoding="utf-8", newline="") as f:
        return [{k: value(v) for k, v in row.items()} for row in csv.DictReader(f)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep_dir", metavar="SWEEP_DIR")
    ap.add_argument("--out", metavar="DIR", help="figures and report (default SWEEP_DIR/report)")
    ap.add_argument("--include-partial", action="store_true",
                    help="also cases without done.json that have a front.csv")
    ap.add_argument("--no-fingers", action="store_true", help="skip Fig 8 (fingertips)")
    ap.add_argument("--fingers-min-depth", type=float, default=0.005, metavar="M",
                    help="ignore fluid shallower than M metres below the inlet (default 0.005)")
    ap.add_argument("--fingers-max-depth", type=float, default=0.9, metavar="F",
                    help="ignore fingertips deeper than F x the fracture length, where the "
                         "outlet truncates them (default 0.9)")
    ap.add_argument("--export-tips", metavar="DIR",
                    help="write each case's fingertips (every depth) to "
                         "DIR/<case>/fingertips.csv, for cases kept without checkpoints")
    args = ap.parse_args(argv)

    sd = Path(args.sweep_dir)
    if not (sd / MANIFEST).exists():
        print(f"{sd}: no {MANIFEST}; is this a folder written by `pysph-frac sweep`?",
              file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else sd / "report"
    out.mkdir(parents=True, exist_ok=True)
    sw = load_manifest(sd)
    results = collect_results(sw, sd, include_partial=args.include_partial)
    if args.export_tips:
        for r in results:
            from pysph_frac.io.checkpoint import latest_checkpoint

            if latest_checkpoint(sd / r.case.name) is None:
                continue
            dest = Path(args.export_tips) / r.case.name
            dest.mkdir(parents=True, exist_ok=True)
            write_fingertips(case_fingertips(sd / r.case.name, 0.0, math.inf),
                             dest / TIPS_NAME)
    if not results:
        print(f"{sd}: no finished case (done.json) yet; nothing to report "
              "(--include-partial uses unfinished ones)", file=sys.stderr)
        return 1
    assemble_tables(sw, sd, results=results)
    figs: list[tuple[str, Path]] = []

    # per-case fronts
    for r in results:
        d = sd / r.case.name
        if not (d / FRONT_CSV).exists():
            continue
        t, z = load_front_csv(d / FRONT_CSV)
        figs.append((f"front positions, {r.case.name}", plot_front_positions(
            t, z, out / f"front_{r.case.name}.png", title=r.case.name,
            length=r.geometry.get("length"), v_sec=r.v_sec or None)))

    # Figs 3, 4, 7
    rk = sw.row_key
    if rk is not None and results:
        series: dict[str, list[tuple[float, CaseResult]]] = {}
        for r in results:
            series.setdefault(_column(sw, r), []).append((float(r.case.values[rk]), r))
        for v in series.values():
            v.sort(key=lambda p: p[0])
        b = float(sw.table.get("aperture", next(
            (r.geometry["aperture"] for r in results if "aperture" in r.geometry),
            PAPER_SETUP["aperture_m"])))
        d = float(sw.table.get("width", next(
            (r.geometry["width"] for r in results if "width" in r.geometry),
            PAPER_SETUP["width_m"])))
        # replicates (table.replicates, e.g. injection seeds): the mean per Q, and their
        # sample standard deviation as error bars, as in table1
        def reduce(v: list[tuple[float, CaseResult]], what: str
                   ) -> tuple[list[float], list[float], list[float]]:
            qs = sorted({q for q, _ in v})
            vals = [np.array([getattr(r, what) for q2, r in v if q2 == q]) for q in qs]
            vals = [x[np.isfinite(x)] for x in vals]
            return (qs, [float(x.mean()) if len(x) else math.nan for x in vals],
                    [float(x.std(ddof=1)) if len(x) > 1 else math.nan for x in vals])

        mean, std, err_mean, err_std, vstar = {}, {}, {}, {}, {}
        for k, v in series.items():
            qs, m, em = reduce(v, "v_mean")
            _, s_, es = reduce(v, "v_std")
            mean[k], std[k] = (qs, m), (qs, s_)
            err_mean[k], err_std[k] = (qs, em), (qs, es)
            vstar[k] = ([q / (b * d) for q in qs], [x / b for x in m])
        reps = sw.replicate_key is not None
        # a dynamically similar set-up: the paper drawn at the same q/K_s
        pv = float(sw.table.get("paper_velocity_scale", 1.0))
        pq = pv * b * d / (PAPER_SETUP["aperture_m"] * PAPER_SETUP["width_m"])
        figs.append(("Fig 3: mean front velocity", plot_mean_velocity(
            mean, out / "fig3_mean_velocity.png", errors=err_mean if reps else None,
            paper_Q_factor=pq, paper_v_factor=pv)))
        figs.append(("Fig 4: standard deviation of the section velocities", plot_velocity_std(
            std, out / "fig4_velocity_std.png", errors=err_std if reps else None,
            paper_Q_factor=pq, paper_v_factor=pv)))
        figs.append(("Fig 7: normalised velocity against specific discharge", plot_vstar(
            vstar, out / "fig7_vstar.png", paper_factor=pv)))

    # Fig 8
    tips_rows: list[dict[str, Any]] = []
    if not args.no_fingers:
        try:
            import h5py  # noqa: F401
        except ImportError:
            print("h5py not installed: Fig 8 (fingertips) skipped", file=sys.stderr)
        else:
            for r in results:
                for row in case_fingertips(sd / r.case.name, args.fingers_min_depth,
                                           args.fingers_max_depth):
                    row.update(case=r.case.name, column=_column(sw, r))
                    tips_rows.append(row)
    if tips_rows:
        cols = list(tips_rows[0])
        with atomic_write(out / "fingertips.csv", "w") as f:
            w = csv.DictWriter(f, fieldnames=cols, lineterminator="\n")
            w.writeheader()
            w.writerows(tips_rows)
        pts: dict[str, tuple[list[float], list[float]]] = {}
        for row in tips_rows:
            if row["necked"] and math.isfinite(row["v_hat"]) and row["v_hat"] > 0:
                p = pts.setdefault(row["column"], ([], []))
                p[0].append(row["v_hat"])
                p[1].append(row["L_cos_phi"])
        figs.append(("Fig 8: fingertip length against scaled velocity", plot_tip_length(
            pts, out / "fig8_tip_length.png",
            L_bar=(PAPER_TIP["L_bar_sim_m"], PAPER_TIP["L_bar_exp_m"]), eps=PAPER_TIP["eps"])))

    # Markdown fragment
    rel = os.path.relpath
    md = [f"## Sweep `{sw.name}`", "",
          f"{len(results)} case(s) of {len(sw.cases)}; base scene `{sw.base.name}`; front "
          f"velocities by method \"{sw.analysis.get('method', 'arrival')}\" (Eq 24).", "",
          "### Table 1: mean front velocity and its standard deviation", "",
          (sd / "table1.md").read_text(encoding="utf-8").rstrip(), "",
          "### Table 2: specific discharge and normalised velocity", "",
          (sd / "table2.md").read_text(encoding="utf-8").rstrip(), ""]
    for cap, p in figs:
        if cap.startswith("front positions"):
            continue
        md += [f"![{cap}]({rel(p, out)})", "", f"*{cap}.*", ""]
    fronts = [(c, p) for c, p in figs if c.startswith("front positions")]
    if fronts:
        md += ["### Front positions per section", ""]
        md += [f"- [{c.split(', ', 1)[1]}]({rel(p, out)})" for c, p in fronts]
        md.append("")
    if tips_rows:
        n_used = sum(len(v[0]) for v in pts.values())
        md += [f"Fingertips: {len(tips_rows)} fingers in the last checkpoints, {n_used} with a "
               "neck used in Fig 8 (`fingertips.csv`).", ""]
    with atomic_write(out / "fracture_report.md", "w") as f:
        f.write("\n".join(md))
    print(f"report: {out / 'fracture_report.md'} ({len(figs)} figure(s))")
    return 0


if __name__ == "__main__":
    sys.exit(main())
