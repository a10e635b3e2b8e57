"""Validate FMUs: fmpy's ``validate_fmu`` plus one run of each interface type."""

from __future__ import annotations

from pathlib import Path

__all__ = ["validate"]


def validate(path: str | Path, stop_time: float = 2.0) -> list[str]:
    """Problems found in the FMU at ``path`` (empty list: none).

    A file that is not a zip archive is one problem (no exception).  Runs
    :func:`fmpy.validation.validate_fmu`, then simulates every interface type the
    FMU declares (Model Exchange with fmpy's CVode, Co-Simulation) to ``stop_time`` with
    the default start values, and checks that the outputs are finite.
    """
    import zipfile

    import numpy as np
    from fmpy import read_model_description, simulate_fmu
    from fmpy.validation import validate_fmu

    path = str(path)
    if not zipfile.is_zipfile(path):
        return [f"{path} is not an FMU: not a zip archive"]
    try:
        problems = list(validate_fmu(path))
    except (zipfile.BadZipFile, OSError, KeyError) as exc:
        return [f"{path} is not a readable FMU: {exc}"]
    if problems:
        return problems
    md = read_model_description(path)
    kinds = [
        k
        for k, present in (("ModelExchange", md.modelExchange), ("CoSimulation", md.coSimulation))
        if present
    ]
    for kind in kinds:
        try:
            res = simulate_fmu(path, fmi_type=kind, stop_time=stop_time)
        except Exception as exc:
            problems.append(f"{kind} run failed: {exc}")
            continue
        for name in res.dtype.names:
            if not np.all(np.isfinite(res[name])):
                problems.append(f"{kind} run: output {name} is not finite")
    return problems
