"""Hybrid models: impacts as CasADi integrator events, driven by one event driver.

* :mod:`.driver`: the event driver (grids, chunked integration with events, retries, scans,
  the event recorder, event limits, diagnosis), for any model of its :class:`EventModel`
  interface, with :class:`Layout` naming the blocks of state and parameter vectors;
* :mod:`.contact`: the rectangle's contact model (restitution and resting contact):
  :class:`HybridModel`, :func:`simulate_hybrid`, :func:`simulate_plant`, :class:`HeldForcePlant`;
* :mod:`.reflection`: the reflection model of every reflection table (triangles, boxes),
  whose public names are importable from :mod:`billiard_unfolding.shapes`.
"""

from __future__ import annotations

from .contact import PARAMS, RELEASE_EPS, STATE, HeldForcePlant, HybridModel, simulate_hybrid, simulate_plant
from .driver import EDGE_EPS, MAX_EVENTS, EventModel, Layout

__all__ = ["EDGE_EPS", "MAX_EVENTS", "PARAMS", "RELEASE_EPS", "STATE", "EventModel", "HeldForcePlant", "HybridModel",
           "Layout", "simulate_hybrid", "simulate_plant"]
