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

Every table also has its own label of a copy, the form a user writes it in: the integer
index ``j`` of the copy ``P_{j1,...,jn}`` for a box (the paper's rectangle is the 2-D box
:class:`~billiard_unfolding.Table`), the word of edges reflected about for a triangle.
:meth:`ReflectionTable.copy` turns a label into ``(R, c)``; the solvers work with ``(R, c)``
only (:meth:`ReflectionTable.place`).
"""

from __future__ import annotations

import dataclasses
from functools import cached_property
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["ReflectionTable", "TableProtocol", "finite_array"]

def finite_array(name: str, x) -> np.ndarray:
    """``x`` as a float array; ``ValueError`` naming ``name`` if an entry is not a finite number."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be finite numbers, got {x!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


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

    def copy(self, label) -> tuple[np.ndarray, np.ndarray]: ...  # the table's label of a copy -> (R, c)

    def place(self, q, g) -> np.ndarray: ...  # R q + c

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

    def _freeze(self) -> None:
        """Make the table immutable (its derived quantities are cached)."""
        object.__setattr__(self, "_frozen", True)

    def __setattr__(self, name, value):
        if self.__dict__.get("_frozen"):
            raise dataclasses.FrozenInstanceError(f"cannot assign to field {name!r}: a table is immutable")
        object.__setattr__(self, name, value)

    # ------------------------------------------------------------ exact data
    def exact_params(self) -> tuple:  # pragma: no cover - interface
        """The table's parameters as exact numbers (every ``exact_*`` method takes others,
        e.g. SymPy symbols, as ``params``)."""
        raise NotImplementedError

    def exact_halfspaces(self, params=None) -> tuple:  # pragma: no cover - interface
        """``(N, h)``: rows of N the outward unit normals, exact."""
        raise NotImplementedError

    def exact_lattice_basis(self, params=None) :  # pragma: no cover - interface
        """Columns: a basis of the translation lattice, exact."""
        raise NotImplementedError

    def exact_vertices(self, params=None) :  # pragma: no cover - interface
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

    #: the label of P itself among the copies (a box: index 0 on every axis)
    identity_label: tuple = ()

    def check_copy(self, name: str, label) -> tuple:
        """``label`` (an edge word: indices of edges) validated, as a tuple of ints."""
        m = len(self.edge_names)
        try:
            word = tuple(label)
        except TypeError:
            raise ValueError(f"{name} must be a sequence of edge indices 0..{m - 1}, got {label!r}") from None
        out = []
        for i in word:
            if isinstance(i, (bool, np.bool_)) or not float(i).is_integer() or not 0 <= int(i) < m:
                raise ValueError(f"{name} must be a sequence of edge indices 0..{m - 1} "
                                 f"({', '.join(self.edge_names)}), got {list(word)!r}")
            out.append(int(i))
        return tuple(out)

    def copy(self, label) -> tuple[np.ndarray, np.ndarray]:
        """The copy ``(R, c)`` of the table's own label (here an edge word, :meth:`copy_of_word`)."""
        return self.copy_of_word(self.check_copy("copy", label))

    def place(self, q, g) -> np.ndarray:
        """``R q + c``: the point ``q`` of P in the copy ``g = (R, c)`` (vectorised over q and g)."""
        R, c = (np.asarray(a, dtype=float) for a in g)
        return np.einsum("...ij,...j->...i", R, np.asarray(q, dtype=float)) + c

    def place_velocity(self, dq, g) -> np.ndarray:
        """``R dq``: a velocity in P seen in the copy ``g = (R, c)``."""
        return np.einsum("...ij,...j->...i", np.asarray(g[0], dtype=float), np.asarray(dq, dtype=float))

    def unfold(self, q, copy) -> np.ndarray:
        """``P -> P_inf`` in the copy with the table's label ``copy``."""
        return self.place(q, self.copy(copy))

    def unfold_velocity(self, dq, copy) -> np.ndarray:
        """Velocity in P_inf of a point of P moving with ``dq`` in the copy labelled ``copy``."""
        return self.place_velocity(dq, self.copy(copy))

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

    def fold_velocity(self, q_inf, dq_inf) -> np.ndarray:
        """Velocity in P of a point moving with ``dq_inf`` at ``q_inf``: ``R^T dq_inf`` of its copy."""
        _, R, _ = self.fold_with_copy(q_inf)
        return np.einsum("...ji,...j->...i", R, np.asarray(dq_inf, dtype=float))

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

    def exact_area(self, params=None) :  # pragma: no cover - interface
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


