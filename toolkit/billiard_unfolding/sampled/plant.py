"""The zero-order-hold plant: the ball under a held force, one segment at a time, in closed form.

``billiard_zoh_segment(x, k, c, u, par, rem) -> (x, k, c, tau, hit, v_before)`` advances
the ball under the held force ``u`` up to its next impact or by ``rem``, whichever comes
first: the motion is quadratic in time, the impact time the first positive root of a
quadratic, in closed form.  ``x = (q, dq)``; ``k`` the resting-contact flags (-1 / +1 on
``q_j = 0`` / ``L_j``); ``c`` the copy index of the ball in P_inf; ``par = (L1, L2, e,
v_rest)``.  At an impact the normal velocity becomes ``-e`` times itself; a rebound slower
than ``v_rest`` into a force that still pushes towards the edge becomes resting contact,
which ends when the held force turns away.  ``hit`` flags the impacts at the segment's end
per edge ``(R, T, L, B)``; two within ``1e-12 (1 + rem)`` are one corner hit.  A ball on an
edge moving out (or at rest with the force pushing out) has its impact at once.

The caller loops until the step is used up (C: ``billiard_zoh_step`` in
``fmu/RectangularBilliard/zoh.c``, shared by the plant FMU and the studies), with at most
:data:`MAX_SEGMENTS` segments per step: a Zeno sequence of rebounds (``e < 1``) ends in
resting contact after ``log(v_rest / |v|) / log(e)`` impacts, far below that bound.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from .axis import _first_root, _parity_sign

__all__ = ["MAX_SEGMENTS", "zoh_impact_function", "zoh_segment_function", "zoh_work_defines"]

#: Bound on the segments of one plant step (each is one impact, or the rest of the step).
MAX_SEGMENTS = 1_000_000

_ZOH_IN = ["x", "k", "c", "u", "par", "rem"]
_ZOH_OUT = ["x_next", "k_next", "c_next", "tau", "hit", "v_before"]


@lru_cache(maxsize=1)
def zoh_segment_function() -> ca.Function:
    """``billiard_zoh_segment(x, k, c, u, par, rem) -> (x, k, c, tau, hit, v_before)``, the plant step.

    Its contract is :mod:`billiard_unfolding.sampled.plant`'s.  Two branches, chosen in the
    generated code (CasADi's conditional Function, so only one is evaluated): a free flight
    when neither axis can reach an edge within ``rem`` (``|v| rem + |a| rem^2 / 2`` less than
    the distance to both edges, not resting) and the full segment
    (:func:`zoh_impact_function`) otherwise.  The free branch computes the full segment's
    no-impact expressions, so the two agree to the bit there (tested).
    """
    full = zoh_impact_function()
    x, k, c, u, par, rem = (ca.SX.sym(n, full.size1_in(i)) for i, n in enumerate(_ZOH_IN))
    free_out, ok = [None] * 4, 1
    for j in (0, 1):
        q, v, a, L = x[j], x[2 + j], u[j], par[j]
        reach = ca.fabs(v) * rem + 0.5 * ca.fabs(a) * rem * rem
        ok = ca.logic_and(ok, ca.logic_and(k[j] == 0, ca.logic_and(q - reach > 0, q + reach < L)))
        free_out[j] = ca.fmin(ca.fmax(q + v * rem + 0.5 * a * rem * rem, 0), L)
        free_out[2 + j] = v + a * rem
    vfree = ca.vertcat(free_out[2], free_out[3])
    free = ca.Function("billiard_zoh_free", [x, k, c, u, par, rem],
                       [ca.vertcat(*free_out), k, c, rem, ca.SX.zeros(4), vfree], _ZOH_IN, _ZOH_OUT)
    cond = ca.Function("billiard_zoh_is_free", [x, k, c, u, par, rem], [ok], _ZOH_IN, ["free"])
    branch = ca.Function.if_else("billiard_zoh_branch", free, full)
    mx = [ca.MX.sym(n, full.size1_in(i)) for i, n in enumerate(_ZOH_IN)]
    outs = branch(cond(*mx), *mx)
    return ca.Function("billiard_zoh_segment", mx, outs, _ZOH_IN, _ZOH_OUT)


def zoh_work_defines(prefix: str, sep: str) -> list[str]:
    """The work sizes of ``billiard_zoh_segment`` as C defines (``ZOH_SZ_ARG`` ...), for its callers."""
    f = zoh_segment_function()
    sizes = {"ARG": f.sz_arg(), "RES": f.sz_res(), "IW": f.sz_iw(), "W": f.sz_w()}
    return [f"{prefix}ZOH_SZ_{k}{sep}{v}" for k, v in sizes.items()]


@lru_cache(maxsize=1)
def zoh_impact_function() -> ca.Function:
    """The full segment of :func:`zoh_segment_function` (impacts, contact), ``billiard_zoh_impact``."""
    x = ca.SX.sym("x", 4)
    k = ca.SX.sym("k", 2)
    c = ca.SX.sym("c", 2)
    u = ca.SX.sym("u", 2)
    par = ca.SX.sym("par", 4)
    rem = ca.SX.sym("rem")
    e, vrest = par[2], par[3]
    tj, side, aeff, kin = [], [], [], []
    for j in (0, 1):
        q, v, a, L, kj = x[j], x[2 + j], u[j], par[j], k[j]
        resting = ca.logic_and(kj != 0, kj * a >= 0)
        kj = ca.if_else(resting, kj, 0)  # released when the force turns away
        now0 = ca.logic_and(q <= 0, ca.logic_or(v < 0, ca.logic_and(v == 0, a < 0)))
        nowL = ca.logic_and(q >= L, ca.logic_or(v > 0, ca.logic_and(v == 0, a > 0)))
        t0 = _first_root(0.5 * a, v, q)
        tL = _first_root(0.5 * a, v, q - L)
        tt = ca.if_else(ca.logic_or(now0, nowL), 0, ca.fmin(t0, tL))
        tj.append(ca.if_else(resting, ca.inf, tt))
        side.append(ca.if_else(now0, 0, ca.if_else(nowL, 1, ca.if_else(t0 <= tL, 0, 1))))
        aeff.append(ca.if_else(resting, 0, a))
        kin.append(kj)
    tmin = ca.fmin(ca.fmin(tj[0], tj[1]), rem)
    tol = 1e-12 * (1 + rem)
    xn, kn, cn, hits, vb = [None] * 4, [None] * 2, [None] * 2, [0] * 4, [None] * 2
    for j in (0, 1):
        q, v, a, L = x[j], x[2 + j], aeff[j], par[j]
        qe = ca.fmin(ca.fmax(q + v * tmin + 0.5 * a * tmin * tmin, 0), L)
        ve = v + a * tmin
        vb[j] = ve
        hit = ca.logic_and(tj[j] <= tmin + tol, tj[j] <= rem + tol)
        into = ca.if_else(side[j] > 0, 1, -1)  # outward normal of the edge hit
        edge = side[j] * L
        out = ve * into > 0  # moving out: an impact
        graze_rest = ca.logic_and(ve == 0, u[j] * into > 0)
        pushed = u[j] * into > 0
        vout = -e * ve
        rest = ca.logic_and(pushed, ca.fabs(vout) < vrest)
        impact = ca.logic_and(hit, out)
        # the copy index: an impact moves the ball into the neighbouring copy
        up = (side[j] > 0) == (_parity_sign(c[j]) > 0)
        cn[j] = ca.if_else(impact, c[j] + ca.if_else(up, 1, -1), c[j])
        xn[j] = ca.if_else(hit, edge, qe)
        vimp = ca.if_else(rest, 0, vout)
        xn[2 + j] = ca.if_else(impact, vimp, ca.if_else(ca.logic_and(hit, graze_rest), 0, ve))
        kn[j] = ca.if_else(ca.logic_or(ca.logic_and(impact, rest), ca.logic_and(hit, ca.logic_and(
            ca.logic_not(out), graze_rest))), into, kin[j])
        hits[j] = ca.logic_and(impact, side[j] > 0)  # R (j = 0), T (j = 1)
        hits[2 + j] = ca.logic_and(impact, side[j] <= 0)  # L, B
    outs = ca.cse([ca.vertcat(*xn), ca.vertcat(*kn), ca.vertcat(*cn), tmin, ca.vertcat(*hits), ca.vertcat(*vb)])
    return ca.Function("billiard_zoh_impact", [x, k, c, u, par, rem], outs, _ZOH_IN, _ZOH_OUT)
