"""Closed loop of the controller FMU (through fmpy) with a plant, by co-simulation.

At each communication point ``t_k`` the master reads the plant's ``q(t_k)``, sets it as
the controller's input, reads the controller's force ``u_k`` (direct feedthrough), holds
it over ``[t_k, t_k + h]`` and steps both.  The communication points are the union of the
``h`` grid and the scenario's output grid, so the result is sampled exactly on
``scenario.t``.

Plants:

* ``"fmu"`` - the ``RectangularBilliard`` FMU (same FMI version as the controller);
* ``"casadi"`` - the CasADi hybrid model's plant (:class:`billiard_unfolding.hybrid.HeldForcePlant`):
  one CVODES integrator with the impacts as events and the held force as a parameter,
  advanced step by step.  It shares no code with the FMU's C, so ``fmu`` vs ``casadi``
  cross-checks the plant FMU.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..hybrid import HeldForcePlant
from ..reference import FreeBallReference
from ..result import Impact, SimulationResult
from ..scenario import Scenario

__all__ = ["cosimulate", "ensure_fmus", "fmu_parameters", "locate_fmus"]

WALLS = ("R", "T", "L", "B")
#: the FMI types of the parameters that are not Real (FMI 2 declares the Enumeration an Integer)
PARAMETER_TYPES = {"copy0_1": "Integer", "copy0_2": "Integer", "observer": "Enumeration",
                   "compensation": "Enumeration", "external_reference": "Boolean"}


def parameter_type(name: str, fmi: int) -> str:
    """The FMI type of a parameter in FMI version ``fmi`` (2 or 3)."""
    typ = PARAMETER_TYPES.get(name, "Real")
    return "Integer" if typ == "Enumeration" and fmi == 2 else typ
#: the parameters whose values are integers (an Enumeration's value, a Boolean's 0 / 1)
INT_PARAMETERS = tuple(PARAMETER_TYPES)
#: former names of FMU variables -> their names now (one name per quantity across both FMUs)
RENAMED = {"e": "restitution"}


def _variable(names, name: str, model: str) -> str:
    """``name`` if ``model`` has it; a renamed variable is refused with its new name."""
    if name in names:
        return name
    if name in RENAMED and RENAMED[name] in names:
        raise ValueError(f"{model} has no variable {name!r}: it is called {RENAMED[name]!r} (the same name as "
                         f"in the other FMU)")
    raise ValueError(f"{model} has no variable {name!r}")


def default_fmu_dir() -> Path:
    """Where :func:`ensure_fmus` keeps built FMUs: ``$BILLIARD_FMU_DIR`` or ``build/fmu``."""
    return Path(os.environ.get("BILLIARD_FMU_DIR", "build/fmu"))


def _current(d: Path) -> bool:
    """``d`` holds the four FMUs, built from the sources installed now (their tokens match)."""
    from fmpy import read_model_description

    from ..fmu.build import MODELS, VERSIONS, _token

    for v in VERSIONS:
        for m in MODELS:
            f = d / f"fmi{v}" / f"{m}.fmu"
            try:
                if not f.is_file() or read_model_description(str(f), validate=False).guid != _token(m, v):
                    return False
            except Exception:  # an unreadable file is not a current FMU
                return False
    return True


def ensure_fmus(fmu_dir: str | Path | None = None) -> Path:
    """Build the four FMUs into ``fmu_dir`` unless they are there and up to date."""
    from ..fmu.build import build_all

    d = Path(fmu_dir) if fmu_dir is not None else default_fmu_dir()
    if not _current(d):
        build_all(d)
    return d


def locate_fmus(fmu_dir: str | Path | None = None, search: str | Path = ".") -> tuple[Path, str]:
    """Where the FMUs of a co-simulation come from, and a sentence that says so.

    In order: ``fmu_dir``; ``$BILLIARD_FMU_DIR``; a folder up to two levels below ``search``
    holding the four FMUs built from the installed sources (what ``billiard-unfolding fmu
    build --out DIR`` writes); else :func:`default_fmu_dir`, where they are built (about 30 s).
    """
    if fmu_dir is not None:
        d = Path(fmu_dir)
        return d, f"FMUs from {d} (--fmu-dir)" + ("" if _current(d) else "; building them there first")
    env = os.environ.get("BILLIARD_FMU_DIR")
    if env:
        d = Path(env)
        return d, f"FMUs from {d} ($BILLIARD_FMU_DIR)" + ("" if _current(d) else "; building them there first")
    root = Path(search)
    marker = Path("fmi2") / "UnfoldingController.fmu"
    found = sorted({p.parent.parent for p in [*root.glob(f"*/{marker}"), *root.glob(f"*/*/{marker}")]})
    for d in found:
        if _current(d):
            return d, f"FMUs from {d} (found there; --fmu-dir DIR chooses another folder)"
    d = default_fmu_dir()
    if _current(d):
        return d, f"FMUs from {d} (built before; --fmu-dir DIR chooses another folder)"
    return d, (f"building the FMUs into {d} (about 30 s; `billiard-unfolding fmu build --out DIR` builds them "
               "once, --fmu-dir DIR reuses them)")


def _compensation_code(scenario: Scenario) -> int:
    """The controller FMU's ``compensation`` (0 none, 1 known, 2 learned) for the scenario's."""
    from ..sampled import COMPENSATION_CODES

    return COMPENSATION_CODES.index(scenario.compensation)


def fmu_parameters(scenario: Scenario, external: bool | None = None, saturation: float = math.inf,
                   observer: str = "discrete", noise_std: float = 0.0) -> tuple[dict, dict]:
    """Start values ``(controller, plant)`` of the two FMUs for a scenario.

    A :class:`FreeBallReference` goes into the controller's parameters; any other reference
    (``external``, the default for those) is fed through its inputs ``yext, dyext, ddyext``.
    ``saturation`` (``u_max``, ``inf``: none), ``observer`` (``"discrete"`` or ``"hold"``) and
    ``noise_std`` set the controller's Co-Simulation options.
    """
    from ..sampled import OBSERVERS

    if observer not in OBSERVERS:
        raise ValueError(f"observer must be one of {OBSERVERS}, got {observer!r}")
    if not (saturation > 0):
        raise ValueError(f"saturation must be > 0 (inf for none), got {saturation!r}")
    ref = scenario.reference
    free = isinstance(ref, FreeBallReference)
    if external is None:
        external = not free
    if not external and not free:
        raise ValueError("only a FreeBallReference can be given as parameters; use the external reference inputs")
    start, vel = (ref.start, ref.velocity) if free else (np.zeros(2), np.zeros(2))
    g = scenario.gains.vector()
    names = ("l11", "l12", "l21", "l22", "k11", "k12", "k21", "k22")
    ctrl = {
        "L1": scenario.table.L1,
        "L2": scenario.table.L2,
        **dict(zip(names, g, strict=True)),
        "y0_1": start[0],
        "y0_2": start[1],
        "vy1": vel[0],
        "vy2": vel[1],
        "external_reference": bool(external),
        "qhat0_1": scenario.qhat0[0],
        "qhat0_2": scenario.qhat0[1],
        "vhat0_1": scenario.vhat0[0],
        "vhat0_2": scenario.vhat0[1],
        "copy0_1": scenario.copy0[0],
        "copy0_2": scenario.copy0[1],
        "u_max": 0.0 if math.isinf(saturation) else float(saturation),
        "observer": OBSERVERS.index(observer),
        "noise_std": float(noise_std),
        # the e the controller assumes: the edges', or the initial guess of the one it learns
        "restitution": float(scenario.restitution_guess if scenario.compensation == "learned"
                             else scenario.restitution),
        "compensation": _compensation_code(scenario),
        "q1": scenario.q0[0],
        "q2": scenario.q0[1],
    }
    plant = {
        "L1": scenario.table.L1,
        "L2": scenario.table.L2,
        "restitution": float(scenario.restitution),
        "q0_1": scenario.q0[0],
        "q0_2": scenario.q0[1],
        "dq0_1": scenario.dq0[0],
        "dq0_2": scenario.dq0[1],
        "copy0_1": scenario.copy0[0],
        "copy0_2": scenario.copy0[1],
    }
    return ctrl, plant


class _Slave:
    """A Co-Simulation FMU through fmpy's low-level API, FMI 2 or 3, values by name."""

    def __init__(self, path: Path, start: dict, name: str):
        from fmpy import extract, read_model_description

        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=tempfile.mkdtemp(prefix="fmu_"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.v3 = self.md.fmiVersion.startswith("3")
        kw = {
            "guid": self.md.guid,
            "unzipDirectory": self.dir,
            "modelIdentifier": self.md.coSimulation.modelIdentifier,
            "instanceName": name,
        }
        self.name = name
        #: the FMU's log messages of status warning or worse (an error names its cause here)
        self.messages: list[str] = []
        try:
            self._start(kw, start)
        except Exception as exc:
            shutil.rmtree(self.dir, ignore_errors=True)
            if type(exc).__name__ == "FMICallException":
                raise self.refusal(exc) from None
            raise

    def _start(self, kw: dict, start: dict) -> None:
        if self.v3:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(**kw)
            self.fmu.instantiate(logMessage=self._log3)
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            from fmpy.fmi2 import FMU2Slave

            self.fmu = FMU2Slave(**kw)
            self.fmu.instantiate(callbacks=self._callbacks2())
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        for k, v in start.items():
            self.set(k, v)
        self.fmu.exitInitializationMode()

    def _keep(self, status: int, message: bytes) -> None:
        if status >= 1:  # warning, discard, error, fatal
            self.messages.append(message.decode("utf-8", "replace"))

    def _log3(self, env, status, category, message) -> None:
        self._keep(status, message)

    def _callbacks2(self):
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(lambda comp, inst, status, cat, msg: self._keep(status, msg))
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # no fmpy logger proxy: it keeps one logger for the whole process (the next FMU
        # instantiated with fmpy's defaults would call this one after it is gone); the
        # toolkit's FMUs pass their messages already formatted
        self._cb = cb  # kept alive as long as the instance
        return cb

    def refusal(self, exc) -> RuntimeError:
        """``exc`` (a failed FMI call) with the FMU's own message: both fmpy's exception and a ``RuntimeError``."""
        said = "; ".join(self.messages[-3:]) or "no message logged"
        err = _refusal_type()(exc.function, exc.status)
        err.args = (f"the {self.name} FMU refused ({exc}): {said}",)
        return err

    def _is_int(self, name):
        return self.types[name] in ("Integer", "Int32")

    def set(self, name, value):
        name = _variable(self.vr, name, self.md.modelName)
        vr = [self.vr[name]]
        typ = self.types[name]
        if typ == "Boolean":
            self.fmu.setBoolean(vr, [bool(value)])
        elif typ == "Enumeration":  # FMI 3: accessed as Int64; FMI 2: as Integer
            (self.fmu.setInt64 if self.v3 else self.fmu.setInteger)(vr, [int(value)])
        elif typ in ("Integer", "Int32"):
            (self.fmu.setInt32 if self.v3 else self.fmu.setInteger)(vr, [int(value)])
        else:
            (self.fmu.setFloat64 if self.v3 else self.fmu.setReal)(vr, [float(value)])

    def set_reals(self, vrs, values):
        (self.fmu.setFloat64 if self.v3 else self.fmu.setReal)(vrs, list(values))

    def get_reals(self, vrs):
        return (self.fmu.getFloat64 if self.v3 else self.fmu.getReal)(vrs)

    def get_ints(self, vrs):
        return (self.fmu.getInt32 if self.v3 else self.fmu.getInteger)(vrs)

    def step(self, t, h):
        try:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except Exception as exc:
            if type(exc).__name__ == "FMICallException":
                raise self.refusal(exc) from None
            raise

    def close(self):
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


@lru_cache(maxsize=1)
def _refusal_type() -> type:
    """``FMURefusal``: fmpy's ``FMICallException`` that is also a ``RuntimeError`` (the commands report those)."""
    from fmpy.fmi1 import FMICallException

    return type("FMURefusal", (FMICallException, RuntimeError), {"__doc__": "An FMI call the FMU refused."})


def _grid(horizon: float, h: float, t_out: np.ndarray) -> np.ndarray:
    n = math.floor(horizon / h + 1e-9)
    base = np.arange(n + 1) * h
    g = np.union1d(np.round(base, 12), np.round(t_out, 12))
    g = g[g <= horizon + 1e-12]
    # merge points closer than 1e-9 h (rounding of the two grids)
    keep = np.concatenate([[True], np.diff(g) > 1e-9 * h])
    return g[keep]


def cosimulate(
    scenario: Scenario,
    step: float = 0.01,
    fmi: int = 2,
    plant: str = "fmu",
    fmu_dir: str | Path | None = None,
    rest_velocity: float = 1e-6,
    saturation: float = math.inf,
    observer: str = "discrete",
) -> SimulationResult:
    """Co-simulate the closed loop: controller FMU (fmpy) and a plant.

    Parameters
    ----------
    scenario : Scenario; a free-ball reference goes into the controller's parameters, any
        other is sampled at the communication points into its external reference inputs.
    step : communication step ``h > 0`` (the output grid points are added as
        communication points).
    fmi : 2 or 3, the FMI version of the FMUs.
    plant : ``"fmu"`` (RectangularBilliard FMU) or ``"casadi"`` (see the module docstring).
    fmu_dir : where the FMUs are (built if missing or stale, see :func:`ensure_fmus`).
    saturation : bound ``u_max`` on each force component (``inf``: none).
    observer : ``"discrete"`` (default: discretised for the zero-order hold, no ``O(h)``
        offset) or ``"hold"`` (the continuous observer integrated with the sample held).

    Returns
    -------
    SimulationResult on ``scenario.t``; ``q_inf`` is the controller's reconstruction,
    ``method`` is ``"cosim-fmi<fmi>-<plant>"``.
    """
    if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
        raise ValueError(f"step (communication step size) must be a finite number > 0, got {step!r}")
    if fmi not in (2, 3):
        raise ValueError(f"fmi must be 2 or 3, got {fmi!r}")
    if plant not in ("fmu", "casadi"):
        raise ValueError(f"plant must be 'fmu' or 'casadi', got {plant!r}")
    ctrl_start, plant_start = fmu_parameters(scenario, saturation=saturation, observer=observer)
    d = ensure_fmus(fmu_dir)
    t_out = scenario.t
    grid = _grid(scenario.horizon, float(step), t_out)
    ctrl = _Slave(d / f"fmi{fmi}" / "UnfoldingController.fmu", ctrl_start, "controller")
    cvr = [ctrl.vr[n] for n in ("u1", "u2", "qinf1", "qinf2", "qhat1", "qhat2", "vhat1", "vhat2", "yinf1", "yinf2",
                                "restitution_estimate")]
    cint = [ctrl.vr["copy1"], ctrl.vr["copy2"]]
    ref = scenario.reference
    names = ("yext1", "yext2", "dyext1", "dyext2", "ddyext1", "ddyext2")
    ext = [ctrl.vr[n] for n in names] if ctrl_start["external_reference"] else None
    qin = [ctrl.vr["q1"], ctrl.vr["q2"]]
    pl = None
    try:
        if plant == "fmu":
            pl = _Slave(d / f"fmi{fmi}" / "RectangularBilliard.fmu", {**plant_start, "v_rest": rest_velocity}, "plant")
            pvr = [pl.vr[n] for n in ("q1", "q2", "dq1", "dq2", *[f"t_impact_{w}" for w in WALLS])]
            pint = [pl.vr[n] for n in ("impacts_R", "impacts_T", "impacts_L", "impacts_B", "contact1", "contact2")]
            uin = [pl.vr["u1"], pl.vr["u2"]]
        else:
            py = HeldForcePlant(scenario.table, scenario.q0, scenario.dq0, scenario.restitution,
                                scenario.copy0, rest_velocity=rest_velocity)
            true_qinf = np.empty((len(grid), 2))
        rows = np.empty((len(grid), 17))
        contact = np.zeros((len(grid), 2), dtype=int)
        impacts: list[Impact] = []
        counts = [0, 0, 0, 0]
        for i, t in enumerate(grid):
            if plant == "fmu":
                pv = pl.get_reals(pvr)
                pi = pl.get_ints(pint)
                q, dq = pv[0:2], pv[2:4]
                for w in range(4):
                    for _ in range(pi[w] - counts[w]):
                        nan = (math.nan, math.nan)
                        impacts.append(Impact(pv[4 + w], WALLS[w], nan, nan))
                    counts[w] = pi[w]
                contact[i] = pi[4:6]
            else:
                q, dq = py.q.tolist(), py.dq.tolist()
                contact[i] = py.k
                true_qinf[i] = py.q_inf
            ctrl.set_reals(qin, q)
            if ext is not None:  # the reference through the inputs, sampled at t
                ctrl.set_reals(ext, [*ref.y_inf(t), *ref.dy_inf(t), *ref.ddy_inf(t)])
            cv = ctrl.get_reals(cvr)
            copy = ctrl.get_ints(cint)
            sig = [1.0 if c % 2 == 0 else -1.0 for c in copy]
            rows[i] = [*q, *dq, *cv[2:4], sig[0] * dq[0], sig[1] * dq[1], *cv[0:2], *cv[4:8], *cv[8:11]]
            if i + 1 == len(grid):
                break
            h = grid[i + 1] - t
            if plant == "fmu":
                pl.set_reals(uin, cv[0:2])
                pl.step(t, h)
            else:
                py.step(t, h, cv[0:2])
            ctrl.step(t, h)
        if plant == "casadi":
            impacts = py.impacts
    finally:
        ctrl.close()
        if pl is not None:
            pl.close()
    idx = np.searchsorted(grid, np.round(t_out, 12) - 1e-9 * step)
    r = rows[idx]
    info = {
        "step": float(step),
        "fmi": fmi,
        "plant": plant,
        "communication_points": len(grid),
        "restitution": float(scenario.restitution),
        "fmu_dir": str(d),
    }
    if plant == "casadi":
        info["q_inf_true"] = true_qinf[idx]  # the plant's own unfolding (exact), to judge the reconstruction
    info["y_inf_controller"] = r[:, 14:16]  # the reference the controller FMU used (its outputs yinf1, yinf2)
    if scenario.compensation != "none":  # the e the controller used (its output restitution_estimate)
        info.update(compensation=scenario.compensation, restitution_estimate=r[:, 16].copy())
    ref = scenario.reference
    y_inf = ref.y_inf(t_out)
    return SimulationResult(
        t=t_out,
        q=r[:, 0:2],
        dq=r[:, 2:4],
        q_inf=r[:, 4:6],
        dq_inf=r[:, 6:8],
        y=scenario.table.fold(y_inf),
        y_inf=y_inf,
        dy_inf=ref.dy_inf(t_out),
        u=r[:, 8:10],
        qhat=r[:, 10:12],
        vhat=r[:, 12:14],
        impacts=tuple(impacts),
        contact=contact[idx],
        method=f"cosim-fmi{fmi}-{plant}",
        info=info,
        table=scenario.table,
    )
