"""The impact law (1a)/(1b) with restitution (Remark 3) and the rule for resting contact.

One CasADi Function, :func:`impact_function`, that every plant with restitution calls on
the normal components of an impact: the boxes' hybrid contact model (its ``transition``),
and, generated into C, the plant FMU in Model Exchange.  The rebound speed is ``e`` times
the speed into the edge; the impact becomes resting contact when the force pushes the ball
onto the edge and either the rebound is slower than ``v_rest`` or, for ``e < 1``, the rest of
the Zeno sequence under that push would last less than ``rest_time`` (an integrator cannot
resolve the ever closer bounces of that sequence).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

__all__ = ["impact_function"]


@lru_cache(maxsize=1)
def impact_function() -> ca.Function:
    """``billiard_impact(vn, an, e, v_rest, rest_time) -> (vb, rest)``: one impact, normal components.

    ``vn > 0`` is the speed into the edge, ``an`` the force's component into
    the edge (``> 0``: it pushes the ball onto the edge); the rebound speed is ``vb = e vn``.
    The impact becomes resting contact (``rest = 1``) if the force pushes onto the edge and
    either ``vb < v_rest`` or, for ``e < 1``, the rest of the Zeno sequence under that push,
    ``2 vb / (an (1 - e))`` (the flights ``2 e^n vb / an`` summed), is shorter than ``rest_time``.

    Examples
    --------
    >>> f = impact_function()
    >>> [[float(v) for v in f(vn, 1.0, 0.5, 1e-6, 0.05)] for vn in (1.0, 0.01)]
    [[0.5, 0.0], [0.005, 1.0]]
    """
    vn, an, e, v_rest, rest_time = (ca.SX.sym(n) for n in ("vn", "an", "e", "v_rest", "rest_time"))
    vb = e * vn
    zeno_left = 2 * vb / (ca.fmax(an, 1e-300) * ca.fmax(1 - e, 1e-300))
    short = ca.logic_and(e < 1, zeno_left < rest_time)
    rest = ca.logic_and(an > 0, ca.logic_or(vb < v_rest, short))
    return ca.Function("billiard_impact", [vn, an, e, v_rest, rest_time], [vb, rest],
                       ["vn", "an", "e", "v_rest", "rest_time"], ["vb", "rest"])
