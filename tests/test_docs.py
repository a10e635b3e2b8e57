"""The documentation site builds with warnings as errors (what ``make docs`` runs), gallery not executed.

The build runs on a copy of ``docs/`` in a temporary folder, with ``-D plot_gallery=0``: every
page is rendered (API reference from the docstrings, CLI reference, generated errata and FMU
pages, the gallery's scripts), but the examples are not run, so the test takes ~20 s and a
broken docstring, cross-reference or page fails it. ``make docs`` runs the examples too.
"""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("sphinx", reason="the docs extra is not installed (pip install -e '.[docs]')")
for _mod in ("furo", "numpydoc", "sphinx_click", "sphinx_gallery", "myst_parser"):
    pytest.importorskip(_mod, reason="the docs extra is not installed (pip install -e '.[docs]')")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    src = tmp_path_factory.mktemp("docs") / "docs"
    shutil.copytree(ROOT / "docs", src,
                    ignore=shutil.ignore_patterns("_build", "generated", "auto_examples", "out",
                                                  "sg_execution_times.rst"))
    out = src / "_build" / "html"
    res = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                          "-D", "plot_gallery=0", str(src), str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-6000:]
    return out


def _text(page: Path) -> str:
    return re.sub(r"<[^>]+>", " ", page.read_text(encoding="utf-8"))


@pytest.mark.slow
def test_docs_build_and_carry_the_generated_pages(site):
    from billiard_unfolding.derivations import CLAIM_IDS

    errata = _text(site / "generated" / "errata.html")
    assert all(cid in errata for cid in CLAIM_IDS)
    for model in ("UnfoldingController", "RectangularBilliard"):
        names = [v["name"] for v in json.loads((ROOT / "fmu" / model / "model.json").read_text())["variables"]]
        page = _text(site / "generated" / "fmu_variables.html")
        assert all(n in page for n in names), model
    cli = _text(site / "cli.html")
    for cmd in ("simulate", "cosim", "verify", "sweep", "compare", "reproduce", "--scenario", "--copy"):
        assert cmd in cli
    import billiard_unfolding

    for name in billiard_unfolding.__all__:
        assert (site / "generated" / "api" / f"billiard_unfolding.{name}.html").is_file(), name
    gallery = [p.stem for p in (ROOT / "docs" / "examples").glob("plot_*.py")]
    assert len(gallery) >= 6
    for stem in gallery:
        assert (site / "auto_examples" / f"{stem}.html").is_file(), stem
