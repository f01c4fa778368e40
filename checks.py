"""Checks of what a setting or a public function is given, shared by the model and the harness.

Each check returns the value it was given (as an array, for arrays) or raises a ValueError
that names the argument, the value and what is allowed, so that bad input is refused where
it enters, never by a traceback from deep inside. The compiled kernels (``compiled/``)
trust their inputs: they are called only by code that checked them.
"""
from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np


class KindError(TypeError, ValueError):
    """An argument of the wrong kind (a dict for a Config): a TypeError, and a ValueError as
    every other refusal of bad input is, so that a caller catching those catches it too."""


def is_number(value) -> bool:
    """A real number (int, float or numpy's), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def brief(value, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters with its length said: what a message
    echoes of a value that may be huge (a 100,000-digit number, a whole config)."""
    return cut(repr(value), limit)


def cut(text: str, limit: int = 80) -> str:
    """``text`` as a message echoes it: whole up to ``limit`` characters, else its start and
    its length."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text):,} characters)"


def switch(name: str, value) -> bool:
    """A switch is True or False, never a word or a number that merely reads as one."""
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return value


def choice(name: str, value, allowed: tuple):
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return value


def whole(name: str, value, low: int = 1) -> int:
    """An integer (not a bool) of at least ``low``."""
    if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)) \
            or value < low:
        wanted = "a positive integer" if low == 1 else f"an integer >= {low}"
        raise ValueError(f"{name} must be {wanted}, got {value!r}")
    return value


def index(name: str, value, count: int, meaning: str, note: str = "") -> int:
    """An integer (not a bool) in 0..count-1: ``meaning`` (an arm index, ...)."""
    if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)) \
            or not 0 <= value < count:
        raise ValueError(f"{name} must be {meaning} 0..{count - 1}{note}, got {value!r}")
    return int(value)


def number(name: str, value, low: float = -math.inf, high: float = math.inf,
           low_open: bool = False, infinite: str = "") -> float:
    """A real number in [low, high] ((low, high] with ``low_open``), finite unless
    ``infinite`` says what an infinite value means (then +inf is allowed too)."""
    ok = is_number(value) and not math.isnan(value) and (
        low < value if low_open else low <= value) and value <= high and (
        math.isfinite(value) or (infinite and value == math.inf))
    if not ok:
        raise ValueError(f"{name} must be {describe(low, high, low_open, infinite)}, "
                         f"got {value!r}")
    return value


def describe(low: float, high: float, low_open: bool, infinite: str) -> str:
    """What :func:`number` allows, in words: "a finite number > 0", "a number in [0, 1]"."""
    if math.isfinite(low) and math.isfinite(high):
        return f"a number in {'(' if low_open else '['}{low:g}, {high:g}]"
    bound = f" {'>' if low_open else '>='} {low:g}" if math.isfinite(low) else ""
    return (f"a number{bound}, or inf ({infinite})" if infinite
            else f"a finite number{bound}")


def array(name: str, value, shape: tuple, meaning: str) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (None: any length on that axis).

    ``meaning`` says in words what the array is, for the message: "x, y, z in metres".
    About 3 us when it passes (``count_nonzero``, not ``.all()`` and its wrapper).
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers of shape {shape_text(shape)} ({meaning}), "
                         f"got {value!r}") from None
    if arr.shape != shape and (arr.ndim != len(shape) or any(
            n is not None and n != k for n, k in zip(shape, arr.shape))):
        raise ValueError(f"{name} must have shape {shape_text(shape)} ({meaning}), "
                         f"got shape {arr.shape}")
    if np.count_nonzero(np.isfinite(arr)) != arr.size:
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def shape_text(shape: tuple) -> str:
    """A shape as the messages print it, N for any length: (3,), (N, 5, 3)."""
    return "(" + ", ".join("N" if n is None else str(n) for n in shape) + \
        ("," if len(shape) == 1 else "") + ")"


def known_fields(kind: type, overrides: dict) -> None:
    """Every name in ``overrides`` is a field of the dataclass ``kind``."""
    unknown = set(overrides) - {f.name for f in dataclasses.fields(kind)}
    if unknown:
        raise ValueError(f"unknown field(s) of {kind.__name__}: {sorted(unknown)}")


def real_array(name: str, value, shape: tuple, meaning: str) -> np.ndarray:
    """:func:`array`, for real numbers only: strings ("0.5"), complex numbers and booleans
    are refused by their kind, which a cast to float read as numbers (dropping an imaginary
    part with only a ComplexWarning)."""
    try:
        kind = np.asarray(value).dtype.kind
    except (TypeError, ValueError):
        kind = "O"                          # ragged: array() names it
    words = {"U": "strings", "S": "bytes", "c": "complex numbers", "b": "booleans"}
    if kind in words:
        raise ValueError(f"{name} must be real numbers of shape {shape_text(shape)} "
                         f"({meaning}), got {words[kind]}: {value!r}")
    return array(name, value, shape, meaning)


def numba_threads_problem(environ) -> str | None:
    """What is wrong with ``NUMBA_NUM_THREADS`` in ``environ`` (None: unset, or a positive
    integer), said before numba is imported, whose import raises on it with no name."""
    value = environ.get("NUMBA_NUM_THREADS")
    if value is None or (value.strip().isdigit() and int(value) > 0):
        return None
    return (f"NUMBA_NUM_THREADS={value!r}: numba's thread count must be a positive integer "
            "(unset it for one per core)")
