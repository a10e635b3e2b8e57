"""The rectangle's names, kept importable from their former module: :mod:`.tables`."""

from .tables.box import EDGES, MAX_COPY, Box, Table

__all__ = ["EDGES", "MAX_COPY", "Box", "Table"]
