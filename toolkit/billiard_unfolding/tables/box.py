"""Boxes ``[0, L1] x ... x [0, Ln]``, and the paper's rectangle ``Table(L1, L2)`` among them.

Points are arrays whose last axis has length n (axis j = 1, ..., n of the paper is index
``j - 1``); every map is vectorised over the leading axes.

A box's faces are axis-aligned, so every rule of the rectangle holds axis by axis.  The
copies are ``P_{j1,...,jn}``: along axis k the interval ``[j_k L_k, (j_k + 1) L_k]``
(Section 2.1).  Along an axis a copy with an even index is a translate of P, one with an
odd index a mirror image, so the fold ``P_inf -> P`` is the triangle wave
``q = L - |mod(q_inf, 2 L) - L|`` and ``sigma_k = +1`` on even copies, ``-1`` on odd ones.
The integer index ``j`` is the box's label of a copy; as an element of the reflection group
it is ``(R, c) = (diag(s), c)`` with ``q_inf = c + s q`` (:meth:`Box.copy_transform`).

Faces are ordered axis by axis, the face ``q_k = 0`` before ``q_k = L_k``: index
``2 k + side``.  In two dimensions they carry the paper's edge names, in that order
``L, R, B, T`` (:data:`EDGES`).

Two printed formulas of the paper are not used as printed (see the derivations):
the edge B is ``q2 = 0`` (claim ``edges``), and the reflections about the right and top
edges carry the offsets ``2 L1`` and ``2 L2`` (claims ``reflection_matrices`` and
``four_to_table_map``).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from .._validate import has_bool, positive
from .base import ReflectionTable, finite_array

__all__ = ["EDGES", "MAX_COPY", "Box", "Table"]

#: Largest ``|j|`` of a copy index: beyond it ``q_inf = j L + q`` no longer resolves the
#: position in P to ``1e-9 L`` in double precision (``(|j| + 1) eps <= 1e-9``).  The FMUs'
#: C code reads the same number from a generated header.
MAX_COPY = int(1e-9 / np.finfo(float).eps) - 1

#: Edge names of the rectangle as in the paper, in face order, with (axis, side): side 0 is
#: ``q_j = 0``, 1 is ``q_j = L_j``.
EDGES: dict[str, tuple[int, int]] = {"L": (0, 0), "R": (0, 1), "B": (1, 0), "T": (1, 1)}


def face_names(n: int) -> tuple[str, ...]:
    """Names of the 2n faces of an n-dimensional box, in face order (n = 2: L, R, B, T)."""
    if n == 2:
        return tuple(EDGES)
    return tuple(f for j in range(n) for f in (f"x{j + 1}=0", f"x{j + 1}=L{j + 1}"))


class Box(ReflectionTable):
    """The box of sides ``L1`` to ``Ln``: the product of the intervals ``[0, Lj]``.

    Faces ``x{j}=0`` and ``x{j}=L{j}`` in face order; a 2-D box is the paper's rectangle
    with edges L, R, B, T.  A copy's label is its integer index ``(j1, ..., jn)``.

    Examples
    --------
    >>> b = Box(3.0, 1.0, 2.0)
    >>> b.fold([4.0, 2.5, -1.0]).tolist()
    [2.0, 0.5, 1.0]
    >>> b.copy_index([4.0, 2.5, -1.0]).tolist(), b.unfold([2.0, 0.5, 1.0], [1, 2, -1]).tolist()
    ([1, 2, -1], [4.0, 2.5, -1.0])
    >>> len(b.point_group())
    8
    """

    name = "box"
    #: how a side is named in error messages (``Table``: ``L1``, ``L2``)
    _side = "box side L{}"

    def __new__(cls, *lengths: float):
        # the 2-D box is the paper's rectangle: Box(L1, L2) is a Table
        if cls is Box and len(lengths) == 2:
            cls = Table
        return super().__new__(cls)

    def __init__(self, *lengths: float):
        if len(lengths) < 1:
            raise ValueError("Box needs at least one side length L1, ..., Ln (each > 0)")
        self.lengths = np.array([positive(self._side.format(j + 1), v) for j, v in enumerate(lengths)])
        self.lengths.setflags(write=False)
        self.dim = len(lengths)
        self.edge_names = face_names(self.dim)
        self.point_group_order = 2**self.dim
        self.fold_bound = self.dim
        self.identity_label = (0,) * self.dim
        self._freeze()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(repr(float(v)) for v in self.lengths)})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Box) and np.array_equal(other.lengths, self.lengths)

    def __hash__(self) -> int:
        return hash(("Box", tuple(self.lengths)))

    def __reduce__(self):
        return (type(self), tuple(float(v) for v in self.lengths))

    # ------------------------------------------------------------ exact data
    def exact_params(self) -> tuple:
        import sympy as sp

        return tuple(sp.nsimplify(v) if float(v).is_integer() else sp.Float(v, 17) for v in self.lengths)

    def exact_halfspaces(self, params=None):
        import sympy as sp

        rows, hs = [], []
        for j, Lj in enumerate(params or self.exact_params()):
            e = sp.zeros(1, self.dim)
            e[j] = 1
            rows += [-e, e]
            hs += [0, Lj]
        return sp.Matrix.vstack(*rows), sp.Matrix(hs)

    def exact_lattice_basis(self, params=None):
        import sympy as sp

        return sp.diag(*[2 * v for v in (params or self.exact_params())])

    def exact_vertices(self, params=None):
        import sympy as sp

        L = params or self.exact_params()
        corners = np.array(np.meshgrid(*[[0, 1]] * self.dim, indexing="ij")).reshape(self.dim, -1).T
        return [sp.Matrix([L[j] * int(b[j]) for j in range(self.dim)]) for b in corners]

    def exact_area(self, params=None):
        import sympy as sp

        return sp.prod(params or self.exact_params())

    # ---------------------------------------------------------- numeric data
    @cached_property
    def normals(self) -> np.ndarray:
        """(2n, n) outward unit normals, face order."""
        N = np.zeros((2 * self.dim, self.dim))
        for j in range(self.dim):
            N[2 * j, j], N[2 * j + 1, j] = -1.0, 1.0
        N.setflags(write=False)
        return N

    @cached_property
    def offsets(self) -> np.ndarray:
        """(2n,) half-space offsets ``(0, L1, 0, L2, ...)``: P = {q : normals @ q <= offsets}."""
        h = np.zeros(2 * self.dim)
        h[1::2] = self.lengths
        h.setflags(write=False)
        return h

    @cached_property
    def lattice_basis(self) -> np.ndarray:
        B = np.diag(2.0 * self.lengths)
        B.setflags(write=False)
        return B

    @cached_property
    def vertices(self) -> np.ndarray:
        corners = np.array(np.meshgrid(*[[0, 1]] * self.dim, indexing="ij")).reshape(self.dim, -1).T
        return corners * self.lengths

    @cached_property
    def scale(self) -> float:
        """The diameter ``|L|`` of the box (tolerances are relative to it)."""
        return float(np.linalg.norm(self.lengths))

    @cached_property
    def centroid(self) -> np.ndarray:
        return self.lengths / 2

    def area(self) -> float:
        return float(np.prod(self.lengths))

    # ----------------------------------------------------------------- membership
    def contains(self, q, tol: float = 0.0) -> np.ndarray:
        """True where ``q`` lies in P (closed), up to ``tol``."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= -tol) & (q <= self.lengths + tol), axis=-1)

    def describe(self) -> str:
        """The box as intervals with its numbers, e.g. ``P = [0, 3] x [0, 1]``."""
        return "P = " + " x ".join(f"[0, {v:g}]" for v in self.lengths)

    def check_in_table(self, name: str, q, tol: float = 1e-12) -> np.ndarray:
        """Return ``q`` (shape (..., n)) clipped into P, or raise ``ValueError`` naming ``name`` if outside."""
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (self.dim,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name} must be {self.dim} finite numbers, got {q.tolist()}")
        if not np.all(self.contains(q, tol)):
            raise ValueError(f"{name} = {q.tolist()} lies outside the table {self.describe()}")
        return np.clip(q, 0.0, self.lengths)

    # ---------------------------------------------------------------- sign, copy
    def sigma(self, q_inf) -> np.ndarray:
        """Sign functions ``sigma_j(q_inf_j)`` of Section 2.1 (+1 on closed even copies)."""
        m = np.mod(finite_array("q_inf", q_inf), 2.0 * self.lengths)
        return np.where(m <= self.lengths, 1.0, -1.0)

    def copy_index(self, q_inf) -> np.ndarray:
        """Index ``(j1, ..., jn)`` of the copy that contains ``q_inf``.

        On a shared face the copy with the larger index is returned (``floor``).
        """
        j = np.floor(finite_array("q_inf", q_inf) / self.lengths)
        if np.any(np.abs(j) > MAX_COPY):
            raise ValueError(f"q_inf = {np.asarray(q_inf).tolist()} lies beyond the copies |j| <= {MAX_COPY} "
                             "whose positions double precision resolves")
        return j.astype(np.int64)

    def check_copy(self, name: str, copy) -> np.ndarray:
        """``copy`` as an int array of copy indices, each an integer with ``|j| <= MAX_COPY``."""
        if type(copy) is tuple and all(type(i) is int and -MAX_COPY <= i <= MAX_COPY for i in copy):
            return np.array(copy, dtype=np.int64)  # (the form a Scenario holds: Python ints, checked here)
        try:
            j = np.asarray(copy, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} (copy index) must be integers, got {copy!r}") from None
        if has_bool(copy):
            raise ValueError(f"{name} (copy index) must be integers, got {copy!r} (a boolean is not a number)")
        if not np.all(np.isfinite(j)) or not np.all(j == np.round(j)):
            raise ValueError(f"{name} (copy index) must be integers, got {np.asarray(copy).tolist()}")
        if np.any(np.abs(j) > MAX_COPY):
            raise ValueError(f"{name} (copy index) must lie in [-{MAX_COPY}, {MAX_COPY}] (beyond, the "
                             f"unfolded position j L + q does not resolve q to 1e-9 L), got {j.tolist()}")
        return j.astype(np.int64)

    def copy_transform(self, copy) -> tuple[np.ndarray, np.ndarray]:
        """``(c, s)`` with ``q_inf = c + s * q`` in the copy with index ``copy``."""
        j = self.check_copy("copy", copy)
        L = self.lengths
        if j.shape == L.shape:  # one copy: the same products, without the array calls of a batch
            pairs = [((i + 1) * m, -1.0) if i % 2 else (i * m, 1.0)
                     for i, m in zip(j.tolist(), L.tolist(), strict=True)]
            return np.array([c for c, _ in pairs]), np.array([s for _, s in pairs])
        odd = (j % 2) == 1
        return np.where(odd, (j + 1) * L, j * L).astype(float), np.where(odd, -1.0, 1.0)

    def copy(self, label) -> tuple[np.ndarray, np.ndarray]:
        """The copy ``(R, c) = (diag(s), c)`` of the copy index ``label`` (n integers)."""
        j = self.check_copy("copy", label)
        if j.shape != (self.dim,):
            raise ValueError(f"copy (copy index) must be {self.dim} integers, got {j.tolist()}")
        c, s = self.copy_transform(j)
        return np.diag(s), c

    # --------------------------------------------------------------------- maps
    def fold(self, q_inf) -> np.ndarray:
        """``P_inf -> P``: the triangle wave ``L - |mod(q_inf, 2L) - L|``."""
        L = self.lengths
        period = 2.0 * L
        # numpy's mod is fmod moved up by the period where negative (it also computes the floor
        # division, which costs as much again): the same values, to the bit
        r = np.fmod(finite_array("q_inf", q_inf), period)
        r += period * (r < 0)
        r -= L
        np.abs(r, out=r)
        return np.subtract(L, r, out=r)

    def fold_with_copy(self, q_inf):
        """Axis by axis: ``(q, R, c)`` with ``q`` the triangle wave and ``q_inf = R q + c``."""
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

    def fold_velocity(self, q_inf, dq_inf) -> np.ndarray:
        """Velocity in P of a point moving with ``dq_inf`` at ``q_inf``: ``sigma * dq_inf``."""
        return self.sigma(q_inf) * np.asarray(dq_inf, dtype=float)

    def to_four(self, q_inf) -> np.ndarray:
        """``P_inf -> P4``: ``mod(q_inf, 2L)`` (claim ``four_table_map``)."""
        return np.mod(finite_array("q_inf", q_inf), 2.0 * self.lengths)

    def four_to_table(self, q4) -> np.ndarray:
        """``P4 -> P``: identity on P00, reflection about ``q_j = L_j`` on the odd copies."""
        q4 = np.asarray(q4, dtype=float)
        L = self.lengths
        return np.where(q4 <= L, q4, 2.0 * L - q4)

    def unfold(self, q, copy) -> np.ndarray:
        """``P -> P_inf`` given the copy index: ``jL + q`` (j even), ``(j+1)L - q`` (j odd)."""
        q = finite_array("q", q)
        c, s = self.copy_transform(copy)
        return c + s * q

    def unfold_velocity(self, dq, copy) -> np.ndarray:
        """Velocity in P_inf of a point of P moving with ``dq`` in copy ``copy``."""
        _, s = self.copy_transform(copy)
        return s * finite_array("dq", dq)

    def sample(self, rng, size):
        return rng.random((size, self.dim)) * self.lengths


class Table(Box):
    """The paper's rectangular table ``P = [0, L1] x [0, L2]``: the 2-D :class:`Box`.

    Edges ``L, R, B, T`` (:data:`EDGES`); a copy's label is its index ``(j1, j2)``.

    Parameters
    ----------
    L1, L2 : float
        Side lengths, finite and > 0.

    Examples
    --------
    >>> t = Table(3.0, 1.0)
    >>> t.fold([4.0, 2.5]).tolist()
    [2.0, 0.5]
    >>> t.sigma([4.0, 2.5]).tolist()
    [-1.0, 1.0]
    >>> t.unfold([2.0, 0.5], copy=[1, 2]).tolist()
    [4.0, 2.5]
    >>> Box(3.0, 1.0), t.edge_names
    (Table(3.0, 1.0), ('L', 'R', 'B', 'T'))
    """

    name = "rectangle"
    _side = "L{}"

    def __init__(self, L1: float, L2: float):
        super().__init__(L1, L2)

    @property
    def L1(self) -> float:
        return float(self.lengths[0])

    @property
    def L2(self) -> float:
        return float(self.lengths[1])
