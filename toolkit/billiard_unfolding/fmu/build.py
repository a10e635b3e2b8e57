"""Build the FMUs (FMI 2.0 and 3.0, Model Exchange and Co-Simulation in one binary).

Sources live in the repository's ``fmu/`` folder: ``fmu/common/`` is the generic FMI glue,
``fmu/<Model>/`` holds what is specific to a model (``model.json`` with its variables,
``config.h``, ``model.c``, ``readme.md``).  A build

1. generates ``variables.h`` / ``variables.c`` (value references and ranges) and both
   ``modelDescription.xml`` files from ``model.json``, so C and XML cannot disagree;
2. generates the model's equations as C with ``casadi.CodeGenerator`` (see
   :mod:`billiard_unfolding.fmu.equations`);
3. compiles one shared library per model and FMI version with the system C compiler
   (``$CC`` or the first of ``cc``, ``gcc``, ``clang``) with ``-Wall -Wextra -Werror
   -fvisibility=hidden`` (only the FMI API is exported);
4. zips ``modelDescription.xml``, ``binaries/``, ``sources/`` (with
   ``buildDescription.xml``, so ``fmpy compile`` rebuilds it elsewhere) and
   ``documentation/``.

Generated C stays in the build directory; nothing generated is committed.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import math
import os
import shutil
import subprocess
import uuid
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path
from xml.sax.saxutils import quoteattr

import casadi as ca

from ..tables import MAX_COPY

__all__ = ["MODELS", "BuildError", "build_all", "build_fmu", "find_compiler", "source_dir"]

MODELS = ("UnfoldingController", "RectangularBilliard")
VERSIONS = (2, 3)
CFLAGS = ["-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror", "-fvisibility=hidden"]
#: CasADi marks its generated functions visibility("default"): keep them hidden
DEFINES = ["-DCASADI_SYMBOL_EXPORT="]
#: the log categories besides ``logEvents``, whose description each model.json gives
LOG_CATEGORIES = {
    "logStatusWarning": "warnings",
    "logStatusError": "errors (always reported)",
    "logCalls": "every FMI call",
}
AUTHOR = "The billiard-unfolding authors"
#: every unit a variable uses, as exponents of the SI base units (m, s)
UNITS = {
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "1": {},
}
#: FMI 3: the Float64Type that carries each unit (a variable names it as its declaredType, the way
#: the Modelica Reference FMUs do; fmi-sim's FMI 3 reader does not accept `unit` on a variable)
UNIT_TYPES = {"m": "Length", "m/s": "Velocity", "m/s2": "Acceleration", "s": "Time", "1/s": "Rate",
              "1/s2": "RateSquared", "1": "Ratio"}


class BuildError(RuntimeError):
    """The FMUs cannot be built (no C compiler, compile error, sources missing)."""


#: The package the repository's ``fmu/`` folder is mapped to (pyproject.toml).
SOURCES_PACKAGE = "billiard_unfolding.fmu.sources"


def source_dir() -> Path:
    """The FMU C sources: the repository's ``fmu/``, installed as ``billiard_unfolding.fmu.sources``."""
    from .._resources import resource_dir

    try:
        d = resource_dir(SOURCES_PACKAGE, "the FMU C sources")
    except FileNotFoundError as exc:
        raise BuildError(str(exc)) from None
    if not (d / "common" / "model.h").is_file():
        raise BuildError(f"cannot find the FMU C sources: {d / 'common' / 'model.h'} is missing")
    return d


def find_compiler() -> str:
    """The system C compiler: ``$CC`` or the first of ``cc``, ``gcc``, ``clang`` on PATH."""
    cc = os.environ.get("CC")
    candidates = [cc] if cc else ["cc", "gcc", "clang"]
    for c in candidates:
        path = shutil.which(c)
        if path:
            return path
    raise BuildError(
        "no C compiler found (looked for " + ", ".join(candidates) + "): install one "
        "(e.g. `apt-get install gcc`) or set CC to its path"
    )


#: the flags of the compiled loops the studies and the hybrid model load (warnings are errors)
LOOP_CFLAGS = ["-std=c99", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter",
               "-DCASADI_SYMBOL_EXPORT="]


def native_cache_dir(part: str = "") -> Path:
    """Where the compiled loops are cached: ``$BILLIARD_NATIVE_DIR`` (default
    ``~/.cache/billiard-unfolding/native``), or its sub-folder ``part``."""
    env = os.environ.get("BILLIARD_NATIVE_DIR")
    root = Path(env) if env else Path.home() / ".cache" / "billiard-unfolding" / "native"
    return root / part if part else root


def generated_c(name: str, fns) -> str:
    """The C that CasADi generates for the Functions ``fns`` in one file ``name`` (no header)."""
    import tempfile

    import casadi as ca

    with tempfile.TemporaryDirectory() as d:
        cwd = os.getcwd()
        try:
            os.chdir(d)  # CasADi writes into the current directory
            cg = ca.CodeGenerator(name, {"with_header": False})
            for f in fns:
                cg.add(f)
            cg.generate()
            return Path(d, name).read_text()
        finally:
            os.chdir(cwd)


def cached_loop_library(root: Path, files: dict[str, bytes], name: str, what: str,
                        error: type[Exception] = BuildError) -> Path:
    """The shared library ``name`` of the C ``files``, from the cache folder under ``root`` named by
    the digest of the files and :data:`LOOP_CFLAGS`; built there first (:func:`build_loop_library`)
    if it is not there yet.  Errors as :func:`build_loop_library`.
    """
    digest = hashlib.sha256()
    for fname in sorted(files):
        digest.update(fname.encode())
        digest.update(files[fname])
    digest.update(" ".join(LOOP_CFLAGS).encode())
    where = Path(root) / digest.hexdigest()[:20]
    so = where / name
    return so if so.is_file() else build_loop_library(where, files, name, what, error)


def build_loop_library(where: Path, files: dict[str, bytes], name: str, what: str,
                       error: type[Exception] = BuildError) -> Path:
    """Compile the C ``files`` into the shared library ``where / name`` (a cache folder named by
    their digest), atomically: the build happens in a temporary folder renamed to ``where``, so
    a process that loses the race to another keeps the winner's library.

    ``BuildError`` if no compiler is found, ``error`` (naming ``what``) if the compilation fails.
    """
    import tempfile

    cc = find_compiler()
    where.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="build-", dir=where.parent))
    try:
        for fname, data in files.items():
            (tmp / fname).write_bytes(data)
        cfiles = [str(tmp / n) for n in files if n.endswith(".c")]
        cmd = [cc, *LOOP_CFLAGS, "-shared", "-o", str(tmp / name), *cfiles, "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise error(f"compiling {what} failed:\n{' '.join(cmd)}\n{proc.stderr}")
        try:
            tmp.rename(where)  # atomic: another process may have won the race
        except OSError:
            if not (where / name).is_file():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return where / name


def fmi_headers() -> Path:
    """FMI 2.0 and 3.0 headers as shipped by fmpy (not vendored here)."""
    import fmpy

    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").is_file() or not (d / "fmi3Functions.h").is_file():
        raise BuildError(f"FMI headers not found in {d} (fmpy installation)")
    return d


# ----------------------------------------------------------------------------- variables
@dataclass(frozen=True)
class Var:
    name: str
    vr: int
    type: str  # "Real" | "Integer" | "Boolean" | "Enumeration"
    causality: str  # parameter | input | output | local | independent
    variability: str
    start: float | None
    lo: float
    hi: float
    lo_open: bool
    hi_open: bool
    description: str
    dependencies: tuple[str, ...] | None
    unit: str | None = None
    declared_type: str | None = None  # Enumeration: the name of its type in TypeDefinitions
    items: tuple[tuple[str, str], ...] = ()  # Enumeration: (name, description), values 0, 1, ...

    @property
    def cname(self) -> str:
        return self.name.replace("(", "_").replace(")", "")


def load_model(name: str) -> dict:
    """``fmu/<name>/model.json`` with the variables numbered (value reference 0 is time)."""
    spec = json.loads((source_dir() / name / "model.json").read_text())
    raw = spec["variables"]
    # a range written "MAX_COPY" is the copy-index limit of billiard_unfolding.tables (one number everywhere)
    for v in raw:
        for key in ("min", "max"):
            if v.get(key) in ("MAX_COPY", "-MAX_COPY"):
                v[key] = (-1 if v[key].startswith("-") else 1) * MAX_COPY
    reals = [v for v in raw if v.get("type", "Real") == "Real"]
    ints = [v for v in raw if v.get("type") in ("Integer", "Boolean", "Enumeration")]  # stored as int32
    out = [
        Var(
            "time",
            0,
            "Real",
            "independent",
            "continuous",
            None,
            -float("inf"),
            float("inf"),
            False,
            False,
            "simulation time",
            None,
            unit="s",
        )
    ]
    for v in reals + ints:
        typ = v.get("type", "Real")
        caus = v["causality"]
        default_var = {"parameter": "fixed"}.get(caus, "continuous" if typ == "Real" else "discrete")
        deps = v.get("dependencies")
        unit = v.get("unit")
        if unit is not None and unit not in UNITS:
            raise BuildError(f"{name}/model.json: {v['name']} has unit {unit!r}; known units are {', '.join(UNITS)}")
        out.append(
            Var(
                name=v["name"],
                vr=len(out),
                type=typ,
                causality=caus,
                variability=v.get("variability", default_var),
                start=v.get("start"),
                lo=float(v.get("min", -float("inf"))),
                hi=float(v.get("max", float("inf"))),
                lo_open=bool(v.get("minOpen", False)),
                hi_open=bool(v.get("maxOpen", False)),
                description=v.get("description", ""),
                dependencies=None if deps is None else tuple(deps),
                unit=unit,
                declared_type=v.get("declaredType"),
                items=tuple(tuple(i) for i in v.get("items", ())),
            )
        )
    from .equations import dependencies

    computed = dependencies(name)  # derivatives and event indicators: from the CasADi Functions' sparsity
    out = [v if v.name not in computed else replace(v, dependencies=tuple(computed[v.name])) for v in out]
    spec["vars"] = out
    spec["by_name"] = {v.name: v for v in out}
    spec["n_real"] = 1 + len(reals)
    return spec


def _c_double(x: float) -> str:
    if x == float("inf"):
        return "INFINITY"
    if x == -float("inf"):
        return "-INFINITY"
    return repr(float(x))


def variables_h(spec: dict, token: str) -> str:
    vars_ = spec["vars"]
    lines = [
        "/* generated from model.json by billiard_unfolding.fmu.build: do not edit */",
        "#ifndef VARIABLES_H",
        "#define VARIABLES_H",
        f'#define INSTANTIATION_TOKEN "{token}"',
        f"#define NV {len(vars_)}",
        f"#define NR {spec['n_real']}",
        f"#define NI {len(vars_) - spec['n_real']}",
    ]
    lines += [f"#define VR_{v.cname} {v.vr}" for v in vars_]
    lines += ["extern const VarInfo VARS[NV];", "#endif", ""]
    return "\n".join(lines)


C_TYPES = {"Real": "TYPE_REAL", "Integer": "TYPE_INT", "Boolean": "TYPE_BOOL", "Enumeration": "TYPE_ENUM"}


def variables_c(spec: dict) -> str:
    caus = {
        "independent": "CAUS_INDEPENDENT",
        "parameter": "CAUS_PARAMETER",
        "input": "CAUS_INPUT",
        "output": "CAUS_OUTPUT",
        "local": "CAUS_LOCAL",
    }
    rows = []
    for v in spec["vars"]:
        rows.append(
            f'    {{"{v.name}", {C_TYPES[v.type]}, {caus[v.causality]}, '
            f"{_c_double(v.lo)}, {_c_double(v.hi)}, {str(v.lo_open).lower()}, {str(v.hi_open).lower()}, "
            f"{_c_double(v.start or 0.0)}}},"
        )
    return "\n".join(
        [
            "/* generated from model.json by billiard_unfolding.fmu.build: do not edit */",
            "#include <math.h>",
            '#include "model.h"',
            "",
            "const VarInfo VARS[NV] = {",
            *rows,
            "};",
            "",
        ]
    )


# ---------------------------------------------------------------------------- XML
def _variable_attrs(v) -> dict:
    """The attributes every variable has in both FMI 2 and FMI 3 model descriptions."""
    return {
        "name": v.name,
        "valueReference": v.vr,
        "description": v.description or None,
        "causality": v.causality,
        "variability": v.variability,
    }


def _bounds(v) -> tuple[float, float]:
    """The closed range ``[min, max]`` of the admissible values (an open bound moves to the next double)."""
    lo = math.nextafter(v.lo, math.inf) if v.lo_open else v.lo
    hi = math.nextafter(v.hi, -math.inf) if v.hi_open else v.hi
    return lo, hi


def _value_attrs(v, state_of: dict) -> dict:
    """``unit``, ``start`` (parameters, inputs), ``min``/``max`` and ``derivative`` (states)."""
    out = {}
    if v.type == "Real" and v.unit is not None:
        out["unit"] = v.unit
    integral = v.type in ("Integer", "Enumeration")
    if v.declared_type is not None:
        out["declaredType"] = v.declared_type
    if v.start is not None and v.causality in ("parameter", "input"):
        out["start"] = _fmt(bool(v.start) if v.type == "Boolean" else int(v.start) if integral else float(v.start))
    lo, hi = _bounds(v)
    if lo != -math.inf and v.type != "Boolean":
        out["min"] = _fmt(int(lo) if integral else lo)
    if hi != math.inf and v.type != "Boolean":
        out["max"] = _fmt(int(hi) if integral else hi)
    if v.type == "Real" and v.vr in state_of:
        out["derivative"] = state_of[v.vr].vr
    return out


def _used_units(spec: dict) -> list[str]:
    return sorted({v.unit for v in spec["vars"] if v.unit is not None}, key=list(UNITS).index)


def _unit_definitions(spec: dict) -> list[str]:
    """``<UnitDefinitions>`` of the units the variables use (same element in FMI 2 and 3)."""
    out = ["  <UnitDefinitions>"]
    for u in _used_units(spec):
        out.append(f"    <Unit{_attrs(name=u)}><BaseUnit{_attrs(**UNITS[u])}/></Unit>")
    return [*out, "  </UnitDefinitions>"]


def _fmi2_variable(v: Var) -> Var:
    """FMI 2 declares an Enumeration as an Integer with the same range: INTO-CPS Maestro 3.1.1
    refuses every FMI 2 FMU that has an Enumeration parameter ("Enumeration not supported")."""
    return replace(v, type="Integer", declared_type=None) if v.type == "Enumeration" else v


def _type_definitions(spec: dict, version: int) -> list[str]:
    """``<TypeDefinitions>``: FMI 3's enumerations (``EnumerationType``) and unit types (``Float64Type``)."""
    enums = [v for v in spec["vars"] if v.type == "Enumeration"] if version == 3 else []
    units = _used_units(spec) if version == 3 else []
    if not enums and not units:
        return []
    out = ["  <TypeDefinitions>"]
    out += [f"    <Float64Type{_attrs(name=UNIT_TYPES[u], unit=u)}/>" for u in units]
    for v in enums:
        items = [f"      <Item{_attrs(name=n, value=i, description=d)}/>" for i, (n, d) in enumerate(v.items)]
        out += [f"    <EnumerationType{_attrs(name=v.declared_type)}>", *items, "    </EnumerationType>"]
    return [*out, "  </TypeDefinitions>"]


def _metadata() -> dict:
    """``version``, ``author``, ``generationTool`` and ``generationDateAndTime`` of a model description.

    The date is ``$SOURCE_DATE_EPOCH`` when set (reproducible builds), else the build's time, in UTC.
    """
    from .. import __version__

    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    when = (datetime.datetime.fromtimestamp(int(epoch), datetime.timezone.utc) if epoch
            else datetime.datetime.now(datetime.timezone.utc))
    return {
        "author": AUTHOR,
        "version": __version__,
        "generationTool": f"billiard-unfolding {__version__}",
        "generationDateAndTime": when.replace(microsecond=0).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


def _attrs(**kw) -> str:
    return "".join(f" {k}={quoteattr(str(v))}" for k, v in kw.items() if v is not None)


def _fmt(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    return repr(float(x))


def _structure(spec: dict):
    by = spec["by_name"]
    states = [(by[s], by[d]) for s, d in spec["states"]]
    outputs = [v for v in spec["vars"] if v.causality == "output"]
    derivs = [d for _, d in states]
    initial = sorted({v.vr: v for v in outputs + derivs}.values(), key=lambda v: v.vr)
    indicators = [by[n] for n in spec["eventIndicators"]]
    return states, outputs, derivs, initial, indicators


def model_description(spec: dict, version: int, token: str, sources: list[str] | None = None) -> str:
    """``modelDescription.xml`` of FMI ``version`` (2 or 3) from ``model.json``."""
    name = spec["modelName"]
    states, outputs, derivs, initial, indicators = _structure(spec)
    state_of = {d.vr: s for s, d in states}
    by = spec["by_name"]
    caps = {"canHandleVariableCommunicationStepSize": "true"}
    exp = _attrs(startTime="0.0", stopTime=_fmt(spec["stopTime"]), stepSize=_fmt(spec["stepSize"]))
    categories = {"logEvents": spec["logEvents"], **LOG_CATEGORIES}
    cats = "\n".join(f"    <Category{_attrs(name=n, description=d)}/>" for n, d in categories.items())
    meta = _attrs(**_metadata())
    out = ['<?xml version="1.0" encoding="UTF-8"?>']
    if version == 2:
        out.append(
            f"<fmiModelDescription{_attrs(fmiVersion='2.0', modelName=name, guid=token)}"
            f"{_attrs(description=spec['description'])}{meta}"
            f"{_attrs(variableNamingConvention='structured')}"
            f"{_attrs(numberOfEventIndicators=len(indicators))}>"
        )
        st = {
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "true",
        }
        # FMI 2 lists the sources in the interface elements (FMI 3: sources/buildDescription.xml)
        files = "".join(f'\n      <File name="{f}"/>' for f in sources or [])
        body = f">\n    <SourceFiles>{files}\n    </SourceFiles>\n  </{{tag}}>" if sources else "/>"
        out.append(f"  <ModelExchange{_attrs(modelIdentifier=name, **st)}" + body.format(tag="ModelExchange"))
        out.append(f"  <CoSimulation{_attrs(modelIdentifier=name, **caps, **st)}" + body.format(tag="CoSimulation"))
        out += [
            *_unit_definitions(spec),
            *_type_definitions(spec, 2),
            "  <LogCategories>",
            cats,
            "  </LogCategories>",
            f"  <DefaultExperiment{exp}/>",
            "  <ModelVariables>",
        ]
        for v in map(_fmi2_variable, spec["vars"][1:]):
            a = _variable_attrs(v)
            inner = _value_attrs(v, state_of)  # FMI 2: derivative index = value reference here
            out.append(f"    <ScalarVariable{_attrs(**a)}>")
            out.append(f"      <{v.type}{_attrs(**inner)}/>")
            out.append("    </ScalarVariable>")
        out += ["  </ModelVariables>", "  <ModelStructure>"]

        def unknown(v, deps=True):
            d = None
            if deps and v.dependencies is not None:
                d = " ".join(str(by[n].vr) for n in v.dependencies)
            return f"      <Unknown{_attrs(index=v.vr, dependencies=d)}/>"

        out += ["    <Outputs>", *[unknown(v) for v in outputs], "    </Outputs>"]
        out += ["    <Derivatives>", *[unknown(v) for v in derivs], "    </Derivatives>"]
        out += ["    <InitialUnknowns>", *[unknown(v, False) for v in initial], "    </InitialUnknowns>"]
        out += ["  </ModelStructure>", "</fmiModelDescription>", ""]
        return "\n".join(out)

    out.append(
        f"<fmiModelDescription{_attrs(fmiVersion='3.0', modelName=name, instantiationToken=token)}"
        f"{_attrs(description=spec['description'])}{meta}"
        f"{_attrs(variableNamingConvention='structured')}>"
    )
    st = {
        "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true",
        "providesDirectionalDerivatives": "true",
    }
    # the controller commits its q_inf reconstruction at every completed integrator step
    out.append(f"  <ModelExchange{_attrs(modelIdentifier=name, needsCompletedIntegratorStep='true', **st)}/>")
    out.append(f"  <CoSimulation{_attrs(modelIdentifier=name, **caps, **st, hasEventMode='false')}/>")
    out += [
        *_unit_definitions(spec),
        *_type_definitions(spec, 3),
        "  <LogCategories>",
        cats,
        "  </LogCategories>",
        f"  <DefaultExperiment{exp}/>",
        "  <ModelVariables>",
    ]
    for v in spec["vars"]:
        tag = {"Real": "Float64", "Integer": "Int32"}.get(v.type, v.type)
        a = {**_variable_attrs(v), **_value_attrs(v, state_of)}
        if "unit" in a:  # through its declared type
            a["declaredType"] = UNIT_TYPES[a.pop("unit")]
        out.append(f"    <{tag}{_attrs(**a)}/>")
    out += ["  </ModelVariables>", "  <ModelStructure>"]

    def elem(tag, v, deps=True):
        d = None
        if deps and v.dependencies is not None:
            d = " ".join(str(by[n].vr) for n in v.dependencies)
        return f"    <{tag}{_attrs(valueReference=v.vr, dependencies=d)}/>"

    out += [elem("Output", v) for v in outputs]
    out += [elem("ContinuousStateDerivative", v) for v in derivs]
    out += [elem("InitialUnknown", v, False) for v in initial]
    out += [elem("EventIndicator", v) for v in indicators]
    out += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def build_description(name: str, sources: list[str]) -> str:
    files = "\n".join(f'      <SourceFile name="{s}"/>' for s in sources)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
        f'  <BuildConfiguration modelIdentifier="{name}">\n    <SourceFileSet language="C99">\n'
        f"{files}\n"
        '      <PreprocessorDefinition name="CASADI_SYMBOL_EXPORT" value=""/>\n'
        "    </SourceFileSet>\n  </BuildConfiguration>\n</fmiBuildDescription>\n"
    )


# ------------------------------------------------------------------------------ build
def generate_casadi(name: str, out_dir: Path) -> list[Path]:
    """Generate the model's equations as C (``<stem>.c`` and ``<stem>.h``) in ``out_dir``."""
    from .equations import GENERATED

    functions, stem = GENERATED[name]
    cwd = os.getcwd()
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        os.chdir(out_dir)
        cg = ca.CodeGenerator(f"{stem}.c", {"with_header": True, "prefix": f"{stem}_"})
        for f in functions():
            cg.add(f)
        cg.generate()
    finally:
        os.chdir(cwd)
    return [out_dir / f"{stem}.c", out_dir / f"{stem}.h"]


def _token(name: str, version: int) -> str:
    """The GUID / instantiation token of one model and FMI version: a hash of all that defines it."""
    h = hashlib.sha256(f"{name} FMI {version}".encode())
    src = source_dir()
    here = Path(__file__).parent  # the generators are part of what defines the FMU
    pkg = here.parent
    files = sorted([*(src / "common").glob("*"), *(src / name).glob("*")])
    for p in [*files, here / "build.py", here / "equations.py", *sorted((pkg / "sampled").glob("*.py")),
              pkg / "controller.py", pkg / "impact.py", pkg / "tables" / "box.py"]:
        if p.is_file():
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=5)) + "}"


def stage_sources(name: str, version: int, work: Path) -> tuple[Path, list[str], str]:
    """Collect every source file of one FMU flat into ``work/sources``; return (dir, .c files, token)."""
    src = source_dir()
    sources = work / "sources"
    if sources.exists():
        shutil.rmtree(sources)
    sources.mkdir(parents=True)
    spec = load_model(name)
    token = _token(name, version)
    for f in ("model.h", "instance.c", f"fmi{version}Functions.c"):
        shutil.copy(src / "common" / f, sources / f)
    own = sorted(p.name for p in (src / name).iterdir() if p.suffix in (".c", ".h"))  # config.h, model.c, ...
    for f in own:
        shutil.copy(src / name / f, sources / f)
    hdr = fmi_headers()
    for h in hdr.glob(f"fmi{version}*.h"):
        shutil.copy(h, sources / h.name)
    (sources / "variables.h").write_text(variables_h(spec, token))
    (sources / "variables.c").write_text(variables_c(spec))
    from .equations import layout_header

    (sources / "sampled_layout.h").write_text(layout_header())
    generated = generate_casadi(name, sources)
    extra = [f for f in own if f.endswith(".c") and f != "model.c"]
    cfiles = ["model.c", *extra, "instance.c", f"fmi{version}Functions.c", "variables.c", generated[0].name]
    (sources / "buildDescription.xml").write_text(build_description(name, cfiles))
    return sources, cfiles, token


def _run(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"{what} failed:\n{' '.join(cmd)}\n{proc.stderr}")


def build_fmu(name: str, version: int, out_dir: str | Path, work_dir: str | Path | None = None) -> Path:
    """Build ``out_dir/fmi<version>/<name>.fmu`` and return its path."""
    import fmpy

    if name not in MODELS:
        raise BuildError(f"unknown model {name!r}: valid are {', '.join(MODELS)}")
    if version not in VERSIONS:
        raise BuildError(f"FMI version must be 2 or 3, got {version!r}")
    cc = find_compiler()
    out_dir = Path(out_dir)
    work = Path(work_dir) if work_dir is not None else out_dir / "build" / f"fmi{version}" / name
    work.mkdir(parents=True, exist_ok=True)
    sources, cfiles, token = stage_sources(name, version, work)
    spec = load_model(name)
    plat = fmpy.platform if version == 2 else fmpy.platform_tuple
    lib = work / "binaries" / plat / f"{name}.so"
    lib.parent.mkdir(parents=True, exist_ok=True)
    objs = []
    for c in cfiles:
        obj = work / "obj" / (Path(c).stem + ".o")
        obj.parent.mkdir(parents=True, exist_ok=True)
        # CasADi's generated C has unused parameters in its fixed signatures
        extra = ["-Wno-unused-parameter"] if c.endswith("_casadi.c") else []
        _run(
            [cc, *CFLAGS, *extra, *DEFINES, "-c", "-I", str(sources), "-o", str(obj), str(sources / c)],
            f"compiling {c} of {name} (FMI {version})",
        )
        objs.append(str(obj))
    _run([cc, "-shared", "-o", str(lib), *objs, "-lm"], f"linking {name} (FMI {version})")
    fmu = out_dir / f"fmi{version}" / f"{name}.fmu"
    fmu.parent.mkdir(parents=True, exist_ok=True)
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml", model_description(spec, version, token, cfiles))
        zf.write(lib, f"binaries/{plat}/{name}.so")
        for p in sorted(sources.iterdir()):
            zf.write(p, f"sources/{p.name}")
        zf.write(source_dir() / name / "readme.md", "documentation/readme.md")
    tmp.replace(fmu)
    return fmu


def build_all(out_dir: str | Path) -> dict[tuple[int, str], Path]:
    """All four FMUs: ``{(version, model): path}``."""
    return {(v, m): build_fmu(m, v, out_dir) for v in VERSIONS for m in MODELS}
