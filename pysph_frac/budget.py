"""What a wall-time budget buys: the settings (dx, N, c) of best expected accuracy.

``pysph-frac check SCENE --budget SECONDS`` (and ``run``) probes the scene
(:func:`pysph_frac.estimate.probe`: a step costs a + b n_f, with the steps from the
probe's time step), then costs each candidate setting by scaling that measurement:

- the fluid count n_f ∝ dx⁻³; the per-fluid part b ∝ N (pairs per particle), of which
  the wet walls' rows (their share measured in the probe) grow with the wetted area,
  ∝ dx⁻², not with the fluid's volume; the fixed part a (the inlet's builds, Python,
  the walls' binning) ∝ dx⁻² N^(1/3) (surfaces a constant number of support widths
  thick);
- the time step's limits: acoustic ∝ h / c, viscous ∝ h², acceleration ∝ h^(1/2),
  with h = N^(1/3) dx; the step is the smallest, as in the probe.

Its expected accuracy comes from the measured study (:mod:`pysph_frac.accuracy.
expected`): the resolution benchmark that stands for the scene (the flux between the
walls at b/dx, or the shear wave at the fluid's extent), scaled by the measured N
series, and the density error p/(ρ0 c²) of the pressures the scene holds.  A
candidate's accuracy is the larger of the two.  Strengths s_ff, s_sf are calibrated
only at some (dx, N) (the presets of :mod:`pysph_frac.calibration`); a candidate
without them says so (``pysph-frac calibrate`` finds them).  Nothing here runs the
candidates: it is a model, checked against the study's own timings in docs/accuracy.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .accuracy.expected import density_terms, presets_for, resolution_error

#: dx / (the scene's dx) of the candidates (a fracture's: `dx_candidates`)
DX_FACTORS = (2.0, 1.6, 1.25, 1.0, 0.8, 0.625, 0.5, 0.4)
#: c / (the scene's c)
C_FACTORS = (0.75, 1.0, 1.5, 2.0)
#: neighbour numbers N of the candidates (the smooth force keeps its N: it flows like a
#: liquid only with its long support, docs/liquid.md)
N_CHOICES = (30.0, 40.0, 60.0, 90.0)


@dataclass
class Option:
    """One candidate setting with its predicted cost and expected accuracy."""

    dx: float                 #: particle spacing [m]
    n_neigh: float            #: neighbour number N (h = N^(1/3) dx)
    c: float                  #: sound speed [m/s]
    wall_s: float             #: predicted wall time [s]
    steps: int
    benchmark: str            #: the study benchmark that stands for the scene
    res: float                #: its resolution (b/dx or L/dx)
    error: float | None       #: its expected signed relative error (None: not measured)
    density_error: float      #: the largest δρ/ρ0 of `density_terms`
    strengths: str            #: where s_ff, s_sf come from
    scene_setting: bool = False
    probed: bool = False      #: wall_s from a probe of this setting, not the scaling

    @property
    def accuracy(self) -> float:
        """The larger of |error| and the density error (inf where not measured)."""
        if self.error is None:
            return math.inf
        return max(abs(self.error), self.density_error)

    @property
    def calibrated(self) -> bool:
        return not self.strengths.startswith("needs")

    def row(self) -> str:
        err = "n/a" if self.error is None else f"{100 * self.error:+.1f}"
        return (f"{1e3 * self.dx:8.3g} {self.n_neigh:4.0f} {self.c:7.3g} {self.wall_s:9.3g}"
                f"{'*' if self.probed else ' '}"
                f"{self.res:6.3g} {err:>7} {100 * self.density_error:7.2g}  {self.strengths}")


HEADER = ("  dx [mm]    N c [m/s]  wall [s]     res   err %  dens %  strengths")


def dx_candidates(scene: Any) -> list[float]:
    """Spacings [m] from 2 × to 0.4 × the scene's (`DX_FACTORS`); for a fracture those
    that divide its aperture and width (b/dx an integer, as the fracture builder
    requires), from 2 × to 0.4 × likewise."""
    dx0 = scene.dx
    fr = getattr(scene, "fracture", None)
    if fr is None:
        return [dx0 * f for f in DX_FACTORS]
    spec = fr["spec"]
    out = []
    for n in range(1, 257):
        dx = spec.aperture / n
        if not 0.4 - 1e-9 <= dx / dx0 <= 2.0 + 1e-9:
            continue
        w = spec.width / dx
        if abs(w - round(w)) < 1e-6:
            out.append(dx0 if math.isclose(dx, dx0, rel_tol=1e-9) else dx)
    return out


def _dt_ratio(limits: dict[str, float], f: float, kn: float, kc: float) -> float:
    """dt(candidate) / dt(scene) from the probe's limits [s]: acoustic ∝ h/c, viscous
    ∝ h², acceleration ∝ h^(1/2), h ∝ f N^(1/3)."""
    finite = {k: v for k, v in limits.items() if math.isfinite(v) and v > 0}
    if not finite:
        return f
    kh = f * kn ** (1.0 / 3.0)
    scale = {"acoustic": kh / kc, "viscous": kh**2, "acceleration": math.sqrt(kh)}
    new = min(v * scale.get(k, kh) for k, v in finite.items())
    return new / min(finite.values())


def _strengths(scene: Any, dx: float, n: float, c: float, own: bool) -> str:
    cfg = scene.config
    force = cfg.get("force") or {}
    if force.get("model") in (None, "none"):
        return "no pairwise force"
    if own:
        return "the scene's"
    tension = cfg["eos"].get("tension")
    found = presets_for(force["model"], dx, n, tension,
                        (cfg.get("density") or {}).get("model", "summation"))
    for name, p in found:
        # the tension-free EOS: sigma hardly depends on c (docs/liquid.md); with the
        # EOS tension it does
        if tension == "none" or math.isclose(c, p["c"], rel_tol=1e-6):
            return f"calibration.{name}"
    return f"needs pysph-frac calibrate at dx = {dx:g} m, N = {n:g}"


def options(scene: Any, est: Any) -> list[Option]:
    """Every candidate (dx, N, c) around the scene's, costed from the probe `est`
    (:class:`pysph_frac.estimate.CostEstimate`)."""
    dx0, c0 = scene.dx, float(scene.config["eos"]["c"])
    n0 = (scene.h / scene.dx) ** 3
    force = (scene.config.get("force") or {}).get("model")
    ns = [n0] if force == "smooth" else sorted({n0, *N_CHOICES})
    fixed_dt = scene.config.get("integrator", {}).get("dt") is not None
    fixed = est.fixed_s if est.fixed_s is not None else 0.0
    per_fluid = ((est.step_s - fixed) / est.fluid_probe) if est.fluid_probe > 0 else 0.0
    # the wet walls' rows grow with the wetted area (∝ dx⁻²), the fluid's with its volume
    # (∝ dx⁻³): per fluid particle the walls' part scales as dx
    walls = sum(v for k, v in est.shares.items() if k.startswith("walls"))
    pairs = sum(v for k, v in est.shares.items()
                if k.startswith("pair loops") or k == "list builds")
    w = walls / (walls + pairs) if walls + pairs > 0 else 0.0
    base_terms = density_terms(scene, c0, est.v_max)
    base_dens = max(base_terms.values(), default=0.0)
    out = []
    for dx in dx_candidates(scene):
        f = dx / dx0
        for n in ns:
            kn = n / n0
            for kc in C_FACTORS:
                c = c0 * kc
                dens = max(density_terms(scene, c, est.v_max).values(), default=0.0)
                # a softer EOS only where the density error stays within 1 % (or the
                # scene's own)
                if kc < 1.0 and dens > max(0.01, base_dens):
                    continue
                r = 1.0 if fixed_dt else _dt_ratio(est.limits, f, kn, kc)
                steps = int(math.ceil(est.steps / r))
                step = (fixed * f**-2 * kn ** (1.0 / 3.0)
                        + per_fluid * kn * est.fluid_mean * f**-3 * (1.0 - w + w * f))
                bench, res, err = resolution_error(scene, dx, n)
                own = f == 1.0 and kn == 1.0 and kc == 1.0
                out.append(Option(dx, n, c, steps * step, steps, bench, res, err, dens,
                                  _strengths(scene, dx, n, c, own), own))
    # the model's own setting costs what the probe predicted (which also counts the probe's
    # steps as timed): scale every candidate by the same factor
    own = next(o for o in out if o.scene_setting)
    k = est.wall_s / own.wall_s if own.wall_s > 0 else 1.0
    for o in out:
        o.wall_s *= k
    return out


def pareto(opts: list[Option]) -> list[Option]:
    """The options no other one beats in both wall time and accuracy, cheapest first."""
    ok = sorted((o for o in opts if math.isfinite(o.accuracy)),
                key=lambda o: (o.wall_s, o.accuracy))
    front, best = [], math.inf
    for o in ok:
        if o.accuracy < best:
            front.append(o)
            best = o.accuracy
    return front


def candidate_scene(scene: Any, o: Option) -> Any:
    """The scene at option `o`'s dx, N and c, with the strengths of its preset (or, where
    none is calibrated, the scene's scaled as the mean field, s ∝ dx⁶ / h⁴: enough for
    timing it, not for its physics)."""
    over: dict[str, Any] = {"particles.dx": o.dx, "particles.mass": None,
                            "eos.c": o.c, "kernel.n_neighbours": o.n_neigh, "kernel.h": None}
    force = scene.config.get("force") or {}
    if force.get("model") not in (None, "none"):
        from . import calibration as cal

        if o.strengths.startswith("calibration."):
            p = getattr(cal, o.strengths.split(".", 1)[1])
            over["force.s_ff"], over["force.s_sf"] = p["s_ff"], p["s_sf"]
        else:
            k = (o.dx / scene.dx) ** 6 / ((o.dx / scene.dx) ** 4
                                          * (o.n_neigh / (scene.h / scene.dx) ** 3) ** (4 / 3))
            over["force.s_ff"] = force["s_ff"] * k
            over["force.s_sf"] = force["s_sf"] * k
    return scene.with_overrides(over)


def suggest(scene: Any, est: Any, budget_s: float, probe_fn: Any = None,
            max_probes: int = 4) -> tuple[Option | None, list[str]]:
    """(the best option within `budget_s` [s], the lines that explain it).

    With `probe_fn` (scene -> CostEstimate, e.g. :func:`pysph_frac.estimate.probe`),
    the scaled costs near the budget are replaced by probes of those settings: the
    best that fits and the next more accurate one of the Pareto front, going down the
    front while a probed option overruns (at most `max_probes` probes)."""
    opts = options(scene, est)
    own = next(o for o in opts if o.scene_setting)
    own.probed = True

    def best_fitting(cands: list[Option]) -> Option | None:
        fits = [o for o in cands if o.wall_s <= budget_s and math.isfinite(o.accuracy)]
        return min(fits, key=lambda o: (o.accuracy, o.wall_s), default=None)

    if probe_fn is not None:
        probes = 0
        while probes < max_probes:
            front = pareto(opts)
            best = best_fitting(opts)
            i = front.index(best) if best in front else -1
            todo = [o for o in (front[i:i + 2] if i >= 0 else front[:1]) if not o.probed]
            if not todo:
                break
            for o in todo[:max_probes - probes]:
                o.wall_s = probe_fn(candidate_scene(scene, o)).wall_s
                o.probed = True
                probes += 1
    best = best_fitting(opts)
    best_cal = best_fitting([o for o in opts if o.calibrated])

    def say(o: Option) -> str:
        err = ("error not measured at this resolution" if o.error is None
               else f"{'flux' if o.benchmark == 'poiseuille' else 'decay rate'} error "
               f"{100 * o.error:+.1f} % at {o.res:.3g} dx")
        how = "probed" if o.probed else "scaled from the probe"
        return (f"dx = {o.dx:g} m, N = {o.n_neigh:g}, c = {o.c:g} m/s: {o.wall_s:.0f} s "
                f"({how}), {err}, density error {100 * o.density_error:.2g} % "
                f"({o.strengths})")

    lines = [f"budget {budget_s:g} s on {est.threads} thread(s):",
             f"  the scene as it is: {say(own)}: "
             + ("fits" if own.wall_s <= budget_s else f"{own.wall_s / budget_s:.2g} x over")]
    if own.wall_s > budget_s and scene.t_end is not None:
        lines.append(f"  at its own settings the budget buys t = "
                     f"{scene.t_end * budget_s / own.wall_s:.3g} s of t_end = "
                     f"{scene.t_end:g} s")
    if best is None:
        cheapest = min(opts, key=lambda o: o.wall_s)
        lines.append(f"  no candidate fits: the cheapest, {say(cheapest)}")
    else:
        lines.append(f"  best expected accuracy within the budget: {say(best)}")
        if best_cal is not None and best_cal is not best:
            lines.append(f"  best with calibrated strengths: {say(best_cal)}")
    lines.append("  the error against the time (Pareto front of the candidates; * probed):")
    lines.append(HEADER)
    lines += ["  " + o.row() for o in pareto(opts)]
    return best, lines
