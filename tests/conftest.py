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
