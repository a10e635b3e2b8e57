"""Where the files the commands read live: found with :mod:`importlib.resources`.

Two folders of the repository sit outside ``toolkit/`` and are mapped into the package by
pyproject.toml (``[tool.setuptools] package-dir``): ``fmu/`` is the package
``billiard_unfolding.fmu.sources`` and ``paper_repro/`` is ``billiard_unfolding.paper_repro``.
In an editable install they resolve to the checkout's folders, in a wheel to the copies in
site-packages; the example sweep specs are package data of ``billiard_unfolding.studies``.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

__all__ = ["resource_dir"]


def resource_dir(package: str, what: str) -> Path:
    """The folder of the resource package ``package`` on the file system.

    ``what`` names its content in the error raised when it is missing.

    >>> (resource_dir("billiard_unfolding.fmu.sources", "the FMU C sources") / "common").is_dir()
    True
    """
    try:
        root = importlib.resources.files(package)
    except ModuleNotFoundError:
        raise FileNotFoundError(
            f"{what} are not installed (package {package} is missing): reinstall billiard-unfolding "
            "(`pip install billiard-unfolding`, or `pip install -e .` in the repository checkout)"
        ) from None
    if not isinstance(root, Path) or not root.is_dir():
        # the build and the figure scripts need real files; pip always unpacks wheels
        raise FileNotFoundError(f"{what} (package {package}) are not a folder on the file system: {root}")
    return root
