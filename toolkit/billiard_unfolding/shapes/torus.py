"""The torus of a reflection table: ``P_inf / Lambda``, made of ``|G0|`` copies of the table.

In the lattice coordinates ``s = B^-1 q_inf`` (``B`` the lattice basis, as columns) the
lattice is ``Z^n``; the linear map ``A = 2 diag(L1, L2) B^-1`` with ``L1 = 2 |b1|`` and
``L2 = |b2|`` takes it to the rectangular lattice ``2 L1 Z x 2 L2 Z`` of the rectangle
``Table(L1, L2)``, whose torus map (5) then embeds the quotient in R^3
(``R = |b1| / pi > r = |b2| / (2 pi)``, so Proposition 1 applies).  In n dimensions the
quotient is embedded as the product of n circles in R^{2n}, circle j of radius
``|b_j| / (2 pi)``.  The map is periodic with the lattice and one-to-one on the cell
``B [0, 1)^n`` (claim ``<shape>_torus``).

Examples
--------
>>> import numpy as np
>>> from billiard_unfolding.shapes import EquilateralTriangle
>>> t = EquilateralTriangle(1.0)
>>> x = shape_torus_map(t, [0.3, 0.2])
>>> bool(np.allclose(x, shape_torus_map(t, np.array([0.3, 0.2]) + t.lattice_basis[:, 0])))
True
"""

from __future__ import annotations

import numpy as np

from ..table import Table
from ..torus import torus_map
from .geometry import ReflectionTable, as_shape

__all__ = ["rectangular_table", "shape_torus_map"]


def rectangular_table(table: ReflectionTable) -> Table:
    """The rectangle ``Table(2 |b1|, |b2|)`` whose torus (5) the 2-D table's torus is mapped to."""
    B = as_shape(table).lattice_basis
    if B.shape != (2, 2):
        raise ValueError("rectangular_table is for tables in the plane")
    return Table(2 * float(np.linalg.norm(B[:, 0])), float(np.linalg.norm(B[:, 1])))


def shape_torus_map(table: ReflectionTable, q_inf) -> np.ndarray:
    """Points of P_inf (last axis n) -> the torus: R^3 for n = 2, R^{2n} otherwise."""
    table = as_shape(table)
    B = table.lattice_basis
    x = np.asarray(q_inf, dtype=float)
    if x.shape[-1:] != (table.dim,):
        raise ValueError(f"q_inf must have last axis {table.dim}, got shape {x.shape}")
    s = np.linalg.solve(B, x.reshape(-1, table.dim).T).T  # lattice coordinates
    if table.dim == 2:
        rect = rectangular_table(table)
        out = torus_map(rect, 2.0 * s * rect.lengths)
        return out.reshape(*x.shape[:-1], 3)
    rad = np.linalg.norm(B, axis=0) / (2 * np.pi)
    th = 2 * np.pi * s
    out = np.stack([rad * np.cos(th), rad * np.sin(th)], axis=-1).reshape(len(s), -1)
    return out.reshape(*x.shape[:-1], 2 * table.dim)
