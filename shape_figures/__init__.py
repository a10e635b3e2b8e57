"""Figures of the tables beyond the rectangle (issue 13); each script has ``main(out_dir, show=False)``.

``python -m shape_figures.run_all OUT`` (from the repository root) runs them all.
"""
