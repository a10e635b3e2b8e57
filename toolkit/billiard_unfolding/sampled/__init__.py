"""The sampled-data controllers and the zero-order-hold plant, as named CasADi Functions.

This package is the **one source** of the sampled-data rules.  The controller FMU and the
plant FMU compile the C that CasADi generates from these Functions, and the studies run
the same generated C, compiled once into a library and driven by a C loop over scenarios
(:mod:`billiard_unfolding.native`).  No other code restates them.

One module per concept:

* :mod:`~billiard_unfolding.sampled.layout`: the named layouts of the controller's state
  :data:`STATE`, parameters :data:`PARAMS` and diagnostics :data:`DIAG`, and the codes
  stored in them (:data:`CONTROLLERS`, :data:`OBSERVERS`, :data:`ESTIMATORS`,
  :data:`COMPENSATION_CODES`);
* :mod:`~billiard_unfolding.sampled.observer`: the observer of one axis over one sampling
  period, ``observer_coefficients(p, h) -> obs``;
* :mod:`~billiard_unfolding.sampled.estimator`: the copy-index estimator that rebuilds
  ``q_inf`` from a sample in P, with and without noise, as small named steps;
* :mod:`~billiard_unfolding.sampled.controllers`: the three controllers
  ``(q, x, t, p, ref, obs) -> (u, x_next, diag)`` (``"unfolding"``, ``"naive"``,
  ``"mirror"``);
* :mod:`~billiard_unfolding.sampled.plant`: the zero-order-hold plant, one segment up to the
  next impact in closed form, ``billiard_zoh_segment``;
* :mod:`~billiard_unfolding.sampled.packing`: a scenario packed into ``p`` and ``x``;
* :mod:`~billiard_unfolding.sampled.analysis`: one axis of the sampled loop as a linear map
  and the largest stable period;
* :mod:`~billiard_unfolding.sampled.axis`: one axis of the table in CasADi (parity of a
  copy, unfolding, folding, first crossing), shared by the others.

Examples
--------
>>> import numpy as np
>>> f = controller_step_function()
>>> from billiard_unfolding import paper_example
>>> sc = paper_example()
>>> x0, p = initial_state(sc), parameters(sc)
>>> obs = observer_coefficients_function()(p, 0.01)
>>> u, x1, d = f(sc.q0, x0, 0.0, p, np.zeros(6), obs)
>>> np.round(np.array(u).ravel(), 6).tolist(), np.array(d).ravel()[2:4].tolist()
([2.0, 0.2], [0.0, 2.0])
"""

from __future__ import annotations

# Imported ``as`` themselves: reachable here, outside ``__all__``, for the package's other
# callers: the vector sizes and the plant's full segment and work sizes (the FMU build, the
# compiled loop), the pieces the FMU's Model Exchange controller composes, and the estimator's
# named inputs and outputs, normal-tail functions and coasting rule (the tests).
from .analysis import closed_loop_matrix, max_stable_period
from .controllers import _advance_estimator as _advance_estimator
from .controllers import _advance_time as _advance_time
from .controllers import _estimate as _estimate
from .controllers import _estimator_branch_function as _estimator_branch_function
from .controllers import controller_step_function, controller_work_defines
from .estimator import _EST_IN as _EST_IN
from .estimator import _EST_OUT as _EST_OUT
from .estimator import ESTIMATOR, ESTIMATOR_MODES, FAR_SIGMAS, copy_estimate_function, far_from_edges
from .estimator import _log_cdf as _log_cdf
from .estimator import _mills as _mills
from .estimator import coast_through as coast_through
from .layout import COMPENSATION_CODES, CONTROLLERS, DIAG, ESTIMATORS, OBSERVERS, PARAMS, STATE
from .layout import ND as ND
from .layout import NP as NP
from .layout import NX as NX
from .observer import observer_coefficients_function, observer_step_matrices
from .packing import initial_state, parameters
from .plant import MAX_SEGMENTS, zoh_segment_function
from .plant import zoh_impact_function as zoh_impact_function
from .plant import zoh_work_defines as zoh_work_defines

__all__ = [
    "COMPENSATION_CODES",
    "CONTROLLERS",
    "DIAG",
    "ESTIMATOR",
    "ESTIMATORS",
    "ESTIMATOR_MODES",
    "FAR_SIGMAS",
    "MAX_SEGMENTS",
    "OBSERVERS",
    "PARAMS",
    "STATE",
    "closed_loop_matrix",
    "controller_step_function",
    "controller_work_defines",
    "copy_estimate_function",
    "far_from_edges",
    "initial_state",
    "max_stable_period",
    "observer_coefficients_function",
    "observer_step_matrices",
    "parameters",
    "zoh_segment_function",
]
