"""The frozen result of a closed-loop simulation, and its CSV / NPZ form."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["CSV_COLUMNS", "Impact", "RunErrors", "SimulationResult", "validate_result"]

#: Columns of the CSV written by ``billiard-unfolding simulate`` (one row per grid point).
CSV_COLUMNS = (
    "t", "q1", "q2", "dq1", "dq2", "qinf1", "qinf2", "y1", "y2", "yinf1", "yinf2",
    "u1", "u2", "qhat1", "qhat2", "vhat1", "vhat2",
)  # fmt: skip


@dataclass(frozen=True)
class Impact:
    """One impact of the ball: time, edge name, velocity in P before and after."""

    time: float
    wall: str
    v_before: tuple[float, float]
    v_after: tuple[float, float]


class RunErrors:
    """The errors of a run, shared by :class:`SimulationResult` and the shapes' ``ShapeResult``.

    Needs the arrays ``q, y`` (in the table), ``q_inf, y_inf, dq_inf`` (unfolded), ``qhat,
    vhat`` (observer), ``impacts`` and ``method``.
    """

    @property
    def tracking_error(self) -> np.ndarray:
        """``|q - y|`` in the table at each grid point (Problem 1)."""
        return np.linalg.norm(self.q - self.y, axis=-1)

    @property
    def tracking_error_inf(self) -> np.ndarray:
        """``|q_inf - y_inf|`` in the unfolded plane."""
        return np.linalg.norm(self.q_inf - self.y_inf, axis=-1)

    @property
    def estimation_error(self) -> np.ndarray:
        """``|(q_inf - qhat, dq_inf - vhat)|`` at each grid point."""
        return np.linalg.norm(np.hstack([self.q_inf - self.qhat, self.dq_inf - self.vhat]), axis=-1)

    @property
    def resting(self) -> bool:
        """True if the ball ends in resting contact with an edge (never on a table without contact)."""
        return False

    def summary(self) -> dict:
        """Impact count and final errors, for printing."""
        return {
            "method": self.method,
            "impacts": len(self.impacts),
            "final_tracking_error": float(self.tracking_error[-1]),
            "final_tracking_error_inf": float(self.tracking_error_inf[-1]),
            "final_estimation_error": float(self.estimation_error[-1]),
            "resting_contact": self.resting,
        }


@dataclass(frozen=True)
class SimulationResult(RunErrors):
    """A closed-loop run sampled on a time grid (arrays of shape (N,) or (N, 2)).

    Attributes
    ----------
    t : grid.  q, dq : ball in P.  q_inf, dq_inf : ball unfolded.
    y, y_inf, dy_inf : reference in P and unfolded.  u : applied force in P.
    qhat, vhat : observer state (unfolded).  impacts : tuple of :class:`Impact`.
    contact : (N, 2) int, -1/+1 while the ball rests on the edge q_j = 0 / q_j = L_j.
    method : ``"hybrid"``, ``"exact"`` or a co-simulation label.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_inf: np.ndarray
    dq_inf: np.ndarray
    y: np.ndarray
    y_inf: np.ndarray
    dy_inf: np.ndarray
    u: np.ndarray
    qhat: np.ndarray
    vhat: np.ndarray
    impacts: tuple[Impact, ...] = ()
    contact: np.ndarray | None = None
    method: str = ""
    info: dict = field(default_factory=dict)
    #: set by the simulators, whose arrays are fresh: they are frozen in place, not copied
    owned: bool = field(default=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("t", "q", "dq", "q_inf", "dq_inf", "y", "y_inf", "dy_inf", "u", "qhat", "vhat"):
            value = getattr(self, name)
            if self.owned and isinstance(value, np.ndarray) and value.dtype == float:
                arr = value
            else:
                arr = np.array(value, dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    # ------------------------------------------------------------------ metrics (RunErrors)
    @property
    def resting(self) -> bool:
        """True if the ball ends in resting contact with an edge."""
        return self.contact is not None and bool(np.any(self.contact[-1] != 0))

    # ---------------------------------------------------------------------- io
    def table_columns(self) -> np.ndarray:
        """The CSV columns :data:`CSV_COLUMNS` as an (N, 17) array."""
        return np.column_stack(
            [self.t, self.q, self.dq, self.q_inf, self.y, self.y_inf, self.u, self.qhat, self.vhat]
        )

    def save(self, path: str | Path) -> Path:
        """Write to ``.csv`` (the columns :data:`CSV_COLUMNS`) or ``.npz`` (every array)."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".csv", ".npz"):
            raise ValueError(f"output path must end in .csv or .npz, got {path.name!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        if suffix == ".csv":
            np.savetxt(path, self.table_columns(), delimiter=",", header=",".join(CSV_COLUMNS),
                       comments="", fmt="%.17g")
        else:
            imp = np.array([[i.time, "RTLB".index(i.wall), *i.v_before, *i.v_after] for i in self.impacts])
            np.savez(
                path,
                **{n: getattr(self, n) for n in ("t", "q", "dq", "q_inf", "dq_inf", "y", "y_inf",
                                                 "dy_inf", "u", "qhat", "vhat")},
                impacts=imp.reshape(-1, 6),
                contact=np.zeros((len(self.t), 2)) if self.contact is None else self.contact,
                method=np.array(self.method),
            )
        return path


def validate_result(actual, expected, *, rtol: float, atol: float, names=None) -> dict[str, float]:
    """Compare two results (or column dicts) and raise ``AssertionError`` past tolerance.

    ``actual`` and ``expected`` are :class:`SimulationResult` objects or mappings from a
    column name to an array on the same grid.  Returns the max abs error per name.  This
    is the single tolerance helper that regression tests use.
    """

    def cols(r):
        if isinstance(r, SimulationResult):
            data = r.table_columns()
            return {n: data[:, i] for i, n in enumerate(CSV_COLUMNS)}
        return {k: np.asarray(v, dtype=float) for k, v in r.items()}

    a, e = cols(actual), cols(expected)
    names = list(names) if names is not None else [n for n in e if n in a]
    errs: dict[str, float] = {}
    bad = []
    for n in names:
        if a[n].shape != e[n].shape:
            raise AssertionError(f"column {n}: shape {a[n].shape} != {e[n].shape}")
        err = np.abs(a[n] - e[n])
        errs[n] = float(err.max()) if err.size else 0.0
        if np.any(err > atol + rtol * np.abs(e[n])):
            bad.append(f"{n} (max error {errs[n]:.3g})")
    if bad:
        raise AssertionError(f"beyond rtol={rtol}, atol={atol}: " + ", ".join(bad))
    return errs
