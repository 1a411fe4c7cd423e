"""The rule on the field: how a parameter is declared, described and checked.

A parameter is a dataclass field whose metadata holds its validation ``rule`` (and
``choices``), inclusive limits, a one-line doc, its SI unit and the cross-field
constraint :func:`seca_ros.params.validate` checks. The core's parameter groups
(:mod:`seca_ros.params`) and the nodes' own configuration are declared with
:func:`rule_field`; the nodes show :func:`describe` and :func:`limits` to
``ros2 param describe`` and check values set at run time with :func:`coerce`, so a
value is refused with the same line whichever way it arrives.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, field
from typing import Any

from seca_ros.errors import ParamError

POSITIVE = "positive"        # finite float > 0
NONNEGATIVE = "nonnegative"  # finite float >= 0
FINITE = "finite"            # any finite float
INTEGER = "integer"          # int (a float with an integral value is accepted)
CHOICE = "choice"            # one of ``choices``
STRING = "string"            # any text
BOOL = "bool"                # true or false
STRINGS = "strings"          # a list of non-empty texts
FLOATS = "floats"            # a non-empty list of finite numbers >= 0
NUMERIC_RULES = (POSITIVE, NONNEGATIVE, FINITE, INTEGER)

# Magnitude window of every positive physical value of the core groups (SI units),
# unless its field says otherwise: a bench rig's values lie decades inside it
# (2e-4 H ... 5e6 N/m), while outside it the plant's RK4 step and the observers'
# products (J̄m d̂, p u, ...) lose all precision or overflow a double; a value there
# is a typo (1e-300, 1e300) and is refused naming its key.
MAGNITUDE_MIN = 1e-12
MAGNITUDE_MAX = 1e12

_NO_DEFAULT: Any = object()


def rule_field(rule: str = POSITIVE, choices: tuple[str, ...] = (), *, doc: str = "",
       unit: str = "", lo: float | None = None, hi: float | None = None,
       constraint: str = "", default: Any = _NO_DEFAULT) -> Any:
    """A parameter field: the validation ``rule`` (and ``choices``), inclusive limits
    ``lo``/``hi``, a one-line ``doc``, the SI ``unit`` and the cross-field
    ``constraint`` checked by :func:`validate` (all shown by ``ros2 param
    describe``); with ``default`` the key may be left out of a parameter file."""
    meta = {"rule": rule, "choices": choices, "doc": doc, "unit": unit, "lo": lo, "hi": hi,
            "constraint": constraint}
    if default is _NO_DEFAULT:
        return field(metadata=meta)
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=meta)
    return field(default=default, metadata=meta)



def limits(meta: Any, core: bool = False) -> tuple[float | None, float | None]:
    """Inclusive ``(lo, hi)`` of a field; ``core``: with the magnitude window of the core
    groups for positive values that set none (``None``: no limit on that side)."""
    lo, hi = meta.get("lo"), meta.get("hi")
    if core and meta["rule"] in (POSITIVE, NONNEGATIVE):
        if lo is None and meta["rule"] == POSITIVE:
            lo = MAGNITUDE_MIN
        if hi is None:
            hi = MAGNITUDE_MAX
    return lo, hi


def describe(meta: Any) -> str:
    """The field's description with its unit, as ``ros2 param describe`` shows it."""
    doc, unit = meta.get("doc", ""), meta.get("unit", "")
    return f"{doc} [{unit}]" if unit else doc


def _coerce(key: str, rule: str, value: Any, choices: tuple[str, ...] = (),
            lo: float | None = None, hi: float | None = None) -> Any:
    """``value`` checked against ``rule`` and the inclusive limits; a :class:`ParamError`
    ``"key: reason, got value"`` otherwise. Integers are accepted for floating-point
    rules and returned as floats; bools are never numbers."""
    if rule == CHOICE:
        if value not in choices:
            raise ParamError(f"{key}: expected one of {', '.join(choices)}, got {value!r}")
        return str(value)
    if rule == STRING:
        if not isinstance(value, str):
            raise ParamError(f"{key}: expected a string, got {value!r}")
        return value
    if rule == BOOL:
        if not isinstance(value, bool):
            raise ParamError(f"{key}: expected true or false, got {value!r}")
        return value
    if rule == FLOATS:
        if not isinstance(value, (list, tuple)) or not value:
            raise ParamError(f"{key}: expected a non-empty list of numbers, got {value!r}")
        return [_coerce(f"{key}[{i}]", NONNEGATIVE, v) for i, v in enumerate(value)]
    if rule == STRINGS:
        if not isinstance(value, (list, tuple)) or not all(
                isinstance(v, str) and v for v in value):
            raise ParamError(f"{key}: expected a list of non-empty strings, got {value!r}")
        return list(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        what = "an integer" if rule == INTEGER else "a number"
        raise ParamError(f"{key}: expected {what}, got {value!r}")
    if rule == INTEGER:
        if isinstance(value, float) and not value.is_integer():
            raise ParamError(f"{key}: expected an integer, got {value!r}")
        v: float | int = int(value)
    else:
        v = float(value)
        if not math.isfinite(v):
            raise ParamError(f"{key}: must be finite, got {value!r}")
        if rule == POSITIVE and v <= 0.0:
            raise ParamError(f"{key}: must be positive, got {value!r}")
        if rule == NONNEGATIVE and v < 0.0:
            raise ParamError(f"{key}: must be non-negative, got {value!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        if hi is None:
            raise ParamError(f"{key}: must be at least {_num(lo)}, got {value!r}")
        if lo is None:
            raise ParamError(f"{key}: must be at most {_num(hi)}, got {value!r}")
        raise ParamError(f"{key}: must be in [{_num(lo)}, {_num(hi)}], got {value!r}")
    return v


def _num(x: float | None) -> str:
    if x is None:
        return "-inf"
    return str(x) if isinstance(x, int) else f"{x:g}"


def coerce(key: str, meta: Any, value: Any, core: bool = False) -> Any:
    """:func:`_coerce` with the rule, choices and limits of a field's metadata."""
    lo, hi = limits(meta, core)
    return _coerce(key, meta["rule"], value, meta["choices"], lo, hi)


def has_default(f: Any) -> bool:
    """Whether a dataclass field has a default (its key may be left out of a file)."""
    return f.default is not MISSING or f.default_factory is not MISSING
