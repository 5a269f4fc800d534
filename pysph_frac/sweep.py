r"""Parameter sweeps over fracture scenes, and the paper's Tables 1 and 2 from their results.

A *sweep file* (TOML) names a base scene and the values to vary; every combination
(Cartesian product, first key outermost) is one *case*, run in its own folder::

    base = "reduced_fracture.toml"          # relative to the sweep file
    name = "roughness_study"                # optional; default: the file's stem

    [vary]
    "injection.Q" = [4e-6, 2e-5, 1e-4, 5e-4]
    "fracture.roughness" = ["smooth", "D10"]

    [overrides]                             # optional: set in every case
    "output.vtu_every" = 0.05

    [roughness.D10]                         # preset: label "D10" of a key ending in .roughness
    "fracture.roughness" = "self_affine"
    "fracture.rough_D" = 0.01
    "fracture.hurst" = 0.75
    "fracture.seed" = 1

    [Q."4e-06"]                             # presets also work per numeric value
    "run.t_end" = 2.0

    [analysis]                              # optional: how v_sec is computed (Eq 24)
    method = "arrival"                      # "arrival" | "window" | "increments" | "lsq"
    start_depth = 0.0                       # m below the inlet
    end_depth = 0.27                        # m; default: 0.9 x fracture.length of the case
    # t_start, t_end (s): optional time window; dry_as_zero = true

    [table]                                 # optional
    rows = "injection.Q"                    # default: the first all-numeric vary key
    aperture = 0.002                        # m; default: fracture.aperture of the cases
    width = 0.1                             # m; default: fracture.width of the cases
    # paper = {D10 = "D10"}                 # column label -> paper column (smooth, D10, D20)
    # paper_velocity_scale = 0.2817         # K_s(here)/K_s(paper): compare at equal q/K_s
    # replicates = "injection.seed"         # a vary key of repeats: cells average over it

With ``replicates``, that vary key makes no columns: each cell is the mean over its values
(v̄ and σ_v of each repeat averaged), and the tables add the sample standard deviation of
v̄ and of σ_v over the repeats (e.g. injection seeds), the error bars of one realisation.

Presets. Any top-level table other than the reserved ``base, name, vary, overrides, analysis,
table, presets`` is a preset group, named by a vary key's last component (``roughness``) or
by the full key (``["fracture.roughness".D10]``); ``[presets.<group>.<label>]`` works too.
A *string* value with a preset expands into the preset's keys only (the varied key itself is
set only if the preset sets it); a string without a preset, and every non-string value, sets
the varied key itself (a non-string value's preset, looked up by its label, is added). Keys
inside a preset may be quoted (``"fracture.rough_D"``) or nested (``[roughness.D10.fracture]``).

Case folders are named ``<short>=<label>_...`` in vary order, e.g. ``Q=4e-06_roughness=smooth``
(short: the key's last component, or the full key where two keys share one; labels of floats
use ``format(v, "g")``).

Each case is run like ``pysph-frac run --resume``: an interrupted case continues from its
latest checkpoint, and a case whose folder holds ``done.json`` (written atomically when it
finishes, with its front statistics) is skipped. A done case whose ``run.t_end`` has since
been raised is extended from its last checkpoint (the same as running it to the new end at
once); a done case whose other settings changed (the case's overrides, or the base scene
against the case's ``scene_resolved.toml``) stops the sweep before anything runs, with the
differences, as its results would no longer be the sweep's. The base scene's
``[analysis]`` section makes the scene add a
:class:`~pysph_frac.reporters.FrontTracker`, which writes ``front.csv`` in each case
folder.

At the end (or with ``report_only``) :func:`assemble_tables` writes, in the sweep folder,
``table1.csv``/``table1.md`` (rows Q; v̄ and σ_v per column, Eq 25), ``table2.csv``/
``table2.md`` (q = Q/(bd) and v* = v̄/b, Eqs 26-27, with the power-law fit v* = C q^p per
column) and ``fits.json``, beside the paper's values (:data:`PAPER_TABLE1`,
:data:`PAPER_TABLE2`).
"""

from __future__ import annotations

import csv
import itertools
import json
import logging
import math
import os
import re
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .analysis.front import (
    FRONT_CSV,
    FRONT_META,
    VELOCITY_METHODS,
    front_statistics,
    load_front_csv,
    power_law_fit,
    section_velocities,
)
from .io.atomic import atomic_write, write_json_atomic
from .paper_data import (
    NICHOLL_GLASS_2005,
    PAPER_POWER_LAW,
    PAPER_SETUP,
    PAPER_TABLE1,
    PAPER_TABLE2,
    paper_column,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

log = logging.getLogger(__name__)

__all__ = [
    "DONE",
    "END_FRACTION",
    "MANIFEST",
    "Case",
    "CaseResult",
    "Sweep",
    "SweepError",
    "assemble_tables",
    "case_front",
    "case_name",
    "case_status",
    "collect_results",
    "expand_cases",
    "load_manifest",
    "load_sweep",
    "run_sweep",
    "scene_runner",
    "scene_validator",
    "sweep_from_dict",
]

DONE = "done.json"
MANIFEST = "sweep.json"
#: default end of the measurement window, as a fraction of the fracture length
END_FRACTION = 0.9

_RESERVED = ("base", "name", "vary", "overrides", "analysis", "table", "presets")
_ANALYSIS_KEYS = ("method", "start_depth", "end_depth", "t_start", "t_end", "dry_as_zero")
_TABLE_KEYS = ("rows", "aperture", "width", "paper", "paper_velocity_scale", "replicates")


class SweepError(ValueError):
    """A sweep file failed validation; ``errors`` holds one message per problem."""

    def __init__(self, source: str, errors: Sequence[str]) -> None:
        self.source = source
        self.errors = list(errors)
        super().__init__("\n".join(f"{source}: {e}" for e in self.errors))


@dataclass(frozen=True)
class Case:
    """One combination of the varied values.

    Attributes
    ----------
    name : str
        Folder name, e.g. ``Q=4e-06_roughness=smooth``.
    values : dict
        Varied key -> value (as in the sweep file).
    labels : dict
        Varied key -> label used in the name and the tables.
    overrides : dict
        Dotted scene key -> value applied to the base scene (common overrides, then presets).
    base : Path
        The base scene file.
    """

    name: str
    values: dict[str, Any]
    labels: dict[str, str]
    overrides: dict[str, Any]
    base: Path


@dataclass
class Sweep:
    """A validated sweep file."""

    source: str
    base: Path
    name: str
    vary: dict[str, list[Any]]
    overrides: dict[str, Any] = field(default_factory=dict)
    presets: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    analysis: dict[str, Any] = field(default_factory=dict)
    table: dict[str, Any] = field(default_factory=dict)

    @property
    def cases(self) -> list[Case]:
        """All cases, in order (see :func:`expand_cases`)."""
        return expand_cases(self)

    @property
    def row_key(self) -> str | None:
        """The vary key of the table rows (Q)."""
        if self.table.get("rows"):
            return str(self.table["rows"])
        for k, vals in self.vary.items():
            if k != self.replicate_key and all(_is_number(v) for v in vals):
                return k
        return None

    @property
    def column_keys(self) -> list[str]:
        """The vary keys whose combinations make the table columns."""
        return [k for k in self.vary if k not in (self.row_key, self.replicate_key)]

    @property
    def replicate_key(self) -> str | None:
        """The vary key of repeats that the tables average over (``table.replicates``)."""
        return str(self.table["replicates"]) if self.table.get("replicates") else None


# -- loading --------------------------------------------------------------------------------------
def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def load_sweep(path: str | os.PathLike[str]) -> Sweep:
    """Read and validate a sweep file; raise :class:`SweepError` listing every problem.

    Parameters
    ----------
    path : path
        The sweep TOML file; ``base`` is resolved relative to its folder.

    Returns
    -------
    Sweep
    """
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(str(p), [f"cannot read sweep file: {exc}"]) from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(str(p), [f"TOML syntax error: {exc}"]) from None
    raw.setdefault("name", p.stem)
    return sweep_from_dict(raw, source=str(p), root=p.parent)


def sweep_from_dict(raw: Mapping[str, Any], source: str = "<dict>",
                    root: str | os.PathLike[str] = ".") -> Sweep:
    """Validate a sweep given as a dict (as tomllib returns it).

    Parameters
    ----------
    raw : mapping
        The parsed sweep file.
    source : str
        Names the sweep in messages.
    root : path
        Folder that ``base`` is relative to.

    Returns
    -------
    Sweep
    """
    errors: list[str] = []
    base = raw.get("base")
    if not isinstance(base, str) or not base:
        errors.append("base: missing; give base = \"scene.toml\" (relative to the sweep file)")
        base_path = Path()
    else:
        base_path = Path(root) / base
    name = raw.get("name", "sweep")
    if not isinstance(name, str) or not name:
        errors.append(f"name: expected a non-empty string, got {name!r}")
        name = "sweep"

    vary: dict[str, list[Any]] = {}
    rv = raw.get("vary")
    if not isinstance(rv, Mapping) or not rv:
        errors.append("vary: missing; give a [vary] table of \"section.key\" = [values]")
    else:
        for k, vals in _flatten(rv).items():
            if "." not in k:
                errors.append(f"vary.{k}: keys must be dotted scene keys (\"section.key\")")
                continue
            if not isinstance(vals, list) or not vals:
                errors.append(f"vary.\"{k}\": expected a non-empty array of values, got {vals!r}")
                continue
            bad = [v for v in vals if not (_is_number(v) or isinstance(v, str | bool))]
            if bad:
                errors.append(f"vary.\"{k}\": values must be numbers, strings or booleans, "
                              f"got {bad[0]!r}")
                continue
            labels = [_label(v) for v in vals]
            dup = sorted({x for x in labels if labels.count(x) > 1})
            if dup:
                same = [x for x in dup if len({repr(v) for v, lb in zip(vals, labels,
                                                                         strict=True)
                                               if lb == x}) == 1]
                if same:
                    errors.append(f"vary.\"{k}\": repeated value(s) {', '.join(same)}")
                else:
                    errors.append(f"vary.\"{k}\": different values print as the same label "
                                  f"{', '.join(dup)} (6 significant digits); folder names "
                                  "would clash")
                continue
            vary[k] = list(vals)

    overrides: dict[str, Any] = {}
    ro = raw.get("overrides", {})
    if not isinstance(ro, Mapping):
        errors.append(f"overrides: expected a table, got {ro!r}")
    else:
        overrides = _flatten(ro)
        for k in overrides:
            if "." not in k:
                errors.append(f"overrides.{k}: keys must be dotted scene keys")
        for k in set(overrides) & set(vary):
            errors.append(f"overrides.\"{k}\": also varied in [vary]")

    presets: dict[str, dict[str, dict[str, Any]]] = {}
    groups: dict[str, Any] = {k: v for k, v in raw.items() if k not in _RESERVED}
    rp = raw.get("presets", {})
    if isinstance(rp, Mapping):
        groups.update(rp)
    else:
        errors.append(f"presets: expected a table, got {rp!r}")
    for g, tbl in groups.items():
        if not isinstance(tbl, Mapping) or not all(isinstance(v, Mapping) for v in tbl.values()):
            errors.append(f"{g}: unknown key (not a preset group of tables [{g}.<label>]); "
                          f"reserved keys: {', '.join(_RESERVED)}")
            continue
        presets[g] = {str(label): _flatten(v) for label, v in tbl.items()}
        for label, keys in presets[g].items():
            for k in keys:
                if "." not in k:
                    errors.append(f"{g}.{label}.{k}: preset keys must be dotted scene keys")

    analysis = dict(raw.get("analysis", {})) if isinstance(raw.get("analysis", {}),
                                                           Mapping) else {}
    for k in analysis:
        if k not in _ANALYSIS_KEYS:
            errors.append(f"analysis.{k}: unknown key; allowed: {', '.join(_ANALYSIS_KEYS)}")
    m = analysis.get("method", "arrival")
    if m not in VELOCITY_METHODS:
        errors.append(f"analysis.method: must be one of {', '.join(VELOCITY_METHODS)}, got {m!r}")
    for k in ("start_depth", "end_depth", "t_start", "t_end"):
        if k in analysis and not _is_number(analysis[k]):
            errors.append(f"analysis.{k}: expected a number, got {analysis[k]!r}")
    table = dict(raw.get("table", {})) if isinstance(raw.get("table", {}), Mapping) else {}
    for k in table:
        if k not in _TABLE_KEYS:
            errors.append(f"table.{k}: unknown key; allowed: {', '.join(_TABLE_KEYS)}")
    if "rows" in table and table["rows"] not in vary:
        errors.append(f"table.rows: {table['rows']!r} is not a key of [vary]")
    elif "rows" in table and not all(_is_number(v) for v in vary[table["rows"]]):
        errors.append(f"table.rows: the values of {table['rows']!r} must be numbers (Q)")
    if "replicates" in table and (table["replicates"] not in vary
                                  or table["replicates"] == table.get("rows")):
        errors.append(f"table.replicates: {table['replicates']!r} must be a key of [vary] "
                      f"other than table.rows")
    for k in ("aperture", "width"):
        if k in table and not (_is_number(table[k]) and table[k] > 0):
            errors.append(f"table.{k}: expected a number > 0 (m), got {table[k]!r}")
    if "paper" in table and not isinstance(table["paper"], Mapping):
        errors.append("table.paper: expected a table label = \"smooth\" | \"D10\" | \"D20\"")
    if "paper_velocity_scale" in table and not (_is_number(table["paper_velocity_scale"])
                                                and 0 < table["paper_velocity_scale"] <= 10):
        errors.append("table.paper_velocity_scale: expected a number in (0, 10] (the ratio "
                      f"K_s(sweep) / K_s(paper)), got {table['paper_velocity_scale']!r}")

    if errors:
        raise SweepError(source, errors)
    sw = Sweep(source, base_path, name, vary, overrides, presets, analysis, table)
    try:
        expand_cases(sw)
    except SweepError as exc:
        raise SweepError(source, exc.errors) from None
    return sw


# -- cases --------------------------------------------------------------------------------------
def _label(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return format(v, "g")
    return str(v)


_UNSAFE = re.compile(r"[^A-Za-z0-9._+\-]")


def _safe(s: str) -> str:
    return _UNSAFE.sub("-", s)


def _short_names(keys: Sequence[str]) -> dict[str, str]:
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last, strict=True)}


def case_name(values: Mapping[str, Any]) -> str:
    """Folder name of a case: ``<short>=<label>`` joined by ``_``, in the given key order.

    Parameters
    ----------
    values : mapping
        Varied key -> value.

    Returns
    -------
    str
        E.g. ``Q=4e-06_roughness=smooth``; characters other than letters, digits and
        ``. _ + -`` are replaced by ``-``.
    """
    short = _short_names(list(values))
    return "_".join(f"{_safe(short[k])}={_safe(_label(v))}" for k, v in values.items())


def _preset(sw: Sweep, key: str, label: str) -> dict[str, Any] | None:
    short = key.rsplit(".", 1)[-1]
    for g in (key, short):
        if g in sw.presets and label in sw.presets[g]:
            return sw.presets[g][label]
    return None


def expand_cases(sw: Sweep) -> list[Case]:
    """The Cartesian product of the varied values, first key outermost.

    Overrides of a case: the sweep's ``[overrides]``, then per varied key in order either the
    preset of a string value, or the key itself (plus the preset of a non-string value).

    Parameters
    ----------
    sw : Sweep

    Returns
    -------
    list of Case
    """
    keys = list(sw.vary)
    out: list[Case] = []
    seen: dict[str, Case] = {}
    for combo in itertools.product(*(sw.vary[k] for k in keys)):
        values = dict(zip(keys, combo, strict=True))
        labels = {k: _label(v) for k, v in values.items()}
        over = dict(sw.overrides)
        for k, v in values.items():
            pre = _preset(sw, k, labels[k])
            if isinstance(v, str) and pre is not None:
                over.update(pre)
            else:
                over[k] = v
                if pre is not None:
                    over.update(pre)
        name = case_name(values)
        if name in seen:
            raise SweepError(sw.source, [f"cases {seen[name].values} and {values} get the same "
                                         f"folder name {name!r}"])
        case = Case(name, values, labels, over, sw.base)
        seen[name] = case
        out.append(case)
    return out


# -- running ------------------------------------------------------------------------------------
Runner = Callable[[Case, Path, "int | None"], None]
Validator = Callable[[Case], None]


def scene_validator(case: Case) -> None:
    """Load the base scene with the case's overrides; raises SceneError if invalid."""
    from .scene import load_scene

    load_scene(case.base).with_overrides(case.overrides)


def scene_runner(case: Case, out_dir: Path, threads: int | None = None) -> None:
    """Run one case as ``pysph-frac run --resume --out out_dir`` would.

    Continues from the latest checkpoint in `out_dir` if there is one (refusing a checkpoint
    of a different scene), builds the scene's reporters (checkpoints, VTU frames, summary,
    the front tracker of an ``[analysis]`` section) into `out_dir` and runs to the scene's
    end. Log lines of the run (at the level of the "pysph_frac" logger) also go to
    ``out_dir/run.log``.

    Parameters
    ----------
    case : Case
    out_dir : Path
        The case folder.
    threads : int, optional
        OpenMP threads (default: the scene's ``run.threads``).
    """
    from .io.lock import FolderLocked, RunLock, remove_stale_temporaries
    from .scene import load_scene

    scene = load_scene(case.base).with_overrides({**case.overrides, "output.dir": str(out_dir)})
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        with RunLock(out_dir):
            remove_stale_temporaries(out_dir)
            _run_case_locked(case, scene, out_dir, threads)
    except FolderLocked as exc:
        raise SweepError(case.name, [str(exc)]) from None


def _run_case_locked(case: Case, scene: Any, out_dir: Path, threads: int | None) -> None:
    from .io.checkpoint import latest_checkpoint, load_checkpoint
    from .scene import scene_differences

    state = None
    ck = latest_checkpoint(out_dir)
    if ck is not None:
        state = load_checkpoint(ck)
        diff = scene_differences(state["scene_toml"], scene.resolved_toml())
        if diff:
            raise SweepError(case.name, [f"cannot resume from {ck}: its scene differs in "
                                         + "; ".join(diff) + " (delete the case folder to "
                                         "start it over)"])
    logger = logging.getLogger("pysph_frac")
    fh = logging.FileHandler(out_dir / "run.log", encoding="utf-8")
    fh.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logger.addHandler(fh)
    try:
        sim, _ = scene.build(out_dir=out_dir, threads=threads)
        if state is not None:
            sim.set_state(state)
            log.info("case %s: resumed from %s at step %d, t = %.6g s", case.name, ck.name,
                     sim.step, sim.time)
        kw = scene.run_kwargs(sim)
        if kw["n_steps"] == 0 or (kw["t_end"] is not None
                                  and sim.time >= kw["t_end"] * (1 - 1e-12)):
            log.info("case %s: already complete (t = %.6g s)", case.name, sim.time)
        else:
            sim.run(**kw)
    finally:
        logger.removeHandler(fh)
        fh.close()


def _case_geometry(case_dir: Path) -> dict[str, float]:
    """Aperture, width, length, inclination of a case from its scene_resolved.toml."""
    from .scene import RESOLVED_NAME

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


def _write_manifest(sw: Sweep, out: Path, cases: Sequence[Case]) -> None:
    write_json_atomic(out / MANIFEST, _json_clean({
        "sweep": sw.source, "name": sw.name, "base": str(sw.base),
        # a list of [key, values] pairs: the key order makes the case names (JSON objects
        # are written with sorted keys)
        "vary": [[k, v] for k, v in sw.vary.items()], "row_key": sw.row_key,
        "column_keys": sw.column_keys,
        "analysis": sw.analysis, "table": sw.table,
        "cases": [{"name": c.name, "values": c.values, "labels": c.labels,
                   "overrides": c.overrides} for c in cases],
    }))


def load_manifest(out: str | os.PathLike[str]) -> Sweep:
    """The Sweep of a sweep folder, rebuilt from its ``sweep.json`` (presets left out).

    Enough to name the cases and assemble the tables (``--report-only`` without the sweep
    file); the cases' overrides are in the manifest's ``cases`` list.
    """
    p = Path(out) / MANIFEST
    m = json.loads(p.read_text(encoding="utf-8"))
    raw: dict[str, Any] = {"base": m["base"], "name": m["name"],
                           "vary": dict(m["vary"]) if isinstance(m["vary"], list)
                           else m["vary"]}
    for k in ("analysis", "table"):
        if m.get(k):
            raw[k] = {kk: vv for kk, vv in m[k].items() if vv is not None}
    return sweep_from_dict(raw, source=str(p))


def done_case_change(case: Case, d: Path) -> tuple[str, list[str]]:
    """How a done case in folder ``d`` differs from what the sweep asks of it now.

    Returns ``("same", [])``, ``("extend", [old t_end -> new t_end])`` when only
    ``run.t_end`` grew (the case can be resumed), or ``("changed", differences)``. The
    settings compared are the case's resolved scene (``scene_resolved.toml``, written by
    the scene runner) against the base scene with the case's overrides, or, for a runner
    that writes no scene, the overrides stored in ``done.json``.
    """
    from .scene import RESOLVED_NAME, load_scene, scene_differences

    stored = d / RESOLVED_NAME
    diffs: list[str]
    if stored.exists():
        old_toml = stored.read_text(encoding="utf-8")
        cur = load_scene(case.base).with_overrides(
            {**case.overrides, "output.dir": str(d)})
        diffs = scene_differences(old_toml, cur.resolved_toml())
        t_old = tomllib.loads(old_toml).get("run", {}).get("t_end")
        t_new = cur.config.get("run", {}).get("t_end")
    else:
        info = json.loads((d / DONE).read_text(encoding="utf-8"))
        old = info.get("overrides") or {}
        new = _json_clean(dict(case.overrides))
        diffs = [f"{k}: {json.dumps(old.get(k, '(unset)'))} -> "
                 f"{json.dumps(new.get(k, '(unset)'))}"
                 for k in sorted(set(old) | set(new))
                 if k != "run.t_end" and old.get(k, "(unset)") != new.get(k, "(unset)")]
        t_old, t_new = old.get("run.t_end"), new.get("run.t_end")
    if diffs:
        return "changed", diffs
    if t_old == t_new or t_old is None or t_new is None:
        return "same", []
    if t_new > t_old:
        return "extend", [f"run.t_end: {t_old} -> {t_new} s"]
    return "changed", [f"run.t_end: {t_old} -> {t_new} s (the case ran longer than now asked)"]


def case_status(out: Path, case: Case) -> str:
    """``"done"`` (done.json), ``"partial"`` (checkpoint, no done.json) or ``"new"``."""
    d = out / case.name
    if (d / DONE).exists():
        return "done"
    if any(d.glob("checkpoint_*.h5")):
        return "partial"
    return "new"


def _timed_run(runner: Runner, case: Case, d: Path, threads: int | None,
               log_level: int | None = None) -> float:
    """Run one case; its wall time [s] (module level, so a process pool can pickle it).

    ``log_level``: level of the "pysph_frac" logger in a worker process, so that its
    run.log gets the lines the serial sweep would write."""
    if log_level is not None:
        logging.getLogger("pysph_frac").setLevel(log_level)
    t0 = time.perf_counter()
    runner(case, d, threads)
    return time.perf_counter() - t0


def run_sweep(sw: Sweep, out: str | os.PathLike[str], threads: int | None = None, *,
              dry_run: bool = False, report_only: bool = False, runner: Runner | None = None,
              validate: Validator | None = None,
              echo: Callable[[str], None] | None = None, jobs: int = 1) -> dict[str, str]:
    """Run every case of a sweep that is not done yet, then assemble the tables.

    Parameters
    ----------
    sw : Sweep
    out : path
        The sweep folder; case ``c`` runs in ``out/c.name``.
    threads : int, optional
        OpenMP threads per case.
    dry_run : bool
        Validate every case and print the plan (name, status, overrides); write nothing.
    report_only : bool
        Run nothing; assemble the tables from the cases that are done.
    runner : callable, optional
        ``runner(case, case_dir, threads)``; default :func:`scene_runner`. It must leave the
        case complete when it returns (an exception marks the case failed).
    validate : callable, optional
        ``validate(case)``, raising on an invalid case; default :func:`scene_validator`.
        All cases are validated before the first one runs.
    echo : callable, optional
        Receives one line per case (default: the module logger at INFO).
    jobs : int
        Cases run at the same time, each in its own process (default 1: one after the
        other, in this process).  With ``jobs > 1`` the runner must be picklable (the
        default is), and ``threads`` defaults to cores // jobs.  Two 1-thread cases use
        a 2-core machine better than one 2-thread case: the per-step NumPy work and the
        list builds are serial.

    Returns
    -------
    dict
        Case name -> ``"done"`` (skipped), ``"ran"``, ``"failed"``, or in a dry run / report
        the current status (``"done"``, ``"partial"``, ``"new"``; in a dry run also
        ``"extend"`` or ``"changed"``, see :func:`done_case_change`).

    Raises
    ------
    SweepError
        If a case is invalid, or a done case's settings changed (other than a longer
        ``run.t_end``); nothing runs then.

    Notes
    -----
    A finished case gets ``done.json`` (written atomically) with its values, overrides,
    simulated end time and front statistics (:func:`case_front`).
    """
    out = Path(out)
    runner = scene_runner if runner is None else runner
    validate = scene_validator if validate is None else validate
    say = echo if echo is not None else log.info
    cases = sw.cases
    status: dict[str, str] = {}
    if report_only:
        for c in cases:
            status[c.name] = case_status(out, c)
        if out.exists():
            _write_manifest(sw, out, cases)
            assemble_tables(sw, out)
        return status
    errs = []
    for c in cases:
        try:
            validate(c)
        except Exception as exc:  # SceneError, ParameterError, OSError: all reported at once
            errs.append(f"case {c.name}: {exc}")
    if errs:
        raise SweepError(sw.source, errs)
    changes = {c.name: done_case_change(c, out / c.name) for c in cases
               if (out / c.name / DONE).exists()}
    if dry_run:
        for i, c in enumerate(cases, 1):
            st, note = case_status(out, c), ""
            kind, what = changes.get(c.name, ("same", []))
            if kind != "same":
                st, note = kind, f" ({'; '.join(what)})"
            status[c.name] = st
            over = ", ".join(f"{k} = {v!r}" for k, v in c.overrides.items())
            say(f"[{i}/{len(cases)}] {c.name}: {st}{note}; {over}")
        say(f"{len(cases)} case(s) in {out} (dry run: nothing run or written)")
        return status
    if jobs < 1:
        raise ValueError(f"jobs: must be >= 1, got {jobs}")
    errs = [f"case {n}: finished with other settings ({'; '.join(d)}); delete its folder "
            f"{out / n} to run it again, or use another --out"
            for n, (kind, d) in changes.items() if kind == "changed"]
    if errs:
        raise SweepError(sw.source, errs)
    out.mkdir(parents=True, exist_ok=True)
    _write_manifest(sw, out, cases)
    todo = []
    for i, c in enumerate(cases, 1):
        kind, what = changes.get(c.name, ("new", []))
        if kind == "same":
            status[c.name] = "done"
            say(f"[{i}/{len(cases)}] {c.name}: done, skipped")
        else:
            if kind == "extend":
                say(f"[{i}/{len(cases)}] {c.name}: done, to be extended ({what[0]})")
            todo.append((i, c))

    def start(i: int, c: Case, verb: str = "running") -> Path:
        say(f"[{i}/{len(cases)}] {c.name}: {verb}"
            + (" (resuming)" if case_status(out, c) == "partial" else ""))
        d = out / c.name
        d.mkdir(parents=True, exist_ok=True)
        return d

    def finish(i: int, c: Case, d: Path, wall: float | BaseException) -> None:
        if isinstance(wall, BaseException):
            log.error("case %s failed: %s: %s", c.name, type(wall).__name__, wall)
            status[c.name] = "failed"
            return
        front = case_front(sw, d)
        if front is None:
            log.warning("case %s: no %s (does the base scene have an [analysis] section?)",
                        c.name, FRONT_CSV)
        write_json_atomic(d / DONE, _json_clean({
            "case": c.name, "values": c.values, "labels": c.labels, "overrides": c.overrides,
            "front": front, "wall_time_s": wall, "threads": threads, "jobs": jobs,
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }))
        status[c.name] = "ran"
        if front is not None:
            say(f"[{i}/{len(cases)}] {c.name}: v_mean = {front['v_mean']:.4g} m/s, "
                f"sigma_v = {front['v_std']:.3g} m/s ({front['n']} sections), "
                f"{wall:.0f} s")

    def outcome(fn: Callable[[], float]) -> float | BaseException:
        """fn()'s wall time, or the exception that failed the case."""
        try:
            return fn()
        except KeyboardInterrupt:
            raise
        except Exception as exc:
            return exc

    if jobs == 1 or len(todo) <= 1:
        for i, c in todo:
            d = start(i, c)
            finish(i, c, d, outcome(lambda c=c, d=d: _timed_run(runner, c, d, threads)))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        if threads is None:
            threads = max(1, (os.cpu_count() or 1) // jobs)
        level = logging.getLogger("pysph_frac").getEffectiveLevel()
        # spawn, not fork: a forked OpenMP runtime can hang in the child
        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
            futs = [(i, c, d, ex.submit(_timed_run, runner, c, d, threads, level))
                    for i, c in todo for d in [start(i, c, f"queued ({jobs} at a time)")]]
            for i, c, d, f in futs:
                finish(i, c, d, outcome(f.result))
    assemble_tables(sw, out)
    return status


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
