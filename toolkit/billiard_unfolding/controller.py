"""The observer-based position-feedback controller (4), as named CasADi Functions.

Per axis j, with ``q = q_inf_j``, ``s = sigma_j(q)``, reference ``y, dy, ddy`` (unfolded)
and observer state ``(qh, vh)``::

    dqh = vh + l_j1 (q - qh)                              (4a), (4c)
    dvh = s u + l_j2 (q - qh)                             (4b), (4d)
    u   = s (ddy + k_j1 (dy - vh) + k_j2 (y - qh))        (4e), (4f)

The Functions hold no Python logic, so the FMU build generates C code from them.
With ``s^2 = 1`` the estimation errors ``(q - qh, dq - vh)`` and the tracking error
``q - y`` obey an LTI system with characteristic polynomial
``(s^2 + l_j1 s + l_j2)(s^2 + k_j1 s + k_j2)`` (claim ``theorem2_error_dynamics``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ._validate import has_bool, positive

__all__ = ["COMPENSATIONS", "Gains", "compensation_initial_state", "compensation_jump_function",
           "compensation_states", "controller_function",
           "error_dynamics_matrix", "restitution_estimate_function", "sigma_function"]

#: the compensations of the restitution losses: ``"none"`` (controller (4) exactly),
#: ``"known"`` (the edges' e given), ``"learned"`` (e estimated online from an initial guess)
COMPENSATIONS = ("none", "known", "learned")
#: time constant (s) of the feed-forward that gives back the velocity an impact took
RESTORE_TIME = 0.1
#: forgetting rate (1/s) of the least-squares estimate of e
FORGET_RATE = 0.3
#: weight of the initial guess in the least-squares estimate of e (the units of ``S``: m^2 s)
PRIOR_WEIGHT = 1e-2

GAIN_NAMES = ("l11", "l12", "l21", "l22", "k11", "k12", "k21", "k22")


def _gain_names(kind: str, n: int) -> tuple[str, ...]:
    return tuple(f"{kind}{j + 1}{i}" for j in range(n) for i in (1, 2))


@dataclass(frozen=True)
class Gains:
    """Observer gains ``l_{j,1}, l_{j,2}`` and controller gains ``k_{j,1}, k_{j,2}`` of n axes.

    One order everywhere: axis after axis, ``(l11, l12, l21, l22, ...)`` and
    ``(k11, k12, k21, k22, ...)``; :attr:`rows` gives the same numbers as one row
    ``(l_j1, l_j2, k_j1, k_j2)`` per axis.

    Parameters
    ----------
    observer : 2n floats ``(l11, l12, ..., ln1, ln2)``, all > 0 (default: 1, two axes).
    controller : 2n floats ``(k11, k12, ..., kn1, kn2)``, all > 0.

    Examples
    --------
    >>> g = Gains(observer=(1, 1, 1, 1), controller=(2, 1, 2, 1))
    >>> round(g.decay_rate(), 9), g.dim
    (0.5, 2)
    >>> Gains.per_axis([3, 2, 5, 6], 3).observer
    (3.0, 2.0, 3.0, 2.0, 3.0, 2.0)
    """

    observer: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    controller: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        try:
            obs, ctl = tuple(self.observer), tuple(self.controller)
        except TypeError:
            raise ValueError("observer and controller gains must be sequences of numbers (l11, l12, ...), "
                             "(k11, k12, ...)") from None
        n = len(obs) // 2 if len(obs) % 2 == 0 and len(obs) >= 2 else max(len(ctl) // 2, 1)
        for label, vals, kind in (("observer", obs, "l"), ("controller", ctl, "k")):
            if len(vals) != 2 * n:
                want = _gain_names(kind, n)
                raise ValueError(f"{label} gains must be {2 * n} numbers {want}, got {len(vals)} "
                                 f"(2 per axis; the observer's give the number of axes)")
            names = _gain_names(kind, n)
            object.__setattr__(self, label, tuple(positive(f"gain {m}", v) for m, v in zip(names, vals, strict=True)))

    @classmethod
    def per_axis(cls, gains, n: int) -> Gains:
        """Gains of n axes from a :class:`Gains`, a number (all gains), one row ``(l1, l2, k1, k2)``
        used on every axis, or n such rows."""
        if isinstance(gains, Gains):
            if gains.dim != n:
                raise ValueError(f"the gains hold {gains.dim} axes; this table has {n}: give {n} rows (l1, l2, k1, k2)")
            return gains
        if has_bool(gains):
            raise ValueError(f"gains must be numbers > 0, got {gains!r} (a boolean is not a number)")
        try:
            g = np.asarray(gains, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"gains must be numbers (l1, l2, k1, k2), got {gains!r}") from None
        if g.shape == ():
            g = np.full(4, float(g))
        if g.shape == (4,):
            g = np.tile(g, (n, 1))
        if g.shape != (n, 4):
            raise ValueError(f"gains must be 4 numbers (l1, l2, k1, k2) or {n} rows of them, got shape {g.shape}")
        for j in range(n):
            for name, v in zip(("l1", "l2", "k1", "k2"), g[j], strict=True):
                positive(f"gain {name} of axis {j + 1}", v)
        return cls(tuple(g[:, :2].reshape(-1)), tuple(g[:, 2:].reshape(-1)))

    @property
    def dim(self) -> int:
        """The number of axes n."""
        return len(self.observer) // 2

    @property
    def rows(self) -> np.ndarray:
        """(n, 4): ``(l_j1, l_j2, k_j1, k_j2)`` per axis."""
        return np.array([self.axis(j) for j in range(self.dim)])

    def vector(self) -> np.ndarray:
        """All gains, the observer's then the controller's, axis after axis.

        For two axes ``l11 l12 l21 l22 k11 k12 k21 k22``.
        """
        return np.array(self.observer + self.controller, dtype=float)

    def axis(self, j: int) -> tuple[float, float, float, float]:
        """``(l_j1, l_j2, k_j1, k_j2)`` for axis ``j`` (``0 <= j < n``)."""
        return (
            self.observer[2 * j],
            self.observer[2 * j + 1],
            self.controller[2 * j],
            self.controller[2 * j + 1],
        )

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of the closed-loop error dynamics of every axis (4n values)."""
        return np.concatenate([np.linalg.eigvals(error_dynamics_matrix(*self.axis(j))) for j in range(self.dim)])

    def decay_rate(self) -> float:
        """``-max Re(lambda)``: the exponential rate the errors decay at (Theorem 2)."""
        return float(-np.max(self.eigenvalues().real))


def error_dynamics_matrix(l1: float, l2: float, k1: float, k2: float) -> np.ndarray:
    """Matrix of one axis' error dynamics, state ``(q - y, dq - dy, q - qh, dq - vh)``."""
    return np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-k2, -k1, k2, k1],
            [0.0, 0.0, -l1, 1.0],
            [0.0, 0.0, -l2, 0.0],
        ]
    )


@lru_cache(maxsize=1)
def sigma_function() -> ca.Function:
    """``sigma(q_inf, L) -> sigma``: +1 where ``mod(q_inf, 2L) <= L``, else -1."""
    q = ca.SX.sym("q_inf", 2)
    L = ca.SX.sym("L", 2)
    m = q - 2 * L * ca.floor(q / (2 * L))
    s = ca.if_else(m <= L, 1, -1)
    return ca.Function("sigma", [q, L], [s], ["q_inf", "L"], ["sigma"])


def _check_compensation(compensation: str) -> str:
    if compensation not in COMPENSATIONS:
        raise ValueError(f"compensation must be one of {', '.join(COMPENSATIONS)}, got {compensation!r}")
    return compensation


def compensation_states(n: int, compensation: str) -> tuple[tuple[str, int], ...]:
    """The blocks ``(name, size)`` of the compensation's state ``comp`` (empty for ``"none"``).

    ``m`` (n): the feed-forward giving back the velocity the impacts took; for ``"learned"``
    also the regressor filters ``psi, dpsi, chi, dchi`` (n each) and the least-squares sums
    ``S, C`` (1 each) of the estimate of e.

    >>> compensation_states(2, "known"), len(compensation_states(3, "learned"))
    ((('m', 2),), 7)
    """
    _check_compensation(compensation)
    if compensation == "none":
        return ()
    blocks = (("m", n),)
    if compensation == "learned":
        blocks += (("psi", n), ("dpsi", n), ("chi", n), ("dchi", n), ("S", 1), ("C", 1))
    return blocks


def _comp_blocks(comp, n: int, compensation: str) -> dict:
    out, k = {}, 0
    for name, size in compensation_states(n, compensation):
        out[name] = comp[k : k + size]
        k += size
    return out


def _comp_size(n: int, compensation: str) -> int:
    return sum(size for _, size in compensation_states(n, compensation))


def _estimate(b: dict, e0, compensation: str):
    if compensation != "learned":
        return e0
    return ca.fmin(ca.fmax(b["C"] / ca.fmax(b["S"], 1e-300), 0), 1)


def compensation_initial_state(n: int, compensation: str, restitution: float) -> np.ndarray:
    """The compensation's state at t = 0: no feed-forward, regressors at rest, and for
    ``"learned"`` the sums ``S = w, C = w e0`` of the initial guess ``e0 = restitution`` with the
    weight ``w =`` :data:`PRIOR_WEIGHT` (forgotten at :data:`FORGET_RATE` like the data).

    >>> compensation_initial_state(1, "learned", 0.5).tolist()
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.005]
    """
    out = np.zeros(_comp_size(n, compensation))
    if compensation == "learned":
        out[-2:] = (PRIOR_WEIGHT, PRIOR_WEIGHT * float(restitution))
    return out


@lru_cache(maxsize=16)
def restitution_estimate_function(n: int = 2, compensation: str = "learned") -> ca.Function:
    """``restitution_estimate(comp, restitution) -> e_hat``: the e the compensation uses now.

    ``"known"``: ``restitution`` (the edges' e).  ``"learned"``: the least-squares estimate
    ``C / S`` clipped to ``[0, 1]`` (the sums start from the initial guess,
    :func:`compensation_initial_state`).

    >>> f = restitution_estimate_function(1, "learned")
    >>> float(f(compensation_initial_state(1, "learned", 0.7), 1.0)), float(f([0, 0, 0, 0, 0, 2.0, 1.8], 1.0))
    (0.7, 0.9)
    """
    if _check_compensation(compensation) == "none":
        raise ValueError("compensation 'none' has no estimate of e")
    comp = ca.SX.sym("comp", _comp_size(n, compensation))
    e0 = ca.SX.sym("restitution")
    eh = _estimate(_comp_blocks(comp, n, compensation), e0, compensation)
    return ca.Function("restitution_estimate" if n == 2 else f"restitution_estimate_{n}", [comp, e0], [eh],
                       ["comp", "restitution"], ["e_hat"])


@lru_cache(maxsize=16)
def compensation_jump_function(n: int = 2, compensation: str = "known") -> ca.Function:
    """The compensation's jump at an impact: the observer's velocity jumps with the ball.

    An impact with restitution e on axis j multiplies the ball's unfolded velocity by e
    (``sigma_j`` flips and ``dq_j -> -e dq_j``).  Where ``hit_j = 1`` the observer follows it,
    ``vhat_j -> e_hat vhat_j``, and the feed-forward ``m_j`` takes the lost velocity
    ``(1 - e_hat) vhat_j`` to give back over :data:`RESTORE_TIME` (``m_j += (1 - e_hat) vhat_j /
    RESTORE_TIME``); for ``"learned"`` the regressors jump, ``dpsi_j += vhat_j``,
    ``dchi_j += e_hat vhat_j``.  Where ``stop_j = 1`` (the impact became resting contact)
    the ball's unfolded velocity is 0 and so becomes ``vhat_j``; nothing else changes.

    Inputs ``vhat, comp, restitution, hit, stop`` (hit, stop: n flags), outputs ``vhat, comp``.

    >>> f = compensation_jump_function(2, "known")
    >>> vh, comp = f([1.0, -2.0], [0.0, 0.0], 0.8, [1, 0], [0, 0])
    >>> np.array(vh).ravel().tolist(), np.round(np.array(comp).ravel(), 12).tolist()
    ([0.8, -2.0], [2.0, 0.0])
    """
    if _check_compensation(compensation) == "none":
        raise ValueError("compensation 'none' has no jump: controller (4)'s observer is continuous")
    vh = ca.SX.sym("vhat", n)
    comp = ca.SX.sym("comp", _comp_size(n, compensation))
    e0 = ca.SX.sym("restitution")
    hit, stop = ca.SX.sym("hit", n), ca.SX.sym("stop", n)
    b = _comp_blocks(comp, n, compensation)
    eh = _estimate(b, e0, compensation)
    scaled = ca.logic_and(hit, ca.logic_not(stop))
    vh_new = ca.if_else(stop, 0, ca.if_else(scaled, eh * vh, vh))
    vh_hit = ca.if_else(scaled, vh, 0)   # the pre-impact vhat on the axes hit, 0 elsewhere
    new = {"m": b["m"] + (1 - eh) * vh_hit / RESTORE_TIME}
    if compensation == "learned":
        new.update(psi=b["psi"], dpsi=b["dpsi"] + vh_hit, chi=b["chi"], dchi=b["dchi"] + eh * vh_hit,
                   S=b["S"], C=b["C"])
    comp_new = ca.vertcat(*[new[name] for name, _ in compensation_states(n, compensation)])
    name = "compensation_jump" if n == 2 else f"compensation_jump_{n}"
    return ca.Function(name, [vh, comp, e0, hit, stop], [vh_new, comp_new],
                       ["vhat", "comp", "restitution", "hit", "stop"], ["vhat_post", "comp_post"])


@lru_cache(maxsize=16)
def controller_function(n: int = 2, copy: str = "sigma", compensation: str = "none") -> ca.Function:
    """Controller (4) in n unfolded axes as a named CasADi Function.

    Per axis j the observer-based PD law ``a_j = ddy_j + k_j1 (dy_j - vh_j) + k_j2 (y_j - qh_j)``
    and the observer ``dqh_j = vh_j + l_j1 (q_j - qh_j)``, ``dvh_j = a_j + l_j2 (q_j - qh_j)``;
    the force in P is ``u = R^T a`` for the ball's copy ``(R, c)``.

    Parameters
    ----------
    n : the number of axes.
    copy : how the copy enters: ``"sigma"`` (a box: ``R = diag(sigma)``, input ``sigma``, the
        Function ``unfolding_controller`` of the FMUs for n = 2) or ``"R"`` (any table: input
        ``R``, n x n, the Function ``reflection_controller``).

    compensation : one of :data:`COMPENSATIONS`.  ``"none"`` is controller (4).  Otherwise the
        Function has the extra input ``comp`` (the compensation's state,
        :func:`compensation_states`) and ``restitution`` (e, or its initial guess), the
        extra outputs ``dcomp`` and ``e_hat``: the force adds the feed-forward ``m`` (the
        velocity the impacts took, given back with time constant :data:`RESTORE_TIME`,
        ``dm = -m / RESTORE_TIME``); for ``"learned"`` the regressors ``psi, chi`` are filters
        ``s^2 + l_j1 s + l_j2`` driven by the jumps of :func:`compensation_jump_function`, and
        the least-squares sums grow as ``dS = sum_j psi_j^2``, ``dC = sum_j psi_j (eps_j +
        chi_j)`` with ``eps = q_inf - qhat`` (between impacts ``eps + chi = e psi`` once the
        observer has settled).  The jumps at impacts are :func:`compensation_jump_function`.

    Inputs ``q_inf, sigma | R, y_inf, dy_inf, ddy_inf, qhat, vhat, gains`` (gains: 4n in the
    order of :meth:`Gains.vector`, ``l11 l12 ... ln2 k11 k12 ... kn2``); outputs ``u`` (the
    force in P), ``dqhat``, ``dvhat`` (the observer derivative).

    Examples
    --------
    >>> f = controller_function()
    >>> out = f(q_inf=[1, 0], sigma=[1, 1], y_inf=[1, 0], dy_inf=[1, 0.2], ddy_inf=[0, 0],
    ...         qhat=[0, 0], vhat=[0, 0], gains=[1] * 8)
    >>> np.array(out["u"]).ravel().tolist()
    [2.0, 0.2]
    >>> g = controller_function(2, "R")
    >>> out = g(q_inf=[1, 0], R=np.diag([1, -1]), y_inf=[1, 0], dy_inf=[1, 0.2], ddy_inf=[0, 0],
    ...         qhat=[0, 0], vhat=[0, 0], gains=[1] * 8)
    >>> np.array(out["u"]).ravel().tolist()
    [2.0, -0.2]
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n (number of axes) must be an integer >= 1, got {n!r}")
    if copy not in ("sigma", "R"):
        raise ValueError(f"copy must be 'sigma' or 'R', got {copy!r}")
    _check_compensation(compensation)
    q = ca.SX.sym("q_inf", n)
    y = ca.SX.sym("y_inf", n)
    dy = ca.SX.sym("dy_inf", n)
    ddy = ca.SX.sym("ddy_inf", n)
    qh = ca.SX.sym("qhat", n)
    vh = ca.SX.sym("vhat", n)
    g = ca.SX.sym("gains", 4 * n)
    l1, l2 = g[0 : 2 * n : 2], g[1 : 2 * n : 2]
    k1, k2 = g[2 * n :: 2], g[2 * n + 1 :: 2]
    a = ddy + k1 * (dy - vh) + k2 * (y - qh)
    extra_in, extra_out, names_in, names_out = [], [], [], []
    if compensation != "none":
        comp = ca.SX.sym("comp", _comp_size(n, compensation))
        e0 = ca.SX.sym("restitution")
        b = _comp_blocks(comp, n, compensation)
        a = a + b["m"]
        d = {"m": -b["m"] / RESTORE_TIME}
        if compensation == "learned":
            eps = q - qh
            d.update(psi=b["dpsi"], dpsi=-l1 * b["dpsi"] - l2 * b["psi"], chi=b["dchi"],
                     dchi=-l1 * b["dchi"] - l2 * b["chi"],
                     S=-FORGET_RATE * b["S"] + ca.sumsqr(b["psi"]),
                     C=-FORGET_RATE * b["C"] + ca.dot(b["psi"], eps + b["chi"]))
        dcomp = ca.vertcat(*[d[name] for name, _ in compensation_states(n, compensation)])
        extra_in, names_in = [comp, e0], ["comp", "restitution"]
        extra_out, names_out = [dcomp, _estimate(b, e0, compensation)], ["dcomp", "e_hat"]
    dqh = vh + l1 * (q - qh)
    if copy == "sigma":
        frame = ca.SX.sym("sigma", n)
        u = frame * a
        dvh = frame * u + l2 * (q - qh)  # (4b), (4d): the observer sees the unfolded force sigma u
        name = "unfolding_controller" if n == 2 else f"unfolding_controller_{n}"
    else:
        frame = ca.SX.sym("R", n, n)
        u = ca.mtimes(frame.T, a)
        dvh = a + l2 * (q - qh)  # R u = a (R orthogonal)
        name = "reflection_controller" if n == 2 else f"reflection_controller_{n}"
    if compensation != "none":
        name += "_" + compensation
    return ca.Function(
        name,
        [q, frame, y, dy, ddy, qh, vh, g, *extra_in],
        [u, dqh, dvh, *extra_out],
        ["q_inf", copy, "y_inf", "dy_inf", "ddy_inf", "qhat", "vhat", "gains", *names_in],
        ["u", "dqhat", "dvhat", *names_out],
    )
