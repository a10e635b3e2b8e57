"""Geometry: the maps P <-> P_inf <-> P4 checked against each other and by finite differences."""

import numpy as np
import pytest
from billiard_unfolding import Table


@pytest.fixture
def table():
    return Table(3.0, 1.3)


def test_fold_unfold_round_trip(table, rng):
    q_inf = rng.uniform(-20, 20, size=(2000, 2))
    q = table.fold(q_inf)
    assert np.all(table.contains(q))
    back = table.unfold(q, table.copy_index(q_inf))
    np.testing.assert_allclose(back, q_inf, atol=1e-12)


def test_sigma_is_the_slope_of_the_fold(table, rng):
    # sigma_j is d fold_j / d q_inf_j away from the copy edges (eq. (2) relies on it)
    q_inf = rng.uniform(-20, 20, size=(2000, 2))
    h = 1e-6
    frac = np.mod(q_inf, table.lengths) / table.lengths
    inner = np.all((frac > 1e-4) & (frac < 1 - 1e-4), axis=1)
    slope = (table.fold(q_inf + h) - table.fold(q_inf - h)) / (2 * h)
    np.testing.assert_allclose(slope[inner], table.sigma(q_inf)[inner], atol=1e-6)


def test_sigma_convention_on_edges(table):
    # the paper: +1 on the closed intervals [2kL, (2k+1)L]
    L1 = table.L1
    assert table.sigma([[0.0, 0.0], [L1, 0.0], [2 * L1, 0.0], [-L1, 0.0]])[:, 0].tolist() == [1, 1, 1, 1]
    assert table.sigma([[1.5 * L1, 0.0], [-0.5 * L1, 0.0]])[:, 0].tolist() == [-1, -1]


def test_four_table_maps_commute_with_fold(table, rng):
    q_inf = rng.uniform(-50, 50, size=(1000, 2))
    q4 = table.to_four(q_inf)
    assert np.all((q4 >= 0) & (q4 < 2 * table.lengths))
    np.testing.assert_allclose(table.four_to_table(q4), table.fold(q_inf), atol=1e-12)


def test_unfold_velocity_matches_finite_difference(table, rng):
    q = rng.uniform(0.1, 1.0, size=(100, 2)) * table.lengths * 0.9
    dq = rng.normal(size=(100, 2))
    copy = rng.integers(-5, 6, size=(100, 2))
    h = 1e-7
    fd = (table.unfold(q + h * dq, copy) - table.unfold(q, copy)) / h
    np.testing.assert_allclose(table.unfold_velocity(dq, copy), fd, atol=1e-6)
    c, s = table.copy_transform(copy)
    np.testing.assert_allclose(c + s * q, table.unfold(q, copy))


@pytest.mark.parametrize(
    ("args", "name"),
    [((0.0, 1.0), "L1"), ((1.0, -2.0), "L2"), ((float("nan"), 1.0), "L1"), ((1.0, float("inf")), "L2"),
     (("x", 1.0), "L1")],
)
def test_bad_lengths(args, name):
    with pytest.raises(ValueError, match=rf"{name} must be a finite number > 0"):
        Table(*args)


def test_point_outside_table_is_named(table):
    with pytest.raises(ValueError, match=r"ball.*outside the table"):
        table.check_in_table("ball", [1.0, 2.0])
