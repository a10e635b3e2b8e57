"""The closed loop in the unfolded plane, in closed form, on a box in any dimension.

The paper's rectangle is the 2-D box; a box's faces are along the axes, so every axis j
below is one axis of the box (n of them).  The other tables have their own closed form
(the last section of this module), which :func:`simulate_exact` calls for them.

In P_inf the plant is ``ddq_inf = sigma u`` (2) and controller (4) applies
``u = sigma w`` with ``w = ddy + k1 (dy - vh) + k2 (y - qh)``; with ``sigma^2 = 1`` the
loop is linear.  For the free-ball reference ``y_inf = y0 + v t`` each axis is the
time-invariant system ``z' = M z`` in ``z = (q, dq, qh, vh, t, 1)``, so
``z(t) = expm(M t) z(0)``.  The result is folded back to P.

How it is evaluated, at a cost linear in the number of output points for any grid:
the states at anchors ``tau_m = t_0 + m H`` (``H = 1 / (2 |A|)``, ``A`` the 4x4 block of
``M`` without the reference; a few anchors per second for the paper's gains) are powers
of ``expm(M H)`` applied to ``z(t_0)``; between anchors ``z`` is its Taylor series (``NT``
terms, remainder below rounding because ``|A H| <= 1/2``), evaluated at the output times
by Horner's rule.  On a uniform grid (the scenario's own grid) the states are
``E^k z(0)`` with ``E = expm(M h)``, the powers cached (sweeps) and applied in blocks.

Impacts are the crossings of ``q_inf_j`` with the lattice lines ``k L_j``, from the
closed form: each anchor interval is split where ``dq_inf_j`` changes sign (a bound on the
Taylor series proves most intervals monotone; in the others the series of ``dq`` is
sampled on 32 sub-intervals and each sign change refined by Newton), and on each piece
every lattice line between the end values is a crossing, located by safeguarded Newton
on the series.  Several crossings within one output interval are all found, whatever the
grid.  Impacts lie in ``[t_0, t_end)``: one exactly at the end of the grid belongs to a
longer run.

**Starts on an edge** (the same rule as :func:`~billiard_unfolding.simulate_hybrid`): a
ball that starts on an edge of P (``q_j = 0`` or ``q_j = L_j``) moving out of P along
that axis has an impact at ``t = 0``; moving in or along the edge it has none.  At a
corner each axis follows the rule on its own.  Two crossings of different axes at the
same point (a corner) are recorded like the hybrid model records them: both entries
carry the velocity before and after both reflections.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq

from ._limits import RESOLUTION, check_fold_range, check_memory
from ._validate import time_grid
from .reference import FreeBallReference
from .result import Impact, SimulationResult
from .scenario import Scenario
from .tables import Box

__all__ = ["MAX_ANCHORS", "axis_matrix", "simulate_exact"]

#: Taylor terms between anchors (|A H| <= 1/2: the remainder is far below rounding)
NT = 20
#: at most this many anchors (a horizon longer than ``MAX_ANCHORS * H`` is refused)
MAX_ANCHORS = 20_000_000
#: anchors processed at once (bounds the memory of the Taylor coefficients)
_BLOCK = 4096
#: a uniform grid is evaluated in blocks of this many powers of ``expm(M h)`` (cached)
_UNIFORM_BLOCK = 4096


def axis_matrix(l1: float, l2: float, k1: float, k2: float, y0: float, v: float) -> np.ndarray:
    """The 6x6 matrix ``M`` of one axis, state ``(q, dq, qh, vh, t, 1)``."""
    w = np.array([0.0, 0.0, -k2, -k1, k2 * v, k1 * v + k2 * y0])  # w = k1 (v - vh) + k2 (y0 + v t - qh)
    M = np.zeros((6, 6))
    M[0, 1] = 1.0
    M[1] = w
    M[2, 0], M[2, 2], M[2, 3] = l1, -l1, 1.0
    M[3] = w
    M[3, 0] += l2
    M[3, 2] -= l2
    M[4, 5] = 1.0
    return M


@lru_cache(maxsize=256)
def _propagator(M_bytes: bytes, h: float) -> np.ndarray:
    """``expm(M h)``, cached: scenarios that share gains and reference share it (sweeps)."""
    M = np.frombuffer(M_bytes).reshape(6, 6)
    return expm(M * h)


@lru_cache(maxsize=64)
def _powers(M_bytes: bytes, h: float, n: int) -> np.ndarray:
    """``[expm(M h k)]`` for k < n: (n, 6, 6), cached.

    Built by doubling (log2 n batched products).  Scenarios that differ only in their
    initial state (a sweep over initial conditions) reuse it: their run is one product.
    """
    E = _propagator(M_bytes, h)
    out = np.empty((n, 6, 6))
    out[0] = np.eye(6)
    k = 1
    while k < n:
        m = min(k, n - k)
        np.matmul(E, out[:m], out=out[k : k + m])
        k += m
        E = E @ E
    out.setflags(write=False)
    return out


def _orbit(M: np.ndarray, z0: np.ndarray, h: float, n: int) -> np.ndarray:
    """``[expm(M h k) z0]`` for k < n: (n, 6), by doubling on vectors (O(n) memory)."""
    if n <= 4096:
        return (_powers(np.ascontiguousarray(M).tobytes(), h, n).reshape(-1, 6) @ z0).reshape(n, 6)
    out = np.empty((n, 6))
    out[0] = z0
    E = _propagator(np.ascontiguousarray(M).tobytes(), h)
    k = 1
    while k < n:
        m = min(k, n - k)
        np.matmul(out[:m], E.T, out=out[k : k + m])
        k += m
        E = E @ E
    return out


@lru_cache(maxsize=256)
def _axis_matrices(gains: bytes, start: bytes, velocity: bytes) -> np.ndarray:
    """``M`` of every axis (n, 6, 6), cached per gains (``Gains.vector`` order) and reference."""
    g, y0, v = np.frombuffer(gains), np.frombuffer(start), np.frombuffer(velocity)
    n = y0.size
    Ms = np.stack([axis_matrix(g[2 * j], g[2 * j + 1], g[2 * n + 2 * j], g[2 * n + 2 * j + 1], y0[j], v[j])
                   for j in range(n)])
    Ms.setflags(write=False)
    return Ms


@lru_cache(maxsize=256)
def _taylor_matrices(M_bytes: bytes) -> np.ndarray:
    """``[M^n / n!]`` for n < NT, transposed and stacked: (6, NT * 6), cached per M.

    ``z @ K`` gives every Taylor coefficient of ``expm(M d) z`` at once.
    """
    M = np.frombuffer(M_bytes).reshape(6, 6)
    T = [np.eye(6)]
    for k in range(1, NT):
        T.append(T[-1] @ M / k)
    K = np.concatenate([t.T for t in T], axis=1)
    K.setflags(write=False)
    return K


def _anchor_step(Ms: np.ndarray) -> float:
    """``H`` with ``|A H|_inf <= 1/2`` for both axes (``A = M[:4, :4]``), at most 1 s."""
    a = max(float(np.abs(M[:4, :4]).sum(axis=1).max()) for M in Ms)
    return min(1.0, 0.5 / a) if a > 0 else 1.0


def _check_span(Ms: np.ndarray, t0: float, t1: float) -> int:
    """Number of anchors on ``[t0, t1]``; ``ValueError`` naming the horizon past :data:`MAX_ANCHORS`."""
    H = _anchor_step(Ms)
    n = max(1.0, np.ceil((t1 - t0) / H))
    if n > MAX_ANCHORS or t1 + H == t1:
        raise ValueError(
            f"horizon T = {t1:.6g} is too long for the closed form with these gains: it needs "
            f"{n:.3g} Taylor anchors {H:.3g} s apart, at most {MAX_ANCHORS:.0e} "
            f"(T <= {t0 + MAX_ANCHORS * H:.6g}); shorten the horizon"
        )
    return int(n)


class _Series:
    """The closed form of every axis on ``[t0, t1]``: anchors and their Taylor series."""

    def __init__(self, Ms: np.ndarray, z0s: np.ndarray, t0: float, t1: float):
        self.Ms, self.t0, self.t1 = Ms, t0, t1
        span = t1 - t0
        self.H = H = _anchor_step(Ms)
        n = _check_span(Ms, t0, t1)
        self.n = n
        zs = [expm(M * t0) @ z for M, z in zip(Ms, z0s, strict=True)] if t0 != 0.0 else list(z0s)
        # anchor states (n + 1, 6) per axis; the last anchor is t1 itself
        self.Z = np.stack([_orbit(M, z, H, n + 1) for M, z in zip(Ms, zs, strict=True)])
        # the last anchor is t1: the series of anchor n - 1 there (not another expm)
        self.h = np.full(n, H)
        self.h[-1] = span - (n - 1) * H
        for a in range(len(Ms)):
            c = self.coefficients(n - 1, n, (a,))[a][:, 0]  # (NT, 6)
            self.Z[a, n] = (c * (self.h[-1] ** np.arange(NT))[:, None]).sum(axis=0)
        if not np.all(np.isfinite(self.Z)):
            raise ValueError(
                "the closed-form state is not finite (float overflow): the velocities, gains or "
                f"horizon T = {t1:.6g} are too large for double precision"
            )

    def coefficients(self, lo: int, hi: int, axes=None) -> np.ndarray:
        """Taylor coefficients ``M^n z_m / n!`` of anchors ``lo:hi``: (n, NT, hi - lo, 6)."""
        axes = range(len(self.Ms)) if axes is None else axes
        C = np.empty((len(self.Ms), NT, hi - lo, 6))
        for a in axes:
            K = _taylor_matrices(np.ascontiguousarray(self.Ms[a]).tobytes())
            C[a] = (self.Z[a, lo:hi] @ K).reshape(hi - lo, NT, 6).transpose(1, 0, 2)
        return C

    def qdq(self, lo: int, hi: int, a: int) -> tuple[np.ndarray, np.ndarray]:
        """Taylor coefficients of ``q`` and ``dq`` only (rows: anchors ``lo:hi``): two (B, NT)."""
        K = _taylor_matrices(np.ascontiguousarray(self.Ms[a]).tobytes())
        C = self.Z[a, lo:hi] @ K.reshape(6, NT, 6)[:, :, :2].reshape(6, 2 * NT)
        C = C.reshape(hi - lo, NT, 2)
        return C[:, :, 0], C[:, :, 1]

    def states(self, t: np.ndarray) -> np.ndarray:
        """``z(t_k)`` of every axis: (n, N, 6), by Horner on the series of each point's anchor."""
        m = np.clip(np.floor((t - self.t0) / self.H).astype(np.int64), 0, self.n - 1)
        d = t - (self.t0 + m * self.H)
        out = np.empty((len(self.Ms), t.size, 6))
        for c0 in range(0, t.size, 8192):  # chunks that stay in cache
            c1 = min(c0 + 8192, t.size)
            mc = m[c0:c1]  # sorted (t is increasing): unique anchors without a sort
            new_anchor = np.concatenate([[True], mc[1:] != mc[:-1]])
            u, inv = mc[new_anchor], np.cumsum(new_anchor) - 1
            dc = d[c0:c1, None]
            for a in range(len(self.Ms)):
                K = _taylor_matrices(np.ascontiguousarray(self.Ms[a]).tobytes())
                C = (self.Z[a, u] @ K).reshape(u.size, NT, 6)
                acc = C[inv, NT - 1]
                for k in range(NT - 2, -1, -1):
                    acc *= dc
                    acc += C[inv, k]
                out[a, c0:c1] = acc
        return out


def _states(Ms: np.ndarray, z0s: np.ndarray, t: np.ndarray, uniform: bool) -> np.ndarray:
    """``z(t_k)`` of every axis for a grid ``t`` starting at or after 0: (n, N, 6)."""
    if t.size == 1:
        return np.stack([expm(M * t[0]) @ z for M, z in zip(Ms, z0s, strict=True)])[:, None]
    if uniform and t[0] == 0.0:
        # z_k = E^k z0 with E = expm(M h), E^k cached per (M, h, N); on a long grid in two
        # levels: block starts E^(B b) z0, then the cached E^k (k < B) within each block
        h = float(t[1] - t[0])
        out = np.empty((len(Ms), t.size, 6))
        B = min(t.size, _UNIFORM_BLOCK)
        nb = -(-t.size // B)
        for a in range(len(Ms)):
            Phi = _powers(np.ascontiguousarray(Ms[a]).tobytes(), h, B)  # (B, 6, 6)
            starts = _orbit(Ms[a], z0s[a], h * B, nb) if nb > 1 else z0s[a][None]
            full = (Phi.reshape(-1, 6) @ starts.T).reshape(B, 6, nb).transpose(2, 0, 1).reshape(-1, 6)
            out[a] = full[: t.size]
        return out
    return _Series(Ms, z0s, float(t[0]), float(t[-1])).states(t)


#: the closed form's positions must agree with Theorem 2 to this fraction of the shorter side
PRECISION = 1e-8


@lru_cache(maxsize=512)
def _error_propagator(A_bytes: bytes, t: float) -> np.ndarray:
    """``expm(A t)`` of the 4x4 error dynamics of Theorem 2, cached (sweeps share gains and grids)."""
    return expm(np.frombuffer(A_bytes).reshape(4, 4) * t)


def _theorem2_gap(Ms: np.ndarray, z0s: np.ndarray, t: np.ndarray, Z: np.ndarray, ref) -> float:
    """An estimate of the closed form's error: its positions against Theorem 2's error dynamics.

    ``e = (q - y, dq - v, qh - y, vh - v)`` obeys ``e' = A e`` (``A = M[:4, :4]``), so
    ``e(t) = expm(A t) e(0)``: computed in ``e`` it stays as small as ``e`` (no reference
    growth), an independent value of what the closed form holds in ``z``.  Checked at the
    middle and the last output time; the largest gap of ``q`` and ``qh`` over both axes.
    """
    gap = 0.0
    for k in sorted({t.size // 2, t.size - 1}):
        for a in range(len(Ms)):
            y0, v = float(ref.start[a]), float(ref.velocity[a])
            A = np.ascontiguousarray(Ms[a, :4, :4])
            e = _error_propagator(A.tobytes(), float(t[k])) @ (z0s[a, :4] - (y0, v, y0, v))
            y = y0 + v * t[k]
            gap = max(gap, abs(Z[a, k, 0] - y - e[0]), abs(Z[a, k, 2] - y - e[2]))
    return float(gap)


def _checked_precision(scenario: Scenario, Ms, z0s, t, Z, uniform: bool) -> np.ndarray:
    """``Z`` if double precision folds it and it agrees with Theorem 2, else ``ValueError``.

    Every unfolded position of the run (ball and observer) must lie where the fold keeps
    ``RESOLUTION min(L)`` (see :func:`~billiard_unfolding._limits.check_fold_range`), and
    the positions must agree with :func:`_theorem2_gap` to ``PRECISION min(L)``.  Powers of
    ``expm(M h)`` on a long uniform step lose precision first: then the anchors' series is
    evaluated instead and checked again.
    """
    L = scenario.table.lengths
    most = RESOLUTION * float(L.min()) / np.finfo(float).eps
    reach = np.abs(Z[:, :, [0, 2]]).max(axis=(1, 2)) + L
    for j in range(scenario.dim):
        if reach[j] > most:
            raise ValueError(
                f"the run reaches |q_inf{j + 1}| = {reach[j]:.3g} (ball or observer; from dq0, qhat0, vhat0 or the "
                f"gains), beyond |q_inf{j + 1}| <= {most:.6g}, where double precision folds positions to "
                f"{RESOLUTION:g} x min(L)")
    ref = scenario.reference
    tol = PRECISION * float(L.min())
    gap = _theorem2_gap(Ms, z0s, t, Z, ref)
    if gap > tol and uniform:  # powers of expm(M h) lost precision on a long step: the anchors' series
        Z = _Series(Ms, z0s, float(t[0]), float(t[-1])).states(t)
        gap = _theorem2_gap(Ms, z0s, t, Z, ref)
    if not gap <= tol:
        raise ValueError(
            f"horizon T = {t[-1]:.6g} is too long for the closed form in double precision here: its positions "
            f"differ from Theorem 2's error dynamics by {gap:.3g}, more than {PRECISION:g} x min(L) = {tol:.3g}; "
            "shorten the horizon or use method 'hybrid'")
    return Z


def simulate_exact(scenario: Scenario, t=None, impacts: bool | str = True) -> SimulationResult:
    """Closed-form closed loop for a free-ball reference with e = 1.

    Parameters
    ----------
    scenario : Scenario
        Must have a :class:`FreeBallReference` and ``restitution == 1``.
    t : optional output grid (default ``scenario.t``): finite, increasing, ``t[0] >= 0``.
    impacts : locate the impacts (crossings of the lattice lines, from the closed form);
        ``"count"``: only their number, in ``info["impact_count"]`` (sweeps).

    Examples
    --------
    >>> from billiard_unfolding import paper_example
    >>> r = simulate_exact(paper_example(horizon=30.0, points=301))
    >>> bool(r.tracking_error[-1] < 1e-4), len(r.impacts) > 5
    (True, True)
    >>> from billiard_unfolding import shape_example
    >>> r = simulate_exact(shape_example("equilateral", horizon=30.0, points=301))
    >>> bool(r.tracking_error[-1] < 1e-4), len(r.impacts) > 20
    (True, True)
    """
    if not isinstance(scenario.table, Box):
        if t is not None:
            raise ValueError("an output grid t other than the scenario's is an option of the boxes' closed form")
        check_memory(f"points = {scenario.points}", scenario.points, "exact point", "use fewer output points")
        check_fold_range(scenario)
        r = _simulate_reflection_exact(scenario, impacts=bool(impacts))
        if impacts == "count":
            r.info["impact_count"] = len(r.impacts)
        return r
    ref = scenario.reference
    if not isinstance(ref, FreeBallReference):
        raise ValueError(
            f"method 'exact' needs a FreeBallReference (a straight line in P_inf) as scenario.reference, got "
            f"{type(ref).__name__}; use method 'hybrid' for other references"
        )
    if not (isinstance(impacts, (bool, np.bool_)) or (isinstance(impacts, str) and impacts == "count")):
        raise ValueError(f"impacts must be True, False or 'count', got {impacts!r}")
    if scenario.restitution != 1.0:
        raise ValueError("method 'exact' needs restitution e = 1; use method 'hybrid' for e < 1")
    table = scenario.table
    uniform = False
    n_points = scenario.points if t is None else (len(t) if hasattr(t, "__len__") else np.size(t))
    check_memory(f"points = {n_points}", n_points, "exact point", "use fewer output points")
    if t is None:
        t, uniform = scenario.t, True
    else:
        t = time_grid("t (output grid)", t, min_size=1)
    q0, dq0 = scenario.q0_inf, scenario.dq0_inf
    Ms = _axis_matrices(scenario.gains.vector().tobytes(), ref.start.tobytes(), ref.velocity.tobytes())
    n = scenario.dim
    z0s = np.array([[q0[j], dq0[j], scenario.qhat0[j], scenario.vhat0[j], 0.0, 1.0] for j in range(n)])
    _check_span(Ms, float(t[0]), float(t[-1]))
    check_fold_range(scenario, float(t[-1]))
    Z = _states(Ms, z0s, t, uniform)  # (n, N, 6)
    imp: tuple[Impact, ...] = ()
    info = {}
    if not np.all(np.isfinite(Z)):
        raise ValueError(
            "the closed-form state is not finite (float overflow): the velocities, gains or "
            f"horizon T = {t[-1]:.6g} are too large for double precision"
        )
    if impacts == "count":
        info["impact_count"] = _count(scenario, _Series(Ms, z0s, float(t[0]), float(t[-1]))) if t.size > 1 else 0
    elif impacts and t.size > 1:
        imp = _impacts(scenario, _Series(Ms, z0s, float(t[0]), float(t[-1])))
    Z = _checked_precision(scenario, Ms, z0s, t, Z, uniform)
    q_inf, dq_inf, qhat, vhat = (Z[:, :, i].T for i in range(4))
    w = np.column_stack([Z[a] @ Ms[a, 1] for a in range(n)])  # unfolded acceleration of each axis
    L = table.lengths
    m4 = np.mod(q_inf, 2.0 * L)  # fold and sigma from one mod (Table.fold / Table.sigma)
    sigma = np.where(m4 <= L, 1.0, -1.0)
    y_inf = ref.y_inf(t)
    return SimulationResult(
        t=t,
        q=L - np.abs(m4 - L),
        dq=sigma * dq_inf,
        q_inf=q_inf,
        dq_inf=dq_inf,
        y=L - np.abs(np.mod(y_inf, 2.0 * L) - L),
        y_inf=y_inf,
        dy_inf=ref.dy_inf(t),
        u=sigma * w,
        qhat=qhat,
        vhat=vhat,
        impacts=imp,
        contact=np.zeros((t.size, n), dtype=int),
        method="exact",
        info=info,
        R=sigma[:, :, None] * np.eye(n),
        c=q_inf - sigma * (L - np.abs(m4 - L)),
        table=table,
        owned=True,
    )


def start_impacts(q0, dq0, lengths, tol=(0.0, 0.0)) -> list[tuple[int, int]]:
    """The impacts at ``t = 0`` of a ball that starts on an edge: ``[(axis, side)]``.

    The rule shared by both solvers: on an edge of P (``q_j = 0``, side 0, or
    ``q_j = L_j``, side 1) and moving out of P along that axis: an impact at t = 0;
    moving in or along the edge: none.  ``tol``: per axis, the distance that counts as on
    the edge (the closed form's rounding of the lines).
    """
    out = []
    for j in range(len(lengths)):
        if q0[j] <= tol[j] and dq0[j] < 0.0:
            out.append((j, 0))
        elif q0[j] >= lengths[j] - tol[j] and dq0[j] > 0.0:
            out.append((j, 1))
    return out


def _edge_line(q0: float, L: float, copy: int, tol: float = 0.0) -> int | None:
    """Index ``k`` of the lattice line ``k L`` an edge start sits on (None: not on an edge)."""
    if q0 <= tol:
        return copy + (copy % 2)
    if q0 >= L - tol:
        return copy + 1 - (copy % 2)
    return None


def _polyval(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rows ``c`` (n, K) of coefficients (ascending) at ``s`` (n,)."""
    return _polyval_t(np.ascontiguousarray(c.T), s)


def _polyval_t(ct: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Columns ``ct`` (K, n) of coefficients (ascending) at ``s`` (n,)."""
    acc = ct[-1].copy()
    for k in range(ct.shape[0] - 2, -1, -1):
        acc *= s
        acc += ct[k]
    return acc


def _solve(c: np.ndarray, target: np.ndarray, lo: np.ndarray, hi: np.ndarray, sgn: np.ndarray,
           s: np.ndarray, tol_f: np.ndarray) -> np.ndarray:
    """Roots of ``poly_i(s) = target_i`` bracketed in ``[lo_i, hi_i]`` (``sgn_i`` = slope sign).

    ``c`` (n, K): ascending coefficients per row; safeguarded Newton from ``s``: a step
    that leaves the bracket is a bisection.
    """
    ct = np.ascontiguousarray(c.T)
    dct = ct[1:] * np.arange(1, ct.shape[0])[:, None]
    lo, hi = lo.copy(), hi.copy()
    for _ in range(60):
        f = sgn * (_polyval_t(ct, s) - target)
        fp = sgn * _polyval_t(dct, s)
        past = f > 0
        hi = np.where(past, s, hi)
        lo = np.where(past, lo, s)
        s_new = s - f / np.where(fp > 0, fp, 1.0)
        bad = (fp <= 0) | (s_new < lo) | (s_new > hi)
        s_new = np.where(bad, 0.5 * (lo + hi), s_new)
        done = (np.abs(s_new - s) <= 1e-15) | (np.abs(f) <= tol_f)
        s = s_new
        if done.all():
            break
    return s


#: sub-grid on which the series of dq is sampled in intervals not proven monotone
_SUB = np.linspace(0.0, 1.0, 33)
_SUB_V = _SUB[None, :] ** np.arange(NT)[:, None]  # (NT, 33)


def _dq_roots_grid(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sign changes in (0, 1) of the rows of ``b`` (series of dq, ascending): (row, root) arrays.

    Each row is sampled on 32 sub-intervals (``|A H| <= 1/2`` keeps dq smooth on that
    scale); a sign change is refined by safeguarded Newton.  A pair of roots inside one
    sub-interval (dq dipping through zero and back within 1/32 of an anchor interval, a
    near-grazing turn) is not split; the ball's excursion there is below that scale.
    """
    D = b @ _SUB_V  # (F, 33)
    sg = np.sign(D)
    zero_r, zero_c = np.nonzero(sg[:, 1:-1] == 0)
    zero_c = zero_c + 1
    # a sign change between sub-points (zeros at sub-points are roots themselves)
    left = sg[:, :-1]
    right = sg[:, 1:]
    br_r, br_c = np.nonzero(left * right < 0)
    rows = np.concatenate([zero_r, br_r])
    if br_r.size:
        lo, hi = _SUB[br_c], _SUB[br_c + 1]
        sgn = right[br_r, br_c]
        scale = np.abs(b[br_r]).sum(axis=1)
        r = _solve(b[br_r], np.zeros(br_r.size), lo, hi, sgn, 0.5 * (lo + hi),
                   8 * np.finfo(float).eps * scale)
    else:
        r = np.empty(0)
    roots = np.concatenate([_SUB[zero_c], r])
    keep = (roots > 0.0) & (roots < 1.0)
    return rows[keep], roots[keep]


def _snap(q: np.ndarray, L: float, tol: float) -> np.ndarray:
    """``q`` with the values within ``tol`` of a line ``k L`` set to ``k L``."""
    k = np.round(q / L)
    return np.where(np.abs(q - k * L) <= tol, k * L, q)


def _line_tol(ser: _Series, j: int, L: float) -> float:
    """Distance from a line ``k L`` of axis ``j`` that counts as on it (rounding of the closed form)."""
    return 64 * np.finfo(float).eps * max(L, float(np.abs(ser.Z[j, :, 0]).max()))


def _crossings(ser: _Series, j: int, L: float, exclude_first: int | None, locate: bool = True):
    """Crossings of axis ``j`` with the lines ``k L`` in ``(t0, t1]``: arrays (time, k, dir).

    With ``locate=False`` only their number.
    """
    times, lines, dirs = [], [], []
    n_total = 0
    snap_tol = _line_tol(ser, j, L)
    first = True
    for lo in range(0, ser.n, _BLOCK):
        hi = min(lo + _BLOCK, ser.n)
        cq, cdq = ser.qdq(lo, hi, j)  # (B, NT)
        h = ser.h[lo:hi]
        powers = h[:, None] ** np.arange(NT)[None, :]
        a = cq * powers  # q(s) = sum a_k s^k, s = (t - tau_m) / h_m in [0, 1]
        b = cdq * powers  # dq in the same variable
        # monotone where |dq(0)| exceeds the sum of the other terms of its series
        free = np.abs(b[:, 0]) > np.abs(b[:, 1:]).sum(axis=1)
        # pieces: (interval, s_a, s_b, q_a, q_b); anchors' values keep the counts telescoping
        qa_anchor, qb_anchor = ser.Z[j, lo:hi, 0], ser.Z[j, lo + 1 : hi + 1, 0]
        iv = [np.nonzero(free)[0]]
        sa, sb = [np.zeros(iv[0].size)], [np.ones(iv[0].size)]
        qa, qb = [qa_anchor[iv[0]]], [qb_anchor[iv[0]]]
        flagged = np.nonzero(~free)[0]
        if flagged.size:
            # flagged intervals split at the roots of dq: pieces between consecutive breaks
            rr, r = _dq_roots_grid(b[flagged])
            rows = flagged[rr]
            q_r = _polyval_t(np.ascontiguousarray(a[rows].T), r)
            brk_iv = np.concatenate([flagged, rows, flagged])
            brk_s = np.concatenate([np.zeros(flagged.size), r, np.ones(flagged.size)])
            brk_q = np.concatenate([qa_anchor[flagged], q_r, qb_anchor[flagged]])
            o = np.lexsort((brk_s, brk_iv))
            brk_iv, brk_s, brk_q = brk_iv[o], brk_s[o], brk_q[o]
            same = brk_iv[1:] == brk_iv[:-1]
            iv.append(brk_iv[:-1][same])
            sa.append(brk_s[:-1][same])
            sb.append(brk_s[1:][same])
            qa.append(brk_q[:-1][same])
            qb.append(brk_q[1:][same])
        iv, sa, sb, qa, qb = (np.concatenate(x) for x in (iv, sa, sb, qa, qb))
        order = np.lexsort((sa, iv))
        iv, sa, sb, qa, qb = iv[order], sa[order], sb[order], qa[order], qb[order]
        # values within rounding of a line are on it: a ball resting on (or sliding along)
        # a line does not cross it back and forth on rounding noise
        qa, qb = _snap(qa, L, snap_tol), _snap(qb, L, snap_tol)
        worst = max(float(np.abs(qa).max(initial=0.0)), float(np.abs(qb).max(initial=0.0)))
        if not worst / L < 2.0**52:
            raise ValueError(
                f"the ball reaches q_inf{j + 1} = {worst:.3g} = {worst / L:.3g} L{j + 1} before t = {ser.t1:.6g}: "
                "beyond 2^52 copies the closed form cannot count its impacts (valid: |q_inf| < 2^52 L); the "
                "initial velocity dq0, the observer state or the gains are too large for double precision"
            )
        inc = qb > qa
        # lines reached in (a, b]: inc k in [floor(qa/L)+1, floor(qb/L)]; dec in [ceil(qb/L), ceil(qa/L)-1]
        k_lo = np.where(inc, np.floor(qa / L) + 1, np.ceil(qb / L))
        k_hi = np.where(inc, np.floor(qb / L), np.ceil(qa / L) - 1)
        if first and exclude_first is not None and iv.size:
            # the edge the ball starts on is not crossed again at t = 0
            if inc[0] and k_lo[0] == exclude_first:
                k_lo[0] += 1
            elif not inc[0] and k_hi[0] == exclude_first:
                k_hi[0] -= 1
        first = False
        count = np.maximum(k_hi - k_lo + 1, 0).astype(np.int64)
        count[qb == qa] = 0
        total = int(count.sum())
        n_total += total
        if total == 0 or not locate:
            continue
        p = np.repeat(np.arange(iv.size), count)
        k = k_lo[p] + (np.arange(total) - np.repeat(np.cumsum(count) - count, count))
        target = k * L
        lo_s, hi_s = sa[p], sb[p]
        sgn = np.where(inc[p], 1.0, -1.0)
        # initial guess: linear between the piece's end values
        span_q = np.where(qb[p] != qa[p], qb[p] - qa[p], 1.0)
        s0 = np.clip(lo_s + (target - qa[p]) / span_q * (hi_s - lo_s), lo_s, hi_s)
        s = _solve(a[iv[p]], target, lo_s, hi_s, sgn, s0, 8 * np.finfo(float).eps * np.maximum(np.abs(target), L))
        m = lo + iv[p]
        times.append(ser.t0 + m * ser.H + s * ser.h[m])
        lines.append(k.astype(np.int64))
        dirs.append(sgn.astype(np.int64))
    if not locate:
        return n_total
    if not times:
        return np.empty(0), np.empty(0, np.int64), np.empty(0, np.int64)
    return np.concatenate(times), np.concatenate(lines), np.concatenate(dirs)


def _count(scenario: Scenario, ser: _Series) -> int:
    """The number of impacts :func:`_impacts` would list (without locating them)."""
    L = scenario.table.lengths
    at_start = ser.t0 == 0.0
    tol = [_line_tol(ser, j, L[j]) for j in range(scenario.dim)]
    n = len(start_impacts(scenario.q0, scenario.dq0, L, tol)) if at_start else 0
    for j in range(scenario.dim):
        excl = _edge_line(scenario.q0[j], L[j], scenario.copy0[j], tol[j]) if at_start else None
        n += _crossings(ser, j, L[j], excl, locate=False)
    return n


def _parity(cell) -> float:
    return 1.0 if int(cell) % 2 == 0 else -1.0


def _impacts(scenario: Scenario, ser: _Series) -> tuple[Impact, ...]:
    """Every crossing of ``q_inf_j`` with a line ``k L_j`` in ``(t0, t1]``, and the edge starts."""
    table = scenario.table
    L = table.lengths
    n, names = scenario.dim, table.edge_names
    at_start = ser.t0 == 0.0
    tol = [_line_tol(ser, j, L[j]) for j in range(n)]
    starts = start_impacts(scenario.q0, scenario.dq0, L, tol) if at_start else []
    hits = []  # (time, axis, k, direction)
    for j in range(n):
        excl = _edge_line(scenario.q0[j], L[j], scenario.copy0[j], tol[j]) if at_start else None
        tj, kj, dj = _crossings(ser, j, L[j], excl)
        hits.extend(zip(tj.tolist(), [j] * tj.size, kj.tolist(), dj.tolist(), strict=True))
    for j, _side in starts:
        k = _edge_line(scenario.q0[j], L[j], scenario.copy0[j], tol[j])
        d = 1 if scenario.dq0_inf[j] > 0 else -1
        hits.append((0.0, j, k, d))
    # an impact exactly at the horizon belongs to the run after it (as in the hybrid model,
    # whose events trigger just past the edge): impacts lie in [t0, t1)
    t_end = ser.t1 - 8 * np.finfo(float).eps * max(1.0, abs(ser.t1))
    hits = [h for h in hits if h[0] < t_end]
    if not hits:
        return ()
    hits.sort()
    times = np.array([h[0] for h in hits])
    st = ser.states(times)  # (n, hits, 6)
    q, v = st[:, :, 0].T, st[:, :, 1].T
    # corners: crossings of both axes within 1e-9 L of the same point
    partner = [-1] * len(hits)
    for i in range(len(hits) - 1):
        for i2 in range(i + 1, len(hits)):
            if times[i2] - times[i] > 1e-6:
                break
            ja, jb = hits[i][1], hits[i2][1]
            close = abs(times[i2] - times[i]) * max(abs(v[i, jb]), abs(v[i2, ja])) <= 1e-9 * min(L)
            if ja != jb and partner[i] < 0 and partner[i2] < 0 and close:
                partner[i], partner[i2] = i2, i
    out = []
    start_axes = {j for j, _ in starts}
    for i, (ti, j, k, _d) in enumerate(hits):
        if ti == 0.0 and j in start_axes:
            # an edge start: the velocity in P is dq0; the axes that start moving out reflect
            flip = set(start_axes) | ({hits[partner[i]][1]} if partner[i] >= 0 else set())
            vb = tuple(float(x) for x in scenario.dq0)
            va = tuple(-vb[a] if a in flip else vb[a] for a in range(n))
            out.append(Impact(time=0.0, edge=names[2 * j + int(k) % 2], v_before=vb, v_after=va))
            continue
        before = [np.floor(q[i, a] / L[a]) for a in range(n)]
        after = list(before)
        for idx in (i, partner[i]):
            if idx < 0:
                continue
            _, jj, kk, dd = hits[idx]
            before[jj], after[jj] = (kk - 1, kk) if dd > 0 else (kk, kk - 1)
        vb = tuple(_parity(before[a]) * float(v[i, a]) for a in range(n))
        va = tuple(_parity(after[a]) * float(v[i, a]) for a in range(n))
        out.append(Impact(time=float(ti), edge=names[2 * j + int(k) % 2], v_before=vb, v_after=va))
    return tuple(out)

# ---------------------------------------------------------- the reflection tables
# The closed loop on any reflection table, in closed form in the unfolded space.
#
# With ``u = R^T a`` each unfolded axis j is the rectangle's linear system
# ``z' = M_j z``, ``z = (q_inf_j, dq_inf_j, qh_j, vh_j, t, 1)`` (the matrix
# :func:`billiard_unfolding.exact.axis_matrix`), so ``z(t) = expm(M_j t) z(0)``; the table
# enters only through the fold back to P.  Impacts are the crossings of ``q_inf`` with the
# mirror lines of the tiling: wherever the copy of two points of a 0.01 s grid differs, the
# crossing of the edge the ball leaves its copy by is located with Brent's method on the
# closed form (repeated for each edge crossed inside the interval, e.g. at a vertex).  A
# mirror line crossed and crossed back within one 0.01 s interval (a graze) is not seen, as
# in the rectangle's closed form; a crossing at the final time is not reported.


def _reflection_axis_matrices(scenario: Scenario) -> np.ndarray:
    """``M_j`` for every axis, (n, 6, 6)."""
    y0, v = scenario.reference.start, scenario.reference.velocity
    return np.stack([axis_matrix(*scenario.gains.axis(j), y0[j], v[j]) for j in range(scenario.dim)])


def _reflection_z0(scenario: Scenario) -> np.ndarray:
    q0, dq0 = scenario.q0_inf, scenario.dq0_inf
    return np.array([[q0[j], dq0[j], scenario.qhat0[j], scenario.vhat0[j], 0.0, 1.0] for j in range(scenario.dim)])


def _reflection_states(Ms: np.ndarray, z0: np.ndarray, t: np.ndarray) -> np.ndarray:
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


def _simulate_reflection_exact(scenario: Scenario, impacts: bool = True) -> SimulationResult:
    """Closed-form closed loop (e = 1) on the scenario's table.

    Examples
    --------
    """
    if not isinstance(scenario.reference, FreeBallReference):
        raise ValueError("method 'exact' needs a free-ball reference (FreeBallReference); "
                         "use method 'hybrid' for any other reference")
    if scenario.restitution != 1.0:
        raise ValueError(f"method 'exact' is the elastic closed form (e = 1); restitution e = {scenario.restitution}: "
                         "use method 'hybrid'")
    table, t = scenario.table, scenario.t
    Ms, z0 = _reflection_axis_matrices(scenario), _reflection_z0(scenario)
    Z = _reflection_states(Ms, z0, t)
    q_inf, dq_inf, qhat, vhat = (Z[:, :, i].T for i in range(4))
    a = np.stack([Z[j] @ Ms[j, 1] for j in range(scenario.dim)], axis=-1)
    q, R, c = table.fold_with_copy(q_inf)
    y_inf = scenario.y_inf(t)
    imp = _reflection_impacts(scenario, Ms, z0) if impacts else ()
    return SimulationResult(
        t=t, q=q, dq=np.einsum("kji,kj->ki", R, dq_inf), q_inf=q_inf, dq_inf=dq_inf,
        y=table.fold(y_inf), y_inf=y_inf, dy_inf=scenario.reference.dy_inf(t),
        u=np.einsum("kji,kj->ki", R, a), qhat=qhat, vhat=vhat, R=R, c=c, impacts=imp, method="exact", table=table,
    )


_REFLECTION_TAYLOR = 16  # terms of expm(M d) z for d <= 0.01 s (the remainder is far below rounding)


def _reflection_series(Ms, Zk) -> np.ndarray:
    """``V[m] = M^m z_k / m!`` for every axis, columns q and dq: (_REFLECTION_TAYLOR, n, 2)."""
    V = [Zk]
    for m in range(1, _REFLECTION_TAYLOR):
        V.append(np.einsum("aij,aj->ai", Ms, V[-1]) / m)
    return np.array(V)[:, :, :2]


def _reflection_local(V, d: float) -> np.ndarray:
    """``(q_inf, dq_inf)`` per axis at ``d`` after the grid point: sum_m V[m] d^m."""
    return np.tensordot(d ** np.arange(_REFLECTION_TAYLOR), V, axes=1)


#: crossings located in one 0.01 s interval at the most (a ball that fast is refused)
_MAX_CROSSINGS = 10_000


def _reflection_impacts(scenario: Scenario, Ms, z0) -> tuple[Impact, ...]:
    """Mirror crossings of the closed form, carrying the copy from interval to interval.

    The copy starts as the scenario's; an interval is searched for crossings where its end
    lies outside the current copy's tile, so a start on an edge moving out (a crossing at
    t = 0) is the first impact, as on the rectangle.
    """
    table = scenario.table
    T = scenario.horizon
    tf = np.linspace(0.0, T, int(np.ceil(T / 0.01)) + 1)
    Z = _reflection_states(Ms, z0, tf)
    X = Z[:, :, 0].T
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

    def next_interval(k0: int) -> int | None:
        """The first interval from ``k0`` whose end lies outside the tile of the current copy."""
        viol = ((X[k0 + 1:] - c) @ R) @ N.T - h  # rows: n_i . R^T (x - c) - h_i
        bad = np.nonzero(np.any(viol > out_tol, axis=1))[0]
        return None if bad.size == 0 else k0 + int(bad[0])

    k = next_interval(0)
    while k is not None:
        t_lo, t_hi = tf[k], tf[k + 1]
        V = _reflection_series(Ms, Z[:, k])
        for _ in range(_MAX_CROSSINGS):
            viol = N @ (R.T @ (X[k + 1] - c)) - h
            crossing = []
            for i in np.nonzero(viol > out_tol)[0]:
                def f(tt, i=i, R=R, c=c, V=V, t0=tf[k]):
                    return N[i] @ (R.T @ (_reflection_local(V, tt - t0)[:, 0] - c)) - h[i]

                ti = t_lo if f(t_lo) >= 0 else brentq(f, t_lo, t_hi, xtol=1e-15, rtol=1e-15, maxiter=200)
                crossing.append((ti, int(i)))
            if not crossing:
                break
            ti, i = min(crossing)
            dv = _reflection_local(V, ti - tf[k])[:, 1]
            if sum(tj - ti < 1e-9 for tj, _ in crossing) == 1:
                impact(ti, i, dv)
                t_lo = ti
                continue
            # a vertex: all its mirrors at once.  The copy just past it by the greedy fold (each
            # reflection about a violated edge removes one mirror, so this is a shortest word)
            t_past = ti + 1e-7
            p = R.T @ (_reflection_local(V, t_past - tf[k])[:, 0] - c)
            for _ in range(table.fold_bound + 2):
                vj = N @ p - h
                j = int(np.argmax(vj))
                if vj[j] <= out_tol:
                    break
                S, s = table.reflection(j)
                p = S @ p + s
                impact(ti, j, dv)
            t_lo = min(t_past, t_hi)
        else:
            raise ValueError(f"more than {_MAX_CROSSINGS} mirror crossings in the 0.01 s after t = {tf[k]:.6g}: "
                             "the ball is too fast for the closed form's impact location; use method 'hybrid'")
        k = next_interval(k + 1) if k + 1 < len(tf) - 1 else None
    out.sort(key=lambda m: m.time)
    # a crossing at the final time is not reported (as by the hybrid model, where it is no event)
    return tuple(m for m in out if m.time < T * (1 - 1e-12))
