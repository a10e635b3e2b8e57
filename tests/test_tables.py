"""The tables and their maps: P <-> P_inf <-> P4, the copy index, the torus (5) and its inverse."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from billiard_unfolding import Table
from billiard_unfolding.reference import wall_name
from billiard_unfolding.tables import EDGES, MAX_COPY
from billiard_unfolding.torus import radii, rectangular_table, torus_implicit, torus_inverse, torus_map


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




def test_round_trip_on_p4_including_edges():
    q1 = np.array([0.0, 1.5, 3.0, 4.5, 5.999])
    q2 = np.array([0.0, 0.5, 1.0, 1.5, 1.999])
    q = np.stack(np.meshgrid(q1, q2), axis=-1)          # shape (5, 5, 2): vectorised
    back = torus_inverse(TAB, torus_map(TAB, q))
    assert back.shape == q.shape
    assert np.allclose(back, q, atol=1e-9)
    assert np.all((back >= 0) & (back < 2 * TAB.lengths))


def test_periodic_points_go_to_p4():
    # a point of P_inf and its P4 representative have the same image (the inverse returns the latter)
    q_inf = np.array([[13.7, -4.2], [-0.3, 7.9]])
    xyz = torus_map(TAB, q_inf)
    assert np.allclose(torus_inverse(TAB, xyz), TAB.to_four(q_inf), atol=1e-9)
    assert np.allclose(torus_implicit(TAB, xyz), 0.0, atol=1e-12)


def test_radii():
    R, r = radii(TAB)
    assert np.isclose(R, 3 / (2 * np.pi)) and np.isclose(r, 1 / (2 * np.pi))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: torus_map(TAB, [1.0, 2.0, 3.0]), "q must have last axis of length 2"),
        (lambda: torus_map(TAB, [np.nan, 0.0]), "q must be finite"),
        (lambda: torus_implicit(TAB, [1.0, 2.0]), "xyz must have last axis of length 3"),
        (lambda: torus_inverse(Table(1.0, 2.0), [0.5, 0.0, 0.0]), "needs L1 > L2"),
        (lambda: torus_inverse(TAB, [5.0, 0.0, 0.0]), "xyz must lie on the torus"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_table_type_checked():
    with pytest.raises(TypeError, match="table must be"):
        torus_map((3.0, 1.0), [0.0, 0.0])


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


# ------------------------------------------------------------------ boxes in n dimensions
def test_box_faces_are_named_and_ordered_axis_by_axis():
    from billiard_unfolding import Box

    b = Box(1.0, 2.0, 3.0)
    assert b.edge_names == ("x1=0", "x1=L1", "x2=0", "x2=L2", "x3=0", "x3=L3")
    assert Box(3.0, 1.0).edge_names == ("L", "R", "B", "T") == tuple(EDGES)
    assert type(Box(3.0, 1.0)) is Table and type(b) is Box and b.dim == 3 and b.point_group_order == 8
    assert b.fold_bound == 3 and b.identity_label == (0, 0, 0)
    assert repr(b) == "Box(1.0, 2.0, 3.0)" and b == Box(1, 2, 3) and hash(b) == hash(Box(1, 2, 3)) and b != Box(1, 2, 4)


def test_box_halfspaces_are_the_faces_written_here():
    """normals @ q <= offsets is 0 <= q_j <= L_j, face by face (face 2 j: q_j = 0, 2 j + 1: q_j = L_j)."""
    from billiard_unfolding import Box

    L = np.array([1.5, 0.5, 2.0, 0.25])
    b = Box(*L)
    N, h = b.normals, b.offsets
    for j in range(4):
        assert N[2 * j].tolist() == [-1.0 if k == j else 0.0 for k in range(4)] and h[2 * j] == 0.0
        assert N[2 * j + 1].tolist() == [1.0 if k == j else 0.0 for k in range(4)] and h[2 * j + 1] == L[j]
    assert np.array_equal(b.lattice_basis, np.diag(2 * L))
    assert b.vertices.shape == (16, 4) and {tuple(v) for v in b.vertices} == {
        tuple(c * L) for c in np.array(np.meshgrid(*[[0, 1]] * 4, indexing="ij")).reshape(4, -1).T}
    assert b.scale == pytest.approx(np.linalg.norm(L)) and np.array_equal(b.centroid, L / 2)
    assert b.area() == pytest.approx(np.prod(L))
    # the exact data the claims use give the same half-spaces
    Ne, he = b.exact_halfspaces()
    assert np.allclose(np.array(Ne, dtype=float), N) and np.allclose(np.array(he, dtype=float).ravel(), h)
    assert np.allclose(np.array(b.exact_lattice_basis(), dtype=float), b.lattice_basis)
    assert float(b.exact_area()) == pytest.approx(b.area())
    assert sorted(map(tuple, np.array([np.array(v, dtype=float).ravel() for v in b.exact_vertices()]))) == sorted(
        map(tuple, b.vertices))


def test_box_copies_place_and_fold_back_in_every_dimension(rng):
    from billiard_unfolding import Box

    b = Box(1.0, 0.7, 0.5)
    for _ in range(50):
        j = rng.integers(-5, 6, 3)
        q = b.sample(rng, 1)[0]
        R, c = b.copy(j)
        x = b.unfold(q, j)
        assert np.allclose(R @ q + c, x) and np.allclose(b.place(q, (R, c)), x)
        assert np.array_equal(np.diag(R), np.where(j % 2 == 1, -1.0, 1.0)) and np.allclose(b.fold(x), q)
        assert b.copy_index(x).tolist() == j.tolist()
        cc, s = b.copy_transform(j)
        assert np.allclose(cc + s * q, x)
    with pytest.raises(ValueError, match="must be 3 integers"):
        b.copy((0, 0))
    with pytest.raises(ValueError, match="a boolean is not a number"):
        b.check_copy("copy0", (True, 0, 0))
    with pytest.raises(ValueError, match="must be integers"):
        b.check_copy("copy0", (0.5, 0, 0))
    with pytest.raises(ValueError, match=r"must lie in \[-4503598, 4503598\]"):
        b.check_copy("copy0", (MAX_COPY + 1, 0, 0))
    assert b.check_copy("copy0", (MAX_COPY, 0, -MAX_COPY)).tolist() == [MAX_COPY, 0, -MAX_COPY]
    with pytest.raises(ValueError, match="box side L2"):
        Box(1.0, -1.0, 1.0)
    with pytest.raises(ValueError, match="at least one side"):
        Box()


def test_box_fold_is_the_reflection_groups_fold(rng):
    """The box's triangle wave equals the generic fold of a reflection table (lattice cell, then reflections)."""
    from billiard_unfolding import Box
    from billiard_unfolding.tables import ReflectionTable

    b = Box(1.0, 0.7, 0.5)
    x = rng.uniform(-6, 6, (400, 3))
    x[:20] = np.round(x[:20] / b.lengths) * b.lengths  # points on the lattice lines k L_j
    q, R, c = b.fold_with_copy(x)
    qg, Rg, cg = ReflectionTable.fold_with_copy(b, x)
    assert np.allclose(q, qg, atol=1e-12) and np.all(b.contains(q, 1e-12))
    assert np.allclose(np.einsum("kij,kj->ki", R, q) + c, x, atol=1e-12)
    inside = np.all(np.abs(x / b.lengths - np.round(x / b.lengths)) > 1e-9, axis=1)
    assert np.allclose(R[inside], Rg[inside]) and np.allclose(c[inside], cg[inside], atol=1e-12)
    # its copy is the one of sigma (+1 on closed even copies, so a point on a face q_j = L_j is in the even one)
    assert np.array_equal(np.diagonal(R, axis1=1, axis2=2), b.sigma(x))
    q1, R1, c1 = b.fold_with_copy(x[0])  # one point
    assert np.allclose(q1, q[0]) and np.allclose(R1, R[0]) and np.allclose(c1, c[0])
    with pytest.raises(ValueError, match="last axis 3"):
        b.fold_with_copy([[1.0, 2.0]])
    with pytest.raises(ValueError, match="finite"):
        b.fold_with_copy([[1.0, np.nan, 0.0]])


def test_box_data_are_read_only_and_exact_where_given():
    import sympy as sp
    from billiard_unfolding import Box

    b = Box(1.5, 2.0, 1.0)
    for arr in (b.lengths, b.normals, b.offsets, b.lattice_basis):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 0.0
    params = b.exact_params()
    assert params[1] == 2 and isinstance(params[1], sp.Integer) and isinstance(params[0], sp.Float)
    one = Box(2.0)
    assert one.dim == 1 and one.edge_names == ("x1=0", "x1=L1") and one.fold([5.0]).tolist() == [1.0]


# ------------------------------------------------------------ the torus of any table
@pytest.mark.parametrize("name", ["equilateral", "right-isosceles", "30-60-90", "box3"])
def test_torus_of_any_table_is_lattice_periodic_and_one_to_one_on_the_cell(name, rng):
    from billiard_unfolding import Box, make_shape

    table = Box(1.0, 0.7, 0.5) if name == "box3" else make_shape(name, 1.3)
    B = table.lattice_basis
    x = rng.uniform(-5, 5, (200, table.dim))
    k = rng.integers(-3, 4, (200, table.dim))
    assert np.allclose(torus_map(table, x), torus_map(table, x + k @ B.T), atol=1e-12)
    cell = rng.random((300, table.dim)) @ B.T
    X = torus_map(table, cell)
    assert X.shape == (300, 3 if table.dim == 2 else 2 * table.dim)
    d_img = np.linalg.norm(X[:, None] - X[None], axis=-1)
    d_src = np.linalg.norm(cell[:, None] - cell[None], axis=-1)
    off = ~np.eye(len(cell), dtype=bool)
    assert np.all(d_img[off] > 0.01 * np.minimum(d_src[off], 1e-3))
    assert torus_map(table, cell[0]).shape == X.shape[1:]  # one point
    if table.dim == 2:  # the rectangle Table(2 |b1|, |b2|) of the map (5)
        rect = rectangular_table(table)
        assert pytest.approx((2 * np.linalg.norm(B[:, 0]), np.linalg.norm(B[:, 1]))) == (rect.L1, rect.L2)
        s = np.linalg.solve(B, cell.T).T
        assert np.allclose(X, torus_map(rect, 2.0 * s * rect.lengths))
    else:  # circle j of radius |b_j| / (2 pi), at the angle 2 pi s_j
        s = np.linalg.solve(B, cell.T).T
        pairs = X.reshape(len(X), table.dim, 2)
        assert np.allclose(np.linalg.norm(pairs, axis=-1), np.linalg.norm(B, axis=0) / (2 * np.pi))
        assert np.allclose(np.mod(np.arctan2(pairs[..., 1], pairs[..., 0]) / (2 * np.pi), 1.0), np.mod(s, 1.0),
                           atol=1e-12)
        with pytest.raises(ValueError, match="in the plane"):
            rectangular_table(table)
    with pytest.raises(ValueError, match=f"last axis {table.dim}"):
        torus_map(table, np.zeros(table.dim + 1))
    with pytest.raises(TypeError, match="table must be a table"):
        torus_map("triangle", [0.1, 0.2])


@pytest.mark.parametrize("copy", [(0, 0), (3, -2), (MAX_COPY, -MAX_COPY), (1,), ()])
def test_a_tuple_of_ints_is_the_copy_index_it_spells(copy):
    """The copy index of a Scenario (a tuple of Python ints) is taken as it is: the general check's."""
    t = Table(2.0, 1.5)
    j = t.check_copy("copy", copy)
    assert j.dtype == np.int64 and j.tolist() == list(copy)
    np.testing.assert_array_equal(j, t.check_copy("copy", list(copy)))


@pytest.mark.parametrize("copy", [(True, 0), (0, MAX_COPY + 1), (-MAX_COPY - 1,), (0.5, 0)])
def test_a_tuple_that_is_no_copy_index_is_refused(copy):
    with pytest.raises(ValueError, match="copy index"):
        Table(2.0, 1.5).check_copy("copy", copy)


def test_fold_is_the_triangle_wave_of_numpys_mod_to_the_bit():
    """fold computes mod(q_inf, 2L) as fmod moved up by the period where negative: numpy's mod."""
    from billiard_unfolding import Box

    rng = np.random.default_rng(7)
    for table in (Table(2.0, 1.5), Table(3.0, 1.0), Box(0.7), Box(1.0, 0.3, 2.5)):
        L = table.lengths
        n = table.dim
        q = np.concatenate([rng.normal(size=(200, n)) * 10 ** rng.uniform(-3, 6, (200, 1)),
                            np.outer(rng.integers(-9, 9, 40), L),  # exact multiples of L (faces, 2L: zeros)
                            np.full((1, n), -0.0), np.full((1, n), -1e-300), np.full((1, n), 1e17),
                            np.outer(rng.integers(-9, 9, 20), 2 * L) * (1 - 2e-16)])
        want = L - np.abs(np.mod(q, 2.0 * L) - L)
        for arr in (q, np.asfortranarray(q), q[::3]):
            got = table.fold(arr)
            np.testing.assert_array_equal(got, L - np.abs(np.mod(arr, 2.0 * L) - L))
            assert np.all((got >= 0) & (got <= L))
        np.testing.assert_array_equal(table.fold(q[0]), want[0])


def test_one_copy_is_its_row_of_a_batch_of_copies():
    """copy_transform of one copy index (computed entry by entry) is that copy's row of a batch."""
    from billiard_unfolding import Box

    rng = np.random.default_rng(3)
    for table in (Table(2.0, 1.5), Box(0.7), Box(1.0, 0.3, 2.5)):
        batch = rng.integers(-MAX_COPY, MAX_COPY + 1, (50, table.dim))
        c, s = table.copy_transform(batch)
        for k, j in enumerate(batch):
            for one in (tuple(int(i) for i in j), j, list(j)):
                cj, sj = table.copy_transform(one)
                assert cj.dtype == sj.dtype == np.float64
                np.testing.assert_array_equal(cj, c[k])
                np.testing.assert_array_equal(sj, s[k])
