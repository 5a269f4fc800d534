"""Which settings of two resolved scenes differ: the test that a resume or a finished
sweep case still belongs to the scene it is run with.

A checkpoint and a sweep case's folder keep the resolved scene they were made with
(``scene_resolved.toml``).  Comparing values, not text, keeps the test independent of
how the TOML was formatted, and resolving the stored scene again first means that a
key added to the schema since it was written, at its default, is no difference.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping
from typing import Any

from ..params import ParameterError
from .build import loads_scene
from .schema import SceneError
from .toml_out import dumps_toml

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted keys (``fluid[0].radius``) of every value in a parsed TOML document."""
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

#: keys added to the schema with a default that is not what the code did before they
#: existed: (section, key, the earlier behaviour).  A stored scene without such a key was
#: made with the earlier behaviour, not with the new default.
EARLIER_BEHAVIOUR = (("eos", "tension", "full"), ("fracture", "tail", 0.0),
                     ("injection", "fill_gaps", False))


def _with_earlier_behaviour(doc: dict[str, Any]) -> dict[str, Any]:
    for section, key, value in EARLIER_BEHAVIOUR:
        table = doc.get(section)
        if isinstance(table, dict) and key not in table:
            table[key] = value
    return doc


def scene_differences(old_toml: str, new_toml: str) -> list[str]:
    """Keys whose values differ between two resolved scenes, as ``key: old -> new``.

    The [run] table (end time, steps, threads, logging, plugins), output.dir and the
    [health] table (what is watched, not what is simulated) may change on a resume and
    are ignored.  The stored scene is resolved again first, so that a key added since
    it was written, at its default, is not a difference, except where the default is
    not what the code did before (:data:`EARLIER_BEHAVIOUR`: a scene stored without
    ``eos.tension`` was run with the full EOS tension, one without ``fracture.tail``
    with walls that end at the outlet plane, one without ``injection.fill_gaps`` with an
    inlet that left the gaps between its parcels).
    """
    try:
        stored = _with_earlier_behaviour(tomllib.loads(old_toml))
    except tomllib.TOMLDecodeError as exc:
        return [f"stored scene is not valid TOML: {exc}"]
    try:
        old_toml = loads_scene(dumps_toml(stored), "<stored scene>").resolved_toml()
    except (SceneError, ParameterError, ValueError):
        old_toml = dumps_toml(stored)   # compare as stored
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
