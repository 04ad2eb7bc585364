"""Checks of the arguments of public entry points: each passes a valid value through unchanged and refuses any
other with one line naming the argument, the value and what is allowed (``"<name> must be ..., got <value>"``)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

import numpy as np


def is_integer(value: Any) -> bool:
    """An int or a NumPy integer, but not a bool (``True`` is no count of anything)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def check_integer(value: Any, name: str, minimum: int = 0, none: bool = False, what: str = "") -> Any:
    """``value`` if it is an integer >= ``minimum`` (or ``None`` when ``none``), else a ValueError naming ``name``."""
    if (value is None and none) or (is_integer(value) and value >= minimum):
        return value
    allowed = f"an integer >= {minimum}{' or None' if none else ''}{f' ({what})' if what else ''}"
    raise ValueError(f"{name} must be {allowed}, got {value!r}")


def check_bool(value: Any, name: str, none: bool = False) -> Any:
    """``value`` if it is a bool (or ``None`` when ``none``), else a ValueError naming ``name``."""
    if (value is None and none) or isinstance(value, (bool, np.bool_)):
        return value
    raise ValueError(f"{name} must be True or False{' or None' if none else ''}, got {value!r}")


def check_number(value: Any, name: str, minimum: float | None = None, none: bool = False) -> Any:
    """``value`` if it is a finite real number (>= ``minimum`` when given), else a ValueError naming ``name``."""
    if value is None and none:
        return value
    number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if number and np.isfinite(value) and (minimum is None or value >= minimum):
        return value
    allowed = "a finite number" + (f" >= {minimum}" if minimum is not None else "") + (" or None" if none else "")
    raise ValueError(f"{name} must be {allowed}, got {value!r}")


def check_seed(seed: Any, name: str = "seed", below: int | None = None) -> Any:
    """A seed of NumPy's and Gymnasium's generators: ``None`` or an integer >= 0 (and < ``below`` when given:
    ``np.random.seed``, which SB3 calls, takes seeds below 2**32 only)."""
    if seed is None or (is_integer(seed) and 0 <= seed and (below is None or seed < below)):
        return seed
    allowed = "an integer >= 0" if below is None else f"an integer in 0..{below - 1}"
    raise ValueError(f"{name} must be None or {allowed}, got {seed!r}")


def check_probabilities(values: Any, name: str, n: int, what: str) -> np.ndarray:
    """``values`` as a float array if they are ``n`` finite probabilities >= 0 summing to 1, else a ValueError
    naming ``name`` and saying what each one is for (``what``)."""
    try:
        probs = np.asarray(tuple(values), dtype=np.float64)
    except (TypeError, ValueError):
        probs = np.full(0, np.nan)
    if probs.shape != (n,) or not np.isfinite(probs).all() or (probs < 0).any() or not np.isclose(probs.sum(), 1.0):
        raise ValueError(f"{name} must be {n} probabilities ({what}) summing to 1, got {values!r}")
    return probs


def integer(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in ``minimum..maximum``; anything else is a usage error naming the option
    (the CLI's options and the benchmarks' counts)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum or (maximum is not None and value > maximum):
            allowed = f">= {minimum}" if maximum is None else f"in {minimum}..{maximum}"
            raise argparse.ArgumentTypeError(f"must be an integer {allowed}, got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


def number(minimum: float, maximum: float | None = None) -> Callable[[str], float]:
    """An argparse type: a finite number in ``minimum..maximum``; anything else is a usage error naming the
    option (the benchmarks' probabilities and margins)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = None
        if value is None or not np.isfinite(value) or value < minimum or (maximum is not None and value > maximum):
            allowed = f">= {minimum:g}" if maximum is None else f"in [{minimum:g}, {maximum:g}]"
            raise argparse.ArgumentTypeError(f"must be a number {allowed}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse
