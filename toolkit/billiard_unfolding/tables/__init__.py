"""Every table behind one protocol: boxes in n dimensions (the paper's rectangle is the 2-D
box :class:`Table`) and the three triangles whose reflections tile the plane.

A table is a convex polytope ``P = {q : normals @ q <= offsets}`` with its reflections
(:mod:`.base`); each table also has its own label of a copy (a box: the integer copy index;
a triangle: an edge word), turned into the group element ``(R, c)`` by ``table.copy``.

>>> from billiard_unfolding.tables import make_shape
>>> make_shape("rectangle", 3, 1), make_shape("equilateral", 2.0)
(Table(3.0, 1.0), EquilateralTriangle(2.0))

The triangles import SymPy (their exact data), on first use.
"""

from __future__ import annotations

from .base import ReflectionTable, TableProtocol
from .box import EDGES, MAX_COPY, Box, Table

__all__ = [
    "EDGES",
    "MAX_COPY",
    "SHAPES",
    "Box",
    "EquilateralTriangle",
    "ReflectionTable",
    "RightIsoscelesTriangle",
    "Table",
    "TableProtocol",
    "Triangle306090",
    "make_shape",
]

_TRIANGLES = ("EquilateralTriangle", "RightIsoscelesTriangle", "Triangle306090")

#: ``--shape`` name -> (class name, names of its parameters)
SHAPES: dict[str, tuple[str, tuple[str, ...]]] = {
    "rectangle": ("Table", ("L1", "L2")),
    "equilateral": ("EquilateralTriangle", ("a",)),
    "right-isosceles": ("RightIsoscelesTriangle", ("a",)),
    "30-60-90": ("Triangle306090", ("a",)),
    "box": ("Box", ("L1", "...", "Ln")),
}


def make_shape(name: str, *params: float) -> ReflectionTable:
    """The table called ``name`` (a key of :data:`SHAPES`) with its parameters.

    Examples
    --------
    >>> make_shape("box", 1, 2, 3)
    Box(1.0, 2.0, 3.0)
    """
    if name not in SHAPES:
        raise ValueError(f"shape must be one of {', '.join(SHAPES)}, got {name!r}")
    if name == "rectangle":
        if len(params) != 2:
            raise ValueError(f"shape 'rectangle' takes 2 side lengths L1 L2, got {len(params)}")
        return Table(*params)
    if name == "box":
        return Box(*params)
    cls = globals().get(SHAPES[name][0]) or __getattr__(SHAPES[name][0])
    if len(params) != 1:
        raise ValueError(f"shape {name!r} takes one parameter {SHAPES[name][1][0]} (> 0), got {len(params)}")
    return cls(params[0])


def shape_name(table: ReflectionTable) -> str:
    """The ``--shape`` name of a table (a 2-D box is the rectangle)."""
    if isinstance(table, Box):
        return "rectangle" if table.dim == 2 else "box"
    return table.name


def __getattr__(name: str):
    if name in _TRIANGLES:
        from . import triangles

        return getattr(triangles, name)
    raise AttributeError(f"module 'billiard_unfolding.tables' has no attribute {name!r}")
