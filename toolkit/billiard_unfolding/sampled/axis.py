"""One axis of the table in CasADi SX: the parity of a copy, unfolding, folding, the first crossing.

Along axis ``j`` the table is ``[0, L]`` and its copy ``c`` (an integer) is ``[c L, (c + 1) L]``
in P_inf; an even copy is a translate of the table, an odd one its mirror image.  These
functions are the one place of those maps in the sampled-data Functions; the plant's impact
time and the estimator's crossing time are both :func:`_first_root` of the motion under a
held force, which is quadratic in time.
"""

from __future__ import annotations

import casadi as ca


def _parity_sign(c):
    """+1 for an even copy index, -1 for an odd one (``c`` an integer-valued SX)."""
    return 1 - 2 * (c - 2 * ca.floor(c / 2))


def _unfold(x, c, L):
    """Unfolding of ``x`` in P into the copy ``c``: ``c L + x`` (even), ``(c + 1) L - x`` (odd)."""
    s = _parity_sign(c)
    return ca.if_else(s > 0, c * L + x, (c + 1) * L - x)


def _fold(y, L):
    """``(fold of the unfolded y into [0, L], sigma, copy)`` with the copy ``floor(y / L)``."""
    c = ca.floor(y / L)
    s = _parity_sign(c)
    return ca.if_else(s > 0, y - c * L, (c + 1) * L - y), s, c


def _first_root(a2, b, c):
    """Smallest ``t > 0`` with ``a2 t^2 + b t + c = 0`` (``inf`` if none), cancellation-free."""
    inf = ca.inf
    lin = ca.if_else(b != 0, -c / ca.if_else(b != 0, b, 1), inf)
    lin = ca.if_else(lin > 0, lin, inf)
    disc = b * b - 4 * a2 * c
    sq = ca.sqrt(ca.fmax(disc, 0))
    qq = -0.5 * (b + ca.if_else(b >= 0, sq, -sq))
    safe_a = ca.if_else(a2 != 0, a2, 1)
    safe_q = ca.if_else(qq != 0, qq, 1)
    r1 = ca.if_else(qq != 0, qq / safe_a, inf)
    r2 = ca.if_else(qq != 0, c / safe_q, inf)
    r1 = ca.if_else(r1 > 0, r1, inf)
    r2 = ca.if_else(r2 > 0, r2, inf)
    quad = ca.if_else(disc < 0, inf, ca.fmin(r1, r2))
    return ca.if_else(a2 == 0, lin, quad)
