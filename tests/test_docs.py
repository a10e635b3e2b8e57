"""The documentation: the site builds with warnings as errors, its numbers come from the code, its
links work when read as Markdown, and the gallery's scripts run as scripts.

The build runs on a copy of ``docs/`` in a temporary folder, with ``-D plot_gallery=0``: every
page is rendered (API reference from the docstrings, CLI reference, generated errata and FMU
pages, the outputs and figures of the commands the guide shows, the gallery's scripts), but
the gallery's examples are not run, so a broken docstring, cross-reference, page, or a
statement of the guide that the output of its command no longer bears out fails it.
``make docs`` runs the examples too; ``test_gallery_example_runs_as_a_script`` runs each
as ``python docs/examples/<file>``.
"""

import json
import os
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

    cli_page = (site / "cli.html").read_text(encoding="utf-8")
    assert "PosixPath" not in cli_page and "out/compare" in cli
    assert cli_page.count("Examples</strong>") >= 8  # each subcommand's examples, as a code block


@pytest.mark.slow
def test_guide_pages_show_the_outputs_and_figures_of_their_commands(site):
    """The quoted tables and figures are the ones the commands wrote when the site was built."""
    studies = _text(site / "guide" / "studies.html")
    for row in ("unfolding", "naive", "mirror"):
        assert re.search(rf"{row} +12 +[0-9.]+%", studies), row
    assert "8 of 8" in studies and "0 of 8" in studies  # the example sweep's convergence table
    assert "noise_std" in studies and "copy-index error, filter" in studies  # the robustness table
    for page, n_min in (("index.html", 1), ("guide/studies.html", 3), ("guide/shapes.html", 10),
                        ("guide/figures.html", 7), ("guide/data.html", 1), ("guide/simulate.html", 1),
                        ("guide/hybrid.html", 1)):
        html = (site / page).read_text(encoding="utf-8")
        images = re.findall(r'<img [^>]*src="([^"]+)"', html)
        assert len(images) >= n_min, page
        for src in images:
            assert (site / page).parent.joinpath(src).resolve().is_file(), (page, src)
    index = (site / "index.html").read_text(encoding="utf-8")
    assert re.search(r'<img [^>]*src="_images/fig6_closed_loop\.png"[^>]*style="width: 100%', index)
    assert 'class="math' in (site / "guide" / "data.html").read_text(encoding="utf-8")  # MathJax input
    # Markdown links to repository files lead to the pages built from them
    start = (site / "getting-started.html").read_text(encoding="utf-8")
    for href in ("auto_examples/index.html", "generated/api.html", "generated/errata.html", "cli.html"):
        assert f'href="{href}' in start, href
    assert 'href="../auto_examples/plot_01_simulate_your_table.html' in (
        site / "guide" / "simulate.html").read_text(encoding="utf-8")


def _sphinx_project(tmp_path, page: str) -> Path:
    """A one-page site with the docs' own extension (a copy of ``docs/_ext``)."""
    src = tmp_path / "docs"
    shutil.copytree(ROOT / "docs" / "_ext", src / "_ext")
    (src / "conf.py").write_text("import sys\nsys.path.insert(0, '_ext')\n"
                                 "extensions = ['myst_parser', 'sphinx_click', 'billiard_docs']\n"
                                 "exclude_patterns = ['_build', 'generated']\n")
    (src / "index.md").write_text("# Test\n\n" + page)
    return src


def _build(src: Path):
    return subprocess.run([sys.executable, "-m", "sphinx", "-W", "-q", "-b", "html", str(src), str(src / "_build")],
                          capture_output=True, text=True, cwd=src)


@pytest.mark.slow
def test_a_statement_the_command_output_no_longer_bears_out_fails_the_build(tmp_path):
    from billiard_unfolding.studies.cli import example_specs

    names = sorted(example_specs())
    page = ("```{command-output} billiard-unfolding examples\n---\nexpect: |\n  ^%s  \\(\n---\n```\n")
    src = _sphinx_project(tmp_path / "ok", page % names[0])
    res = _build(src)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "$ billiard-unfolding examples" in (src / "_build" / "index.html").read_text(encoding="utf-8")
    src = _sphinx_project(tmp_path / "stale", page % "no_such_example")
    res = _build(src)
    assert res.returncode != 0 and "no longer matches" in res.stderr, res.stderr[-3000:]


_LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_markdown_links_in_the_docs_point_to_files_of_the_repository():
    """Read as Markdown (on a forge, in an editor), every relative link of docs/ and the README
    leads to a file of the checkout and, with an anchor into a Markdown file, to one of its headings."""
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    pages = [p for p in pages if not {"_build", "generated", "auto_examples"} & set(p.parts)]
    checked = 0
    for page in pages:
        text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
        for target in _LINK.findall(text):
            if "://" in target or target.startswith(("mailto:", "#")):
                continue
            path, _, anchor = target.partition("#")
            file = (page.parent / path).resolve()
            assert file.exists(), f"{page.relative_to(ROOT)}: {target}"
            if anchor and file.suffix == ".md":
                heads = {_slug(h) for h in re.findall(r"^#+ (.*)$", file.read_text(encoding="utf-8"), re.M)}
                heads |= set(re.findall(r"^\((\S+)\)=$", file.read_text(encoding="utf-8"), re.M))
                assert anchor in heads, f"{page.relative_to(ROOT)}: {target}"
            checked += 1
    assert checked > 20


#: Examples that take more than ~20 s as scripts (03 builds the four FMUs), marked ``long``:
#: left out of ``make test``, run by ``pytest -m long tests/test_docs.py`` and by ``make docs``.
_LONG = {"plot_03_fmu_cosim.py"}
_EXAMPLES = [pytest.param(p.name, marks=pytest.mark.long) if p.name in _LONG else p.name
             for p in sorted((ROOT / "docs" / "examples").glob("plot_*.py"))]


@pytest.mark.slow
@pytest.mark.parametrize("name", _EXAMPLES)
def test_gallery_example_runs_as_a_script(name, tmp_path):
    """``python docs/examples/<file>`` from any folder, as the gallery's index says (Dask's worker
    processes import the script again: its work must sit behind main guards)."""
    res = subprocess.run([sys.executable, str(ROOT / "docs" / "examples" / name)], cwd=tmp_path,
                         capture_output=True, text=True, env={**os.environ, "MPLBACKEND": "Agg"})
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    assert res.stdout.strip(), "the example printed nothing"
    assert list((tmp_path / "out").rglob("*.png")), "the example drew no figure"
