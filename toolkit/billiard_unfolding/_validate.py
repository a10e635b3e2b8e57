"""Argument checks shared by the package: every error names the parameter and its range."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence

import numpy as np

__all__ = ["finite_number", "finite_vector", "has_bool", "nonnegative", "positive", "positive_or_inf", "restitution",
           "time_grid", "writable_dir", "writable_file"]


def has_bool(value) -> bool:
    """True if ``value`` is a boolean or holds one (``True`` is not a number here, though Python counts it as 1)."""
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype == bool or (value.dtype == object and any(has_bool(v) for v in value.flat))
    if isinstance(value, (list, tuple)):
        return any(has_bool(v) for v in value)
    return False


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


def nonnegative(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite and >= 0 (numpy scalars too; not a bool)."""
    v = _real(name, value, "a finite number >= 0")
    if not math.isfinite(v) or v < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def positive_or_inf(name: str, value: float) -> float:
    """Return ``value`` as a float if it is > 0 (``inf`` allowed: none), else raise ``ValueError``."""
    v = _real(name, value, "a number > 0 (inf for none)")
    if math.isnan(v) or v <= 0.0:
        raise ValueError(f"{name} must be > 0 (inf for none), got {value!r}")
    return v


def restitution(value: float) -> float:
    """Return the restitution coefficient if it lies in (0, 1]."""
    e = _real("restitution e", value, "a number in (0, 1]")
    if not math.isfinite(e) or not 0.0 < e <= 1.0:
        raise ValueError(f"restitution e must be in (0, 1], got {value!r}")
    return e


def finite_vector(name: str, value: Sequence[float], size: int) -> np.ndarray:
    """Return ``value`` as a float array of length ``size`` with finite entries (no booleans)."""
    if has_bool(value):
        raise ValueError(f"{name} must be {size} finite numbers, got {value!r} (a boolean is not a number)")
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


def writable_file(name: str, path, suffixes: Sequence[str] | None = None):
    """``path`` as a :class:`~pathlib.Path` that can be written, checked before any work.

    Its suffix must be one of ``suffixes`` (lower case, with the dot) when given; it must
    not be a directory; its directory must exist or be creatable and accept a file (probed
    with a temporary file; directories the probe created are removed again).
    """
    from pathlib import Path

    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise ValueError(f"{name} must end in {' or '.join(suffixes)}, got {p.name!r}")
    if p.is_dir():
        raise ValueError(f"{name} {str(p)!r} is a directory; give a file name")
    if p.exists():
        try:
            with open(p, "ab"):
                pass
        except OSError as exc:
            raise ValueError(f"{name} {str(p)!r} is not writable: {exc.strerror or exc}") from None
        return p
    writable_dir(name, p.parent)
    return p


def writable_dir(name: str, path):
    """``path`` as a :class:`~pathlib.Path` of a directory that exists or can be created and written.

    Probed by creating the missing directories and a temporary file in it; what the probe
    created is removed again.
    """
    import tempfile
    from pathlib import Path

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{name} {str(p)!r} is not a directory")
    created = []
    probe = p.absolute()
    missing = []
    while not probe.exists() and probe.parent != probe:
        missing.append(probe)
        probe = probe.parent
    try:
        for d in reversed(missing):
            d.mkdir()
            created.append(d)
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as exc:
        raise ValueError(f"{name} {str(p)!r} is not writable: {exc.strerror or exc}") from None
    finally:
        for d in reversed(created):
            with contextlib.suppress(OSError):
                d.rmdir()
    return p
