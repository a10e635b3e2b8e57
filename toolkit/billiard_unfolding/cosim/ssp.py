"""The closed loop of both FMUs as an SSP file (System Structure and Parameterization).

``closed_loop.ssp`` holds ``SystemStructure.ssd`` and the two FMI 2.0 FMUs in
``resources/``: plant ``q1, q2 -> controller q1, q2`` and controller ``u1, u2 -> plant
u1, u2``, with the scenario's parameters as a parameter set bound to the system
(names ``controller.<var>`` / ``plant.<var>``).  fmpy's :func:`fmpy.ssp.simulation.simulate_ssp`
(FMI 1/2 Co-Simulation only) steps the components in sequence and applies connections
after all stepped, so each FMU sees its inputs one communication step late.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..scenario import Scenario
from .loop import ensure_fmus, fmu_parameters, parameter_type

__all__ = ["run_ssp", "write_ssp"]

NS = (
    'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
    'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
    'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"'
)
CONNECTORS = {
    "controller": (("q1", "input"), ("q2", "input"), ("u1", "output"), ("u2", "output")),
    "plant": (("u1", "input"), ("u2", "input"), ("q1", "output"), ("q2", "output")),
}
CONNECTIONS = (
    ("plant", "q1", "controller", "q1"),
    ("plant", "q2", "controller", "q2"),
    ("controller", "u1", "plant", "u1"),
    ("controller", "u2", "plant", "u2"),
)


def _ssd(scenario: Scenario, step: float) -> str:
    ctrl, plant = fmu_parameters(scenario, external=False)
    params = []
    for comp, values in (("controller", ctrl), ("plant", plant)):
        for name, value in values.items():
            if comp == "controller" and name in ("q1", "q2"):
                continue  # inputs, set through the connections
            typ = parameter_type(name, 2)  # the SSP holds the FMI 2.0 FMUs
            if typ == "Boolean":
                val = "true" if value else "false"
            else:
                val = repr(int(value) if typ == "Integer" else float(value))
            params.append(
                f'            <ssv:Parameter name="{comp}.{name}"><ssv:{typ} value="{val}"/></ssv:Parameter>'
            )
    elems = []
    for comp, model in (("controller", "UnfoldingController"), ("plant", "RectangularBilliard")):
        conns = "\n".join(
            f'          <ssd:Connector name="{n}" kind="{k}"><ssc:Real/></ssd:Connector>' for n, k in CONNECTORS[comp]
        )
        elems.append(
            f'      <ssd:Component name="{comp}" type="application/x-fmu-sharedlibrary" '
            f'source="resources/{model}.fmu">\n        <ssd:Connectors>\n{conns}\n'
            "        </ssd:Connectors>\n      </ssd:Component>"
        )
    links = "\n".join(
        f'      <ssd:Connection startElement="{a}" startConnector="{b}" endElement="{c}" endConnector="{d}"/>'
        for a, b, c, d in CONNECTIONS
    )
    return "\n".join(
        [
            '<?xml version="1.0" encoding="UTF-8"?>',
            f'<ssd:SystemStructureDescription {NS} version="1.0" name="closed_loop">',
            '  <ssd:System name="closed_loop">',
            "    <ssd:ParameterBindings>",
            "      <ssd:ParameterBinding>",
            "        <ssd:ParameterValues>",
            '          <ssv:ParameterSet version="1.0" name="scenario">',
            "          <ssv:Parameters>",
            *params,
            "          </ssv:Parameters>",
            "          </ssv:ParameterSet>",
            "        </ssd:ParameterValues>",
            "      </ssd:ParameterBinding>",
            "    </ssd:ParameterBindings>",
            "    <ssd:Elements>",
            *elems,
            "    </ssd:Elements>",
            "    <ssd:Connections>",
            links,
            "    </ssd:Connections>",
            "  </ssd:System>",
            f'  <ssd:DefaultExperiment startTime="0.0" stopTime={quoteattr(repr(float(scenario.horizon)))}/>',
            "</ssd:SystemStructureDescription>",
            "",
        ]
    )


def write_ssp(
    scenario: Scenario,
    out_dir: str | Path,
    fmi: int = 2,
    step: float = 0.01,
    fmu_dir: str | Path | None = None,
) -> Path:
    """Write ``out_dir/closed_loop.ssp`` (FMI 2.0 FMUs: fmpy's SSP runner supports FMI 1/2 only)."""
    if fmi != 2:
        raise ValueError("the SSP uses the FMI 2.0 FMUs (fmpy's SSP simulation supports FMI 1.0/2.0 only)")
    d = ensure_fmus(fmu_dir)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "closed_loop.ssp"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", _ssd(scenario, step))
        for model in ("UnfoldingController", "RectangularBilliard"):
            zf.write(d / "fmi2" / f"{model}.fmu", f"resources/{model}.fmu")
    return path


def run_ssp(path: str | Path, stop_time: float, step: float):
    """Run the SSP with fmpy (its parameter set passed explicitly: fmpy does not apply bindings)."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(path))
    pset = ssd.system.parameterBindings[0].parameterValues[0]
    for p in pset.parameters:  # fmpy passes SSV literals on as strings: give it the Boolean values
        if p.type == "Boolean":
            p.value = p.value == "true"
    return simulate_ssp(str(path), stop_time=stop_time, step_size=step, parameter_set=pset)
