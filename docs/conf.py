"""Sphinx configuration of the billiard-unfolding documentation (``make docs``)."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

import billiard_unfolding  # noqa: E402
from billiard_unfolding.hybrid import driver  # noqa: E402

# CasADi's "Event support is experimental" is let through once per process; the build is
# one process for all examples, so the note would land in the first example's output.
driver._event_note_shown = True

project = "billiard-unfolding"
author = "the billiard-unfolding developers"
copyright = "the billiard-unfolding developers"
version = release = billiard_unfolding.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.viewcode",
    "sphinx.ext.mathjax",
    "numpydoc",
    "sphinx_click",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "billiard_docs",  # docs/_ext: errata, FMU variables and command outputs generated at build time
]

exclude_patterns = ["_build", "examples", "**/out", "generated/commands"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
myst_heading_anchors = 3
# $...$ and $$...$$ (dollarmath) and LaTeX environments (amsmath) in the Markdown pages, rendered by MathJax
myst_enable_extensions = ["dollarmath", "amsmath"]
templates_path = ["_templates"]
nitpicky = False
smartquotes = False  # "--scenario" in help texts stays two hyphens

# --- API reference: autosummary pages for the whole public API (numpydoc docstrings)
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "none"  # the numpydoc sections carry the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# --- example gallery, executed at build time (sphinx-build -D plot_gallery=0 skips execution)
sphinx_gallery_conf = {
    "examples_dirs": ["examples"],
    "gallery_dirs": ["auto_examples"],
    "filename_pattern": r"/plot_",
    "within_subsection_order": "FileNameSortKey",
    "image_scrapers": ("matplotlib", "billiard_docs.png_scraper"),
    "reset_modules": ("matplotlib", "billiard_docs.reset_outputs"),
    "download_all_examples": True,
    "remove_config_comments": True,
    "abort_on_example_error": True,
    "show_memory": False,
    "min_reported_time": 1,
    "capture_repr": (),  # print what matters; the last expression of a cell is not echoed
}

# --- HTML
html_theme = "furo"
html_title = f"billiard-unfolding {release}"
html_static_path: list[str] = []
html_theme_options = {"navigation_with_keys": True}
