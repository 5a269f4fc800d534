"""Name registries: the names scene files use to pick components."""

from __future__ import annotations

from collections.abc import Callable

from .params import ParameterError, suggest

_REGISTRY: dict[str, dict[str, type]] = {}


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
    return sorted(_REGISTRY.get(kind, {}))
