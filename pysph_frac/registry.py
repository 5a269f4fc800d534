"""Name registries: the names scene files use to pick components.

Plugins add components to them: a module named in a scene's ``[run] plugins`` list is
imported before the scene is validated (:func:`load_plugins`), and every entry point
of the group ``pysph_frac.plugins`` of the installed distributions is imported the
first time a registry is read (:func:`load_entry_points`).  A plugin module registers
its classes with :func:`register` when it is imported.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Callable, Sequence

from .params import ParameterError, suggest

log = logging.getLogger(__name__)

_REGISTRY: dict[str, dict[str, type]] = {}
ENTRY_POINT_GROUP = "pysph_frac.plugins"
_entry_points_loaded = False


def load_entry_points() -> list[str]:
    """Import every ``pysph_frac.plugins`` entry point (once); returns their names."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return []
    _entry_points_loaded = True
    from importlib.metadata import entry_points

    loaded = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as exc:  # a broken plugin must not break every other run
            log.warning("plugin entry point %s (%s) failed to load: %s: %s", ep.name,
                        ep.value, type(exc).__name__, exc)
            continue
        loaded.append(ep.name)
        log.info("plugin entry point %s (%s) loaded", ep.name, ep.value)
    return loaded


def load_plugins(modules: Sequence[str], where: str = "run.plugins") -> None:
    """Import the plugin modules of a scene; a ParameterError naming `where` otherwise."""
    for n, name in enumerate(modules):
        try:
            importlib.import_module(name)
        except Exception as exc:
            raise ParameterError(f"{where}[{n}]: cannot import plugin module {name!r}: "
                                 f"{type(exc).__name__}: {exc}") from None


def register(kind: str, name: str) -> Callable[[type], type]:
    """Class decorator: make `cls` available as ``[kind] model = "name"``."""

    def deco(cls: type) -> type:
        table = _REGISTRY.setdefault(kind, {})
        if name in table and table[name] is not cls:
            raise ValueError(f"{kind} {name!r} is already registered to {table[name]!r}")
        table[name] = cls
        cls.registry_kind = kind
        cls.registry_name = name
        return cls

    return deco


def lookup(kind: str, name: str, where: str = "") -> type:
    """The class registered as `name`; a clear error with a suggestion otherwise."""
    load_entry_points()
    table = _REGISTRY.get(kind, {})
    if name not in table:
        where = where or kind
        raise ParameterError(
            f"{where}: unknown {kind} {name!r}{suggest(name, list(table))}; "
            f"registered: {', '.join(sorted(table))}"
        )
    return table[name]


def names(kind: str) -> list[str]:
    """Registered names of one kind, sorted."""
    load_entry_points()
    return sorted(_REGISTRY.get(kind, {}))
