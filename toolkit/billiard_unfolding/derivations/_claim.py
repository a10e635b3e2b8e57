"""The result of checking one claim, and the symbolic helpers every group shares."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import sympy as sp

__all__ = ["VERDICTS", "ClaimResult", "is_zero", "on_open_interval", "reduce_cos_sin"]

VERDICTS = ("holds", "fails")


@dataclass(frozen=True)
class ClaimResult:
    """What the symbolic check of one claim of the paper found.

    Parameters
    ----------
    id : claim id, e.g. ``"lemma1_implicit"``.
    equation : where the claim is printed, e.g. ``"Lemma 1"`` or ``"(6c)"``.
    statement : the claim as printed.
    verdict : ``"holds"`` or ``"fails"`` (as printed).
    evidence : one line: what was computed and what came out (SymPy's ``**`` and ``*`` are
        shown as ``^`` and a space, for reading).
    residual : the simplified residual of the statement, computed for the formula the claim was
        given (the printed one by default; ``"0"`` when it holds).
    counterexample : for ``"fails"``, a concrete numeric case: ``point`` (the input values),
        ``printed`` (what the printed formula gives), ``expected`` (the true value) and
        ``note``.
    correction : for ``"fails"``, the corrected statement.
    correction_verified : for ``"fails"``, whether the correction was verified symbolically.

    Examples
    --------
    >>> r = ClaimResult("x", "(0)", "0 = 0", "holds", "trivial", residual="0")
    >>> r.to_dict()["verdict"]
    'holds'
    """

    id: str
    equation: str
    statement: str
    verdict: str
    evidence: str
    residual: str | None = None
    counterexample: Mapping[str, object] | None = None
    correction: str | None = None
    correction_verified: bool | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "evidence", self.evidence.replace("**", "^").replace("*", " "))
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, got {self.verdict!r}")
        if self.verdict == "fails" and (not self.correction or self.counterexample is None):
            raise ValueError(f"claim {self.id!r} fails: it needs a correction and a counterexample")

    def to_dict(self) -> dict:
        """A JSON-ready dict with every field (the counterexample as plain numbers)."""
        d = asdict(self)
        d["counterexample"] = None if self.counterexample is None else dict(self.counterexample)
        return json.loads(json.dumps(d, default=_plain))


def _plain(obj):
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, sp.Basic):
        return float(obj) if obj.is_number else str(obj)
    return str(obj)


def is_zero(expr) -> bool:
    """True when ``expr`` (a SymPy expression or Matrix) simplifies to exactly zero."""
    if isinstance(expr, sp.MatrixBase):
        return all(is_zero(e) for e in expr)
    e = sp.expand(expr)
    if e == 0:
        return True
    return sp.simplify(e) == 0


def reduce_cos_sin(expr, pairs):
    """Reduce a polynomial in cosines and sines modulo ``c**2 + s**2 - 1``.

    ``pairs`` is a sequence of ``(c, s)`` symbols; the result has every ``s**2`` replaced
    by ``1 - c**2`` (an exact identity on the circle), so it is zero iff ``expr`` vanishes
    on the product of the circles.
    """
    e = sp.expand(expr)
    for c, s in pairs:
        e = sp.expand(sp.rem(sp.Poly(e, s), sp.Poly(s**2 + c**2 - 1, s)).as_expr())
    return sp.factor(e) if e != 0 else e


def _sign_on(d, a, lo, hi) -> int:
    """Sign (+1 / -1 / 0) that the affine function ``d(a)`` has on the open interval (lo, hi)."""
    if sp.diff(d, a, 2) != 0:
        raise ValueError(f"{d} is not affine in {a}")
    ends = [sp.simplify(d.subs(a, lo)), sp.simplify(d.subs(a, hi))]
    if all(e.is_zero for e in ends):
        return 0
    if all(e.is_nonnegative for e in ends):
        return 1
    if all(e.is_nonpositive for e in ends):
        return -1
    raise ValueError(f"{d} changes sign on ({lo}, {hi})")


def _truth_on(rel, a, lo, hi) -> bool:
    d = sp.expand(rel.lhs - rel.rhs)
    s = _sign_on(d, a, lo, hi)
    table = {
        sp.LessThan: s <= 0,
        sp.StrictLessThan: s < 0,
        sp.GreaterThan: s >= 0,
        sp.StrictGreaterThan: s > 0,
    }
    return table[type(rel)]


def on_open_interval(expr, a, lo=0, hi=1):
    """Value of ``expr`` for ``a`` in the open interval ``(lo, hi)``.

    ``Mod``, ``floor``, ``Abs`` and ``Piecewise`` whose arguments are affine in ``a`` are
    replaced by the branch they take on the whole interval (proved from the values at the
    two ends, since an affine function is monotone); anything else is left alone. Raises
    ``ValueError`` when a branch changes inside the interval.

    Examples
    --------
    >>> a, L = sp.Symbol("a", real=True), sp.Symbol("L", positive=True)
    >>> on_open_interval(sp.Mod(L * a + 2 * L, 2 * L), a)
    L*a
    """
    e = expr.rewrite(sp.floor)
    while True:  # innermost floors first: an outer floor's argument may hold an inner one
        inner = [f for f in e.atoms(sp.floor) if f.args[0].has(a) and not f.args[0].has(sp.floor)]
        if not inner:
            break
        f = min(inner, key=sp.default_sort_key)
        arg = sp.expand(f.args[0])
        mid = arg.subs(a, (lo + hi) / sp.Integer(2))
        n = sp.floor(sp.expand(mid))
        if n.has(sp.floor):
            raise ValueError(f"cannot decide floor({arg}) on ({lo}, {hi})")
        if _sign_on(arg - n, a, lo, hi) < 0 or _sign_on(arg - n - 1, a, lo, hi) > 0:
            raise ValueError(f"floor({arg}) is not constant on ({lo}, {hi})")
        e = e.xreplace({f: n})
    for ab in sorted((b for b in e.atoms(sp.Abs) if b.has(a)), key=sp.default_sort_key):
        arg = sp.expand(ab.args[0])
        e = e.xreplace({ab: arg if _sign_on(arg, a, lo, hi) >= 0 else -arg})
    for pw in sorted((p for p in e.atoms(sp.Piecewise) if p.has(a)), key=sp.default_sort_key):
        for val, cond in pw.args:
            if cond is sp.true or _truth_on(cond, a, lo, hi):
                e = e.xreplace({pw: val})
                break
    return sp.expand(e)


def nonzero_assignment(expr, symbols=None, values=(1, 2, -1)) -> dict | None:
    """A small assignment of ``symbols`` (default: all free symbols) where ``expr`` is nonzero.

    Found by substitution over ``values`` (positive symbols only take positive values);
    ``None`` when ``expr`` vanishes on the whole grid.
    """
    symbols = sorted(expr.free_symbols if symbols is None else symbols, key=sp.default_sort_key)
    choices = [[v for v in values if not (s.is_positive and v <= 0)] for s in symbols]
    import itertools

    for vals in itertools.product(*choices):
        sub = dict(zip(symbols, vals, strict=True))
        val = sp.simplify(expr.subs(sub))
        if val != 0 and val.is_number:
            return sub
    return None


def residual_text(exprs) -> str:
    """``"0"`` when every expression simplifies to zero, else the nonzero ones (SymPy's text)."""
    exprs = list(exprs) if isinstance(exprs, list | tuple | sp.MatrixBase) else [exprs]
    bad = [sp.factor(sp.simplify(e)) for e in exprs if not is_zero(e)]
    if not bad:
        return "0"
    return sp.sstr(bad[0]) if len(bad) == 1 else sp.sstr(bad)


def refutation(expr, note: str, claim, name: str) -> dict:
    """The fields of a claim that holds as printed but fails for the formula it was given.

    ``expr`` is a nonzero residual; the counterexample is a point where it is nonzero (by
    substitution), the correction is the printed formula ``name``, verified by ``claim()``
    (the claim run with its defaults, the printed formulas) holding.
    """
    sub = nonzero_assignment(expr) or {}
    val = expr.subs(sub)
    return {
        "counterexample": {"point": {str(k): float(v) for k, v in sub.items()},
                           "printed": float(val) if val.is_number else str(val), "expected": 0.0,
                           "note": f"{note}: {sp.sstr(expr)} = {sp.sstr(val)} there"},
        "correction": f"the printed {name}",
        "correction_verified": default_holds(claim),
    }


_RUNNING: set = set()


def default_holds(claim) -> bool:
    """Whether ``claim()`` (its defaults: the printed forms) holds; False when asked from inside itself.

    A claim that fails for the formula it was given verifies its correction by running with its
    defaults; if those fail too (the package changed), the guard stops the recursion.
    """
    if claim in _RUNNING:
        return False
    _RUNNING.add(claim)
    try:
        return claim().verdict == "holds"
    finally:
        _RUNNING.discard(claim)


_MIDDLE_FIRST = (sp.Rational(1, 2), sp.Rational(1, 4), 1, 2)


def failed_checks(checks: Mapping[str, object], values=_MIDDLE_FIRST) -> dict:
    """``residual`` and, when a check failed, the fields a failing claim needs (no correction known).

    For claims that hold as printed and are proved by named checks, each a bool or a residual
    expression (passed when it simplifies to zero): the residual is ``"0"`` when every check
    passed, else the failed checks with their residuals; the counterexample is a point where the
    first failed residual is nonzero, found by substitution (``a = 1/2``, the middle of a copy,
    then ``1/4``, come first).
    """
    bad = {name: v for name, v in checks.items()
           if (v is False) or (not isinstance(v, bool) and not is_zero(sp.sympify(v)))}
    if not bad:
        return {"residual": "0"}
    text = "; ".join(name if isinstance(v, bool) else f"{name} = {sp.sstr(sp.simplify(v))}" for name, v in bad.items())
    counter = {"point": {}, "printed": list(bad), "expected": [], "note": "checks that failed"}
    expr = next((sp.sympify(v) for v in bad.values() if not isinstance(v, bool)), None)
    if expr is not None and (sub := nonzero_assignment(expr, values=values)) is not None:
        val = sp.simplify(expr.subs(sub))
        counter = {"point": {str(k): float(v) for k, v in sub.items()}, "printed": float(val), "expected": 0.0,
                   "note": f"{next(n for n, v in bad.items() if not isinstance(v, bool))} is {sp.sstr(val)} there"}
    return {"residual": "failed: " + text, "counterexample": counter, "correction": "(none found)",
            "correction_verified": False}
