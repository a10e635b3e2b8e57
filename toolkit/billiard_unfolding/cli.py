"""The ``billiard-unfolding`` command line (click).

Subcommands live next to what they run; each is a plain click command registered on
:data:`main` here, so ``billiard-unfolding --help`` lists them all.
"""

from __future__ import annotations

import time
from pathlib import Path

import click
import numpy as np

from .controller import COMPENSATIONS, Gains
from .reference import FreeBallReference
from .scenario import SCENARIOS, Scenario, named_scenario, paper_example
from .tables import SHAPES, Table

__all__ = ["HELP_EXAMPLES", "main", "scenario_from_options", "scenario_options", "shape_options"]

_PAPER = paper_example()


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="billiard-unfolding")
def main() -> None:
    """Tracking in rectangular billiards by unfolding the table (Menini, Possieri, Tornambe).

    Every scenario option defaults to a named scenario, the paper's Section 5 example
    (--scenario paper; the user guide says how its ambiguous data are read).  Start with:

        billiard-unfolding simulate --out run.csv
    """


def _floats(n: int, names: str):
    return {"nargs": n, "type": float, "metavar": names}


def _show(v) -> str:
    return " ".join(f"{x:g}" for x in v)


def _pair(v) -> str:
    return ", ".join(f"{x:.6g}" for x in v)


def scenario_options(f):
    """The options shared by ``simulate`` and ``cosim`` (the scenario).

    Every option but ``--scenario`` defaults to the named scenario's value (``paper``); a
    ball given with ``--ball`` starts in ``P_{0,0}`` unless ``--copy`` says otherwise.
    """
    p = _PAPER
    opts = [
        click.option("--scenario", "scenario", type=click.Choice(list(SCENARIOS)), default="paper",
                     show_default=True,
                     help="Named scenario the other options change: "
                          + "; ".join(f"{k}: {v}" for k, v in SCENARIOS.items()) + "."),
        click.option("--table", "table", **_floats(2, "L1 L2"), default=None,
                     show_default=f"the scenario's, paper: {_show(p.table.lengths)}", help="Table side lengths (> 0)."),
        click.option("--ball", **_floats(4, "Q1 Q2 DQ1 DQ2"), default=None,
                     show_default=f"the scenario's, paper: {_show((*p.q0, *p.dq0))} in copy {_show(p.copy0)}",
                     help="Initial ball position (in P) and velocity; starts in copy P_{0,0} unless --copy is given."),
        click.option("--copy", nargs=2, type=int, metavar="J1 J2", default=None,
                     show_default="0 0 with --ball, else the scenario's",
                     help="Copy P_{J1,J2} of P_inf the ball starts in (Theorem 1 uses 0 0)."),
        click.option("--reference", **_floats(4, "Y1 Y2 DY1 DY2"), default=None,
                     show_default=f"the scenario's, paper: {_show((*p.reference.start, *p.reference.velocity))}",
                     help="Free-ball reference: start in P and velocity."),
        click.option("--observer-gains", **_floats(4, "L11 L12 L21 L22"), default=None,
                     show_default=f"the scenario's, paper: {_show(p.gains.observer)}",
                     help="Observer gains l_{j,1}, l_{j,2} (> 0)."),
        click.option("--controller-gains", **_floats(4, "K11 K12 K21 K22"), default=None,
                     show_default=f"the scenario's, paper: {_show(p.gains.controller)}",
                     help="Controller gains k_{j,1}, k_{j,2} (> 0)."),
        click.option("--observer", **_floats(4, "QH1 QH2 VH1 VH2"), default=None,
                     show_default=f"the scenario's, paper: {_show((*p.qhat0, *p.vhat0))}",
                     help="Initial observer state (unfolded)."),
        click.option("--horizon", type=float, metavar="T", default=None,
                     show_default=f"the scenario's, paper: {p.horizon:g}", help="Final time (> 0)."),
        click.option("--points", type=int, metavar="N", default=None,
                     show_default=f"the scenario's, paper: {p.points}", help="Output grid size (>= 2)."),
        click.option("--restitution", type=float, metavar="E", default=None,
                     show_default=f"the scenario's, paper: {p.restitution:g}",
                     help="Restitution coefficient e in (0, 1] (Remark 3)."),
        click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
                     help="Write the run to PATH (.csv or .npz)."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def scenario_from_options(scenario="paper", table=None, ball=None, copy=None, reference=None,
                          observer_gains=None, controller_gains=None, observer=None, horizon=None,
                          points=None, restitution=None) -> Scenario:
    """Build a validated :class:`Scenario` from the named one and the options given.

    An option left as ``None`` keeps the named scenario's value; a ``ball`` given without
    ``copy`` starts in ``P_{0,0}``; with a new ``table`` and no ``reference`` the scenario's
    reference (start and velocity) is kept on the new table.  Bad values become
    ``click.BadParameter``.

    Examples
    --------
    >>> scenario_from_options().copy0
    (0, 2)
    >>> s = scenario_from_options(table=(2.5, 1.7), ball=(0.3, 1.2, 0.9, -0.7))
    >>> s.copy0, s.q0_inf.tolist()
    ((0, 0), [0.3, 1.2])
    >>> scenario_from_options(ball=(0.3, 0.2, 0, 0), copy=(1, 0)).q0_inf.tolist()
    [5.7, 0.2]
    """
    try:
        base = named_scenario(scenario)
        tab = Table(*table) if table is not None else base.table
        if reference is not None:
            ref = FreeBallReference(tab, reference[:2], reference[2:])
        elif table is not None:
            ref = FreeBallReference(tab, base.reference.start, base.reference.velocity)
        else:
            ref = base.reference
        q0, dq0, copy0 = base.q0, base.dq0, base.copy0
        if ball is not None:
            q0, dq0, copy0 = np.array(ball[:2]), np.array(ball[2:]), (0, 0)
        if copy is not None:
            copy0 = tuple(copy)
        gains = Gains(tuple(observer_gains) if observer_gains is not None else base.gains.observer,
                      tuple(controller_gains) if controller_gains is not None else base.gains.controller)
        qhat0, vhat0 = (np.array(observer[:2]), np.array(observer[2:])) if observer is not None \
            else (base.qhat0, base.vhat0)
        return Scenario(
            table=tab,
            reference=ref,
            gains=gains,
            q0=q0,
            dq0=dq0,
            copy0=copy0,
            qhat0=qhat0,
            vhat0=vhat0,
            horizon=base.horizon if horizon is None else horizon,
            points=base.points if points is None else points,
            restitution=base.restitution if restitution is None else restitution,
        )
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


SHAPE_NAMES = tuple(SHAPES)
#: the options that hold a vector of one value per axis (repeat the option): name -> what it sets
_AXIS_OPTIONS = {"start": "initial ball position in P", "velocity": "initial ball velocity",
                 "ref_start": "free-ball reference start in P", "ref_velocity": "reference velocity"}


def shape_options(f):
    """``--shape`` and the options that take one value per axis, for any table (``simulate``)."""
    opts = [
        click.option("--shape", type=click.Choice(SHAPE_NAMES), default="rectangle", show_default=True,
                     help="Table: the paper's rectangle, a triangle whose reflections tile the plane, or a box in "
                          "n dimensions. Every other option applies to every table with as many axes as it has "
                          "values; the rectangle's named scenarios (--scenario) are its defaults, the other tables "
                          "start from their canonical run."),
        click.option("--size", type=float, multiple=True, metavar="X",
                     help="The table's size, repeated per parameter: the rectangle's or a box's sides L1 ... Ln "
                          "(--table L1 L2 is the same for the rectangle), a triangle's side a (equilateral: side; "
                          "right-isosceles: leg; 30-60-90: short leg); > 0."),
        *[click.option(f"--{k.replace('_', '-')}", k, type=float, multiple=True, metavar=k.upper().replace("_", ""),
                       help=f"{v.capitalize()}, one value per axis (repeat the option); on a 2-D table "
                            + ("--ball" if k in ("start", "velocity") else "--reference") + " gives both at once.")
          for k, v in _AXIS_OPTIONS.items()],
        click.option("--axis-gains", type=float, nargs=4, default=None, metavar="L1 L2 K1 K2",
                     help="Gains l_j1 l_j2 k_j1 k_j2 used on every axis (> 0); --observer-gains and "
                          "--controller-gains set them per axis on a 2-D table."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _given(ctx: click.Context | None, name: str, value) -> bool:
    if ctx is None:
        return value not in (None, ())
    src = ctx.get_parameter_source(name)
    return src is not None and src != click.core.ParameterSource.DEFAULT


def table_scenario_from_options(shape: str = "rectangle", size=(), start=(), velocity=(), ref_start=(),
                                ref_velocity=(), axis_gains=None, ctx: click.Context | None = None,
                                **kw) -> Scenario:
    """One :class:`Scenario` on any table from the options of ``simulate``.

    On the rectangle the named scenario (``--scenario``) gives the defaults, as
    :func:`scenario_from_options`; on another table its canonical run
    (:func:`billiard_unfolding.shape_example`).  Each option applies to every table whose
    number of axes matches its number of values (``--ball`` and ``--reference`` hold 2 axes);
    ``--scenario`` and ``--copy`` are the rectangle's, ``--restitution`` a box's.  Bad values
    become ``click.BadParameter`` naming the option.

    Examples
    --------
    >>> s = table_scenario_from_options("equilateral", size=(2.0,), ball=(0.5, 0.5, 0.1, 0.0))
    >>> s.table, s.q0.tolist(), s.dq0.tolist()
    (EquilateralTriangle(2.0), [0.5, 0.5], [0.1, 0.0])
    >>> table_scenario_from_options(size=(2.5, 1.7)).table
    Table(2.5, 1.7)
    """
    from .scenario import shape_example
    from .tables import make_shape

    def flag(name):
        return "--" + name.replace("_", "-")

    if shape == "rectangle":
        if size and kw.get("table") is not None:
            raise click.UsageError("give the rectangle's sides once: --table L1 L2 or --size L1 --size L2")
        if size:
            if len(size) != 2:
                raise click.BadParameter(f"the rectangle has 2 sides: give --size twice, got {len(size)}",
                                         param_hint="--size")
            kw["table"] = tuple(size)
        if not any(_given(ctx, k, v) for k, v in (("start", start), ("velocity", velocity), ("ref_start", ref_start),
                                                 ("ref_velocity", ref_velocity), ("axis_gains", axis_gains))):
            return scenario_from_options(**kw)
        base = scenario_from_options(**kw)
    else:
        for name in ("scenario", "table", "copy"):
            if _given(ctx, name, kw.get(name)):
                what = {"scenario": "names the rectangle's scenarios",
                        "table": "gives the rectangle's sides L1 L2 (give --size for other tables)",
                        "copy": "gives the rectangle's copy index P_{J1,J2}"}[name]
                raise click.UsageError(f"{flag(name)} {what}; it does not apply to --shape {shape}")
        try:
            base = shape_example(shape)
            if size and shape == "box" and len(size) != base.dim:
                missing = [flag(k) for k, v in (("start", start), ("velocity", velocity), ("ref_start", ref_start),
                                                ("ref_velocity", ref_velocity)) if len(v) != len(size)]
                if missing:
                    raise ValueError(f"a {len(size)}-dimensional box has no default run: give "
                                     f"{', '.join(missing)} {len(size)} times each")
                box = make_shape(shape, *size)
                base = Scenario(box, FreeBallReference(box, ref_start, ref_velocity), q0=start, dq0=velocity,
                                horizon=base.horizon, points=base.points)
            elif size:
                base = shape_example(shape, table=make_shape(shape, *size))
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--size") from None
    n = base.dim
    try:
        ball, reference = kw.get("ball"), kw.get("reference")
        for name, value in (("ball", ball), ("reference", reference), ("observer", kw.get("observer")),
                            ("observer_gains", kw.get("observer_gains")),
                            ("controller_gains", kw.get("controller_gains"))):
            if value is not None and n != 2 and _given(ctx, name, value):
                raise ValueError(f"{flag(name)} holds 2 axes; this table has {n}: "
                                 + ("repeat --start / --velocity" if name == "ball" else
                                    "repeat --ref-start / --ref-velocity" if name == "reference" else
                                    "give --axis-gains" if "gains" in name else "its observer starts at 0"))
        q0, dq0 = base.q0, base.dq0
        if ball is not None and shape != "rectangle":
            q0, dq0 = ball[:2], ball[2:]
        y0, v = base.reference.start, base.reference.velocity
        if reference is not None and shape != "rectangle":
            y0, v = reference[:2], reference[2:]

        def vec(name, values, default):
            if not values:
                return default
            if len(values) != n:
                raise ValueError(f"{flag(name)} needs {n} values, one per axis (repeat the option), got {len(values)}")
            return values

        q0, dq0 = vec("start", start, q0), vec("velocity", velocity, dq0)
        y0, v = vec("ref_start", ref_start, y0), vec("ref_velocity", ref_velocity, v)
        gains = base.gains
        if shape != "rectangle" and n == 2 and (kw.get("observer_gains") or kw.get("controller_gains")):
            gains = Gains(kw.get("observer_gains") or gains.observer, kw.get("controller_gains") or gains.controller)
        if axis_gains:
            gains = Gains.per_axis(tuple(axis_gains), n)
        fields = {"q0": q0, "dq0": dq0, "gains": gains, "reference": FreeBallReference(base.table, y0, v)}
        if shape != "rectangle":
            if kw.get("observer") is not None:
                fields.update(qhat0=kw["observer"][:2], vhat0=kw["observer"][2:])
            for name in ("horizon", "points", "restitution"):
                if kw.get(name) is not None:
                    fields[name] = kw[name]
        return base.replace(**fields)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


def print_summary(result, seconds: float, scenario: Scenario | None = None) -> None:
    s = result.summary()
    click.echo(f"method            {s['method']}")
    if scenario is not None and not isinstance(scenario.table, Table):
        click.echo(f"table             {scenario.table!r}")
    if scenario is not None and isinstance(scenario.table, Table):
        c = scenario.copy0
        click.echo(f"start copy        P_{{{c[0]},{c[1]}}}  (q(0) = ({_pair(scenario.q0)}) in P, "
                   f"q_inf(0) = ({_pair(scenario.q0_inf)}); --copy J1 J2 to change)")
    click.echo(f"impacts           {s['impacts']}")
    click.echo(f"final |q - y|     {s['final_tracking_error']:.3e}  (in P)")
    click.echo(f"final |qinf-yinf| {s['final_tracking_error_inf']:.3e}  (in P_inf)")
    click.echo(f"final estimation  {s['final_estimation_error']:.3e}")
    verdict = "yes" if s["converged"] else "no"
    click.echo(f"converged         {verdict} (final |q - y| {'<' if s['converged'] else '>='} {s['tolerance']:g})"
               + (f"; {s['why_not']}" if "why_not" in s else ""))
    if "restitution_estimate" in s:
        click.echo(f"compensation      {s['compensation']} (final estimate of e {s['restitution_estimate']:.6g})")
    if s["resting_contact"]:
        click.echo("ends in resting contact with an edge")
    click.echo(f"time taken        {seconds:.3f} s")


#: figure formats ``--figure`` accepts
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def check_out(path, param_hint: str = "--out", suffixes=(".csv", ".npz")):
    """Check before any work that ``path`` can be written (``click.BadParameter`` if not)."""
    from ._validate import writable_file

    if path is None:
        return None
    try:
        return writable_file("output path", path, suffixes)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint=param_hint) from None


def check_out_dir(path, param_hint: str = "--out"):
    """Check before any work that the folder ``path`` exists or can be created, and accepts files."""
    from ._validate import writable_dir

    if path is None:
        return None
    try:
        return writable_dir("output directory", path)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint=param_hint) from None


def report_run(result, seconds: float, out, scenario: Scenario | None = None) -> None:
    """Print the summary of a run (with the start copy of ``scenario``) and save it to ``out`` if given."""
    print_summary(result, seconds, scenario)
    if out is not None:
        try:
            path = result.save(out)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--out") from None
        except OSError as exc:
            raise click.ClickException(f"could not write --out {out}: {exc.strerror or exc}") from None
        click.echo(f"wrote {path}")


def compensation_options(f):
    """The options ``--compensation`` and ``--restitution-guess`` of ``simulate`` and ``cosim``."""
    f = click.option("--restitution-guess", type=float, metavar="E0", default=1.0, show_default=True,
                     help="Initial guess of e in (0, 1] for --compensation learned.")(f)
    return click.option("--compensation", type=click.Choice(list(COMPENSATIONS)), default="none", show_default=True,
                        help="How the controller meets the restitution losses on a box: none (controller (4)), "
                             "known (told --restitution) or learned (e estimated online from "
                             "--restitution-guess).")(f)


def with_compensation(scenario, compensation: str, restitution_guess: float):
    """The scenario with the compensation options, or the option's error (its name and range)."""
    try:
        return scenario.replace(compensation=compensation, restitution_guess=restitution_guess)
    except ValueError as exc:
        hint = "--restitution-guess" if "restitution_guess" in str(exc) else "--compensation"
        raise click.BadParameter(str(exc), param_hint=hint) from None


@main.command()
@scenario_options
@click.option("--method", type=click.Choice(["hybrid", "exact", "heyoka"]), default="hybrid", show_default=True,
              help="hybrid: CasADi model in P with impacts as events; exact: closed form in P_inf; heyoka: the "
                   "hybrid model on a box compiled into heyoka's Taylor integrator (the peers extra).")
@click.option("--figure", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also draw the run (P_inf, P, inputs, errors) to this PNG/PDF.")
@compensation_options
@shape_options
@click.pass_context
def simulate(ctx, out, method, figure, compensation, restitution_guess, **kw) -> None:
    """Simulate the closed loop with controller (4) on any table and print a summary."""
    from . import simulate as run

    scenario = with_compensation(table_scenario_from_options(ctx=ctx, **kw), compensation, restitution_guess)

    def draw(result, path):
        from .plotting import plot_run

        return plot_run(result, path)

    run_and_report(lambda: run(scenario, method=method), out, figure, draw, scenario)


def run_and_report(run, out, figure, draw, scenario: Scenario | None = None) -> None:
    """Check ``--out`` / ``--figure``, run (timed), print the summary, save, draw (``simulate``, rectangle or shape)."""
    check_out(out)
    check_out(figure, "--figure", FIGURE_SUFFIXES)
    t0 = time.perf_counter()
    try:
        result = run()
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    except RuntimeError as exc:  # the integrator gave up; the message names the cause
        raise click.ClickException(f"the simulation failed: {exc}") from None
    except ImportError as exc:  # an optional engine (--method heyoka) that is not installed
        raise click.ClickException(str(exc)) from None
    report_run(result, time.perf_counter() - t0, out, scenario)
    if figure is not None:
        click.echo(f"wrote {draw(result, figure)}")


#: Examples shown at the end of each subcommand's ``--help`` (command path -> command lines).
HELP_EXAMPLES = {
    "simulate": ["billiard-unfolding simulate --out run.csv --figure run.png",
                 "billiard-unfolding simulate --method exact --horizon 60",
                 "billiard-unfolding simulate --table 2.5 1.7 --ball 0.3 1.2 0.9 -0.7",
                 "billiard-unfolding simulate --scenario paper-p00 --restitution 0.9",
                 "billiard-unfolding simulate --shape equilateral",
                 "billiard-unfolding simulate --shape 30-60-90 --size 2 --ball 0.5 0.5 1 -0.3 --method exact",
                 "billiard-unfolding simulate --shape box --size 1 --size 0.7 --size 0.5 --restitution 0.9"],
    "verify": ["billiard-unfolding verify",
               "billiard-unfolding verify --only lemma1_implicit --json claims.json",
               "billiard-unfolding verify --shapes"],
    "fmu": ["billiard-unfolding fmu build --out out/fmu", "billiard-unfolding fmu validate out/fmu/*.fmu"],
    "fmu build": ["billiard-unfolding fmu build --out out/fmu"],
    "fmu validate": ["billiard-unfolding fmu validate out/fmu/*.fmu"],
    "cosim": ["billiard-unfolding cosim --fmu-dir out/fmu --out cosim.csv"],
    "reproduce": ["billiard-unfolding reproduce --out out/paper"],
    "sweep": ["billiard-unfolding sweep --example sweep --out out/sweep",
              "billiard-unfolding sweep SPEC.toml --workers 2 --format csv",
              "billiard-unfolding sweep SPEC.toml --scheduler tcp://host:8786"],
    "compare": ["billiard-unfolding compare",
                "billiard-unfolding compare --samples 100 --sampling-period 0.05 --out out/compare-100",
                "billiard-unfolding compare --example robustness --out out/robustness"],
    "examples": ["billiard-unfolding examples"],
}


def _add_examples(cmd: click.Command, path: str) -> None:
    """Append the examples of :data:`HELP_EXAMPLES` for ``path`` to ``cmd``'s help (and its subcommands')."""
    lines = HELP_EXAMPLES.get(path)
    if lines and not (cmd.epilog or "").startswith("Examples:"):
        cmd.epilog = "Examples:\n\n\b\n" + "\n".join("  " + ln for ln in lines)
    for name, sub in getattr(cmd, "commands", {}).items():
        _add_examples(sub, f"{path} {name}")


def _register() -> None:
    """Attach the subcommands that live in other modules (imported lazily by click)."""
    import importlib

    for module, name in (
        ("billiard_unfolding.verify", "verify"),
        ("billiard_unfolding.fmu.cli", "fmu"),
        ("billiard_unfolding.cosim.cli", "cosim"),
        ("billiard_unfolding.repro", "reproduce"),
        ("billiard_unfolding.studies.cli", "sweep"),
        ("billiard_unfolding.studies.cli", "compare"),
        ("billiard_unfolding.studies.cli", "examples"),
    ):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name and module.startswith(exc.name):
                continue  # that part of the toolkit is not installed in this tree
            raise
        cmd = getattr(mod, name, None)
        if cmd is not None:
            main.add_command(cmd, name)
    for name, cmd in main.commands.items():
        _add_examples(cmd, name)


_register()
