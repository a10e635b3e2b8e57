"""The sampled loop of one axis as a linear map: its matrix and the largest stable period.

Between impacts, with the copy index right, one axis of the sampled loop is linear: the
zero-order-hold plant in P_inf, the observer and the PD law.  :func:`closed_loop_matrix`
is that map for one period; :func:`max_stable_period` the largest period for which the
PD loop alone is Schur stable, by the Jury conditions in closed form.  Both are checked
against numpy's eigenvalues in the tests.
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import positive
from .observer import observer_step_matrices

__all__ = ["closed_loop_matrix", "max_stable_period"]


def closed_loop_matrix(l1: float, l2: float, k1: float, k2: float, h: float, observer: str = "discrete") -> np.ndarray:
    """One period of one axis of the sampled loop, state ``(q, v, qh, vh)`` (reference 0).

    The zero-order-hold plant in P_inf ``q+ = q + h v + h^2 a / 2``, ``v+ = v + h a``
    (between impacts, the copy index right), the observer of :func:`observer_step_matrices`
    measuring ``q`` and the PD law ``a = -k2 qh - k1 vh``.  For ``observer="discrete"``
    the observer is exact for the sampled plant, so a free-ball reference (``a = 0``
    motion) leaves the errors ``(q - y, v - dy, q - qh, v - vh)`` with this same matrix:
    its eigenvalues are those of ``A - B (k2, k1)`` and the observer's ``exp(lambda h)``.
    """
    Phi, Gam = (np.array(m).reshape(2, 2) for m in observer_step_matrices(l1, l2, h, observer))
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([0.5 * h * h, h])
    K = np.array([k2, k1])
    M = np.zeros((4, 4))
    M[:2, :2] = A
    M[:2, 2:] = -np.outer(B, K)
    M[2:, 0] = Gam[:, 0]
    M[2:, 2:] = Phi - np.outer(Gam[:, 1], K)
    return M


def max_stable_period(k1: float, k2: float) -> float:
    """Largest ``h`` for which the sampled PD loop ``A - B (k2, k1)`` is Schur stable (Jury).

    Characteristic polynomial ``z^2 + a1 z + a0`` with ``a1 = k1 h + k2 h^2 / 2 - 2`` and
    ``a0 = 1 - k1 h + k2 h^2 / 2``; stable iff ``|a0| < 1``, ``1 + a1 + a0 > 0`` (always,
    ``= k2 h^2``) and ``1 - a1 + a0 > 0`` (``h < 2 / k1``).  The observer's poles
    ``exp(lambda h)`` are inside the unit circle for every ``h``.

    Examples
    --------
    >>> max_stable_period(1.0, 1.0)
    2.0
    >>> round(max_stable_period(4.0, 1.0), 12)
    0.5
    """
    k1, k2 = positive("controller gain k1", k1), positive("controller gain k2", k2)
    bounds = [2.0 / k1, 2.0 * k1 / k2]  # 1 - a1 + a0 > 0 ; a0 < 1
    disc = k1 * k1 - 4.0 * k2  # a0 > -1: k2 h^2 / 2 - k1 h + 2 > 0
    if disc > 0:
        bounds.append((k1 - math.sqrt(disc)) / k2)
    return float(min(bounds))
