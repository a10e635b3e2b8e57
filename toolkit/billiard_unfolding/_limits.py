"""Costs known before the work: memory estimates and the range double precision resolves.

Every solver estimates what a run will hold in memory from its sizes (output points,
samples, scenarios) before it allocates anything, and refuses a run above
:data:`MEMORY_LIMIT` with :class:`ResourceLimitError`, naming the parameter, the estimate
and the limit.  The bytes per point are measured peaks (``tracemalloc``) of each solver
on the paper's example, rounded up.

:func:`check_fold_range` refuses a scenario whose unfolded positions double precision
cannot fold back to P to ``RESOLUTION`` times the shorter side: the fold of ``q_inf``
loses ``eps |q_inf|`` (``eps = 2^-52``), so every unfolded position the run can reach,
``|q_inf| <= max(|q_inf(0)|, |y_inf(0)| + |dy| T) + L`` (the closed form also checks
the positions it computed, ball and observer, so a large ``dq0`` or observer start is caught too), must satisfy
``eps |q_inf| <= RESOLUTION min(L)`` (a triangle: its diameter).  The copy index limit of
:data:`~billiard_unfolding.tables.MAX_COPY` is the same rule for one axis; this one also
covers tables whose sides differ by more than ``RESOLUTION / eps`` (about 4.5e6) and
references that travel past that many table lengths within the horizon.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np

__all__ = ["BYTES_PER", "MEMORY_LIMIT", "RESOLUTION", "ResourceLimitError", "check_fold_range", "check_memory",
           "fold_reach"]

#: the largest estimated memory of one run (bytes): 4 GiB, or half the machine's memory if less
MEMORY_LIMIT: int = 4 * 2**30
with contextlib.suppress(ValueError, OSError, AttributeError):  # no sysconf (Windows): 4 GiB
    MEMORY_LIMIT = min(MEMORY_LIMIT, os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2)

#: estimated bytes per unit of work, measured peaks rounded up: per output point of the
#: closed form (~270 B) and of the hybrid model (~620 B), per sample of a sampled run
#: (~840 B), per scenario row of a sweep before it runs (~1.3 KB) and in its table
BYTES_PER = {"exact point": 320, "hybrid point": 700, "sample": 900, "scenario": 2048}

#: the resolution a fold must keep, relative to the shorter table side (as ``MAX_COPY``)
RESOLUTION = 1e-9

_EPS = float(np.finfo(float).eps)


class ResourceLimitError(ValueError):
    """A run whose estimated cost is above the limit (refused before any work)."""


def _size(n: float) -> str:
    for unit, f in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= f:
            return f"{n / f:.3g} {unit}"
    return f"{n:.0f} B"


def check_memory(what: str, count: float, unit: str, hint: str = "") -> None:
    """Refuse ``count`` units of work (a key of :data:`BYTES_PER`) above :data:`MEMORY_LIMIT`.

    ``what`` names the parameter and its value (``"points = 100000000"``).

    Examples
    --------
    >>> check_memory("points = 1000", 1000, "exact point")
    >>> check_memory("points = 100000000", 1e8, "exact point")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    billiard_unfolding._limits.ResourceLimitError: points = 100000000 needs about 29.8 GiB of memory (estimate: \
320 B per exact point), more than the limit of ...
    """
    need = float(count) * BYTES_PER[unit]
    if need > MEMORY_LIMIT:
        most = int(MEMORY_LIMIT // BYTES_PER[unit])
        raise ResourceLimitError(
            f"{what} needs about {_size(need)} of memory (estimate: {BYTES_PER[unit]} B per {unit}), more than "
            f"the limit of {_size(MEMORY_LIMIT)} (at most {most:.3g} {unit}s)" + (f"; {hint}" if hint else ""))


def _sizes(table) -> np.ndarray:
    """Per axis, the size the fold must resolve: a box's sides, another table's diameter."""
    lengths = getattr(table, "lengths", None)
    return np.asarray(lengths, dtype=float) if lengths is not None else np.full(table.dim, float(table.scale))


def fold_reach(scenario, horizon: float | None = None) -> np.ndarray:
    """Per axis, a bound on ``|q_inf|`` over the run (the positions the fold must resolve)."""
    T = scenario.horizon if horizon is None else float(horizon)
    L = _sizes(scenario.table)
    ref = scenario.reference
    reach = np.abs(np.asarray(scenario.q0_inf, dtype=float))
    vel = getattr(ref, "velocity", None)
    if vel is not None:
        y0 = np.abs(np.asarray(ref.start, dtype=float))
        reach = np.maximum(reach, y0 + np.abs(np.asarray(vel, dtype=float)) * T)
    elif hasattr(ref, "y_inf"):  # any other reference: its largest value on the output grid
        y = np.abs(np.asarray(ref.y_inf(scenario.t), dtype=float)).reshape(-1, scenario.dim)
        if np.all(np.isfinite(y)):
            reach = np.maximum(reach, y.max(axis=0))
    return reach + L


def check_fold_range(scenario, horizon: float | None = None) -> None:
    """Refuse a scenario whose unfolded positions double precision cannot fold to ``RESOLUTION min(L)``.

    Examples
    --------
    >>> from billiard_unfolding import Table, paper_example
    >>> check_fold_range(paper_example())
    >>> check_fold_range(paper_example(horizon=1e8))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: horizon T = 1e+08 x reference speed |dy1| = ...
    """
    L = _sizes(scenario.table)
    res = RESOLUTION * float(L.min())
    reach = fold_reach(scenario, horizon)
    for j in range(scenario.dim):
        if _EPS * reach[j] <= res:
            continue
        most = res / _EPS
        T = scenario.horizon if horizon is None else float(horizon)
        v = getattr(scenario.reference, "velocity", None)
        fixed = abs(float(scenario.q0_inf[j])) + L[j]
        if L[j] > most:
            raise ValueError(
                f"table side L{j + 1} = {L[j]:g} is too long next to the other side {float(L.min()):g}: double "
                f"precision folds positions along it only to {_EPS * L[j]:.3g}, coarser than "
                f"{RESOLUTION:g} x the shorter side; the sides must satisfy max(L) <= {RESOLUTION / _EPS:.3g} "
                f"x min(L) (valid: L{j + 1} <= {most:.6g})")
        if fixed * _EPS > res:
            raise ValueError(
                f"the start (copy0 {scenario.copy0}, q_inf(0) = {np.asarray(scenario.q0_inf).tolist()}) lies too "
                f"far out along axis {j + 1}: "
                f"|q_inf{j + 1}| must stay <= {most:.6g} for the fold to resolve {RESOLUTION:g} x min(L)")
        vj = abs(float(v[j])) if v is not None else 0.0
        longest = (most - L[j] - abs(float(scenario.reference.start[j]))) / vj if vj > 0 else float("inf")
        raise ValueError(
            f"horizon T = {T:.6g} x reference speed |dy{j + 1}| = {vj:g} carries the unfolded position to "
            f"|q_inf{j + 1}| ~ {reach[j]:.3g}, where double precision folds it only to {_EPS * reach[j]:.3g}, "
            f"coarser than {RESOLUTION:g} x min(L) = {res:.3g}; valid: |q_inf{j + 1}| <= {most:.6g} "
            f"(T <= {longest:.6g} at this speed)")
