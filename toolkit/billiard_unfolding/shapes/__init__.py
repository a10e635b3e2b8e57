"""Beyond the rectangle: controller (4) on every table whose reflections tile space.

The three triangles that tile the plane by reflections (equilateral, 45-45-90, 30-60-90),
boxes in n dimensions, and the rectangle (:func:`as_shape`), behind one table protocol
(:class:`TableProtocol`: edges as half-planes, reflections, fold with its copy, unfold,
point group and lattice), with the generic CasADi hybrid model, the closed form and the
torus of each table.

>>> from billiard_unfolding.shapes import Triangle306090, ShapeScenario, simulate_shape
>>> s = ShapeScenario(Triangle306090(1.0), [0.4, 0.2], [0.5, 0.4], q0=[0.2, 0.5], horizon=30, points=301)
>>> r = simulate_shape(s, method="exact")
>>> bool(r.tracking_error[-1] < 1e-4)
True
"""

from __future__ import annotations

from .exact import simulate_shape_exact
from .geometry import (
    SHAPES,
    Box,
    EquilateralTriangle,
    ReflectionTable,
    RightIsoscelesTriangle,
    TableProtocol,
    Triangle306090,
    as_shape,
    make_shape,
)
from .hybrid import ShapeHybridModel, shape_controller_function, simulate_shape_free, simulate_shape_hybrid
from .scenario import (
    EXAMPLES,
    ShapeImpact,
    ShapeResult,
    ShapeScenario,
    csv_columns,
    free_ball_impacts,
    impacts_agree,
    shape_example,
    unfold_sampled_shape,
)
from .torus import shape_torus_map

__all__ = [
    "EXAMPLES",
    "SHAPES",
    "Box",
    "EquilateralTriangle",
    "ReflectionTable",
    "RightIsoscelesTriangle",
    "ShapeHybridModel",
    "ShapeImpact",
    "ShapeResult",
    "ShapeScenario",
    "TableProtocol",
    "Triangle306090",
    "as_shape",
    "csv_columns",
    "free_ball_impacts",
    "impacts_agree",
    "make_shape",
    "shape_controller_function",
    "shape_example",
    "shape_torus_map",
    "simulate_shape",
    "simulate_shape_exact",
    "simulate_shape_free",
    "simulate_shape_hybrid",
    "unfold_sampled_shape",
]


def simulate_shape(scenario: ShapeScenario, method: str = "hybrid", **options) -> ShapeResult:
    """Simulate with ``method="hybrid"`` (CasADi events) or ``"exact"`` (closed form)."""
    if method == "hybrid":
        return simulate_shape_hybrid(scenario, **options)
    if method == "exact":
        return simulate_shape_exact(scenario, **options)
    raise ValueError(f"method must be 'hybrid' or 'exact', got {method!r}")
