"""Expected values computed independently of the package, shared by the tests.

* :func:`law4_matrix`, :func:`theorem2_deviation`: Theorem 2's error dynamics written from law (4)
  and (2), ``e(t) = expm(A t) e(0)`` with scipy;
* :func:`flights`, :func:`flight_state`: the ball under a constant force in a rectangle with
  restitution, event by event (each axis a parabola, the impact time the root of a quadratic,
  the normal velocity reversed and scaled by e, the tangential kept).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def law4_matrix(l1, l2, k1, k2):
    """``e' = A e`` for ``e = (q - y, dq - dy, q - qh, dq - vh)`` of one axis, from (4) and (2).

    ``ddq = sigma u = ddy + k1 (dy - vh) + k2 (y - qh)`` (sigma^2 = 1), ``vh = dq - e4``,
    ``qh = q - e3``; the observer ``dqh = vh + l1 (q - qh)``, ``dvh = sigma u + l2 (q - qh)``.
    """
    return np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-k2, -k1, k2, k1],
        [0.0, 0.0, -l1, 1.0],
        [0.0, 0.0, -l2, 0.0],
    ])


def error_states(r, j):
    return np.column_stack([r.q_inf[:, j] - r.y_inf[:, j], r.dq_inf[:, j] - r.dy_inf[:, j],
                            r.q_inf[:, j] - r.qhat[:, j], r.dq_inf[:, j] - r.vhat[:, j]])


def theorem2_deviation(r, gains, columns=4):
    """Largest ``|e(t) - expm(A t) e(0)|`` over the grid and both axes (first ``columns`` errors).

    On a uniform grid ``expm(A t_k) = expm(A h)^k`` (one ``expm`` per axis).
    """
    worst = 0.0
    h = np.diff(r.t)
    uniform = np.allclose(h, h[0], rtol=1e-12, atol=0.0)
    for j in (0, 1):
        E = error_states(r, j)
        A = law4_matrix(*gains.axis(j))
        if uniform:
            Phi = expm(A * h[0])
            pred = np.empty_like(E)
            pred[0] = E[0]
            for k in range(1, len(E)):
                pred[k] = Phi @ pred[k - 1]
        else:
            pred = np.array([expm(A * t) @ E[0] for t in r.t])
        worst = max(worst, float(np.abs(E - pred)[:, :columns].max()))
    return worst


EDGE_OF = (("L", "R"), ("B", "T"))


def first_hit(q, v, a, L):
    """Smallest t > 0 with q + v t + a t^2 / 2 on 0 or L (moving out), ``(t, side)``."""
    best = (np.inf, -1)
    for side, edge in ((0, 0.0), (1, L)):
        for t in np.roots([0.5 * a, v, q - edge]) if a != 0 else ([(edge - q) / v] if v != 0 else []):
            if abs(np.imag(t)) < 1e-300 and np.real(t) > 1e-12:
                t = float(np.real(t))
                vn = v + a * t
                if (vn > 0) == (side == 1) and vn != 0 and t < best[0]:
                    best = (t, side)
    return best


def flights(L, q0, v0, a, e, t_end):
    """The ball under the constant force ``a``, written independently: ``[(t, wall, vb, va)]``."""
    q, v, a = np.array(q0, float), np.array(v0, float), np.asarray(a, float)
    t, out = 0.0, []
    while True:
        hits = [first_hit(q[j], v[j], a[j], L[j]) for j in (0, 1)]
        j = int(np.argmin([h[0] for h in hits]))
        dt, side = hits[j]
        if t + dt > t_end:
            return out
        t += dt
        q, v = q + v * dt + 0.5 * a * dt * dt, v + a * dt
        q[j] = side * L[j]
        vb = v.copy()
        v[j] = -e * v[j]
        out.append((t, EDGE_OF[j][side], tuple(vb), tuple(v)))


def flight_state(L, q0, v0, a, past, t):
    """Position and velocity at ``t`` after the impacts ``past``: parabolas joined at the edges."""
    t0, q, v, a = 0.0, np.array(q0, float), np.array(v0, float), np.asarray(a, float)
    for te, wall, _, va in past:
        d = te - t0
        q = q + v * d + 0.5 * a * d * d
        j = 0 if wall in "LR" else 1
        q[j] = L[j] if wall in "RT" else 0.0
        t0, v = te, np.array(va)
    d = t - t0
    return q + v * d + 0.5 * a * d * d, v + a * d
