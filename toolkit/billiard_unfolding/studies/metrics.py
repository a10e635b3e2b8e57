"""Per-scenario metrics of a closed-loop run (one row of a sweep table)."""

from __future__ import annotations

import math

import numpy as np

from ..result import SimulationResult

__all__ = ["METRIC_COLUMNS", "TAIL", "TOLERANCE", "compare_summary", "convergence_by_group", "convergence_time",
           "metrics", "swept_columns", "tail_error"]

#: Tracking error in P below which a run counts as converged.
TOLERANCE = 1e-3

#: Length of the end of a run over which the settled tracking error is measured.
TAIL = 10.0

#: The metric columns of a sweep table, in order (``tail_*``: |q - y| over the last TAIL of the run).
METRIC_COLUMNS = ("converged", "t_conv", "final_error", "peak_u", "impacts", "tail_median", "tail_p95")


def convergence_time(t, error, tol: float = TOLERANCE) -> float:
    """First grid time after which ``error`` stays below ``tol`` to the end (NaN if it does not end below).

    Examples
    --------
    >>> convergence_time([0, 1, 2, 3], [1.0, 1e-4, 1e-2, 1e-5], tol=1e-3)
    3.0
    >>> convergence_time([0, 1, 2], [1.0, 1e-4, 1e-2], tol=1e-3)
    nan
    """
    t = np.asarray(t, dtype=float)
    err = np.asarray(error, dtype=float)
    above = ~(err < tol)  # NaN counts as above
    if above[-1]:
        return math.nan
    idx = np.nonzero(above)[0]
    return float(t[0] if idx.size == 0 else t[idx[-1] + 1])


def tail_error(t, error, tail: float = TAIL) -> tuple[float, float]:
    """Median and 95th percentile of ``error`` over the last ``tail`` of the grid ``t`` (NaN counts as NaN).

    Examples
    --------
    >>> tail_error([0, 1, 2, 3, 4], [9.0, 9.0, 1.0, 2.0, 3.0], tail=2.0)
    (2.0, 2.9)
    """
    t = np.asarray(t, dtype=float)
    err = np.asarray(error, dtype=float)
    last = err[t >= t[-1] - tail - 1e-9 * max(1.0, abs(t[-1]))]
    if np.isnan(last).any():
        return math.nan, math.nan
    return float(np.median(last)), float(np.quantile(last, 0.95))


def metrics(result: SimulationResult, tol: float = TOLERANCE, impacts: int | None = None) -> dict:
    """Converged or not, time to reach ``|q - y| < tol`` in P and stay, final error, peak ``|u|``, impacts.

    ``peak_u`` is ``max_t max_j |u_j(t)|`` (the bound a saturation acts on);
    ``impacts`` defaults to ``len(result.impacts)``; ``tail_median``, ``tail_p95`` the
    settled error, :func:`tail_error` of ``|q - y|``.

    Examples
    --------
    >>> from billiard_unfolding import paper_example, simulate_exact
    >>> m = metrics(simulate_exact(paper_example(horizon=60.0, points=601)), impacts=0)
    >>> m["converged"], 20 < m["t_conv"] < 40, m["final_error"] < 1e-6
    (True, True, True)
    """
    err = result.tracking_error
    tc = convergence_time(result.t, err, tol)
    return {
        "converged": bool(not math.isnan(tc)),
        "t_conv": tc,
        "final_error": float(err[-1]),
        "peak_u": float(np.max(np.abs(result.u))),
        "impacts": int(len(result.impacts) if impacts is None else impacts),
        **dict(zip(("tail_median", "tail_p95"), tail_error(result.t, err), strict=True)),
    }


def compare_summary(table, by: str = "controller"):
    """Per value of ``by``: runs, success rate, median / 95th-percentile convergence time, peak ``|u|``.

    Convergence-time percentiles are over all runs, a run that does not converge counting
    as never (``inf``): a percentile is finite only if at least that share of runs converged.
    ``table`` is a sweep table (:class:`pandas.DataFrame`); returns a DataFrame.
    """
    import pandas as pd

    rows = []
    for key, g in table.groupby(by, sort=False):
        tc = np.where(g["converged"].to_numpy(bool), g["t_conv"].to_numpy(float), np.inf)
        rows.append({
            by: key,
            "runs": len(g),
            "success_rate": float(np.mean(g["converged"].to_numpy(bool))),
            "t_conv_median": float(np.quantile(tc, 0.5, method="inverted_cdf")),
            "t_conv_p95": float(np.quantile(tc, 0.95, method="inverted_cdf")),
            "peak_u_median": float(np.median(g["peak_u"].to_numpy(float))),
            "peak_u_max": float(np.max(g["peak_u"].to_numpy(float))),
            "final_error_median": float(np.median(g["final_error"].to_numpy(float))),
        })
    return pd.DataFrame(rows)


#: Columns of a sweep table that are bookkeeping or results, never swept parameters.
_NOT_PARAMETERS = {"sid", "sample", "noise_seed", "method", "error", *METRIC_COLUMNS}


def swept_columns(table, exclude: tuple[str, ...] = ()) -> list[str]:
    """The parameter columns that the grid of a sweep varies (not those drawn at random).

    Every grid point sees the same random draws, so a column drawn at random is constant
    over the rows of one ``sample``; a grid parameter takes several values there.

    Examples
    --------
    >>> import pandas as pd
    >>> t = pd.DataFrame({"sample": [0, 1, 0, 1], "q1": [0.5, 2.0, 0.5, 2.0], "e": [1, 1, 0.9, 0.9],
    ...                   "h": [0.0, 0.0, 0.0, 0.0], "converged": [True, True, False, False]})
    >>> swept_columns(t), swept_columns(t, exclude=("e",))
    (['e'], [])
    """
    cols = [c for c in table.columns if c not in _NOT_PARAMETERS and c not in exclude]
    if "sample" not in table.columns:
        return [c for c in cols if table[c].nunique() > 1]
    varying = table.groupby("sample")[cols].nunique().max()
    return [c for c in cols if varying[c] > 1]


def convergence_by_group(table, column: str):
    """Success rate and medians against ``column``, one group per value of the other swept parameters.

    Pooling runs that differ in another swept parameter mixes, e.g., runs with ``e < 1``
    (which never reach the tolerance, Remark 3) with runs with ``e = 1``.  Returns a
    DataFrame with the other swept columns, ``column``, ``runs``, ``success_rate``,
    ``t_conv_median`` (of the converged runs, NaN if none) and ``final_error_median``.

    Examples
    --------
    >>> import pandas as pd
    >>> t = pd.DataFrame({"sample": [0, 1] * 4, "e": [1, 1, 1, 1, 0.9, 0.9, 0.9, 0.9],
    ...                   "h": [0, 0, 0.1, 0.1] * 2, "converged": [True] * 3 + [False] * 5,
    ...                   "t_conv": [20, 22, 25] + [float("nan")] * 5, "final_error": [1e-6] * 3 + [0.1] * 5})
    >>> g = convergence_by_group(t, "h")
    >>> g[["e", "h", "runs", "success_rate", "t_conv_median"]].values.tolist()
    [[0.9, 0.0, 2.0, 0.0, nan], [0.9, 0.1, 2.0, 0.0, nan], [1.0, 0.0, 2.0, 1.0, 21.0], [1.0, 0.1, 2.0, 0.5, 25.0]]
    """
    import pandas as pd

    others = swept_columns(table, exclude=(column,))
    rows = []
    for key, g in table.groupby([*others, column], sort=True):
        key = key if isinstance(key, tuple) else (key,)
        ok = g["converged"].to_numpy(bool)
        tc = g["t_conv"].to_numpy(float)[ok]
        rows.append({**dict(zip([*others, column], key, strict=True)), "runs": len(g),
                     "success_rate": float(np.mean(ok)),
                     "t_conv_median": float(np.median(tc)) if tc.size else math.nan,
                     "final_error_median": float(np.median(g["final_error"].to_numpy(float)))})
    return pd.DataFrame(rows, columns=[*others, column, "runs", "success_rate", "t_conv_median",
                                       "final_error_median"])
