"""Sweep files: parsing and validation, cases and their folder names."""

from __future__ import annotations

import itertools
import logging
import os
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..analysis.front import (
    VELOCITY_METHODS,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

log = logging.getLogger(__name__)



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

    def __reduce__(self) -> tuple[type, tuple[str, list[str]]]:
        # rebuilt from its own arguments when unpickled (a sweep worker's error crosses
        # processes; the default rebuilds from the message alone and fails)
        return type(self), (self.source, self.errors)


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
