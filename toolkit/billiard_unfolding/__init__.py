"""billiard_unfolding: tracking in rectangular billiards by unfolding the table.

A toolkit around Menini, Possieri and Tornambe, "Trajectory tracking in rectangular
billiards by unfolding the billiard table": geometry of the table and its unfoldings,
admissible references, controller (4) as CasADi Functions, the closed loop as a hybrid
CasADi model with impacts as integrator events, and its closed-form twin in P_inf.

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
]

__version__ = "0.1.0"


def simulate(scenario: Scenario, method: str = "hybrid", **options) -> SimulationResult:
    """Simulate a scenario with ``method="hybrid"`` (CasADi events) or ``"exact"`` (closed form)."""
    if method == "hybrid":
        return simulate_hybrid(scenario, **options)
    if method == "exact":
        return simulate_exact(scenario, **options)
    raise ValueError(f"method must be 'hybrid' or 'exact', got {method!r}")
