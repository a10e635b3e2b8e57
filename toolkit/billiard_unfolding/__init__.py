"""billiard_unfolding: tracking in rectangular billiards by unfolding the table.

A toolkit around Menini, Possieri and Tornambe, "Trajectory tracking in rectangular
billiards by unfolding the billiard table": geometry of the table and its unfoldings,
admissible references, controller (4) as CasADi Functions, the closed loop as a hybrid
CasADi model with impacts as integrator events, and its closed-form twin in P_inf.
Every table goes through the same :class:`Scenario` and :func:`simulate`: the paper's
rectangle :class:`Table`, boxes in n dimensions and the three triangles whose reflections
tile the plane (:mod:`billiard_unfolding.tables`).

The whole public API:

>>> from billiard_unfolding import paper_example, simulate
>>> r = simulate(paper_example(horizon=30.0, points=301), method="exact")
>>> bool(r.tracking_error[-1] < 1e-4)
True
"""

from __future__ import annotations

from .controller import Gains, controller_function, sigma_function
from .exact import simulate_exact
from .hybrid import HeldForcePlant, HybridModel, simulate_hybrid, simulate_plant, simulate_reflection
from .reference import (
    FreeBallReference,
    Reference,
    SampledUnfolding,
    UnfoldedReference,
    free_ball_impacts,
    impacts_agree,
    unfold_sampled,
)
from .result import CSV_COLUMNS, Impact, SimulationResult, csv_columns, validate_result
from .scenario import SCENARIOS, Scenario, named_scenario, paper_example, shape_example
from .tables import EDGES, SHAPES, Box, Table, make_shape
from .torus import torus_implicit, torus_inverse, torus_map

#: the triangles, imported on first use from :mod:`.tables` (their exact data need SymPy)
_TRIANGLES = ("EquilateralTriangle", "RightIsoscelesTriangle", "Triangle306090")

__all__ = [
    "CSV_COLUMNS",
    "EDGES",
    "SCENARIOS",
    "SHAPES",
    "Box",
    "EquilateralTriangle",
    "FreeBallReference",
    "Gains",
    "HeldForcePlant",
    "HybridModel",
    "Impact",
    "Reference",
    "RightIsoscelesTriangle",
    "SampledUnfolding",
    "Scenario",
    "SimulationResult",
    "Table",
    "Triangle306090",
    "UnfoldedReference",
    "controller_function",
    "csv_columns",
    "free_ball_impacts",
    "impacts_agree",
    "make_shape",
    "named_scenario",
    "paper_example",
    "shape_example",
    "sigma_function",
    "simulate",
    "simulate_exact",
    "simulate_hybrid",
    "simulate_plant",
    "torus_implicit",
    "torus_inverse",
    "torus_map",
    "unfold_sampled",
    "validate_result",
]

__version__ = "0.1.0"

#: the solvers of :func:`simulate`
METHODS = ("hybrid", "exact", "heyoka")


def simulate(scenario: Scenario, method: str = "hybrid", **options) -> SimulationResult:
    """Simulate a scenario on any table with ``method="hybrid"`` (CasADi events) or ``"exact"`` (closed form).

    ``"exact"`` is the closed form of the boxes (the rectangle among them) or of the
    triangles; ``"hybrid"`` is the contact model with restitution and resting contact on every
    box, the reflection model on the triangles (:mod:`billiard_unfolding.hybrid`);
    ``"heyoka"`` is the same contact model integrated by heyoka's Taylor integrator, compiled
    from the model's CasADi expressions (boxes only; needs the ``peers`` extra, see
    :func:`~billiard_unfolding.hybrid.taylor.simulate_heyoka`).

    >>> from billiard_unfolding import shape_example
    >>> r = simulate(shape_example("equilateral", horizon=20.0, points=201), method="exact")
    >>> r.dim, bool(r.tracking_error[-1] < 1e-3)
    (2, True)
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(map(repr, METHODS))}, got {method!r}")
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    if method == "exact":
        return simulate_exact(scenario, **options)
    if method == "heyoka":
        from .hybrid.taylor import simulate_heyoka

        return simulate_heyoka(scenario, **options)
    if isinstance(scenario.table, Box):
        return simulate_hybrid(scenario, **options)
    return simulate_reflection(scenario, **options)


def __getattr__(name: str):
    if name in _TRIANGLES:
        from . import tables

        return getattr(tables, name)
    raise AttributeError(f"module 'billiard_unfolding' has no attribute {name!r}")
