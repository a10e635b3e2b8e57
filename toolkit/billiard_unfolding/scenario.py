"""One closed-loop scenario, and the paper's Section 5 example.

The paper's printed data are ambiguous in two places; :func:`paper_example` reads them so:

* **Gains.**  The printed list ``l11 = l12 = l = 2, 1 = l22 = 1`` (and the same for k) is
  read as ``l11 = l12 = l21 = l22 = 1``: the fragment ``l = 2, 1`` is the subscript of
  ``l_{2,1}`` lost in typesetting.  The other reading (axis 1 gains 2, axis 2 gains 1) is
  :func:`paper_example` with ``gains="axis"``.
* **Initial ball position.**  ``q(0) = (1, 2)`` lies outside ``P = [0, 3] x [0, 1]``.  It is
  read as a point of the unfolded plane, ``q_inf(0) = (1, 2)`` in the copy ``P_{0,2}``,
  which folds to ``q(0) = (1, 0)`` with the printed velocity ``(-1, 1)`` (``sigma = +1``
  there).  Theorem 1's convention (unfolding started in ``P_00``) is ``copy=(0, 0)``.

:data:`SCENARIOS` names these readings (the command line's ``--scenario``); ``"paper"`` is
the default everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from ._validate import finite_vector, positive, restitution
from .controller import COMPENSATIONS, Gains
from .reference import FreeBallReference, Reference
from .tables import Box, ReflectionTable, Table, make_shape

__all__ = ["EXAMPLES", "SCENARIOS", "Scenario", "named_scenario", "paper_example", "shape_example"]


@dataclass(frozen=True)
class Scenario:
    """Everything that defines a closed-loop run, on any table.

    Parameters
    ----------
    table : a table of :mod:`billiard_unfolding.tables` (the rectangle :class:`Table`, a
        :class:`Box` in n dimensions, a triangle).
    reference : Reference
        Admissible reference (unfolded form known) on the same table.
    gains : Gains, or what :meth:`Gains.per_axis` takes (a number, one row
        ``(l1, l2, k1, k2)`` for every axis, n rows); default all 1.
    q0, dq0 : initial ball position (in P) and velocity (in P); default 0.
    copy0 : the initial copy of the ball in the table's own label: the copy index
        ``(j1, ..., jn)`` on a box (Theorem 1 uses 0), an edge word on a triangle (``()``: P).
    qhat0, vhat0 : initial observer state (unfolded); default 0.
    horizon : final time T > 0.
    points : number of output grid points (>= 2) on ``[0, T]``.
    restitution : e in (0, 1] (Remark 3); e < 1 on boxes only (their faces have the
        contact model with resting contact).
    compensation : how the controller meets the restitution losses (boxes only): ``"none"``
        (controller (4) exactly, the default), ``"known"`` (its observer's velocity jumps by
        ``restitution`` at each impact it sees, and a feed-forward gives the lost velocity
        back) or ``"learned"`` (the same with e estimated online from ``restitution_guess``);
        :func:`~billiard_unfolding.controller_function`.
    restitution_guess : the initial guess of e in (0, 1] of ``compensation="learned"``.
    """

    table: ReflectionTable
    reference: Reference
    gains: Gains | object = None
    q0: np.ndarray | None = None
    dq0: np.ndarray | None = None
    copy0: tuple[int, ...] | None = None
    qhat0: np.ndarray | None = None
    vhat0: np.ndarray | None = None
    horizon: float = 100.0
    points: int = 1001
    restitution: float = 1.0
    compensation: str = "none"
    restitution_guess: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.table, ReflectionTable):
            raise ValueError(f"table must be a table of billiard_unfolding.tables (Table, Box, a triangle), "
                             f"got {type(self.table).__name__}")
        if not isinstance(self.reference, Reference):
            raise ValueError(f"reference must be a Reference (FreeBallReference, UnfoldedReference), "
                             f"got {type(self.reference).__name__}")
        if self.reference.table != self.table:
            raise ValueError("reference.table must be the scenario's table")
        set_ = object.__setattr__
        n = self.table.dim
        zero = np.zeros(n)

        def vec(label, value):
            return zero if value is None else finite_vector(label, value, n)

        q0 = vec("q0", self.q0)
        set_(self, "q0", self.table.check_in_table("initial ball position q0", q0))
        set_(self, "dq0", vec("initial ball velocity dq0", self.dq0))
        set_(self, "qhat0", vec("observer qhat0", self.qhat0))
        set_(self, "vhat0", vec("observer vhat0", self.vhat0))
        set_(self, "gains", Gains.per_axis(1.0 if self.gains is None else self.gains, n))
        copy0 = self.table.identity_label if self.copy0 is None else self.copy0
        if isinstance(self.table, Box):
            try:
                c = tuple(copy0)
            except TypeError:
                raise ValueError(f"copy0 must be {n} integers, got {copy0!r}") from None
            if len(c) != n:
                raise ValueError(f"copy0 must be {n} integers, got {copy0!r}")
            set_(self, "copy0", tuple(int(j) for j in self.table.check_copy("copy0", c)))
        else:
            set_(self, "copy0", self.table.check_copy("copy0", copy0))
        set_(self, "horizon", positive("horizon T", self.horizon))
        if isinstance(self.points, bool) or not float(self.points).is_integer() or self.points < 2:
            raise ValueError(f"points (output grid size) must be an integer >= 2, got {self.points!r}")
        set_(self, "points", int(self.points))
        set_(self, "restitution", restitution(self.restitution))
        if self.compensation not in COMPENSATIONS:
            raise ValueError(f"compensation must be one of {', '.join(COMPENSATIONS)}, got {self.compensation!r}")
        if self.compensation != "none" and not isinstance(self.table, Box):
            raise ValueError(f"compensation {self.compensation!r} meets restitution losses, which only boxes have; "
                             f"on {self.table!r} it must be 'none'")
        try:
            set_(self, "restitution_guess", restitution(self.restitution_guess))
        except ValueError:
            raise ValueError(f"restitution_guess must be in (0, 1], got {self.restitution_guess!r}") from None
        if self.restitution < 1.0 and not isinstance(self.table, Box):
            raise ValueError(f"restitution e = {self.restitution} < 1 needs the contact model with resting "
                             f"contact, which the boxes have (faces along the axes); on {self.table!r} an impact "
                             "is a reflection of the unfolded motion only when it is elastic: e must be 1")

    @property
    def dim(self) -> int:
        """The number of axes n."""
        return self.table.dim

    @cached_property
    def copy(self) -> tuple[np.ndarray, np.ndarray]:
        """The initial copy ``(R0, c0)`` of the ball (``q_inf(0) = R0 q0 + c0``)."""
        return self.table.copy(self.copy0)

    def y_inf(self, t) -> np.ndarray:
        """The unfolded reference on the times ``t`` (shape ``t.shape + (n,)``)."""
        return self.reference.y_inf(t)

    def decay_rate(self) -> float:
        """``-max Re(lambda)`` over the error dynamics of every axis (Theorem 2)."""
        return self.gains.decay_rate()

    @cached_property
    def t(self) -> np.ndarray:
        """The output grid ``linspace(0, T, points)`` (read-only)."""
        t = np.linspace(0.0, self.horizon, self.points)
        t.setflags(write=False)
        return t

    @cached_property
    def q0_inf(self) -> np.ndarray:
        """Initial ball position in P_inf."""
        return self.table.place(self.q0, self.copy)

    @cached_property
    def dq0_inf(self) -> np.ndarray:
        """Initial ball velocity in P_inf."""
        return self.table.place_velocity(self.dq0, self.copy)

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


def paper_example(gains: str = "ones", copy: tuple[int, int] = (0, 2), **changes) -> Scenario:
    """The Section 5 example: ``L = (3, 1)``, reference from ``(1, 0)`` with velocity ``(1, 0.2)``.

    Parameters
    ----------
    gains : ``"ones"`` (default reading, all eight gains 1) or ``"axis"``
        (``l11 = l12 = k11 = k12 = 2``, ``l21 = l22 = k21 = k22 = 1``).
    copy : initial copy of the ball; ``(0, 2)`` keeps the printed ``q_inf(0) = (1, 2)``.
    **changes : other :class:`Scenario` fields to override.

    Examples
    --------
    >>> s = paper_example()
    >>> s.q0.tolist(), s.q0_inf.tolist(), s.reference.y_inf(2.0).tolist()
    ([1.0, 0.0], [1.0, 2.0], [3.0, 0.4])
    """
    table = Table(3.0, 1.0)
    if gains == "ones":
        g = Gains((1.0, 1.0, 1.0, 1.0), (1.0, 1.0, 1.0, 1.0))
    elif gains == "axis":
        g = Gains((2.0, 2.0, 1.0, 1.0), (2.0, 2.0, 1.0, 1.0))
    else:
        raise ValueError(f"gains must be 'ones' or 'axis', got {gains!r}")
    ball_inf = np.array([1.0, 2.0])
    q0 = table.fold(ball_inf)
    copy = tuple(copy)
    # the printed velocity is the unfolded one; in P it is sigma * dq_inf of the chosen copy
    dq0 = table.unfold_velocity([-1.0, 1.0], copy)
    base = {
        "table": table,
        "reference": FreeBallReference(table, [1.0, 0.0], [1.0, 0.2]),
        "gains": g,
        "q0": q0,
        "dq0": dq0,
        "copy0": copy,
        "qhat0": np.zeros(2),
        "vhat0": np.zeros(2),
        "horizon": 100.0,
        "points": 1001,
        "restitution": 1.0,
    }
    base.update(changes)
    return Scenario(**base)


#: The named scenarios (``--scenario NAME`` on the command line): name -> one-line description.
SCENARIOS: dict[str, str] = {
    "paper": "Section 5 as read here: all gains 1, ball from q_inf(0) = (1, 2), i.e. q(0) = (1, 0) in copy P_{0,2}",
    "paper-p00": "the same data with the unfolding started in P_{0,0} (Theorem 1's convention)",
    "paper-axis-gains": "the other reading of the gains: l11 = l12 = k11 = k12 = 2, l21 = l22 = k21 = k22 = 1",
}


def named_scenario(name: str = "paper", **changes) -> Scenario:
    """The scenario called ``name`` in :data:`SCENARIOS`, with some fields changed.

    Examples
    --------
    >>> named_scenario("paper").copy0, named_scenario("paper-p00").copy0
    ((0, 2), (0, 0))
    >>> named_scenario("paper-axis-gains").gains.controller
    (2.0, 2.0, 1.0, 1.0)
    """
    if name == "paper":
        return paper_example(**changes)
    if name == "paper-p00":
        return paper_example(copy=(0, 0), **changes)
    if name == "paper-axis-gains":
        return paper_example(gains="axis", **changes)
    raise ValueError(f"scenario must be one of {', '.join(SCENARIOS)}; got {name!r}")


#: the canonical run of each table beyond the rectangle (``simulate --shape NAME`` without
#: options): (parameters, reference start, reference velocity, q0, dq0)
EXAMPLES: dict[str, tuple] = {
    "equilateral": ((1.0,), (0.3, 0.2), (0.7, 0.3), (0.5, 0.5), (-0.4, 0.9)),
    "right-isosceles": ((1.0,), (0.2, 0.1), (0.6, 0.25), (0.5, 0.3), (0.0, 0.0)),
    "30-60-90": ((1.0,), (0.4, 0.2), (0.5, 0.4), (0.2, 0.5), (1.0, -0.3)),
    "box": ((1.0, 0.7, 0.5), (0.2, 0.3, 0.1), (0.5, 0.3, 0.35), (0.6, 0.1, 0.4), (0.0, 0.2, -0.5)),
}


def shape_example(shape: str, *, reference_start=None, reference_velocity=None, **changes) -> Scenario:
    """The canonical closed-loop run on ``shape`` (``"rectangle"``: the paper's example; else a
    key of :data:`EXAMPLES`): a free-ball reference, all gains 1 (as the paper's example),
    observer at 0, T = 100 s.

    ``reference_start`` and ``reference_velocity`` change the free-ball reference; a new
    ``table`` keeps the example's reference on it.

    Examples
    --------
    >>> s = shape_example("30-60-90")
    >>> s.table, s.q0.tolist()
    (Triangle306090(1.0), [0.2, 0.5])
    """
    if shape == "rectangle":
        base = paper_example()
        y0, v = base.reference.start, base.reference.velocity
        fields = {"table": base.table, "q0": base.q0, "dq0": base.dq0, "copy0": base.copy0, "gains": base.gains}
    elif shape in EXAMPLES:
        params, y0, v, q0, dq0 = EXAMPLES[shape]
        fields = {"table": make_shape(shape, *params), "q0": q0, "dq0": dq0}
    else:
        raise ValueError(f"shape must be rectangle or one of {', '.join(EXAMPLES)}, got {shape!r}")
    fields.update(changes)
    table = fields["table"]
    y0 = y0 if reference_start is None else reference_start
    v = v if reference_velocity is None else reference_velocity
    if "reference" not in fields:
        fields["reference"] = FreeBallReference(table, y0, v)
    return Scenario(**fields)
