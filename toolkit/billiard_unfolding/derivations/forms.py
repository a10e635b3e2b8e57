"""SymPy forms of every map of the paper: the single source of truth the numeric code is tested against.

The table maps act axis by axis, so they are written for one axis (``x`` a coordinate of
P_inf, ``L`` the side length, ``j`` the copy index along that axis) and applied to both
axes by :func:`per_axis`.  The torus forms take both coordinates.

Corrected forms carry no suffix; the forms as printed in the paper end in ``_printed``.

Examples
--------
>>> f = sp.lambdify((X, L), fold(X, L), "numpy")
>>> float(f(4.0, 3.0))
2.0
"""

from __future__ import annotations

import sympy as sp

__all__ = [
    "L1",
    "L2",
    "Q1",
    "Q2",
    "A_printed",
    "A_reflection",
    "J",
    "L",
    "X",
    "clifford_torus",
    "copy_index",
    "edges",
    "edges_printed",
    "fold",
    "four_to_table",
    "four_to_table_cases",
    "four_to_table_printed",
    "mod2L",
    "per_axis",
    "radii",
    "sigma",
    "torus",
    "torus_implicit",
    "torus_implicit_printed",
    "torus_inverse",
    "torus_inverse_printed",
    "unfold",
]

L = sp.Symbol("L", positive=True)
L1, L2 = sp.symbols("L1 L2", positive=True)
X = sp.Symbol("x", real=True)
Q1, Q2 = sp.symbols("q1 q2", real=True)
J = sp.Symbol("j", integer=True)


# --------------------------------------------------------------------- one axis
def fold(x, L):
    """``P_inf -> P`` along one axis: the triangle wave ``L - |mod(x, 2L) - L|``."""
    return L - sp.Abs(sp.Mod(x, 2 * L) - L)


def sigma(x, L):
    """``sigma_j`` of Section 2.1: +1 on the closed even copies, -1 on the open odd ones."""
    return sp.Piecewise((1, sp.Mod(x, 2 * L) <= L), (-1, True))


def unfold(q, j, L):
    """``P -> P_inf`` in copy ``j``: ``j L + q`` for even ``j``, ``(j + 1) L - q`` for odd ``j``."""
    p = sp.Integer(-1) ** j
    return (j + (1 - p) / 2) * L + p * q


def copy_index(x, L):
    """Index of the copy containing ``x``: ``floor(x / L)``."""
    return sp.floor(x / L)


def mod2L(x, L):
    """``P_inf -> P4`` along one axis (Section 4)."""
    return sp.Mod(x, 2 * L)


def four_to_table(x4, L):
    """``P4 -> P`` along one axis, corrected: identity on ``[0, L]``, ``x -> 2L - x`` on ``(L, 2L)``."""
    return sp.Piecewise((x4, x4 <= L), (2 * L - x4, True))


def per_axis(form, *args):
    """Apply a one-axis form to both axes: ``per_axis(fold, (x1, x2), (L1, L2))``."""
    return sp.Matrix([form(*(a[i] for a in args)) for i in range(2)])


# ------------------------------------------------------------------------ edges
def edges_printed(q1=Q1, q2=Q2, L1=L1, L2=L2) -> dict:
    """The edges of Section 2 as printed: ``{name: expression that vanishes on the edge}``."""
    return {"R": q1 - L1, "T": q2 - L2, "L": q1, "B": q1}


def edges(q1=Q1, q2=Q2, L1=L1, L2=L2) -> dict:
    """The edges, corrected: the bottom edge B is ``q2 = 0``."""
    return {"R": q1 - L1, "T": q2 - L2, "L": q1, "B": q2}


# ------------------------------------------------------ homogeneous reflections
def A_printed(wall: str, L1=L1, L2=L2) -> sp.Matrix:
    """The matrices ``A_R, A_T, A_L, A_B`` exactly as printed in Section 3."""
    offsets = {"R": (0, L1), "T": (1, L2), "L": (0, -L1), "B": (1, -L2)}
    return _reflection(*offsets[wall])


def A_reflection(wall: str, L1=L1, L2=L2) -> sp.Matrix:
    """Reflections about the edges of P: ``x -> 2 L1 - x`` (R), ``y -> 2 L2 - y`` (T), ``x -> -x`` (L), "
    "``y -> -y`` (B)."""
    offsets = {"R": (0, 2 * L1), "T": (1, 2 * L2), "L": (0, 0), "B": (1, 0)}
    return _reflection(*offsets[wall])


def _reflection(axis: int, offset) -> sp.Matrix:
    A = sp.eye(3)
    A[axis, axis] = -1
    A[axis, 2] = offset
    return A


def four_to_table_printed(L1=L1, L2=L2):
    """Section 4's printed ``P4 -> P`` map: list of ``(matrix, condition)`` in the printed order.

    Conditions are predicates on a numeric point ``(x1, x2)`` (copies closed, as printed).
    """

    def inside(j1, j2):
        return lambda p: j1 * L1 <= p[0] <= (j1 + 1) * L1 and j2 * L2 <= p[1] <= (j2 + 1) * L2

    AR, AT, AL = (A_printed(w, L1, L2) for w in "RTL")
    p00, p10, p11 = inside(0, 0), inside(1, 0), inside(1, 1)
    return [
        (sp.eye(3), p00),
        (AR.inv(), lambda p: p10(p) and not p00(p)),
        (AR.inv() * AT.inv(), lambda p: p11(p) and not (p00(p) or p10(p))),
        # printed: "in P_{1,0} and not in P_{0,0} u P_{1,0} u P_{1,1}" -- an empty set
        (AR.inv() * AT.inv() * AL.inv(), lambda p: p10(p) and not (p00(p) or p10(p) or p11(p))),
    ]


def four_to_table_cases(L1=L1, L2=L2):
    """The map ``P4 -> P`` in the printed format, corrected: ``q_j -> 2 L_j - q_j`` on the odd copies.

    A list of ``(matrix, condition)`` (first match wins) like :func:`four_to_table_printed`,
    with ``A_R, A_T`` the reflections about the edges (:func:`A_reflection`).
    """

    def inside(j1, j2):
        return lambda p: j1 * L1 <= p[0] <= (j1 + 1) * L1 and j2 * L2 <= p[1] <= (j2 + 1) * L2

    AR, AT = (A_reflection(w, L1, L2) for w in "RT")
    return [(sp.eye(3), inside(0, 0)), (AR.inv(), inside(1, 0)), (AR.inv() * AT.inv(), inside(1, 1)),
            (AT.inv(), inside(0, 1))]


# ------------------------------------------------------------------------ torus
def radii(L1=L1, L2=L2):
    """``(R, r) = (L1 / (2 pi), L2 / (2 pi))`` of Section 4."""
    return L1 / (2 * sp.pi), L2 / (2 * sp.pi)


def torus(q1=Q1, q2=Q2, L1=L1, L2=L2) -> sp.Matrix:
    """The torus map (5)."""
    R, r = radii(L1, L2)
    rho = R + r * sp.cos(sp.pi * q2 / L2)
    return sp.Matrix(
        [rho * sp.cos(sp.pi * q1 / L1), rho * sp.sin(sp.pi * q1 / L1), r * sp.sin(sp.pi * q2 / L2)]
    )


def clifford_torus(q1=Q1, q2=Q2, L1=L1, L2=L2) -> sp.Matrix:
    """The flat (Clifford) torus in R^4: ``(L_j / pi) (cos, sin)(pi q_j / L_j)``, the correction of the
    geodesic remark of Section 4 (its induced metric is the identity)."""
    th1, th2 = sp.pi * q1 / L1, sp.pi * q2 / L2
    return sp.Matrix([L1 / sp.pi * sp.cos(th1), L1 / sp.pi * sp.sin(th1),
                      L2 / sp.pi * sp.cos(th2), L2 / sp.pi * sp.sin(th2)])


def torus_implicit(x, y, z, R, r):
    """The implicit equation of the torus, corrected: ``(x^2+y^2+z^2+R^2-r^2)^2 - 4 R^2 (x^2+y^2)``."""
    return (x**2 + y**2 + z**2 + R**2 - r**2) ** 2 - 4 * R**2 * (x**2 + y**2)


def torus_implicit_printed(x, y, z, R, r):
    """The polynomial ``g`` of Lemma 1 exactly as printed."""
    return (
        x**4 + 2 * x**2 * y**2 + 2 * x**2 * z**2 + (-2 * R**2 - 2 * r**2) * x**2 + y**4 + r**4
        + 2 * y**2 * z**2 + (R**2 - 2 * r**2 - 2) * y**2 + z**4 + (2 * R**2 - 2 * r**2) * z**2
        + R**4 - 2 * R**2 * r**2
    )


def _inverse_cos_sin(x, y, z, R, r):
    """(6a), (6b): ``(c1, s1, c2, s2)``."""
    S = x**2 + y**2 + z**2
    c2 = (-(R**2) - r**2 + S) / (2 * r * R)
    s2 = z / r
    c1 = 2 * R * x / (R**2 - r**2 + S)
    s1 = 2 * R * y / (R**2 - r**2 + S)
    return c1, s1, c2, s2


def torus_inverse_printed(x, y, z, L1=L1, L2=L2) -> sp.Matrix:
    """The inverse (6) exactly as printed: ``q_j = (L_j / pi) atan2(s_j, c_j)``."""
    R, r = radii(L1, L2)
    c1, s1, c2, s2 = _inverse_cos_sin(x, y, z, R, r)
    return sp.Matrix([L1 / sp.pi * sp.atan2(s1, c1), L2 / sp.pi * sp.atan2(s2, c2)])


def torus_inverse(x, y, z, L1=L1, L2=L2) -> sp.Matrix:
    """The inverse (6), corrected to land in P4: ``q_j = mod((L_j / pi) atan2(s_j, c_j), 2 L_j)``."""
    q = torus_inverse_printed(x, y, z, L1, L2)
    return sp.Matrix([sp.Mod(q[0], 2 * L1), sp.Mod(q[1], 2 * L2)])
