"""The FMUs: build, validation, outputs against independent computations, co-simulation, importers."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from analytic import flight_state, flights
from billiard_unfolding import FreeBallReference, Gains, Table, paper_example, simulate, simulate_plant
from billiard_unfolding.cosim import cosimulate
from billiard_unfolding.cosim.loop import _Slave, fmu_parameters, parameter_type
from billiard_unfolding.fmu.build import MODELS, VERSIONS, find_compiler, fmi_headers
from billiard_unfolding.tables import MAX_COPY
from scipy.linalg import expm

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")

ALL = [(v, m) for v in VERSIONS for m in MODELS]
HERE = Path(__file__).parent


def fmu_path(d, version, model):
    return d / f"fmi{version}" / f"{model}.fmu"


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize(("version", "model"), ALL)
def test_validate_fmu_no_problems(fmu_dir, version, model):
    from billiard_unfolding.fmu.validate import validate
    from fmpy.validation import validate_fmu

    f = fmu_path(fmu_dir, version, model)
    assert validate_fmu(str(f)) == []
    assert validate(f) == []  # plus a run of each interface type
    with zipfile.ZipFile(f) as zf:
        names = set(zf.namelist())
    assert "sources/buildDescription.xml" in names and "sources/model.c" in names


def test_only_fmi_symbols_exported(fmu_dir, tmp_path):
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not installed")
    for version, model in ALL:
        with zipfile.ZipFile(fmu_path(fmu_dir, version, model)) as zf:
            so = next(n for n in zf.namelist() if n.endswith(".so"))
            zf.extract(so, tmp_path / f"{version}{model}")
        out = subprocess.run(
            [nm, "-D", "--defined-only", str(tmp_path / f"{version}{model}" / so)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        syms = [line.split()[-1] for line in out.splitlines() if line.strip()]
        assert syms and all(s.startswith(f"fmi{version}") for s in syms), syms


# ------------------------------------------------------------------------------ plant
def plant_impacts_cs(path, start, t_end, h):
    """Run the plant FMU in Co-Simulation; collect every impact (time, wall) from its outputs."""
    p = _Slave(path, start, "plant")
    walls = ("R", "T", "L", "B")
    try:
        tv = [p.vr[f"t_impact_{w}"] for w in walls]
        cv = [p.vr[f"impacts_{w}"] for w in walls]
        counts = [0] * 4
        out = []
        n = round(t_end / h)
        for k in range(n):
            p.step(k * h, h)
            times, c = p.get_reals(tv), p.get_ints(cv)
            for w in range(4):
                assert c[w] - counts[w] in (0, 1)  # h is shorter than two impacts on one edge
                if c[w] > counts[w]:
                    out.append((times[w], walls[w]))
                counts[w] = c[w]
        return sorted(out, key=lambda p_: (p_[0], "LRBT".index(p_[1])))  # face order, as FreeBallReference.impacts
    finally:
        p.close()


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize(("q0", "v"), [((1.0, 0.0), (-1.0, 1.0)), ((0.3, 0.7), (1.2345678, -0.7654321))])
def test_plant_cs_impact_times_match_free_ball(fmu_dir, version, q0, v):
    table = Table(3.0, 1.0)
    ref = FreeBallReference(table, q0, v)
    t_end = 39.5  # between impacts: one exactly at the end falls on either side by rounding
    expected = ref.impacts(t_end)
    got = plant_impacts_cs(
        fmu_path(fmu_dir, version, "RectangularBilliard"),
        {"q0_1": q0[0], "q0_2": q0[1], "dq0_1": v[0], "dq0_2": v[1]},
        t_end,
        0.05,
    )
    assert [w for _, w in got] == [w for _, w in expected]
    err = max(abs(a - b) for (a, _), (b, _) in zip(got, expected, strict=True))
    assert err <= 1e-9, err


def on_grid(res, t):
    """Rows of an fmpy result at the times t (ME results also hold rows at events: keep the last)."""
    idx = np.searchsorted(res["time"], t + 1e-9, side="right") - 1
    assert np.allclose(res["time"][idx], t, atol=1e-9)
    return res[idx]


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("kind", ["ModelExchange", "CoSimulation"])
def test_plant_runs_match_casadi_plant(fmu_dir, version, kind):
    """Plant FMU under a constant force vs the CasADi hybrid plant (simulate_plant)."""
    from fmpy import simulate_fmu

    table = Table(3.0, 1.0)
    u = (0.3, -0.5)
    t = np.linspace(0.0, 10.0, 201)
    ref = simulate_plant(table, [1.0, 0.5], [-1.0, 1.0], t, force=lambda tt: [u[0], u[1]])
    start = {"q0_1": 1.0, "q0_2": 0.5, "dq0_1": -1.0, "dq0_2": 1.0, "u1": u[0], "u2": u[1]}
    res = simulate_fmu(
        str(fmu_path(fmu_dir, version, "RectangularBilliard")),
        fmi_type=kind,
        stop_time=10.0,
        output_interval=0.05,
        start_values=start,
        relative_tolerance=1e-10,
        output=["q1", "q2", "impacts"],
    )
    res = on_grid(res, t)
    q = np.column_stack([res["q1"], res["q2"]])
    tol = 1e-6 if kind == "CoSimulation" else 1e-5  # ME: CVode and its event location
    assert np.max(np.abs(q - ref.q)) < tol
    assert res["impacts"][-1] == len(ref.impacts)


@pytest.mark.parametrize("version", VERSIONS)
def test_plant_zeno_ends_in_resting_contact(fmu_dir, version):
    """e = 1/2 under a constant push onto B from rest at height 1/2 (g = 1): impacts at
    1, 2, 2.5, 2.75, ... accumulating at t = 3; then the ball rests on B, never below it."""
    p = _Slave(
        fmu_path(fmu_dir, version, "RectangularBilliard"),
        {"restitution": 0.5, "q0_1": 1.5, "q0_2": 0.5, "dq0_1": 0.0, "dq0_2": 0.0, "u2": -1.0},
        "zeno",
    )
    try:
        q2, contact, last = [], None, None
        for k in range(400):
            p.step(k * 0.01, 0.01)
            q2.append(p.get_reals([p.vr["q2"]])[0])
        contact = p.get_ints([p.vr["contact2"], p.vr["impacts_B"]])
        last = p.get_reals([p.vr["t_impact_B"], p.vr["dq2"]])
    finally:
        p.close()
    assert min(q2) >= 0.0
    assert contact[0] == -1 and q2[-1] == 0.0 and last[1] == 0.0
    # the rest of the sequence after a rebound below v_rest = 1e-6 lasts < 4e-6 s
    assert abs(last[0] - 3.0) < 1e-5
    # the n-th impact rebounds at 0.5^n: resting from the first n with 0.5^n < v_rest
    assert contact[1] == math.ceil(math.log(1e-6) / math.log(0.5))


# ------------------------------------------------------------------------- controller
@pytest.mark.parametrize("version", VERSIONS)
def test_controller_me_matches_hybrid(fmu_dir, version):
    """Controller ME (fmpy's CVode) fed the hybrid run's ball position reproduces its observer and force."""
    from fmpy import simulate_fmu

    s = paper_example(horizon=20.0, points=4001)
    h = simulate(s)
    ctrl, _ = fmu_parameters(s)
    start = {k: v for k, v in ctrl.items() if k not in ("q1", "q2")}
    signals = np.array(
        list(zip(h.t, h.q[:, 0], h.q[:, 1], strict=True)), dtype=[("time", float), ("q1", float), ("q2", float)]
    )
    res = simulate_fmu(
        str(fmu_path(fmu_dir, version, "UnfoldingController")),
        fmi_type="ModelExchange",
        stop_time=20.0,
        output_interval=0.005,
        start_values=start,
        input=signals,
        relative_tolerance=1e-9,
        output=["qhat1", "qhat2", "vhat1", "vhat2", "qinf1", "qinf2"],
    )
    res = on_grid(res, h.t)
    qinf = np.column_stack([res["qinf1"], res["qinf2"]])
    assert np.max(np.abs(qinf - h.q_inf)) < 1e-9  # reconstruction exact
    est = np.column_stack([res["qhat1"], res["qhat2"], res["vhat1"], res["vhat2"]])
    # fmpy sets ME inputs at the output points only (held over 0.005 s): |dq| 0.005 bounds the error
    assert np.max(np.abs(est - np.column_stack([h.qhat, h.vhat]))) < 1e-2


def transversal_scenario(**kw):
    """Observer started at the true state; every impact transversal (|normal speed| > 0.3)."""
    tab = Table(3.0, 1.0)
    base = {
        "reference": FreeBallReference(tab, [1.0, 0.5], [1.0, 0.45]),
        "q0": np.array([1.2, 0.4]),
        "dq0": np.array([0.8, 0.7]),
        "copy0": (0, 0),
        "qhat0": np.array([1.2, 0.4]),
        "vhat0": np.array([0.8, 0.7]),
        "horizon": 20.0,
        "points": 401,
    }
    base.update(kw)
    return paper_example(**base)


def _is_order_one(steps, errs, spread=10.0):
    """``err(h) = O(h)``: ``err / h`` stays within a factor ``spread`` while ``h`` shrinks 8-16x.

    Between impacts the sampled loop (ZOH on u) tends to the continuous one at order 1;
    an impact inside a sampling period adds an ``O(h)`` kick ``2 |a| (t_k - t_impact)``
    whose constant depends on where the impact falls in the period, so the error is
    ``O(h)`` without halving exactly at each halving of ``h``.  A wrong rule (a lost copy,
    a sign) gives an ``O(1)`` error: ``err / h`` then grows like ``1 / h``.
    """
    ratio = np.array(errs) / np.array(steps)
    return ratio.max() / ratio.min() < spread, ratio


def test_cosim_converges_to_continuous_loop_at_order_one(fmu_dir):
    """Without impacts (a large table): order 1 exactly, through the FMUs."""
    from billiard_unfolding import Gains, Scenario

    tab = Table(100.0, 100.0)
    s = Scenario(tab, FreeBallReference(tab, [50.0, 50.5], [1.0, 0.45]), Gains(), q0=np.array([50.2, 50.4]),
                 dq0=np.array([0.8, 0.7]), qhat0=np.array([50.2, 50.4]), vhat0=np.array([0.8, 0.7]), horizon=20.0,
                 points=401)
    h = simulate(s, method="exact")
    steps = (0.05, 0.025, 0.0125, 0.00625)
    errs = []
    for step in steps:
        r = cosimulate(s, step=step, plant="fmu", fmu_dir=fmu_dir)
        assert len(r.impacts) == 0
        errs.append(float(np.abs(r.q_inf - h.q_inf).max()))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 0.95) & (orders < 1.05)), orders


def test_cosim_with_impacts_converges_at_order_one(fmu_dir):
    s = transversal_scenario()
    h = simulate(s)
    steps = (0.05, 0.025, 0.0125, 0.00625, 0.003125)
    errs = []
    for step in steps:
        r = cosimulate(s, step=step, plant="fmu", fmu_dir=fmu_dir)
        early = [i.edge for i in r.impacts if i.time < 19.0]  # one near T = 20 may fall after it
        assert early == [i.edge for i in h.impacts if i.time < 19.0]
        errs.append(float(np.abs(r.q_inf - h.q_inf).max()))
    ok, ratio = _is_order_one(steps, errs)
    assert ok and errs[-1] < 2e-3, (errs, ratio)


def test_cosim_paper_example_tracks(fmu_dir):
    s = paper_example()
    r2 = cosimulate(s, step=0.01, fmi=2, plant="fmu", fmu_dir=fmu_dir)
    r3 = cosimulate(s, step=0.01, fmi=3, plant="casadi", fmu_dir=fmu_dir)
    h = simulate(s)
    # FMI 2 = FMI 3 and plant FMU (closed-form flights in C) = CasADi hybrid plant (CVODES
    # with events, tol 1e-12, restarted at each of the 10^4 steps: ~1e-11 per step, grown
    # to ~1.5e-7 by the near-grazing impacts on B around t = 10)
    np.testing.assert_allclose(r2.q, r3.q, atol=1e-6)
    assert np.max(np.abs(r3.q_inf - r3.info["q_inf_true"])) < 1e-9  # reconstruction exact
    assert np.max(np.abs(r2.q_inf - h.q_inf)) < 0.1
    late = r2.t > 50
    assert np.max(r2.tracking_error_inf[late]) < 0.02  # the O(h) offset of the sampled loop
    assert [i.edge for i in r2.impacts[:10]] == [i.edge for i in h.impacts[:10]]


def test_cosim_tracks_random_initial_states(fmu_dir, rng):
    tab = Table(3.0, 1.0)
    for _ in range(4):
        q0 = rng.uniform([0, 0], tab.lengths)
        dq0 = rng.uniform(-1.5, 1.5, 2)
        s = paper_example(q0=q0, dq0=dq0, copy0=(0, 0), horizon=40.0, points=401)
        r = cosimulate(s, step=0.01, plant="casadi", fmu_dir=fmu_dir)
        assert np.max(np.abs(r.q_inf - r.info["q_inf_true"])) < 1e-9
        assert r.tracking_error_inf[0] > 0.05 or np.linalg.norm(dq0 - [1, 0.2]) > 0.05
        assert r.tracking_error_inf[-1] < 0.03


def test_reconstruction_breaks_when_the_ball_crosses_two_edges_per_step(fmu_dir):
    """|dq2| h = 1.25 > L2: the copies j +- 2 are not candidates, the copy index is lost."""
    s = paper_example(dq0=np.array([3.0, 2.5]), horizon=20.0, points=41)
    ok = cosimulate(s.replace(points=201), step=0.1, plant="casadi", fmu_dir=fmu_dir)
    assert np.max(np.abs(ok.q_inf - ok.info["q_inf_true"])) < 1e-9
    bad = cosimulate(s, step=0.5, plant="casadi", fmu_dir=fmu_dir)
    assert np.max(np.abs(bad.q_inf - bad.info["q_inf_true"])) > 1.0


@pytest.mark.parametrize("bad", [0.0, 1.5, float("nan")])
def test_controller_rejects_a_bad_restitution(fmu_dir, capfd, bad):
    """The controller's restitution (what its estimator's filter assumes at the edges) must be in (0, 1]."""
    from fmpy import simulate_fmu
    from fmpy.fmi1 import FMICallException  # fmpy raises it for every FMI version

    with pytest.raises(FMICallException, match="SetReal"):
        simulate_fmu(str(fmu_path(fmu_dir, 2, "UnfoldingController")), start_values={"restitution": bad},
                     stop_time=0.1)
    out = capfd.readouterr().out
    assert "restitution" in out and ("(0, 1]" in out or "not a finite number" in out), out


def test_cosim_rejects_bad_arguments(fmu_dir):
    s = paper_example(horizon=1.0, points=11)
    for kw, word in (({"step": 0.0}, "step"), ({"fmi": 4}, "fmi"), ({"plant": "x"}, "plant")):
        with pytest.raises(ValueError, match=word):
            cosimulate(s, fmu_dir=fmu_dir, **kw)


def test_ssp_runs_with_fmpy(fmu_dir, tmp_path):
    from billiard_unfolding.cosim.ssp import run_ssp, write_ssp

    s = paper_example(horizon=20.0, points=201)
    path = write_ssp(s, tmp_path, fmu_dir=fmu_dir)
    assert path.name == "closed_loop.ssp"
    res = run_ssp(path, 20.0, 0.01)
    r = cosimulate(s, step=0.01, fmu_dir=fmu_dir)
    # fmpy's SSP master delays each input by one step: close to, not equal to, our loop
    q = np.column_stack([res["plant.q1"], res["plant.q2"]])[-1]
    assert np.max(np.abs(q - r.q[-1])) < 0.05


# ---------------------------------------------------------------------------- C harness
def harness(fmu_dir, tmp_path, version, model):
    from fmpy import read_model_description

    cc = find_compiler()
    exe = tmp_path / f"harness{version}_{model}"
    inp = "q1" if model == "UnfoldingController" else "u1"
    subprocess.run(
        [
            cc,
            "-std=c99",
            "-D_POSIX_C_SOURCE=199309L",
            "-O1",
            "-g",
            "-Wall",
            "-Wextra",
            "-Werror",
            f"-DFMI_VERSION={version}",
            f'-DVR_IN_NAME="{inp}"',
            "-I",
            str(fmi_headers()),
            "-o",
            str(exe),
            str(HERE / "c" / "harness.c"),
            "-ldl",
            "-lm",
        ],
        check=True,
    )
    f = fmu_path(fmu_dir, version, model)
    md = read_model_description(str(f))
    so = tmp_path / f"{model}{version}"
    with zipfile.ZipFile(f) as zf:
        member = next(n for n in zf.namelist() if n.endswith(".so"))
        zf.extract(member, so)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    if model == "UnfoldingController":
        args = [vr["q1"], vr["q2"], vr["u1"], vr["L1"], vr["l11"], 0.0]
    else:
        args = [vr["u1"], vr["u2"], vr["q1"], vr["L1"], vr["restitution"], 1.5]
    return [str(exe), str(so / member), str(version), md.guid, *map(str, args)]


@pytest.mark.parametrize(("version", "model"), ALL)
@pytest.mark.parametrize("mode", ["cycles", "bad", "overflow"])
def test_c_harness(fmu_dir, tmp_path, version, model, mode):
    cmd = [*harness(fmu_dir, tmp_path, version, model), mode]
    vg = shutil.which("valgrind")
    if vg:
        cmd = [vg, "-q", "--error-exitcode=99", "--leak-check=full", "--errors-for-leak-kinds=definite", *cmd]
    env = dict(os.environ)
    from fmpy import read_model_description  # the overflow cases also set copy0_1 (both models have it)

    md = read_model_description(str(fmu_path(fmu_dir, version, model)))
    if any(v.name == "copy0_1" for v in md.modelVariables):
        env["HARNESS_INT_VR"] = str(next(v.valueReference for v in md.modelVariables if v.name == "copy0_1"))
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "FAIL" not in proc.stdout and "failures: 0" in proc.stdout
    if vg:
        assert "definitely lost" not in proc.stderr and "ERROR SUMMARY" not in proc.stderr, proc.stderr


# -------------------------------------------------------------- directional derivatives
class _Model:
    """A Model Exchange instance through fmpy's low-level API (FMI 2 or 3)."""

    def __init__(self, path, start):
        from ctypes import c_double

        from fmpy import extract, read_model_description

        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.v3 = self.md.fmiVersion.startswith("3")
        kw = {
            "guid": self.md.guid,
            "unzipDirectory": self.dir,
            "modelIdentifier": self.md.modelExchange.modelIdentifier,
            "instanceName": "me",
        }
        if self.v3:
            from fmpy.fmi3 import FMU3Model

            self.fmu = FMU3Model(**kw)
            self.fmu.instantiate()
            self.fmu.enterInitializationMode()
        else:
            from fmpy.fmi2 import FMU2Model

            self.fmu = FMU2Model(**kw)
            self.fmu.instantiate()
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        for k, v in start.items():
            self.set(k, v)
        self.fmu.exitInitializationMode()
        if self.v3:
            self.fmu.updateDiscreteStates()
        else:
            self.fmu.newDiscreteStates()
        self.fmu.enterContinuousTimeMode()
        self.states = [d.variable.derivative.name for d in self.md.derivatives]
        self._c_double = c_double

    def set(self, name, value):
        vr = [self.vr[name]]
        typ = parameter_type(name, 3 if self.v3 else 2)
        if typ == "Boolean":
            self.fmu.setBoolean(vr, [bool(value)])
        elif typ == "Enumeration":
            (self.fmu.setInt64 if self.v3 else self.fmu.setInteger)(vr, [int(value)])
        elif typ == "Integer":
            (self.fmu.setInt32 if self.v3 else self.fmu.setInteger)(vr, [int(value)])
        else:
            (self.fmu.setFloat64 if self.v3 else self.fmu.setReal)(vr, [float(value)])

    def get(self, names):
        return np.array((self.fmu.getFloat64 if self.v3 else self.fmu.getReal)([self.vr[n] for n in names]))

    def set_states(self, x):
        arr = (self._c_double * len(x))(*x)
        self.fmu.setContinuousStates(arr, len(x))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.mark.parametrize(("version", "model"), ALL)
def test_directional_derivatives_match_finite_differences(fmu_dir, version, model):
    if model == "UnfoldingController":
        start = {"q1": 1.3, "q2": 0.4, "qhat0_1": 0.5, "qhat0_2": 2.2, "vhat0_1": -0.3, "vhat0_2": 0.7}
        inputs = ["q1", "q2"]
        x0 = [0.5, 2.2, -0.3, 0.7]
    else:
        start = {"u1": 0.3, "u2": -0.5, "q0_1": 1.2, "q0_2": 0.4, "dq0_1": 0.5, "dq0_2": -0.2}
        inputs = ["u1", "u2"]
        x0 = [1.2, 0.4, 0.5, -0.2]
    m = _Model(fmu_path(fmu_dir, version, model), start)
    try:
        md = m.md
        unknowns = [d.variable.name for d in md.derivatives] + [
            o.variable.name for o in md.outputs if o.variable.type in ("Real", "Float64")
        ]
        knowns = inputs + m.states
        m.set_states(x0)
        base_in = {n: start[n] for n in inputs}
        f0 = m.get(unknowns)
        eps = 1e-6
        for k in knowns:
            if k in inputs:
                m.set(k, base_in[k] + eps)
                f1 = m.get(unknowns)
                m.set(k, base_in[k])
            else:
                x = list(x0)
                x[m.states.index(k)] += eps
                m.set_states(x)
                f1 = m.get(unknowns)
                m.set_states(x0)
            fd = (f1 - f0) / eps
            uvr = [m.vr[n] for n in unknowns]
            dd = np.array(m.fmu.getDirectionalDerivative(uvr, [m.vr[k]], [1.0]))
            assert np.allclose(dd, fd, atol=1e-6), (k, dict(zip(unknowns, dd - fd, strict=True)))
    finally:
        m.close()


# ------------------------------------------------------------------ other importers
# installed by `make importers` (which `make test` runs) into BILLIARD_TOOLS
TOOLS = Path(os.environ.get("BILLIARD_TOOLS", Path.home() / ".cache" / "billiard-unfolding" / "tools"))


@pytest.mark.parametrize(("version", "model"), ALL)
def test_fmutool_check_has_no_findings(fmu_dir, version, model):
    exe = TOOLS / "fmutool" / "bin" / "fmutool"
    if not exe.is_file():
        pytest.skip("fmutool not installed: run `make importers`")
    proc = subprocess.run(
        [str(exe), "-input", str(fmu_path(fmu_dir, version, model)), "-check"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    assert f"compliant with FMI-{version}.0" in log and f"No semantic error against the FMI-{version}" in log, log
    assert "ERROR" not in log and "WARNING" not in log, log


@pytest.mark.parametrize(("version", "model"), ALL)
@pytest.mark.parametrize("mode", ["co-simulation", "model-exchange"])
def test_fmi_sim_runs(fmu_dir, tmp_path, version, model, mode):
    """fmi-sim (Rust, crates.io): the plant against the free ball in closed form; the
    controller (constant input) against fmpy (CS: bitwise the same calls; ME: fmi-sim's
    forward Euler with h = 0.01 vs fmpy's CVode, an O(h) difference)."""
    from fmpy import simulate_fmu

    exe = TOOLS / "fmi-sim" / "bin" / "fmi-sim"
    if not exe.is_file():
        pytest.skip("fmi-sim not installed: run `make importers`")
    f = fmu_path(fmu_dir, version, model)
    out = tmp_path / "out.csv"
    proc = subprocess.run(
        [str(exe), "--model", str(f), "-o", str(out), mode, "--step", "0.01", "-f", "10", "-n", "0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    d = np.genfromtxt(out, delimiter=",", names=True)
    assert d["time"][-1] == pytest.approx(10.0)
    if model == "RectangularBilliard":
        exact = Table(3.0, 1.0).fold(np.array([1.0, 0.0]) + np.array([-1.0, 1.0]) * d["time"][:, None])
        assert np.max(np.abs(np.column_stack([d["q1"], d["q2"]]) - exact)) < 1e-9
        k = np.searchsorted(d["time"], 9.5)  # impacts at t = 10 itself fall either side of the last step
        assert d["impacts"][k] == len(FreeBallReference(Table(3.0, 1.0), [1, 0], [-1, 1]).impacts(d["time"][k]))
    else:
        kind = "CoSimulation" if mode == "co-simulation" else "ModelExchange"
        r = simulate_fmu(str(f), fmi_type=kind, stop_time=10.0, output_interval=0.01)
        n = min(len(d), len(r))
        # CS: the observer is discretised for each step size, and fmi-sim's steps differ from
        # fmpy's by rounding (accumulated time): ~1e-12 by t = 10
        tol = 1e-10 if kind == "CoSimulation" else 0.05
        assert np.max(np.abs(d["u1"][:n] - r["u1"][:n])) < tol


def test_maestro_closed_loop_matches_fmpy(fmu_dir, tmp_path):
    """INTO-CPS Maestro (Maven Central) co-simulates the two FMI 2.0 FMUs from a multi-model
    JSON; its plant trajectory equals fmpy's closed loop (cosimulate)."""
    from billiard_unfolding.cosim.maestro import run_maestro

    lib = TOOLS / "maestro" / "lib"
    if not (TOOLS / "maestro" / ".installed").is_file() or shutil.which("java") is None:
        pytest.skip("Maestro not installed: run `make importers` (needs java and mvn)")
    s = paper_example(horizon=20.0, points=2001)
    res = run_maestro(s, lib, tmp_path, fmu_dir, step=0.01)
    r = cosimulate(s, step=0.01, fmu_dir=fmu_dir)
    idx = np.searchsorted(r.t, res["time"] - 1e-9)
    q = np.column_stack([res["{plant}.p.q1"], res["{plant}.p.q2"]])
    assert len(res["time"]) >= 2000 and res["time"][-1] > 19.98
    assert np.max(np.abs(q - r.q[idx])) < 1e-9


# ---------------------------------------------------------------------------- CLI
def test_cli_validate_and_cosim(fmu_dir, tmp_path):
    from billiard_unfolding import CSV_COLUMNS
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    runner = CliRunner()
    files = [str(fmu_path(fmu_dir, v, m)) for v, m in ALL]
    res = runner.invoke(main, ["fmu", "validate", *files])
    assert res.exit_code == 0, res.output
    assert res.output.count("0 problem(s)") == 4
    out = tmp_path / "run.csv"
    res = runner.invoke(
        main,
        [
            "cosim",
            "--fmu-dir",
            str(fmu_dir),
            "--horizon",
            "2",
            "--points",
            "21",
            "--step",
            "0.05",
            "--fmi",
            "3",
            "--out",
            str(out),
            "--ssp",
            str(tmp_path),
        ],
    )
    assert res.exit_code == 0, res.output
    assert out.read_text().splitlines()[0].split(",") == list(CSV_COLUMNS)
    assert (tmp_path / "closed_loop.ssp").is_file()
    res = runner.invoke(main, ["cosim", "--fmu-dir", str(fmu_dir), "--step", "-1"])
    assert res.exit_code != 0 and "--step" in res.output


def test_cli_build_without_compiler(tmp_path, monkeypatch):
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    res = CliRunner().invoke(main, ["fmu", "build", "--out", str(tmp_path / "o")])
    assert res.exit_code != 0 and "no C compiler found" in res.output


def test_cosim_external_reference_converges_to_hybrid(fmu_dir):
    """A reference that is not a free ball enters through the inputs yext, dyext, ddyext; the
    sampled loop converges at order 1 to the continuous one, which tracks as Theorem 2 says."""
    from analytic import theorem2_deviation
    from billiard_unfolding import UnfoldedReference

    tab = Table(3.0, 1.0)
    ref = UnfoldedReference(
        tab,
        lambda t: [1 + 0.8 * t, 0.5 + 0.3 * np.sin(t) + 0.2 * t],
        lambda t: [0.8 + 0 * t, 0.3 * np.cos(t) + 0.2],
        lambda t: [0 * t, -0.3 * np.sin(t)],
    )
    s = paper_example(
        reference=ref, copy0=(0, 0), q0=np.array([1.2, 0.4]), dq0=np.array([0.5, 0.3]), horizon=20.0, points=401
    )
    h = simulate(s)
    assert theorem2_deviation(h, s.gains) < 1e-8  # the continuous loop tracks, as Theorem 2 predicts
    assert h.tracking_error_inf[0] > 0.2 and h.tracking_error_inf[-1] < 1e-3
    errs = []
    steps = (0.05, 0.025, 0.0125, 0.00625)
    for step in steps:
        r = cosimulate(s, step=step, plant="casadi", fmu_dir=fmu_dir)
        assert np.max(np.abs(r.q_inf - r.info["q_inf_true"])) < 1e-9
        # the controller FMU's own reference (outputs yinf1, yinf2) is the one fed to yext
        np.testing.assert_allclose(r.info["y_inf_controller"], ref.y_inf(s.t), rtol=0, atol=1e-12)
        errs.append(float(np.abs(r.q_inf - h.q_inf).max()))
    ok, ratio = _is_order_one(steps, errs)
    assert ok and errs[-1] < 2e-2, (errs, ratio)


@pytest.mark.parametrize(("version", "model"), [(2, "UnfoldingController"), (3, "RectangularBilliard")])
def test_source_fmu_rebuilds_with_fmpy_compile(fmu_dir, tmp_path, version, model):
    """``sources/`` (+ buildDescription.xml / FMI 2 SourceFiles) is enough for fmpy's CMake build."""
    from fmpy import extract, simulate_fmu
    from fmpy.build import build_platform_binary

    if shutil.which("cmake") is None:
        pytest.skip("cmake not installed")
    unzip = Path(extract(str(fmu_path(fmu_dir, version, model)), unzipdir=str(tmp_path / "fmu")))
    shutil.rmtree(unzip / "binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(unzipdir=unzip, build_dir=tmp_path / "build")
    assert any((unzip / "binaries").rglob("*.so"))
    a = simulate_fmu(str(unzip), fmi_type="CoSimulation", stop_time=3.0)
    b = simulate_fmu(str(fmu_path(fmu_dir, version, model)), fmi_type="CoSimulation", stop_time=3.0)
    for name in a.dtype.names:
        assert np.allclose(a[name], b[name], rtol=0, atol=1e-12), name


def test_cosim_cli_user_ball_starts_in_p00(fmu_dir, tmp_path):
    """cosim follows simulate: a ball given with --ball starts in P_00 unless --copy; the summary says which."""
    from billiard_unfolding import CSV_COLUMNS
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    out = tmp_path / "c.csv"
    args = ["cosim", "--fmu-dir", str(fmu_dir), "--table", "2.5", "1.7", "--ball", "0.3", "1.2", "0.9", "-0.7",
            "--horizon", "1", "--points", "11", "--step", "0.1", "--out", str(out)]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    assert "start copy        P_{0,0}" in res.output and "q_inf(0) = (0.3, 1.2)" in res.output
    row = dict(zip(CSV_COLUMNS, np.loadtxt(out, delimiter=",", skiprows=1)[0], strict=True))
    assert (row["qinf1"], row["qinf2"]) == (0.3, 1.2)
    res = CliRunner().invoke(main, [*args, "--copy", "0", "1"])
    assert res.exit_code == 0, res.output
    assert "P_{0,1}" in res.output and "q_inf(0) = (0.3, 2.2)" in res.output
    res = CliRunner().invoke(main, ["cosim", "--fmu-dir", str(fmu_dir), "--horizon", "1", "--points", "3"])
    assert "start copy        P_{0,2}" in res.output  # no option: the paper scenario


# ------------------------------------------------------------ what an integrator sees
#: the unit of every Real variable, from the physics (unit mass: a force is an acceleration; the
#: observer and controller gains multiply a position error in 1/s or 1/s2)
UNIT_OF = {
    **dict.fromkeys(("q1", "q2", "q0_1", "q0_2", "L1", "L2", "qinf1", "qinf2", "qhat1", "qhat2", "yinf1", "yinf2",
                     "err1", "err2", "y0_1", "y0_2", "qhat0_1", "qhat0_2", "yext1", "yext2", "noise_std",
                     "z_L", "z_R", "z_B", "z_T"), "m"),
    **dict.fromkeys(("dq1", "dq2", "dq0_1", "dq0_2", "der(q1)", "der(q2)", "vhat1", "vhat2", "vhat0_1", "vhat0_2",
                     "der(qhat1)", "der(qhat2)", "vy1", "vy2", "dyext1", "dyext2", "v_rest"), "m/s"),
    **dict.fromkeys(("u1", "u2", "der(dq1)", "der(dq2)", "der(vhat1)", "der(vhat2)", "ddyext1", "ddyext2", "u_max"),
                    "m/s2"),
    **dict.fromkeys(("t_impact_R", "t_impact_T", "t_impact_L", "t_impact_B", "t_sample", "rest_time"), "s"),
    **dict.fromkeys(("l11", "l21", "k11", "k21"), "1/s"),
    **dict.fromkeys(("l12", "l22", "k12", "k22"), "1/s2"),
    "restitution": "1", "restitution_estimate": "1",
}
#: SI base-unit exponents (m, s) of each unit
BASE = {"m": (1, 0), "m/s": (1, -1), "m/s2": (1, -2), "s": (0, 1), "1/s": (0, -1), "1/s2": (0, -2), "1": (0, 0)}


@pytest.mark.parametrize(("version", "model"), ALL)
def test_model_description_has_units_metadata_and_words(fmu_dir, version, model):
    import re
    from datetime import datetime

    from billiard_unfolding import __version__
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path(fmu_dir, version, model)))
    reals = [v for v in md.modelVariables if v.type in ("Real", "Float64") and v.name != "time"]
    unit = {v.name: v.unit or (v.declaredType.unit if v.declaredType else None) for v in reals}  # FMI 3: its type's
    assert unit == {v.name: UNIT_OF[v.name] for v in reals}
    units = {u.name: u for u in md.unitDefinitions}
    assert set(units) == set(unit.values())
    for name, u in units.items():
        assert (u.baseUnit.m if u.baseUnit else 0, u.baseUnit.s if u.baseUnit else 0) == BASE[name], name
    assert md.version == __version__ and md.author
    datetime.strptime(md.generationDateAndTime, "%Y-%m-%dT%H:%M:%SZ")
    texts = [md.description, *(v.description for v in md.modelVariables)]
    assert all(t for t in texts)
    assert not [t for t in texts if re.search(r"\(\d+[a-f]?\)|eq\.|Remark", t)]  # words, no equation numbers


def test_tokens_differ_per_model_and_version(fmu_dir):
    from fmpy import read_model_description

    tokens = {read_model_description(str(fmu_path(fmu_dir, v, m))).guid for v, m in ALL}
    assert len(tokens) == len(ALL)


def _log_categories(path):
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    return {c.get("name"): c.get("description") for c in root.iter("Category")}


def test_log_events_describes_each_model(fmu_dir):
    plant = _log_categories(fmu_path(fmu_dir, 3, "RectangularBilliard"))["logEvents"]
    ctrl = _log_categories(fmu_path(fmu_dir, 3, "UnfoldingController"))["logEvents"]
    assert "impact" in plant and "impact" not in ctrl and "estimate" in ctrl


@pytest.mark.parametrize("version", VERSIONS)
def test_shared_quantities_have_one_name_and_one_default(fmu_dir, version):
    from fmpy import read_model_description

    p, c = ({v.name: v for v in read_model_description(str(fmu_path(fmu_dir, version, m))).modelVariables}
            for m in ("RectangularBilliard", "UnfoldingController"))
    assert "e" not in p and "e" not in c
    for name in ("L1", "L2", "restitution", "copy0_1", "copy0_2"):
        assert float(p[name].start) == float(c[name].start), name
    # the plant's initial position is the controller's first sample
    assert (float(p["q0_1"].start), float(p["q0_2"].start)) == (float(c["q1"].start), float(c["q2"].start))
    with pytest.raises(ValueError, match="'restitution'"):
        _Slave(fmu_path(fmu_dir, version, "RectangularBilliard"), {"e": 0.5}, "old name")


@pytest.mark.parametrize("version", VERSIONS)
def test_ranges_are_min_max_attributes(fmu_dir, version):
    from fmpy import read_model_description

    for model in MODELS:
        v = {x.name: x for x in read_model_description(str(fmu_path(fmu_dir, version, model))).modelVariables}
        for name in ("L1", "L2", "restitution"):
            assert 0 < float(v[name].min) < 1e-300, name  # (0, ...): the smallest positive double
        assert float(v["restitution"].max) == 1.0
        assert (int(v["copy0_1"].min), int(v["copy0_1"].max)) == (-MAX_COPY, MAX_COPY)
    md = read_model_description(str(fmu_path(fmu_dir, version, "UnfoldingController")))
    c = {x.name: x for x in md.modelVariables}
    assert (int(c["observer"].min), int(c["observer"].max)) == (0, 1)
    assert float(c["noise_std"].min) == 0.0 and float(c["u_max"].min) == 0.0


#: what each derivative depends on, read off the equations: the plant's q' = dq, dq' = u; the
#: observer's qhat' = vhat + l1 (q_inf - qhat), vhat' = u + l2 (q_inf - qhat) with the force u of
#: the reference (y, dy, ddy: the external inputs) and of qhat, vhat; axes uncoupled
DERIVATIVE_DEPENDENCIES = {
    "der(q1)": {"dq1"}, "der(q2)": {"dq2"}, "der(dq1)": {"u1"}, "der(dq2)": {"u2"},
    "der(qhat1)": {"q1", "qhat1", "vhat1"}, "der(qhat2)": {"q2", "qhat2", "vhat2"},
    "der(vhat1)": {"q1", "qhat1", "vhat1", "yext1", "dyext1", "ddyext1"},
    "der(vhat2)": {"q2", "qhat2", "vhat2", "yext2", "dyext2", "ddyext2"},
}


@pytest.mark.parametrize(("version", "model"), ALL)
def test_derivative_dependencies_are_declared(fmu_dir, version, model):
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path(fmu_dir, version, model)))
    got = {d.variable.name: {x.name for x in d.dependencies} for d in md.derivatives}
    assert got == {k: DERIVATIVE_DEPENDENCIES[k] for k in got} and len(got) == 4


@pytest.mark.parametrize("version", VERSIONS)
def test_error_messages_name_the_calls_of_the_fmi_version(fmu_dir, version):
    from fmpy.fmi1 import FMICallException

    s = _Slave(fmu_path(fmu_dir, version, "UnfoldingController"), {}, "names")
    try:
        with pytest.raises(FMICallException):
            s.get_reals([10_000])
        with pytest.raises(FMICallException):
            s.step(0.0, -1.0)
        out = "\n".join(s.messages)  # what the FMU logged through the master's callback
    finally:
        s.close()
    get, step = ("fmi3GetFloat64", "fmi3DoStep") if version == 3 else ("fmi2GetReal", "fmi2DoStep")
    assert f"{get}: invalid value reference 10000" in out and f"{step}: communicationStepSize" in out, out
    assert ("fmi2" in out) == (version == 2) and ("GetReal" in out) == (version == 2), out


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("u1", [1e308, -1e300, 2e299])
def test_plant_refuses_a_force_whose_step_overflows(fmu_dir, version, u1):
    """v^2 + 2 |u| L beyond 1e300: the closed-form step would square an overflowing speed; the
    plant returns an error naming u1 and its valid range instead of a state out of the table."""
    from fmpy.fmi1 import FMICallException

    p = _Slave(fmu_path(fmu_dir, version, "RectangularBilliard"), {"u1": u1}, "huge force")
    try:
        with pytest.raises(FMICallException):
            p.step(0.0, 0.01)
        out = "\n".join(p.messages)  # what the FMU logged through the master's callback
    finally:
        p.close()
    assert "u1 = " in out and "valid range: |u1| <= 1.66667e+299" in out, out


@pytest.mark.parametrize("version", VERSIONS)
def test_plant_steps_stay_in_the_table_under_large_forces(fmu_dir, version):
    """Forces up to 1e8 pushing onto the corner R/B with e = 1/2: each step that returns OK leaves the
    ball in the table with a velocity that does not point out of it (or an error is returned)."""
    from fmpy.fmi1 import FMICallException

    L = (3.0, 1.0)
    for u in (1e2, 1e5, 1e8):
        p = _Slave(fmu_path(fmu_dir, version, "RectangularBilliard"), {"u1": u, "u2": -u, "restitution": 0.5},
                   "large force")
        try:
            for k in range(5):
                try:
                    p.step(k * 0.01, 0.01)
                except FMICallException:
                    break
                q1, q2, dq1, dq2 = p.get_reals([p.vr[n] for n in ("q1", "q2", "dq1", "dq2")])
                assert 0 <= q1 <= L[0] and 0 <= q2 <= L[1]
                assert not (q1 == L[0] and dq1 > 0) and not (q2 == 0 and dq2 < 0)
        finally:
            p.close()


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("q1", [100.0, -2.0, float("inf")])
def test_controller_refuses_a_sample_far_outside_the_table(fmu_dir, version, q1):
    from fmpy.fmi1 import FMICallException

    ctrl, _ = fmu_parameters(paper_example())
    s = _Slave(fmu_path(fmu_dir, version, "UnfoldingController"), ctrl, "far sample")
    try:
        s.step(0.0, 0.01)
        with pytest.raises(FMICallException):
            s.set_reals([s.vr["q1"]], [q1])
            s.step(0.01, 0.01)
        out = "\n".join(s.messages)
    finally:
        s.close()
    assert "q1 = " in out and ("valid range is [-1.5, L1 + 1.5]" in out or "not a finite number" in out), out


@pytest.mark.parametrize("version", VERSIONS)
def test_plant_me_zeno_sequence_ends_in_resting_contact(fmu_dir, version):
    """Model Exchange (fmpy's CVode), e = 1/2, dropped from rest at height 1/2 under u2 = -1:
    impacts at t_n = 3 - 2^(2-n) with rebound 2^-n; the n-th impact rests once the remaining flights
    2 (2^-n) / (1 - e) last less than rest_time = 0.05 s, i.e. n = 7 at t = 2.96875; then no more events."""
    from fmpy import simulate_fmu

    start = {"restitution": 0.5, "q0_1": 1.5, "q0_2": 0.5, "dq0_1": 0.0, "dq0_2": 0.0, "u2": -1.0}
    res = simulate_fmu(str(fmu_path(fmu_dir, version, "RectangularBilliard")), fmi_type="ModelExchange",
                       stop_time=5.0, output_interval=0.01, start_values=start, relative_tolerance=1e-8,
                       output=["q2", "dq2", "impacts_B", "contact2", "t_impact_B"])
    n = next(k for k in range(1, 60) if 2 * 0.5**k / (1 - 0.5) < 0.05)
    assert n == 7
    assert len(res) < 501 + 4 * n  # the output grid and a few rows per impact, no event storm
    last = res[-1]
    assert (last["impacts_B"], last["contact2"], last["q2"], last["dq2"]) == (n, -1, 0.0, 0.0)
    assert last["t_impact_B"] == pytest.approx(3 - 2.0 ** (2 - n), abs=1e-5)
    assert res["q2"].min() > -1e-12  # rows at an event: the crossing as located, to rounding


def test_cosim_without_fmu_dir_says_where_its_fmus_come_from(fmu_dir, tmp_path, monkeypatch):
    """A folder that `fmu build --out` wrote below the current one is reused, and the run says so;
    with none, the message says where they will be built and how to build them once."""
    from billiard_unfolding.cli import main
    from billiard_unfolding.cosim.loop import locate_fmus
    from click.testing import CliRunner

    monkeypatch.delenv("BILLIARD_FMU_DIR", raising=False)
    monkeypatch.chdir(tmp_path)
    d, where = locate_fmus()
    assert d == Path("build/fmu") and "building the FMUs into build/fmu" in where and "fmu build --out" in where
    shutil.copytree(fmu_dir / "fmi2", tmp_path / "mine" / "fmi2")
    shutil.copytree(fmu_dir / "fmi3", tmp_path / "mine" / "fmi3")
    res = CliRunner().invoke(main, ["cosim", "--horizon", "1", "--points", "3", "--out", "run.csv"])
    assert res.exit_code == 0, res.output
    assert "FMUs from mine (found there" in res.output and not (tmp_path / "build").exists()


@pytest.mark.parametrize("version", VERSIONS)
def test_choices_are_boolean_and_enumeration(fmu_dir, version):
    """observer: an Enumeration with its two items; external_reference: a Boolean, set and read
    back through the FMI accessors of its type (and refused through Integer/Int32)."""
    from fmpy import read_model_description
    from fmpy.fmi1 import FMICallException

    f = fmu_path(fmu_dir, version, "UnfoldingController")
    md = read_model_description(str(f))
    v = {x.name: x for x in md.modelVariables}
    assert v["external_reference"].type == "Boolean"
    if version == 3:
        assert v["observer"].type == "Enumeration"
        assert [(i.name, int(i.value)) for i in v["observer"].declaredType.items] == [("discretised", 0),
                                                                                    ("continuous", 1)]
    else:  # FMI 2: an Integer in [0, 1] (INTO-CPS Maestro refuses FMI 2 Enumeration parameters)
        assert (v["observer"].type, v["observer"].min, v["observer"].max) == ("Integer", "0", "1")
    s = _Slave(f, {"external_reference": True, "observer": 1}, "choices")
    try:
        assert s.fmu.getBoolean([s.vr["external_reference"]]) == [True]
        get_enum = s.fmu.getInt64 if version == 3 else s.fmu.getInteger
        assert list(get_enum([s.vr["observer"]])) == [1]
        with pytest.raises(FMICallException):
            s.get_ints([s.vr["external_reference"]])
        out = "\n".join(s.messages)
    finally:
        s.close()
    assert "external_reference" in out




def outputs(path) -> set[str]:
    from fmpy import read_model_description

    md = read_model_description(str(path))
    return {v.name for v in md.modelVariables if v.causality == "output"}


def observer_map(l1, l2, h, kind):
    """``(Phi, Gam)`` of one axis: ``(qh, vh)+ = Phi (qh, vh) + Gam (m, a)``, written independently.

    discrete: ``Phi = [[1 - K1, h], [-K2, 1]]``, ``Gam = [[K1, h^2/2], [K2, h]]`` with the
    characteristic polynomial of Phi equal to ``(z - z1)(z - z2)``, ``z_i = exp(lambda_i h)``;
    hold: ``expm`` of the continuous observer with ``m`` and ``a`` held.
    """
    if kind == "discrete":
        z = np.exp(np.roots([1.0, l1, l2]).astype(complex) * h)
        s, p = float(np.real(z.sum())), float(np.real(z.prod()))
        K1 = 2.0 - s  # trace: 2 - K1 = z1 + z2
        K2 = (p - 1.0 + K1) / h  # det: 1 - K1 + h K2 = z1 z2
        return np.array([[1 - K1, h], [-K2, 1.0]]), np.array([[K1, h * h / 2], [K2, h]])
    M = np.zeros((4, 4))
    M[0, :3] = -l1, 1.0, l1
    M[1, 0], M[1, 2], M[1, 3] = -l2, l2, 1.0
    E = expm(M * h)
    return E[:2, :2], E[:2, 2:]


def path(t):
    """A smooth unfolded path crossing edge lines of P = [0, 3] x [0, 1] (copies -1 .. 2)."""
    return np.array([1.0 + 0.9 * t + 0.6 * np.sin(0.8 * t), 0.3 - 0.5 * t + 0.7 * np.sin(1.3 * t)])


def external_ref(t):
    return (np.array([1.2 + 0.5 * t, 0.4 + 0.2 * np.cos(t)]), np.array([0.5, -0.2 * np.sin(t)]),
            np.array([0.0, -0.2 * np.cos(t)]))


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize(("observer", "external", "u_max"), [("discrete", False, np.inf), ("hold", True, 0.6)])
def test_controller_cs_outputs_by_value(fmu_dir, version, observer, external, u_max):
    from billiard_unfolding import UnfoldedReference

    f = fmu_dir / f"fmi{version}" / "UnfoldingController.fmu"
    tab = Table(3.0, 1.0)
    s = paper_example(copy0=(0, 0), q0=tab.fold(path(0.0)), qhat0=np.array([0.7, 0.5]), vhat0=np.array([0.3, -0.2]))
    if external:
        s = s.replace(reference=UnfoldedReference(tab, lambda t: external_ref(t)[0], lambda t: external_ref(t)[1],
                                                  lambda t: external_ref(t)[2]))
    ctrl, _ = fmu_parameters(s, saturation=u_max, observer=observer)
    g = s.gains
    L = tab.lengths
    steps = np.tile([0.02, 0.05, 0.03], 40)
    t = np.concatenate([[0.0], np.cumsum(steps)])
    P = np.array([path(tt) for tt in t])  # (N, 2) unfolded
    dist = np.abs(P / L - np.round(P / L)).min()
    assert dist * L.min() > 1e-3  # no sample on an edge line: its copy is unambiguous
    copies = np.floor(P / L)
    assert len(np.unique(copies[:, 0])) >= 2 and len(np.unique(copies[:, 1])) >= 4  # edges crossed on both axes
    Q = tab.fold(P)
    names = sorted(outputs(f))
    fmu = _Slave(f, {**ctrl, "q1": Q[0, 0], "q2": Q[0, 1]}, "outputs")
    vr = {n: fmu.vr[n] for n in names}
    ints = [n for n in names if n.startswith("copy")]
    ext = [fmu.vr[n] for n in ("yext1", "yext2", "dyext1", "dyext2", "ddyext1", "ddyext2")]
    prev, saturated = None, 0
    try:
        for k, h in enumerate(steps):
            fmu.set_reals([fmu.vr["q1"], fmu.vr["q2"]], Q[k])
            if external:
                y, dy, ddy = external_ref(t[k])
                fmu.set_reals(ext, [*y, *dy, *ddy])
            else:
                y, dy, ddy = s.reference.start + s.reference.velocity * t[k], s.reference.velocity, np.zeros(2)
            got = dict(zip([n for n in names if n not in ints], fmu.get_reals([vr[n] for n in names if n not in ints]),
                           strict=True))
            got.update(zip(ints, fmu.get_ints([vr[n] for n in ints]), strict=True))
            qh = np.array([got["qhat1"], got["qhat2"]])
            vh = np.array([got["vhat1"], got["vhat2"]])
            sigma = np.where(copies[k] % 2 == 0, 1.0, -1.0)
            k1 = np.array([g.controller[0], g.controller[2]])
            k2 = np.array([g.controller[1], g.controller[3]])
            u = np.clip(sigma * (ddy + k1 * (dy - vh) + k2 * (y - qh)), -u_max, u_max)
            expected = {"copy1": copies[k, 0], "copy2": copies[k, 1], "qinf1": P[k, 0], "qinf2": P[k, 1],
                        "yinf1": y[0], "yinf2": y[1], "err1": P[k, 0] - y[0], "err2": P[k, 1] - y[1],
                        "u1": u[0], "u2": u[1], "t_sample": t[k],
                        "restitution_estimate": s.restitution}  # no compensation: the e it assumes
            if prev is None:
                expected.update(qhat1=s.qhat0[0], qhat2=s.qhat0[1], vhat1=s.vhat0[0], vhat2=s.vhat0[1])
            else:  # the observer's update over the last step, from that step's sample and force
                hp, m, a, qh0, vh0 = prev
                for j in (0, 1):
                    Phi, Gam = observer_map(*g.observer[2 * j : 2 * j + 2], hp, observer)
                    qn, vn = Phi @ [qh0[j], vh0[j]] + Gam @ [m[j], a[j]]
                    expected[f"qhat{j + 1}"], expected[f"vhat{j + 1}"] = qn, vn
            assert set(expected) == set(names), set(names) ^ set(expected)
            for n in names:
                assert got[n] == pytest.approx(expected[n], abs=1e-11), (k, n)
            saturated += int(np.any(np.abs(u) == u_max))
            prev = (h, P[k], sigma * u, qh, vh)
            fmu.step(t[k], h)
    finally:
        fmu.close()
    assert (saturated > 5) == (u_max < np.inf)  # the bound u_max was active in the saturated run


@pytest.mark.parametrize("version", [2, 3])
def test_controller_me_outputs_by_value(fmu_dir, version):
    """fmpy's Model Exchange run fed the folded path: at its output points every output is (4)."""
    from fmpy import simulate_fmu

    f = fmu_dir / f"fmi{version}" / "UnfoldingController.fmu"
    tab = Table(3.0, 1.0)
    s = paper_example(copy0=(0, 0), q0=tab.fold(path(0.0)), qhat0=np.array([0.7, 0.5]), vhat0=np.array([0.3, -0.2]))
    ctrl, _ = fmu_parameters(s)
    tt = np.linspace(0.0, 5.0, 5001)
    Q = tab.fold(np.array([path(x) for x in tt]))
    signals = np.array(list(zip(tt, Q[:, 0], Q[:, 1], strict=True)),
                       dtype=[("time", float), ("q1", float), ("q2", float)])
    names = sorted(outputs(f))
    res = simulate_fmu(str(f), fmi_type="ModelExchange", stop_time=5.0, output_interval=0.05,
                       start_values={k: v for k, v in ctrl.items() if k not in ("q1", "q2")}, input=signals,
                       relative_tolerance=1e-9, output=names)
    t = res["time"]
    P = np.array([path(x) for x in t])
    keep = np.abs(P / tab.lengths - np.round(P / tab.lengths)).min(axis=1) > 1e-3  # off the edge lines
    assert keep.sum() > 50
    copies = np.floor(P / tab.lengths)
    sigma = np.where(copies % 2 == 0, 1.0, -1.0)
    y = s.reference.start + s.reference.velocity * t[:, None]
    qh = np.column_stack([res["qhat1"], res["qhat2"]])
    vh = np.column_stack([res["vhat1"], res["vhat2"]])
    k1, k2 = np.array(s.gains.controller[0::2]), np.array(s.gains.controller[1::2])
    u = sigma * (k1 * (s.reference.velocity - vh) + k2 * (y - qh))
    expected = {"copy1": copies[:, 0], "copy2": copies[:, 1], "qinf1": P[:, 0], "qinf2": P[:, 1], "yinf1": y[:, 0],
                "yinf2": y[:, 1], "err1": P[:, 0] - y[:, 0], "err2": P[:, 1] - y[:, 1], "u1": u[:, 0], "u2": u[:, 1],
                "t_sample": t, "restitution_estimate": np.full(len(t), s.restitution)}
    # qhat, vhat: their start here; their trajectory against the hybrid model in test_fmu (controller ME)
    assert set(expected) | {"qhat1", "qhat2", "vhat1", "vhat2"} == set(names)
    for n, v in expected.items():
        # fmpy interpolates the input between its samples (1e-3 s apart): O(1e-7)
        np.testing.assert_allclose(np.asarray(res[n], float)[keep], v[keep], atol=1e-6, err_msg=n)
    np.testing.assert_allclose([res["qhat1"][0], res["qhat2"][0], res["vhat1"][0], res["vhat2"][0]],
                               [*s.qhat0, *s.vhat0], atol=1e-12)


@pytest.mark.parametrize("version", [2, 3])
def test_controller_diagnostics_under_jacobi_stepping_describe_their_sample(fmu_dir, version):
    """A Jacobi master (both FMUs stepped on the outputs of the last point, the outputs read after
    the step and before the new sample is set): the controller's err, read then, describes the
    sample of the previous point, t_sample, and equals the plant's true q_inf - y_inf there
    (the plant's q unfolded with its own copy index, the reference y0 + vy t written here)."""
    s = paper_example()
    tab = s.table
    ctrl_start, plant_start = fmu_parameters(s)
    c = _Slave(fmu_dir / f"fmi{version}" / "UnfoldingController.fmu", ctrl_start, "controller")
    p = _Slave(fmu_dir / f"fmi{version}" / "RectangularBilliard.fmu", plant_start, "plant")
    h, n = 0.01, 2000
    cvr = [c.vr[k] for k in ("u1", "u2", "err1", "err2", "t_sample")]
    pvr, pint = [p.vr["q1"], p.vr["q2"]], [p.vr["copy1"], p.vr["copy2"]]
    try:
        q, copy, u = p.get_reals(pvr), p.get_ints(pint), c.get_reals(cvr)[:2]
        true_err, recorded, stamps = [], [], []
        for k in range(n):
            t = k * h
            true_err.append(tab.unfold(np.array(q), copy) - (s.reference.start + s.reference.velocity * t))
            c.set_reals([c.vr["q1"], c.vr["q2"]], q)  # the sample at t ...
            p.set_reals([p.vr["u1"], p.vr["u2"]], u)  # ... and the force read at the last point
            c.step(t, h)
            p.step(t, h)
            out = c.get_reals(cvr)  # after the step, before the sample at t + h is set
            recorded.append(out[2:4])
            stamps.append(out[4])
            q, copy, u = p.get_reals(pvr), p.get_ints(pint), out[:2]
    finally:
        c.close()
        p.close()
    true_err, recorded = np.array(true_err), np.array(recorded)
    np.testing.assert_array_equal(stamps, np.arange(n) * h)
    np.testing.assert_allclose(recorded, true_err, rtol=0, atol=1e-12)


def copy_after(copy, wall):
    """The copy index after an impact on ``wall``: the neighbouring copy across it."""
    j = 0 if wall in "LR" else 1
    even = copy[j] % 2 == 0
    up = (wall in "RT") == even
    c = list(copy)
    c[j] += 1 if up else -1
    return tuple(c)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("e", [1.0, 0.75])
def test_plant_cs_outputs_by_value(fmu_dir, version, e):
    f = fmu_dir / f"fmi{version}" / "RectangularBilliard.fmu"
    L, q0, v0, a = (2.5, 1.7), (0.4, 1.2), (-0.9, 1.3), (0.21, -0.37)
    horizon, h = 10.0, 0.01
    events = flights(L, q0, v0, a, e, horizon)
    names = sorted(outputs(f))
    start = {"L1": L[0], "L2": L[1], "restitution": e, "q0_1": q0[0], "q0_2": q0[1], "dq0_1": v0[0], "dq0_2": v0[1],
             "u1": a[0], "u2": a[1], "copy0_1": 1, "copy0_2": -2}
    p = _Slave(f, start, "plant outputs")
    ints = [n for n in names if p.types[n] in ("Integer", "Int32")]
    reals = [n for n in names if n not in ints]
    walls = ("R", "T", "L", "B")
    checked = 0
    try:
        for n in range(round(horizon / h)):
            t_end = (n + 1) * h
            p.step(n * h, h)
            got = dict(zip(reals, p.get_reals([p.vr[x] for x in reals]), strict=True))
            got.update(zip(ints, p.get_ints([p.vr[x] for x in ints]), strict=True))
            past = [ev for ev in events if ev[0] <= t_end]
            if any(abs(ev[0] - t_end) < 1e-6 for ev in events):
                continue  # an impact at the step's end: on either side by rounding
            expected = expected_plant_outputs(L, q0, v0, a, past, t_end)
            assert set(expected) == set(names), set(names) ^ set(expected)
            for x in names:
                assert got[x] == pytest.approx(expected[x], abs=1e-9), (t_end, x)
            checked += 1
    finally:
        p.close()
    assert checked > 900 and len(events) >= 5 and {ev[1] for ev in events} == set(walls)


def expected_plant_outputs(L, q0, v0, a, past, t):
    """Every output of RectangularBilliard at t from the flights (started in copy (1, -2)) and the impacts so far."""
    q, dq = flight_state(L, q0, v0, a, past, t)
    copy = (1, -2)
    for ev in past:
        copy = copy_after(copy, ev[1])
    expected = {"q1": q[0], "q2": q[1], "dq1": dq[0], "dq2": dq[1], "impacts": len(past),
                "copy1": copy[0], "copy2": copy[1], "contact1": 0, "contact2": 0}
    for w in ("R", "T", "L", "B"):
        on_w = [ev[0] for ev in past if ev[1] == w]
        expected[f"impacts_{w}"] = len(on_w)
        expected[f"t_impact_{w}"] = on_w[-1] if on_w else -1.0
    return expected


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("e", [1.0, 0.8])
def test_plant_me_outputs_by_value(fmu_dir, version, e):
    """Model Exchange (fmpy's CVode, the impacts as state events): every output at the output
    points away from impacts, against the flights computed here."""
    from fmpy import simulate_fmu

    f = fmu_dir / f"fmi{version}" / "RectangularBilliard.fmu"
    L, q0, v0, a, horizon = (2.5, 1.7), (0.4, 1.2), (-0.9, 1.3), (0.21, -0.37), 12.0
    events = flights(L, q0, v0, a, e, horizon)
    names = sorted(outputs(f))
    start = {"L1": L[0], "L2": L[1], "restitution": e, "q0_1": q0[0], "q0_2": q0[1], "dq0_1": v0[0], "dq0_2": v0[1],
             "u1": a[0], "u2": a[1], "copy0_1": 1, "copy0_2": -2}
    res = simulate_fmu(str(f), fmi_type="ModelExchange", stop_time=horizon, output_interval=0.05,
                       start_values=start, relative_tolerance=1e-10, output=names)
    checked = 0
    for row in res:
        t = row["time"]
        if min(abs(t - ev[0]) for ev in events) < 1e-3:
            continue  # at an impact: the rows before and after it
        past = [ev for ev in events if ev[0] <= t]
        expected = expected_plant_outputs(L, q0, v0, a, past, t)
        assert set(expected) == set(names), set(names) ^ set(expected)
        for x in names:  # CVode: positions, velocities and event times to its tolerance
            assert float(row[x]) == pytest.approx(expected[x], abs=1e-5), (t, x)
        checked += 1
    assert checked > 200 and len(events) >= 6


@pytest.mark.parametrize("version", [2, 3])
def test_plant_resting_contact_and_v_rest(fmu_dir, version):
    """Dropped from height 0.08 under the push u2 = -1 (onto B at t = 0.4, speed 0.4), e = 0.5: the rebound speed 0.2 is
    below v_rest = 0.25, so the impact becomes resting contact (contact2 = -1, q2 = dq2 = 0),
    and above v_rest = 0.15, so the ball rebounds; the contact ends when the push turns away."""
    f = fmu_dir / f"fmi{version}" / "RectangularBilliard.fmu"
    for v_rest, rests in ((0.25, True), (0.15, False)):
        p = _Slave(f, {"restitution": 0.5, "q0_1": 1.0, "q0_2": 0.08, "dq0_1": 0.2, "dq0_2": 0.0, "u2": -1.0,
                       "v_rest": v_rest}, "rest")
        try:
            for n in range(50):  # to t = 0.5
                p.step(n * 0.01, 0.01)
            q2, dq2, tb = p.get_reals([p.vr["q2"], p.vr["dq2"], p.vr["t_impact_B"]])
            c1, c2, nb = p.get_ints([p.vr["contact1"], p.vr["contact2"], p.vr["impacts_B"]])
            assert tb == pytest.approx(0.4, abs=1e-12) and nb == 1 and c1 == 0
            if rests:
                assert (c2, q2, dq2) == (-1, 0.0, 0.0)
                p.set_reals([p.vr["u2"]], [1.0])  # pushed up: the contact ends, the ball lifts off
                p.step(0.5, 0.1)
                q2, dq2 = p.get_reals([p.vr["q2"], p.vr["dq2"]])
                assert p.get_ints([p.vr["contact2"]]) == [0]
                assert (q2, dq2) == (pytest.approx(0.005, abs=1e-12), pytest.approx(0.1, abs=1e-12))
            else:
                d = 0.1  # rebound at e v_hit = 0.2 under g = 1 for 0.1 s
                assert c2 == 0
                assert (q2, dq2) == (pytest.approx(0.2 * d - 0.5 * d * d, abs=1e-12),
                                     pytest.approx(0.2 - d, abs=1e-12))
        finally:
            p.close()


@pytest.mark.parametrize("version", [2, 3])
def test_controller_me_derivatives_are_law4(fmu_dir, version, rng):
    """The ODE of the outputs qhat, vhat (Model Exchange): at random states and inputs,
    ``der(qhat) = vhat + l1 (q_inf - qhat)``, ``der(vhat) = sigma u + l2 (q_inf - qhat)`` and
    ``u = sigma (k1 (vy - vhat) + k2 (y0 - qhat))`` at t = 0, written here (copy (1, 2): sigma = (-1, +1))."""

    tab = Table(3.0, 1.0)
    g = (1.3, 0.7, 2.1, 1.6), (0.9, 1.4, 1.8, 0.6)
    s = paper_example(copy=(1, 2), q0=np.array([1.0, 0.5])).replace(gains=Gains(*g))
    ctrl, _ = fmu_parameters(s)
    m = _Model(fmu_dir / f"fmi{version}" / "UnfoldingController.fmu", ctrl)
    l1, l2 = np.array(g[0][0::2]), np.array(g[0][1::2])
    k1, k2 = np.array(g[1][0::2]), np.array(g[1][1::2])
    sigma = np.array([-1.0, 1.0])
    y0, vy = s.reference.start, s.reference.velocity
    try:
        for _ in range(5):
            q = np.array([1.0, 0.5]) + rng.uniform(-0.05, 0.05, 2)  # near the committed sample: same copy
            x = rng.normal(size=4)
            m.set_states(x)
            m.set("q1", q[0])
            m.set("q2", q[1])
            qh, vh = x[:2], x[2:]
            qinf = np.array([2 * tab.L1 - q[0], 2 * tab.L2 + q[1]])  # copies 1 (odd) and 2 (even)
            u = sigma * (k1 * (vy - vh) + k2 * (y0 - qh))
            want = [*(vh + l1 * (qinf - qh)), *(sigma * u + l2 * (qinf - qh)), *u, *qinf]
            got = m.get(["der(qhat1)", "der(qhat2)", "der(vhat1)", "der(vhat2)", "u1", "u2", "qinf1", "qinf2"])
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    finally:
        m.close()
