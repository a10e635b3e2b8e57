"""Three sampled-data tracking controllers, run on the same scenarios by the studies.

Each controller sees, at every sampling instant ``t_k = k h``, only the (possibly noisy)
ball position ``q_k`` in the table P and the free-ball reference; it returns the force in
P that the zero-order hold keeps on ``[t_k, t_k + h)``.  The three are CasADi Functions
of :mod:`billiard_unfolding.sampled` (one source for the FMU and the studies); this module
says what each does and re-exports their names.  All three use the same per-axis
observer ``dqh = vh + l1 (m - qh)``, ``dvh = a + l2 (m - qh)`` with the measurement ``m``
and the acceleration ``a``, discretised for the sampled loop (by default pole-matched to
the zero-order-hold plant; or integrated exactly with ``m`` and ``a`` held, see
:func:`observer_step_matrices`; recomputed from the period at every step), and the same PD law
``a = ddr + k1 (dr - vh) + k2 (r - qh)``; they differ in *what* is measured and tracked.

``"unfolding"`` - controller (4) of the paper, sampled.
    The observer and the law live in P_inf: ``m = q_inf``, ``r = y_inf``, and the force
    in P is ``u = sigma(q_inf) a``.  ``q_inf`` is rebuilt from the sample ``q_k``: the
    copy index of each axis is the one among ``j - 1, j, j + 1`` (``j`` the previous
    copy) whose unfolding of ``q_k`` is nearest to the prediction ``q_inf_{k-1} + vh h``;
    the first sample uses the scenario's ``copy0``.

``"naive"`` - the same observer and PD law applied in P without unfolding:
    ``m = q_k`` (in P), ``r = y`` and ``dr = dy`` the reference in P, ``u = a``.  Impacts
    of the ball and of the reference are invisible to it.

``"mirror"`` - the mirror-based hybrid controller of Forni, Teel and Zaccarian,
    "Follow the bouncing ball: Global results on tracking and state estimation with
    impacts", IEEE Trans. Autom. Control 58(6):1470-1485, 2013 (and the CDC 2011 papers
    "Tracking control in billiards using mirrors without smoke", parts I and II).
    Reconstructed from its published idea, without access to the paper (see the user guide,
    docs/guide/studies.md, "Comparison"): the reference is replaced by its mirror image about an edge
    when the ball and the reference are on different sides of an impact, chosen per axis
    by an automaton ``(m_j, w_j)`` with ``m_j = +1`` (track ``y_j``) or ``-1`` (track the
    mirror ``2 w_j - y_j`` about the edge ``q_j = w_j``, with ``dr_j = -dy_j``).  The
    automaton toggles at every impact of the ball and of the reference on an edge of axis
    j: ``+1 -> (-1, edge of that impact)``, ``-1 -> +1``.  The observer runs in P and jumps
    with the ball at its impacts (position mirrored about the edge, velocity reversed).
    Impacts of the reference are known (it is a free ball); impacts of the ball are
    detected from the samples with the same copy-index reconstruction as ``"unfolding"``,
    so both switch one sample after the impact.  ``u = a`` in P.
"""

from __future__ import annotations

from ..sampled import CONTROLLERS, OBSERVERS, controller_step_function, observer_step_matrices

__all__ = ["CONTROLLERS", "OBSERVERS", "controller_step_function", "observer_step_matrices"]
