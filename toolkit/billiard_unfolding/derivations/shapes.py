"""Claims for the tables beyond the rectangle, in the form of the paper's claims.

For each new table (the equilateral, the right isosceles and the 30-60-90 triangle, with a
symbolic side ``a > 0``, and the box with symbolic sides ``L1, L2, L3 > 0``):

* ``<p>_group``: the edge reflections generate the stated point group and lattice;
* ``<p>_cell_tiling``: the copies of one lattice cell cover it without overlap;
* ``<p>_fold_unfold``: ``fold(unfold(q, g)) = q`` (and the copy found is g);
* ``<p>_error_dynamics``: the error dynamics of Theorem 2 are unchanged for orthogonal R;
* ``<p>_torus``: the torus map is periodic with the lattice and one-to-one on the cell.

Everything the tables' numeric code uses (normals, offsets, lattice basis) comes from
the same exact data (:meth:`ReflectionTable.exact_halfspaces` and friends), so the claims
check the numbers the solvers use.  These are not claims of the paper: they run with
``billiard-unfolding verify --shapes`` and do not enter the errata.

Run ``python derivations/shapes.py`` to print the verdicts.
"""

from __future__ import annotations

import itertools
from functools import cache

import numpy as np
import sympy as sp

from ..controller import controller_function
from ..tables import Box, EquilateralTriangle, ReflectionTable, RightIsoscelesTriangle, Triangle306090
from ._casadi import sympy_call
from ._claim import ClaimResult, is_zero, reduce_cos_sin
from .error_dynamics import error_matrix

__all__ = ["CLAIMS", "SHAPE_CLAIM_IDS", "TABLES"]

_a = sp.Symbol("a", positive=True)
_Ls = sp.symbols("L1:4", positive=True)

#: claim prefix -> (numeric table, symbolic parameters, name in the statements)
TABLES: dict[str, tuple[ReflectionTable, tuple, str]] = {
    "equilateral": (EquilateralTriangle(1.0), (_a,), "equilateral triangle of side a"),
    "right_isosceles": (RightIsoscelesTriangle(1.0), (_a,), "isosceles right triangle with legs a"),
    "triangle_30_60_90": (Triangle306090(1.0), (_a,), "30-60-90 triangle with short leg a"),
    "box3": (Box(1.0, 0.5, 0.25), _Ls, "box [0, L1] x [0, L2] x [0, L3]"),
}
#: exact numbers substituted for the parameters where only a sign is decided (every
#: quantity compared is homogeneous of degree 1 in a, so its sign does not depend on a > 0)
_SIGN_VALUES = {"equilateral": (1,), "right_isosceles": (1,), "triangle_30_60_90": (1,),
                "box3": (1, sp.Rational(1, 2), sp.Rational(1, 4))}
_KINDS = ("group", "cell_tiling", "fold_unfold", "error_dynamics", "torus")
SHAPE_CLAIM_IDS: tuple[str, ...] = tuple(f"{p}_{k}" for p in TABLES for k in _KINDS)


# --------------------------------------------------------------- exact helpers
@cache
def _exact(prefix: str):
    """Exact reflections ``(S_i, t_i)``, lattice basis B, vertices and area (symbolic params)."""
    table, params, _ = TABLES[prefix]
    N, h = table.exact_halfspaces(params)
    refl = []
    for i in range(N.rows):
        n = N[i, :].T
        refl.append((sp.simplify(sp.eye(table.dim) - 2 * n * n.T), sp.simplify(2 * h[i] * n)))
    return {"N": N, "h": h, "refl": refl, "B": table.exact_lattice_basis(params),
            "V": table.exact_vertices(params), "area": sp.simplify(table.exact_area(params))}


def _compose(g, f):
    return (g[0] * f[0], sp.expand(g[0] * f[1] + g[1]))


def _word_map(prefix, word):
    E = _exact(prefix)
    dim = TABLES[prefix][0].dim
    g = (sp.eye(dim), sp.zeros(dim, 1))
    for i in word:
        g = _compose(g, E["refl"][i])
    return g


def _words_to(table: ReflectionTable, want, max_len: int = 12):
    """Shortest edge words whose copies (numeric) are the targets ``want`` ((R, c) pairs)."""
    found = {}
    frontier = [((), table.identity())]
    seen = {table._key(frontier[0][1])}
    for _ in range(max_len):
        new = []
        for w, g in frontier:
            for k, (R, c) in enumerate(want):
                if k not in found and np.allclose(g[0], R, atol=1e-9) and np.allclose(g[1], c, atol=1e-9):
                    found[k] = w
            for i in range(len(table.edge_names)):
                h = table.compose(g, table.reflection(i))
                key = table._key(h)
                if key not in seen:
                    seen.add(key)
                    new.append(((*w, i), h))
        if len(found) == len(want):
            break
        frontier = new
    return [found.get(k) for k in range(len(want))]


def _point_group(prefix, limit: int = 48) -> list:
    """Closure of the exact linear parts of the reflections (stops past ``limit`` elements)."""
    E = _exact(prefix)
    dim = TABLES[prefix][0].dim
    G = [sp.eye(dim)]
    frontier = list(G)
    while frontier and len(G) <= limit:
        new = []
        for M in frontier:
            for S, _ in E["refl"]:
                P = sp.simplify(M * S)
                if all(not is_zero(P - Q) for Q in G):
                    G.append(P)
                    new.append(P)
        frontier = new
    return G


def _subs_sign(prefix):
    return dict(zip(TABLES[prefix][1], _SIGN_VALUES[prefix], strict=True))


def _result(cid, equation, statement, checks: dict, evidence, counter=None):
    """The claim's result from its named checks: residual ``"0"`` or the checks that failed."""
    bad = [name for name, ok in checks.items() if not ok]
    if not bad:
        return ClaimResult(cid, equation, statement, "holds", evidence, residual="0")
    return ClaimResult(cid, equation, statement, "fails", evidence, residual="failed: " + "; ".join(bad),
                       counterexample={"point": {}, "printed": bad, "expected": [], "note": "checks that failed",
                                       **(counter or {})},
                       correction="(none found)", correction_verified=False)


# --------------------------------------------------------------------- claims
def _group(prefix: str) -> ClaimResult:
    table, _, label = TABLES[prefix]
    E = _exact(prefix)
    dim = table.dim
    # point group: closure of the exact linear parts
    G = _point_group(prefix)
    orth = all(is_zero(M.T * M - sp.eye(dim)) for M in G)
    order_ok = len(G) == table.point_group_order
    # the Coxeter condition: (s_i s_j)^m = 1 with pi/m the angle between edges i and j
    N = E["N"]
    cox = []
    for i, j in itertools.combinations(range(N.rows), 2):
        cosang = sp.nsimplify(sp.simplify(-(N[i, :] * N[j, :].T)[0]))
        if abs(cosang) == 1:  # parallel faces of a box: no vertex
            continue
        m = sp.nsimplify(sp.pi / sp.acos(cosang))
        cox.append((i, j, m))
    cox_ok = all(m.is_integer and is_zero((E["refl"][i][0] * E["refl"][j][0]) ** int(m) - sp.eye(dim))
                 for i, j, m in cox)
    # lattice: each basis vector is the translation of a word, exactly; covolume = |G0| area
    B = E["B"]
    want = [(np.eye(dim), table.lattice_basis[:, k]) for k in range(dim)]
    words = _words_to(table, want)
    trans_ok = all(w is not None for w in words)
    if trans_ok:
        for k, w in enumerate(words):
            R, c = _word_map(prefix, w)
            trans_ok &= is_zero(R - sp.eye(dim)) and is_zero(c - B[:, k])
    covol = sp.simplify(sp.Abs(B.det()) - len(G) * E["area"])
    ok = {"orthogonal": orth, "group order": order_ok, "Coxeter relations": cox_ok,
          "lattice translations": trans_ok, "covolume": covol == 0}
    return _result(
        f"{prefix}_group", "tables beyond the rectangle",
        f"the edge reflections of the {label} generate a point group of order {table.point_group_order} "
        f"and the lattice with basis {sp.sstr(B.T.tolist())} (rows)",
        ok,
        f"closure of the exact linear parts: {len(G)} orthogonal matrices; angles pi/m with m = "
        f"{sorted({int(m) for *_, m in cox})}, (S_i S_j)^m = I exactly; words {words} give the translations "
        f"b_k exactly; |det B| - |G0| area(P) = {covol}: so the b_k generate the whole lattice "
        "(its covolume is |W : Lambda| area(P) = |G0| area(P), the cell holding one tile per coset)",
    )


def _cell_copies_exact(prefix):
    """Exact copies, one per point-group element, with centroid in the cell."""
    table = TABLES[prefix][0]
    numeric = table.cell_copies()
    words = _words_to(table, numeric)
    return [(_word_map(prefix, w), w) for w in words], numeric


def _cell_tiling(prefix: str) -> ClaimResult:
    table, _, label = TABLES[prefix]
    E = _exact(prefix)
    B, dim = E["B"], table.dim
    copies, numeric = _cell_copies_exact(prefix)
    cen = sum(E["V"], sp.zeros(dim, 1)) / len(E["V"])
    Binv = B.inv()
    coords = [sp.simplify(Binv * (g[0] * cen + g[1])) for g, _ in copies]
    sub = _subs_sign(prefix)
    # centroids in the cell [0, 1)^n and pairwise inequivalent mod the lattice
    in_cell = all(all(0 <= sp.nsimplify(x.subs(sub)) < 1 for x in s) for s in coords)
    distinct = all(not all(sp.simplify(x - y).subs(sub).is_integer for x, y in zip(s, t, strict=True))
                   for s, t in itertools.combinations(coords, 2))
    area_ok = sp.simplify(len(copies) * E["area"] - sp.Abs(B.det())) == 0
    # numeric: every random point of the cell lies in exactly one copy (mod the lattice)
    rng = np.random.default_rng(13)
    pts = rng.random((1500, dim)) @ table.lattice_basis.T
    shifts = np.array(list(itertools.product((-1, 0, 1), repeat=dim))) @ table.lattice_basis.T
    count = np.zeros(len(pts), dtype=int)
    for R, c in numeric:
        for s in shifts:
            local = (pts - s - c) @ R  # g^-1 (x - s), rows
            count += table.contains(local, -1e-12).astype(int)
    boundary = np.zeros(len(pts), dtype=bool)
    for R, c in numeric:
        for s in shifts:
            d = table.signed_distance((pts - s - c) @ R)
            boundary |= np.all(d >= -1e-9, axis=1) & np.any(np.abs(d) < 1e-9, axis=1)
    once = bool(np.all(count[~boundary] == 1))
    ok = {"centroids in the cell": in_cell, "copies distinct": distinct, "area": area_ok,
          "each point once": once}
    return _result(
        f"{prefix}_cell_tiling", "tables beyond the rectangle",
        f"the {len(copies)} copies of the {label} in one lattice cell cover it without overlap",
        ok,
        f"{len(copies)} copies (one per point-group element, words {[w for _, w in copies]}), centroids in the "
        f"cell and pairwise inequivalent mod the lattice (exact): distinct tiles, so disjoint interiors; total "
        f"area = |det B| exactly, so they cover the cell; {int(np.sum(~boundary))} random points of the cell: "
        f"each in exactly one copy mod the lattice: {once}",
        counter={"points_not_covered_once": int(np.sum(count[~boundary] != 1))},
    )


def _fold_symbolic(prefix, point, tile_vertices):
    """The fold loop in exact arithmetic: returns (point, word) or raises if a mirror cuts the tile."""
    E = _exact(prefix)
    sub = _subs_sign(prefix)
    p, V, word = point, tile_vertices, []
    for _ in range(64):
        moved = False
        for i in range(E["N"].rows):
            n, h = E["N"][i, :].T, E["h"][i]
            vals = [sp.expand(((n.T * v)[0] - h).subs(sub)) for v in V]
            if all(v <= 0 for v in vals):
                continue
            if not all(v >= 0 for v in vals):
                raise ValueError(f"the mirror of edge {i} cuts the tile")
            S, t = E["refl"][i]
            p = sp.expand(S * p + t)
            V = [sp.expand(S * v + t) for v in V]
            word.append(i)
            moved = True
            break
        if not moved:
            return p, word
    raise ValueError("fold did not terminate")  # pragma: no cover


def _fold_unfold(prefix: str) -> ClaimResult:
    table, params, label = TABLES[prefix]
    E = _exact(prefix)
    dim = table.dim
    u = sp.symbols(f"u0:{len(E['V'])}", positive=True)
    if dim == 2:  # interior point: barycentric weights u0, u1, u2 > 0 with sum 1
        q = sum((u[k] * E["V"][k] for k in range(3)), sp.zeros(2, 1)) / sum(u[:3])
    else:
        w = sp.symbols("w1:4", positive=True)  # w_j in (0, 1)
        q = sp.Matrix([w[j] * params[j] for j in range(dim)])
    max_len = 4 if dim == 2 else 3
    m = E["N"].rows
    words = [w for k in range(max_len + 1) for w in itertools.product(range(m), repeat=k)
             if all(w[i] != w[i + 1] for i in range(len(w) - 1))]
    seen, checked, bad, steps = set(), 0, [], []
    for w in words:
        g = _word_map(prefix, w)
        key = sp.srepr(g)
        if key in seen:
            continue
        seen.add(key)
        x = sp.expand(g[0] * q + g[1])
        tile = [sp.expand(g[0] * v + g[1]) for v in E["V"]]
        p, back = _fold_symbolic(prefix, x, tile)
        g2 = _word_map(prefix, tuple(back))  # p = s_ik ... s_i1 g q = q, so g = s_i1 ... s_ik
        checked += 1
        steps.append(len(back))
        if not (is_zero(p - q) and is_zero(g2[0] - g[0]) and is_zero(g2[1] - g[1])
                and len(back) <= len(w)):
            bad.append(w)
    # the package's numeric fold at random points, against unfold with random words
    rng = np.random.default_rng(7)
    dev = 0.0
    for _ in range(200):
        word = rng.integers(0, m, rng.integers(0, 15))
        qn = table.sample(rng, 1)[0] * 0.98 + 0.02 * table.centroid
        gn = table.copy_of_word(word)
        qf, R, c = table.fold_with_copy(table.place(qn, gn))
        dev = max(dev, float(np.max(np.abs(qf - qn))), float(np.max(np.abs(R - gn[0]))),
                  float(np.max(np.abs(c - gn[1]))))
    # the bound: reflections the fold needs from the cell (random points and the corners)
    corners = np.array(list(itertools.product((0.0, 1.0 - 1e-12), repeat=dim)))
    pts = np.vstack([rng.random((20000, dim)), corners]) @ table.lattice_basis.T
    cell_steps = int(table.fold_steps(pts).max())
    ok = {"exact fold": not bad, "numeric fold_with_copy": dev < 1e-9, "fold bound": cell_steps == table.fold_bound}
    return _result(
        f"{prefix}_fold_unfold", "tables beyond the rectangle",
        f"for the {label}: fold(unfold(q, g)) = q for every q in P and copy g, and the fold returns g; "
        f"from the lattice cell it needs at most {table.fold_bound} reflections",
        ok,
        f"exact fold of g(q), q a symbolic interior point, for all {checked} copies of words of length <= "
        f"{max_len}: each edge's half-plane decided on the whole tile (no mirror cuts a tile), result q and g "
        f"exactly ({len(bad)} mismatches; reflections needed {min(steps)}..{max(steps)}, never more than the "
        "word length); "
        f"numeric fold_with_copy vs unfold at 200 random (q, word): max deviation {dev:.1e}; most reflections "
        f"from 20000 random points and the corners of the cell: {cell_steps} (each reflection about a "
        "violated edge removes exactly one "
        "separating mirror, so the loop ends)",
        counter={"mismatched_words": [list(w) for w in bad]},
    )


def _error_dynamics(prefix: str) -> ClaimResult:
    table, _, label = TABLES[prefix]
    dim = table.dim
    l1, l2, k1, k2 = sp.symbols("l1 l2 k1 k2", positive=True)
    A_rect = error_matrix()
    rect_syms = sorted(A_rect.free_symbols, key=lambda s: s.name)
    A_rect = A_rect.subs({s: {"l1": l1, "l2": l2, "k1": k1, "k2": k2}[s.name] for s in rect_syms})

    def check(R):
        n = R.shape[0]
        q, dq, qh, vh, y, dy, ddy = (sp.Matrix(sp.symbols(f"{s}1:{n + 1}", real=True))
                                     for s in ("q", "dq", "qh", "vh", "y", "dy", "ddy"))
        # the law (4) of the package's controller for a copy (R, c) (the Function the reflection model calls)
        out = sympy_call(controller_function(n, "R"), q_inf=q, R=R, y_inf=y, dy_inf=dy, ddy_inf=ddy, qhat=qh,
                         vhat=vh, gains=sp.Matrix([l1, l2] * n + [k1, k2] * n))
        ddq = R * out["u"]                            # ddq_inf = R u
        f = {"q": dq, "dq": ddq, "qh": out["dqhat"], "vh": out["dvhat"], "y": dy, "dy": ddy}
        res = []
        for j in range(n):
            e = [q[j] - y[j], dq[j] - dy[j], q[j] - qh[j], dq[j] - vh[j]]
            de = [f["q"][j] - f["y"][j], f["dq"][j] - ddy[j], f["q"][j] - f["qh"][j],
                  f["dq"][j] - f["vh"][j]]
            res.append(sp.Matrix(de) - A_rect * sp.Matrix(e))
        return res

    exact_G = _point_group(prefix)
    group_ok = all(is_zero(sp.Matrix.vstack(*[sp.simplify(r) for r in check(R)])) for R in exact_G)
    # any orthogonal R: a rotation or a reflection by a symbolic angle (c^2 + s^2 = 1)
    c, s = sp.symbols("c s", real=True)
    generic_ok = True
    if dim == 2:
        for R in (sp.Matrix([[c, -s], [s, c]]), sp.Matrix([[c, s], [s, -c]])):
            generic_ok &= all(reduce_cos_sin(e, [(c, s)]) == 0 for r in check(R) for e in r)
    ok = {"point group": group_ok, "any orthogonal R": generic_ok}
    return _result(
        f"{prefix}_error_dynamics", "Theorem 2, extended to the table",
        f"on the {label}, with ddq_inf = R u and u = R^T a (a the law (4) per unfolded axis), the errors of "
        "each unfolded axis obey the error system of Theorem 2 for every copy",
        ok,
        f"for all {len(exact_G)} R of the point group (exact)"
        f"{' and a rotation/reflection by any angle' if dim == 2 else ''}: (q-y, dq-dy, q-qh, dq-vh)' - A e "
        "= 0 identically per axis, A the rectangle's error matrix "
        "(claim theorem2_error_dynamics), because R R^T = I",
    )


def _torus(prefix: str) -> ClaimResult:
    from ..torus import rectangular_table, torus_inverse, torus_map

    table, params, label = TABLES[prefix]
    E = _exact(prefix)
    B, dim = E["B"], table.dim
    x = sp.Matrix(sp.symbols(f"x1:{dim + 1}", real=True))
    s = B.inv() * x
    th = [2 * sp.pi * s[j] for j in range(dim)]
    if dim == 2:
        b1, b2 = (sp.sqrt(sp.simplify(B[:, k].dot(B[:, k]))) for k in range(2))
        R, r = b1 / sp.pi, b2 / (2 * sp.pi)
        X = sp.Matrix([(R + r * sp.cos(th[1])) * sp.cos(th[0]), (R + r * sp.cos(th[1])) * sp.sin(th[0]),
                       r * sp.sin(th[1])])
        radii_ok = bool(sp.simplify(R - r).subs(_subs_sign(prefix)) > 0)
    else:
        rad = [sp.sqrt(sp.simplify(B[:, k].dot(B[:, k]))) / (2 * sp.pi) for k in range(dim)]
        X = sp.Matrix([f for j in range(dim) for f in (rad[j] * sp.cos(th[j]), rad[j] * sp.sin(th[j]))])
        radii_ok = True
    det_ok = sp.simplify(B.det()) != 0
    # numeric: the package's map is this X, and is inverted on the cell
    f = sp.lambdify([*x, *params], X, "numpy")
    rng = np.random.default_rng(5)
    cell = rng.random((300, dim)) @ table.lattice_basis.T
    vals = [float(v) for v in _num_params(table)]
    Xs = np.array([np.array(f(*p, *vals), dtype=float).ravel() for p in cell])
    dev = float(np.max(np.abs(Xs - torus_map(table, cell))))
    # the package's map is periodic with the lattice (X is, by its construction from B^-1 q)
    per_dev = max(float(np.max(np.abs(torus_map(table, cell + table.lattice_basis[:, k])
                                      - torus_map(table, cell)))) for k in range(dim))
    if dim == 2:
        rect = rectangular_table(table)
        s_back = torus_inverse(rect, Xs) / (2 * rect.lengths)
    else:
        rad_n = np.linalg.norm(table.lattice_basis, axis=0) / (2 * np.pi)
        s_back = np.mod(np.arctan2(Xs[:, 1::2] / rad_n, Xs[:, 0::2] / rad_n) / (2 * np.pi), 1.0)
    inv_dev = float(np.max(np.abs(s_back @ table.lattice_basis.T - cell)))
    ok = {"periodic": per_dev < 1e-9, "det B != 0": det_ok, "R > r": radii_ok, "package map = X": dev < 1e-12,
          "inverse": inv_dev < 1e-9}
    where = "R^3 by (5) after s = B^-1 q, R = |b1|/pi > r = |b2|/(2 pi)" if dim == 2 else \
        f"R^{2 * dim} as a product of circles of radii |b_j|/(2 pi), angles 2 pi B^-1 q"
    return _result(
        f"{prefix}_torus", "(5), Prop. 1, extended to the table",
        f"the torus map of the {label} (into {where}) is periodic with the lattice and one-to-one on the cell "
        "B [0, 1)^n",
        ok,
        f"X(q) = angles 2 pi B^-1 q, so X(q + b_k) = X(q); the package's map at q + b_k minus at q: "
        f"{per_dev:.1e} (300 random points, each b_k); det B = {sp.simplify(B.det())}"
        f"{' != 0, so q -> B^-1 q' if det_ok else ' = 0: q -> B^-1 q is not'} "
        f"is a bijection of the cell onto [0, 1)^n, on which the angle map is one-to-one"
        f"{' (Prop. 1, R > r)' if dim == 2 else ''}; the package's map equals X (max deviation {dev:.1e}) and "
        f"its inverse returns 300 random points of the cell (max error {inv_dev:.1e})",
    )


def _num_params(table):
    return table.exact_params()


def _make(prefix: str, kind: str):
    fn = {"group": _group, "cell_tiling": _cell_tiling, "fold_unfold": _fold_unfold,
          "error_dynamics": _error_dynamics, "torus": _torus}[kind]

    def claim() -> ClaimResult:
        return fn(prefix)

    claim.__name__ = claim.__qualname__ = f"{prefix}_{kind}"
    claim.__doc__ = f"Claim ``{prefix}_{kind}`` (see the module docstring)."
    return claim


CLAIMS = tuple(_make(p, k) for p in TABLES for k in _KINDS)
globals().update({c.__name__: c for c in CLAIMS})
__all__ += [c.__name__ for c in CLAIMS]


if __name__ == "__main__":  # pragma: no cover
    from . import print_results

    print_results([c() for c in CLAIMS])
