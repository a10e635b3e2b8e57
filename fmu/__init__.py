"""The C sources of the FMUs (not Python code).

This file makes ``fmu/`` the package ``billiard_unfolding.fmu.sources`` (the mapping is in
pyproject.toml), so that a wheel carries the sources and ``billiard-unfolding fmu build``
finds them with :mod:`importlib.resources`, in an editable install and in a wheel alike.
"""
