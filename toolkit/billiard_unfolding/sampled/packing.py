"""A :class:`~billiard_unfolding.Scenario` packed into the controller's vectors.

:func:`parameters` writes the table, the gains, the free-ball reference and the settings
of the sampled controllers into ``p`` (layout :data:`~billiard_unfolding.sampled.PARAMS`),
checking each setting, so that a wrong one fails here with its name and range rather than
as a silent code in a C array; :func:`initial_state` writes the state ``x`` before the
first sample (layout :data:`~billiard_unfolding.sampled.STATE`).
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import nonnegative, positive_or_inf
from .._validate import restitution as _restitution
from ..scenario import Scenario
from .layout import COMPENSATION_CODES, CONTROLLERS, ESTIMATORS, NP, NX, OBSERVERS, PARAMS, STATE

__all__ = ["initial_state", "parameters"]


def parameters(scenario: Scenario, saturation: float = math.inf, observer: str = "discrete",
               noise_std: float = 0.0, external: bool = False, estimator: str = "filter",
               restitution: float | None = None) -> np.ndarray:
    """The parameter vector ``p`` of the controller steps for a scenario (layout :data:`PARAMS`).

    ``estimator`` is the copy-index estimator for noisy samples (:data:`ESTIMATORS`);
    ``restitution`` the coefficient of restitution its filter and the compensation assume
    (``None``: the scenario's, which the plant uses; with ``compensation="learned"`` the
    scenario's ``restitution_guess``, the initial guess of the estimate).
    """
    from ..reference import FreeBallReference

    if observer not in OBSERVERS:
        raise ValueError(f"observer must be one of {OBSERVERS}, got {observer!r}")
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
    noise_std = nonnegative("noise_std", noise_std)
    saturation = positive_or_inf("saturation", saturation)
    ref = scenario.reference
    free = isinstance(ref, FreeBallReference)
    if not free and not external:
        raise ValueError("a reference other than a FreeBallReference must be given as the external input `ref`")
    y0, vy = (ref.start, ref.velocity) if free else (np.zeros(2), np.zeros(2))
    p = np.zeros(NP)
    p[0:2] = scenario.table.lengths
    p[2:10] = scenario.gains.vector()
    p[10:12], p[12:14] = y0, vy
    p[PARAMS["u_max"]] = saturation
    p[PARAMS["observer"]] = OBSERVERS.index(observer)
    p[PARAMS["external"]] = float(external)
    p[PARAMS["noise_std"]] = noise_std
    p[PARAMS["estimator"]] = ESTIMATORS.index(estimator)
    p[PARAMS["compensation"]] = COMPENSATION_CODES.index(scenario.compensation)
    if restitution is not None:
        e = restitution
    else:  # learned: the initial guess of e; else the edges' e, which the plant uses
        e = scenario.restitution_guess if scenario.compensation == "learned" else scenario.restitution
    try:
        p[PARAMS["restitution"]] = _restitution(e)  # a number in (0, 1], not a bool
    except ValueError:
        raise ValueError(f"restitution must be in (0, 1], got {e!r}") from None
    return p


def initial_state(scenario: Scenario, controller: str = "unfolding") -> np.ndarray:
    """The controller state ``x`` before the first sample (layout :data:`STATE`).

    The unfolding controller starts in the scenario's ``copy0`` with the observer at
    ``qhat0, vhat0`` (unfolded); the naive and mirror controllers (in P) start in copy
    ``(0, 0)``, the mirror automaton tracking the reference itself.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {sorted(CONTROLLERS)}, got {controller!r}")
    x = np.zeros(NX)
    if controller == "unfolding":
        x[0:2] = scenario.copy0
    x[4:6], x[6:8] = scenario.qhat0, scenario.vhat0
    x[STATE["mode1"]:STATE["mode1"] + 2] = 1.0
    y0 = np.asarray(getattr(scenario.reference, "start", np.zeros(2)), dtype=float)
    x[STATE["refcopy1"]:STATE["refcopy1"] + 2] = np.floor(y0 / scenario.table.lengths)
    return x
