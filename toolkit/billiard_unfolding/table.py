"""The rectangular table P = [0, L1] x [0, L2] and its maps to P_inf and P4.

Points are arrays whose last axis has length 2 (axis j = 1, 2 of the paper is index
``j - 1``); every map is vectorised over the leading axes.

The copies of the table are ``P_{j1,j2} = [j1 L1, (j1+1) L1] x [j2 L2, (j2+1) L2]``
(Section 2.1).  Along axis j a copy with an even index is a translate of P, one with an
odd index is a mirror image, so the fold ``P_inf -> P`` is the triangle wave
``q = L - |mod(q_inf, 2 L) - L|`` and ``sigma_j = +1`` on even copies, ``-1`` on odd ones.

Two printed formulas of the paper are not used as printed (see the derivations):
the edge B is ``q2 = 0`` (claim ``edges``), and the reflections about the right and top
edges carry the offsets ``2 L1`` and ``2 L2`` (claims ``reflection_matrices`` and
``four_to_table_map``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import has_bool, positive

__all__ = ["EDGES", "MAX_COPY", "Table"]

#: Largest ``|j|`` of a copy index: beyond it ``q_inf = j L + q`` no longer resolves the
#: position in P to ``1e-9 L`` in double precision (``(|j| + 1) eps <= 1e-9``).
MAX_COPY = int(1e-9 / np.finfo(float).eps) - 1


def _finite(name: str, x) -> np.ndarray:
    """``x`` as a float array; ``ValueError`` naming ``name`` if an entry is not finite."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be finite numbers, got {x!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr

#: Edge names as in the paper, with (axis, side): side 0 is ``q_j = 0``, 1 is ``q_j = L_j``.
EDGES: dict[str, tuple[int, int]] = {"R": (0, 1), "T": (1, 1), "L": (0, 0), "B": (1, 0)}


@dataclass(frozen=True)
class Table:
    """Rectangular billiard table ``P = [0, L1] x [0, L2]``.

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
    """

    L1: float
    L2: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "L1", positive("L1", self.L1))
        object.__setattr__(self, "L2", positive("L2", self.L2))

    @property
    def lengths(self) -> np.ndarray:
        """``[L1, L2]`` as an array."""
        return np.array([self.L1, self.L2])

    # ----------------------------------------------------------------- membership
    def contains(self, q, tol: float = 0.0) -> np.ndarray:
        """True where ``q`` lies in P (closed), up to ``tol``."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= -tol) & (q <= self.lengths + tol), axis=-1)

    def check_in_table(self, name: str, q, tol: float = 1e-12) -> np.ndarray:
        """Return ``q`` as an array, or raise ``ValueError`` naming ``name`` if outside P."""
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (2,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name} must be two finite numbers, got {q.tolist()}")
        if not np.all(self.contains(q, tol)):
            raise ValueError(
                f"{name} = {q.tolist()} lies outside the table P = [0, {self.L1}] x [0, {self.L2}]"
            )
        return np.clip(q, 0.0, self.lengths)

    # ---------------------------------------------------------------- sign, copy
    def sigma(self, q_inf) -> np.ndarray:
        """Sign functions ``sigma_j(q_inf_j)`` of Section 2.1 (+1 on closed even copies)."""
        m = np.mod(_finite("q_inf", q_inf), 2.0 * self.lengths)
        return np.where(m <= self.lengths, 1.0, -1.0)

    def copy_index(self, q_inf) -> np.ndarray:
        """Index ``(j1, j2)`` of the copy ``P_{j1,j2}`` that contains ``q_inf``.

        On a shared edge the copy with the larger index is returned (``floor``).
        """
        j = np.floor(_finite("q_inf", q_inf) / self.lengths)
        if np.any(np.abs(j) > MAX_COPY):
            raise ValueError(f"q_inf = {np.asarray(q_inf).tolist()} lies beyond the copies |j| <= {MAX_COPY} "
                             "whose positions double precision resolves")
        return j.astype(np.int64)

    # --------------------------------------------------------------------- maps
    def fold(self, q_inf) -> np.ndarray:
        """``P_inf -> P``: the triangle wave ``L - |mod(q_inf, 2L) - L|``."""
        L = self.lengths
        return L - np.abs(np.mod(_finite("q_inf", q_inf), 2.0 * L) - L)

    def fold_velocity(self, q_inf, dq_inf) -> np.ndarray:
        """Velocity in P of a point moving with ``dq_inf`` at ``q_inf``: ``sigma * dq_inf``."""
        return self.sigma(q_inf) * np.asarray(dq_inf, dtype=float)

    def to_four(self, q_inf) -> np.ndarray:
        """``P_inf -> P4``: ``mod(q_inf, 2L)`` (claim ``four_table_map``)."""
        return np.mod(_finite("q_inf", q_inf), 2.0 * self.lengths)

    def four_to_table(self, q4) -> np.ndarray:
        """``P4 -> P``: identity on P00, reflection about ``q_j = L_j`` on the odd copies."""
        q4 = np.asarray(q4, dtype=float)
        L = self.lengths
        return np.where(q4 <= L, q4, 2.0 * L - q4)

    def unfold(self, q, copy) -> np.ndarray:
        """``P -> P_inf`` given the copy index: ``jL + q`` (j even), ``(j+1)L - q`` (j odd)."""
        q = _finite("q", q)
        j = self.check_copy("copy", copy)
        odd = (j % 2) == 1
        L = self.lengths
        return np.where(odd, (j + 1) * L - q, j * L + q)

    def unfold_velocity(self, dq, copy) -> np.ndarray:
        """Velocity in P_inf of a point of P moving with ``dq`` in copy ``copy``."""
        j = self.check_copy("copy", copy)
        return np.where((j % 2) == 1, -1.0, 1.0) * _finite("dq", dq)

    def offsets(self, copy) -> tuple[np.ndarray, np.ndarray]:
        """``(c, s)`` with ``q_inf = c + s * q`` in copy ``copy`` (used by the hybrid model)."""
        j = self.check_copy("copy", copy)
        odd = (j % 2) == 1
        L = self.lengths
        return np.where(odd, (j + 1) * L, j * L).astype(float), np.where(odd, -1.0, 1.0)

    @staticmethod
    def check_copy(name: str, copy) -> np.ndarray:
        """``copy`` as an int array of copy indices, each an integer with ``|j| <= MAX_COPY``."""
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
