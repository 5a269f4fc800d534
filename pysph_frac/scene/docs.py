"""The scene reference (docs/scene_reference.md), generated from the declared params.

The tables are written from the same declarations the validator reads (the section
tables of :mod:`.schema`, every registered component class's ``params``, every
registered shape), so the reference cannot fall behind the code; ``tests/test_docs.py``
checks that the committed file is the current output of :func:`schema_markdown`.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..params import REQUIRED, Param
from ..registry import lookup, names
from .schema import (
    _ANALYSIS,
    _BLOCK,
    _COMPONENTS,
    _FRACTURE,
    _INJECTION,
    _PLAIN,
    _SETTINGS,
    SHAPES,
)
from .toml_out import toml_value


def _param_rows(params: Sequence[Param]) -> list[str]:
    """One Markdown table row per param: key, unit, default (as TOML), allowed, meaning."""
    rows = []
    for p in params:
        default = "required" if p.default is REQUIRED else (
            "unset" if p.default is None else toml_value(p.default))
        rows.append(f"| `{p.name}` | {p.unit or '-'} | {default} | {p.allowed()} | {p.doc} |")
    return rows


def schema_markdown() -> str:
    """Markdown tables of the declared params of every section, component and shape."""
    out = []
    plain = dict(settings=_SETTINGS, **_PLAIN, fracture=_FRACTURE, injection=_INJECTION,
                 analysis=_ANALYSIS)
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
