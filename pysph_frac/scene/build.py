"""The scene itself: resolve a validated configuration into a :class:`Scene` and build it.

Loading is one pass, :func:`_resolve`: plugins first (they register components), then
every section against :mod:`.schema` with the checks of :mod:`.validate`, collecting
every problem; only a scene without problems becomes a :class:`Scene`, else one
:class:`~.schema.SceneError` lists them all.  A ``[fracture]`` section replaces
``[domain]``, ``[gravity]`` and the walls' blocks by the fracture builder's.

The :class:`Scene` holds the resolved configuration (every default filled in), which
:meth:`Scene.resolved_toml` writes out and which loads back to the same scene; building
(:meth:`Scene.build`) adds the reporters in a fixed order, since a checkpoint restores
their state by position.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..domain import Domain
from ..estimate import CostReporter
from ..health import HealthMonitor
from ..io.atomic import atomic_write
from ..params import ParameterError, suggest
from ..particles import FLUID, SOLID, ParticleSet
from ..registry import load_plugins
from ..reporters import (
    CheckpointReporter,
    FrontTracker,
    ProgressReporter,
    SummaryReporter,
    VTKReporter,
)
from ..simulation import Simulation
from .schema import (
    _ANALYSIS,
    _COMPONENTS,
    _FRACTURE,
    _INJECTION,
    _PLAIN,
    _RUN,
    _SETTINGS,
    RESOLVED_NAME,
    SECTIONS,
    SMOOTH_FORCE_N,
    SceneError,
)
from .toml_out import dumps_toml
from .validate import (
    _Block,
    _block,
    _check_domain,
    _check_overlap,
    _check_total_size,
    _component,
    _table,
    _validate,
)

if TYPE_CHECKING:  # pragma: no cover
    from importlib.resources.abc import Traversable

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# one logger for the whole package, under the name logging set-ups already use
log = logging.getLogger("pysph_frac.scene")

# -- the scene ---------------------------------------------------------------------------------
@dataclass
class Scene:
    """A validated, resolved scene.

    ``config`` is the full resolved configuration (every default filled in);
    ``raw`` the dict as parsed; ``text`` the file's text ("" for a dict).
    """

    source: str
    raw: dict[str, Any]
    text: str
    config: dict[str, Any]
    classes: dict[str, type | None]
    blocks: list[_Block] = field(repr=False)
    fracture: dict[str, Any] | None = field(default=None, repr=False)

    # -- resolved quantities ------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.config["run"]["name"]

    @property
    def dx(self) -> float:
        return self.config["particles"]["dx"]

    @property
    def h(self) -> float:
        return self.config["kernel"]["h"]

    @property
    def out_dir(self) -> Path:
        return Path(self.config["output"]["dir"])

    @property
    def t_end(self) -> float | None:
        return self.config["run"].get("t_end")

    @property
    def steps(self) -> int | None:
        return self.config["run"].get("steps")

    @property
    def n_fluid(self) -> int:
        return sum(len(b.positions) for b in self.blocks if b.kind == "fluid")

    def estimated_steps(self) -> float | None:
        """Steps the run will take, from the scene alone (nothing built): run.steps, or
        t_end over the fixed dt or the adaptive acoustic and viscous limits at the
        initial speeds (the acceleration limit is unknown before a build, so this is a
        lower bound).  None for an integrator without these parameters."""
        integ = self.component("integrator")
        if not hasattr(integ, "limit_values"):
            return None
        speeds = [math.sqrt(sum(u * u for u in b.values.get("velocity", (0.0,) * 3)))
                  for b in self.blocks if b.kind == "fluid"]
        if self.fracture is not None and "inlet" in self.fracture:
            speeds.append(self.fracture["inlet"].q_cells)
        eos = self.config["eos"]
        lim = integ.limit_values(self.h, eos["c"], eos["rho0"], self.config["viscosity"]["mu"],
                                 max(speeds, default=0.0), 0.0)
        dt = integ.step_for(lim)
        n = math.inf if self.t_end is None else self.t_end / dt
        return float(n if self.steps is None else min(n, self.steps))

    @property
    def n_solid(self) -> int:
        return sum(len(b.positions) for b in self.blocks if b.kind == "solid")

    def stability_lines(self) -> list[str]:
        """K_s, Q_crit and the expected front regime of a fracture scene (Eqs 22-23), one
        line each; empty for other scenes.  Printed by ``check`` and logged before a run."""
        if self.fracture is None:
            return []
        hy = self.fracture["hydraulics"]
        lines = [f"fracture: K_s = {hy['K_s']:.4g} m/s, Q_crit = K_s cos(phi) b d = "
                 f"{hy['Q_crit']:.4g} m^3/s"]
        if "injection" in self.config:
            Q = self.config["injection"]["Q"]
            lines.append(f"injection: Q = {Q:.4g} m^3/s: "
                         f"{'stable (Q > Q_crit)' if Q > hy['Q_crit'] else 'unstable (Q < Q_crit)'}"
                         " front expected (Eq 22)")
        return lines

    def block_counts(self) -> list[tuple[str, str, int]]:
        """(path, shape, particle count) of every block."""
        return [(b.path, b.values["shape"], len(b.positions)) for b in self.blocks]

    def resolved_toml(self) -> str:
        """The full resolved configuration as TOML (loadable; it resolves to itself)."""
        head = f"# resolved scene {self.name!r} (from {self.source})\n"
        return head + dumps_toml(self.config)

    def with_overrides(self, overrides: Mapping[str, Any]) -> Scene:
        """A new, re-validated scene with dotted keys (``"run.t_end"``) set; None: unset."""
        raw = copy.deepcopy(self.raw)
        for dotted, value in overrides.items():
            section, key = dotted.split(".", 1)
            table = raw.setdefault(section, {})
            if not isinstance(table, dict):
                continue  # validation reports the bad section
            if value is None:
                table.pop(key, None)
            else:
                table[key] = value
        return _resolve(raw, self.source, self.text)

    # -- building --------------------------------------------------------------------------------
    def component(self, section: str) -> Any:
        """A fresh instance of a component section's class (None for force 'none')."""
        cls = self.classes[section]
        if cls is None:
            return None
        params = {k: v for k, v in self.config[section].items() if k != "model"}
        return cls(**params)

    def particles(self) -> ParticleSet:
        """Fluid blocks first, then solid blocks, in file order."""
        ps = ParticleSet(0)
        m = self.config["particles"]["mass"]
        rho0 = self.config["eos"].get("rho0", 0.0)
        for kind in ("fluid", "solid"):
            for b in self.blocks:
                if b.kind == kind:
                    ps.add(b.positions, m, FLUID if kind == "fluid" else SOLID,
                           np.asarray(b.values["velocity"], dtype=float), rho0)
        return ps

    def make_simulation(self, threads: int | None = None) -> Simulation:
        """The Simulation alone (no reporters, nothing written)."""
        c = self.config
        fr = self.fracture
        if fr is not None:
            domain, gravity = fr["domain"], fr["gravity"]
        else:
            dom = c["domain"]
            domain = Domain(dom["lo"], dom["hi"], dom["periodic"])
            gravity = c["gravity"]["g"]
        n_threads = c["run"]["threads"] if threads is None else threads
        outside = None
        if fr is not None:
            from ..fracture import beyond_walls

            outside = beyond_walls(fr["spec"], fr["field"], fr["z_top"],
                                   c["health"]["wall_depth"] * self.h)
        sim = Simulation(
            self.particles(),
            domain,
            self.component("kernel"),
            self.component("eos"),
            mu=c["viscosity"]["mu"],
            density=c["density"]["model"],
            density_diffusion=c["density"]["diffusion"],
            density_diffusion_form=c["density"]["diffusion_form"],
            density_diffusion_near_surface=c["density"]["diffusion_near_surface"],
            density_integration=c["density"]["integration"],
            force=self.component("force"),
            gravity=gravity,
            wall=self.component("wall"),
            integrator=self.component("integrator"),
            n_threads=n_threads,
            dx=self.dx,
            health=HealthMonitor(outside=outside, **c["health"]),
        )
        if fr is not None and "inlet" in fr:
            # fresh copies: a Scene may build several simulations
            inlet, outlet = copy.deepcopy(fr["inlet"]), copy.deepcopy(fr["outlet"])
            sim.sources.extend([inlet, outlet])
        return sim

    def build(self, out_dir: str | Path | None = None, threads: int | None = None, *,
              progress: bool = True) -> tuple[Simulation, list[Any]]:
        """Simulation plus its reporters (already added to it, in a fixed order).

        Writes ``scene_resolved.toml`` into the output folder.  Reporter order:
        VTKReporter (if vtu_every > 0), CheckpointReporter, SummaryReporter,
        ProgressReporter (if `progress`).  A checkpoint restores reporter state by
        position, so a resumed run must be built with the same scene and `progress`.
        """
        if out_dir is not None or threads is not None:
            over = {"output.dir": None if out_dir is None else str(out_dir),
                    "run.threads": threads}
            return self.with_overrides({k: v for k, v in over.items() if v is not None}) \
                .build(progress=progress)
        out = self.out_dir
        sim = self.make_simulation()
        for line in self.stability_lines():
            log.info("%s", line)
        o = self.config["output"]
        text = self.resolved_toml()
        reps: list[Any] = []
        if o["vtu_every"] > 0:
            reps.append(VTKReporter(out, every_time=o["vtu_every"],
                                    compression=None if o["compression"] == "none"
                                    else o["compression"]))
        ck = CheckpointReporter(out, every_time=o["checkpoint_every"] or None,
                                keep=o["keep_checkpoints"], scene_toml=text)
        reps.append(ck)
        # the wall-time estimate from the run's first steps (before the summary, whose
        # finish writes it beside the actual time)
        reps.append(CostReporter(self.t_end, self.steps, self.fracture))
        reps.append(SummaryReporter(out, extra={"scene_name": self.name,
                                                "scene_source": self.source}))
        if self.fracture is not None and "analysis" in self.config:
            an, spec = self.config["analysis"], self.fracture["spec"]
            reps.append(FrontTracker(out, every_time=an["front_every"],
                                     n_sections=an["n_sections"], width_axis=0, flow_axis=2,
                                     x0=0.0, width=spec.width, z_inlet=0.0, flow_sign=-1,
                                     min_neighbours=an["front_min_neighbours"],
                                     radius=sim.h, max_depth=spec.length))
            if an["compressibility_every"] > 0:
                from ..liquid import CompressibilityMonitor

                reps.append(CompressibilityMonitor(out, every_time=an["compressibility_every"],
                                                   startup=an["startup"]))
        if progress:
            reps.append(ProgressReporter(log_every_s=self.config["run"]["log_every"]))
        for r in reps:
            sim.add_reporter(r)
        out.mkdir(parents=True, exist_ok=True)
        with atomic_write(out / RESOLVED_NAME) as f:
            f.write(text)
        return sim, reps

    def run_kwargs(self, sim: Simulation) -> dict[str, Any]:
        """``sim.run`` arguments: t_end and the steps still to do (steps is a total)."""
        steps = self.steps
        return {"t_end": self.t_end,
                "n_steps": None if steps is None else max(0, steps - sim.step)}


# -- loading -----------------------------------------------------------------------------------
def default_scene_path() -> Traversable:
    """The packaged default scene (an importlib.resources Traversable)."""
    from importlib.resources import files

    return files("pysph_frac.scenes").joinpath("default.toml")


def load_default_scene() -> Scene:
    """The built-in default scene (a small fracture infiltration)."""
    res = default_scene_path()
    return loads_scene(res.read_text(encoding="utf-8"), "pysph_frac/scenes/default.toml")


def load_scene(path: str | Path) -> Scene:
    """Read, validate and resolve a TOML scene; raise SceneError listing every problem."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(source, [f"cannot read scene file: {exc}"]) from None
    return loads_scene(text, source)


def loads_scene(text: str, source: str = "<string>") -> Scene:
    """Validate and resolve TOML text; `source` names it in messages."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(source, [f"TOML syntax error: {exc}"]) from None
    return _resolve(raw, source, text)


def scene_from_dict(d: Mapping[str, Any], source: str = "<dict>") -> Scene:
    """Validate and resolve a scene given as a dict (as tomllib would return it)."""
    return _resolve(copy.deepcopy(dict(d)), source, "")


# -- resolving ---------------------------------------------------------------------------------
def _apply_fluid_settings(raw: dict[str, Any], errors: list[str]) -> None:
    """[settings] fluid = "liquid" or "paper": the calibrated preset of the scene's dx
    fills the fluid-model keys the scene leaves unset; the section is then removed."""
    table = raw.pop("settings", None)
    if table is None:
        return
    if not isinstance(table, dict):
        errors.append("settings: must be a table ([settings])")
        return
    fluid = _validate(_SETTINGS, table, "settings", errors).get("fluid", "custom")
    if fluid == "custom":
        return
    from .. import calibration as cal

    presets = {"liquid": (cal.WATER_GLASS, cal.WATER_GLASS_COARSE),
               "paper": (cal.WATER_GLASS_PAPER, cal.WATER_GLASS_PAPER_COARSE)}[fluid]
    parts = raw.get("particles")
    dx = parts.get("dx") if isinstance(parts, dict) else None
    preset = next((p for p in presets if isinstance(dx, (int, float))
                   and math.isclose(float(dx), p["dx"], rel_tol=1e-9)), None)
    if preset is None:
        errors.append(f"settings.fluid = {fluid!r}: calibrated at particles.dx = "
                      + " and ".join(f"{p['dx']:g}" for p in presets) + f" m, got "
                      f"particles.dx = {dx!r}; use one of those, or set settings.fluid = "
                      "'custom' and give [force], [kernel] and [eos] yourself "
                      "(pysph-frac calibrate finds the strengths)")
        return
    fill = {("force", "model"): preset["force"], ("force", "s_ff"): preset["s_ff"],
            ("force", "s_sf"): preset["s_sf"], ("eos", "c"): preset["c"],
            ("eos", "tension"): preset["tension"]}
    kern = raw.get("kernel")
    if not (isinstance(kern, dict) and "h" in kern):
        fill[("kernel", "n_neighbours")] = preset["n_neighbours"]
    for (section, key), value in fill.items():
        tab = raw.setdefault(section, {})
        if isinstance(tab, dict):
            tab.setdefault(key, value)


def _smooth_force_support(raw: dict[str, Any]) -> None:
    """The smooth pair force flows like a liquid only with a long support: a scene that
    declares it and sets neither kernel.h nor kernel.n_neighbours gets N = 90."""
    force = raw.get("force")
    if not (isinstance(force, dict) and force.get("model") == "smooth"):
        return
    kern = raw.setdefault("kernel", {})
    if isinstance(kern, dict) and "h" not in kern and "n_neighbours" not in kern:
        kern["n_neighbours"] = SMOOTH_FORCE_N


def _resolve(raw: dict[str, Any], source: str, text: str) -> Scene:
    """Validate `raw` completely and resolve it; one SceneError lists every problem."""
    errors: list[str] = []
    run_raw = raw.get("run")
    if isinstance(run_raw, dict) and "plugins" in run_raw:
        try:
            mods = next(p for p in _RUN if p.name == "plugins").coerce(run_raw["plugins"],
                                                                      "run.plugins")
            load_plugins(mods)
        except ParameterError as exc:
            raise SceneError(source, [str(exc)]) from None
    for key in raw:
        if key not in SECTIONS:
            errors.append(f"{key}: unknown section{suggest(key, SECTIONS)}; allowed sections: "
                          + ", ".join(SECTIONS))
    _apply_fluid_settings(raw, errors)
    _smooth_force_support(raw)
    cfg: dict[str, Any] = {}
    has_frac = "fracture" in raw
    for name, params in _PLAIN.items():
        if has_frac and name in ("domain", "gravity"):
            if name in raw:
                errors.append(f"{name}: derived from [fracture]; remove [{name}] (set "
                              "fracture.g and fracture.inclination instead)" if name == "gravity"
                              else f"{name}: derived from [fracture]; remove [{name}]")
            continue
        cfg[name] = _validate(params, _table(raw, name, errors), name, errors)
    for name, params in (("fracture", _FRACTURE), ("injection", _INJECTION),
                         ("analysis", _ANALYSIS)):
        if name in raw:
            cfg[name] = _validate(params, _table(raw, name, errors), name, errors)
    if ("injection" in raw or "analysis" in raw) and not has_frac:
        errors.append("injection: needs a [fracture] section (inlet and front analysis are "
                      "defined on fracture scenes)")

    run, out, part = cfg["run"], cfg["output"], cfg["particles"]
    dom = cfg.get("domain", {})
    given = raw.get("run", {}) if isinstance(raw.get("run"), dict) else {}
    if "t_end" not in given and "steps" not in given:
        errors.append("run.t_end: missing value; give [run] t_end (s, in (0, inf)) and/or "
                      "steps (int >= 1)")
    if run.get("threads") == 0:
        errors.append("run.threads: must be -1 (all cores) or >= 1, got 0")
    if out.get("dir") is None:
        out["dir"] = f"runs/{run.get('name', 'run')}"
    if out.get("vtu_every", 0.0) is None:
        out["vtu_every"] = run["t_end"] / 50.0 if run.get("t_end") is not None else 0.0
    dom_ok = not has_frac and all(k in dom for k in ("lo", "hi", "periodic"))
    if dom_ok:
        bad = [a for a in range(3) if not dom["hi"][a] > dom["lo"][a]]
        for a in bad:
            errors.append(f"domain.hi: must be > domain.lo on every axis (axis {'xyz'[a]}: "
                          f"hi = {dom['hi'][a]:g} m, lo = {dom['lo'][a]:g} m)")
        dom_ok = not bad
    dx = part.get("dx")

    classes: dict[str, type | None] = {}
    for section in _COMPONENTS:
        cls, values = _component(raw, section, dx, errors)
        classes[section] = cls
        cfg[section] = values
    h = cfg["kernel"].get("h")

    rho0 = cfg["eos"].get("rho0")
    if part.get("mass") is None:
        if dx is not None and isinstance(rho0, float):
            part["mass"] = rho0 * dx**3
        elif dx is not None and cfg["eos"]:  # (an invalid eos is reported already)
            errors.append("particles.mass: missing value (particle mass in kg; the default "
                          "rho0 dx^3 needs an eos with rho0)")

    # the whole scene's size, against the memory, before any block is built
    if dx is not None and h is not None and not errors:
        _check_total_size(raw, cfg, dx, h, errors)
        if errors:       # too large: allocate nothing
            raise SceneError(source, errors)

    # blocks
    blocks: list[_Block] = []
    for kind in ("fluid", "solid"):
        cfg[kind] = []
        lst = raw.get(kind, [])
        if isinstance(lst, dict):
            errors.append(f"{kind}: expected an array of tables (write [[{kind}]] for each "
                          "block), got a single table")
            continue
        if not isinstance(lst, list) or not all(isinstance(b, dict) for b in lst):
            errors.append(f"{kind}: expected an array of tables [[{kind}]], got {lst!r}")
            continue
        if kind == "fluid" and not lst and "injection" not in raw:
            errors.append("fluid: missing; at least one [[fluid]] block (or an [injection]) "
                          "is required")
        for i, tbl in enumerate(lst):
            blk = _block(kind, i, tbl, dx, errors)
            if blk is not None:
                blocks.append(blk)
            cfg[kind].append(blk.values if blk is not None else {})
    if not cfg["solid"]:
        del cfg["solid"]

    frac = None
    if has_frac and dx is not None and h is not None and not errors:
        frac = _fracture(cfg, dx, h, errors)
        if frac is not None:
            blocks.extend(frac.pop("blocks"))
            cfg["domain"] = frac["domain"].to_dict()
            cfg["gravity"] = {"g": tuple(frac["gravity"].tolist())}
    if dom_ok and h is not None:
        _check_domain(dom, h, blocks, errors)
    if dx is not None and len(blocks) > 1:
        _check_overlap(blocks, dx, errors)

    if errors:
        raise SceneError(source, errors)
    ordered = {k: cfg[k] for k in SECTIONS if k in cfg}
    if has_frac:  # derived: not part of the resolved (loadable) configuration
        ordered.pop("domain", None)
        ordered.pop("gravity", None)
    sc = Scene(source, raw, text, ordered, classes, blocks)
    sc.fracture = frac
    return sc


def _fracture(cfg: dict[str, Any], dx: float, h: float, errors: list[str]
              ) -> dict[str, Any] | None:
    """Walls, inlet piston, domain and gravity of a [fracture] scene."""
    from ..fracture import FractureSpec, build_fracture, hydraulics, make_inlet_outlet

    spec = FractureSpec(**cfg["fracture"])
    if spec.roughness == "self_affine" and spec.rough_D == 0.0:
        errors.append("fracture.rough_D: must be > 0 m for roughness = 'self_affine'")
        return None
    inj = cfg.get("injection")
    outlet_slack = outlet_buffer = 0.0
    if inj is not None:
        outlet_slack = h if inj["outlet_slack"] is None else inj["outlet_slack"]
        outlet_buffer = h if inj["outlet_buffer"] is None else inj["outlet_buffer"]
    # walls through the outlet buffer and its slack: fluid waiting for removal still
    # flows between walls (a lower wall edge above it holds a pendant drop that piles up)
    if spec.tail is None:
        spec = dataclasses.replace(spec, tail=outlet_buffer + outlet_slack)
    cfg["fracture"]["tail"] = spec.tail     # resolved: a stored scene states what was built
    if spec.overhang is None and inj is not None and cfg["density"]["model"] == "continuity":
        # (not written back: None keeps meaning "h with the continuity density")
        spec = dataclasses.replace(spec, overhang=h)
    try:
        solid, wall_id, field, dom, z_top = build_fracture(spec, dx, h)
    except (ValueError, ParameterError) as exc:
        errors.append(str(exc) if str(exc).startswith("fracture") else f"fracture: {exc}")
        return None
    out: dict[str, Any] = {"spec": spec, "field": field, "domain": dom,
                           "gravity": spec.gravity(), "z_top": z_top, "wall_id": wall_id}
    blocks = [_Block("solid", 0, {"shape": "fracture_walls", "velocity": (0.0, 0.0, 0.0)},
                     solid)]
    if "injection" in cfg:
        rho0 = cfg["eos"].get("rho0", 1000.0)
        mass = cfg["particles"].get("mass") or rho0 * dx**3
        try:
            inlet, outlet = make_inlet_outlet(spec, field, inj["Q"], dx, mass, z_top, rho0,
                                              inj["jitter"], inj["seed"], inj["piston"],
                                              inj["mode"], outlet_slack,
                                              inj["feed"], inj["prefill"], inj["parcel"],
                                              (h if inj["feed"] == "layers" else 0.0)
                                              if inj["hold"] is None else inj["hold"],
                                              inj["relax_parcels"], outlet_buffer,
                                              inj["fill_gaps"])
        except ValueError as exc:
            errors.append(str(exc) if str(exc).startswith("injection") else f"injection: {exc}")
            return None
        out["inlet"], out["outlet"] = inlet, outlet
        blocks.append(_Block("fluid", 0, {"shape": "inlet_piston",
                                          "velocity": tuple(inlet.velocity.tolist())},
                             inlet.initial_particles()))
    out["hydraulics"] = hydraulics(spec, cfg["eos"].get("rho0", 1000.0),
                                   cfg["viscosity"]["mu"])
    out["blocks"] = blocks
    return out
