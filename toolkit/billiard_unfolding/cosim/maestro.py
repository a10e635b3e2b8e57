"""The closed loop of both FMI 2.0 FMUs co-simulated by INTO-CPS Maestro (a Java master).

:func:`multimodel` writes Maestro's legacy ("sg1") multi-model and simulation JSON for a
scenario; :func:`run_maestro` runs ``maestro import sg1 ... -i`` with the jars that
``make importers`` puts in ``$BILLIARD_TOOLS/maestro/lib`` (default
``~/.cache/billiard-unfolding/tools``) and returns the CSV it wrote.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np

from ..scenario import Scenario
from .loop import ensure_fmus, fmu_parameters, parameter_type

__all__ = ["multimodel", "run_maestro"]


def multimodel(scenario: Scenario, fmu_dir: str | Path, step: float) -> tuple[dict, dict]:
    """Maestro's multi-model (FMUs, connections, parameters) and simulation configuration."""
    d = Path(ensure_fmus(fmu_dir)).resolve()
    ctrl, plant = fmu_parameters(scenario, external=False)
    def value(k, v):  # JSON true/false for a Boolean, an integer for Integer and Enumeration
        typ = parameter_type(k, 2)  # Maestro runs the FMI 2.0 FMUs
        return bool(v) if typ == "Boolean" else int(v) if typ != "Real" else float(v)

    params = {}
    for k, v in ctrl.items():
        if k not in ("q1", "q2"):  # inputs: set through the connections
            params["{ctrl}.c." + k] = value(k, v)
    params.update({"{plant}.p." + k: value(k, v) for k, v in plant.items()})
    mm = {
        "fmus": {
            "{ctrl}": (d / "fmi2" / "UnfoldingController.fmu").as_uri(),
            "{plant}": (d / "fmi2" / "RectangularBilliard.fmu").as_uri(),
        },
        "connections": {
            "{plant}.p.q1": ["{ctrl}.c.q1"],
            "{plant}.p.q2": ["{ctrl}.c.q2"],
            "{ctrl}.c.u1": ["{plant}.p.u1"],
            "{ctrl}.c.u2": ["{plant}.p.u2"],
        },
        "parameters": params,
    }
    sim = {"startTime": 0.0, "endTime": float(scenario.horizon), "algorithm": {"type": "fixed-step", "size": step}}
    return mm, sim


def run_maestro(
    scenario: Scenario, lib_dir: str | Path, work: str | Path, fmu_dir: str | Path, step: float = 0.01
) -> dict[str, np.ndarray]:
    """Run Maestro on the closed loop; columns of its ``outputs.csv`` by name."""
    java = shutil.which("java")
    if java is None:
        raise RuntimeError("java not found (Maestro needs a Java runtime >= 11)")
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    mm, sim = multimodel(scenario, fmu_dir, step)
    (work / "multimodel.json").write_text(json.dumps(mm, indent=1))
    (work / "sim.json").write_text(json.dumps(sim, indent=1))
    cmd = [
        java,
        "-cp",
        str(Path(lib_dir) / "*"),
        "org.intocps.maestro.Main",
        "import",
        "sg1",
        "multimodel.json",
        "sim.json",
        "-output",
        "out",
        "-i",
    ]
    proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"Maestro failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    with open(work / "out" / "outputs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
