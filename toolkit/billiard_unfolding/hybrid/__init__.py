"""Hybrid models: impacts as CasADi integrator events, driven by one event driver.

* :mod:`.driver`: the event driver (its two engines; for CVODES grids, chunked integration
  with events, retries, scans, the event recorder; event limits, diagnosis), for any model of
  its :class:`EventModel` interface, with :class:`Layout` naming the blocks of state and
  parameter vectors;
* :mod:`.compiled`: the driver's compiled event loop (the model's CasADi Functions as C);
* :mod:`.contact`: the rectangle's contact model (restitution and resting contact):
  :class:`HybridModel`, :func:`simulate_hybrid`, :func:`simulate_plant`, :class:`HeldForcePlant`;
* :mod:`.taylor`: a second engine for the contact model, heyoka's Taylor integrator compiled
  from the model's CasADi expressions (optional: the ``peers`` extra; imported on first use
  by ``simulate(..., method="heyoka")``);
* :mod:`.reflection`: the reflection model of every table (the triangles; boxes in n != 2
  dimensions): :class:`ReflectionModel`, :func:`simulate_reflection`, :func:`simulate_free_ball`.

:func:`billiard_unfolding.simulate` picks the model that fits the scenario's table.
"""

from __future__ import annotations

from .contact import PARAMS, RELEASE_EPS, STATE, HeldForcePlant, HybridModel, simulate_hybrid, simulate_plant
from .driver import EDGE_EPS, MAX_EVENTS, EventModel, Layout
from .reflection import ReflectionModel, simulate_free_ball, simulate_reflection

__all__ = ["EDGE_EPS", "MAX_EVENTS", "PARAMS", "RELEASE_EPS", "STATE", "EventModel", "HeldForcePlant", "HybridModel",
           "Layout", "ReflectionModel", "simulate_free_ball", "simulate_hybrid", "simulate_plant",
           "simulate_reflection"]
