"""The closed loop in the unfolded plane, in closed form, on a box in any dimension.

The paper's rectangle is the 2-D box; a box's faces are along the axes, so every axis j
below is one axis of the box (n of them).  The other tables have their own closed form
(the last section of this module), which :func:`simulate_exact` calls for them.

In P_inf the plant is ``ddq_inf = sigma u`` (2) and controller (4) applies
``u = sigma w`` with ``w = ddy + k1 (dy - vh) + k2 (y - qh)``; with ``sigma^2 = 1`` the
loop is linear.  For the free-ball reference ``y_inf = y0 + v t`` the errors of each axis,
``e = (q - y, dq - v, qh - y, vh - v)``, obey Theorem 2's ``e' = A e`` (``A`` the 4x4
matrix of :func:`error_matrix`), so ``e(t) = expm(A t) e(0)``, and the state is the
reference plus the error: ``q_inf = y0 + v t + e_1`` and so on.  The error decays and the
reference is a straight line, so computed apart each is exact to rounding at any horizon
(the product of the two in one 6x6 system is not: with repeated eigenvalues its powers
lose the error under the growing reference).  The result is folded back to P.

How it is evaluated, at a cost linear in the number of output points and impacts, for any
grid: the errors at anchors ``tau_m = t_0 + m H`` (``H = 1 / (2 |A|)``, a few anchors per
second for the paper's gains) are powers of ``expm(A H)`` applied to ``e(t_0)``; between
anchors ``e`` is its Taylor series (``NT`` terms, remainder below rounding because
``|A H| <= 1/2``), evaluated at the output times by Horner's rule.  On a uniform grid (the
scenario's own grid) the errors are ``E^k e(0)`` with ``E = expm(A h)``, the powers cached
(sweeps) and applied in blocks.

Impacts are the crossings of ``q_inf_j`` with the lattice lines ``k L_j``, from the
closed form: each anchor interval is split where ``dq_inf_j`` changes sign (a bound on the
Taylor series proves most intervals monotone; in the others the series of ``dq`` is
sampled on 32 sub-intervals and each sign change refined by Newton), and on each piece
every lattice line between the end values is a crossing, located by safeguarded Newton
on the series.  Several crossings within one output interval are all found, whatever the
grid.  Impacts lie in ``[t_0, t_end)``: one exactly at the end of the grid belongs to a
longer run.

The search runs compiled where a C compiler is found (:data:`SEARCH`): Python computes
every number of the closed form (the anchors' errors, the Taylor matrices, the reference,
the tolerances) and ``fmu/exact/impact_search.c``
(:mod:`~billiard_unfolding.exact_compiled`, built once into a cache, loaded with
:mod:`ctypes`) walks the anchor intervals of each axis in one call: the growth bound,
the sign changes of the series of ``dq``, Newton to each line, then the sort, the state of
every axis at each impact and the corner pairs.  Without a compiler the same steps run in
numpy on all axes and pieces at once (:func:`_crossings`), the reference the tests hold
the compiled search to.

**Starts on an edge** (the same rule as :func:`~billiard_unfolding.simulate_hybrid`): a
ball that starts on an edge of P (``q_j = 0`` or ``q_j = L_j``) moving out of P along
that axis has an impact at ``t = 0``; moving in or along the edge it has none.  At a
corner each axis follows the rule on its own.  Two crossings of different axes at the
same point (a corner) are recorded like the hybrid model records them: both entries
carry the velocity before and after both reflections.
"""

from __future__ import annotations

from functools import cached_property, lru_cache

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq

from ._limits import RESOLUTION, check_fold_range, check_memory
from ._validate import time_grid
from .reference import FreeBallReference
from .result import Impact, SimulationResult, impact_tuple
from .scenario import Scenario
from .tables import Box

__all__ = ["MAX_ANCHORS", "axis_matrix", "error_matrix", "simulate_exact"]

#: Taylor terms between anchors (|A H| <= 1/2: the remainder is far below rounding)
NT = 20
#: at most this many anchors (a horizon longer than ``MAX_ANCHORS * H`` is refused)
MAX_ANCHORS = 20_000_000
#: anchor intervals processed at once (bounds the memory of the crossing search)
_BLOCK = 65536
#: a uniform grid is evaluated in blocks of this many powers of ``expm(A h)`` (cached)
_UNIFORM_BLOCK = 65536
_POWERS = np.arange(NT)
#: the safeguarded Newton of the impact search: at most this many steps, done at a step below
#: ``_STEP_TOL`` (in ``s`` in [0, 1]) or a residual below ``_ROOT_TOL`` times the scale of the values
_NEWTON_ITER = 60
_STEP_TOL = 1e-15
_ROOT_TOL = 8 * float(np.finfo(float).eps)
#: two crossings of different axes within ``_CORNER_DT`` s and ``_CORNER_DIST min(L)`` apart are a corner
_CORNER_DT = 1e-6
_CORNER_DIST = 1e-9
#: lattice lines are counted up to this index (beyond it a double holds no fraction of a copy)
_MAX_LINES = 2.0**52
#: the impact search: ``"auto"`` runs the compiled search (:mod:`~billiard_unfolding.exact_compiled`)
#: where it builds and the numpy one otherwise; ``"compiled"`` only the compiled one (an error
#: where it cannot be built); ``"numpy"`` only the numpy one.  Both give the same impacts.
SEARCH = "auto"


def axis_matrix(l1: float, l2: float, k1: float, k2: float, y0: float, v: float) -> np.ndarray:
    """The 6x6 matrix ``M`` of one axis, state ``(q, dq, qh, vh, t, 1)``: ``z' = M z``.

    Its upper-left 4x4 block is :func:`error_matrix` (the reference's columns 5 and 6 cancel
    in the errors); the reflection tables' closed form and the tests use the whole system.
    """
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


def error_matrix(l1: float, l2: float, k1: float, k2: float) -> np.ndarray:
    """``A`` of one axis: ``e' = A e`` for ``e = (q - y, dq - dy, qh - y, vh - dy)`` (Theorem 2).

    Examples
    --------
    >>> error_matrix(1, 2, 3, 4).tolist()[1]
    [0.0, 0.0, -4.0, -3.0]
    """
    return axis_matrix(l1, l2, k1, k2, 0.0, 0.0)[:4, :4]


def _square(b: bytes) -> np.ndarray:
    a = np.frombuffer(b)
    d = round(a.size**0.5)
    return a.reshape(d, d)


@lru_cache(maxsize=256)
def _propagator(A_bytes: bytes, h: float) -> np.ndarray:
    """``expm(A h)``, cached: scenarios that share gains share it (sweeps)."""
    return expm(_square(A_bytes) * h)


@lru_cache(maxsize=64)
def _powers(A_bytes: bytes, h: float, n: int) -> np.ndarray:
    """``[expm(A h k)]`` for k < n: (n, d, d), cached.

    Built by doubling (log2 n batched products).  Scenarios that differ only in their
    initial state (a sweep over initial conditions) reuse it: their run is one product.
    """
    E = _propagator(A_bytes, h)
    d = E.shape[0]
    out = np.empty((n, d, d))
    out[0] = np.eye(d)
    k = 1
    while k < n:
        m = min(k, n - k)
        np.matmul(E, out[:m], out=out[k : k + m])
        k += m
        E = E @ E
    out.setflags(write=False)
    return out


def _orbit(A: np.ndarray, e0: np.ndarray, h: float, n: int) -> np.ndarray:
    """``[expm(A h k) e0]`` for k < n: (n, d), by doubling on vectors (O(n) memory)."""
    d = e0.size
    if n <= 4096:
        return (_powers(np.ascontiguousarray(A).tobytes(), h, n).reshape(-1, d) @ e0).reshape(n, d)
    out = np.empty((n, d))
    out[0] = e0
    E = _propagator(np.ascontiguousarray(A).tobytes(), h)
    k = 1
    while k < n:
        m = min(k, n - k)
        np.matmul(out[:m], E.T, out=out[k : k + m])
        k += m
        E = E @ E
    return out


#: a short orbit (of at most 4096 steps) is built in blocks of this many steps
_ORBIT_BLOCK = 16


@lru_cache(maxsize=64)
def _orbit_block(As_bytes: bytes, shape: tuple, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Per axis ``expm(A h)^j`` for ``j <`` :data:`_ORBIT_BLOCK` stacked (axes, B d, d), and
    ``expm(A h B)^T`` (axes, d, d), cached."""
    As = np.frombuffer(As_bytes).reshape(shape)
    B = _ORBIT_BLOCK
    Phi = np.stack([_powers(a.tobytes(), h, B) for a in As]).reshape(shape[0], B * shape[1], shape[2])
    ET = np.stack([_propagator(a.tobytes(), h * B).T for a in As])
    Phi.setflags(write=False)
    ET.setflags(write=False)
    return Phi, ET


def _orbits(As: np.ndarray, e0s: np.ndarray, h: float, n: int) -> np.ndarray:
    """:func:`_orbit` of every axis: (axes, n, d), C order.

    A short orbit for all axes at once: the block starts ``E^(B b) e0`` by doubling on vectors,
    then the cached ``E^j`` (``j < B``) within each block (a few kilobytes of matrices, where
    every power up to ``n`` would be read from memory at each run).
    """
    n_ax, d = e0s.shape
    if n > 4096:
        return np.stack([_orbit(A, e, h, n) for A, e in zip(As, e0s, strict=True)])
    Phi, ET = _orbit_block(np.ascontiguousarray(As).tobytes(), As.shape, h)
    B = _ORBIT_BLOCK
    nb = -(-n // B)
    starts = np.empty((n_ax, nb, d))
    starts[:, 0] = e0s
    k = 1
    while k < nb:
        m = min(k, nb - k)
        np.matmul(starts[:, :m], ET, out=starts[:, k : k + m])
        k += m
        ET = ET @ ET
    full = (Phi @ starts.transpose(0, 2, 1)).reshape(n_ax, B, d, nb).transpose(0, 3, 1, 2).reshape(n_ax, nb * B, d)
    return full if nb * B == n else np.ascontiguousarray(full[:, :n])


@lru_cache(maxsize=256)
def _error_matrices(gains: bytes) -> np.ndarray:
    """``A`` of every axis (n, 4, 4), cached per gains (``Gains.vector`` order)."""
    g = np.frombuffer(gains)
    n = g.size // 4
    As = np.stack([error_matrix(g[2 * j], g[2 * j + 1], g[2 * n + 2 * j], g[2 * n + 2 * j + 1]) for j in range(n)])
    As.setflags(write=False)
    return As


@lru_cache(maxsize=256)
def _taylor_matrices(A_bytes: bytes) -> np.ndarray:
    """``[A^n / n!]`` for n < NT, transposed and stacked: (d, NT * d), cached per A.

    ``e @ K`` gives every Taylor coefficient of ``expm(A s) e`` at once.
    """
    A = _square(A_bytes)
    T = [np.eye(A.shape[0])]
    for k in range(1, NT):
        T.append(T[-1] @ A / k)
    K = np.concatenate([t.T for t in T], axis=1)
    K.setflags(write=False)
    return K


@lru_cache(maxsize=256)
def _taylor_stack(As_bytes: bytes, n: int) -> np.ndarray:
    """:func:`_taylor_matrices` of every axis (n, d, NT * d) and their rows of ``q`` and ``dq``
    (n, 2, d, NT), cached per ``A`` of the axes."""
    As = np.frombuffer(As_bytes).reshape(n, -1)
    Ks = np.ascontiguousarray(np.stack([_taylor_matrices(a.tobytes()) for a in As]))
    d = Ks.shape[1]
    # the rows of q and dq, column by column: Kc[a, c, i, k] = Ks[a, i, d k + c] (c = 0, 1)
    Kc = np.ascontiguousarray(Ks.reshape(n, d, NT, d)[:, :, :, :2].transpose(0, 3, 1, 2))
    Ks.setflags(write=False)
    Kc.setflags(write=False)
    return Ks, Kc


def _anchor_step(As: np.ndarray) -> float:
    """``H`` with ``|A H|_inf <= 1/2`` for every axis, at most 1 s."""
    return _anchor_step_of(np.ascontiguousarray(As).tobytes(), As.shape)


@lru_cache(maxsize=256)
def _anchor_step_of(As_bytes: bytes, shape: tuple) -> float:
    a = float(np.abs(np.frombuffer(As_bytes).reshape(shape)).sum(axis=2).max())
    return min(1.0, 0.5 / a) if a > 0 else 1.0


def _check_span(As: np.ndarray, t0: float, t1: float) -> int:
    """Number of anchors on ``[t0, t1]``; ``ValueError`` naming the horizon past :data:`MAX_ANCHORS`."""
    H = _anchor_step(As)
    n = max(1.0, np.ceil((t1 - t0) / H))
    if n > MAX_ANCHORS or t1 + H == t1:
        raise ValueError(
            f"horizon T = {t1:.6g} is too long for the closed form with these gains: it needs "
            f"{n:.3g} Taylor anchors {H:.3g} s apart, at most {MAX_ANCHORS:.0e} "
            f"(T <= {t0 + MAX_ANCHORS * H:.6g}); shorten the horizon"
        )
    return int(n)


class _Series:
    """The closed form of every axis on ``[t0, t1]``: the errors' anchors and Taylor series.

    ``Z`` (axes, anchors + 1, 4) holds the errors at the anchors ``tau`` (the last one is
    ``t1``), ``Y`` (axes, anchors + 1) the reference positions there.
    """

    def __init__(self, As: np.ndarray, e0s: np.ndarray, y0: np.ndarray, v: np.ndarray, t0: float, t1: float):
        self.As, self.t0, self.t1 = As, t0, t1
        self.y0, self.v = y0, v
        self.H = H = _anchor_step(As)
        self.n = n = _check_span(As, t0, t1)
        self.Ks, self.Kc = _taylor_stack(np.ascontiguousarray(As).tobytes(), len(As))
        self.K = self.Ks  # (one axis: K[a])
        es = np.stack([expm(A * t0) @ e for A, e in zip(As, e0s, strict=True)]) if t0 != 0.0 else e0s
        self.Z = _orbits(As, es, H, n + 1)
        self.h_last = (t1 - t0) - (n - 1) * H
        # the last anchor is t1: the series of anchor n - 1 there (not another expm)
        C = (self.Z[:, n - 1, None, :] @ self.Ks).reshape(len(As), NT, -1)
        self.Z[:, n] = self.h_last ** _POWERS @ C
        if not np.isfinite(self.Z).all():
            raise ValueError(
                "the closed-form state is not finite (float overflow): the velocities, gains or "
                f"horizon T = {t1:.6g} are too large for double precision"
            )

    @cached_property
    def h(self) -> np.ndarray:
        """The length of each anchor interval."""
        h = np.full(self.n, self.H)
        h[-1] = self.h_last
        return h

    @cached_property
    def H_powers(self) -> np.ndarray:
        return self.H ** np.arange(NT)

    @cached_property
    def tau(self) -> np.ndarray:
        """The anchors (the last one is ``t1``)."""
        tau = self.t0 + np.arange(self.n + 1) * self.H
        tau[self.n] = self.t1
        return tau

    @cached_property
    def Y(self) -> np.ndarray:
        """The reference at the anchors, (axes, anchors + 1)."""
        return self.y0[:, None] + self.v[:, None] * self.tau[None, :]

    def series(self, axes: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``q(s) - Y_m`` and ``dq(s)`` on the anchor intervals ``rows`` of ``axes`` (paired), as series
        in ``s = (t - tau_m) / h_m`` in [0, 1]: two (rows, NT) arrays of ascending coefficients."""
        C = np.empty((rows.size, NT, 4))
        for a in np.unique(axes).tolist():
            sel = axes == a
            C[sel] = (self.Z[a, rows[sel]] @ self.K[a]).reshape(-1, NT, 4)
        h = self.h[rows]
        pw = np.where(h == self.H, 1.0, h / self.H)[:, None] ** np.arange(NT) * self.H_powers
        qa, dq = C[:, :, 0] * pw, C[:, :, 1] * pw
        v = self.v[axes]
        qa[:, 1] += v * h
        dq[:, 0] += v
        return qa, dq

    def states(self, t: np.ndarray) -> np.ndarray:
        """``e(t_k)`` of every axis: (axes, N, 4), from the series of each point's anchor."""
        m = np.clip(np.floor((t - self.t0) / self.H).astype(np.int64), 0, self.n - 1)
        d = t - self.tau[m]
        out = np.empty((len(self.As), t.size, 4))
        for c0 in range(0, t.size, 8192):  # chunks that stay in cache
            c1 = min(c0 + 8192, t.size)
            mc = m[c0:c1]
            u, inv = np.unique(mc, return_inverse=True)
            V = np.vander(d[c0:c1], NT, increasing=True)
            for a in range(len(self.As)):
                C = (self.Z[a, u] @ self.K[a]).reshape(u.size, NT, 4)
                acc = np.einsum("nk,nkd->nd", V, C[inv])
                out[a, c0:c1] = acc
        return out


def _error_states(As: np.ndarray, e0s: np.ndarray, y0, v, t: np.ndarray, uniform: bool) -> np.ndarray:
    """``e(t_k)`` of every axis for a grid ``t`` starting at or after 0: (axes, N, 4)."""
    if t.size == 1:
        return np.stack([expm(A * t[0]) @ e for A, e in zip(As, e0s, strict=True)])[:, None]
    if uniform and t[0] == 0.0:
        # e_k = E^k e0 with E = expm(A h), in two levels: block starts E^(B b) e0, then the
        # cached E^k (k < B) within each block (B = 16 up to 4096 points, else up to 65536)
        h = float(t[1] - t[0])
        if t.size <= 4096:
            return _orbits(As, e0s, h, t.size)
        out = np.empty((len(As), t.size, 4))
        B = min(t.size, _UNIFORM_BLOCK)
        nb = -(-t.size // B)
        for a in range(len(As)):
            Phi = _powers(np.ascontiguousarray(As[a]).tobytes(), h, B)  # (B, 4, 4)
            starts = _orbit(As[a], e0s[a], h * B, nb) if nb > 1 else e0s[a][None]
            full = (Phi.reshape(-1, 4) @ starts.T).reshape(B, 4, nb).transpose(2, 0, 1).reshape(-1, 4)
            out[a] = full[: t.size]
        return out
    return _Series(As, e0s, y0, v, float(t[0]), float(t[-1])).states(t)


def _check_reach(scenario: Scenario, q_inf: np.ndarray, qhat: np.ndarray) -> None:
    """``ValueError`` if a position of the run (ball or observer) is beyond what double precision folds.

    Every unfolded position must lie where the fold keeps ``RESOLUTION min(L)`` (see
    :func:`~billiard_unfolding._limits.check_fold_range`, which checks the reference's reach
    before any work).
    """
    L = scenario.table.lengths
    most = RESOLUTION * float(L.min()) / np.finfo(float).eps
    if max(np.abs(q_inf).max(), np.abs(qhat).max()) + L.max() <= most:
        return  # (whole-array maxima are cheaper than per-axis ones: only a run near the bound needs those)
    reach = np.maximum(np.abs(q_inf).max(axis=0), np.abs(qhat).max(axis=0)) + L
    for j in range(scenario.dim):
        if reach[j] > most:
            raise ValueError(
                f"the run reaches |q_inf{j + 1}| = {reach[j]:.3g} (ball or observer; from dq0, qhat0, vhat0 or the "
                f"gains), beyond |q_inf{j + 1}| <= {most:.6g}, where double precision folds positions to "
                f"{RESOLUTION:g} x min(L)")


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
    n = scenario.dim
    y0, v = ref.start, ref.velocity
    As = _error_matrices(scenario.gains.vector().tobytes())
    q0, dq0 = scenario.q0_inf, scenario.dq0_inf
    e0s = np.column_stack([q0 - y0, dq0 - v, scenario.qhat0 - y0, scenario.vhat0 - v])
    _check_span(As, float(t[0]), float(t[-1]))
    check_fold_range(scenario, float(t[-1]))
    E = _error_states(As, e0s, y0, v, t, uniform)  # (n, N, 4)
    if not np.all(np.isfinite(E)):
        raise ValueError(
            "the closed-form state is not finite (float overflow): the velocities, gains or "
            f"horizon T = {t[-1]:.6g} are too large for double precision"
        )
    y_inf = ref.y_inf(t)
    q_inf = y_inf + E[:, :, 0].T
    qhat = y_inf + E[:, :, 2].T
    dq_inf = v + E[:, :, 1].T
    vhat = v + E[:, :, 3].T
    if t[0] == 0.0:  # the grid starts at the initial state itself (y0 + (q0 - y0) may differ from q0 by an ulp)
        q_inf[0], dq_inf[0], qhat[0], vhat[0] = q0, dq0, scenario.qhat0, scenario.vhat0
    imp: tuple[Impact, ...] = ()
    info = {}
    if impacts == "count":
        info["impact_count"] = _count(scenario, _Series(As, e0s, y0, v, float(t[0]), float(t[-1]))) \
            if t.size > 1 else 0
    elif impacts and t.size > 1:
        imp = _impacts(scenario, _Series(As, e0s, y0, v, float(t[0]), float(t[-1])))
    _check_reach(scenario, q_inf, qhat)
    w = (E @ As[:, 1, :, None])[:, :, 0].T  # unfolded acceleration of each axis: -k2 e_qh - k1 e_vh
    L = table.lengths
    m4 = np.mod(q_inf, 2.0 * L)  # fold and sigma from one mod (Table.fold / Table.sigma)
    sigma = np.where(m4 <= L, 1.0, -1.0)
    q = L - np.abs(m4 - L)
    R = np.zeros((t.size, n, n))
    R.reshape(t.size, n * n)[:, :: n + 1] = sigma  # the diagonal: sigma of each axis
    dy_inf = np.empty_like(q_inf)
    dy_inf[:] = v  # (ref.dy_inf: the reference's constant velocity)
    return SimulationResult(
        t=t,
        q=q,
        dq=sigma * dq_inf,
        q_inf=q_inf,
        dq_inf=dq_inf,
        y=L - np.abs(np.mod(y_inf, 2.0 * L) - L),
        y_inf=y_inf,
        dy_inf=dy_inf,
        u=sigma * w,
        qhat=qhat,
        vhat=vhat,
        impacts=imp,
        contact=np.zeros((t.size, n), dtype=int),
        method="exact",
        info=info,
        R=R,
        c=q_inf - sigma * q,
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
    that leaves the bracket is a bisection.  The polynomials are evaluated as one product
    with the powers of ``s`` (``s`` in [0, 1] and the series' terms decay, so the sum is
    as accurate as Horner's rule); the rows still moving are iterated alone.
    """
    K = c.shape[1]
    dc = c[:, 1:] * np.arange(1, K)
    lo, hi, s = lo.copy(), hi.copy(), s.copy()
    act = np.arange(s.size)
    ca, da, ta, ga, fa, la, ha = c, dc, target, sgn, tol_f, lo, hi
    for _ in range(_NEWTON_ITER):
        sa = s[act]
        V = np.vander(sa, K, increasing=True)
        f = ga * (np.einsum("ij,ij->i", ca, V) - ta)
        fp = ga * np.einsum("ij,ij->i", da, V[:, :-1])
        past = f > 0
        ha = np.where(past, sa, ha)
        la = np.where(past, la, sa)
        s_new = sa - f / np.where(fp > 0, fp, 1.0)
        bad = (fp <= 0) | (s_new < la) | (s_new > ha)
        s_new = np.where(bad, 0.5 * (la + ha), s_new)
        done = (np.abs(s_new - sa) <= _STEP_TOL) | (np.abs(f) <= fa)
        s[act] = s_new
        if done.all():
            break
        if done.any():
            keep = ~done
            act, ca, da, ta, ga, fa, la, ha = (x[keep] for x in (act, ca, da, ta, ga, fa, la, ha))
    return s


#: sub-intervals on which the series of dq is sampled in intervals not proven monotone
_NSUB = 32
_SUB = np.linspace(0.0, 1.0, _NSUB + 1)
_SUB_V = np.ascontiguousarray(_SUB[None, :] ** np.arange(NT)[:, None])  # (NT, 33)
_SUB_V.setflags(write=False)
_SUB_V_ADDRESS = _SUB_V.ctypes.data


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
    # a sign change between sub-points (zeros at sub-points are roots themselves); a sub-interval
    # that starts at a zero of dq (a ball at rest at the start of the interval) starts with the
    # sign of ddq there, so that dq turning back inside it is a sign change too
    left = sg[:, :-1]
    if not left.all():
        slope = np.sign((b[:, 1:] * np.arange(1, b.shape[1])) @ _SUB_V[:-1, :-1])
        left = np.where(left == 0, slope, left)
    right = sg[:, 1:]
    br_r, br_c = np.nonzero(left * right < 0)
    rows = np.concatenate([zero_r, br_r])
    if br_r.size:
        lo, hi = _SUB[br_c], _SUB[br_c + 1]
        sgn = right[br_r, br_c]
        scale = np.abs(b[br_r]).sum(axis=1)
        r = _solve(b[br_r], np.zeros(br_r.size), lo, hi, sgn, 0.5 * (lo + hi),
                   _ROOT_TOL * scale)
    else:
        r = np.empty(0)
    roots = np.concatenate([_SUB[zero_c], r])
    keep = (roots > 0.0) & (roots < 1.0)
    return rows[keep], roots[keep]


def _snap(q: np.ndarray, L, tol) -> np.ndarray:
    """``q`` with the values within ``tol`` of a line ``k L`` set to ``k L`` (``L``, ``tol``: per value or one)."""
    k = np.round(q / L)
    return np.where(np.abs(q - k * L) <= tol, k * L, q)


def _line_tols(ser: _Series, L: np.ndarray) -> np.ndarray:
    """Per axis, the distance from a line ``k L`` that counts as on it (rounding of the closed form):
    ``64 eps`` times ``L`` or the reach of ``q_inf`` (the reference's at either end plus the errors')."""
    ends = np.abs(ser.y0 + ser.v * np.array([[ser.t0], [ser.t1]])).max(axis=0)
    reach = ends + np.abs(ser.Z[:, :, 0]).max(axis=1)
    return _TOL_LINE * np.maximum(L, reach)


_TOL_LINE = 64 * float(np.finfo(float).eps)

#: ``|expm(A s)|_inf <= exp(|A|_inf s) <= exp(1/2)`` on an anchor interval (``|A H|_inf <= 1/2``), with a margin
_GROWTH = 1.65


def _crossings(ser: _Series, L: np.ndarray, exclude_first: list, locate: bool = True):
    """Crossings of every axis with its lines ``k L_j`` in ``(t0, t1]``: arrays (time, axis, k, dir).

    With ``locate=False`` only their number.  ``exclude_first[j]``: the line axis ``j`` starts
    on (not crossed again at t = 0), or None.  On anchor interval ``m`` (``s`` in [0, 1])
    ``q(s) = Y_m + v h s + e(s)``: the reference's line plus the series of the error.  An
    interval where ``|v|`` exceeds the bound ``exp(1/2) |e(tau_m)|_inf`` of the error's speed
    is monotone without its series (after the transient, nearly all of them); only the others,
    and the intervals holding a crossing, have their series computed.  The intervals of all
    axes are processed together, one row each.
    """
    n_ax = len(L)
    times, axes_out, lines, dirs = [], [], [], []
    n_total = 0
    snap_tol = _line_tols(ser, L)
    first = True
    for lo in range(0, ser.n, _BLOCK):
        hi = min(lo + _BLOCK, ser.n)
        B = hi - lo
        ax_all = np.repeat(np.arange(n_ax), B)  # rows: axis after axis, intervals lo..hi-1 each
        Zb = ser.Z[:, lo : hi + 1]
        # values within rounding of a line are on it: a ball resting on (or sliding along)
        # a line does not cross it back and forth on rounding noise
        Q = _snap(ser.Y[:, lo : hi + 1] + Zb[:, :, 0], L[:, None], snap_tol[:, None])
        qa_anchor, qb_anchor = Q[:, :-1].reshape(-1), Q[:, 1:].reshape(-1)
        m_all = np.arange(n_ax * B) % B + lo
        # monotone where dq cannot vanish: by the growth bound, else by the series
        # (|dq(0)| above the sum of the other terms)
        free = (np.abs(ser.v)[:, None] > _GROWTH * np.abs(Zb[:, :-1]).max(axis=2)).reshape(-1)
        check = np.nonzero(~free)[0]
        flagged = check
        if check.size:
            a_c, b_c = ser.series(ax_all[check], m_all[check])
            mono = np.abs(b_c[:, 0]) > np.abs(b_c[:, 1:]).sum(axis=1)
            free[check[mono]] = True
            flagged, a_f, b_f = check[~mono], a_c[~mono], b_c[~mono]
        # pieces: (row, s_a, s_b, q_a, q_b), the free rows whole, then the flagged rows split at
        # the roots of dq (pieces between consecutive breaks); anchors' values keep the counts
        # telescoping.  Their order does not matter: the impacts are sorted by time at the end.
        iv = np.nonzero(free)[0]
        sa, sb, qa, qb = np.zeros(iv.size), np.ones(iv.size), qa_anchor[iv], qb_anchor[iv]
        if flagged.size:
            rr, r = _dq_roots_grid(b_f)
            rows = flagged[rr]
            q_r = ser.Y[ax_all[rows], m_all[rows]] + _polyval_t(np.ascontiguousarray(a_f[rr].T), r)
            q_r = _snap(q_r, L[ax_all[rows]], snap_tol[ax_all[rows]])
            brk_iv = np.concatenate([flagged, rows, flagged])
            brk_s = np.concatenate([np.zeros(flagged.size), r, np.ones(flagged.size)])
            brk_q = np.concatenate([qa_anchor[flagged], q_r, qb_anchor[flagged]])
            o = np.lexsort((brk_s, brk_iv))
            brk_iv, brk_s, brk_q = brk_iv[o], brk_s[o], brk_q[o]
            same = brk_iv[1:] == brk_iv[:-1]
            iv = np.concatenate([iv, brk_iv[:-1][same]])
            sa = np.concatenate([sa, brk_s[:-1][same]])
            sb = np.concatenate([sb, brk_s[1:][same]])
            qa = np.concatenate([qa, brk_q[:-1][same]])
            qb = np.concatenate([qb, brk_q[1:][same]])
        ax = ax_all[iv]
        Lp = L[ax]
        reach = np.maximum(np.abs(qa), np.abs(qb)) / Lp
        if iv.size and not reach.max() < _MAX_LINES:
            j = int(ax[np.argmax(reach)])
            raise _reach_error(j, float(reach.max() * L[j]), float(L[j]), ser.t1)
        inc = qb > qa
        # lines reached in (a, b]: inc k in [floor(qa/L)+1, floor(qb/L)]; dec in [ceil(qb/L), ceil(qa/L)-1]
        k_lo = np.where(inc, np.floor(qa / Lp) + 1, np.ceil(qb / Lp))
        k_hi = np.where(inc, np.floor(qb / Lp), np.ceil(qa / Lp) - 1)
        if first:
            # the edge the ball starts on is not crossed again at t = 0: the piece that starts
            # the run (row of interval 0 of its axis, s_a = 0)
            for j, line in enumerate(exclude_first):
                if line is None:
                    continue
                i0 = np.nonzero((iv == j * B) & (sa == 0.0))[0]
                if i0.size == 0:
                    continue
                i0 = int(i0[0])
                if inc[i0] and k_lo[i0] == line:
                    k_lo[i0] += 1
                elif not inc[i0] and k_hi[i0] == line:
                    k_hi[i0] -= 1
        first = False
        count = np.maximum(k_hi - k_lo + 1, 0).astype(np.int64)
        count[qb == qa] = 0
        total = int(count.sum())
        n_total += total
        if total == 0 or not locate:
            continue
        p = np.repeat(np.arange(iv.size), count)
        k = k_lo[p] + (np.arange(total) - np.repeat(np.cumsum(count) - count, count))
        axp = ax[p]
        target = k * Lp[p]
        lo_s, hi_s = sa[p], sb[p]
        sgn = np.where(inc[p], 1.0, -1.0)
        # initial guess: linear between the piece's end values
        span_q = np.where(qb[p] != qa[p], qb[p] - qa[p], 1.0)
        s0 = np.clip(lo_s + (target - qa[p]) / span_q * (hi_s - lo_s), lo_s, hi_s)
        m = m_all[iv[p]]
        a_m, _ = ser.series(axp, m)
        s = _solve(a_m, target - ser.Y[axp, m], lo_s, hi_s, sgn, s0,
                   _ROOT_TOL * np.maximum(np.abs(target), Lp[p]))
        times.append(ser.tau[m] + s * ser.h[m])
        axes_out.append(axp)
        lines.append(k.astype(np.int64))
        dirs.append(sgn.astype(np.int64))
    if not locate:
        return n_total
    if not times:
        return np.empty(0), np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0, np.int64)
    return tuple(np.concatenate(x) for x in (times, axes_out, lines, dirs))


def _start_rule(scenario: Scenario, ser: _Series):
    """The lines' tolerances, the edge starts ``[(0, axis, line, dir)]`` and the line each axis starts on."""
    L = scenario.table.lengths.tolist()
    tol = _line_tols(ser, scenario.table.lengths).tolist()
    if ser.t0 != 0.0:
        return tol, [], [None] * len(L)
    q0, copy0 = scenario.q0.tolist(), scenario.copy0
    excl = [_edge_line(q0[j], L[j], copy0[j], tol[j]) for j in range(len(L))]
    starts = start_impacts(q0, scenario.dq0.tolist(), L, tol)
    dq0_inf = scenario.dq0_inf.tolist()
    rows = [(0.0, j, excl[j], 1 if dq0_inf[j] > 0 else -1) for j, _side in starts]
    return tol, rows, excl


def _count(scenario: Scenario, ser: _Series) -> int:
    """The number of impacts :func:`_impacts` would list (located, not built into records)."""
    L = scenario.table.lengths
    tol, starts, excl = _start_rule(scenario, ser)
    lib = _compiled()
    if lib is not None:
        return len(starts) + _search_compiled(lib, ser, L, tol, excl, [], locate=False)
    times = _crossings(ser, L, excl)[0]
    return len(starts) + int(np.count_nonzero(times < _end_of(ser)))


def _compiled():
    """The compiled search's library as :data:`SEARCH` asks, or None (the numpy search)."""
    if SEARCH not in ("auto", "compiled", "numpy"):
        raise ValueError(f"exact.SEARCH must be 'auto', 'compiled' or 'numpy', got {SEARCH!r}")
    if SEARCH == "numpy":
        return None
    from . import exact_compiled

    try:
        return exact_compiled.library()
    except exact_compiled.CompiledSearchError:
        if SEARCH == "compiled":
            raise
        return None


def _reach_error(j: int, worst: float, L: float, t1: float) -> ValueError:
    return ValueError(
        f"the ball reaches q_inf{j + 1} = {worst:.3g} = {worst / L:.3g} L{j + 1} before t = {t1:.6g}: "
        "beyond 2^52 copies the closed form cannot count its impacts (valid: |q_inf| < 2^52 L); the "
        "initial velocity dq0, the observer state or the gains are too large for double precision")


def _search_compiled(lib, ser: _Series, L: np.ndarray, tol, excl, starts, locate: bool = True):
    """The impacts by the compiled search (``fmu/exact/impact_search.c``), as :func:`_search_numpy`
    gives them, and the lattice cells of every axis before and after each.

    With ``locate=False`` only the number of crossings in ``[t0, t_end)`` (the starts apart).
    """
    from .exact_compiled import FULL, OK, REACH

    n_ax = L.size
    per = [(y, w, l, d, e is not None, 0 if e is None else e)
           for y, w, l, d, e in zip(ser.y0.tolist(), ser.v.tolist(), L.tolist(), tol, excl, strict=True)]
    P = np.array([ser.t0, ser.t1, ser.H, ser.h_last, _end_of(ser), _GROWTH, _STEP_TOL, _ROOT_TOL, _CORNER_DT,
                  _CORNER_DIST * min(L.tolist()), _MAX_LINES, *(x for row in per for x in row)])
    S = np.array(starts, dtype=float) if starts else np.zeros((1, 4))
    width = 5 + 4 * n_ax
    # room for the crossings of the reference's lines and a margin (a run with more is repeated)
    span = ser.t1 - ser.t0
    cap = int(1.25 * sum(abs(w) * span / l for _, w, l, *_r in per)) + 16 * n_ax + len(starts) if locate else 0
    info = np.zeros(3)
    Z, Kc = ser.Z, ser.Kc  # (C order by construction: read by the C as laid out)
    while True:
        out = np.empty((max(cap, 1), width))
        sizes = np.array([n_ax, ser.n, NT, _NSUB, _NEWTON_ITER, len(starts), cap, int(locate)], dtype=np.int64)
        code = lib.cf_impacts(P.ctypes.data, sizes.ctypes.data, Z.ctypes.data, Kc.ctypes.data, _SUB_V_ADDRESS,
                              S.ctypes.data, out.ctypes.data, info.ctypes.data)
        if code == FULL:
            cap = int(info[0])
            continue
        if code == REACH:
            j = int(info[1])
            raise _reach_error(j, float(info[2]), float(L[j]), ser.t1)
        if code != OK:
            raise RuntimeError(f"the compiled impact search refused its input (code {code})")
        break
    m = int(info[0])
    if not locate:
        return m
    out = out[:m]
    cols = out[:, 1:4].astype(np.int64)
    n2 = 2 * n_ax
    return (out[:, 0], cols[:, 0], cols[:, 1], cols[:, 2], out[:, 4 : 4 + n_ax], out[:, 4 + n_ax : 4 + n2],
            out[:, 4 + n2].astype(np.int64), out[:, 5 + n2 : 5 + n2 + n_ax], out[:, 5 + n2 + n_ax :])


def _search_numpy(ser: _Series, L: np.ndarray, excl, starts):
    """The impacts in ``[t0, t_end)`` sorted by time (then axis, line, direction), with the state at each:
    ``(times, axes, lines, dirs, q_inf, dq_inf, partner)``; ``starts`` are added to the crossings."""
    tc, ac, kc, dc = _crossings(ser, L, excl)
    ts, ax, ks, ds = [tc], [ac], [kc], [dc]
    for _t, j, line, d in starts:
        ts.append(np.zeros(1))
        ax.append(np.array([j]))
        ks.append(np.array([line], dtype=np.int64))
        ds.append(np.array([d]))
    times, axes, ks, ds = (np.concatenate(x) for x in (ts, ax, ks, ds))
    keep = times < _end_of(ser)
    times, axes, ks, ds = times[keep], axes[keep], ks[keep], ds[keep]
    order = np.lexsort((ds, ks, axes, times))
    times, axes, ks, ds = times[order], axes[order], ks[order], ds[order]
    if times.size == 0:
        return times, axes, ks, ds, None, None, None, None, None
    e = ser.states(times)  # (n, hits, 4)
    q = ser.y0 + times[:, None] * ser.v + e[:, :, 0].T
    v = ser.v + e[:, :, 1].T
    partner = _corner_partners(times, axes, v, float(L.min()))
    # the cells of every axis before and after: floor(q / L) off the crossing, the line's two
    # sides on the axis crossed (and on the partner's, at a corner)
    before = np.floor(q / L)
    after = before.copy()
    rows = np.arange(times.size)
    for idx_rows, src in ((rows, rows), (rows[partner >= 0], partner[partner >= 0])):
        jj, kk, dd = axes[src], ks[src], ds[src]
        before[idx_rows, jj] = np.where(dd > 0, kk - 1, kk)
        after[idx_rows, jj] = np.where(dd > 0, kk, kk - 1)
    return times, axes, ks, ds, q, v, partner, before, after


def _end_of(ser: _Series) -> float:
    """Impacts lie in ``[t0, t1)``: one exactly at the horizon belongs to the run after it (as in the
    hybrid model, whose events trigger just past the edge); this is ``t1`` less its rounding."""
    return ser.t1 - 8 * np.finfo(float).eps * max(1.0, abs(ser.t1))


def _corner_partners(times: np.ndarray, axes: np.ndarray, v: np.ndarray, L_min: float) -> np.ndarray:
    """For each hit (sorted by time) the index of the hit of another axis at the same point, or -1.

    Two crossings of different axes within 1e-6 s whose distance apart (their time apart times
    the speed along the other axis) is at most 1e-9 min(L) are one corner; each hit has at most
    one partner, taken in time order.
    """
    partner = np.full(times.size, -1, dtype=np.int64)
    cand = np.nonzero(np.diff(times) <= _CORNER_DT)[0]
    for i in cand.tolist():
        for i2 in range(i + 1, times.size):
            if times[i2] - times[i] > _CORNER_DT:
                break
            ja, jb = axes[i], axes[i2]
            close = (times[i2] - times[i]) * max(abs(v[i, jb]), abs(v[i2, ja])) <= _CORNER_DIST * L_min
            if ja != jb and partner[i] < 0 and partner[i2] < 0 and close:
                partner[i], partner[i2] = i2, i
    return partner


def _impacts(scenario: Scenario, ser: _Series) -> tuple[Impact, ...]:
    """Every crossing of ``q_inf_j`` with a line ``k L_j`` in ``(t0, t1]``, and the edge starts."""
    table = scenario.table
    L = table.lengths
    n = scenario.dim
    tol, starts, excl = _start_rule(scenario, ser)
    lib = _compiled()
    hits = _search_compiled(lib, ser, L, tol, excl, starts) if lib is not None else _search_numpy(ser, L, excl, starts)
    times, axes, ks, _dirs, _q, v, partner, before, after = hits
    if times.size == 0:
        return ()
    # the velocity in P on either side: dq_inf reflected in every axis whose cell is odd
    vb = np.where(before.astype(np.int64) & 1, -v, v)
    va = np.where(after.astype(np.int64) & 1, -v, v)
    if starts:
        # an edge start: the velocity in P is dq0; the axes that start moving out reflect
        start_axes = {j for _t, j, _k, _d in starts}
        for i in np.nonzero((times == 0.0) & np.isin(axes, list(start_axes)))[0]:
            flip = set(start_axes) | ({int(axes[partner[i]])} if partner[i] >= 0 else set())
            vb[i] = scenario.dq0
            va[i] = [-scenario.dq0[a] if a in flip else scenario.dq0[a] for a in range(n)]
    names = np.array(table.edge_names)[2 * axes + np.mod(ks, 2)]
    return impact_tuple(times, names, vb, va)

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


def _reflection_states(Ms: np.ndarray, z0: np.ndarray, t: np.ndarray, ref: FreeBallReference) -> np.ndarray:
    """(n, N, 6): ``expm(M_j t_k) z0_j`` on the uniform grid ``t = linspace(0, T, N)``.

    ``ref`` is the free ball that ``M`` holds.

    Computed as the boxes' closed form is, the reference plus Theorem 2's error
    ``expm(A t) e(0)`` (exact to rounding at any horizon); the columns ``t, 1`` complete ``z``.
    """
    As = np.ascontiguousarray(Ms[:, :4, :4])
    y0, v = ref.start, ref.velocity
    e0s = z0[:, :4] - np.column_stack([y0, v, y0, v])
    E = _error_states(As, e0s, y0, v, t, uniform=True)
    out = np.empty((len(Ms), t.size, 6))
    y = y0[:, None] + v[:, None] * t[None, :]
    out[:, :, 0] = y + E[:, :, 0]
    out[:, :, 1] = v[:, None] + E[:, :, 1]
    out[:, :, 2] = y + E[:, :, 2]
    out[:, :, 3] = v[:, None] + E[:, :, 3]
    out[:, :, 4] = t
    out[:, :, 5] = 1.0
    out[:, 0, :4] = z0[:, :4]  # t[0] = 0: the initial state itself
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
    Z = _reflection_states(Ms, z0, t, scenario.reference)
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
    Z = _reflection_states(Ms, z0, tf, scenario.reference)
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
