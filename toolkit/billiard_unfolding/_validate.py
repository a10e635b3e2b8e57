"""Argument checks shared by the package: every error names the parameter and its range."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["finite_number", "finite_vector", "positive", "restitution", "time_grid"]


def _real(name: str, value, what: str) -> float:
    """``value`` as a float; bools, strings and other non-numbers are refused."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what}, got {value!r}") from None


def finite_number(name: str, value: float) -> float:
    """Return ``value`` as a float if it is a finite number, else raise ``ValueError``."""
    v = _real(name, value, "a finite number")
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return v


def positive(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite and > 0, else raise ``ValueError``."""
    v = _real(name, value, "a finite number > 0")
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def restitution(value: float) -> float:
    """Return the restitution coefficient if it lies in (0, 1]."""
    e = _real("restitution e", value, "a number in (0, 1]")
    if not math.isfinite(e) or not 0.0 < e <= 1.0:
        raise ValueError(f"restitution e must be in (0, 1], got {value!r}")
    return e


def finite_vector(name: str, value: Sequence[float], size: int) -> np.ndarray:
    """Return ``value`` as a float array of length ``size`` with finite entries."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {size} finite numbers, got {value!r}") from None
    if arr.size != size:
        raise ValueError(f"{name} must have {size} components, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def time_grid(name: str, t, min_size: int = 2) -> np.ndarray:
    """Return ``t`` as a 1-D float array of finite, strictly increasing times ``>= 0``."""
    try:
        arr = np.array(t, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 1-D array of finite times, got {t!r}") from None
    if arr.ndim != 1 or arr.size < min_size:
        raise ValueError(f"{name} must be a 1-D array of at least {min_size} times, got shape {arr.shape}")
    bad = np.nonzero(~np.isfinite(arr))[0]
    if bad.size:
        raise ValueError(f"{name} must hold finite times; entry {int(bad[0])} is {arr[bad[0]]}")
    if arr[0] < 0.0:
        raise ValueError(f"{name} must start at t >= 0, got {arr[0]}")
    back = np.nonzero(np.diff(arr) <= 0.0)[0]
    if back.size:
        i = int(back[0])
        raise ValueError(f"{name} must be strictly increasing; entry {i + 1} ({arr[i + 1]}) "
                         f"is not after entry {i} ({arr[i]})")
    return arr
