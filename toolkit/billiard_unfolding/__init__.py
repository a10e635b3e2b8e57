"""billiard_unfolding: tracking in rectangular billiards by unfolding the table.

A toolkit around Menini, Possieri and Tornambe, "Trajectory tracking in rectangular
billiards by unfolding the billiard table": geometry of the table and its unfoldings,
admissible references, controller (4) as CasADi Functions, the closed loop as a hybrid
CasADi model with impacts as integrator events, and its closed-form twin in P_inf.
The same on the three triangles that tile the plane and on boxes in n dimensions:
:mod:`billiard_unfolding.shapes` (its main names are also importable from here).

The whole public API:

>>> from billiard_unfolding import paper_example, simulate
>>> r = simulate(paper_example(horizon=30.0, points=301), method="exact")
>>> bool(r.tracking_error[-1] < 1e-4)
True
"""

from __future__ import annotations

from .controller import Gains, controller_function, sigma_function
from .exact import simulate_exact
from .hybrid import HeldForcePlant, HybridModel, simulate_hybrid, simulate_plant
from .reference import FreeBallReference, Reference, SampledUnfolding, UnfoldedReference, unfold_sampled
from .result import CSV_COLUMNS, Impact, SimulationResult, validate_result
from .scenario import SCENARIOS, Scenario, named_scenario, paper_example
from .table import EDGES, Table
from .torus import torus_implicit, torus_inverse, torus_map

#: tables beyond the rectangle (issue 13), imported on first use from :mod:`.shapes` (SymPy)
_SHAPE_NAMES = ("Box", "EquilateralTriangle", "RightIsoscelesTriangle", "ShapeScenario", "Triangle306090",
                "as_shape", "make_shape", "shape_example", "simulate_shape")

__all__ = [
    "CSV_COLUMNS",
    "EDGES",
    "SCENARIOS",
    "FreeBallReference",
    "Gains",
    "HeldForcePlant",
    "HybridModel",
    "Impact",
    "Reference",
    "SampledUnfolding",
    "Scenario",
    "SimulationResult",
    "Table",
    "UnfoldedReference",
    "controller_function",
    "named_scenario",
    "paper_example",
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
    *_SHAPE_NAMES,
]

__version__ = "0.1.0"


def simulate(scenario: Scenario, method: str = "hybrid", **options) -> SimulationResult:
    """Simulate a scenario with ``method="hybrid"`` (CasADi events) or ``"exact"`` (closed form)."""
    if method == "hybrid":
        return simulate_hybrid(scenario, **options)
    if method == "exact":
        return simulate_exact(scenario, **options)
    raise ValueError(f"method must be 'hybrid' or 'exact', got {method!r}")


def __getattr__(name: str):
    if name in _SHAPE_NAMES:
        from . import shapes

        return getattr(shapes, name)
    raise AttributeError(f"module 'billiard_unfolding' has no attribute {name!r}")
