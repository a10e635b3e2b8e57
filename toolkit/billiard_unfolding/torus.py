"""The torus of Section 4: the map (5), its implicit equation and its inverse (corrected).

With ``R = L1 / (2 pi)`` and ``r = L2 / (2 pi)`` the map (5) sends the four-billiards table
``P4 = [0, 2 L1) x [0, 2 L2)`` one-to-one onto a torus (Proposition 1, ``L1 > L2``).
Two printed formulas are corrected here (see the derivations): the ``y^2`` coefficient
of Lemma 1's polynomial is ``-2 R^2 - 2 r^2`` (claim ``lemma1_implicit``) and the inverse
(6c) is taken ``mod 2 L`` so that it lands in P4 (claim ``prop1_inverse``).
The tests check every function here against the SymPy forms of
:mod:`billiard_unfolding.derivations.forms`.

Examples
--------
>>> import numpy as np
>>> from billiard_unfolding import Table
>>> t = Table(3.0, 1.0)
>>> xyz = torus_map(t, [4.5, 1.5])
>>> bool(abs(torus_implicit(t, xyz)) < 1e-12)
True
>>> np.round(torus_inverse(t, xyz), 12).tolist()
[4.5, 1.5]
"""

from __future__ import annotations

import numpy as np

from .tables import ReflectionTable, Table

__all__ = ["radii", "rectangular_table", "torus_implicit", "torus_inverse", "torus_map"]


def _table(table) -> Table:
    if not isinstance(table, Table):
        raise TypeError(f"table must be a billiard_unfolding.Table, got {type(table).__name__}")
    return table


def _points(name: str, value, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name} must have last axis of length {size}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def radii(table: Table) -> tuple[float, float]:
    """``(R, r) = (L1 / (2 pi), L2 / (2 pi))``: revolving and tube radius."""
    t = _table(table)
    return t.L1 / (2.0 * np.pi), t.L2 / (2.0 * np.pi)


def _rectangle_torus_map(table: Table, q) -> np.ndarray:
    """The torus map (5): points ``q`` of P4 (or P_inf), last axis 2 -> points of R^3, last axis 3."""
    R, r = radii(table)
    q = _points("q", q, 2)
    th1 = np.pi * q[..., 0] / table.L1
    th2 = np.pi * q[..., 1] / table.L2
    rho = R + r * np.cos(th2)
    return np.stack([rho * np.cos(th1), rho * np.sin(th1), r * np.sin(th2)], axis=-1)


def torus_implicit(table: Table, xyz) -> np.ndarray:
    """``g(x, y, z) = (x^2 + y^2 + z^2 + R^2 - r^2)^2 - 4 R^2 (x^2 + y^2)`` (Lemma 1, corrected)."""
    R, r = radii(table)
    p = _points("xyz", xyz, 3)
    rho2 = p[..., 0] ** 2 + p[..., 1] ** 2
    return (rho2 + p[..., 2] ** 2 + R**2 - r**2) ** 2 - 4.0 * R**2 * rho2


def torus_inverse(table: Table, xyz, tol: float = 1e-9) -> np.ndarray:
    """The inverse (6) of the torus map, corrected to return the point of ``[0, 2 L1) x [0, 2 L2)``.

    Parameters
    ----------
    table : the table; needs ``L1 > L2`` (``R > r``, Proposition 1).
    xyz : points of the torus, last axis 3.
    tol : points farther than ``tol * (R + r)`` from the torus raise ``ValueError``.
    """
    t = _table(table)
    if not t.L1 > t.L2:
        raise ValueError(f"torus_inverse needs L1 > L2 (R > r, Proposition 1), got L1 = {t.L1}, L2 = {t.L2}")
    R, r = radii(t)
    p = _points("xyz", xyz, 3)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    S = x**2 + y**2 + z**2
    dist = np.abs(np.hypot(np.hypot(x, y) - R, z) - r)
    if np.any(dist > tol * (R + r)):
        raise ValueError(f"xyz must lie on the torus (R = {R:.6g}, r = {r:.6g}); farthest point is "
                         f"{float(np.max(dist)):.3g} away")
    c2 = (-(R**2) - r**2 + S) / (2.0 * r * R)                    # (6a)
    s2 = z / r
    c1 = 2.0 * R * x / (R**2 - r**2 + S)                          # (6b)
    s1 = 2.0 * R * y / (R**2 - r**2 + S)
    L = t.lengths
    q = np.stack([L[0] / np.pi * np.arctan2(s1, c1), L[1] / np.pi * np.arctan2(s2, c2)], axis=-1)
    q = np.mod(q, 2.0 * L)                                        # (6c), corrected
    return np.where(q >= 2.0 * L, 0.0, q)  # mod of a tiny negative number can round up to 2L


def rectangular_table(table: ReflectionTable) -> Table:
    """The rectangle ``Table(2 |b1|, |b2|)`` whose torus (5) the 2-D table's torus is mapped to."""
    B = table.lattice_basis
    if B.shape != (2, 2):
        raise ValueError("rectangular_table is for tables in the plane")
    return Table(2 * float(np.linalg.norm(B[:, 0])), float(np.linalg.norm(B[:, 1])))


def torus_map(table: ReflectionTable, q_inf) -> np.ndarray:
    """Points of P_inf (last axis n) -> the torus: R^3 for n = 2, R^{2n} otherwise.

    On the rectangle this is the map (5) of ``P4 = mod(q_inf, 2L)``.  On another table
    ``P_inf / Lambda`` is built from ``|G0|`` copies of it: in the lattice coordinates
    ``s = B^-1 q_inf`` the lattice is ``Z^n``; the linear map ``A = 2 diag(L1, L2) B^-1``
    with ``L1 = 2 |b1|`` and ``L2 = |b2|`` takes it to the rectangular lattice of
    :func:`rectangular_table`, whose torus map (5) then embeds the quotient in R^3 (Proposition
    1 applies).  In n dimensions the quotient is embedded as the product of n circles in
    R^{2n}, circle j of radius ``|b_j| / (2 pi)``.  The map is periodic with the lattice and
    one-to-one on the cell ``B [0, 1)^n`` (claim ``<shape>_torus``).

    Examples
    --------
    >>> from billiard_unfolding.tables import EquilateralTriangle
    >>> tri = EquilateralTriangle(1.0)
    >>> x = torus_map(tri, [0.3, 0.2])
    >>> bool(np.allclose(x, torus_map(tri, np.array([0.3, 0.2]) + tri.lattice_basis[:, 0])))
    True
    """
    if isinstance(table, Table):
        return _rectangle_torus_map(table, q_inf)
    if not isinstance(table, ReflectionTable):
        raise TypeError(f"table must be a table of billiard_unfolding.tables, got {type(table).__name__}")
    B = table.lattice_basis
    x = np.asarray(q_inf, dtype=float)
    if x.shape[-1:] != (table.dim,):
        raise ValueError(f"q_inf must have last axis {table.dim}, got shape {x.shape}")
    s = np.linalg.solve(B, x.reshape(-1, table.dim).T).T  # lattice coordinates
    if table.dim == 2:
        rect = rectangular_table(table)
        out = _rectangle_torus_map(rect, 2.0 * s * rect.lengths)
        return out.reshape(*x.shape[:-1], 3)
    rad = np.linalg.norm(B, axis=0) / (2 * np.pi)
    th = 2 * np.pi * s
    out = np.stack([rad * np.cos(th), rad * np.sin(th)], axis=-1).reshape(len(s), -1)
    return out.reshape(*x.shape[:-1], 2 * table.dim)
