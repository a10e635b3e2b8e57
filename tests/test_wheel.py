"""The wheel, installed without the checkout, runs every command.

``python -m build`` makes the sdist and then the wheel *from the sdist* (so a file missing
from the sdist fails here too); ``twine check`` checks their metadata.  The wheel goes into
a fresh virtual environment (no ``--system-site-packages``: pip installs the base
dependencies the wheel declares, from its cache where it has one, so a missing dependency
fails), and the commands run there with the working directory outside the checkout and the
checkout not on ``sys.path``: ``simulate``, ``verify``, ``fmu build`` (4 FMUs), ``fmu
validate``, ``cosim`` and ``reproduce`` with the base install; ``sweep`` and ``compare``
naming the extra to install; then, with the ``studies`` extra, a small ``compare``.

Marked ``wheel``: about a minute, most of it pip installing CasADi, SciPy, SymPy and
Matplotlib into the new environment (``pytest -m "not wheel"`` leaves it out).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
import tomllib
from billiard_unfolding import CSV_COLUMNS, validate_result

pytestmark = pytest.mark.wheel

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "toolkit" / "billiard_unfolding"
#: The repository folders pyproject.toml maps into the package, and where they land.
MAPPED = {"fmu": "billiard_unfolding/fmu/sources", "paper_repro": "billiard_unfolding/paper_repro"}
NOT_SHIPPED = (".pyc", ".o", ".so", ".fmu")  # [tool.setuptools.exclude-package-data]
HINT = "pip install 'billiard-unfolding[studies]'"


def _sh(*args, cwd=None, env=None, timeout=900) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)


def _ok(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 0, f"{proc.args}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc.stdout


def _shipped(folder: Path):
    """The files of a mapped folder that must be in the wheel (relative paths)."""
    for p in sorted(folder.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in NOT_SHIPPED:
            yield p.relative_to(folder).as_posix()


@pytest.fixture(scope="module")
def dist(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    proc = _sh(sys.executable, "-m", "build", "--outdir", out, ROOT, cwd=ROOT)
    log = _ok(proc) + proc.stderr
    assert "Deprecat" not in log, log  # e.g. the licence as a TOML table (setuptools >= 77 warns)
    wheel, = out.glob("*.whl")
    sdist, = out.glob("*.tar.gz")
    return wheel, sdist


class Venv:
    def __init__(self, path: Path, work: Path):
        self.path, self.work = path, work
        self.bin = path / ("Scripts" if os.name == "nt" else "bin")
        self.python = self.bin / "python"
        self.env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
        self.env["BILLIARD_FMU_DIR"] = str(work / "fmu")

    def pip_install(self, *requirements) -> None:
        # the project's pip drives the new interpreter (no ensurepip); --no-compile: faster, same files
        _ok(_sh(sys.executable, "-m", "pip", "--python", self.python, "install", "--quiet", "--no-compile",
                *requirements))

    def run(self, *args) -> subprocess.CompletedProcess:
        return _sh(self.bin / "billiard-unfolding", *args, cwd=self.work, env=self.env)


@pytest.fixture(scope="module")
def venv(dist, tmp_path_factory):
    root = tmp_path_factory.mktemp("wheel_venv")
    _ok(_sh(sys.executable, "-m", "venv", "--without-pip", root / "venv"))
    work = root / "work"
    work.mkdir()
    v = Venv(root / "venv", work)
    v.pip_install(dist[0])
    return v


def test_twine_check_passes(dist):
    out = _ok(_sh(sys.executable, "-m", "twine", "check", "--strict", *dist))
    assert out.count("PASSED") == 2, out


def test_wheel_and_sdist_carry_the_sources_scripts_and_specs(dist):
    wheel, sdist = dist
    names = set(zipfile.ZipFile(wheel).namelist())
    with tarfile.open(sdist) as tf:
        top = tf.getnames()[0].split("/")[0]
        in_sdist = {n.removeprefix(top + "/") for n in tf.getnames()}
    for folder, target in MAPPED.items():
        files = list(_shipped(ROOT / folder))
        assert files, folder
        missing = [f for f in files if f"{target}/{f}" not in names]
        assert not missing, f"not in the wheel ({folder}/ -> {target}/): {missing}"
        assert not [f for f in files if f"{folder}/{f}" not in in_sdist], folder
    # every subpackage (pyproject.toml lists them: setuptools' find cannot add the mapped folders)
    packages = [p.parent.relative_to(PKG.parent).as_posix() for p in PKG.rglob("__init__.py")]
    assert not [p for p in packages if f"{p}/__init__.py" not in names], packages
    for spec in (PKG / "studies").glob("example_*.toml"):
        assert f"billiard_unfolding/studies/{spec.name}" in names
    dist_info = next(n.split("/")[0] for n in names if n.endswith(".dist-info/METADATA"))
    assert f"{dist_info}/licenses/LICENSE" in names
    metadata = zipfile.ZipFile(wheel).read(f"{dist_info}/METADATA").decode()
    assert "License-Expression: MIT" in metadata.splitlines()


def test_the_installed_package_is_the_wheel_not_the_checkout(venv):
    probe = ("import importlib.util, json, sys, billiard_unfolding\n"
             "from billiard_unfolding.fmu.build import source_dir\n"
             "from billiard_unfolding.repro import repro_dir\n"
             "print(json.dumps([billiard_unfolding.__file__, str(source_dir()), str(repro_dir()), sys.path,\n"
             "                  [m for m in ('pandas', 'dask', 'pyarrow', 'tqdm', 'paper_repro')\n"
             "                   if importlib.util.find_spec(m) is not None]]))\n")
    out = _ok(_sh(venv.python, "-c", probe, cwd=venv.work, env=venv.env))
    pkg, src, scripts, path, found = json.loads(out)
    for p in (pkg, src, scripts):
        assert Path(p).resolve().is_relative_to(venv.path.resolve()), p
    assert not [p for p in path if p and Path(p).resolve().is_relative_to(ROOT)], path
    assert found == [], "the base install must not have the studies extra nor the checkout's paper_repro"


def test_simulate_matches_the_reference_csv(venv):
    _ok(venv.run("simulate", "--horizon", "20", "--points", "101", "--out", "run.csv"))
    run = venv.work / "run.csv"
    assert run.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    ref = ROOT / "tests" / "reference"
    tol = tomllib.loads((ref / "tolerances.toml").read_text())["paper_example"]["hybrid"]

    def cols(path):
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        return {n: data[:, i] for i, n in enumerate(CSV_COLUMNS)}

    validate_result(cols(run), cols(ref / "paper_example.csv"), rtol=tol["rtol"], atol=tol["atol"])


def test_verify_checks_every_claim(venv):
    from billiard_unfolding.derivations import CLAIM_IDS, EXTENSION_CLAIM_IDS, VERDICTS

    _ok(venv.run("verify", "--json", "claims.json"))
    claims = json.loads((venv.work / "claims.json").read_text())
    assert [c["id"] for c in claims] == [*CLAIM_IDS, *EXTENSION_CLAIM_IDS]
    assert {c["verdict"] for c in claims} <= set(VERDICTS)


def test_fmu_build_validate_and_cosim(venv):
    out = _ok(venv.run("fmu", "build", "--out", "fmu"))
    fmus = sorted((venv.work / "fmu").rglob("*.fmu"))
    assert [f.relative_to(venv.work / "fmu").as_posix() for f in fmus] == [
        "fmi2/RectangularBilliard.fmu", "fmi2/UnfoldingController.fmu",
        "fmi3/RectangularBilliard.fmu", "fmi3/UnfoldingController.fmu"], out
    out = _ok(venv.run("fmu", "validate", *fmus))
    assert out.count(": 0 problem(s)") == 4, out
    _ok(venv.run("cosim", "--horizon", "5", "--points", "51", "--out", "cosim.csv"))
    data = np.loadtxt(venv.work / "cosim.csv", delimiter=",", skiprows=1)
    assert data.shape == (51, len(CSV_COLUMNS))


def test_reproduce_writes_every_figure_and_the_report(venv):
    from billiard_unfolding.repro import FIGURES

    _ok(venv.run("reproduce", "--out", "paper"))
    report = json.loads((venv.work / "paper" / "report.json").read_text())
    assert [f["name"] for f in report["figures"]] == list(FIGURES)
    for f in report["figures"]:
        assert f["files"] and all((venv.work / "paper" / name).is_file() for name in f["files"]), f
    assert report["errata"], report["errata_note"]
    assert (venv.work / "paper" / "report.html").is_file()


def test_examples_are_listed_from_site_packages(venv):
    out = _ok(venv.run("examples"))
    for name in ("sweep", "robustness"):
        assert f"--example {name}" in out
    assert out.count(str(venv.path)) == 2, out  # the shipped files, not the checkout's


def test_sweep_and_compare_name_the_extra_in_one_line(venv):
    for args in (["sweep", "--example", "sweep"], ["compare", "--samples", "1"]):
        proc = venv.run(*args)
        assert proc.returncode == 1, (proc.stdout, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and HINT in lines[0] and "pandas" in lines[0], proc.stderr


def test_compare_with_the_studies_extra(venv, dist):
    # defined last: it installs the extra into the shared environment
    venv.pip_install(f"{dist[0]}[studies]")
    _ok(venv.run("compare", "--samples", "2", "--horizon", "20", "--workers", "1", "--no-progress",
                 "--format", "csv", "--out", "cmp"))
    summary = (venv.work / "cmp" / "summary.csv").read_text().splitlines()
    header = summary[0].split(",")
    rows = [dict(zip(header, line.split(","), strict=True)) for line in summary[1:]]
    assert sorted(r["controller"] for r in rows) == ["mirror", "naive", "unfolding"]
    assert all(r["runs"] == "2" for r in rows)
    assert (venv.work / "cmp" / "compare.png").is_file()
