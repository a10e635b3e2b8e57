"""Sweep specifications in TOML: a grid and/or a seeded random sample of scenarios.

A spec has four tables, all optional::

    [sweep]                 # how to run
    seed = 7                # seeds the random sample and the measurement noise
    samples = 4             # random draws per grid point (default 1)
    batch_size = 20         # scenarios per Dask task
    tolerance = 1e-3        # tracking error in P that counts as converged

    [base]                  # the scenario every point starts from (default: the paper's example)
    horizon = 60.0
    sampling_period = 0.05  # 0 = continuous time

    [grid]                  # lists of values; the sweep is their Cartesian product
    restitution = [1.0, 0.9, 0.8]

    [random]                # [low, high] uniform ranges, drawn per sample
    ball = [[0.0, 3.0], [0.0, 1.0], [-1.0, 1.0], [-1.0, 1.0]]

Parameters (scalars; the names are the columns of the result table): ``L1 L2``
(table), ``q1 q2 dq1 dq2`` (ball in P), ``copy1 copy2`` (its copy of P_inf), ``y1 y2 dy1
dy2`` (free-ball reference), ``l11 l12 l21 l22 k11 k12 k21 k22`` (gains), ``qh1 qh2 vh1
vh2`` (observer start), ``e`` (restitution), ``noise_std`` (position samples), ``saturation``
(``|u_j|`` bound, ``inf`` = none), ``h`` (sampling period, 0 = continuous time),
``controller`` (``unfolding``, ``naive``, ``mirror``), ``observer`` (its discretisation,
``discrete`` or ``hold``), ``horizon``, ``points`` (output grid of continuous-time runs),
``compensation`` (of the restitution losses: ``none``, ``known``, ``learned``; in continuous
time on boxes, run by the hybrid model, and with ``h > 0`` by the sampled unfolding
controller) and ``restitution_guess`` (the initial guess of e of ``learned``).

Any table: ``shape`` (``rectangle``, the default, or ``equilateral``, ``right-isosceles``,
``30-60-90``, ``box``); a triangle's side a is ``L1``.  A box in n > 2 dimensions has the
per-axis parameters of every axis j <= n (``L{j} q{j} dq{j} copy{j} y{j} dy{j} l{j}1 l{j}2
k{j}1 k{j}2 qh{j} vh{j}``), the vector alias ``size`` giving ``L1 ... Ln`` (its length
is n); an axis j > 2 left out starts at the centre at rest, with the reference from
``L_j / 4`` at velocity 0.3 and all gains 1.  The sampled-data controllers (``h > 0``) run
on the rectangle only.
Vector aliases: ``table``, ``ball``, ``position``, ``velocity``, ``copy``, ``reference``,
``observer_gains``, ``controller_gains``, ``gains``, ``observer_state``; scalar aliases
``restitution`` (= ``e``) and ``sampling_period`` (= ``h``).  In ``[random]`` a vector
alias takes one ``[low, high]`` (or a fixed number) per component.

Scenario ``sid`` enumerates grid points (outer, in the order written) times samples
(inner).  Sample ``r`` takes its random parameters and its noise seed from row ``r`` of
one stream of ``numpy.random.default_rng(seed)`` (a row per sample, a column per random
parameter in name order plus one for the noise seed), whatever the grid point: every grid
value (every controller of a comparison) sees the same random initial states and the
same noise, and the table depends only on the spec, not on batching or on the workers.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._limits import check_memory
from ..controller import Gains
from ..reference import FreeBallReference
from ..scenario import Scenario, paper_example
from ..tables import SHAPES, Box, Table, make_shape
from .controllers import CONTROLLERS, OBSERVERS

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["PARAMETERS", "SweepSpec", "build_scenario", "check_scenarios", "load_spec", "method_for"]

_VECTORS = {
    "table": ("L1", "L2"),
    "ball": ("q1", "q2", "dq1", "dq2"),
    "position": ("q1", "q2"),
    "velocity": ("dq1", "dq2"),
    "copy": ("copy1", "copy2"),
    "reference": ("y1", "y2", "dy1", "dy2"),
    "observer_gains": ("l11", "l12", "l21", "l22"),
    "controller_gains": ("k11", "k12", "k21", "k22"),
    "gains": ("l11", "l12", "l21", "l22", "k11", "k12", "k21", "k22"),
    "observer_state": ("qh1", "qh2", "vh1", "vh2"),
}
_SCALAR_ALIASES = {"restitution": "e", "sampling_period": "h"}
_INTS = ("copy1", "copy2", "points")
_STRINGS = ("controller", "observer", "shape", "compensation")
#: per-axis parameters of axis j (j = 1, 2 are in PARAMETERS; a box's axes j > 2 follow the pattern)
_AXIS_KEYS = ("L{}", "q{}", "dq{}", "copy{}", "y{}", "dy{}", "l{}1", "l{}2", "k{}1", "k{}2", "qh{}", "vh{}")
_MAX_AXES = 9


def _axis_key(key: str) -> tuple[str, int] | None:
    """``("q{}", 3)`` for ``"q3"``: a per-axis parameter of an axis 3..9 of a box, else None."""
    for pat in _AXIS_KEYS:
        head, tail = pat.split("{}")
        if key.startswith(head) and key.endswith(tail):
            mid = key[len(head):len(key) - len(tail)] if tail else key[len(head):]
            if mid.isdigit() and 3 <= int(mid) <= _MAX_AXES:
                return pat, int(mid)
    return None


def _is_int(key: str) -> bool:
    return key in _INTS or (_axis_key(key) or ("", 0))[0] == "copy{}"


def _defaults() -> dict:
    p = paper_example()
    d = {"L1": p.table.L1, "L2": p.table.L2}
    d.update(zip(("q1", "q2", "dq1", "dq2"), [*p.q0.tolist(), *p.dq0.tolist()], strict=True))
    d.update(copy1=p.copy0[0], copy2=p.copy0[1])
    d.update(zip(("y1", "y2", "dy1", "dy2"),
                 [*p.reference.start.tolist(), *p.reference.velocity.tolist()], strict=True))
    d.update(zip(_VECTORS["gains"], p.gains.vector().tolist(), strict=True))
    d.update(qh1=0.0, qh2=0.0, vh1=0.0, vh2=0.0, e=1.0, noise_std=0.0, saturation=math.inf, h=0.0,
             controller="unfolding", observer="discrete", horizon=p.horizon, points=p.points, shape="rectangle",
             compensation="none", restitution_guess=1.0)
    return d


#: Every scenario parameter with its default (the paper's Section 5 example, continuous time).
PARAMETERS: dict = _defaults()


def _expand(section: str, key: str, value, random: bool = False) -> dict:
    """``{parameter: value}`` for one entry of a spec table (aliases expanded)."""
    if key in _SCALAR_ALIASES:
        key = _SCALAR_ALIASES[key]
    if key == "size":
        if not isinstance(value, list) or not 1 <= len(value) <= _MAX_AXES:
            raise ValueError(f"[{section}] size must be a list of 1 to {_MAX_AXES} side lengths (L1 ... Ln), "
                             f"got {value!r}")
        return {f"L{j + 1}": v for j, v in enumerate(value)}
    if _axis_key(key) is not None:
        return {key: value}
    if key in _VECTORS:
        names = _VECTORS[key]
        if not isinstance(value, list) or len(value) != len(names):
            raise ValueError(f"[{section}] {key} must be a list of {len(names)} entries ({' '.join(names)}), "
                             f"got {value!r}")
        return dict(zip(names, value, strict=True))
    if key not in PARAMETERS:
        raise ValueError(f"[{section}] unknown parameter {key!r}; valid: "
                         f"{', '.join([*PARAMETERS, *_VECTORS, *_SCALAR_ALIASES])}")
    return {key: value}


def _check_range(section: str, name: str, r) -> tuple[float, float] | float:
    if isinstance(r, (int, float)) and not isinstance(r, bool):
        return float(r)
    if (not isinstance(r, list) or len(r) != 2 or not all(isinstance(x, (int, float)) for x in r)
            or not r[0] <= r[1]):
        raise ValueError(f"[{section}] {name} must be a range [low, high] with low <= high, got {r!r}")
    return float(r[0]), float(r[1])


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep specification (see the module docstring for the format).

    Examples
    --------
    >>> s = SweepSpec.from_dict({"sweep": {"seed": 1, "samples": 2},
    ...                          "grid": {"restitution": [1.0, 0.9]},
    ...                          "random": {"q1": [0.5, 2.5]}})
    >>> rows = s.scenarios()
    >>> len(rows), [r["e"] for r in rows], rows[0]["q1"] == rows[2]["q1"]
    (4, [1.0, 1.0, 0.9, 0.9], True)
    """

    seed: int = 0
    samples: int = 1
    batch_size: int = 20
    tolerance: float = 1e-3
    base: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    name: str = "sweep"

    def __post_init__(self):
        check_name("the sweep's name", self.name)
        n = _count(self.grid, self.samples)
        check_memory(f"[sweep] samples = {self.samples} x {n // self.samples} grid point(s) = {n} scenarios", n,
                     "scenario", "every scenario is built in memory before the first runs: split the sweep")

    # ------------------------------------------------------------------ parsing
    @classmethod
    def from_dict(cls, data: dict, name: str = "sweep") -> SweepSpec:
        """Build from the TOML tables ``sweep``, ``base``, ``grid``, ``random``."""
        unknown = set(data) - {"sweep", "base", "grid", "random"}
        if unknown:
            raise ValueError(f"unknown spec table(s) {sorted(unknown)}; valid: sweep, base, grid, random")
        sw = dict(data.get("sweep", {}))
        bad = set(sw) - {"seed", "samples", "batch_size", "tolerance", "name"}
        if bad:
            raise ValueError(f"[sweep] unknown key(s) {sorted(bad)}; valid: seed, samples, batch_size, "
                             "tolerance, name")
        seed = sw.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"[sweep] seed must be an integer >= 0, got {seed!r}")
        for key in ("samples", "batch_size"):
            v = sw.get(key, 1 if key == "samples" else 20)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"[sweep] {key} must be an integer >= 1, got {v!r}")
        tol = sw.get("tolerance", 1e-3)
        if not isinstance(tol, (int, float)) or not 0 < tol < math.inf:
            raise ValueError(f"[sweep] tolerance must be a number > 0, got {tol!r}")
        base: dict = {}
        for k, v in data.get("base", {}).items():
            base.update(_expand("base", k, v))
        grid: dict = {}
        for k, vals in data.get("grid", {}).items():
            if not isinstance(vals, list) or not vals:
                raise ValueError(f"[grid] {k} must be a non-empty list of values, got {vals!r}")
            expanded = [_expand("grid", k, v) for v in vals]
            grid[tuple(expanded[0])] = [tuple(e.values()) for e in expanded]
        random: dict = {}
        for k, v in data.get("random", {}).items():
            for col, r in _expand("random", k, v).items():
                if col in _STRINGS or _is_int(col):
                    raise ValueError(f"[random] {col} cannot be drawn at random; put it in [grid]")
                random[col] = _check_range("random", col, r)
        if "name" in sw:
            name = check_name("[sweep] name", sw["name"])
        else:
            name = check_name("the spec's name (its file name without .toml)", name)
        return cls(seed=seed, samples=sw.get("samples", 1), batch_size=sw.get("batch_size", 20),
                   tolerance=float(tol), base=base, grid=grid, random=random, name=name)

    # --------------------------------------------------------------- scenarios
    def to_dict(self) -> dict:
        """A JSON-able canonical form (what the digest is taken of)."""
        return {"seed": self.seed, "samples": self.samples, "batch_size": self.batch_size,
                "tolerance": self.tolerance, "base": self.base,
                "grid": [[list(k), [list(v) for v in vals]] for k, vals in self.grid.items()],
                "random": self.random}

    def digest(self) -> str:
        """SHA-256 of :meth:`to_dict` (a resumed sweep must have the same digest)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True, default=str).encode()).hexdigest()

    def scenarios(self) -> list[dict]:
        """Every scenario as a flat dict of parameters, plus ``sid``, ``sample``, ``noise_seed``."""
        base = dict(PARAMETERS)
        base.update(self.base)
        base = _normalise(base)
        keys = list(self.grid)
        points = []
        for point in (itertools.product(*(self.grid[k] for k in keys)) if keys else [()]):
            values: dict = {}
            for k, vals in zip(keys, point, strict=True):
                values.update(zip(k, vals, strict=True))
            points.append(_normalise(values))
        names = sorted(self.random)
        # one stream, row r = sample r: row r depends only on (seed, r), not on `samples`
        raw = np.random.default_rng(self.seed).integers(0, 2**63 - 1, size=(self.samples, len(names) + 1))
        unit = raw[:, :-1] / float(2**63)
        draws = []
        for r in range(self.samples):
            d = {}
            for i, name in enumerate(names):
                rr = self.random[name]
                d[name] = rr if isinstance(rr, float) else float(rr[0] + (rr[1] - rr[0]) * unit[r, i])
            d["noise_seed"] = int(raw[r, -1])
            draws.append(d)
        rows = []
        for values in points:
            for r, d in enumerate(draws):
                row = {**base, **values, **d, "sid": len(rows), "sample": r}
                if row["shape"] != "rectangle":  # the table's own example for what the spec leaves out
                    given = set(self.base) | set(values) | set(d)
                    sides = [int(k[1:]) for k in given if k.startswith("L") and k[1:].isdigit()]
                    defaults = _shape_defaults(row["shape"], max(sides) if row["shape"] == "box" and sides else None)
                    row.update({k: v for k, v in defaults.items() if k not in given})
                rows.append(row)
        return rows

    def batches(self) -> list[list[dict]]:
        """:meth:`scenarios` cut into consecutive batches of ``batch_size``."""
        rows = self.scenarios()
        return [rows[i:i + self.batch_size] for i in range(0, len(rows), self.batch_size)]


def _shape_defaults(shape: str, dim: int | None = None) -> dict:
    """The per-axis parameters of the canonical run of ``shape`` (:func:`~billiard_unfolding.shape_example`),
    for its first ``dim`` axes (a box whose sides the spec gives)."""
    from ..scenario import EXAMPLES, shape_example

    if shape not in EXAMPLES:
        return {}
    sc = shape_example(shape)
    params = EXAMPLES[shape][0]
    dim = sc.dim if dim is None else min(dim, sc.dim)
    out = {f"L{j + 1}": float(v) for j, v in enumerate(params[:dim]) if shape == "box" or j == 0}
    for j in range(dim):
        l1, l2, k1, k2 = sc.gains.axis(j)
        out.update({f"q{j + 1}": float(sc.q0[j]), f"dq{j + 1}": float(sc.dq0[j]), f"copy{j + 1}": 0,
                    f"y{j + 1}": float(sc.reference.start[j]), f"dy{j + 1}": float(sc.reference.velocity[j]),
                    f"l{j + 1}1": l1, f"l{j + 1}2": l2, f"k{j + 1}1": k1, f"k{j + 1}2": k2,
                    f"qh{j + 1}": 0.0, f"vh{j + 1}": 0.0})
    return out


def _count(grid: dict, samples: int) -> int:
    return math.prod(len(v) for v in grid.values()) * samples


def check_name(what: str, name) -> str:
    """``name`` if it is one path component: not empty, no separator, not dots only, no NUL.

    A sweep's name becomes a folder (``out/sweeps/<name>``), so it must not point anywhere else.
    """
    if not isinstance(name, str):
        raise ValueError(f"{what} must be a string (one folder name), got {name!r}")
    bad = [c for c in ("/", "\\", "\0") if c in name]
    if not name or bad or set(name) == {"."} or name != name.strip() or Path(name).is_absolute():
        raise ValueError(f"{what} must be one folder name: not empty, no '/' or '\\', not '.' or '..' "
                         f"(dots only), no surrounding spaces; got {name!r}")
    return name


def _normalise(row: dict) -> dict:
    """Types of the parameters in ``row`` (ints, strings, floats), checked in place."""
    for k, v in row.items():
        if _is_int(k):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not float(v).is_integer():
                raise ValueError(f"{k} must be an integer, got {v!r}")
            row[k] = int(v)
        elif k in _STRINGS:
            if not isinstance(v, str):
                raise ValueError(f"{k} must be a string, got {v!r}")
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{k} must be a number, got {v!r}")
            row[k] = float(v)
    return row


def method_for(row: dict) -> str:
    """``"exact"``, ``"hybrid"`` or ``"sampled"`` for a scenario row; raises on combinations not simulated.

    Closed form where it applies (unfolding controller, e = 1, no noise, no saturation,
    continuous time), the CasADi hybrid model for e < 1 in continuous time, the sampled
    simulation whenever ``h > 0``.
    """
    if row["controller"] not in CONTROLLERS:
        raise ValueError(f"controller must be one of {sorted(CONTROLLERS)}, got {row['controller']!r}")
    if row["observer"] not in OBSERVERS:
        raise ValueError(f"observer must be one of {OBSERVERS}, got {row['observer']!r}")
    if not row["h"] >= 0.0:
        raise ValueError(f"sampling period h must be >= 0 (0 = continuous time), got {row['h']!r}")
    if not row["noise_std"] >= 0.0:
        raise ValueError(f"noise_std must be >= 0, got {row['noise_std']!r}")
    if not row["saturation"] > 0.0:
        raise ValueError(f"saturation must be > 0 (inf = none), got {row['saturation']!r}")
    if row["horizon"] > 0.0 and row["h"] > row["horizon"]:
        raise ValueError(f"sampling period h = {row['h']!r} must not exceed the horizon T = {row['horizon']!r} "
                         "(h in [0, T]; 0 = continuous time)")
    if row["h"] > 0.0:
        if row.get("compensation", "none") != "none" and row["controller"] != "unfolding":
            raise ValueError(f"compensation {row['compensation']!r} is the unfolding controller's; "
                             f"controller {row['controller']!r} has none")
        if row.get("shape", "rectangle") != "rectangle":
            raise ValueError(f"the sampled-data controllers (h > 0) run on the rectangle only; shape "
                             f"{row['shape']!r} runs in continuous time (h = 0)")
        return "sampled"
    if row.get("compensation", "none") != "none":
        if row["controller"] != "unfolding":
            raise ValueError(f"compensation {row['compensation']!r} is the unfolding controller's; "
                             f"controller {row['controller']!r} has none")
        if row["noise_std"] > 0.0 or math.isfinite(row["saturation"]):
            raise ValueError("measurement noise and saturation need a sampling period h > 0 "
                             "(the continuous-time models have neither)")
        return "hybrid"
    if row["controller"] != "unfolding":
        raise ValueError(f"controller {row['controller']!r} runs sampled only: set a sampling period h > 0")
    if row["noise_std"] > 0.0 or math.isfinite(row["saturation"]):
        raise ValueError("measurement noise and saturation need a sampling period h > 0 "
                         "(the continuous-time models have neither)")
    return "exact" if row["e"] == 1.0 else "hybrid"


def build_scenario(row: dict) -> Scenario:
    """The validated :class:`~billiard_unfolding.Scenario` of a row (errors name the parameter)."""
    shape = row.get("shape", "rectangle")
    if shape != "rectangle":
        return _build_table_scenario(row, shape)
    table = Table(row["L1"], row["L2"])
    return Scenario(
        table=table,
        reference=FreeBallReference(table, [row["y1"], row["y2"]], [row["dy1"], row["dy2"]]),
        gains=Gains(tuple(row[k] for k in _VECTORS["observer_gains"]),
                    tuple(row[k] for k in _VECTORS["controller_gains"])),
        q0=np.array([row["q1"], row["q2"]]),
        dq0=np.array([row["dq1"], row["dq2"]]),
        copy0=(row["copy1"], row["copy2"]),
        qhat0=np.array([row["qh1"], row["qh2"]]),
        vhat0=np.array([row["vh1"], row["vh2"]]),
        horizon=row["horizon"],
        points=row["points"],
        restitution=row["e"],
        compensation=row.get("compensation", "none"),
        restitution_guess=row.get("restitution_guess", 1.0),
    )


def _build_table_scenario(row: dict, shape: str) -> Scenario:
    """A row on a table other than the rectangle: a triangle (side ``L1``) or a box (``L1 ... Ln``)."""
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {', '.join(SHAPES)}, got {shape!r}")
    if shape == "box":
        n = 2
        while f"L{n + 1}" in row:
            n += 1
        table = make_shape("box", *(row[f"L{j}"] for j in range(1, n + 1)))
    else:
        table = make_shape(shape, row["L1"])
    n = table.dim
    L = np.asarray(table.vertices.max(axis=0) - table.vertices.min(axis=0))

    def axis(pat: str, j: int, default: float) -> float:
        return row.get(pat.format(j), default)

    def vec(pat: str, default) -> list:
        return [axis(pat, j, default(j)) for j in range(1, n + 1)]

    def default(pat: str):  # axes 1, 2 have PARAMETERS' values; a box's others their own
        return lambda j: row[pat.format(j)] if j <= 2 else {
            "q{}": L[j - 1] / 2, "dq{}": 0.0, "copy{}": 0, "y{}": L[j - 1] / 4, "dy{}": 0.3, "qh{}": 0.0,
            "vh{}": 0.0}.get(pat, 1.0)

    gains = Gains(tuple(x for j in range(1, n + 1) for x in (axis("l{}1", j, default("l{}1")(j)),
                                                            axis("l{}2", j, default("l{}2")(j)))),
                  tuple(x for j in range(1, n + 1) for x in (axis("k{}1", j, default("k{}1")(j)),
                                                            axis("k{}2", j, default("k{}2")(j)))))
    copy0 = tuple(int(c) for c in vec("copy{}", default("copy{}"))) if isinstance(table, Box) else ()
    if not isinstance(table, Box) and any(row.get(f"copy{j}", 0) != 0 for j in (1, 2)):
        raise ValueError(f"copy1, copy2 are the copy index of a box; a ball on {table!r} starts in P (copy 0)")
    return Scenario(
        table=table,
        reference=FreeBallReference(table, vec("y{}", default("y{}")), vec("dy{}", default("dy{}"))),
        gains=gains,
        q0=vec("q{}", default("q{}")),
        dq0=vec("dq{}", default("dq{}")),
        copy0=copy0,
        qhat0=vec("qh{}", default("qh{}")),
        vhat0=vec("vh{}", default("vh{}")),
        horizon=row["horizon"],
        points=row["points"],
        restitution=row["e"],
        compensation=row.get("compensation", "none"),
        restitution_guess=row.get("restitution_guess", 1.0),
    )


def load_spec(path: str | Path) -> SweepSpec:
    """Read a TOML spec file; every scenario is validated before anything runs."""
    path = Path(path)
    with path.open("rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML: {exc}") from None
    spec = SweepSpec.from_dict(data, name=path.stem)
    check_scenarios(spec, where=f"{path}: ")
    return spec


def check_scenarios(spec: SweepSpec, where: str = "") -> None:
    """Validate every scenario of ``spec`` before anything runs (``ValueError`` naming the first bad one)."""
    for row in spec.scenarios():
        try:
            method_for(row)
            build_scenario(row)
        except ValueError as exc:
            raise ValueError(f"{where}scenario {row['sid']}: {exc}") from None
