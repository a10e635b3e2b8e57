"""Tables whose reflections tile space: the table protocol and its five implementations.

A table is a convex polytope ``P = {q : n_i . q <= h_i}`` (``n_i`` the outward unit normal
of edge i, ``h_i`` its offset) whose mirror images about its edges, again and again, tile
the plane (or R^n).  In the plane exactly four polygons do: the rectangle, the equilateral
triangle, the isosceles right triangle (45-45-90) and the 30-60-90 triangle; in R^n the
box does (and others this module does not need).  The reflections generate a
crystallographic group W; a copy of the table is an element ``g = (R, c)`` of W,
``q_inf = R q + c``, with ``R`` in the finite *point group* and the pure translations of W
forming the *lattice* Lambda (``W = Lambda x| point group`` for these tables).

Frames (every triangle has a vertex at the origin and an edge on the q1 axis):

=====================  ==============  ==================================  ======  ==========================
table                  parameter       vertices                            |G0|    lattice basis (columns)
=====================  ==============  ==================================  ======  ==========================
``EquilateralTriangle`` side ``a``      (0, 0), (a, 0), (a/2, a sqrt3/2)    6       (3a/2, sqrt3 a/2), (0, sqrt3 a)
``RightIsoscelesTriangle`` leg ``a``    (0, 0), (a, 0), (0, a)              8       (2a, 0), (0, 2a)
``Triangle306090``     short leg ``a``  (0, 0), (sqrt3 a, 0), (0, a)        12      (2 sqrt3 a, 0), (sqrt3 a, 3a)
``Box(L1, ..., Ln)``   sides ``L_j``    [0, L1] x ... x [0, Ln]             2^n     2 L_j e_j
=====================  ==============  ==================================  ======  ==========================

(The 30-60-90 triangle has its right angle at the origin, its 30 degree angle at
``(sqrt3 a, 0)`` and its 60 degree angle at ``(0, a)``; the hypotenuse is ``2a``.)

Folding ``P_inf -> P`` (:meth:`ReflectionTable.fold_with_copy`) first subtracts the lattice
vector that brings the point into the cell ``B [0, 1)^n`` (a translation is an element of
W), then reflects about an edge whose half-plane the point violates until it is inside,
composing the reflections into the copy.  Each reflection about a violated edge of P
lowers by exactly one the number of mirror lines of the tiling that separate the point
from the interior of P (the exchange lemma for the chambers of a reflection group), so the
loop ends after exactly that many steps; from the cell that number is at most
:attr:`ReflectionTable.fold_bound` (2 for the rectangle, 5, 4 and 8 for the equilateral, the
right isosceles and the 30-60-90 triangle, ``n`` for the box; claim ``<shape>_fold_unfold`` checks it).

The rectangle :class:`~billiard_unfolding.Table` keeps its own API; :func:`as_shape` gives
its protocol view (a two-dimensional :class:`Box` with the paper's edge names R, T, L, B).
"""

from __future__ import annotations

from functools import cached_property
from typing import Protocol, runtime_checkable

import numpy as np
import sympy as sp

from .._validate import positive

__all__ = [
    "SHAPES",
    "Box",
    "EquilateralTriangle",
    "ReflectionTable",
    "RightIsoscelesTriangle",
    "TableProtocol",
    "Triangle306090",
    "as_shape",
    "make_shape",
]

#: points within this multiple of the table's size of an edge count as on it
_TOL = 1e-12
_MAX_FOLD = 64


@runtime_checkable
class TableProtocol(Protocol):
    """What the generic hybrid and exact solvers need from a table."""

    dim: int
    edge_names: tuple[str, ...]

    @property
    def normals(self) -> np.ndarray: ...  # (m, n) outward unit normals

    @property
    def offsets(self) -> np.ndarray: ...  # (m,) with P = {q : normals @ q <= offsets}

    def reflection(self, i: int) -> tuple[np.ndarray, np.ndarray]: ...

    def fold_with_copy(self, q_inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def unfold(self, q, copy) -> np.ndarray: ...

    def point_group(self) -> np.ndarray: ...

    @property
    def lattice_basis(self) -> np.ndarray: ...


class ReflectionTable:
    """A convex polytope ``{q : dot(n_i, q) <= h_i}`` whose reflections tile R^n.

    Subclasses give the exact (SymPy) vertices or half-spaces, the edge names and the
    exact lattice basis; every numeric quantity is derived from those.

    Copies are pairs ``(R, c)`` (``R`` an (n, n) orthogonal matrix, ``c`` an n-vector):
    the copy maps a point ``q`` of P to ``R q + c`` in P_inf.
    """

    dim: int
    edge_names: tuple[str, ...]
    name: str = "table"

    # ------------------------------------------------------------ exact data
    def exact_params(self) -> tuple[sp.Expr, ...]:  # pragma: no cover - interface
        """The table's parameters as exact numbers (every ``exact_*`` method takes others,
        e.g. SymPy symbols, as ``params``)."""
        raise NotImplementedError

    def exact_halfspaces(self, params=None) -> tuple[sp.Matrix, sp.Matrix]:  # pragma: no cover - interface
        """``(N, h)``: rows of N the outward unit normals, exact."""
        raise NotImplementedError

    def exact_lattice_basis(self, params=None) -> sp.Matrix:  # pragma: no cover - interface
        """Columns: a basis of the translation lattice, exact."""
        raise NotImplementedError

    def exact_vertices(self, params=None) -> list[sp.Matrix]:  # pragma: no cover - interface
        raise NotImplementedError

    #: the size of the point group, as documented (claim ``<shape>_group`` checks it)
    point_group_order: int = 0
    #: most reflections the fold needs from a point of the lattice cell (see module doc)
    fold_bound: int = 0

    # ---------------------------------------------------------- numeric data
    @cached_property
    def normals(self) -> np.ndarray:
        """(m, n) outward unit normals of the edges."""
        N = np.array(self.exact_halfspaces()[0].evalf(17), dtype=float)
        N.setflags(write=False)
        return N

    @cached_property
    def offsets(self) -> np.ndarray:
        """(m,) offsets: P = {q : normals @ q <= offsets}."""
        h = np.array(self.exact_halfspaces()[1].evalf(17), dtype=float).reshape(-1)
        h.setflags(write=False)
        return h

    @cached_property
    def lattice_basis(self) -> np.ndarray:
        """(n, n) basis of the translation lattice, as columns."""
        B = np.array(self.exact_lattice_basis().evalf(17), dtype=float)
        B.setflags(write=False)
        return B

    @cached_property
    def vertices(self) -> np.ndarray:
        """Vertices of P (for a polygon, in counter-clockwise order)."""
        return np.array([np.array(v.evalf(17), dtype=float).reshape(-1) for v in self.exact_vertices()])

    @cached_property
    def scale(self) -> float:
        """The diameter of P (tolerances are relative to it)."""
        V = self.vertices
        return float(np.max(np.linalg.norm(V[:, None] - V[None], axis=-1)))

    @cached_property
    def centroid(self) -> np.ndarray:
        return self.vertices.mean(axis=0)

    # ----------------------------------------------------------- membership
    def signed_distance(self, q) -> np.ndarray:
        """``h_i - dot(n_i, q)`` for every edge (last axis m): >= 0 on the inside of edge i."""
        return self.offsets - np.asarray(q, dtype=float) @ self.normals.T

    def contains(self, q, tol: float = 0.0) -> np.ndarray:
        """True where ``q`` lies in P (closed), up to ``tol``."""
        return np.all(self.signed_distance(q) >= -tol, axis=-1)

    def check_in_table(self, name: str, q, tol: float = 1e-12) -> np.ndarray:
        """Return ``q`` as an array, or raise ``ValueError`` naming ``name`` if outside P."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.dim,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name} must be {self.dim} finite numbers, got {np.asarray(q).tolist()}")
        if not bool(self.contains(q, tol * self.scale)):
            raise ValueError(f"{name} = {q.tolist()} lies outside the table {self!r}")
        return q

    # ---------------------------------------------------------------- copies
    def reflection(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(S_i, 2 h_i n_i)``: the reflection about edge i, ``q -> S_i q + 2 h_i n_i``."""
        n = self.normals[i]
        return np.eye(self.dim) - 2.0 * np.outer(n, n), 2.0 * self.offsets[i] * n

    def identity(self) -> tuple[np.ndarray, np.ndarray]:
        return np.eye(self.dim), np.zeros(self.dim)

    def compose(self, g, h) -> tuple[np.ndarray, np.ndarray]:
        """``g o h`` for copies ``(R, c)``."""
        return g[0] @ h[0], g[0] @ h[1] + g[1]

    def copy_of_word(self, word) -> tuple[np.ndarray, np.ndarray]:
        """The copy reached by reflecting about the edges in ``word``, each an edge of the copy reached so far.

        That is ``s_{w0} o s_{w1} o ...`` (right multiplication)."""
        g = self.identity()
        for i in word:
            i = int(i)
            if not 0 <= i < len(self.edge_names):
                raise ValueError(f"edge index must be in 0..{len(self.edge_names) - 1}, got {i}")
            g = self.compose(g, self.reflection(i))
        return g

    def unfold(self, q, copy) -> np.ndarray:
        """``P -> P_inf`` in copy ``copy = (R, c)``: ``R q + c`` (vectorised over q)."""
        R, c = (np.asarray(a, dtype=float) for a in copy)
        return np.einsum("...ij,...j->...i", R, np.asarray(q, dtype=float)) + c

    def unfold_velocity(self, dq, copy) -> np.ndarray:
        return np.einsum("...ij,...j->...i", np.asarray(copy[0], dtype=float), np.asarray(dq, dtype=float))

    def fold_with_copy(self, q_inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``P_inf -> P`` with the copy: ``(q, R, c)`` such that ``q_inf = R q + c``, q in P.

        Vectorised over the leading axes of ``q_inf``.  On an edge shared by two copies the
        result is the one reached first (either is valid).
        """
        x = np.asarray(q_inf, dtype=float)
        if x.shape[-1:] != (self.dim,):
            raise ValueError(f"q_inf must have last axis {self.dim}, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("q_inf must be finite")
        shape = x.shape[:-1]
        p = x.reshape(-1, self.dim).copy()
        B = self.lattice_basis
        k = np.floor(np.linalg.solve(B, p.T).T + 1e-13)  # lattice cell
        c = k @ B.T
        p = p - c
        R = np.broadcast_to(np.eye(self.dim), (p.shape[0], self.dim, self.dim)).copy()
        N, h = self.normals, self.offsets
        tol = _TOL * self.scale
        for _ in range(_MAX_FOLD):
            viol = p @ N.T - h
            i = np.argmax(viol, axis=1)
            bad = viol[np.arange(len(p)), i] > tol
            if not bad.any():
                break
            n = N[i[bad]]
            d = viol[bad, i[bad]]
            p[bad] -= 2.0 * d[:, None] * n  # p <- s_i p
            Rb = R[bad]
            # g <- g o s_i:  (R S_i, R (2 h_i n_i) + c)
            c[bad] += 2.0 * h[i[bad]][:, None] * np.einsum("kij,kj->ki", Rb, n)
            R[bad] = Rb - 2.0 * np.einsum("kij,kj,kl->kil", Rb, n, n)
        else:  # pragma: no cover - the bound is proved (claim <shape>_fold_unfold)
            raise RuntimeError("fold did not terminate")
        return p.reshape(*shape, self.dim), R.reshape(*shape, self.dim, self.dim), c.reshape(*shape, self.dim)

    def fold(self, q_inf) -> np.ndarray:
        """``P_inf -> P``."""
        return self.fold_with_copy(q_inf)[0]

    def fold_steps(self, q_inf) -> np.ndarray:
        """Reflections the fold needs after the lattice reduction (the number of mirror lines
        separating the reduced point from P's interior)."""
        x = np.asarray(q_inf, dtype=float).reshape(-1, self.dim)
        B = self.lattice_basis
        p = x - np.floor(np.linalg.solve(B, x.T).T + 1e-13) @ B.T
        steps = np.zeros(len(p), dtype=int)
        N, h = self.normals, self.offsets
        for _ in range(_MAX_FOLD):
            viol = p @ N.T - h
            i = np.argmax(viol, axis=1)
            bad = viol[np.arange(len(p)), i] > _TOL * self.scale
            if not bad.any():
                break
            p[bad] -= 2.0 * viol[bad, i[bad]][:, None] * N[i[bad]]
            steps[bad] += 1
        return steps

    # --------------------------------------------------------------- group
    def point_group(self) -> np.ndarray:
        """The point group: the distinct linear parts of W, (order, n, n), identity first."""
        mats = [np.eye(self.dim)]
        gens = [self.reflection(i)[0] for i in range(len(self.edge_names))]
        frontier = list(mats)
        while frontier:
            new = []
            for M in frontier:
                for S in gens:
                    P = M @ S
                    if not any(np.allclose(P, Q, atol=1e-12) for Q in mats):
                        mats.append(P)
                        new.append(P)
            frontier = new
            if len(mats) > 1000:  # pragma: no cover - not crystallographic
                raise RuntimeError("the point group is not finite")
        return np.array(mats)

    def cell_copies(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """One copy per point-group element, translated by the lattice into the cell
        ``B [0, 1)^n`` (by its centroid): the copies that make up the torus's P4."""
        B = self.lattice_basis
        out = []
        for R in self.point_group():
            g = self._copy_with_linear_part(R)
            cen = g[0] @ self.centroid + g[1]
            k = np.floor(np.linalg.solve(B, cen))
            out.append((g[0], g[1] - B @ k))
        return out

    def _copy_with_linear_part(self, R) -> tuple[np.ndarray, np.ndarray]:
        """Some element of W with linear part R (breadth-first over words)."""
        frontier = [self.identity()]
        seen = {self._key(frontier[0])}
        for _ in range(40):
            new = []
            for g in frontier:
                if np.allclose(g[0], R, atol=1e-12):
                    return g
                for i in range(len(self.edge_names)):
                    h = self.compose(g, self.reflection(i))
                    key = self._key(h)
                    if key not in seen:
                        seen.add(key)
                        new.append(h)
            frontier = new
        raise RuntimeError("no copy with this linear part")  # pragma: no cover

    @staticmethod
    def _key(g) -> tuple:
        return tuple(np.round(np.concatenate([g[0].ravel(), g[1]]), 9).tolist())

    # --------------------------------------------------------------- misc
    def area(self) -> float:
        """Area (volume) of P."""
        return float(self.exact_area())

    def exact_area(self, params=None) -> sp.Expr:  # pragma: no cover - interface
        raise NotImplementedError

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """Uniform random points of P."""
        V = self.vertices
        if self.dim == 2 and len(V) == 3:
            w = rng.dirichlet(np.ones(3), size=size)
            return w @ V
        lo, hi = V.min(axis=0), V.max(axis=0)
        return lo + rng.random((size, self.dim)) * (hi - lo)

    def to_cell_coordinates(self, q_inf) -> np.ndarray:
        """``B^-1 q_inf mod 1``: coordinates on the torus P_inf / Lambda, in [0, 1)^n."""
        x = np.asarray(q_inf, dtype=float)
        s = np.linalg.solve(self.lattice_basis, x.reshape(-1, self.dim).T).T
        return np.mod(s, 1.0).reshape(x.shape)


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


class Box(ReflectionTable):
    """The box of sides ``L1, L2, L3`` (any number): the rectangle's rules axis by axis.

    ``[0, L1] x ... x [0, Ln]``.

    Faces ``x{j}=0`` and ``x{j}=L{j}`` (for n = 2 :func:`as_shape` names them L, R, B, T).

    Examples
    --------
    >>> b = Box(3.0, 1.0, 2.0)
    >>> b.fold([4.0, 2.5, -1.0]).tolist()
    [2.0, 0.5, 1.0]
    >>> len(b.point_group())
    8
    """

    name = "box"

    def __init__(self, *lengths: float, edge_names: tuple[str, ...] | None = None):
        if len(lengths) < 1:
            raise ValueError("Box needs at least one side length L1, ..., Ln (each > 0)")
        self.lengths = np.array([positive(f"box side L{j + 1}", v) for j, v in enumerate(lengths)])
        self.lengths.setflags(write=False)
        self.dim = len(lengths)
        names = tuple(n for j in range(self.dim) for n in (f"x{j + 1}=0", f"x{j + 1}=L{j + 1}"))
        if edge_names is not None:
            if len(edge_names) != 2 * self.dim:
                raise ValueError(f"edge_names must have {2 * self.dim} names, got {len(edge_names)}")
            names = tuple(edge_names)
        self.edge_names = names
        self.point_group_order = 2**self.dim
        self.fold_bound = self.dim

    def __repr__(self) -> str:
        return f"Box({', '.join(repr(float(v)) for v in self.lengths)})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Box) and np.array_equal(other.lengths, self.lengths)

    def __hash__(self) -> int:
        return hash(("Box", tuple(self.lengths)))

    def exact_params(self) -> tuple[sp.Expr, ...]:
        return tuple(sp.nsimplify(v) if float(v).is_integer() else sp.Float(v, 17) for v in self.lengths)

    def exact_halfspaces(self, params=None):
        rows, hs = [], []
        for j, Lj in enumerate(params or self.exact_params()):
            e = sp.zeros(1, self.dim)
            e[j] = 1
            rows += [-e, e]
            hs += [0, Lj]
        return sp.Matrix.vstack(*rows), sp.Matrix(hs)

    def exact_lattice_basis(self, params=None):
        return sp.diag(*[2 * v for v in (params or self.exact_params())])

    def exact_vertices(self, params=None):
        L = params or self.exact_params()
        corners = np.array(np.meshgrid(*[[0, 1]] * self.dim, indexing="ij")).reshape(self.dim, -1).T
        return [sp.Matrix([L[j] * int(b[j]) for j in range(self.dim)]) for b in corners]

    def exact_area(self, params=None):
        return sp.prod(params or self.exact_params())

    @cached_property
    def centroid(self) -> np.ndarray:
        return self.lengths / 2

    @cached_property
    def scale(self) -> float:
        """The diameter of the box, ``|(L1, ..., Ln)|`` (its 2^n vertices are not needed)."""
        return float(np.linalg.norm(self.lengths))

    def fold_with_copy(self, q_inf):
        """Axis by axis: the triangle wave ``L - |mod(q, 2L) - L|`` (as :class:`Table`)."""
        x = np.asarray(q_inf, dtype=float)
        if x.shape[-1:] != (self.dim,):
            raise ValueError(f"q_inf must have last axis {self.dim}, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("q_inf must be finite")
        L = self.lengths
        m = np.mod(x, 2 * L)
        odd = m > L
        s = np.where(odd, -1.0, 1.0)
        q = L - np.abs(m - L)
        c = x - s * q
        R = s[..., :, None] * np.eye(self.dim)
        return q, R, c

    def sample(self, rng, size):
        return rng.random((size, self.dim)) * self.lengths


def as_shape(table) -> Box:
    """The protocol view of a rectangle :class:`~billiard_unfolding.Table` (edges L, R, B, T).

    Examples
    --------
    >>> from billiard_unfolding import Table
    >>> s = as_shape(Table(3.0, 1.0))
    >>> s.edge_names, s.fold([4.0, 2.5]).tolist()
    (('L', 'R', 'B', 'T'), [2.0, 0.5])
    """
    from ..table import Table

    if isinstance(table, ReflectionTable):
        return table
    if not isinstance(table, Table):
        raise TypeError(f"table must be a Table or a ReflectionTable, got {type(table).__name__}")
    return Box(table.L1, table.L2, edge_names=("L", "R", "B", "T"))


#: ``--shape`` name -> (constructor, names of its parameters)
SHAPES: dict[str, tuple[type, tuple[str, ...]]] = {
    "rectangle": (Box, ("L1", "L2")),
    "equilateral": (EquilateralTriangle, ("a",)),
    "right-isosceles": (RightIsoscelesTriangle, ("a",)),
    "30-60-90": (Triangle306090, ("a",)),
    "box": (Box, ("L1", "...", "Ln")),
}


def make_shape(name: str, *params: float) -> ReflectionTable:
    """The table called ``name`` (a key of :data:`SHAPES`) with its parameters.

    Examples
    --------
    >>> make_shape("equilateral", 2.0)
    EquilateralTriangle(2.0)
    >>> make_shape("box", 1, 2, 3)
    Box(1.0, 2.0, 3.0)
    """
    if name not in SHAPES:
        raise ValueError(f"shape must be one of {', '.join(SHAPES)}, got {name!r}")
    cls, names = SHAPES[name]
    if name == "rectangle":
        if len(params) != 2:
            raise ValueError(f"shape 'rectangle' takes 2 side lengths L1 L2, got {len(params)}")
        return Box(*params, edge_names=("L", "R", "B", "T"))
    if name == "box":
        return Box(*params)
    if len(params) != 1:
        raise ValueError(f"shape {name!r} takes one parameter {names[0]} (> 0), got {len(params)}")
    return cls(params[0])
