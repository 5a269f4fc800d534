"""Declared, validated component parameters.

Every physical component declares its parameters once, as :class:`Param` objects.
That single declaration drives validation of Python keyword arguments, of TOML
scene tables (with dotted paths and "did you mean" hints), the documentation
tables and the metadata stored in checkpoints.
"""

from __future__ import annotations

import difflib
import math
import re
from abc import ABC
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


class ParameterError(ValueError):
    """A parameter failed validation; the message names the key and allowed range."""


@dataclass(frozen=True)
class Param:
    """One declared parameter.

    Parameters
    ----------
    name : key in Python and in scene files.
    unit : SI unit ("m", "Pa s", "N", "1" for dimensionless, "" for non-physical).
    doc : one-line meaning.
    default : default value, or REQUIRED.
    kind : "float", "int", "bool", "str", "vec3" (three floats), "floats" (list of floats),
        "strs" (list of strings).
    low, high : inclusive bounds unless low_open/high_open.
    choices : allowed values for "str".
    allow_inf : accept +inf (only where it means "no limit"); NaN and -inf never pass,
        and +inf is refused by default: an infinite c, h, dt, g or t_end is never a
        meaningful input.
    """

    name: str
    unit: str
    doc: str
    default: Any = REQUIRED
    kind: str = "float"
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    allow_none: bool = False
    allow_inf: bool = False
    pattern: str | None = None       # "str": full-match regex ...
    pattern_doc: str = ""            # ... and its meaning, for the error message

    def allowed(self) -> str:
        """Human-readable allowed range."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind in ("float", "int", "vec3", "floats") and (
            self.low is not None or self.high is not None
        ):
            lo = "-inf" if self.low is None else f"{self.low:g}"
            hi = "inf" if self.high is None else f"{self.high:g}"
            lb = "(" if (self.low is None or self.low_open) else "["
            hb = "]" if (self.high is None and self.allow_inf) else (
                ")" if (self.high is None or self.high_open) else "]")
            return f"{lb}{lo}, {hi}{hb}"
        return {"vec3": "three numbers", "floats": "a list of numbers",
                "strs": "a list of strings"}.get(self.kind, self.kind)

    def _check_range(self, x: float, where: str) -> None:
        bad = not math.isfinite(x) and not (
            x == math.inf and self.allow_inf and self.high is None and not self.high_open
        )
        if self.low is not None:
            bad |= x < self.low or (self.low_open and x == self.low)
        if self.high is not None:
            bad |= x > self.high or (self.high_open and x == self.high)
        if bad or math.isnan(x):
            unit = f" {self.unit}" if self.unit not in ("", "1") else ""
            if not math.isfinite(x) and not (self.low is not None or self.high is not None):
                raise ParameterError(f"{where}: must be a finite number{unit}, got {x!r}")
            fin = "a finite number " if not math.isfinite(x) else ""
            raise ParameterError(
                f"{where}: must be {fin}in {self.allowed()}{unit}, got {x!r}"
            )

    def coerce(self, value: Any, where: str) -> Any:
        """Return the validated value; raise ParameterError naming `where`."""
        if value is None and self.allow_none:
            return None
        k = self.kind
        if k == "bool":
            if not isinstance(value, bool):
                raise ParameterError(f"{where}: expected true/false, got {value!r}")
            return value
        if k == "str":
            if not isinstance(value, str):
                raise ParameterError(f"{where}: expected a string, got {value!r}")
            if self.pattern is not None and re.fullmatch(self.pattern, value) is None:
                raise ParameterError(f"{where}: must be {self.pattern_doc}, got {value!r}")
            if self.choices and value not in self.choices:
                hint = difflib.get_close_matches(value, self.choices, n=1)
                dym = f" (did you mean {hint[0]!r}?)" if hint else ""
                raise ParameterError(f"{where}: must be {self.allowed()}, got {value!r}{dym}")
            return value
        if k == "int":
            if isinstance(value, bool) or not isinstance(value, int | float) or (
                isinstance(value, float) and not value.is_integer()
            ):
                raise ParameterError(f"{where}: expected an integer, got {value!r}")
            value = int(value)
            self._check_range(value, where)
            return value
        if k == "float":
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(f"{where}: expected a number, got {value!r}")
            value = float(value)
            self._check_range(value, where)
            return value
        if k in ("vec3", "floats"):
            if isinstance(value, str | bytes) or not isinstance(value, Sequence):
                raise ParameterError(f"{where}: expected {self.allowed()}, got {value!r}")
            if k == "vec3" and len(value) != 3:
                raise ParameterError(f"{where}: expected three numbers, got {len(value)}")
            out = []
            for n, v in enumerate(value):
                if isinstance(v, bool) or not isinstance(v, int | float):
                    raise ParameterError(f"{where}[{n}]: expected a number, got {v!r}")
                self._check_range(float(v), f"{where}[{n}]")
                out.append(float(v))
            return tuple(out)
        if k == "strs":
            if isinstance(value, str | bytes) or not isinstance(value, Sequence) or not all(
                    isinstance(v, str) for v in value):
                raise ParameterError(f"{where}: expected a list of strings, got {value!r}")
            if self.pattern is not None:
                for n, v in enumerate(value):
                    if re.fullmatch(self.pattern, v) is None:
                        raise ParameterError(f"{where}[{n}]: must be {self.pattern_doc}, "
                                             f"got {v!r}")
            return tuple(value)
        raise TypeError(f"unknown parameter kind {k!r}")


def suggest(key: str, options: Sequence[str]) -> str:
    """' (did you mean "x"?)' or ''."""
    hint = difflib.get_close_matches(key, list(options), n=1, cutoff=0.6)
    return f" (did you mean {hint[0]!r}?)" if hint else ""


def validate_table(
    params: Sequence[Param], table: Mapping[str, Any], path: str, ignore: Sequence[str] = ()
) -> tuple[dict[str, Any], list[str]]:
    """Validate a mapping against declared params; collect every error.

    Returns (values, errors).  Unknown keys, wrong types, missing values and
    out-of-range values each give one message of the form ``path.key: ...``.
    """
    values: dict[str, Any] = {}
    errors: list[str] = []
    names = [p.name for p in params]
    for key in table:
        if key not in names and key not in ignore:
            errors.append(
                f"{path}.{key}: unknown key{suggest(key, names)}; allowed keys: "
                + ", ".join(names)
            )
    for p in params:
        where = f"{path}.{p.name}" if path else p.name
        if p.name in table:
            try:
                values[p.name] = p.coerce(table[p.name], where)
            except ParameterError as exc:
                errors.append(str(exc))
        elif p.default is REQUIRED:
            unit = f" in {p.unit}" if p.unit not in ("", "1") else ""
            errors.append(f"{where}: missing value ({p.doc}{unit}; allowed {p.allowed()})")
        else:
            values[p.name] = p.default
    return values, errors


class Component(ABC):  # noqa: B024 - the kinds below declare the abstract methods
    """Base of every pluggable component.

    Subclasses declare ``params``; ``__init__`` validates keyword arguments against
    them and stores each as an attribute.  ``registry_kind``/``registry_name`` tie the
    class to the name used in scene files.
    """

    registry_kind: ClassVar[str] = ""
    registry_name: ClassVar[str] = ""
    params: ClassVar[tuple[Param, ...]] = ()

    def __init__(self, **kwargs: Any) -> None:
        where = type(self).__name__
        values, errors = validate_table(self.params, kwargs, where)
        if errors:
            raise ParameterError("; ".join(errors))
        for k, v in values.items():
            object.__setattr__(self, k, v)
        self._validate()

    def __setattr__(self, name: str, value: Any) -> None:
        """Assigning a declared parameter validates it; once a Simulation has attached
        the component, it is told (``_param_changed``) and either passes the new value on
        to the compiled twin or refuses it with a ParameterError (the old value stays)."""
        p = next((q for q in type(self).params if q.name == name), None)
        if p is None:
            object.__setattr__(self, name, value)
            return
        value = p.coerce(value, f"{type(self).__name__}.{name}")
        old = self.__dict__.get(name, REQUIRED)
        object.__setattr__(self, name, value)
        try:
            self._validate()
            owner = self.__dict__.get("_owner")
            if owner is not None:
                owner._param_changed(self, name)
        except ParameterError:
            if old is REQUIRED:
                object.__delattr__(self, name)
            else:
                object.__setattr__(self, name, old)
            raise

    def _validate(self) -> None:  # noqa: B027 - an optional hook
        """Cross-parameter checks (override); raise ParameterError."""

    def state(self) -> dict[str, Any]:
        """What an exact restart needs beyond the particles and the parameters (counters,
        histories); stored in checkpoints, as flat values: numbers, strings, booleans or
        lists of numbers.  Override with :meth:`restore`."""
        return {}

    def restore(self, st: dict[str, Any]) -> None:  # noqa: B027 - an optional hook
        """Inverse of :meth:`state` (called when a checkpoint is loaded)."""

    def parameters(self) -> dict[str, Any]:
        """Current parameter values, for logs, summaries and checkpoints."""
        return {p.name: getattr(self, p.name) for p in self.params}

    def describe(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.parameters().items())
        return f"{type(self).__name__}({args})"

    def __repr__(self) -> str:
        return self.describe()
