"""The reflection model's public names, from :mod:`billiard_unfolding.hybrid.reflection`."""

from __future__ import annotations

from ..hybrid.reflection import (
    EDGE_EPS,
    ShapeHybridModel,
    shape_controller_function,
    simulate_shape_free,
    simulate_shape_hybrid,
)

__all__ = ["EDGE_EPS", "ShapeHybridModel", "shape_controller_function", "simulate_shape_free",
           "simulate_shape_hybrid"]
