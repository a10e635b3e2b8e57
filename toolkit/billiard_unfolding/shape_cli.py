"""``simulate --shape``: the closed loop on the tables beyond the rectangle.

``--shape rectangle`` (the default) leaves ``simulate`` exactly as it was.  Any other shape
takes its own options (``--size``, ``--start``, ``--velocity``, ``--ref-start``,
``--ref-velocity``, ``--axis-gains``), each defaulting to the table's canonical run
(:func:`billiard_unfolding.shapes.shape_example`); the rectangle's own options
(``--table``, ``--ball``, ...) are refused there, and the other way round.

Imported by the command line at start-up, so it does not import the shapes package (and
SymPy) until a shape is run.
"""

from __future__ import annotations

import click

__all__ = ["SHAPE_NAMES", "run_shape_simulation", "shape_options"]

SHAPE_NAMES = ("rectangle", "equilateral", "right-isosceles", "30-60-90", "box")
#: the rectangle's options that a non-rectangular shape refuses
RECTANGLE_ONLY = ("scenario", "table", "ball", "copy", "reference", "observer_gains", "controller_gains",
                  "observer", "restitution")
SHAPE_ONLY = ("size", "start", "velocity", "ref_start", "ref_velocity", "axis_gains")


def shape_options(f):
    """The ``--shape`` option and the options of the non-rectangular tables."""
    opts = [
        click.option("--shape", type=click.Choice(SHAPE_NAMES), default="rectangle", show_default=True,
                     help="Table: the rectangle (options --table, --ball, ...), a triangle whose reflections tile "
                          "the plane, or a box in n dimensions (options --size, --start, ...)."),
        click.option("--size", type=float, multiple=True, metavar="X",
                     help="Non-rectangular shapes: the side a of a triangle (equilateral: side; right-isosceles: "
                          "leg; 30-60-90: short leg), or repeated for the sides L1 ... Ln of a box (> 0)."),
        click.option("--start", type=float, multiple=True, metavar="Q",
                     help="Non-rectangular shapes: initial ball position in P, one value per axis (repeat)."),
        click.option("--velocity", type=float, multiple=True, metavar="DQ",
                     help="Non-rectangular shapes: initial ball velocity, one value per axis (repeat)."),
        click.option("--ref-start", type=float, multiple=True, metavar="Y",
                     help="Non-rectangular shapes: free-ball reference start in P, one value per axis (repeat)."),
        click.option("--ref-velocity", type=float, multiple=True, metavar="DY",
                     help="Non-rectangular shapes: reference velocity, one value per axis (repeat)."),
        click.option("--axis-gains", type=float, nargs=4, default=None, metavar="L1 L2 K1 K2",
                     help="Non-rectangular shapes: gains l_j1 l_j2 k_j1 k_j2 used on every axis (> 0; default 1)."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _given(ctx: click.Context, name: str) -> bool:
    src = ctx.get_parameter_source(name)
    return src is not None and src != click.core.ParameterSource.DEFAULT


def split_shape_options(ctx: click.Context, kw: dict) -> dict:
    """Remove the shape options from ``kw`` and check they fit the chosen shape."""
    shape_kw = {k: kw.pop(k) for k in ("shape", *SHAPE_ONLY)}
    if shape_kw["shape"] == "rectangle":
        extra = [k for k in SHAPE_ONLY if _given(ctx, k)]
        if extra:
            raise click.UsageError(f"--{extra[0].replace('_', '-')} applies to the shapes other than the rectangle; "
                                   "for --shape rectangle use --table, --ball, --reference, ...")
    else:
        extra = [k for k in RECTANGLE_ONLY if _given(ctx, k)]
        if extra:
            raise click.UsageError(f"--{extra[0].replace('_', '-')} applies to --shape rectangle only; "
                                   f"for --shape {shape_kw['shape']} use --size, --start, --velocity, --ref-start, "
                                   "--ref-velocity, --axis-gains")
    return shape_kw


def run_shape_simulation(shape_kw: dict, *, method: str, horizon: float, points: int, out, figure) -> None:
    """Build the scenario of a non-rectangular table, simulate it and report as ``simulate`` does."""
    from .cli import run_and_report
    from .shapes import make_shape, shape_example, simulate_shape
    from .shapes.plotting import plot_shape_run
    from .shapes.scenario import EXAMPLES

    name = shape_kw["shape"]
    params, y0, v, q0, dq0 = EXAMPLES[name]
    size = shape_kw["size"] or params
    try:
        table = make_shape(name, *size)
        n = table.dim

        def vec(key, default, label):
            val = shape_kw[key]
            if not val:
                if len(default) != n:
                    flag = "--" + key.replace("_", "-")
                    raise ValueError(f"{label} has no default for a {n}-dimensional box: give {flag} {n} times")
                return default
            if len(val) != n:
                raise ValueError(f"{label} needs {n} values (repeat --{key.replace('_', '-')}), got {len(val)}")
            return val

        changes = {"table": table, "reference_start": vec("ref_start", y0, "--ref-start"),
                   "reference_velocity": vec("ref_velocity", v, "--ref-velocity"),
                   "q0": vec("start", q0, "--start"), "dq0": vec("velocity", dq0, "--velocity")}
        if horizon is not None:
            changes["horizon"] = horizon
        if points is not None:
            changes["points"] = points
        if shape_kw["axis_gains"]:
            changes["gains"] = tuple(shape_kw["axis_gains"])
        scenario = shape_example(name, **changes)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None
    run_and_report(lambda: simulate_shape(scenario, method=method), out, figure,
                   lambda result, path: plot_shape_run(result, table, path))
