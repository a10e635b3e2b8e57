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

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from ._validate import finite_vector, positive, restitution
from .controller import Gains
from .reference import FreeBallReference, Reference
from .table import Table

__all__ = ["SCENARIOS", "Scenario", "named_scenario", "paper_example"]


@dataclass(frozen=True)
class Scenario:
    """Everything that defines a closed-loop run.

    Parameters
    ----------
    table : Table
    reference : Reference
        Admissible reference (unfolded form known).
    gains : Gains
    q0, dq0 : initial ball position (in P) and velocity (in P).
    copy0 : initial copy index of the ball in P_inf (integers; Theorem 1 uses (0, 0)).
    qhat0, vhat0 : initial observer state (unfolded).
    horizon : final time T > 0.
    points : number of output grid points (>= 2) on ``[0, T]``.
    restitution : e in (0, 1] (Remark 3).
    """

    table: Table
    reference: Reference
    gains: Gains = field(default_factory=Gains)
    q0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    dq0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    copy0: tuple[int, int] = (0, 0)
    qhat0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    vhat0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    horizon: float = 100.0
    points: int = 1001
    restitution: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.table, Table):
            raise ValueError("table must be a Table")
        if self.reference.table != self.table:
            raise ValueError("reference.table must be the scenario's table")
        set_ = object.__setattr__
        set_(self, "q0", self.table.check_in_table("initial ball position q0", finite_vector("q0", self.q0, 2)))
        set_(self, "dq0", finite_vector("initial ball velocity dq0", self.dq0, 2))
        set_(self, "qhat0", finite_vector("observer qhat0", self.qhat0, 2))
        set_(self, "vhat0", finite_vector("observer vhat0", self.vhat0, 2))
        try:
            c = tuple(self.copy0)
        except TypeError:
            raise ValueError(f"copy0 must be two integers, got {self.copy0!r}") from None
        if len(c) != 2:
            raise ValueError(f"copy0 must be two integers, got {self.copy0!r}")
        c = self.table.check_copy("copy0", c)
        set_(self, "copy0", (int(c[0]), int(c[1])))
        set_(self, "horizon", positive("horizon T", self.horizon))
        if isinstance(self.points, bool) or not float(self.points).is_integer() or self.points < 2:
            raise ValueError(f"points (output grid size) must be an integer >= 2, got {self.points!r}")
        set_(self, "points", int(self.points))
        set_(self, "restitution", restitution(self.restitution))
        if not isinstance(self.gains, Gains):
            raise ValueError("gains must be a Gains")

    @cached_property
    def t(self) -> np.ndarray:
        """The output grid ``linspace(0, T, points)`` (read-only)."""
        t = np.linspace(0.0, self.horizon, self.points)
        t.setflags(write=False)
        return t

    @cached_property
    def q0_inf(self) -> np.ndarray:
        """Initial ball position in P_inf."""
        return self.table.unfold(self.q0, self.copy0)

    @cached_property
    def dq0_inf(self) -> np.ndarray:
        """Initial ball velocity in P_inf."""
        return self.table.unfold_velocity(self.dq0, self.copy0)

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
