"""Three sampled-data tracking controllers, run on the same scenarios by the studies.

Each controller sees, at every sampling instant ``t_k = k h``, only the (possibly noisy)
ball position ``q_k`` in the table P and the free-ball reference; it returns the force in
P that the zero-order hold keeps on ``[t_k, t_k + h)``.  All three use the same per-axis
observer ``dqh = vh + l1 (m - qh)``, ``dvh = a + l2 (m - qh)`` with the measurement ``m``
and the acceleration ``a``, discretised for the sampled loop (by default pole-matched to
the zero-order-hold plant; or integrated exactly with ``m`` and ``a`` held, see
:func:`observer_step_matrices`; computed once per scenario), and the same PD law
``a = ddr + k1 (dr - vh) + k2 (r - qh)``; they differ in *what* is measured and tracked.

``"unfolding"`` - controller (4) of the paper, sampled.
    The observer and the law live in P_inf: ``m = q_inf``, ``r = y_inf``, and the force
    in P is ``u = sigma(q_inf) a``.  ``q_inf`` is rebuilt from the sample ``q_k``: the
    copy index of each axis is the one among ``j - 1, j, j + 1`` (``j`` the previous
    copy) whose unfolding of ``q_k`` is nearest to the prediction ``q_inf_{k-1} + vh h``;
    the first sample uses the scenario's ``copy0``.

``"naive"`` - the same observer and PD law applied in P without unfolding:
    ``m = q_k`` (in P), ``r = y`` and ``dr = dy`` the reference in P, ``u = a``.  Impacts
    of the ball and of the reference are invisible to it.

``"mirror"`` - the mirror-based hybrid controller of Forni, Teel and Zaccarian,
    "Follow the bouncing ball: Global results on tracking and state estimation with
    impacts", IEEE Trans. Autom. Control 58(6):1470-1485, 2013 (and the CDC 2011 papers
    "Tracking control in billiards using mirrors without smoke", parts I and II).
    Reconstructed from its published idea, without access to the paper (see the user guide,
    docs/guide/studies.md, "Comparison"): the reference is replaced by its mirror image about an edge
    when the ball and the reference are on different sides of an impact, chosen per axis
    by an automaton ``(m_j, w_j)`` with ``m_j = +1`` (track ``y_j``) or ``-1`` (track the
    mirror ``2 w_j - y_j`` about the edge ``q_j = w_j``, with ``dr_j = -dy_j``).  The
    automaton toggles at every impact of the ball and of the reference on an edge of axis
    j: ``+1 -> (-1, edge of that impact)``, ``-1 -> +1``.  The observer runs in P and jumps
    with the ball at its impacts (position mirrored about the edge, velocity reversed).
    Impacts of the reference are known (it is a free ball); impacts of the ball are
    detected from the samples with the same copy-index reconstruction as ``"unfolding"``,
    so both switch one sample after the impact.  ``u = a`` in P.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from ..scenario import Scenario

__all__ = ["CONTROLLERS", "OBSERVERS", "MirrorController", "NaiveController", "UnfoldingController",
           "make_controller", "observer_step_matrices"]


OBSERVERS = ("discrete", "hold")


def observer_step_matrices(l1: float, l2: float, h: float,
                           kind: str = "discrete") -> tuple[tuple[float, ...], tuple[float, ...]]:
    """One-period map of the observer of one axis: ``x+ = Phi x + Gamma (m, a)``.

    ``x = (qh, vh)``, ``m`` the position sample and ``a`` the acceleration held on the
    interval; both matrices are returned flattened row-major.

    ``kind="hold"``: the continuous observer ``dqh = vh + l1 (m - qh)``,
    ``dvh = a + l2 (m - qh)`` integrated exactly with ``m`` and ``a`` held.  Its estimate
    lags a moving ball by ``O(|dq| h)`` (the held sample is up to ``h`` old), so the
    tracking error settles at ``~ |dq| h / 2`` instead of zero.

    ``kind="discrete"`` (default): the observer of the zero-order-hold plant
    ``q+ = q + h v + h^2/2 a``, ``v+ = v + h a`` with output injection ``K (m - qh)``,
    ``K`` placing the poles at ``exp(lambda h)`` for the roots ``lambda`` of
    ``s^2 + l1 s + l2`` (the continuous observer's poles).  Exact for the sampled plant
    between impacts, so no lag; ``K -> (l1 h, l2 h)`` as ``h -> 0``.

    Examples
    --------
    >>> Phi, Gam = observer_step_matrices(1.0, 1.0, 1e-3, kind="hold")
    >>> [round(x, 6) for x in Phi], [round(x, 6) for x in Gam]
    ([0.999, 0.001, -0.001, 1.0], [0.001, 0.0, 0.001, 0.001])
    >>> Phi, Gam = observer_step_matrices(1.0, 1.0, 0.1)
    >>> [round(x, 4) for x in Phi], [round(x, 4) for x in Gam]
    ([0.8953, 0.1, -0.0951, 1.0], [0.1047, 0.005, 0.0951, 0.1])
    """
    if kind == "hold":
        M = np.zeros((4, 4))
        M[0, 0], M[0, 1], M[0, 2] = -l1, 1.0, l1
        M[1, 0], M[1, 2], M[1, 3] = -l2, l2, 1.0
        E = expm(M * h)
        return tuple(E[:2, :2].ravel().tolist()), tuple(E[:2, 2:].ravel().tolist())
    if kind != "discrete":
        raise ValueError(f"observer discretisation must be one of {OBSERVERS}, got {kind!r}")
    z = np.exp(np.roots([1.0, l1, l2]).astype(complex) * h)
    k1 = 2.0 - float(np.real(z.sum()))
    k2 = (float(np.real(z.prod())) - 1.0 + k1) / h
    return (1.0 - k1, h, -k2, 1.0), (k1, 0.5 * h * h, k2, h)


def _unfold1(x: float, j: int, L: float) -> float:
    return (j + 1) * L - x if j % 2 else j * L + x


class _Base:
    """Observer bookkeeping shared by the three controllers (pure Python floats)."""

    name = ""

    def __init__(self, scenario: Scenario, h: float, observer: str = "discrete"):
        self.h = h
        self.L = (float(scenario.table.L1), float(scenario.table.L2))
        ref = scenario.reference
        self.y0 = tuple(float(x) for x in ref.start)
        self.vy = tuple(float(x) for x in ref.velocity)
        self.k = [scenario.gains.axis(j)[2:] for j in (0, 1)]
        self.mats = [observer_step_matrices(*scenario.gains.axis(j)[:2], h, observer) for j in (0, 1)]
        self.qhat = [float(x) for x in scenario.qhat0]
        self.vhat = [float(x) for x in scenario.vhat0]
        self._m = [0.0, 0.0]  # measurement held on the interval
        self._a = [0.0, 0.0]  # acceleration held on the interval (observer input)

    def _propagate(self) -> None:
        for j in (0, 1):
            (p0, p1, p2, p3), (g0, g1, g2, g3) = self.mats[j]
            qh, vh, m, a = self.qhat[j], self.vhat[j], self._m[j], self._a[j]
            self.qhat[j] = p0 * qh + p1 * vh + g0 * m + g1 * a
            self.vhat[j] = p2 * qh + p3 * vh + g2 * m + g3 * a

    def _pd(self, j: int, r: float, dr: float) -> float:
        k1, k2 = self.k[j]
        return k1 * (dr - self.vhat[j]) + k2 * (r - self.qhat[j])

    def _reconstruct(self, k: int, j: int, x: float, v_unf: float) -> None:
        """Copy index of axis j from the sample ``x`` (nearest to the prediction)."""
        L = self.L[j]
        if k == 0:
            c = self.copy[j]
        else:
            pred = self.qinf[j] + v_unf * self.h
            c0 = self.copy[j]
            c = min((c0 - 1, c0, c0 + 1), key=lambda c: abs(_unfold1(x, c, L) - pred))
        self.copy[j] = c
        self.qinf[j] = _unfold1(x, c, L)


class UnfoldingController(_Base):
    """Controller (4) with sampled positions: observer and PD law in P_inf."""

    name = "unfolding"

    def __init__(self, scenario: Scenario, h: float, observer: str = "discrete"):
        super().__init__(scenario, h, observer)
        self.copy = list(scenario.copy0)
        self.qinf = [0.0, 0.0]
        self.sigma = [1.0, 1.0]

    def output(self, k: int, t: float, qm) -> tuple[float, float]:
        u = [0.0, 0.0]
        for j in (0, 1):
            self._reconstruct(k, j, qm[j], self.vhat[j])
            s = -1.0 if self.copy[j] % 2 else 1.0
            self.sigma[j] = s
            u[j] = s * self._pd(j, self.y0[j] + self.vy[j] * t, self.vy[j])
        return u[0], u[1]

    def update(self, u_applied) -> None:
        for j in (0, 1):
            self._m[j] = self.qinf[j]
            self._a[j] = self.sigma[j] * u_applied[j]  # the unfolded acceleration applied
        self._propagate()


def _fold1(x: float, L: float) -> tuple[float, float]:
    """Fold of an unfolded coordinate into ``[0, L]`` and the sign ``sigma``.

    The copy is ``floor(x / L)`` (on an edge, the copy being entered when moving up), the
    convention used for the reference's impacts, so that the sign and the detected
    impacts agree when a sample falls exactly on an impact of the reference.
    """
    c = math.floor(x / L)
    return ((c + 1) * L - x, -1.0) if c % 2 else (x - c * L, 1.0)


class NaiveController(_Base):
    """The same observer and PD law in P, without unfolding (impacts ignored)."""

    name = "naive"

    def output(self, k: int, t: float, qm) -> tuple[float, float]:
        u = [0.0, 0.0]
        for j in (0, 1):
            y, s = _fold1(self.y0[j] + self.vy[j] * t, self.L[j])
            self._m[j] = qm[j]
            u[j] = self._pd(j, y, s * self.vy[j])
        return u[0], u[1]

    def update(self, u_applied) -> None:
        self._a = [float(u_applied[0]), float(u_applied[1])]
        self._propagate()


class MirrorController(_Base):
    """Mirror-based hybrid controller after Forni, Teel and Zaccarian (2013), sampled.

    Per axis an automaton ``(mode, wall)``: ``mode = +1`` tracks the reference, ``-1``
    tracks its mirror image ``2 wall - y`` about the edge ``q_j = wall``.  It toggles at
    each impact of the ball or of the reference on an edge of that axis
    (``+1 -> (-1, that edge)``, ``-1 -> +1``).  The observer (in P) is mirrored with the
    ball at the ball's detected impacts.  See the module docstring for what is
    reconstructed.
    """

    name = "mirror"

    def __init__(self, scenario: Scenario, h: float, observer: str = "discrete"):
        super().__init__(scenario, h, observer)
        self.copy = [0, 0]  # only changes of the copy index are used (impact detection)
        self.qinf = [0.0, 0.0]
        self.mode = [1, 1]
        self.wall = [0.0, 0.0]
        self.ref_copy = [math.floor(self.y0[j] / self.L[j]) for j in (0, 1)]
        self.switches = 0

    def _toggle(self, j: int, wall: float) -> None:
        self.switches += 1
        if self.mode[j] == 1:
            self.mode[j], self.wall[j] = -1, wall
        else:
            self.mode[j] = 1

    def output(self, k: int, t: float, qm) -> tuple[float, float]:
        u = [0.0, 0.0]
        for j in (0, 1):
            L = self.L[j]
            old = self.copy[j]
            s_old = -1.0 if old % 2 else 1.0
            self._reconstruct(k, j, qm[j], s_old * self.vhat[j])
            new = self.copy[j]
            if new != old:  # the ball hit the edge between copies old and new
                b = max(old, new) * L
                wall = _fold1(b, L)[0]
                self.qhat[j] = 2.0 * wall - self.qhat[j]
                self.vhat[j] = -self.vhat[j]
                self._toggle(j, wall)
            yinf = self.y0[j] + self.vy[j] * t
            rc = math.floor(yinf / L)
            while rc != self.ref_copy[j]:  # impacts of the reference since the last sample
                step = 1 if rc > self.ref_copy[j] else -1
                b = (self.ref_copy[j] + (1 if step > 0 else 0)) * L
                self.ref_copy[j] += step
                self._toggle(j, _fold1(b, L)[0])
            y, s = _fold1(yinf, L)
            dy = s * self.vy[j]
            if self.mode[j] == 1:
                r, dr = y, dy
            else:
                r, dr = 2.0 * self.wall[j] - y, -dy
            self._m[j] = qm[j]
            u[j] = self._pd(j, r, dr)
        return u[0], u[1]

    def update(self, u_applied) -> None:
        self._a = [float(u_applied[0]), float(u_applied[1])]
        self._propagate()


#: The controllers by name.
CONTROLLERS = {"unfolding": UnfoldingController, "naive": NaiveController, "mirror": MirrorController}


def make_controller(name: str, scenario: Scenario, h: float, observer: str = "discrete"):
    """A fresh controller ``name`` (one of :data:`CONTROLLERS`) for ``scenario`` at period ``h``.

    ``observer`` is the discretisation of the observer, see :func:`observer_step_matrices`.
    """
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"controller must be one of {sorted(CONTROLLERS)}, got {name!r}") from None
    return cls(scenario, h, observer)
