"""TOML scene files: load, validate completely, resolve, and build a Simulation.

A scene is validated as a whole before anything is written: every problem is
collected and reported at once in one :class:`SceneError`, one line per problem,
``<file>: <dotted.key>: <what is wrong, allowed range>``.  Component sections
(``kernel``, ``eos``, ``force``, ``wall``, ``integrator``) pick a class by its
registry name (``model = "..."``) and are validated against that class's declared
``params``; this module never repeats their ranges.

Schema (SI units; unset keys take the default; "-" = no unit)
-------------------------------------------------------------

| key                       | unit  | default         | allowed / meaning                         |
|---------------------------|-------|-----------------|-------------------------------------------|
| `run.name`                | -     | `"run"`         | string; names the output folder           |
| `run.t_end`               | s     | unset           | (0, inf); simulated end time              |
| `run.steps`               | -     | unset           | int >= 1; total step count to stop at     |
| `run.threads`             | -     | -1              | -1 (OMP_NUM_THREADS / all) or >= 1        |
| `run.log_every`           | s     | 10              | (0, inf); wall s between progress lines   |
| `output.dir`              | -     | `"runs/<name>"` | relative to the working directory         |
| `output.vtu_every`        | s     | t_end/50 or 0   | [0, inf) simulated s; 0: no frames        |
| `output.checkpoint_every` | s     | 0               | [0, inf); 0: final checkpoint only        |
| `output.keep_checkpoints` | -     | 2               | int >= 1; newest checkpoints kept         |
| `output.compression`      | -     | `"none"`        | "none", "zlib" or "lz4" (VTU data)        |
| `domain.lo`, `domain.hi`  | m     | required        | three numbers; hi > lo on each axis       |
| `domain.periodic`         | -     | all false       | three booleans                            |
| `particles.dx`            | m     | required        | (0, inf); lattice spacing                 |
| `particles.mass`          | kg    | eos.rho0 dx^3   | (0, inf); mass of every particle          |
| `[[fluid]]`, `[[solid]]`  |       |                 | one table per block; >= 1 fluid block     |
| `<block>.shape`           | -     | required        | a SHAPES name: "box", "sphere"            |
| `<block>.velocity`        | m/s   | [0, 0, 0]       | fluid: initial; solid: wall velocity      |
| box: `lo`, `hi`           | m     | required        | hi > lo; lo + (i + 1/2) dx < hi           |
| sphere: `center`          | m     | required        | three numbers; a lattice node             |
| sphere: `radius`          | m     | required        | (0, inf); points with abs(r - c) <= R     |
| `kernel.model`            | -     | `"wendland_c2"` | registered kernel name                    |
| `kernel.h`                | m     | n^(1/3) dx      | [dx, inf); h or n_neighbours, not both    |
| `kernel.n_neighbours`     | -     | 40              | (0, inf); h = n_neighbours^(1/3) dx       |
| `kernel.*`                |       | class params    | the kernel class's declared params        |
| `eos.model`               | -     | `"tait"`        | registered EOS name                       |
| `eos.*`                   |       | class params    | tait: rho0 kg/m^3, c m/s, gamma           |
| `viscosity.mu`            | Pa s  | 1.296e-3        | [0, inf); 0 disables viscosity            |
| `force.model`             | -     | `"none"`        | "none" or a registered force name         |
| `force.*`                 |       | class params    | shigorina2019: s_ff, s_sf N, A, B, ...    |
| `gravity.g`               | m/s^2 | [0, 0, 0]       | three numbers                             |
| `wall.model`              | -     | `"none"`        | registered wall name                      |
| `wall.*`                  |       | class params    | the wall class's declared params          |
| `integrator.model`        | -     | `"verlet"`      | registered integrator name                |
| `integrator.*`            |       | class params    | verlet: dt s, safety, cfl_*, h_scale, ... |

Ranges of `class params` come from the component classes' declared `params`
(`pysph_frac.params.Param`); this module never repeats them.  With both
`run.t_end` and `run.steps` the run stops at whichever comes first; `steps`
counts from the start of the run, including steps done before a `--resume`.
A periodic axis must be at least 2 (h + skin) long, skin = 0.15 h, and every
block must lie inside [lo, hi) along it; along open axes particles may lie
outside the box.  A block must contain at least one lattice point, and no two
blocks may hold particles closer than dx/2 to each other.

:func:`schema_markdown` prints every registered component's and shape's declared
params as Markdown tables (for the README).

New block shapes are added by registering a :class:`ShapeSpec` in :data:`SHAPES`
(see :func:`register_shape`).
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .domain import Domain
from .eos import check_eos
from .geometry.lattice import box_lattice, sphere_lattice
from .health import HealthMonitor
from .io.atomic import atomic_write
from .params import REQUIRED, Param, ParameterError, suggest, validate_table
from .particles import FLUID, SOLID, ParticleSet
from .registry import load_plugins, lookup, names
from .reporters import (
    CheckpointReporter,
    FrontTracker,
    ProgressReporter,
    SummaryReporter,
    VTKReporter,
)
from .simulation import Simulation
from .sources import FEEDS

if TYPE_CHECKING:  # pragma: no cover
    from importlib.resources.abc import Traversable

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

log = logging.getLogger(__name__)

__all__ = [
    "SHAPES",
    "Scene",
    "SceneError",
    "ShapeSpec",
    "default_scene_path",
    "dumps_toml",
    "load_default_scene",
    "load_scene",
    "register_shape",
    "scene_differences",
    "scene_from_dict",
    "schema_markdown",
]

#: Verlet skin as a fraction of h (matches VerletNeighbours' default).
SKIN_FRACTION = 0.15
#: a block estimated to hold more particles than this is refused (a mistyped dx)
MAX_BLOCK_PARTICLES = 2e8
def bytes_per_particle(h: float, dx: float) -> float:
    """Peak memory of a run per particle [bytes] with N = (h/dx)^3 neighbours: measured
    2231 B at N = 40 and 4918 B at N = 90 (a periodic box of 64000 particles, the peak
    resident size after three steps, the list build included), plus 10 %."""
    return 1.1 * (83.0 + 53.7 * (h / dx) ** 3)


def available_memory() -> float:
    """Memory available to a new run [bytes] (MemAvailable; else physical memory)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - exotic platforms
        return math.inf
RESOLVED_NAME = "scene_resolved.toml"


class SceneError(ValueError):
    """A scene failed validation; ``errors`` holds one message per problem."""

    def __init__(self, source: str, errors: Sequence[str]) -> None:
        self.source = source
        self.errors = list(errors)
        super().__init__("\n".join(f"{source}: {e}" for e in self.errors))


# -- block shapes -------------------------------------------------------------------------------
@dataclass(frozen=True)
class ShapeSpec:
    """A block shape: its declared params and ``builder(values, dx) -> (N, 3)`` positions [m].

    ``check(values) -> list[str]`` reports cross-parameter problems as ``"key: message"``.
    """

    params: tuple[Param, ...]
    builder: Callable[[Mapping[str, Any], float], np.ndarray]
    doc: str = ""
    check: Callable[[Mapping[str, Any]], list[str]] | None = None
    #: ``estimate(values, dx)``: approximate particle count, checked before building
    estimate: Callable[[Mapping[str, Any], float], float] | None = None


SHAPES: dict[str, ShapeSpec] = {}


def register_shape(name: str, spec: ShapeSpec) -> ShapeSpec:
    """Make `spec` available as ``shape = "name"`` in ``[[fluid]]``/``[[solid]]`` blocks."""
    if name in SHAPES and SHAPES[name] is not spec:
        raise ValueError(f"shape {name!r} is already registered")
    SHAPES[name] = spec
    return spec


def _check_box(v: Mapping[str, Any]) -> list[str]:
    bad = [a for a in range(3) if not v["hi"][a] > v["lo"][a]]
    return [f"hi: must be > lo on every axis (axis {'xyz'[a]}: hi = {v['hi'][a]:g} m, "
            f"lo = {v['lo'][a]:g} m)" for a in bad]


register_shape("box", ShapeSpec(
    params=(Param("lo", "m", "lower corner", kind="vec3"),
            Param("hi", "m", "upper corner", kind="vec3")),
    builder=lambda v, dx: box_lattice(v["lo"], v["hi"], dx),
    doc="cell-centred lattice lo + (i + 1/2) dx < hi filling the box [lo, hi)",
    check=_check_box,
    estimate=lambda v, dx: math.prod((h - lo) / dx for lo, h in zip(v["lo"], v["hi"],
                                                                    strict=True)),
))
register_shape("sphere", ShapeSpec(
    params=(Param("center", "m", "centre (a lattice node)", kind="vec3"),
            Param("radius", "m", "radius", low=0.0, low_open=True)),
    builder=lambda v, dx: sphere_lattice(v["center"], v["radius"], dx),
    doc="lattice points c + k dx with abs(k dx) <= radius",
    estimate=lambda v, dx: 4.0 / 3.0 * math.pi * (v["radius"] / dx) ** 3,
))

# -- scene-level declared params (not component params) ---------------------------------------
_RUN = (
    Param("name", "", "run name (a safe file name: letters, digits, . _ + = -)", default="run",
          kind="str", pattern=r"[A-Za-z0-9][A-Za-z0-9._+=-]{0,99}",
          pattern_doc="1-100 letters, digits or . _ + = - (starting with a letter or digit)"),
    Param("t_end", "s", "simulated end time", default=None, low=0.0, low_open=True,
          allow_none=True),
    Param("steps", "", "total number of steps", default=None, kind="int", low=1,
          allow_none=True),
    Param("threads", "", "OpenMP threads (-1: all)", default=-1, kind="int", low=-1),
    Param("log_every", "s", "wall seconds between progress lines", default=10.0, low=0.0,
          low_open=True),
    Param("plugins", "", "Python modules imported before the scene is read (they register "
          "components: kernels, forces, EOS, walls, integrators)", default=(), kind="strs",
          pattern=r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*",
          pattern_doc="a dotted Python module name"),
)
_OUTPUT = (
    Param("dir", "", "output folder", default=None, kind="str", allow_none=True,
          pattern=r"[^\x00-\x1f\x7f]+",
          pattern_doc="a non-empty path without control characters"),
    Param("vtu_every", "s", "VTU frame interval (0: none)", default=None, low=0.0,
          allow_none=True),
    Param("checkpoint_every", "s", "checkpoint interval (0: final only)", default=0.0,
          low=0.0),
    Param("keep_checkpoints", "", "checkpoints kept", default=2, kind="int", low=1),
    Param("compression", "", "VTU compression", default="none", kind="str",
          choices=("none", "zlib", "lz4")),
)
_DOMAIN = (
    Param("lo", "m", "lower corner of the box", kind="vec3"),
    Param("hi", "m", "upper corner of the box", kind="vec3"),
    Param("periodic", "", "periodic flag per axis", default=(False, False, False),
          kind="bools3"),
)
_PARTICLES = (
    Param("dx", "m", "lattice spacing", low=0.0, low_open=True),
    Param("mass", "kg", "particle mass (default rho0 dx^3)", default=None, low=0.0,
          low_open=True, allow_none=True),
)
_BLOCK = (
    Param("shape", "", "block shape", kind="str"),
    Param("velocity", "m/s", "initial (fluid) or wall (solid) velocity", default=(0.0, 0.0, 0.0),
          kind="vec3"),
)
_VISCOSITY = (Param("mu", "Pa s", "dynamic viscosity", default=1.296e-3, low=0.0),)
_GRAVITY = (Param("g", "m/s^2", "gravitational acceleration", default=(0.0, 0.0, 0.0),
                  kind="vec3"),)
_N_NEIGHBOURS = Param("n_neighbours", "1", "h = n^(1/3) dx", default=40.0, low=0.0,
                      low_open=True)

_FRACTURE = (
    Param("width", "m", "fracture width d (x, periodic)", low=0.0, low_open=True),
    Param("length", "m", "fracture length L (along the flow, -z)", low=0.0, low_open=True),
    Param("aperture", "m", "aperture b (y), a multiple of dx", low=0.0, low_open=True),
    Param("inclination", "deg", "angle phi of the fracture from the vertical", default=0.0,
          low=0.0, high=90.0, high_open=True),
    Param("g", "m/s^2", "magnitude of gravity", default=9.81, low=0.0),
    Param("roughness", "", "wall type", default="smooth", kind="str",
          choices=("smooth", "self_affine")),
    Param("hurst", "1", "Hurst exponent zeta of the rough surface", default=0.75, low=0.0,
          low_open=True, high=1.0, high_open=True),
    Param("rough_D", "m", "initial maximum random displacement D", default=0.0, low=0.0),
    Param("seed", "", "random seed of the rough surface", default=1, kind="int", low=0),
    Param("generator", "", "rough-surface generator", default="spectral", kind="str",
          choices=("spectral", "diamond_square")),
    Param("layers", "", "solid layers per wall (0: minimum for full kernel support)",
          default=0, kind="int", low=0),
    Param("buffer", "m", "wall length above the top holding the inlet (0: 2 h)", default=0.0,
          low=0.0),
)
_INJECTION = (
    Param("Q", "m^3/s", "volumetric injection flux", low=0.0, low_open=True),
    Param("jitter", "1", "random offset of inserted particles across the flow, x dx (seed"
          " noise that lets instabilities grow)", default=0.1, low=0.0, high=0.5,
          high_open=True),
    Param("seed", "", "seed of the jitter", default=0, kind="int", low=0),
    Param("piston", "m", "kinematic (prescribed-velocity) zone below the insertion plane; "
          "None: the whole inlet buffer", default=None, low=0.0, allow_none=True),
    Param("mode", "", "'push': the zone holds only particles slower than q (the inlet never"
          " pulls); 'piston': the zone moves rigidly at q", default="push", kind="str",
          choices=("push", "piston")),
    Param("feed", "", "'layers': a whole lattice layer every dx/q; 'random': single "
          "particles at random free cells at the mean rate (continuous, uncorrelated across "
          "the width); 'parcels': blocks of parcel x aperture x parcel cells (drops bridging "
          "both walls) at random free places at the mean rate", default="layers", kind="str",
          choices=FEEDS),
    Param("parcel", "", "edge of a parcel in lattice cells, across the width and along the "
          "flow (feed = 'parcels')", default=4, kind="int", low=1),
    Param("prefill", "", "fill the inlet buffer with fluid at t = 0 (false: start empty)",
          default=True, kind="bool"),
    Param("hold", "m", "depth below the insertion plane in which 'push' holds every particle"
          " at q, fast or slow (keeps the insertion plane's free surface from snapping onto "
          "the fluid below); None: h for feed = 'layers', 0 for the other feeds (their "
          "parcels and particles fall free)", default=None, low=0.0, allow_none=True),
    Param("relax_parcels", "", "insert parcels relaxed once between flat walls (true) or as "
          "lattice blocks, which snap when released (false)", default=True, kind="bool"),
    Param("outlet_slack", "m", "particles past the outlet plane are removed at the next "
          "neighbour-list rebuild, or at once when one is this far past it (0: always at "
          "once); None: h", default=None, low=0.0, allow_none=True),
    Param("outlet_buffer", "m", "particles past the outlet plane stay, with their pressure "
          "floored at 0, until they are this far past it (the fluid upstream keeps its full "
          "support and the cut carries no EOS tension; 0: removed at the plane); None: h",
          default=None, low=0.0, allow_none=True),
)
_ANALYSIS = (
    Param("front_every", "s", "front sampling interval (Eq 24)", default=1e-3, low=0.0,
          low_open=True),
    Param("n_sections", "", "longitudinal sections across the width", default=20, kind="int",
          low=1),
    Param("front_min_neighbours", "", "a fluid particle counts for the front only with at "
          "least this many fluid neighbours within h (0: every particle; e.g. 10 ignores "
          "isolated particles and small clusters)", default=0, kind="int", low=0),
    Param("compressibility_every", "s", "sampling interval of the weak-compressibility "
          "monitor (Mach number, density percentiles: compressibility.csv/.json); 0: off",
          default=2.5e-3, low=0.0),
    Param("startup", "s", "the monitor's maxima are also given over t >= startup, after "
          "the lattice start has stopped ringing", default=0.015, low=0.0),
)

#: component sections: registry kind, default model
_COMPONENTS: dict[str, tuple[str, str]] = {
    "kernel": ("kernel", "wendland_c2"),
    "eos": ("eos", "tait"),
    "force": ("force", "none"),
    "wall": ("wall", "none"),
    "integrator": ("integrator", "verlet"),
}
_PLAIN: dict[str, tuple[Param, ...]] = {
    "run": _RUN, "output": _OUTPUT, "domain": _DOMAIN, "particles": _PARTICLES,
    "viscosity": _VISCOSITY, "gravity": _GRAVITY, "health": HealthMonitor.params,
}
SECTIONS = ("run", "output", "domain", "particles", "fluid", "solid", "kernel", "eos",
            "viscosity", "force", "gravity", "wall", "integrator", "health", "fracture",
            "injection", "analysis")


def _unit(p: Param) -> str:
    return f" {p.unit}" if p.unit not in ("", "1") else ""


def _coerce_bools3(p: Param, value: Any, where: str) -> tuple[bool, ...]:
    if (isinstance(value, str | bytes) or not isinstance(value, Sequence) or len(value) != 3
            or not all(isinstance(b, bool) for b in value)):
        raise ParameterError(f"{where}: expected three booleans, e.g. [true, false, false], "
                             f"got {value!r}")
    return tuple(value)


def _validate(params: Sequence[Param], table: Mapping[str, Any], path: str,
              errors: list[str]) -> dict[str, Any]:
    """validate_table plus: the allowed range on type errors, and 'bools3' params."""
    special = {p.name: p for p in params if p.kind == "bools3"}
    plain = [p for p in params if p.kind != "bools3"]
    sub = {k: v for k, v in table.items() if k not in special}
    values, errs = validate_table(plain, sub, path, ignore=tuple(special))
    for e in errs:
        for p in plain:
            w = f"{path}.{p.name}"
            ranged = p.low is not None or p.high is not None
            if (e.startswith((w + ":", w + "[")) and ranged and ": expected" in e
                    and "allowed" not in e):
                e += f" (allowed: {p.allowed()}{_unit(p)})"
        errors.append(e)
    for name, p in special.items():
        if name in table:
            try:
                values[name] = _coerce_bools3(p, table[name], f"{path}.{name}")
            except ParameterError as exc:
                errors.append(str(exc))
        else:
            values[name] = p.default
    # restore declaration order
    return {p.name: values[p.name] for p in params if p.name in values}


# -- the scene --------------------------------------------------------------------------------
@dataclass
class _Block:
    kind: str            # "fluid" or "solid"
    index: int
    values: dict[str, Any]
    positions: np.ndarray

    @property
    def path(self) -> str:
        return f"{self.kind}[{self.index}]"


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
            from .fracture import beyond_walls

            outside = beyond_walls(fr["spec"], fr["field"], fr["z_top"],
                                   c["health"]["wall_depth"] * self.h)
        sim = Simulation(
            self.particles(),
            domain,
            self.component("kernel"),
            self.component("eos"),
            mu=c["viscosity"]["mu"],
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
                from .liquid import CompressibilityMonitor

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


# -- loading and validation -----------------------------------------------------------------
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


def _table(raw: Mapping[str, Any], name: str, errors: list[str]) -> dict[str, Any]:
    t = raw.get(name, {})
    if not isinstance(t, dict):
        errors.append(f"{name}: expected a table [{name}], got {t!r}")
        return {}
    return t


def _component(raw: Mapping[str, Any], section: str, dx: float | None,
               errors: list[str]) -> tuple[type | None, dict[str, Any]]:
    """Validate one component section against its class's params; construct it once."""
    kind, default = _COMPONENTS[section]
    table = dict(_table(raw, section, errors))
    model = table.get("model", default)
    model_p = Param("model", "", f"{kind} name", default=default, kind="str")
    if not isinstance(model, str):
        errors.append(f"{section}.model: expected a string (one of "
                      f"{', '.join(repr(n) for n in names(kind))}), got {model!r}")
        return None, {}
    if section == "force" and model == "none":
        extra = [k for k in table if k != "model"]
        if extra:
            errors.append(f"force: parameters {', '.join(extra)} given but force.model is "
                          f"'none'; set model to one of {', '.join(map(repr, names(kind)))}")
        return None, {"model": "none"}
    try:
        cls = lookup(kind, model, where=f"{section}.model")
    except ParameterError as exc:
        errors.append(str(exc) + (", or 'none'" if section == "force" else ""))
        return None, {}
    params: list[Param] = [model_p, *getattr(cls, "params", ())]
    n0 = len(errors)
    if section == "kernel":
        params.insert(1, _N_NEIGHBOURS)
        if "h" in table and "n_neighbours" in table:
            errors.append("kernel: give either h or n_neighbours, not both")
            return cls, {}
        if "h" not in table and any(p.name == "h" for p in params):
            sub: list[str] = []
            sub_t = {k: v for k, v in table.items() if k == "n_neighbours"}
            n = _validate([_N_NEIGHBOURS], sub_t, "kernel", sub).get("n_neighbours")
            errors.extend(sub)
            if sub or dx is None:
                return cls, {}
            h = n ** (1.0 / 3.0) * dx
            if h < dx:
                errors.append(f"kernel.n_neighbours: gives h = n^(1/3) dx = {h:g} m < dx = "
                              f"{dx:g} m; must be in [1, inf), got {n:g}")
                return cls, {}
            table["h"] = h
    values = _validate(params, table, section, errors)
    values.pop("n_neighbours", None)
    if section == "kernel" and dx is not None and isinstance(values.get("h"), float) \
            and values["h"] < dx:
        errors.append(f"kernel.h: must be >= dx = {dx:g} m (a support shorter than the "
                      f"particle spacing has no neighbours), got {values['h']:g} m")
    if len(errors) > n0:
        return cls, {}
    try:
        obj = cls(**{k: v for k, v in values.items() if k != "model"})
        if section == "eos":
            check_eos(obj)
    except ParameterError as exc:
        errors.append(f"{section}: {exc}")
    except Exception as exc:  # a user component failing in its constructor
        errors.append(f"{section}: {cls.__name__}(...) failed: {exc}")
    return cls, values


def _resolve(raw: dict[str, Any], source: str, text: str) -> Scene:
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
    from .fracture import FractureSpec, build_fracture, hydraulics, make_inlet_outlet

    spec = FractureSpec(**cfg["fracture"])
    if spec.roughness == "self_affine" and spec.rough_D == 0.0:
        errors.append("fracture.rough_D: must be > 0 m for roughness = 'self_affine'")
        return None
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
        inj = cfg["injection"]
        try:
            inlet, outlet = make_inlet_outlet(spec, field, inj["Q"], dx, mass, z_top, rho0,
                                              inj["jitter"], inj["seed"], inj["piston"],
                                              inj["mode"],
                                              h if inj["outlet_slack"] is None
                                              else inj["outlet_slack"],
                                              inj["feed"], inj["prefill"], inj["parcel"],
                                              (h if inj["feed"] == "layers" else 0.0)
                                              if inj["hold"] is None else inj["hold"],
                                              inj["relax_parcels"],
                                              h if inj["outlet_buffer"] is None
                                              else inj["outlet_buffer"])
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


def _estimated_counts(raw: Mapping[str, Any], cfg: Mapping[str, Any], dx: float, h: float
                      ) -> list[tuple[str, float]]:
    """(path, estimated particle count) of every block and of a fracture's walls and inlet
    column, from the validated values alone (nothing is built)."""
    out: list[tuple[str, float]] = []
    for kind in ("fluid", "solid"):
        lst = raw.get(kind, [])
        if not isinstance(lst, list):
            continue
        for i, tbl in enumerate(lst):
            spec = SHAPES.get(tbl.get("shape")) if isinstance(tbl, dict) else None
            if spec is None or spec.estimate is None:
                continue
            errs: list[str] = []
            values = _validate(_BLOCK + spec.params, tbl, f"{kind}[{i}]", errs)
            if not errs:
                out.append((f"{kind}[{i}]", float(spec.estimate(values, dx))))
    fr = cfg.get("fracture")
    if fr is not None:
        from .geometry.walls import n_wall_layers

        layers = fr.get("layers") or n_wall_layers(h, dx)
        buffer = fr.get("buffer") or 2.0 * h
        cells = (fr["width"] / dx) * ((fr["length"] + buffer) / dx)
        out.append(("fracture walls", 2.0 * layers * cells))
        out.append(("fracture inlet", (fr["width"] / dx) * (fr["aperture"] / dx) * buffer / dx))
    return out


def _check_total_size(raw: Mapping[str, Any], cfg: Mapping[str, Any], dx: float, h: float,
                      errors: list[str]) -> None:
    counts = _estimated_counts(raw, cfg, dx, h)
    total = sum(n for _, n in counts)
    per = bytes_per_particle(h, dx)
    need = total * per
    avail = available_memory()
    if need > avail:
        parts = ", ".join(f"{p}: {n:.3g}" for p, n in counts)
        errors.append(f"particles.dx: the scene would hold about {total:.3g} particles at "
                      f"dx = {dx:g} m ({parts}), which need about {need / 2**30:.3g} GiB; "
                      f"{avail / 2**30:.3g} GiB are available (at most about "
                      f"{avail / per:.3g} particles); is dx right?")


def _block(kind: str, i: int, tbl: Mapping[str, Any], dx: float | None,
           errors: list[str]) -> _Block | None:
    path = f"{kind}[{i}]"
    shape = tbl.get("shape", REQUIRED)
    if shape is REQUIRED:
        errors.append(f"{path}.shape: missing value (one of {', '.join(map(repr, SHAPES))})")
        return None
    if not isinstance(shape, str) or shape not in SHAPES:
        errors.append(f"{path}.shape: unknown shape {shape!r}{suggest(str(shape), list(SHAPES))}"
                      f"; registered: {', '.join(SHAPES)}")
        return None
    spec = SHAPES[shape]
    n0 = len(errors)
    values = _validate(_BLOCK + spec.params, tbl, path, errors)
    if len(errors) > n0:
        return None
    if spec.check is not None:
        probs = spec.check(values)
        errors.extend(f"{path}.{p}" for p in probs)
        if probs:
            return None
    if dx is None:
        return None
    if spec.estimate is not None:
        n_est = spec.estimate(values, dx)
        if n_est > MAX_BLOCK_PARTICLES:
            errors.append(f"{path}: would hold about {n_est:.3g} particles at dx = {dx:g} m "
                          f"(limit {MAX_BLOCK_PARTICLES:g}); is dx right?")
            return None
    try:
        pts = np.ascontiguousarray(spec.builder(values, dx), dtype=float).reshape(-1, 3)
    except (ValueError, ParameterError) as exc:
        errors.append(f"{path}: {exc}")
        return None
    if len(pts) == 0:
        errors.append(f"{path}: the {shape} contains no lattice point of spacing dx = {dx:g} m; "
                      "make it larger than dx")
        return None
    return _Block(kind, i, values, pts)


def _check_domain(dom: Mapping[str, Any], h: float, blocks: list[_Block],
                  errors: list[str]) -> None:
    lo, hi, per = dom["lo"], dom["hi"], dom["periodic"]
    cutoff = h * (1.0 + SKIN_FRACTION)
    for a in range(3):
        if not per[a]:
            continue
        L = hi[a] - lo[a]
        if L < 2 * cutoff:
            errors.append(f"domain: periodic axis {'xyz'[a]} has length {L:g} m; must be >= "
                          f"2 (h + skin) = {2 * cutoff:g} m (h = {h:g} m, skin = "
                          f"{SKIN_FRACTION:g} h)")
        for b in blocks:
            c = b.positions[:, a]
            if c.min() < lo[a] or c.max() >= hi[a]:
                errors.append(f"{b.path}: lies outside the domain along periodic axis "
                              f"{'xyz'[a]} (particles at {c.min():g} .. {c.max():g} m, "
                              f"domain [{lo[a]:g}, {hi[a]:g}) m)")


def _check_overlap(blocks: list[_Block], dx: float, errors: list[str]) -> None:
    from scipy.spatial import cKDTree

    pts = np.concatenate([b.positions for b in blocks])
    label = np.concatenate([np.full(len(b.positions), n) for n, b in enumerate(blocks)])
    pairs = cKDTree(pts).query_pairs(0.5 * dx, output_type="ndarray")
    if len(pairs) == 0:
        return
    li, lj = label[pairs[:, 0]], label[pairs[:, 1]]
    seen: set[tuple[int, int]] = set()
    for a, b in zip(np.minimum(li, lj), np.maximum(li, lj), strict=True):
        key = (int(a), int(b))
        if key in seen:
            continue
        seen.add(key)
        n = int(np.count_nonzero((np.minimum(li, lj) == a) & (np.maximum(li, lj) == b)))
        what = (f"overlaps {blocks[key[1]].path}" if key[0] != key[1]
                else "has particles closer than dx/2 to each other")
        errors.append(f"{blocks[key[0]].path}: {what} ({n} particle pairs closer than dx/2 = "
                      f"{0.5 * dx:g} m)")


# -- resolved TOML ------------------------------------------------------------------------------
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else _string(k)


def _string(s: str) -> str:
    out = ['"']
    for ch in s:
        o = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch in "\b\t\n\f\r":
            out.append({"\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}[ch])
        elif o < 0x20 or o == 0x7F:
            out.append(f"\\u{o:04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _value(v: Any) -> str:
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def dumps_toml(d: Mapping[str, Any], _prefix: str = "") -> str:
    """A small TOML writer for scene configs: scalars, arrays, tables, arrays of tables.

    None values are omitted (TOML has no null; absent means "unset").  Floats are
    written with repr(), so they read back bit for bit.
    """
    lines: list[str] = []
    tables: list[tuple[str, Any]] = []
    for k, v in d.items():
        if v is None:
            continue
        if isinstance(v, Mapping) or (isinstance(v, list) and v
                                      and all(isinstance(x, Mapping) for x in v)):
            tables.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{_prefix}{_key(k)}"
        items = v if isinstance(v, list) else [v]
        for item in items:
            hdr = f"[[{name}]]" if isinstance(v, list) else f"[{name}]"
            out += ("\n" if out else "") + hdr + "\n" + dumps_toml(item, name + ".")
    return out


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(d, Mapping):
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
    elif isinstance(d, list) and d and all(isinstance(x, Mapping) for x in d):
        for i, v in enumerate(d):
            out.update(_flatten(v, f"{prefix[:-1]}[{i}]."))
    else:
        out[prefix[:-1]] = d
    return out


#: keys that may differ between a checkpoint's scene and the scene that resumes it
RESUME_FREE = ("run.", "output.dir", "health.")


def scene_differences(old_toml: str, new_toml: str) -> list[str]:
    """Keys whose values differ between two resolved scenes, as ``key: old -> new``.

    The [run] table (end time, steps, threads, logging, plugins), output.dir and the
    [health] table (what is watched, not what is simulated) may change on a resume and
    are ignored.  The stored scene is resolved again first, so that a key added since
    it was written, at its default, is not a difference.
    """
    try:
        tomllib.loads(old_toml)
    except tomllib.TOMLDecodeError as exc:
        return [f"stored scene is not valid TOML: {exc}"]
    try:
        old_toml = loads_scene(old_toml, "<stored scene>").resolved_toml()
    except (SceneError, ParameterError, ValueError):
        pass   # compare as stored
    a = _flatten(tomllib.loads(old_toml))
    b = _flatten(tomllib.loads(new_toml))
    out = []
    for k in sorted(set(a) | set(b)):
        if k.startswith(RESUME_FREE):
            continue
        va, vb = a.get(k, "(unset)"), b.get(k, "(unset)")
        if va != vb:
            out.append(f"{k}: {json.dumps(va)} -> {json.dumps(vb)}")
    return out


# -- documentation ------------------------------------------------------------------------------
def _param_rows(params: Sequence[Param]) -> list[str]:
    rows = []
    for p in params:
        default = "required" if p.default is REQUIRED else (
            "unset" if p.default is None else _value(p.default))
        rows.append(f"| `{p.name}` | {p.unit or '-'} | {default} | {p.allowed()} | {p.doc} |")
    return rows


def schema_markdown() -> str:
    """Markdown tables of the declared params of every section, component and shape."""
    out = []
    plain = dict(_PLAIN, fracture=_FRACTURE, injection=_INJECTION, analysis=_ANALYSIS)
    for section, params in plain.items():
        out += [f"### `[{section}]`", "",
                "| key | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
        out += _param_rows(params)
        out.append("")
    for section, (kind, default) in _COMPONENTS.items():
        for name in names(kind):
            cls = lookup(kind, name)
            mark = " (default)" if name == default else ""
            out += [f"### `[{section}] model = \"{name}\"`{mark}: {cls.__name__}", "",
                    "| key | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
            out += _param_rows(getattr(cls, "params", ()))
            out.append("")
    for name, spec in SHAPES.items():
        out += [f"### block `shape = \"{name}\"`: {spec.doc}", "",
                "| key | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
        out += _param_rows(_BLOCK[1:] + spec.params)
        out.append("")
    return "\n".join(out)
