"""Tests that kill the mutants of table.py the other tests let live (docs/guide/mutation.md).

Expected values come from the definitions of Section 2 at points where they are known exactly
(edges, corners, points just outside P), from the edge names of reference.wall_name and from
the double-precision contract stated next to MAX_COPY.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from billiard_unfolding import Table
from billiard_unfolding.reference import wall_name
from billiard_unfolding.tables import EDGES, MAX_COPY

TAB = Table(3.0, 1.0)
EPS = np.finfo(float).eps


def test_max_copy_is_the_largest_index_that_resolves_1e_9():
    # the contract: (|j| + 1) eps <= 1e-9, and one more copy breaks it
    assert (MAX_COPY + 1) * EPS <= 1e-9 < (MAX_COPY + 2) * EPS
    assert TAB.check_copy("copy", [MAX_COPY, -MAX_COPY]).tolist() == [MAX_COPY, -MAX_COPY]
    with pytest.raises(ValueError, match="must lie in"):
        TAB.check_copy("copy", [MAX_COPY + 1, 0])
    L = TAB.lengths
    assert TAB.copy_index(np.array([MAX_COPY, -MAX_COPY]) * L + 0.5 * L).tolist() == [MAX_COPY, -MAX_COPY]
    with pytest.raises(ValueError, match="lies beyond the copies"):
        TAB.copy_index(np.array([MAX_COPY + 1, 0]) * L + 0.5 * L)


def test_edges_are_the_paper_edges():
    # Sec. 2: R is q1 = L1, T is q2 = L2, L is q1 = 0, B is q2 = 0; the same names as wall_name
    assert EDGES == {"R": (0, 1), "T": (1, 1), "L": (0, 0), "B": (1, 0)}
    assert all(wall_name(axis, side) == name for name, (axis, side) in EDGES.items())


def test_table_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        TAB.L1 = 2.0


@pytest.mark.parametrize("bad", [{}, [[1.0], [2.0, 3.0]], "abc"])
def test_non_numbers_are_value_errors(bad):
    # {} raises TypeError in numpy, a ragged list or "abc" ValueError: both become ValueError
    with pytest.raises(ValueError, match="q_inf must be finite numbers"):
        TAB.fold(bad)
    with pytest.raises(ValueError, match=r"copy \(copy index\) must be integers"):
        TAB.check_copy("copy", bad)


def test_contains_is_closed_and_vectorised():
    L1, L2 = TAB.lengths
    q = np.array([[0.0, 0.0], [L1, L2], [L1 + 1e-9, 0.5], [-1e-9, 0.5], [1.0, L2 + 1e-9]])
    assert TAB.contains(q).tolist() == [True, True, False, False, False]   # tol 0: the closed P
    assert TAB.contains(q, tol=1e-6).tolist() == [True] * 5
    assert TAB.contains([[L1 + 2e-6, 0.0], [0.0, -2e-6]], tol=1e-6).tolist() == [False, False]


def test_check_in_table_clips_within_its_tolerance():
    L1 = TAB.L1
    assert TAB.check_in_table("q", [-1e-13, 0.3]).tolist() == [0.0, 0.3]
    assert TAB.check_in_table("q", [L1 + 1e-13, 0.0]).tolist() == [L1, 0.0]
    assert TAB.check_in_table("q", [0.0, 1.0]).tolist() == [0.0, 1.0]
    batch = TAB.check_in_table("q", [[0.5, 0.5], [1.0, 0.2], [2.0, 0.9]])
    assert batch.tolist() == [[0.5, 0.5], [1.0, 0.2], [2.0, 0.9]]
    with pytest.raises(ValueError, match="lies outside"):
        TAB.check_in_table("q", [L1 + 1e-9, 0.0])
    with pytest.raises(ValueError, match="must be 2 finite numbers"):
        TAB.check_in_table("q", [1.0, 0.5, 0.2])
    with pytest.raises(ValueError, match="must be 2 finite numbers"):
        TAB.check_in_table("q", [np.nan, 0.5])


def test_fold_velocity_flips_the_odd_axes():
    # q_inf in copy (1, 0): axis 0 mirrored, axis 1 not
    assert TAB.fold_velocity([TAB.L1 + 0.5, 0.2], [2.0, 3.0]).tolist() == [-2.0, 3.0]


@pytest.mark.parametrize("copy", [[True, False], [np.inf, 0], [0.5, 0]])
def test_copy_index_must_be_an_integer(copy):
    with pytest.raises(ValueError, match=r"must be integers"):
        TAB.check_copy("copy", copy)
