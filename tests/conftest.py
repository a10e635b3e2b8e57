"""Shared fixtures: the canonical scenario comes from billiard_unfolding.paper_example."""

import numpy as np
import pytest
from billiard_unfolding import paper_example


@pytest.fixture(scope="session")
def paper():
    return paper_example()


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """The four FMUs, built once per test session."""
    from billiard_unfolding.fmu.build import build_all

    d = tmp_path_factory.mktemp("fmus")
    build_all(d)
    return d


def pytest_addoption(parser):
    parser.addoption("--hybrid-engine", choices=("auto", "cvodes"), default="auto",
                     help="cvodes: run every test with the hybrid models' compiled loop refused (no C compiler), "
                          "so that the default engine falls back to CVODES")


def refuse_compiled_loop(monkeypatch):
    """The hybrid models' compiled event loop refused, as where no C compiler is found."""
    from billiard_unfolding.hybrid import compiled

    def refuse(model):
        raise compiled.CompiledLoopError("no C compiler (refused by the test)")

    monkeypatch.setattr(compiled, "library", refuse)


@pytest.fixture(autouse=True)
def _hybrid_engine(request, monkeypatch):
    # a test module that runs both engines itself asks for its own ``engine`` fixture
    if request.config.getoption("--hybrid-engine") == "cvodes" and "engine" not in request.fixturenames:
        refuse_compiled_loop(monkeypatch)


@pytest.fixture(params=["compiled", "numpy"])
def exact_search(request, monkeypatch):
    """The closed form's impact search: the compiled one, then the numpy one (its fallback and reference).

    A test that runs the closed form's impacts asks for it (``@pytest.mark.usefixtures("exact_search")``),
    so that both searches pass it.
    """
    from billiard_unfolding import exact

    monkeypatch.setattr(exact, "SEARCH", request.param)
    return request.param
