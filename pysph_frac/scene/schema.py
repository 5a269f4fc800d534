"""What a scene file may contain: its sections, their declared params, and block shapes.

Everything the validator checks against and the reference documentation is generated
from lives here, declared once as :class:`~pysph_frac.params.Param` tables, so that
validation (:mod:`.validate`), the docs (:mod:`.docs`) and the hostile-input tests read
the same declarations.  Component sections (``kernel``, ``eos``, ``force``, ``wall``,
``integrator``) only name their registry kind and default model here: their params are
the component classes' own.  This module builds nothing and imports nothing of the
rest of the package, so any of it may import it.

New block shapes are added by registering a :class:`ShapeSpec` in :data:`SHAPES`
(see :func:`register_shape`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..geometry.lattice import box_lattice, sphere_lattice
from ..health import HealthMonitor
from ..params import Param
from ..simulation import (
    DENSITY_INTEGRATIONS,
    DENSITY_MODELS,
    DIFFUSION_FORMS,
    DIFFUSION_NEAR_SURFACE,
)
from ..sources import FEEDS

#: Verlet skin as a fraction of h (matches VerletNeighbours' default).
SKIN_FRACTION = 0.15
#: a block estimated to hold more particles than this is refused (a mistyped dx)
MAX_BLOCK_PARTICLES = 2e8
#: the resolved scene written into every output folder (and compared on a resume)
RESOLVED_NAME = "scene_resolved.toml"


class SceneError(ValueError):
    """A scene failed validation; ``errors`` holds one message per problem."""

    def __init__(self, source: str, errors: Sequence[str]) -> None:
        self.source = source
        self.errors = list(errors)
        super().__init__("\n".join(f"{source}: {e}" for e in self.errors))

    def __reduce__(self) -> tuple[type, tuple[str, list[str]]]:
        # rebuilt from its own arguments when unpickled (a sweep worker's error crosses
        # processes; the default rebuilds from the message alone and fails)
        return type(self), (self.source, self.errors)


# -- block shapes ------------------------------------------------------------------------------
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

# -- scene-level declared params (not component params) ----------------------------------------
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
_DENSITY = (
    Param("model", "", "'summation': rho = sum_j m_j W_ij at every step (the paper's Eq 6; "
          "a cut support reads a deficit); 'continuity': rho integrated from "
          "D rho/Dt = sum_j m_j (v_i - v_j) . grad W_ij, which changes only where the flow "
          "compresses or stretches the fluid", default="summation",
          kind="str", choices=DENSITY_MODELS),
    Param("diffusion", "1", "with model = 'continuity': delta of the density diffusion "
          "term (Molteni & Colagrossi 2009); 0: none (the density then keeps what each "
          "particle's start and compressions gave it)", default=0.1, low=0.0),
    Param("diffusion_form", "", "what the diffusion drives the density towards: "
          "'uniform' (Molteni & Colagrossi; at walls it flattens the density the "
          "cohesion holds, so a contact line grows a foot) or 'balanced': the density "
          "that gravity and the pair force hold at rest (grad P = rho b) is not "
          "diffused, so drops come to rest; one more pass over the fluid per step",
          default="balanced", kind="str", choices=DIFFUSION_FORMS),
    Param("diffusion_near_surface", "", "'diffuse': every fluid pair; 'bulk': none "
          "within eos.bulk_from h of a free surface, in full beyond eos.bulk_to h, so a "
          "free surface's cut-support deficit is not filled from the liquid behind it "
          "(which would pack that liquid tighter than its density says); costs the "
          "surface test per step", default="diffuse", kind="str",
          choices=DIFFUSION_NEAR_SURFACE),
    Param("integration", "", "with model = 'continuity', how the density is advanced: "
          "'midpoint' (its rate in a pass of its own, at the step's mid-point, so the "
          "pressure sees the density of the move) or 'verlet' (the rate in the momentum "
          "pass and the density advanced like the velocity: one pair pass fewer per "
          "step, the pressure from a predicted density)", default="midpoint", kind="str",
          choices=DENSITY_INTEGRATIONS),
)
_GRAVITY = (Param("g", "m/s^2", "gravitational acceleration", default=(0.0, 0.0, 0.0),
                  kind="vec3"),)
_N_NEIGHBOURS = Param("n_neighbours", "1", "h = n^(1/3) dx; with force.model = 'smooth' "
                      "the default is 90 (the liquid settings: at 40 its fluid keeps a "
                      "yield stress of about 10 Pa, docs/liquid.md)", default=40.0, low=0.0,
                      low_open=True)
#: kernel.n_neighbours of a scene whose force is the smooth shape and that sets no support
SMOOTH_FORCE_N = 90.0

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
    Param("tail", "m", "wall length below the outlet plane z = -length, flat (the outflow "
          "leaves between walls instead of hanging from the walls' lower edge as a pendant "
          "drop); None: the outlet's buffer plus slack with [injection], else 0",
          default=None, low=0.0, allow_none=True),
    Param("overhang", "m", "wall length above the inlet's insertion plane (the fluid "
          "inserted there has its whole solid support from the start); None: h with "
          "density.model = 'continuity' (which would otherwise count the walls' end moving "
          "past as a compression), else 0", default=None, low=0.0, allow_none=True),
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
    Param("fill_gaps", "", "feed = 'parcels': when a parcel is still owed after the due ones "
          "are placed (the inlet is full, or on rough walls the parcel drawn is larger than "
          "what is owed), fill the free runs of columns narrower than a parcel (a flux that "
          "fills the inlet then enters without voids)", default=True, kind="bool"),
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
#: sections that always appear, with their params ([fracture], [injection] and [analysis]
#: are optional and kept apart: a [fracture] replaces [domain] and [gravity])
_PLAIN: dict[str, tuple[Param, ...]] = {
    "run": _RUN, "output": _OUTPUT, "domain": _DOMAIN, "particles": _PARTICLES,
    "viscosity": _VISCOSITY, "density": _DENSITY, "gravity": _GRAVITY,
    "health": HealthMonitor.params,
}
#: [settings]: named, calibrated fluid settings, which fill the keys a scene leaves unset
FLUID_SETTINGS = ("custom", "liquid", "paper")
_SETTINGS = (
    Param("fluid", "", "calibrated fluid settings by name, for the keys the scene leaves "
          "unset (its own keys win): 'liquid' (the smooth pairwise force at N = 90, the "
          "tension-free EOS at c = 5 m/s, calibration.WATER_GLASS or WATER_GLASS_COARSE) "
          "or 'paper' (Eq 11 at N = 40, the full EOS tension at c = 2.5 m/s, "
          "WATER_GLASS_PAPER or WATER_GLASS_PAPER_COARSE: the paper's model, whose fluid "
          "has a yield stress of tens of Pa, docs/liquid.md); calibrated at particles.dx = "
          "2e-4 and 4e-4 m; 'custom': none", default="custom", kind="str",
          choices=FLUID_SETTINGS),
)
#: every allowed section, in the order of the resolved configuration ([settings] is
#: applied to the others and does not appear in it)
SECTIONS = ("settings", "run", "output", "domain", "particles", "fluid", "solid", "kernel", "eos",
            "density", "viscosity", "force", "gravity", "wall", "integrator", "health", "fracture",
            "injection", "analysis")
