"""The observer of the sampled controllers, per axis, discretised for one sampling period ``h``.

With the position ``m`` the observer measures and the acceleration ``a`` it is told (the
force applied, in its own frame), the observer is the predictor of the sampled double
integrator ``q+ = q + h v + h^2 a / 2``, ``v+ = v + h a``::

    qh+ = qh + h vh + h^2 a / 2 + K1 (m - qh)
    vh+ = vh + h a + K2 (m - qh)

with ``K`` placing its poles at ``exp(lambda h)`` for the roots ``lambda`` of
``s^2 + l1 s + l2`` (``observer = 0``, the default: exact for the sampled plant, so the
loop converges without an ``O(h)`` offset), or the continuous observer (4a)-(4d)
integrated exactly over the period with ``m`` and ``a`` held (``observer = 1``, "hold":
it lags a moving ball by ``~ |dq| h / 2``).

The map is affine in ``(qh, vh, m, a)``, so a period is eight coefficients per axis,
:func:`observer_coefficients_function` ``(p, h) -> obs``, computed once per period (the
studies: once per run; the FMU: at every step, so that any step size an importer asks for
is handled) and applied by the controller steps.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .._validate import positive
from .layout import NP, OBSERVERS, PARAMS, _gains

__all__ = ["observer_coefficients_function", "observer_step_matrices"]


def _observer(qh, vh, m, a, l1, l2, h, kind):
    """One period of the observer of one axis (see the module docstring)."""
    # discrete: poles exp(lambda h), lambda the roots of s^2 + l1 s + l2
    d = l1 * l1 / 4 - l2
    w = ca.sqrt(ca.fabs(d)) * h
    ch = ca.if_else(d >= 0, ca.cosh(w), ca.cos(w))
    zsum = 2 * ca.exp(-l1 * h / 2) * ch
    zprod = ca.exp(-l1 * h)
    K1 = 2 - zsum
    K2 = (zprod - 1 + K1) / h
    inn = m - qh
    qd = qh + h * vh + 0.5 * h * h * a + K1 * inn
    vd = vh + h * a + K2 * inn
    # hold: z' = A z + b, A = [[-l1, 1], [-l2, 0]], b = (l1 m, a + l2 m) held; exp(A h) in
    # closed form (A = mu I + B, B^2 = delta I), z(h) = zs + exp(A h) (z - zs)
    mu = -l1 / 2
    B = (-l1 / 2, 1, -l2, l1 / 2)
    delta = l1 * l1 / 4 - l2
    xx = delta * h * h
    small = ca.fabs(xx) < 1e-6
    rt = ca.sqrt(ca.fabs(delta))
    C = ca.if_else(small, 1 + xx / 2 + xx * xx / 24 + xx * xx * xx / 720,
                   ca.if_else(delta > 0, ca.cosh(rt * h), ca.cos(rt * h)))
    S = ca.if_else(small, h * (1 + xx / 6 + xx * xx / 120 + xx * xx * xx / 5040),
                   ca.if_else(delta > 0, ca.sinh(rt * h), ca.sin(rt * h)) / ca.if_else(small, 1, rt))
    em = ca.exp(mu * h)
    E = [em * (C + S * B[0]), em * S * B[1], em * S * B[2], em * (C + S * B[3])]
    zs0, zs1 = m + a / l2, l1 * a / l2
    d0, d1 = qh - zs0, vh - zs1
    qhold = zs0 + E[0] * d0 + E[1] * d1
    vhold = zs1 + E[2] * d0 + E[3] * d1
    hold = kind == 1
    return ca.if_else(hold, qhold, qd), ca.if_else(hold, vhold, vd)


def observer_step_matrices(l1: float, l2: float, h: float,
                           kind: str = "discrete") -> tuple[tuple[float, ...], tuple[float, ...]]:
    """One-period map of the observer of one axis, ``x+ = Phi x + Gamma (m, a)``, ``x = (qh, vh)``.

    The coefficients of :func:`observer_coefficients_function` for one axis (the map is
    affine); both matrices flattened row-major.  ``kind`` is ``"discrete"`` (default) or ``"hold"``.

    Examples
    --------
    >>> Phi, Gam = observer_step_matrices(1.0, 1.0, 1e-3, kind="hold")
    >>> [round(x, 6) for x in Phi], [round(x, 6) for x in Gam]
    ([0.999, 0.001, -0.001, 1.0], [0.001, 0.0, 0.001, 0.001])
    >>> Phi, Gam = observer_step_matrices(1.0, 1.0, 0.1)
    >>> [round(x, 4) for x in Phi], [round(x, 4) for x in Gam]
    ([0.8953, 0.1, -0.0951, 1.0], [0.1047, 0.005, 0.0951, 0.1])
    """
    if kind not in OBSERVERS:
        raise ValueError(f"observer discretisation must be one of {OBSERVERS}, got {kind!r}")
    l1, l2 = positive("observer gain l1", l1), positive("observer gain l2", l2)
    h = positive("sampling period h", h)
    f = observer_coefficients_function()
    p = np.zeros(NP)
    p[PARAMS["l11"]], p[PARAMS["l12"]] = l1, l2
    p[PARAMS["observer"]] = OBSERVERS.index(kind)
    o = np.array(f(p, h)).ravel()[:8].tolist()  # axis 1: qh+ = o0 qh + o1 vh + o2 m + o3 a, vh+ = o4 ...
    return (o[0], o[1], o[4], o[5]), (o[2], o[3], o[6], o[7])


@lru_cache(maxsize=1)
def observer_coefficients_function() -> ca.Function:
    """``observer_coefficients(p, h) -> obs``: the observer of both axes discretised for the period ``h``.

    ``obs[8 j : 8 j + 8]`` are the coefficients of axis ``j``'s affine one-period map
    ``qh+ = o0 qh + o1 vh + o2 m + o3 a``, ``vh+ = o4 qh + o5 vh + o6 m + o7 a`` (the
    Jacobian of the one-period observer map, exact since the map is affine), for the
    discretisation ``p[observer]``.  Computed once per period (the studies: once per run;
    the FMU: at every step, so any step size an importer asks for is handled).
    """
    p = ca.SX.sym("p", NP)
    h = ca.SX.sym("h")
    z = ca.SX.sym("z", 4)
    out = []
    for j in (0, 1):
        l1, l2, _, _ = _gains(p, j)
        qn, vn = _observer(z[0], z[1], z[2], z[3], l1, l2, h, p[PARAMS["observer"]])
        J = ca.jacobian(ca.vertcat(qn, vn), z)
        out += [J[0, i] for i in range(4)] + [J[1, i] for i in range(4)]
    return ca.Function("observer_coefficients", [p, h], [ca.vertcat(*out)], ["p", "h"], ["obs"])


def _apply_observer(obs, j, qh, vh, m, a):
    """One period of axis ``j``'s observer from its coefficients ``obs`` (:func:`observer_coefficients_function`)."""
    o = [obs[8 * j + i] for i in range(8)]
    return o[0] * qh + o[1] * vh + o[2] * m + o[3] * a, o[4] * qh + o[5] * vh + o[6] * m + o[7] * a
