"""The closed loop on any reflection table, in closed form in the unfolded space.

With ``u = R^T a`` each unfolded axis j is the rectangle's linear system
``z' = M_j z``, ``z = (q_inf_j, dq_inf_j, qh_j, vh_j, t, 1)`` (the matrix
:func:`billiard_unfolding.exact.axis_matrix`), so ``z(t) = expm(M_j t) z(0)``; the table
enters only through the fold back to P.  Impacts are the crossings of ``q_inf`` with the
mirror lines of the tiling: wherever the copy of two points of a 0.01 s grid differs, the
crossing of the edge the ball leaves its copy by is located with Brent's method on the
closed form (repeated for each edge crossed inside the interval, e.g. at a vertex).  A
mirror line crossed and crossed back within one 0.01 s interval (a graze) is not seen, as
in the rectangle's closed form; a crossing at the final time is not reported.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq

from ..exact import axis_matrix
from ..reference import FreeBallReference
from ..result import Impact, SimulationResult
from ..scenario import Scenario

__all__ = ["axis_matrices", "simulate_shape_exact"]


def axis_matrices(scenario: Scenario) -> np.ndarray:
    """``M_j`` for every axis, (n, 6, 6)."""
    y0, v = scenario.reference.start, scenario.reference.velocity
    return np.stack([axis_matrix(*scenario.gains.axis(j), y0[j], v[j]) for j in range(scenario.dim)])


def _z0(scenario: Scenario) -> np.ndarray:
    q0, dq0 = scenario.q0_inf, scenario.dq0_inf
    return np.array([[q0[j], dq0[j], scenario.qhat0[j], scenario.vhat0[j], 0.0, 1.0] for j in range(scenario.dim)])


def _states(Ms: np.ndarray, z0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(n, N, 6): ``expm(M_j t_k) z0_j`` on the uniform grid ``t = linspace(0, T, N)``.

    ``expm(M k h) = expm(M h)^k``, built by doubling (log2 N batched products).
    """
    h, n_t = float(t[1] - t[0]), len(t)
    out = np.empty((len(Ms), n_t, 6))
    for j, M in enumerate(Ms):
        P = np.empty((n_t, 6, 6))
        P[0] = np.eye(6)
        E, k = expm(M * h), 1
        while k < n_t:
            m = min(k, n_t - k)
            np.matmul(E, P[:m], out=P[k : k + m])
            k += m
            E = E @ E
        out[j] = P @ z0[j]
    return out


def simulate_shape_exact(scenario: Scenario, impacts: bool = True) -> SimulationResult:
    """Closed-form closed loop (e = 1) on the scenario's table.

    Examples
    --------
    >>> from billiard_unfolding import FreeBallReference, Scenario
    >>> from billiard_unfolding.tables import EquilateralTriangle
    >>> tri = EquilateralTriangle(1.0)
    >>> s = Scenario(tri, FreeBallReference(tri, [0.3, 0.2], [0.7, 0.3]), q0=[0.5, 0.5], horizon=30.0, points=301)
    >>> r = simulate_shape_exact(s)
    >>> bool(r.tracking_error[-1] < 1e-4), len(r.impacts) > 20
    (True, True)
    """
    if not isinstance(scenario.reference, FreeBallReference):
        raise ValueError("method 'exact' needs a free-ball reference (FreeBallReference); "
                         "use method 'hybrid' for any other reference")
    if scenario.restitution != 1.0:
        raise ValueError(f"method 'exact' is the elastic closed form (e = 1); restitution e = {scenario.restitution}: "
                         "use method 'hybrid'")
    table, t = scenario.table, scenario.t
    Ms, z0 = axis_matrices(scenario), _z0(scenario)
    Z = _states(Ms, z0, t)
    q_inf, dq_inf, qhat, vhat = (Z[:, :, i].T for i in range(4))
    a = np.stack([Z[j] @ Ms[j, 1] for j in range(scenario.dim)], axis=-1)
    q, R, c = table.fold_with_copy(q_inf)
    y_inf = scenario.y_inf(t)
    imp = _impacts(scenario, Ms, z0) if impacts else ()
    return SimulationResult(
        t=t, q=q, dq=np.einsum("kji,kj->ki", R, dq_inf), q_inf=q_inf, dq_inf=dq_inf,
        y=table.fold(y_inf), y_inf=y_inf, dy_inf=scenario.reference.dy_inf(t),
        u=np.einsum("kji,kj->ki", R, a), qhat=qhat, vhat=vhat, R=R, c=c, impacts=imp, method="exact", table=table,
    )


_TAYLOR = 16  # terms of expm(M d) z for d <= 0.01 s (the remainder is far below rounding)


def _series(Ms, Zk) -> np.ndarray:
    """``V[m] = M^m z_k / m!`` for every axis, columns q and dq: (_TAYLOR, n, 2)."""
    V = [Zk]
    for m in range(1, _TAYLOR):
        V.append(np.einsum("aij,aj->ai", Ms, V[-1]) / m)
    return np.array(V)[:, :, :2]


def _local(V, d: float) -> np.ndarray:
    """``(q_inf, dq_inf)`` per axis at ``d`` after the grid point: sum_m V[m] d^m."""
    return np.tensordot(d ** np.arange(_TAYLOR), V, axes=1)


def _impacts(scenario: Scenario, Ms, z0) -> tuple[Impact, ...]:
    """Mirror crossings of the closed form, carrying the copy from interval to interval."""
    table = scenario.table
    T = scenario.horizon
    tf = np.linspace(0.0, T, int(np.ceil(T / 0.01)) + 1)
    Z = _states(Ms, z0, tf)
    X = Z[:, :, 0].T
    _, Rf, cf = table.fold_with_copy(X)
    changed = np.nonzero(np.any(np.abs(np.diff(Rf, axis=0)) > 1e-9, axis=(1, 2))
                         | np.any(np.abs(np.diff(cf, axis=0)) > 1e-9 * table.scale, axis=1))[0]
    # the intervals where the copy changes, and the next ones (an interval can end on an edge)
    todo = sorted({int(k) for k in changed} | {int(k) + 1 for k in changed if k + 1 < len(tf) - 1})
    N, h = table.normals, table.offsets
    out_tol = 1e-12 * table.scale
    R, c = (np.asarray(a, dtype=float) for a in scenario.copy)
    out = []

    def impact(ti, j, dv):
        nonlocal R, c
        S, s = table.reflection(j)
        R_new, c_new = R @ S, R @ s + c
        out.append(Impact(float(ti), table.edge_names[j], tuple(R.T @ dv), tuple(R_new.T @ dv)))
        R, c = R_new, c_new

    for k in todo:
        t_lo, t_hi = tf[k], tf[k + 1]
        V = _series(Ms, Z[:, k])
        for _ in range(4 * table.fold_bound + 4):
            viol = N @ (R.T @ (X[k + 1] - c)) - h
            crossing = []
            for i in np.nonzero(viol > out_tol)[0]:
                def f(tt, i=i, R=R, c=c, V=V, t0=tf[k]):
                    return N[i] @ (R.T @ (_local(V, tt - t0)[:, 0] - c)) - h[i]

                ti = t_lo if f(t_lo) >= 0 else brentq(f, t_lo, t_hi, xtol=1e-15, rtol=1e-15, maxiter=200)
                crossing.append((ti, int(i)))
            if not crossing:
                break
            ti, i = min(crossing)
            dv = _local(V, ti - tf[k])[:, 1]
            if sum(tj - ti < 1e-9 for tj, _ in crossing) == 1:
                impact(ti, i, dv)
                t_lo = ti
                continue
            # a vertex: all its mirrors at once.  The copy just past it by the greedy fold (each
            # reflection about a violated edge removes one mirror, so this is a shortest word)
            t_past = ti + 1e-7
            p = R.T @ (_local(V, t_past - tf[k])[:, 0] - c)
            for _ in range(table.fold_bound + 2):
                vj = N @ p - h
                j = int(np.argmax(vj))
                if vj[j] <= out_tol:
                    break
                S, s = table.reflection(j)
                p = S @ p + s
                impact(ti, j, dv)
            t_lo = min(t_past, t_hi)
    out.sort(key=lambda m: m.time)
    # a crossing at the final time is not reported (as by the hybrid model, where it is no event)
    return tuple(m for m in out if m.time < T * (1 - 1e-12))
