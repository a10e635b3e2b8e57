"""SymPy checks of every claim of the paper, one module per group of claims.

Each claim is a function returning a :class:`ClaimResult` (verdict ``"holds"`` or
``"fails"`` as printed; a failing claim carries a numeric counterexample and a corrected
statement verified symbolically).  :func:`run_claims` runs them in the paper's order and
``billiard-unfolding verify`` prints the table.

Examples
--------
>>> [r.verdict for r in run_claims(only=["impact_law"])]
['holds']
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Iterable

from ._claim import VERDICTS, ClaimResult

__all__ = ["CLAIM_IDS", "EXTENSION_CLAIM_IDS", "GROUPS", "VERDICTS", "ClaimResult", "claim_functions",
           "corrected_inputs", "format_table", "print_results", "run_claims", "run_extension_claims",
           "run_shape_claims", "shape_claim_ids"]

#: group module -> claim ids it checks, in the order of the paper
GROUPS: dict[str, tuple[str, ...]] = {
    "table_maps": ("edges", "theorem1_bijection", "four_table_map", "four_to_table_map"),
    "impacts": ("impact_law", "sigma_dynamics"),
    "unfolding": ("reflection_matrices",),
    "error_dynamics": ("theorem2_error_dynamics",),
    "torus": ("torus_map", "lemma1_implicit", "lemma2_local_bijection", "prop1_global_bijection",
              "prop1_inverse", "torus_geodesic"),
    "example": ("example_data",),
}

#: every claim id, in the order of the paper
CLAIM_IDS: tuple[str, ...] = (
    "edges", "impact_law", "sigma_dynamics", "theorem1_bijection", "reflection_matrices",
    "theorem2_error_dynamics", "four_table_map", "four_to_table_map", "torus_map", "lemma1_implicit",
    "lemma2_local_bijection", "prop1_global_bijection", "prop1_inverse", "torus_geodesic", "example_data",
)


def claim_functions() -> dict[str, Callable[[], ClaimResult]]:
    """``{claim id: function}`` in the order of :data:`CLAIM_IDS`."""
    funcs = {}
    for group, ids in GROUPS.items():
        mod = importlib.import_module(f"{__name__}.{group}")
        for cid in ids:
            funcs[cid] = getattr(mod, cid)
    return {cid: funcs[cid] for cid in CLAIM_IDS}


def corrected_inputs() -> dict[str, tuple]:
    """For each claim that fails as printed: the arguments that feed it the corrected formula.

    Every claim function takes the formula(s) it checks as arguments, defaulting to the forms
    as printed (:mod:`.forms`); called with these arguments a failing claim holds, with
    evidence computed from what it was given (the tests and the errata page check this).

    Examples
    --------
    >>> from billiard_unfolding.derivations.torus import lemma1_implicit
    >>> lemma1_implicit(*corrected_inputs()["lemma1_implicit"]).verdict
    'holds'
    """
    from . import forms
    from .example import PRINTED

    return {
        "edges": (forms.edges(),),
        "reflection_matrices": (forms.A_reflection, "right"),
        "four_to_table_map": (forms.four_to_table_cases,),
        "lemma1_implicit": (forms.torus_implicit,),
        "prop1_inverse": (forms.torus_inverse,),
        "torus_geodesic": (forms.clifford_torus,),
        "example_data": (dict(PRINTED, q0=(1, 0)),),
    }


def run_claims(only: Iterable[str] | None = None, timings: dict | None = None) -> list[ClaimResult]:
    """Run the claims (all, or the ids in ``only``) and return their results in paper order.

    ``timings``, if given, receives the seconds each claim took.
    """
    funcs = claim_functions()
    ids = list(CLAIM_IDS) if only is None else list(only)
    unknown = [i for i in ids if i not in funcs]
    if unknown:
        raise ValueError(f"unknown claim id(s) {unknown}; valid ids: {', '.join(CLAIM_IDS)}")
    out = []
    for cid in CLAIM_IDS:
        if cid in ids:
            t0 = time.perf_counter()
            res = funcs[cid]()
            if timings is not None:
                timings[cid] = time.perf_counter() - t0
            if res.id != cid:
                raise RuntimeError(f"claim function {cid} returned id {res.id!r}")
            out.append(res)
    return out


#: the claims beyond the paper that ``billiard-unfolding verify`` checks beside the paper's (not in the errata)
EXTENSION_CLAIM_IDS: tuple[str, ...] = ("compensation_error_dynamics",)


def run_extension_claims(only: Iterable[str] | None = None, timings: dict | None = None) -> list[ClaimResult]:
    """Run the claims beyond the paper (:data:`EXTENSION_CLAIM_IDS`; all, or the ids in ``only``)."""
    from . import compensation

    return _run_claims(compensation.CLAIMS, EXTENSION_CLAIM_IDS, only, timings, "claim")


def _run_claims(claims, valid: tuple[str, ...], only, timings: dict | None, kind: str) -> list[ClaimResult]:
    """Run the ``claims`` whose ids are in ``only`` (all if None), in their order, timing each."""
    ids = list(valid) if only is None else list(only)
    unknown = [i for i in ids if i not in valid]
    if unknown:
        raise ValueError(f"unknown {kind} id(s) {unknown}; valid ids: {', '.join(valid)}")
    out = []
    for claim in claims:
        if claim.__name__ in ids:
            t0 = time.perf_counter()
            out.append(claim())
            if timings is not None:
                timings[claim.__name__] = time.perf_counter() - t0
    return out


def shape_claim_ids() -> tuple[str, ...]:
    """Ids of the claims of the tables beyond the rectangle (not claims of the paper)."""
    from .shapes import SHAPE_CLAIM_IDS

    return SHAPE_CLAIM_IDS


def run_shape_claims(only: Iterable[str] | None = None, timings: dict | None = None) -> list[ClaimResult]:
    """Run the claims of :mod:`.shapes` (all, or the ids in ``only``), in their order.

    They are kept apart from :data:`CLAIM_IDS` (the paper's claims, which the errata list);
    ``billiard-unfolding verify --shapes`` runs both.
    """
    from . import shapes

    return _run_claims(shapes.CLAIMS, shapes.SHAPE_CLAIM_IDS, only, timings, "shape claim")


def format_table(results: Iterable[ClaimResult], width: int | None = None) -> str:
    """The results as a plain-text table ``id | equation | verdict | evidence``."""
    results = list(results)
    rows = [("id", "equation", "verdict", "evidence")]
    for r in results:
        ev = r.evidence if r.verdict == "holds" else f"{r.evidence} -> correction: {r.correction}"
        rows.append((r.id, r.equation, r.verdict, ev))
    w = [max(len(row[i]) for row in rows) for i in range(3)]
    lines = []
    for n, row in enumerate(rows):
        text = " | ".join([*(row[i].ljust(w[i]) for i in range(3)), row[3]])
        if width is not None and len(text) > width:
            text = text[: width - 3] + "..."
        lines.append(text)
        if n == 0:
            lines.append("-+-".join(["-" * w[0], "-" * w[1], "-" * w[2], "-" * 8]))
    return "\n".join(lines)


def print_results(results: Iterable[ClaimResult]) -> None:
    """Print the table of results (used by each group module's ``__main__``)."""
    print(format_table(results))


def run_group(claims: Iterable[Callable[[], ClaimResult]]) -> list[ClaimResult]:
    """Run one group's claims, print their table and return the results (the scripts' ``main``)."""
    results = [claim() for claim in claims]
    print_results(results)
    return results
