"""Tests that kill the mutants of torus.py the other tests let live (docs/guide/mutation.md).

Each expected value is computed here from the definition of the map (5) at special points,
not by the module under test.
"""

from __future__ import annotations

import numpy as np
import pytest
from billiard_unfolding import Table
from billiard_unfolding.torus import radii, torus_inverse, torus_map

TAB = Table(3.0, 1.0)
ODD = Table(2.5, 1.7)   # neither length is 1: a length multiplied instead of divided shows


@pytest.mark.parametrize("t", [TAB, ODD])
def test_torus_map_at_quarter_turns(t):
    # q = (L1/2, L2/2): both angles pi/2, so (5) gives (0, R, r); q = (L1, L2): both angles pi, (-(R - r), 0, 0)
    R, r = radii(t)
    L1, L2 = t.lengths
    assert np.allclose(torus_map(t, [L1 / 2, L2 / 2]), [0.0, R, r], atol=1e-12)
    assert np.allclose(torus_map(t, [L1, L2]), [-(R - r), 0.0, 0.0], atol=1e-12)
    assert np.allclose(torus_inverse(t, [0.0, R, r]), [L1 / 2, L2 / 2], atol=1e-12)


def test_scalar_input_is_a_value_error():
    with pytest.raises(ValueError, match="q must have last axis of length 2"):
        torus_map(TAB, 3.0)


def test_square_table_has_no_torus_inverse():
    with pytest.raises(ValueError, match="needs L1 > L2"):
        torus_inverse(Table(1.0, 1.0), [0.5, 0.0, 0.0])


def _off_torus(t, dist):
    """A point at distance ``dist`` outside the torus, radially from the tube's outer equator."""
    R, r = radii(t)
    return [R + r + dist, 0.0, 0.0]


def test_torus_tolerance_is_relative_to_r_plus_r():
    R, r = radii(TAB)
    scale = R + r
    torus_inverse(TAB, _off_torus(TAB, 0.8e-3 * scale), tol=1e-3)            # inside the tolerance
    with pytest.raises(ValueError, match="must lie on the torus"):
        torus_inverse(TAB, _off_torus(TAB, 1.2e-3 * scale), tol=1e-3)
    with pytest.raises(ValueError, match="must lie on the torus"):          # the default tolerance is tight
        torus_inverse(TAB, _off_torus(TAB, 1e-6 * scale))


def test_point_exactly_on_the_torus_passes_zero_tolerance():
    R, r = radii(TAB)
    # (R, 0, r): the top of the tube at angle 0, at distance exactly 0.0 in floating point
    assert np.array_equal(torus_inverse(TAB, [R, 0.0, r], tol=0.0), [0.0, TAB.L2 / 2])


def test_inverse_of_a_tiny_negative_angle_is_zero_not_2l():
    # np.mod(-1e-16, 2 L1) rounds to 2 L1 itself; the inverse must return 0, inside [0, 2 L1)
    q = torus_inverse(TAB, torus_map(TAB, [-1e-16, 0.0]))
    assert q[0] == 0.0
    assert np.all((q >= 0) & (q < 2 * TAB.lengths))
