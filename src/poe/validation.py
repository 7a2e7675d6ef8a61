"""The checks every config dataclass of poe uses in its ``__post_init__`` (one place for all of them).

Wrong types raise ``TypeError``, wrong values ``ValueError``; every message starts with the dotted
name of the field (``train.epochs: expected an int >= 1, got 0``), so a user can find the key in
the YAML file. ``bool`` is never accepted where a number is expected.

A field can carry its own check, so that the rule stands next to the field and ``__post_init__``
keeps only what relates several fields::

    @dataclass
    class CameraConfig:
        timeout_s: float = number(10.0)                 # check_float: a finite number > 0
        settle_s: float = number(0.05, strict=False)    # >= 0
        retries: int = integer(3, minimum=0)            # check_int: an int >= 0

        def __post_init__(self) -> None:
            check_fields(self, "camera")                # camera.timeout_s: expected a number > 0, ...

The check lives in the field's metadata (:data:`CHECK`); the field, its default and the config's
hash (:func:`poe.config.config_hash`, values only) are those of a plain field.
"""

from __future__ import annotations

import math
from dataclasses import field, fields
from functools import partial
from typing import Any, Callable, Iterable

import numpy as np

__all__ = ["check_int", "check_float", "check_choice", "check_range", "check_widths",
           "CHECK", "checked", "number", "integer", "choice", "check_fields"]

#: dataclass field metadata key: the field's check ``check(name, value)`` (see :func:`checked`)
CHECK = "poe.check"


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def check_int(name: str, value, *, minimum: int | None = 1, maximum: int | None = None) -> int:
    """``value`` as an int in ``[minimum, maximum]`` (either bound may be None).

    Raises TypeError if ``value`` is not an int (bool is not one), ValueError if out of range.
    """
    if not _is_int(value):
        raise TypeError(f"{name}: expected an int, got {type(value).__name__} {value!r}")
    if minimum is not None and value < minimum:
        bound = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{name}: expected an int {bound}, got {value!r}")
    if maximum is not None and value > maximum:
        bound = f"<= {maximum}" if minimum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{name}: expected an int {bound}, got {value!r}")
    return int(value)


def check_float(name: str, value, *, minimum: float | None = 0.0, strict: bool = True,
                maximum: float | None = None, maximum_strict: bool = False) -> float:
    """``value`` as a finite float above ``minimum`` (``> minimum`` if ``strict`` else ``>=``).

    ``maximum`` bounds it from above (``< maximum`` if ``maximum_strict`` else ``<=``).
    Raises TypeError for a non-number (bool included), ValueError for NaN, inf or out of range.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    low_ok = minimum is None or (v > minimum if strict else v >= minimum)
    high_ok = maximum is None or (v < maximum if maximum_strict else v <= maximum)
    if not (low_ok and high_ok):
        parts = []
        if minimum is not None:
            parts.append(f"{'>' if strict else '>='} {minimum:g}")
        if maximum is not None:
            parts.append(f"{'<' if maximum_strict else '<='} {maximum:g}")
        raise ValueError(f"{name}: expected a number {' and '.join(parts)}, got {value!r}")
    return v


def check_choice(name: str, value, choices: Iterable) -> None:
    """Raise ValueError unless ``value`` is one of ``choices`` (quoted in the message)."""
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"{name}: expected one of {', '.join(repr(c) for c in choices)}, got {value!r}")


def check_range(name: str, value) -> tuple[float, float]:
    """A ``(low, high)`` pair of numbers with ``low <= high``."""
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise TypeError(f"{name}: expected a (low, high) pair, got {value!r}")
    low = check_float(f"{name}[0]", value[0], minimum=None)
    high = check_float(f"{name}[1]", value[1], minimum=None)
    if low > high:
        raise ValueError(f"{name}: expected low <= high, got {tuple(value)!r}")
    return low, high


def check_widths(name: str, value) -> tuple[int, ...]:
    """Layer widths: a tuple of ints >= 1."""
    if not isinstance(value, (tuple, list)):
        raise TypeError(f"{name}: expected a tuple of layer widths, got {value!r}")
    if any(not _is_int(v) or v < 1 for v in value):
        raise ValueError(f"{name}: expected layer widths >= 1, got {value!r}")
    return tuple(int(v) for v in value)


def checked(default: Any, check: Callable[[str, Any], Any]) -> Any:
    """A dataclass field with ``default`` that :func:`check_fields` validates as ``check(name, value)``.

    ``check`` raises (TypeError / ValueError, message starting with ``name``) for a wrong value;
    what it returns is ignored (the field keeps the value it was given).
    """
    if not callable(check):
        raise TypeError(f"check: expected a callable (name, value), got {check!r}")
    return field(default=default, metadata={CHECK: check})


def number(default: float, **bounds) -> Any:
    """A float field checked by :func:`check_float` with ``bounds`` (by default: finite and > 0)."""
    return checked(default, partial(check_float, **bounds))


def integer(default: int, **bounds) -> Any:
    """An int field checked by :func:`check_int` with ``bounds`` (by default: >= 1)."""
    return checked(default, partial(check_int, **bounds))


def choice(default: Any, choices: Iterable) -> Any:
    """A field that must hold one of ``choices`` (:func:`check_choice`)."""
    return checked(default, partial(check_choice, choices=tuple(choices)))


def check_fields(obj, prefix: str) -> None:
    """Run the check of every field of the dataclass instance ``obj`` that has one, in field order.

    The name in the messages is ``f"{prefix}.{field}"`` (``prefix``: the config's YAML section).
    """
    for f in fields(obj):
        check = f.metadata.get(CHECK)
        if check is not None:
            check(f"{prefix}.{f.name}", getattr(obj, f.name))
