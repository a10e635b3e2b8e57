"""The numbers behind the figures of the tables beyond the rectangle (no drawing here)."""

from __future__ import annotations

import itertools

import numpy as np

from ..reference import free_ball_impacts
from ..scenario import Scenario
from ..tables import ReflectionTable
from ..torus import torus_map
from .exact import simulate_shape_exact
from .hybrid import simulate_shape_hybrid

__all__ = ["LINES", "TRACKING_GAINS", "TRIANGLES", "decay_fit", "line_unfolding", "shape_table", "torus_curve",
           "tracking_study"]

#: shape -> (line start in P, line velocity, duration) for the tiling and torus figures
LINES = {
    "equilateral": ((0.3, 0.2), (1.0, 0.43), 4.2),
    "right-isosceles": ((0.2, 0.1), (1.0, 0.37), 4.5),
    "30-60-90": ((0.4, 0.2), (1.0, 0.55), 5.0),
}
TRIANGLES = tuple(LINES)
#: gains with a simple dominant eigenvalue -1 per axis (observer s^2+3s+2, controller s^2+5s+6),
#: so the decay is a pure exponential with the predicted rate 1
TRACKING_GAINS = (3.0, 2.0, 5.0, 6.0)



def shape_table(name: str) -> ReflectionTable:
    """The triangle ``name`` with side (leg) 1, as the figures draw it."""
    from ..tables import make_shape

    return make_shape(name, 1.0)


def line_unfolding(table: ReflectionTable, q0, v, t_end: float, points: int = 4001) -> dict:
    """A straight line ``q0 + v t`` of P_inf, the copies it crosses and its fold into P.

    Returns ``t``, ``q_inf``, ``q`` (the fold), ``segments`` (index ranges of one copy each),
    ``copies`` (their ``(R, c)``) and ``impacts`` (ray-cast in P, independent of the fold).
    """
    t = np.linspace(0.0, t_end, points)
    q0, v = np.asarray(q0, dtype=float), np.asarray(v, dtype=float)
    x = q0 + t[:, None] * v
    q, R, c = table.fold_with_copy(x)
    key = np.round(np.concatenate([R.reshape(len(t), -1), c], axis=1), 9)
    cut = np.nonzero(np.any(np.diff(key, axis=0) != 0, axis=1))[0] + 1
    bounds = np.concatenate([[0], cut, [len(t)]])
    segments = [(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
    copies = [(R[a], c[a]) for a, _ in segments]
    return {"t": t, "q_inf": x, "q": q, "segments": segments, "copies": copies,
            "impacts": free_ball_impacts(table, q0, v, t_end)}


def torus_curve(table: ReflectionTable, q_inf, n: int = 60) -> dict:
    """The torus surface (a grid over the lattice cell) and a curve of P_inf on it."""
    B = table.lattice_basis
    s = np.linspace(0.0, 1.0, n)
    S1, S2 = np.meshgrid(s, s, indexing="ij")
    grid = np.stack([S1, S2], axis=-1) @ B.T
    return {"surface": torus_map(table, grid), "curve": torus_map(table, q_inf),
            "R": float(np.linalg.norm(B[:, 0]) / np.pi), "r": float(np.linalg.norm(B[:, 1]) / (2 * np.pi))}


def decay_fit(t, err, lo: float = 1e-10, hi: float = 1e-2) -> dict:
    """Least-squares slope of ``log(err)`` over the points with ``lo < err < hi``."""
    t, err = np.asarray(t), np.asarray(err)
    m = (err > lo) & (err < hi)
    if m.sum() < 3:
        return {"rate": float("nan"), "window": (float("nan"), float("nan"))}
    slope = np.polyfit(t[m], np.log(err[m]), 1)[0]
    return {"rate": float(-slope), "window": (float(t[m][0]), float(t[m][-1]))}


def tracking_study(scenario: Scenario) -> dict:
    """Hybrid and closed-form runs, the predicted decay rate and the fitted one."""
    hy = simulate_shape_hybrid(scenario)
    ex = simulate_shape_exact(scenario)
    return {"hybrid": hy, "exact": ex, "rate": scenario.decay_rate(),
            "fit": decay_fit(ex.t, ex.tracking_error_inf),
            "max_dev": float(np.max(np.abs(hy.q_inf - ex.q_inf)))}
