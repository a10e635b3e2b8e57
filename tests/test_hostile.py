"""Hostile input, table-driven: each bad input raises the named error class quickly, with a
message naming the parameter (Python API), or exits non-zero with that message and no
traceback (command line)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from billiard_unfolding import (
    EquilateralTriangle,
    FreeBallReference,
    Gains,
    HeldForcePlant,
    Table,
    UnfoldedReference,
    paper_example,
    simulate,
    simulate_exact,
    simulate_hybrid,
    simulate_plant,
    unfold_sampled,
)
from billiard_unfolding import sampled as S
from billiard_unfolding import unfold_sampled as unfold_sampled_shape
from billiard_unfolding.cli import main
from billiard_unfolding.hybrid import HybridModel
from billiard_unfolding.native import zoh_step
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

NAN, INF = math.nan, math.inf
T31 = Table(3, 1)
EQ = EquilateralTriangle(1.0)


def _plant():
    return HeldForcePlant(T31, [1.0, 0.5], [0.0, 0.0])


def _unfolded_reference():
    return paper_example(horizon=2.0, points=5).replace(
        reference=UnfoldedReference(T31, lambda t: [1 + 0 * t, 0.5 + 0 * t], lambda t: [0 * t, 0 * t],
                                    lambda t: [0 * t, 0 * t]))


def _simulate_sampled(scenario, **kw):
    from billiard_unfolding.studies import simulate_sampled

    return simulate_sampled(scenario, **kw)


def _shape_example(**kw):
    from billiard_unfolding import shape_example

    return shape_example("equilateral", **kw)


def _sampled_batch(**kw):
    from billiard_unfolding.studies import simulate_sampled_batch

    return simulate_sampled_batch([paper_example(horizon=1.0, points=3)], **kw)


def _nan_reference():
    return paper_example(horizon=2.0, points=5).replace(
        reference=UnfoldedReference(T31, lambda t: [t * NAN, 0 * t], lambda t: [0 * t, 0 * t],
                                    lambda t: [0 * t, 0 * t]))


API = [
    # (id, call, error class, words the message must contain)
    # class 1: non-finite and non-monotone times never hang
    ("plant t nan", lambda: simulate_plant(T31, [1, .5], [0, 0], [0, NAN, 1]), ValueError, ["t (time grid)", "finite"]),
    ("plant t inf", lambda: simulate_plant(T31, [1, .5], [0, 0], [0, 1, INF]), ValueError, ["t (time grid)", "finite"]),
    ("plant t backwards", lambda: simulate_plant(T31, [1, .5], [0, 0], [0, 2, 1]), ValueError, ["strictly increasing"]),
    ("plant t repeated", lambda: simulate_plant(T31, [1, .5], [0, 0], [0, 1, 1]), ValueError, ["strictly increasing"]),
    ("plant t negative", lambda: simulate_plant(T31, [1, .5], [0, 0], [-1, 1]), ValueError, ["t >= 0"]),
    ("plant t one point", lambda: simulate_plant(T31, [1, .5], [0, 0], [0]), ValueError, ["at least 2"]),
    ("plant h_max 0", lambda: simulate_plant(T31, [1, .5], [0, 0], [0, 1], h_max=0), ValueError, ["h_max", "> 0"]),
    ("plant tol nan", lambda: simulate_plant(T31, [1, .5], [0, 0], [0, 1], tol=NAN), ValueError, ["tol", "> 0"]),
    ("step t nan", lambda: _plant().step(NAN, 0.1, [0, 0]), ValueError, ["step start t", "finite"]),
    ("step t negative", lambda: _plant().step(-1.0, 0.1, [0, 0]), ValueError, ["step start t", ">= 0"]),
    ("step h nan", lambda: _plant().step(0.0, NAN, [0, 0]), ValueError, ["step h", "> 0"]),
    ("step h inf", lambda: _plant().step(0.0, INF, [0, 0]), ValueError, ["step h", "> 0"]),
    ("step h 0", lambda: _plant().step(0.0, 0.0, [0, 0]), ValueError, ["step h", "> 0"]),
    ("step h below resolution", lambda: _plant().step(1e20, 1e-3, [0, 0]), ValueError, ["step h", "resolution"]),
    ("step u nan", lambda: _plant().step(0.0, 0.1, [NAN, 0]), ValueError, ["force u", "finite"]),
    ("step u size", lambda: _plant().step(0.0, 0.1, [0, 0, 0]), ValueError, ["force u", "2 components"]),
    ("exact t backwards", lambda: simulate_exact(paper_example(), t=[0, 2, 1]), ValueError,
     ["t (output grid)", "strictly increasing"]),
    ("exact t nan", lambda: simulate_exact(paper_example(), t=[0, NAN]), ValueError, ["t (output grid)", "finite"]),
    ("hybrid h_max nan", lambda: simulate_hybrid(paper_example(), h_max=NAN), ValueError, ["h_max"]),
    # class 7 and horizons: the message names the actual cause
    ("hybrid horizon 1e300", lambda: simulate_hybrid(paper_example(horizon=1e300)), ValueError,
     ["horizon T", "h_max", "at most"]),
    ("exact horizon 1e300", lambda: simulate_exact(paper_example(horizon=1e300)), ValueError,
     ["horizon T", "at most"]),
    ("hybrid copy 1e6", lambda: simulate_hybrid(paper_example(copy=(10**6, 0), horizon=1.0, points=3)),
     RuntimeError, ["observer", "copy"]),
    ("plant force nan", lambda: simulate_plant(T31, [1, .5], [0, 0], [0, 1], force=lambda t: [t * NAN, 0 * t]),
     ValueError, ["force(t)", "not finite"]),
    ("hybrid reference nan", lambda: simulate_hybrid(_nan_reference()), ValueError, ["reference", "not finite"]),
    # class 6, Python part: non-finite positions, unrepresentable copies, bools
    ("sigma nan", lambda: T31.sigma(NAN), ValueError, ["q_inf", "finite"]),
    ("copy_index nan inf", lambda: T31.copy_index([NAN, INF]), ValueError, ["q_inf", "finite"]),
    ("copy_index huge", lambda: T31.copy_index([1e300, 0]), ValueError, ["q_inf", "copies"]),
    ("fold inf", lambda: T31.fold([INF, 0]), ValueError, ["q_inf", "finite"]),
    ("to_four nan", lambda: T31.to_four([NAN, 0]), ValueError, ["q_inf", "finite"]),
    ("unfold copy 0.5", lambda: T31.unfold([1, 0.5], [0.5, 0]), ValueError, ["copy", "integers"]),
    ("unfold copy int32 max", lambda: T31.unfold([1, 0.5], [2**31 - 1, 0]), ValueError, ["copy", "resolve"]),
    ("Table(True, 1)", lambda: Table(True, 1), ValueError, ["L1", "> 0"]),
    ("Table(1, '2')", lambda: Table(1, "2"), ValueError, ["L2", "> 0"]),
    ("Table(0, 1)", lambda: Table(0, 1), ValueError, ["L1", "> 0"]),
    ("Table(inf, 1)", lambda: Table(INF, 1), ValueError, ["L1", "> 0"]),
    ("Table(1, nan)", lambda: Table(1, NAN), ValueError, ["L2", "> 0"]),
    # scenario parameters at their boundaries
    ("copy0 int32 max", lambda: paper_example().replace(copy0=(2**31 - 1, 0)), ValueError, ["copy0", "resolve"]),
    ("copy0 0.5", lambda: paper_example().replace(copy0=(0.5, 0)), ValueError, ["copy0", "integers"]),
    ("copy0 three", lambda: paper_example().replace(copy0=(0, 0, 0)), ValueError, ["copy0", "2 integers"]),
    ("horizon 0", lambda: paper_example(horizon=0.0), ValueError, ["horizon T", "> 0"]),
    ("horizon nan", lambda: paper_example(horizon=NAN), ValueError, ["horizon T", "> 0"]),
    ("points 1", lambda: paper_example(points=1), ValueError, ["points", ">= 2"]),
    ("points True", lambda: paper_example(points=True), ValueError, ["points", ">= 2"]),
    ("points 2.5", lambda: paper_example(points=2.5), ValueError, ["points", ">= 2"]),
    ("restitution 0", lambda: paper_example(restitution=0.0), ValueError, ["restitution e", "(0, 1]"]),
    ("restitution 1.5", lambda: paper_example(restitution=1.5), ValueError, ["restitution e", "(0, 1]"]),
    ("restitution True", lambda: paper_example(restitution=True), ValueError, ["restitution e"]),
    ("q0 outside", lambda: paper_example(q0=np.array([5.0, 0.0])), ValueError, ["q0", "outside the table"]),
    ("q0 nan", lambda: paper_example(q0=np.array([NAN, 0.0])), ValueError, ["q0", "finite"]),
    ("dq0 inf", lambda: paper_example(dq0=np.array([INF, 0.0])), ValueError, ["dq0", "finite"]),
    ("qhat0 nan", lambda: paper_example(qhat0=np.array([NAN, 0.0])), ValueError, ["qhat0", "finite"]),
    ("vhat0 size", lambda: paper_example(vhat0=np.array([0.0])), ValueError, ["vhat0", "2 components"]),
    ("gain 0", lambda: Gains((0.0, 1, 1, 1), (1, 1, 1, 1)), ValueError, ["gain", "> 0"]),
    ("gain nan", lambda: Gains((1, 1, 1, 1), (1, NAN, 1, 1)), ValueError, ["gain", "> 0"]),
    ("reference start outside", lambda: FreeBallReference(T31, [4, 0], [1, 0]), ValueError,
     ["reference start", "outside"]),
    ("reference velocity nan", lambda: FreeBallReference(T31, [1, 0], [NAN, 0]), ValueError,
     ["reference velocity", "finite"]),
    ("method", lambda: simulate(paper_example(), method="euler"), ValueError,
     ["method", "'hybrid', 'exact', 'heyoka'"]),
    ("exact with e < 1", lambda: simulate_exact(paper_example(restitution=0.9)), ValueError, ["restitution"]),
    # exact.py: the reference, the impacts option, a state beyond double precision
    ("exact unfolded reference", lambda: simulate_exact(_unfolded_reference()), ValueError,
     ["FreeBallReference", "scenario.reference", "UnfoldedReference", "'hybrid'"]),
    ("exact impacts 'all'", lambda: simulate_exact(paper_example(horizon=1.0, points=3), impacts="all"), ValueError,
     ["impacts", "True, False or 'count'"]),
    ("exact dq0 1e300", lambda: simulate_exact(paper_example(dq0=np.array([1e300, 0.0]), horizon=10.0, points=11)),
     ValueError, ["q_inf1", "2^52", "dq0"]),
    ("exact qhat0 1e307 count", lambda: simulate_exact(paper_example(qhat0=np.array([1e307, 0.0]), horizon=10.0,
                                                                     points=11), impacts="count"),
     ValueError, ["q_inf1", "2^52"]),
    # reference.unfold_sampled
    ("unfold sizes", lambda: unfold_sampled(T31, [0, 1, 2], [[1, .5]] * 2), ValueError,
     ["t and y", "same number", "at least 2", "3 times", "2 positions"]),
    ("unfold one sample", lambda: unfold_sampled(T31, [0], [[1, .5]]), ValueError, ["at least 2"]),
    ("unfold t nan", lambda: unfold_sampled(T31, [0, NAN, 2], [[1, .5]] * 3), ValueError,
     ["t (sample times)", "finite", "entry 1"]),
    ("unfold t backwards", lambda: unfold_sampled(T31, [0, 2, 1], [[1, .5]] * 3), ValueError,
     ["t (sample times)", "strictly increasing", "entry 2"]),
    ("unfold y outside", lambda: unfold_sampled(T31, [0, 1], [[1, .5], [4, .5]]), ValueError,
     ["y (sampled reference)", "outside"]),
    ("unfold y nan", lambda: unfold_sampled(T31, [0, 1], [[1, .5], [NAN, .5]]), ValueError,
     ["y (sampled reference)", "finite"]),
    ("unfold dy shape", lambda: unfold_sampled(T31, [0, 1, 2], [[1, .5]] * 3, dy=[[0, 0]] * 2), ValueError,
     ["dy", "same shape as y", "(3, 2)", "(2, 2)"]),
    ("unfold dy inf", lambda: unfold_sampled(T31, [0, 1], [[1, .5]] * 2, dy=[[0, 0], [INF, 0]]), ValueError,
     ["dy (sampled velocities)", "finite", "sample 1"]),
    # sampled.py
    ("observer kind", lambda: S.observer_step_matrices(1, 1, 0.1, kind="euler"), ValueError,
     ["observer discretisation", "('discrete', 'hold')"]),
    ("observer h 0", lambda: S.observer_step_matrices(1, 1, 0.0), ValueError, ["sampling period h", "> 0"]),
    ("observer l1 -1", lambda: S.observer_step_matrices(-1, 1, 0.1), ValueError, ["observer gain l1", "> 0"]),
    ("observer l2 nan", lambda: S.observer_step_matrices(1, NAN, 0.1), ValueError, ["observer gain l2", "> 0"]),
    ("closed loop h 0", lambda: S.closed_loop_matrix(1, 1, 1, 1, 0.0), ValueError, ["sampling period h", "> 0"]),
    ("max stable k1 0", lambda: S.max_stable_period(0.0, 1.0), ValueError, ["controller gain k1", "> 0"]),
    ("max stable k2 inf", lambda: S.max_stable_period(1.0, INF), ValueError, ["controller gain k2", "> 0"]),
    ("parameters observer", lambda: S.parameters(paper_example(), observer="euler"), ValueError,
     ["observer", "('discrete', 'hold')"]),
    ("parameters estimator", lambda: S.parameters(paper_example(), estimator="kalman"), ValueError,
     ["estimator", "('filter', 'two-sample')"]),
    ("parameters noise -1", lambda: S.parameters(paper_example(), noise_std=-1.0), ValueError,
     ["noise_std", ">= 0"]),
    ("parameters noise nan", lambda: S.parameters(paper_example(), noise_std=NAN), ValueError,
     ["noise_std", ">= 0"]),
    ("parameters saturation 0", lambda: S.parameters(paper_example(), saturation=0.0), ValueError,
     ["saturation", "> 0", "inf for none"]),
    ("parameters unfolded reference", lambda: S.parameters(_unfolded_reference()), ValueError,
     ["FreeBallReference", "external input"]),
    ("initial state controller", lambda: S.initial_state(paper_example(), "pid"), ValueError,
     ["controller", "'mirror', 'naive', 'unfolding'"]),
    ("step function controller", lambda: S.controller_step_function("pid"), ValueError,
     ["controller", "'mirror', 'naive', 'unfolding'"]),
    ("sampled unfolded reference", lambda: _simulate_sampled(_unfolded_reference()), ValueError,
     ["FreeBallReference", "scenario.reference", "UnfoldedReference"]),
    ("sampled h 0", lambda: _simulate_sampled(paper_example(horizon=1.0, points=3), h=0.0), ValueError,
     ["sampling period h", "> 0"]),
    ("sampled noise -1", lambda: _simulate_sampled(paper_example(horizon=1.0, points=3), noise_std=-1.0), ValueError,
     ["noise_std", ">= 0"]),
    # hybrid.py
    ("hybrid force 'gravity'", lambda: HybridModel("gravity"), ValueError, ["force", "'controller', 'input'",
                                                                             "callable"]),
    ("hybrid tol 0", lambda: simulate_hybrid(paper_example(horizon=1.0, points=3), tol=0), ValueError, ["tol", "> 0"]),
    ("hybrid rest_velocity 0", lambda: simulate_hybrid(paper_example(horizon=1.0, points=3), rest_velocity=0.0),
     ValueError, ["rest_velocity", "> 0"]),
    ("hybrid rest_time nan", lambda: simulate_hybrid(paper_example(horizon=1.0, points=3), rest_time=NAN),
     ValueError, ["rest_time", "> 0"]),
    ("hybrid max_events 2.5", lambda: simulate_hybrid(paper_example(horizon=1.0, points=3), max_events=2.5),
     ValueError, ["max_events", "integer >= 1"]),
    ("hybrid max_events True", lambda: simulate_hybrid(paper_example(horizon=1.0, points=3), max_events=True),
     ValueError, ["max_events", "integer >= 1"]),
    ("plant restitution 2", lambda: simulate_plant(T31, [1, .5], [0, 0], [0, 1], restitution=2), ValueError,
     ["restitution e", "(0, 1]"]),
    ("plant q0 outside", lambda: simulate_plant(T31, [1, 1.5], [0, 0], [0, 1]), ValueError, ["q0", "outside"]),
    ("plant rest_time 0", lambda: simulate_plant(T31, [1, .5], [0, 0], [0, 1], rest_time=0.0), ValueError,
     ["rest_time", "> 0"]),
    ("held plant copy 0.5", lambda: HeldForcePlant(T31, [1, .5], [0, 0], copy=(0.5, 0)), ValueError,
     ["copy", "integers"]),
    ("held plant restitution 0", lambda: HeldForcePlant(T31, [1, .5], [0, 0], restitution=0), ValueError,
     ["restitution e", "(0, 1]"]),
    ("held plant tol -1", lambda: HeldForcePlant(T31, [1, .5], [0, 0], tol=-1), ValueError, ["tol", "> 0"]),
    # the compiled plant step checks what it is given
    ("zoh q nan", lambda: zoh_step([NAN, .5], [0, 0], [0, 0], (3, 1)), ValueError, ["q must be finite"]),
    ("zoh q size 3", lambda: zoh_step([1, .5, .2], [0, 0], [0, 0], (3, 1)), ValueError, ["q must have 2 components"]),
    ("zoh q outside", lambda: zoh_step([4, .5], [0, 0], [0, 0], (3, 1)), ValueError, ["q = [4.0, 0.5]", "outside"]),
    ("zoh dq inf", lambda: zoh_step([1, .5], [INF, 0], [0, 0], (3, 1)), ValueError, ["dq must be finite"]),
    ("zoh u size", lambda: zoh_step([1, .5], [0, 0], [0], (3, 1)), ValueError, ["force u", "2 components"]),
    ("zoh h nan", lambda: zoh_step([1, .5], [0, 0], [0, 0], (3, 1), h=NAN), ValueError, ["step h", "> 0"]),
    ("zoh h 0", lambda: zoh_step([1, .5], [0, 0], [0, 0], (3, 1), h=0.0), ValueError, ["step h", "> 0"]),
    ("zoh e 2", lambda: zoh_step([1, .5], [0, 0], [0, 0], (3, 1), e=2.0), ValueError, ["restitution e", "(0, 1]"]),
    ("zoh L 0", lambda: zoh_step([1, .5], [0, 0], [0, 0], (0, 1)), ValueError, ["L1", "> 0"]),
    ("zoh contact 2", lambda: zoh_step([1, .5], [0, 0], [0, 0], (3, 1), contact=(2, 0)), ValueError,
     ["contact", "-1, 0, 1"]),
    ("zoh copy 0.5", lambda: zoh_step([1, .5], [0, 0], [0, 0], (3, 1), copy=(0.5, 0)), ValueError,
     ["copy", "integers"]),
    ("zoh t0 nan", lambda: zoh_step([1, .5], [0, 0], [0, 0], (3, 1), t0=NAN), ValueError, ["t0", "finite"]),
    # unfolding samples on any table
    ("unfold shape nan sample", lambda: unfold_sampled_shape(EQ, [0, 1, 2], [[.5, .2], [NAN, .2], [.5, .2]]),
     ValueError, ["y (sampled", "finite", "sample 1"]),
    ("unfold shape sample outside", lambda: unfold_sampled_shape(EQ, [0, 1], [[.5, .2], [.5, 5.0]]), ValueError,
     ["y (sampled", "sample 1", "outside"]),
    ("unfold shape t backwards", lambda: unfold_sampled_shape(EQ, [0, 2, 1], [[.5, .2]] * 3), ValueError,
     ["t (sample times)", "strictly increasing"]),
    ("unfold shape t nan", lambda: unfold_sampled_shape(EQ, [0, NAN], [[.5, .2]] * 2), ValueError,
     ["t (sample times)", "finite"]),
    # booleans are not numbers (numpy scalars are)
    ("sampled noise True", lambda: _simulate_sampled(paper_example(horizon=1.0, points=3), noise_std=True), ValueError,
     ["noise_std", "True"]),
    ("sampled saturation True", lambda: _simulate_sampled(paper_example(horizon=1.0, points=3), saturation=True),
     ValueError, ["saturation", "True"]),
    ("sampled assumed noise True", lambda: _simulate_sampled(paper_example(horizon=1.0, points=3),
                                                             assumed_noise_std=True), ValueError,
     ["assumed_noise_std", "True"]),
    ("parameters noise True", lambda: S.parameters(paper_example(), noise_std=True), ValueError, ["noise_std"]),
    ("parameters restitution True", lambda: S.parameters(paper_example(), restitution=True), ValueError,
     ["restitution must be in (0, 1], got True"]),
    ("copy0 (True, 0)", lambda: paper_example(copy0=(True, 0)), ValueError, ["copy0", "boolean"]),
    ("q0 (True, 0.5)", lambda: paper_example(q0=(True, 0.5)), ValueError, ["q0", "boolean"]),
    ("shape gains True", lambda: _shape_example(gains=(True, 1, 1, 1)), ValueError, ["gains", "boolean"]),
    ("shape gains scalar True", lambda: _shape_example(gains=True), ValueError, ["gains", "boolean"]),
    # options that are words
    ("sampled batch errors", lambda: _sampled_batch(errors="ignore"), ValueError, ["errors", "'raise' or 'keep'"]),
    # causes named
    ("sampled noise 1e154", lambda: _simulate_sampled(paper_example(horizon=1.0, points=3), noise_std=1e154),
     ValueError, ["noise_std = 1e+154", "longer side 3", "0 <= noise_std <= 3"]),
    ("sampled h 1e-300", lambda: _simulate_sampled(paper_example(horizon=1.0, points=3), h=1e-300),
     ValueError, ["sampling period h = 1e-300", "samples", "the limit of"]),
    ("sampled h 1e-7", lambda: _simulate_sampled(paper_example(), h=1e-7),
     ValueError, ["sampling period h = 1e-07 over the horizon T = 100", "1000000000 samples", "GiB of memory"]),
    ("exact points 1e8", lambda: simulate_exact(paper_example(points=100_000_000)), ValueError,
     ["points = 100000000", "GiB of memory"]),
    ("hybrid points 1e8", lambda: simulate_hybrid(paper_example(points=100_000_000)), ValueError,
     ["points = 100000000", "per hybrid point"]),
    ("exact grid 1e8", lambda: simulate_exact(paper_example(), t=range(100_000_000)),
     ValueError, ["points = 100000000"]),
    # the fold's range
    ("exact table 1e17 x 1", lambda: simulate_exact(paper_example().replace(table=Table(1e17, 1),
                                                                            reference=FreeBallReference(
                                                                                Table(1e17, 1), [1, .5], [1, .2]))),
     ValueError, ["table side L1 = 1e+17", "valid: L1 <= 4.5036e+06"]),
    ("exact horizon x speed, uniform grid", lambda: simulate_exact(paper_example(horizon=1e5, points=11).replace(
        reference=FreeBallReference(T31, [1, .5], [.1, 100])), impacts=False),
     ValueError, ["horizon T = 100000 x reference speed |dy2| = 100", "T <= 45036"]),
    ("exact triangle ball too fast", lambda: simulate_exact(paper_example().replace(
        table=EQ, reference=FreeBallReference(EQ, EQ.centroid, [1e6, 3e5]), q0=EQ.centroid, dq0=[1e6, 3e5],
        qhat0=EQ.centroid, vhat0=[1e6, 3e5], horizon=0.02, points=3)),
     ValueError, ["more than 10000 mirror crossings in the 0.01 s after t = 0", "method 'hybrid'"]),
    ("exact observer far out", lambda: simulate_exact(paper_example(qhat0=np.array([1e8, 0.0]), horizon=2.0, points=3),
                                                      impacts=False),
     ValueError, ["the run reaches |q_inf1| =", "qhat0", "4.5036e+06"]),
]


@pytest.mark.parametrize(("call", "error", "words"), [c[1:] for c in API], ids=[c[0] for c in API])
def test_api_rejects_bad_input_naming_the_parameter(call, error, words):
    with pytest.raises(error) as info:
        call()
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_save_checks_format_and_path(tmp_path):
    r = simulate_exact(paper_example(horizon=1.0, points=3))
    with pytest.raises(ValueError, match=r"output path must end in \.csv or \.npz"):
        r.save(tmp_path / "run.txt")


def test_writable_checks_leave_nothing_behind(tmp_path):
    from billiard_unfolding._validate import writable_dir, writable_file

    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        writable_file("--out", tmp_path / "file" / "run.csv", (".csv",))
    (tmp_path / "d.csv").mkdir()
    with pytest.raises(ValueError, match="is a directory"):
        writable_file("--out", tmp_path / "d.csv", (".csv",))
    (tmp_path / "d.csv").rmdir()
    writable_dir("--out", tmp_path / "a" / "b")  # creatable: probed, then removed
    writable_file("--out", tmp_path / "c" / "run.csv", (".csv",))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_spec_sampling_period_above_horizon_is_refused_before_work():
    from billiard_unfolding.studies.spec import SweepSpec, check_scenarios

    spec = SweepSpec.from_dict({"base": {"horizon": 2.0, "sampling_period": 5.0}})
    with pytest.raises(ValueError, match=r"scenario 0: sampling period h = 5.0 must not exceed the horizon T = 2.0"):
        check_scenarios(spec)


@pytest.mark.parametrize(("address", "words"), [
    ("tcp://127.0.0.1:1", ["tcp://127.0.0.1:1", "refused"]),
    ("nonsense://x", ["nonsense://x", "unknown address scheme"]),
    ("tcp://", ["tcp://"]),
])
def test_scheduler_address_fails_fast_and_names_the_cause(address, words, tmp_path):
    from billiard_unfolding.studies.cli import compare_spec
    from billiard_unfolding.studies.engine import SchedulerError, run_sweep

    with pytest.raises(SchedulerError) as info:
        run_sweep(compare_spec(samples=1, horizon=1.0), tmp_path / "out", scheduler=address, connect_timeout=2)
    for w in words:
        assert w in str(info.value)
    assert not (tmp_path / "out").exists()  # no sweep.json or parts left behind


def test_fmu_validate_on_a_file_that_is_not_a_zip(tmp_path):
    from billiard_unfolding.fmu.validate import validate

    f = tmp_path / "x.fmu"
    f.write_text("not a zip")
    assert validate(f) == [f"{f} is not an FMU: not a zip archive"]


# ------------------------------------------------------------------------- command line
def _spec(tmp_path, text):
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return str(p)


CLI = [
    # (id, args (callable of tmp_path), exit code, words in the output)
    ("simulate --out unwritable", lambda d: ["simulate", "--out", "/proc/no/such/run.csv"], 2,
     ["--out", "not writable"]),
    ("simulate --out under a file", lambda d: ["simulate", "--out", str(d / "f" / "run.csv")], 2,
     ["--out", "not a directory"]),
    ("simulate --out format", lambda d: ["simulate", "--out", str(d / "run.txt")], 2, ["--out", ".csv or .npz"]),
    ("simulate --figure format", lambda d: ["simulate", "--figure", str(d / "x.txt")], 2, ["--figure", ".png"]),
    ("simulate --horizon -1", lambda d: ["simulate", "--horizon", "-1"], 2, ["horizon T", "> 0"]),
    ("simulate --horizon nan", lambda d: ["simulate", "--horizon", "nan"], 2, ["horizon T", "> 0"]),
    ("simulate exact --horizon 1e300", lambda d: ["simulate", "--method", "exact", "--horizon", "1e300"], 2,
     ["horizon T", "at most"]),
    ("simulate hybrid --horizon 1e300", lambda d: ["simulate", "--horizon", "1e300"], 2, ["horizon T", "h_max"]),
    ("simulate --copy 1e6", lambda d: ["simulate", "--copy", "1000000", "0", "--horizon", "1", "--points", "3"], 1,
     ["simulation failed", "observer"]),
    ("simulate --copy int32", lambda d: ["simulate", "--copy", "2147483647", "0"], 2, ["copy", "resolve"]),
    ("simulate --table 0 1", lambda d: ["simulate", "--table", "0", "1"], 2, ["L1", "> 0"]),
    ("simulate --table 3 inf", lambda d: ["simulate", "--table", "3", "inf"], 2, ["L2", "> 0"]),
    ("simulate --points 1", lambda d: ["simulate", "--points", "1"], 2, ["points", ">= 2"]),
    ("simulate --restitution 0", lambda d: ["simulate", "--restitution", "0"], 2, ["restitution e"]),
    ("simulate --ball nan", lambda d: ["simulate", "--ball", "nan", "0", "0", "0"], 2, ["q0", "finite"]),
    ("simulate --ball outside", lambda d: ["simulate", "--ball", "1", "2", "0", "0"], 2, ["q0", "outside"]),
    ("simulate --ball dq inf", lambda d: ["simulate", "--ball", "1", "0", "inf", "0"], 2, ["dq0", "finite"]),
    ("simulate --observer nan", lambda d: ["simulate", "--observer", "nan", "0", "0", "0"], 2, ["qhat0"]),
    ("simulate --observer-gains 0", lambda d: ["simulate", "--observer-gains", "0", "1", "1", "1"], 2, ["gain"]),
    ("simulate --controller-gains nan", lambda d: ["simulate", "--controller-gains", "1", "nan", "1", "1"], 2,
     ["gain"]),
    ("simulate --reference outside", lambda d: ["simulate", "--reference", "9", "0", "1", "0"], 2,
     ["reference start"]),
    ("simulate exact e < 1", lambda d: ["simulate", "--method", "exact", "--restitution", "0.5"], 2,
     ["restitution"]),
    ("simulate --method rk4", lambda d: ["simulate", "--method", "rk4"], 2, ["--method", "'hybrid', 'exact'"]),
    ("compare --horizon -1", lambda d: ["compare", "--horizon", "-1", "--out", str(d / "c")], 2, ["horizon T"]),
    ("compare --samples 0", lambda d: ["compare", "--samples", "0", "--out", str(d / "c")], 2,
     ["--samples", "1<=x<=100000"]),
    ("compare --sampling-period 0", lambda d: ["compare", "--sampling-period", "0", "--out", str(d / "c")], 2,
     ["runs sampled only", "sampling period h > 0"]),
    ("compare --sampling-period nan", lambda d: ["compare", "--sampling-period", "nan", "--out", str(d / "c")], 2,
     ["sampling period h", ">= 0"]),
    ("sweep --workers 0", lambda d: ["sweep", "--example", "sweep", "--workers", "0", "--out", str(d / "s")], 2,
     ["--workers", "1<=x<=64"]),
    ("sweep without spec", lambda d: ["sweep", "--out", str(d / "s")], 2, ["SPEC.toml", "--example"]),
    ("compare h > horizon", lambda d: ["compare", "--sampling-period", "5", "--horizon", "2", "--out", str(d / "c")],
     2, ["sampling period h", "horizon T"]),
    ("compare --out under a file", lambda d: ["compare", "--out", str(d / "f" / "c"), "--samples", "1"], 2,
     ["--out", "not writable"]),
    ("compare refused scheduler", lambda d: ["compare", "--scheduler", "tcp://127.0.0.1:1", "--out", str(d / "c")], 1,
     ["tcp://127.0.0.1:1", "refused"]),
    ("sweep h > horizon", lambda d: ["sweep", _spec(d, "[base]\nhorizon = 2.0\nsampling_period = 3.0\n"),
                                     "--out", str(d / "s")], 2, ["sampling period h"]),
    ("sweep bad toml", lambda d: ["sweep", _spec(d, "[base\n"), "--out", str(d / "s")], 2, ["not valid TOML"]),
    ("sweep unknown parameter", lambda d: ["sweep", _spec(d, "[base]\nfoo = 1\n"), "--out", str(d / "s")], 2,
     ["unknown parameter 'foo'"]),
    ("fmu validate not a zip", lambda d: ["fmu", "validate", _spec(d, "x")], 1, ["not a zip archive"]),
    ("cosim --step > horizon", lambda d: ["cosim", "--step", "5", "--horizon", "2"], 2, ["--step", "(0, T]"]),
    ("cosim --step 0", lambda d: ["cosim", "--step", "0"], 2, ["--step", "(0, T]"]),
    ("cosim --step nan", lambda d: ["cosim", "--step", "nan"], 2, ["--step"]),
    # every output path is checked before the work
    ("cosim --ssp unwritable", lambda d: ["cosim", "--ssp", "/proc/x"], 2, ["--ssp", "not writable"]),
    ("cosim --ssp under a file", lambda d: ["cosim", "--ssp", str(d / "f" / "ssp")], 2, ["--ssp", "Not a directory"]),
    ("verify --json unwritable", lambda d: ["verify", "--json", "/proc/x.json"], 2, ["--json", "not writable"]),
    ("fmu build --out unwritable", lambda d: ["fmu", "build", "--out", "/proc/x"], 2, ["--out", "not writable"]),
    ("fmu build --out under a file", lambda d: ["fmu", "build", "--out", str(d / "f" / "x")], 2,
     ["--out", "Not a directory"]),
    ("reproduce --out unwritable", lambda d: ["reproduce", "--out", "/proc/x"], 2, ["--out", "not writable"]),
    ("sweep --out unwritable", lambda d: ["sweep", "--example", "sweep", "--out", "/proc/x"], 2,
     ["--out", "not writable"]),
    ("simulate --figure unwritable", lambda d: ["simulate", "--figure", "/proc/x.png"], 2,
     ["--figure", "not writable"]),
    # the range double precision folds: table sizes, copies, horizon x speed
    ("simulate exact --table 1e17 1", lambda d: ["simulate", "--table", "1e17", "1", "--method", "exact"], 2,
     ["table side L1 = 1e+17", "max(L) <= 4.5e+06 x min(L)", "valid: L1 <="]),
    ("simulate hybrid --table 1e12 1", lambda d: ["simulate", "--table", "1e12", "1"], 2,
     ["table side L1 = 1e+12", "max(L) <= 4.5e+06 x min(L)"]),
    ("simulate --table 1 1e12", lambda d: ["simulate", "--table", "1", "1e12", "--method", "exact"], 2,
     ["table side L2 = 1e+12"]),
    ("simulate exact horizon x speed", lambda d: ["simulate", "--method", "exact", "--horizon", "1e6", "--points", "11",
                                                  "--reference", "1", "0.5", "10", "0.2"], 2,
     ["horizon T = 1e+06 x reference speed |dy1| = 10", "T <= 450360"]),
    ("simulate hybrid horizon x speed", lambda d: ["simulate", "--horizon", "1e6", "--points", "11",
                                                   "--reference", "1", "0.5", "0.1", "100"], 2,
     ["reference speed |dy2| = 100", "T <= 45036"]),
    ("simulate --copy beyond the fold on a 3 x 1 table", lambda d: ["simulate", "--copy", "4503598", "0"], 2,
     ["copy0 (4503598, 0)", "axis 1", "4.5036e+06"]),
    # costs estimated before the work
    ("simulate --points 1e8", lambda d: ["simulate", "--points", "100000000"], 2,
     ["points = 100000000", "GiB of memory (estimate", "the limit of"]),
    ("simulate exact --points 1e8", lambda d: ["simulate", "--method", "exact", "--points", "100000000"], 2,
     ["points = 100000000", "per exact point"]),
    ("sweep samples = 100000000", lambda d: ["sweep", _spec(d, "[sweep]\nsamples = 100000000\n"), "--out",
                                             str(d / "s")], 2,
     ["samples = 100000000 x 1 grid point(s) = 100000000 scenarios needs about", "the limit of", "split"]),
]


@pytest.mark.parametrize(("args", "code", "words"), [c[1:] for c in CLI], ids=[c[0] for c in CLI])
def test_cli_rejects_bad_input_without_traceback(args, code, words, tmp_path):
    (tmp_path / "f").write_text("a file, not a directory")
    res = CliRunner().invoke(main, args(tmp_path))
    assert res.exit_code == code, res.output
    assert isinstance(res.exception, SystemExit), res.exception  # not a raw exception
    assert "Traceback" not in res.output
    for w in words:
        assert w in res.output, (w, res.output)
    # nothing was written for a rejected run
    assert sorted(p.name for p in tmp_path.iterdir() if p.name not in ("f", "spec.toml")) == []


def test_sweep_with_a_failing_scenario_exits_non_zero_saying_how_many_and_why(tmp_path):
    # valid parameters, but the hybrid model stops: the ball starts 3e6 from the observer, whose transient
    # drives more than max_events impacts (the compiled loop) or impacts too fast for CVODES to locate
    spec = _spec(tmp_path, "[sweep]\nbatch_size = 2\n[base]\nhorizon = 10.0\npoints = 3\nrestitution = 0.999\n"
                           "[grid]\ncopy = [[0, 0], [1000000, 0]]\n")
    res = CliRunner().invoke(main, ["sweep", spec, "--out", str(tmp_path / "s"), "--workers", "1",
                                    "--no-progress", "--no-plots"])
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    assert "1 of 2 scenario(s) failed" in res.output and "observer" in res.output
    assert (tmp_path / "s" / "results.parquet").exists()  # the table of the run is still written


# --------------------------------------------------------------- paths stay in --out
BAD_NAMES = ["/any/dir", "../../x", "..", ".", "...", "", "a/b", "a\\b", "x\0y", " x", 3]


@pytest.mark.parametrize("name", BAD_NAMES, ids=[repr(n) for n in BAD_NAMES])
def test_sweep_name_must_be_one_folder_name(name):
    from billiard_unfolding.studies.spec import SweepSpec

    with pytest.raises(ValueError, match=r"\[sweep\] name must be (one folder name|a string)"):
        SweepSpec.from_dict({"sweep": {"name": name}})


@pytest.mark.parametrize("stem", ["..", "."])
def test_spec_file_whose_stem_is_dots_only_is_refused(tmp_path, stem):
    from billiard_unfolding.studies.spec import load_spec

    p = tmp_path / f"{stem}.toml"
    p.write_text("[base]\nhorizon = 1.0\n")
    with pytest.raises(ValueError, match=r"the spec's name \(its file name without \.toml\) must be one folder"):
        load_spec(p)


@given(st.text(min_size=0, max_size=12))
def test_every_accepted_sweep_name_is_a_child_of_the_sweeps_folder(name):
    # property: a name either is refused or names exactly one folder directly under out/sweeps
    import posixpath

    from billiard_unfolding.studies.spec import check_name

    try:
        check_name("name", name)
    except ValueError:
        return
    root = "/r/out/sweeps"
    assert posixpath.dirname(posixpath.normpath(posixpath.join(root, name))) == root


def test_cli_sweep_with_an_escaping_name_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nname = "../../escaped"\n[base]\nhorizon = 1.0\n')
    res = CliRunner().invoke(main, ["sweep", str(spec), "--no-progress", "--no-plots"])
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert "[sweep] name must be one folder name" in res.output and "'../../escaped'" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]
    assert not (tmp_path.parent / "escaped").exists()


def test_fresh_never_deletes_through_a_symlinked_parts_folder(tmp_path):
    from billiard_unfolding.studies.engine import run_sweep
    from billiard_unfolding.studies.spec import SweepSpec

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    victim = elsewhere / "batch-00000.parquet"
    victim.write_text("not the sweep's")
    out = tmp_path / "out"
    out.mkdir()
    (out / "parts").symlink_to(elsewhere, target_is_directory=True)
    spec = SweepSpec.from_dict({"base": {"horizon": 1.0, "points": 3}})
    with pytest.raises(ValueError, match="symbolic link"):
        run_sweep(spec, out, in_process=True, progress=False, fresh=True)
    assert victim.read_text() == "not the sweep's"


def test_fresh_unlinks_a_symlinked_part_file_not_its_target(tmp_path):
    from billiard_unfolding.studies.engine import run_sweep
    from billiard_unfolding.studies.spec import SweepSpec

    victim = tmp_path / "victim.parquet"
    victim.write_text("not the sweep's")
    out = tmp_path / "out"
    (out / "parts").mkdir(parents=True)
    (out / "parts" / "batch-00007.parquet").symlink_to(victim)
    spec = SweepSpec.from_dict({"base": {"horizon": 1.0, "points": 3}})
    run_sweep(spec, out, in_process=True, progress=False, fresh=True)
    assert victim.read_text() == "not the sweep's"
    assert not (out / "parts" / "batch-00007.parquet").is_symlink()


# ------------------------------------------------------- network waits are bounded
def _server(reply: bytes | None):
    """A TCP server in a thread that accepts every connection and sends ``reply`` (None: never answers)."""
    import socket
    import threading

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(8)
    held = []

    def serve():
        while True:
            try:
                c, _ = sock.accept()
            except OSError:
                return
            held.append(c)
            if reply is not None:
                c.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    return sock, held


@pytest.mark.parametrize(("reply", "cause"), [
    (None, "no answer"),
    (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" + b"x" * 64, "not Dask's protocol"),
], ids=["accepts and never answers", "an HTTP server"])
def test_scheduler_that_does_not_speak_dask_fails_within_the_timeout(tmp_path, reply, cause):
    import threading

    from billiard_unfolding.studies.cli import compare_spec
    from billiard_unfolding.studies.engine import run_sweep

    sock, held = _server(reply)
    address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    box = {}

    def run():
        try:
            run_sweep(compare_spec(samples=1, horizon=1.0), tmp_path / "out", scheduler=address, connect_timeout=1)
        except Exception as exc:
            box["exc"] = exc

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(60)  # a hang guard (60 x the timeout), not a speed measurement
    try:
        assert not th.is_alive(), "run_sweep was still waiting on the server 60 s after a 1 s connect timeout"
        msg = str(box.get("exc"))
        assert type(box.get("exc")).__name__ == "SchedulerError", msg
        assert address in msg and "within 1 s" in msg and cause in msg, msg
        assert not (tmp_path / "out").exists()
    finally:
        sock.close()
        for c in held:
            c.close()


def test_sweep_records_a_scenario_above_the_memory_limit_as_failed_and_goes_on(tmp_path):
    # h = 1e-7 over 60 s is 6e8 samples (~500 GiB): refused by its estimate, recorded, the others run
    spec = _spec(tmp_path, "[sweep]\nbatch_size = 1\n[base]\nhorizon = 60.0\n"
                           "[grid]\nsampling_period = [0.05, 1e-7]\npoints = [61, 100000000]\n")
    res = CliRunner().invoke(main, ["sweep", spec, "--out", str(tmp_path / "s"), "--workers", "1",
                                    "--no-progress", "--no-plots"])
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    import pandas as pd

    t = pd.read_parquet(tmp_path / "s" / "results.parquet")
    assert len(t) == 4
    ok = t[t["error"] == ""]
    assert list(ok["h"]) == [0.05, 0.05] and ok["converged"].all()  # the sampled runs ignore points
    bad = t[t["error"] != ""]
    assert len(bad) == 2 and set(bad["h"]) == {1e-7}
    assert all(e.startswith("ResourceLimitError: sampling period h = 1e-07 over the horizon T = 60 (600000000 "
                            "samples) needs about") for e in bad["error"]), list(bad["error"])
    assert "2 of 4 scenario(s) failed" in res.output and "ResourceLimitError" in res.output


def test_continuous_time_scenario_above_the_memory_limit_is_recorded_as_failed():
    from billiard_unfolding.studies import run_scenario
    from billiard_unfolding.studies.spec import SweepSpec

    rows = SweepSpec.from_dict({"grid": {"points": [61, 100_000_000]}, "base": {"horizon": 6.0}}).scenarios()
    good, bad = (run_scenario(r) for r in rows)
    assert good["error"] == "" and good["method"] == "exact"
    assert bad["error"].startswith("ResourceLimitError: points = 100000000 needs about 29.8 GiB"), bad["error"]


# ------------------------------------------------ the closed form's long-horizon precision
def _theorem2_error(scenario, T):
    """``q_inf - y_inf`` at ``T`` from Theorem 2 alone: ``expm(A T) e(0)`` per axis (SciPy).

    ``A`` in the paper's error coordinates ``(q - y, dq - dy, q - qh, dq - vh)``.
    """
    from billiard_unfolding.controller import error_dynamics_matrix
    from scipy.linalg import expm

    g, ref = scenario.gains, scenario.reference
    out = []
    for j in (0, 1):
        A = error_dynamics_matrix(*g.axis(j))
        q, dq = scenario.q0_inf[j], scenario.dq0_inf[j]
        e0 = np.array([q - ref.start[j], dq - ref.velocity[j], q - scenario.qhat0[j], dq - scenario.vhat0[j]])
        out.append((expm(A * T) @ e0)[0])
    return np.array(out)


@pytest.mark.parametrize(("horizon", "points"), [(1e4, 1001), (1e5, 1001), (1e6, 11)])
def test_closed_form_on_long_horizons_agrees_with_theorem2(horizon, points):
    # powers of expm(M h) on these grids lost 2e-5, 1e-2 and 18 (in P_inf) in double precision
    sc = paper_example(horizon=horizon, points=points)
    r = simulate_exact(sc, impacts=False)
    want = _theorem2_error(sc, horizon)
    got = r.q_inf[-1] - r.y_inf[-1]
    assert np.all(np.abs(got - want) <= 1e-8), (got, want)


# ------------------------------------------------------------------ boxes in n dimensions
@given(st.lists(st.floats(0.1, 10.0), min_size=1, max_size=6))
def test_box_diameter_is_the_largest_distance_between_its_corners(lengths):
    import itertools

    from billiard_unfolding import Box

    corners = np.array(list(itertools.product(*[(0.0, v) for v in lengths])))
    want = max(np.linalg.norm(a - b) for a in corners for b in corners)
    assert Box(*lengths).scale == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("n", [12, 13, 40])
def test_box_with_many_sides_needs_no_vertices_for_its_diameter(n):
    from billiard_unfolding import Box

    b = Box(*range(1, n + 1))
    assert b.scale == pytest.approx(math.sqrt(sum(k * k for k in range(1, n + 1))), rel=1e-15)
    assert "vertices" not in b.__dict__  # the 2^n corners were never built
    assert bool(b.contains(np.arange(1, n + 1) / 2.0))


# ------------------------------------------------------------- what the FMUs refuse
@pytest.mark.parametrize("fmi", ["2", "3"])
def test_cosim_refuses_what_the_fmu_refuses_with_the_same_limit(fmu_dir, fmi):
    """One copy-index limit (MAX_COPY, generated into the FMUs): the command line refuses past it, naming it."""
    from billiard_unfolding.tables import MAX_COPY

    res = CliRunner().invoke(main, ["cosim", "--copy", "0", str(MAX_COPY + 1), "--horizon", "1", "--points", "3",
                                    "--fmi", fmi, "--fmu-dir", str(fmu_dir)])
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    for w in ("copy0", f"[-{MAX_COPY}, {MAX_COPY}]"):
        assert w in res.output, (w, res.output)
    # the FMU itself refuses the same value (its range comes from the same MAX_COPY), with its message
    from billiard_unfolding.cosim.loop import _Slave

    with pytest.raises(RuntimeError, match=r"copy0_2 = .* is out of range: valid range is \[-4\.5036e\+06"):
        _Slave(fmu_dir / f"fmi{fmi}" / "UnfoldingController.fmu", {"copy0_2": MAX_COPY + 1}, "limit")
    _Slave(fmu_dir / f"fmi{fmi}" / "UnfoldingController.fmu", {"copy0_2": MAX_COPY}, "limit").close()


@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0),
       st.floats(0.0, 3.0), st.floats(0.0, 3.0))
def test_every_start_the_fold_check_accepts_folds_back_to_1e9_of_the_shorter_side(e1, e2, f1, f2, c1, c2):
    # property: tables up to 1e3 x 1e-3 and copies up to 3 x the limit; accepted -> the fold returns q
    from billiard_unfolding._limits import check_fold_range

    L = np.array([10.0 ** e1, 10.0 ** e2])
    tab = Table(*L)
    q = np.array([f1, f2]) * L
    most = 1e-9 * L.min() / np.finfo(float).eps  # |q_inf| the rule allows
    copy = tuple(int(c * most / Lj) for c, Lj in zip((c1, c2), L, strict=True))
    try:  # refused by the scenario (copy index) or by the fold's range
        check_fold_range(paper_example(horizon=1.0, points=3).replace(
            table=tab, reference=FreeBallReference(tab, q, [0.0, 0.0]), q0=q, dq0=np.zeros(2), copy0=copy))
    except ValueError:
        return
    assert np.all(np.abs(tab.fold(tab.unfold(q, copy)) - q) <= 1e-9 * L.min())
