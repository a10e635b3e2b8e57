"""The solvers of the reflection tables (the triangles; boxes in n != 2 dimensions).

Controller (4) carries over to every table: in the copy ``g = (R, c)`` the ball's unfolded
position is ``q_inf = R q + c`` and ``ddq_inf = R u``; the observer-based PD law computes
``a`` per unfolded axis j exactly as for the rectangle and the force applied in the table is
``u = R^T a`` (R orthogonal, so ``ddq_inf = a``; for the rectangle ``R = diag(sigma)`` and
this is (4e)-(4f)).  The error dynamics are those of Theorem 2, axis by axis (claim
``<shape>_error_dynamics``).

:func:`billiard_unfolding.simulate` picks these solvers for those tables: the generic
CasADi hybrid model (:mod:`.hybrid`) and the closed form (:mod:`.exact`).
"""

from __future__ import annotations

from .exact import simulate_shape_exact
from .hybrid import ShapeHybridModel, shape_controller_function, simulate_shape_free, simulate_shape_hybrid

__all__ = [
    "ShapeHybridModel",
    "shape_controller_function",
    "simulate_shape_exact",
    "simulate_shape_free",
    "simulate_shape_hybrid",
]
