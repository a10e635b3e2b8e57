"""The table protocol's names, kept importable from their former module: :mod:`..tables`."""

from ..tables import SHAPES, Box, ReflectionTable, Table, TableProtocol, make_shape
from ..tables.triangles import EquilateralTriangle, RightIsoscelesTriangle, Triangle306090

__all__ = ["SHAPES", "Box", "EquilateralTriangle", "ReflectionTable", "RightIsoscelesTriangle", "Table",
           "TableProtocol", "Triangle306090", "as_shape", "make_shape"]


def as_shape(table):
    """Every table is a :class:`ReflectionTable` (the rectangle is a 2-D :class:`Box`)."""
    if not isinstance(table, ReflectionTable):
        raise TypeError(f"table must be a table of billiard_unfolding.tables, got {type(table).__name__}")
    return table
