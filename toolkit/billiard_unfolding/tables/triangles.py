"""The three triangles whose reflections tile the plane: equilateral, 45-45-90, 30-60-90.

Each is given by exact (SymPy) vertices and lattice basis; every numeric quantity of the
table protocol is derived from them (:class:`~billiard_unfolding.tables.base.ReflectionTable`).
A copy's label is the word of edges reflected about (``()`` is P itself).
"""

from __future__ import annotations

import numpy as np  # noqa: F401 (the doctests use it)
import sympy as sp

from .._validate import positive
from .base import ReflectionTable

__all__ = ["EquilateralTriangle", "RightIsoscelesTriangle", "Triangle306090"]


def _triangle_halfspaces(V: list[sp.Matrix]) -> tuple[sp.Matrix, sp.Matrix]:
    """Outward unit normals and offsets of the edges ``V[i] -> V[i+1]`` (counter-clockwise)."""
    rows, hs = [], []
    for i in range(3):
        a, b = V[i], V[(i + 1) % 3]
        d = b - a
        n = sp.Matrix([d[1], -d[0]])
        n = sp.simplify(n / sp.sqrt(n.dot(n)))
        rows.append(n.T)
        hs.append(sp.simplify(n.dot(a)))
    return sp.Matrix.vstack(*rows), sp.Matrix(hs)


class _Triangle(ReflectionTable):
    dim = 2
    a: float

    def __init__(self, a: float):
        self.a = positive(self._param_name, a)
        self._freeze()

    _param_name = "side length a"

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.a!r})"

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and other.a == self.a

    def __hash__(self) -> int:
        return hash((type(self).__name__, self.a))

    @property
    def _A(self) -> sp.Expr:
        return sp.nsimplify(self.a) if float(self.a).is_integer() else sp.Float(self.a, 17)

    def exact_params(self) -> tuple[sp.Expr, ...]:
        """The parameters as exact numbers (the claims pass symbols instead)."""
        return (self._A,)

    def exact_halfspaces(self, params=None):
        return _triangle_halfspaces(self.exact_vertices(params))

    def exact_area(self, params=None):
        V = self.exact_vertices(params)
        return sp.Abs(sp.Matrix.hstack(V[1] - V[0], V[2] - V[0]).det()) / 2


class EquilateralTriangle(_Triangle):
    """Equilateral triangle of side ``a``: vertices (0, 0), (a, 0), (a/2, a sqrt3/2).

    Edges ``B`` (bottom, q2 = 0), ``R`` (right), ``L`` (left).

    Examples
    --------
    >>> t = EquilateralTriangle(1.0)
    >>> len(t.point_group()), t.lattice_basis.round(6).tolist()
    (6, [[1.5, 0.0], [0.866025, 1.732051]])
    >>> q, R, c = t.fold_with_copy([2.0, 1.0])
    >>> bool(t.contains(q, 1e-12)), np.allclose(R @ q + c, [2.0, 1.0])
    (True, True)
    """

    name = "equilateral"
    edge_names = ("B", "R", "L")
    point_group_order = 6
    fold_bound = 5

    def exact_vertices(self, params=None):
        (a,) = params or self.exact_params()
        return [sp.Matrix([0, 0]), sp.Matrix([a, 0]), sp.Matrix([a / 2, a * sp.sqrt(3) / 2])]

    def exact_lattice_basis(self, params=None):
        (a,) = params or self.exact_params()
        return sp.Matrix([[3 * a / 2, 0], [a * sp.sqrt(3) / 2, sp.sqrt(3) * a]])


class RightIsoscelesTriangle(_Triangle):
    """Isosceles right triangle (45-45-90) with legs ``a``: vertices (0, 0), (a, 0), (0, a).

    Edges ``B`` (q2 = 0), ``H`` (hypotenuse q1 + q2 = a), ``L`` (q1 = 0).

    Examples
    --------
    >>> t = RightIsoscelesTriangle(1.0)
    >>> len(t.point_group()), t.lattice_basis.tolist()
    (8, [[2.0, 0.0], [0.0, 2.0]])
    """

    name = "right-isosceles"
    _param_name = "leg length a"
    edge_names = ("B", "H", "L")
    point_group_order = 8
    fold_bound = 4

    def exact_vertices(self, params=None):
        (a,) = params or self.exact_params()
        return [sp.Matrix([0, 0]), sp.Matrix([a, 0]), sp.Matrix([0, a])]

    def exact_lattice_basis(self, params=None):
        (a,) = params or self.exact_params()
        return sp.Matrix([[2 * a, 0], [0, 2 * a]])


class Triangle306090(_Triangle):
    """30-60-90 triangle with short leg ``a``: vertices (0, 0), (sqrt3 a, 0), (0, a).

    Right angle at the origin, 30 degrees at ``(sqrt3 a, 0)``, 60 degrees at ``(0, a)``.
    Edges ``B`` (q2 = 0, the long leg), ``H`` (hypotenuse, length 2a), ``L`` (q1 = 0, the
    short leg).

    Examples
    --------
    >>> t = Triangle306090(1.0)
    >>> len(t.point_group())
    12
    """

    name = "30-60-90"
    _param_name = "short leg a"
    edge_names = ("B", "H", "L")
    point_group_order = 12
    fold_bound = 8

    def exact_vertices(self, params=None):
        (a,) = params or self.exact_params()
        return [sp.Matrix([0, 0]), sp.Matrix([sp.sqrt(3) * a, 0]), sp.Matrix([0, a])]

    def exact_lattice_basis(self, params=None):
        (a,) = params or self.exact_params()
        return sp.Matrix([[2 * sp.sqrt(3) * a, sp.sqrt(3) * a], [0, 3 * a]])
