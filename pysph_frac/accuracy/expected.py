"""The accuracy a scene can expect at its resolution, from the study's measurements.

``measured.json`` holds the full tier's resolution series of `pysph-frac accuracy`
(the error of each benchmark against its resolution, at the base settings; the run is
described in docs/accuracy.md).  ``pysph-frac check`` interpolates it (linearly in
log-log, inside the measured range only) at the scene's own resolution.
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources
from typing import Any

import numpy as np


@cache
def measured() -> dict[str, Any]:
    """The stored series: benchmark -> {"res": [...], "error": [...], ...}."""
    text = resources.files(__package__).joinpath("measured.json").read_text("utf-8")
    return json.loads(text)


def interpolate(benchmark: str, res: float) -> float | None:
    """The signed relative error at resolution `res`, interpolated in log-log between
    the measured points of the same sign; None outside the measured range."""
    s = measured()[benchmark]
    r = np.asarray(s["res"], float)
    e = np.asarray(s["error"], float)
    if not (r.min() <= res <= r.max()):
        return None
    k = int(np.searchsorted(r, res))
    if r[k] == res:
        return float(e[k])
    r0, r1, e0, e1 = r[k - 1], r[k], e[k - 1], e[k]
    if e0 * e1 <= 0:      # a sign change: linear
        return float(e0 + (e1 - e0) * (res - r0) / (r1 - r0))
    w = math.log(res / r0) / math.log(r1 / r0)
    return float(math.copysign(math.exp((1 - w) * math.log(abs(e0))
                                         + w * math.log(abs(e1))), e0))


#: the calibrated fluid presets of :mod:`pysph_frac.calibration`, by name
PRESET_NAMES = ("WATER_GLASS", "WATER_GLASS_COARSE", "WATER_GLASS_COARSE_CONTINUITY",
                "WATER_GLASS_PAPER", "WATER_GLASS_PAPER_COARSE")


def _close(a: Any, b: Any, rtol: float = 1e-6) -> bool:
    return isinstance(a, (int, float)) and math.isclose(float(a), float(b), rel_tol=rtol)


def presets_for(force_model: str, dx: float, n_neigh: float, tension: str,
                density: str = "summation") -> list[tuple[str, dict[str, Any]]]:
    """The calibration presets of a force shape at spacing `dx` [m] with `n_neigh`
    neighbours, the EOS `tension` and the `density` model (any sound speed)."""
    from .. import calibration as cal

    out = []
    for name in PRESET_NAMES:
        p = getattr(cal, name)
        if (force_model == p["force"] and _close(dx, p["dx"])
                and _close(n_neigh, p["n_neighbours"], 1e-4) and tension == p["tension"]
                and density == p.get("density", "summation")):
            out.append((name, p))
    return out


def calibrated_preset(scene: Any) -> tuple[str, dict[str, Any]] | None:
    """(name, preset) of the calibration preset whose force shape, strengths s_ff and
    s_sf, dx, neighbour number, EOS tension and density model the scene uses; None if
    none does (the sound speed may differ: the preset's σ and θ are then its own)."""
    cfg = scene.config
    force = cfg.get("force") or {}
    if force.get("model") in (None, "none"):
        return None
    for name, p in presets_for(force["model"], scene.dx, (scene.h / scene.dx) ** 3,
                               cfg["eos"].get("tension"),
                               (cfg.get("density") or {}).get("model", "summation")):
        # without solids s_sf does not act (and θ does not apply)
        if _close(force.get("s_ff"), p["s_ff"]) and (
                scene.n_solid == 0 or _close(force.get("s_sf"), p["s_sf"])):
            return name, p
    return None


def fluid_lines(scene: Any) -> list[str]:
    """σ and θ of the scene's pairwise force with their measured uncertainty, where a
    calibration preset holds them; otherwise the mean field, marked as no measurement."""
    force = scene.config.get("force") or {}
    if force.get("model") in (None, "none"):
        return []
    found = calibrated_preset(scene)
    if found is not None:
        name, p = found
        c = scene.config["eos"]["c"]
        at_c = "" if _close(c, p["c"]) else (
            f"; calibrated at c = {p['c']:g} m/s, the scene's c = {c:g} m/s")
        theta = ("" if scene.n_solid == 0 else
                 f", theta = {p['theta']:.1f} +- {p['theta_err']:.1f} deg")
        return [f"expected accuracy: sigma = {p['sigma']:.4g} +- {p['sigma_err']:.1g} N/m"
                f"{theta} (the calibrated strengths calibration.{name}{at_c}; "
                "docs/calibration.md)"]
    from .. import calibration as cal

    try:
        res = cal.Resolution(dx=scene.dx, n_neighbours=(scene.h / scene.dx) ** 3,
                             force_model=force["model"])
        sigma = cal.mean_field_sigma(float(force["s_ff"]), res)
    except Exception:     # a plugin shape without the mean-field coefficients
        return [f"expected accuracy: sigma and theta of force.model = {force['model']!r} "
                "with these strengths are not calibrated (pysph-frac calibrate measures "
                "them)"]
    return [f"expected accuracy: sigma and theta not calibrated for these strengths at "
            f"dx = {scene.dx:g} m (the mean field gives sigma = {sigma:.3g} N/m; at the "
            "calibrated presets' strengths it was within 10 % of the films' sigma; "
            "pysph-frac calibrate measures them)"]


def _bounds_and_gravity(scene: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The domain's lo and hi [m] and the gravity vector [m/s²], as the Simulation gets them."""
    fr = getattr(scene, "fracture", None)
    if fr is not None:
        d = fr["domain"]
        return np.asarray(d.lo, float), np.asarray(d.hi, float), np.asarray(fr["gravity"], float)
    d = scene.config["domain"]
    return (np.asarray(d["lo"], float), np.asarray(d["hi"], float),
            np.asarray(scene.config["gravity"]["g"], float))


def _height(scene: Any) -> tuple[float, float]:
    """(|g| [m/s²], the domain's height along gravity [m]); (0, 0) without gravity."""
    lo, hi, g = _bounds_and_gravity(scene)
    gn = float(np.linalg.norm(g))
    return (gn, float(abs(np.dot(hi - lo, g / gn)))) if gn > 0 else (0.0, 0.0)


def fluid_extent(scene: Any) -> float:
    """The smallest side [m] of the fluid blocks' bounding box (0 without fluid)."""
    xs = [b.positions for b in scene.blocks if b.kind == "fluid" and len(b.positions)]
    if not xs:
        return 0.0
    x = np.concatenate(xs)
    return float(np.min(x.max(axis=0) - x.min(axis=0)) + scene.dx)


def flow_speed_for(density_error: float, c: float) -> float:
    """The speed [m/s] whose dynamic pressure ρ v²/2 compresses a Tait fluid of sound
    speed `c` [m/s] by `density_error` (δρ/ρ0 ≈ p / (ρ0 c²) = Ma²/2)."""
    return c * math.sqrt(2.0 * density_error)


def density_terms(scene: Any, c: float | None = None, v: float | None = None
                  ) -> dict[str, float]:
    """The relative compressions δρ/ρ0 ≈ p / (ρ0 c²) of a Tait fluid of sound speed `c`
    [m/s] (default the scene's) under the pressures the scene can hold: ``hydrostatic``
    (ρ0 g H over the domain's height along gravity, an upper bound), ``capillary`` (σ/r
    of a meniscus across the aperture, r = b/2, or 2σ/R of a drop of the fluid's
    half-extent; only with calibrated strengths) and, given a speed `v` [m/s], ``flow``
    (ρ0 v²/2, i.e. Ma²/2)."""
    cfg = scene.config
    c = float(cfg["eos"]["c"]) if c is None else float(c)
    rho0 = float(cfg["eos"]["rho0"])
    out: dict[str, float] = {}
    gn, height = _height(scene)
    if gn > 0:
        out["hydrostatic"] = gn * height / c**2
    found = calibrated_preset(scene)
    fr = getattr(scene, "fracture", None)
    if found is not None:
        sigma = found[1]["sigma"]
        if fr is not None:
            out["capillary"] = sigma / (0.5 * fr["spec"].aperture) / (rho0 * c**2)
        elif fluid_extent(scene) > 0:
            out["capillary"] = 2.0 * sigma / (0.5 * fluid_extent(scene)) / (rho0 * c**2)
    if v is not None:
        out["flow"] = 0.5 * (v / c) ** 2
    return out


def density_lines(scene: Any, probe: Any = None) -> list[str]:
    """The density error the weakly compressible EOS implies (`density_terms`), with the
    speed at which the flow's part reaches 1 % and the probe's measured maxima."""
    c = float(scene.config["eos"]["c"])
    terms = density_terms(scene)
    parts = []
    if "hydrostatic" in terms:
        height = _height(scene)[1]
        parts.append(f"hydrostatic at most g H / c^2 = {100 * terms['hydrostatic']:.2g} % "
                     f"(H = {100 * height:.3g} cm)")
    if "capillary" in terms:
        label = "2 sigma/b" if getattr(scene, "fracture", None) is not None else "2 sigma/R"
        parts.append(f"capillary {label} {100 * terms['capillary']:.2g} %")
    parts.append(f"the flow's (v/c)^2/2: 1 % at v = {flow_speed_for(0.01, c):.2g} m/s")
    out = [f"expected density error |rho/rho0 - 1| ~ p/(rho0 c^2) at c = {c:g} m/s: "
           + "; ".join(parts)]
    if probe is not None and getattr(probe, "v_max", None) is not None:
        out.append(f"  in the probe: v_max = {probe.v_max:.3g} m/s (Mach {probe.v_max / c:.3g}),"
                   f" max(rho/rho0 - 1) = {probe.compression_max:.3g}")
    return out


def resolution_error(scene: Any, dx: float | None = None, n_neigh: float | None = None
                     ) -> tuple[str, float, float | None]:
    """(benchmark, resolution, expected error) that stands for the scene's accuracy at
    particle spacing `dx` [m] and `n_neigh` neighbours (default the scene's): the flux
    between the walls at b/dx for a fracture, else the shear wave's decay rate at the
    fluid's smallest extent L/dx."""
    dx = scene.dx if dx is None else dx
    n_neigh = (scene.h / scene.dx) ** 3 if n_neigh is None else n_neigh
    fr = getattr(scene, "fracture", None)
    length = fluid_extent(scene)
    force = (scene.config.get("force") or {}).get("model")
    if fr is not None:
        bench, r = "poiseuille", fr["spec"].aperture / dx
    elif (force == "smooth" and scene.n_solid == 0 and "laplace" in measured()
          and length > 0):
        # a free drop of the liquid settings: Laplace's law at its volume-equivalent
        # radius (in units of the candidate's dx)
        radius = (3.0 * scene.n_fluid / (4.0 * math.pi)) ** (1.0 / 3.0) * scene.dx
        bench, r = "laplace", radius / dx
    else:
        bench, r = "shear_wave", (length / dx if length else 0.0)
    return bench, r, error_at(bench, r, n_neigh)


def n_factor(benchmark: str, n_neigh: float) -> float | None:
    """The error at `n_neigh` neighbours over the error at the resolution series' N (40),
    from the N series measured at one resolution; None outside its range or where the
    error changes sign within it."""
    s = measured()[benchmark]
    ns = s.get("n_neigh")
    if ns is None:
        return None
    n, e = np.asarray(ns["n"], float), np.asarray(ns["error"], float)
    if not (n.min() <= n_neigh <= n.max()) or np.any(e * e[0] <= 0):
        return None
    base = float(np.interp(BASE_N, n, e))
    return float(np.interp(n_neigh, n, e)) / base


#: the neighbour number of the measured resolution series
BASE_N = 40.0


def error_at(benchmark: str, res: float, n_neigh: float) -> float | None:
    """The signed relative error at resolution `res` and `n_neigh` neighbours: the
    resolution series (measured at N = 40) times `n_factor`; None outside the data."""
    e = interpolate(benchmark, res)
    if e is None:
        return None
    if math.isclose(n_neigh, measured()[benchmark].get("base_n", BASE_N), rel_tol=1e-3):
        return e
    k = n_factor(benchmark, n_neigh)
    return None if k is None else e * k


def expected_lines(scene: Any, probe: Any = None) -> list[str]:
    """What `check` prints about the accuracy of a scene at its resolution (and, with
    the estimate's `probe`, the speeds and compression it measured)."""
    out = []
    fr = getattr(scene, "fracture", None)
    if fr is not None:
        b_dx = fr["spec"].aperture / scene.dx
        n_neigh = (scene.h / scene.dx) ** 3
        e = error_at("poiseuille", b_dx, n_neigh)
        s = measured()["poiseuille"]
        rng = s["res"]
        if e is None:
            out.append(f"expected accuracy: the aperture is {b_dx:.3g} dx at N = "
                       f"{n_neigh:.3g}, outside the measured flux error (b/dx = "
                       f"{rng[0]}-{rng[-1]} at N = {BASE_N:g}, N = "
                       f"{s['n_neigh']['n'][0]:g}-{s['n_neigh']['n'][-1]:g})")
        else:
            scaled = ("" if math.isclose(n_neigh, BASE_N, rel_tol=1e-3) else
                      f", scaled by the N series measured at b/dx = "
                      f"{s['n_neigh']['at_res']}: x {n_factor('poiseuille', n_neigh):.2f}")
            out.append(f"expected accuracy: flux between the walls {100 * e:+.1f} % at "
                       f"b/dx = {b_dx:.3g}, N = {n_neigh:.3g} (Poiseuille, measured at "
                       f"b/dx = {', '.join(str(v) for v in rng)} with N = {BASE_N:g}"
                       f"{scaled}; docs/accuracy.md)")
    else:
        bench, r, e = resolution_error(scene)
        s = measured()[bench]
        what = {"laplace": f"Laplace's sigma p R/2 of a drop of R0 = {r:.3g} dx against "
                           "the films' sigma",
                "shear_wave": f"viscous decay rate at the fluid's extent L = {r:.3g} dx"}[bench]
        got = "outside the measured range" if e is None else f"{100 * e:+.1f} %"
        n_neigh, base = (scene.h / scene.dx) ** 3, s.get("base_n", BASE_N)
        scaled = ("" if math.isclose(n_neigh, base, rel_tol=1e-3) else
                  f", scaled to N = {n_neigh:.3g} by the N series")
        out.append(f"expected accuracy: {what}: {got} (measured at "
                   f"{', '.join(str(v) for v in s['res'])} dx with N = {base:g}{scaled}; "
                   "docs/accuracy.md)")
    out += fluid_lines(scene)
    out += density_lines(scene, probe)
    return out
