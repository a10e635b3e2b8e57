"""The frozen result of a closed-loop simulation on any table, and its CSV / NPZ form.

CSV columns of a run in n dimensions (:func:`csv_columns`): ``t``, then ``q1..qn``,
``dq1..dqn`` (ball in P), ``qinf1..qinfn`` (unfolded), ``y1..yn`` (reference in P),
``yinf1..yinfn``, ``u1..un`` (force in P), ``qhat1..qhatn``, ``vhat1..vhatn`` (observer,
unfolded); for n = 2 they are :data:`CSV_COLUMNS`.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["CSV_COLUMNS", "Impact", "SimulationResult", "Summary", "csv_columns", "validate_result"]

_BLOCKS = ("q", "dq", "qinf", "y", "yinf", "u", "qhat", "vhat")
_FLOAT = np.dtype(float)


def csv_columns(n: int) -> tuple[str, ...]:
    """The CSV header of a run in n dimensions (n = 2: :data:`CSV_COLUMNS`)."""
    return ("t", *(f"{b}{j + 1}" for b in _BLOCKS for j in range(n)))


#: Columns of the CSV written by ``billiard-unfolding simulate`` on the rectangle (one row per grid point).
CSV_COLUMNS = csv_columns(2)


@dataclass(frozen=True)
class Impact:
    """One impact of the ball: time, edge name (the table's ``edge_names``), velocity in P before and after."""

    time: float
    edge: str
    v_before: tuple[float, ...]
    v_after: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", float(self.time))
        object.__setattr__(self, "v_before", tuple(float(v) for v in self.v_before))
        object.__setattr__(self, "v_after", tuple(float(v) for v in self.v_after))


def impact_tuple(times, edges, v_before, v_after) -> tuple[Impact, ...]:
    """:class:`Impact` s from arrays: times (m,), edge names (m,), velocities in P (m, n).

    The solvers' path: the arrays hold floats already, so each field is set as it is
    (the conversions of :meth:`Impact.__post_init__` would cost more than locating the impact).
    The garbage collector is paused meanwhile: the records hold no cycles, and the collections
    they would trigger (one every few hundred new objects, and now and then one over every
    object of the process) cost more than building them.
    """
    new = object.__new__
    out = []
    append = out.append
    times = np.asarray(times, dtype=float).reshape(-1)
    if times.size == 0:
        return ()
    v_before = np.asarray(v_before, dtype=float).reshape(times.size, -1)
    v_after = np.asarray(v_after, dtype=float).reshape(times.size, -1)
    paused = gc.isenabled()
    gc.disable()  # many small objects at once: no collection passes over them while they are made
    try:
        # (the velocities' tuples zipped from their columns)
        for t, e, b, a in zip(times.tolist(), np.asarray(edges).tolist(), zip(*v_before.T.tolist(), strict=True),
                              zip(*v_after.T.tolist(), strict=True), strict=True):
            m = new(Impact)
            d = m.__dict__
            d["time"], d["edge"], d["v_before"], d["v_after"] = t, e, b, a
            append(m)
    finally:
        if paused:
            gc.enable()
    return tuple(out)


class Summary(dict):
    """The summary of a run: a dict of its figures that prints as an aligned table."""

    def __repr__(self) -> str:
        width = max(len(k) for k in self)
        rows = []
        for k, v in self.items():
            text = f"{v:.3e}" if isinstance(v, float) and k != "tolerance" else f"{v:g}" if isinstance(v, float) else v
            rows.append(f"{k.ljust(width)}  {text}")
        return "\n".join(rows)

    __str__ = __repr__


@dataclass(frozen=True)
class SimulationResult:
    """A closed-loop run sampled on a time grid (arrays of shape (N,) or (N, n)).

    Attributes
    ----------
    t : grid.  q, dq : ball in P.  q_inf, dq_inf : ball unfolded.
    y, y_inf, dy_inf : reference in P and unfolded.  u : applied force in P.
    qhat, vhat : observer state (unfolded).  impacts : tuple of :class:`Impact`.
    contact : (N, n) int, -1/+1 while the ball rests on the face q_j = 0 / q_j = L_j (a box), or None.
    R, c : (N, n, n), (N, n): the copy of the ball at each grid point (``q_inf = R q + c``), or None.
    table : the table of the run, or None.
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
    R: np.ndarray | None = None
    c: np.ndarray | None = None
    #: the table of the run (its edge names, for the NPZ and the plots), or None
    table: object = field(default=None, repr=False, compare=False)
    #: set by the simulators, whose arrays are fresh: they are frozen in place, not copied
    owned: bool = field(default=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fields, owned = self.__dict__, self.owned  # (set in place: the class is frozen)
        for name in ("t", "q", "dq", "q_inf", "dq_inf", "y", "y_inf", "dy_inf", "u", "qhat", "vhat", "R", "c"):
            value = fields[name]
            if value is None and name in ("R", "c"):
                continue
            if owned and isinstance(value, np.ndarray) and value.dtype == _FLOAT:
                value.setflags(write=False)
                continue
            arr = np.array(value, dtype=float)
            arr.setflags(write=False)
            fields[name] = arr

    @property
    def dim(self) -> int:
        """The number of axes n."""
        return self.q.shape[1]

    @property
    def resting(self) -> bool:
        """True if the ball ends in resting contact with an edge."""
        return self.contact is not None and bool(np.any(self.contact[-1] != 0))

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

    def summary(self, tolerance: float = 1e-3) -> Summary:
        """Impact count, final errors and whether the run converged (final ``|q - y| < tolerance``).

        A mapping (the keys below) that prints as a table.  On a table with restitution
        e < 1 (``info["restitution"]``) the loop cannot converge (Remark 3: every impact of the
        ball takes ``1 - e`` of its normal speed, which the reference keeps); the summary says so.
        """
        final = float(self.tracking_error[-1])
        e = float(self.info.get("restitution", 1.0))
        out = Summary(
            method=self.method,
            impacts=len(self.impacts),
            final_tracking_error=final,
            final_tracking_error_inf=float(self.tracking_error_inf[-1]),
            final_estimation_error=float(self.estimation_error[-1]),
            resting_contact=self.resting,
            converged=bool(final < tolerance),
            tolerance=float(tolerance),
        )
        comp = self.info.get("compensation", "none")
        if comp != "none":
            out["compensation"] = comp
            out["restitution_estimate"] = float(np.asarray(self.info["restitution_estimate"])[-1])
        if e < 1.0 and comp == "none":
            out["why_not"] = (f"restitution e = {e:g} < 1: every impact takes {1 - e:.3g} of the ball's normal "
                              "speed and the reference keeps it, so the error cannot vanish (Remark 3)")
        elif e < 1.0:
            out["why_not"] = (f"restitution e = {e:g} < 1: the compensation gives back the speed each impact takes "
                              "over a short time, so a small error follows every impact")
        return out

    # ---------------------------------------------------------------------- io
    def table_columns(self) -> np.ndarray:
        """The CSV columns :func:`csv_columns` as an (N, 1 + 8 n) array."""
        return np.column_stack(
            [self.t, self.q, self.dq, self.q_inf, self.y, self.y_inf, self.u, self.qhat, self.vhat]
        )

    def save(self, path: str | Path) -> Path:
        """Write to ``.csv`` (the columns :func:`csv_columns`) or ``.npz`` (every array).

        In the NPZ, ``impacts`` has one row ``(time, edge index, v_before, v_after)`` per
        impact (the edge index in the table's face order; ``impact_edges`` holds the names).
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".csv", ".npz"):
            raise ValueError(f"output path must end in .csv or .npz, got {path.name!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        if suffix == ".csv":
            np.savetxt(path, self.table_columns(), delimiter=",", header=",".join(csv_columns(self.dim)),
                       comments="", fmt="%.17g")
        else:
            names = tuple(self.table.edge_names) if self.table is not None else ()
            imp = np.array([[i.time, names.index(i.edge) if i.edge in names else -1, *i.v_before, *i.v_after]
                            for i in self.impacts])
            extra = {} if self.R is None else {"R": self.R, "c": self.c}
            np.savez(
                path,
                **{n: getattr(self, n) for n in ("t", "q", "dq", "q_inf", "dq_inf", "y", "y_inf",
                                                 "dy_inf", "u", "qhat", "vhat")},
                **extra,
                impacts=imp.reshape(-1, 2 + 2 * self.dim),
                impact_edges=np.array([i.edge for i in self.impacts], dtype=str),
                contact=np.zeros((len(self.t), self.dim)) if self.contact is None else self.contact,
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
            return {n: data[:, i] for i, n in enumerate(csv_columns(r.dim))}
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
