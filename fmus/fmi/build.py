"""Build the flexarm FMUs (FMI 2.0 or FMI 3.0 co-simulation, binary for this platform):
both editions from the same variable tables, slaves and native core.

Each FMU holds
- ``binaries/<platform>/<Model>.so``: the native layer ``fmi2native.c`` (and
  ``fmi3native.c`` for FMI 3.0, binaries/<arch>-<os>/), compiled here
  with the system C compiler; it records this build's GUID, the slave's module and class
  and where this Python lives (libpython, home, site-packages);
- ``resources/``: the slave script, the ``flexarm`` package (with its C kernel compiled
  into ``_lib``) and the Python half of the FMI layer (``flexarm_fmi``), each under a
  name of its own (``<name>_<tag>``, :func:`source_tag`) so that an FMU imports only
  what it carries;
- ``modelDescription.xml`` and ``documentation/index.html``, generated from the slave's
  variable table.

:func:`build_fmus` is the entry point (``build_fmus.py`` and the orchestrator call it).
"""
from __future__ import annotations

import hashlib
import html
import json
import math
import re
import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from datetime import datetime, timezone
from pathlib import Path
from typing import Dict, List, Optional
from xml.etree import ElementTree as ET

import flexarm

from . import tables
from .variables import FMI3_TYPES, UNITS, fmi3_variables

__all__ = ["build_fmus", "build_fmu", "FMUS", "python_environment", "BuildError",
           "vendored", "source_tag", "EDITIONS", "CLOCKS"]

HERE = Path(__file__).resolve().parent
PKG_FLEXARM = Path(flexarm.__file__).resolve().parent

#: model name -> (slave script relative to the project's fmus/ folder, variable table)
FMUS = {
    "FlexArmPlant": ("plant/FlexArmPlant.py", tables.PLANT_TABLE),
    "CompositeController": ("controller/CompositeController.py", tables.CONTROLLER_TABLE),
}

#: the native layer's C sources (with the headers beside them), per FMI edition
NATIVE_SOURCES = ("fmi2native.c", "fmi2_python.c", "fmi2_states.c")
NATIVE_SOURCES_3 = NATIVE_SOURCES + ("fmi3native.c",)

#: the FMI editions build_fmus makes
EDITIONS = (2, 3)

#: model -> (name of its clock, the parameter that is its interval): FMI 3.0's periodic
#: time-based Clock of the sampled controller, whose outputs are clocked by it
CLOCKS = {"CompositeController": ("sample", "T_s")}

_NAMESPACE = uuid.UUID("5b1f2d8e-6c4e-4d55-9a7e-2f1e0c3b9a11")


class BuildError(RuntimeError):
    """The FMUs could not be built (no compiler, a compile error)."""


def _platform_dir(fmi: int = 2) -> str:
    """binaries/ folder: FMI 2.0's linux64, FMI 3.0's platform tuple x86_64-linux."""
    bits = "64" if sys.maxsize > 2 ** 32 else "32"
    if sys.platform.startswith("linux"):
        os_name = "linux"
    elif sys.platform == "darwin":
        os_name = "darwin"
    else:
        raise BuildError(f"building the native FMI layer is not supported on {sys.platform}")
    if fmi == 2:
        return os_name + bits
    import platform
    arch = {"x86_64": "x86_64", "amd64": "x86_64", "aarch64": "aarch64",
            "arm64": "aarch64", "i686": "x86", "i386": "x86"}.get(platform.machine().lower())
    if arch is None:
        raise BuildError(f"no FMI 3.0 platform tuple for the machine {platform.machine()}")
    return f"{arch}-{os_name}"


def python_environment() -> Dict[str, str]:
    """Where this Python lives, as the native layer records it: libpython (shared
    library), home (sys.base_prefix) and the site-packages with numpy and scipy."""
    lib = ""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if name and name.endswith((".so", ".dylib")) or (name and ".so." in name):
            cand = Path(libdir) / name
            if cand.exists():
                lib = str(cand)
                break
    import numpy
    import scipy
    paths = []
    for p in (sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"],
              str(Path(numpy.__file__).resolve().parents[1]),
              str(Path(scipy.__file__).resolve().parents[1])):
        if p not in paths:
            paths.append(p)
    return {"libpython": lib, "home": sys.base_prefix, "pythonpath": ":".join(paths)}


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_literal(text: str) -> str:
    """``text`` as a C string literal, one source line per line of text (UTF-8 bytes
    outside printable ASCII as octal escapes)."""
    out = []
    for line in text.splitlines(keepends=True):
        lit = "".join(chr(b) if 32 <= b < 127 and chr(b) not in '\\"?' else
                      {10: "\\n", 92: "\\\\", 34: '\\"', 63: "\\?"}.get(b, f"\\{b:03o}")
                      for b in line.encode("utf-8"))
        out.append(f'    "{lit}"')
    return "\n".join(out) or '    ""'


def _fmi_headers() -> Path:
    import fmpy
    inc = Path(fmpy.__file__).resolve().parent / "c-code"
    if not ((inc / "fmi2Functions.h").exists() and (inc / "fmi3Functions.h").exists()):
        raise BuildError(f"the FMI 2.0 and 3.0 headers are not in {inc}")
    return inc


def compile_native(dest: Path, model: str, module: str, cls: str, guid: str,
                   extra_cflags=(), fmi: int = 2, table=None) -> Path:
    """Compile the native layer (:data:`NATIVE_SOURCES`, with the bootstrap boot.py
    embedded) into dest (the FMU's shared library ``<model>.so``, whose slave is class
    ``cls`` of module ``module`` in resources/); returns its path.  ``extra_cflags``:
    more compiler flags (e.g. the tests' sanitizers).  ``fmi`` 3: the FMI 3.0 entry
    points (:data:`NATIVE_SOURCES_3`), with the model's clock (:data:`CLOCKS`) at the
    value reference after ``table``'s variables (default: the model's table)."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise BuildError("no C compiler found (cc or $CC): the FMUs' native FMI layer is "
                         "compiled at build time")
    env = python_environment()
    dest.mkdir(parents=True, exist_ok=True)
    out = dest / (model + (".dylib" if sys.platform == "darwin" else ".so"))
    defs = {"FLEXARM_GUID": guid, "FLEXARM_MODULE": module, "FLEXARM_CLASS": cls,
            "FLEXARM_LIBPYTHON": env["libpython"], "FLEXARM_PYTHONHOME": env["home"],
            "FLEXARM_PYTHONPATH": env["pythonpath"]}
    ints = {"FLEXARM_FMI": fmi}
    if fmi == 3:
        table = dict(FMUS)[model][1] if table is None else table
        ints["FLEXARM_TIME_VR"] = len(table)
        ints["FLEXARM_HAS_EVENT_MODE"] = int(model in CLOCKS)
        if model in CLOCKS:
            names = [v.name for v in table]
            ints["FLEXARM_CLOCK_VR"] = len(table) + 1
            ints["FLEXARM_CLOCK_INTERVAL_VR"] = names.index(CLOCKS[model][1])
    elif fmi != 2:
        raise BuildError(f"FMI edition {fmi!r}: 2 or 3")
    sources = NATIVE_SOURCES_3 if fmi == 3 else NATIVE_SOURCES
    with tempfile.TemporaryDirectory(prefix="flexarm_cc_") as gen:
        # the bootstrap's source as a C string (fmi2_boot.h)
        boot = (HERE / "boot.py").read_text(encoding="utf-8")
        (Path(gen) / "fmi2_boot.h").write_text(
            f"static const char BOOT_SRC[] =\n{_c_literal(boot)};\n", encoding="utf-8")
        cmd = [cc, "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-std=c99",
               "-D_GNU_SOURCE", "-Wall", "-Werror=implicit-function-declaration",
               "-I", str(_fmi_headers()), "-I", gen, "-I", str(HERE),
               *(f"-D{k}={_c_string(v)}" for k, v in defs.items()),
               *(f"-D{k}={v}" for k, v in ints.items()),
               *extra_cflags, *(str(HERE / f) for f in sources), "-o", str(out),
               "-lm", "-pthread"]
        if sys.platform.startswith("linux"):
            # no Python symbol is linked; libdl stays a dependency (dlopen before glibc 2.34)
            cmd += ["-Wl,--no-undefined", "-Wl,--no-as-needed", "-l:libdl.so.2"]
        else:
            cmd.append("-ldl")
        res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise BuildError(f"compiling the native FMI layer failed:\n{res.stderr}")
    return out


_IMPORT = re.compile(r"^(\s*from\s+|\s*import\s+)(flexarm_fmi|flexarm)(?=[\s.,]|$)", re.M)


def vendored(source: str, tag: str) -> str:
    """``source`` with its imports of flexarm and flexarm_fmi renamed to the FMU's own
    copies flexarm_<tag> and flexarm_fmi_<tag> (``import flexarm`` binds the copy to the
    name flexarm), so that an FMU never runs, nor replaces, another copy of the
    packages in the process: the host's, or another build's."""
    def sub(m):
        head, name = m.group(1), m.group(2)
        rest = source[m.end():m.end() + 80]
        if head.lstrip().startswith("import") and not rest.startswith(".") \
                and not re.match(r"\s+as\s", rest):
            return f"{head}{name}_{tag} as {name}"            # import flexarm
        return f"{head}{name}_{tag}"
    out = _IMPORT.sub(sub, source)
    for line in re.findall(r"^\s*(?:from|import)\s[^\n]*", out, re.M):
        code = re.sub(r"\sas\s+\w+", "", line.split("#")[0])
        if re.search(r"\b(?:flexarm_fmi|flexarm)\b(?!_)", code):
            raise BuildError(f"an import the FMU's renamed packages cannot carry: {line.strip()!r}"
                             " (write 'from flexarm... import ...')")
    return out


def runtime_requirements() -> Dict[str, str]:
    """What the FMUs' Python code needs at run time: the Python and the numpy and scipy
    version ranges of the project's dependencies (pyproject.toml in a checkout, else the
    installed package's metadata)."""
    lines: List[str] = []
    pyproject = HERE.parents[1] / "pyproject.toml"
    import tomllib
    meta = tomllib.loads(pyproject.read_text(encoding="utf-8")).get("project", {}) \
        if pyproject.exists() else {}
    if meta.get("name") == "flexarm":
        lines, python = meta["dependencies"], meta["requires-python"]
    else:
        from importlib import metadata
        lines = [r for r in metadata.requires("flexarm") or [] if "extra ==" not in r]
        python = metadata.metadata("flexarm")["Requires-Python"]
    out = {"python": python}
    for line in lines:
        m = re.match(r"\s*(numpy|scipy)\s*([^;]*)", line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    return out


def _built_with() -> Dict[str, str]:
    import numpy
    import scipy
    return {"python": sys.version.split()[0], "numpy": numpy.__version__,
            "scipy": scipy.__version__, "abi": sys.implementation.cache_tag}


def source_tag(base: Optional[Path] = None) -> str:
    """The name suffix of an FMU's own copies of the packages: 12 hex digits of
    :func:`source_digest` of the sources it is built from (the slave scripts under
    ``base``), the same for FMUs built from the same sources."""
    return source_digest(base)[:12]


#: what a self-contained FMU carries besides its own packages
BUNDLED = ("numpy", "scipy")


def _bundle(site: Path) -> Dict[str, str]:
    """Copy the installed distributions of :data:`BUNDLED` (their packages and the
    shared libraries their wheels carry, e.g. numpy.libs; not their tests, headers and
    stubs) into ``site``, with their sources compiled to checked-hash bytecode for this
    Python; returns name -> version."""
    import compileall
    import py_compile
    from importlib import metadata

    site.mkdir(parents=True, exist_ok=True)
    out = {}
    skip = {".pyc", ".pyi", ".pxd", ".pyx", ".h", ".c", ".cpp", ".f", ".f90"}
    for name in BUNDLED:
        dist = metadata.distribution(name)
        out[name] = dist.version
        for f in dist.files or ():
            parts = Path(f).parts
            if not parts or parts[0] == ".." or parts[0].endswith(".dist-info") \
                    or {"__pycache__", "tests", "include"} & set(parts) or f.suffix in skip:
                continue
            src = Path(dist.locate_file(f))
            if src.is_file():
                dest = site / f
                dest.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dest)
        if not (site / name / "__init__.py").is_file():
            raise BuildError(f"--self-contained: the installed {name} lists no files "
                             "(no RECORD, e.g. a distribution's package): install numpy "
                             "and scipy with pip into the build environment")
    compileall.compile_dir(str(site), quiet=2, workers=1,
                           invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
    return out


def _bundled_requires() -> Dict[str, Dict[str, str]]:
    """What each bundled package needs of the others (its metadata), for a host that
    has some of them: name -> {dependency: specifier}."""
    from importlib import metadata

    out: Dict[str, Dict[str, str]] = {}
    for name in BUNDLED:
        for r in metadata.requires(name) or []:
            m = re.match(r"\s*([A-Za-z0-9_.-]+)\s*([^;]*)(;.*)?$", r)
            if m and m.group(1).lower() in BUNDLED and not m.group(3):
                out.setdefault(name, {})[m.group(1).lower()] = m.group(2).strip()
    return out


def _stage_resources(res: Path, script: Path, tag: str, bundle=None) -> str:
    """The slave script as module ``<script>_<tag>`` and both packages as
    ``flexarm_<tag>`` and ``flexarm_fmi_<tag>`` (sources with their imports renamed,
    :func:`vendored`; flexarm's compiled kernel).  Returns the slave's module name."""
    from flexarm import _ckernel

    res.mkdir(parents=True)
    module = f"{script.stem}_{tag}"
    (res / f"{module}.py").write_text(vendored(script.read_text(encoding="utf-8"), tag),
                                      encoding="utf-8")
    for src, name in ((PKG_FLEXARM, "flexarm"), (HERE, "flexarm_fmi")):
        out = res / f"{name}_{tag}"
        out.mkdir()
        for f in _package_files(src, name):
            dest = out / f.relative_to(src)
            dest.parent.mkdir(parents=True, exist_ok=True)
            if f.suffix == ".py":
                dest.write_text(vendored(f.read_text(encoding="utf-8"), tag),
                                encoding="utf-8")
            else:
                shutil.copy2(f, dest)
    req = {"load": [f"flexarm_{tag}", f"flexarm_fmi_{tag}", module],
           "requires": runtime_requirements(), "built_with": _built_with()}
    if bundle is not None:                     # (folder, name -> version) of _bundle
        shutil.copytree(bundle[0], res / "site-packages")
        req["bundled"] = bundle[1]
        req["bundled_requires"] = _bundled_requires()
        req["bundled_abi"] = sys.implementation.cache_tag
    (res / "requirements.json").write_text(json.dumps(req, indent=1, sort_keys=True) + "\n",
                                           encoding="utf-8")
    try:
        _ckernel.compile_kernel(res / f"flexarm_{tag}" / "_lib")
    except RuntimeError as exc:
        print(f"warning: {exc}; the FMUs will run the numpy path", file=sys.stderr)
    return module


def _guid(model: str, res: Path, fmi: int = 2) -> str:
    h = hashlib.sha256(model.encode() + (b"" if fmi == 2 else f"/fmi{fmi}".encode()))
    for f in sorted(res.rglob("*")):
        if f.is_file():
            h.update(str(f.relative_to(res)).encode())
            h.update(f.read_bytes())
    for f in sorted(HERE.glob("fmi[23]*.[ch]")):           # the native layer
        h.update(f.read_bytes())
    return str(uuid.uuid5(_NAMESPACE, h.hexdigest()))


def _fmt(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    return repr(float(x))


_STATES = ("Instantiated", "InitializationMode", "StepComplete", "StepFailed", "Terminated",
           "Error")
#: FMI 3.0's names of the same states (fmi2native.c: state_name), and Event Mode
_STATES_3 = {"Instantiated": "Instantiated", "InitializationMode": "InitializationMode",
             "EventMode": "EventMode", "StepComplete": "StepMode",
             "StepFailed": "StepDiscarded", "Terminated": "Terminated", "Error": "Error"}
_OTHER_TYPES = "Float32, Int8, UInt8, Int16, UInt16, UInt32, Int64, UInt64, Binary"


def calls_table(fmi: int = 2) -> str:
    """The Markdown table of which FMI call of edition ``fmi`` is allowed in which state,
    read from the native layer's one table for both editions (fmi2_calls.h);
    docs/fmi.md holds both."""
    text = (HERE / "fmi2_calls.h").read_text(encoding="utf-8")
    sets = {name: set(re.findall(r"\w+", body.replace("\\", " ")))
            for name, body in re.findall(r"#define (S_\w+) \(([^)]*)\)", text, re.S)}
    body = text[text.index("#define FMI_CALLS"):text.index("#define FMI_MASK_B")]
    states_of = list(_STATES_3) if fmi == 3 else list(_STATES)
    names = [_STATES_3[st] for st in states_of] if fmi == 3 else states_of
    rows = ["| call | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for kind, args in re.findall(r"\b(B|F2|F3)\(([^()]*(?:\([^()]*\))?[^()]*)\)",
                                 body.replace("\\\n", " ")):
        parts = [a.strip() for a in re.split(r",\s*", args, maxsplit=2 if kind == "B" else 1)]
        calls = {"B": {2: parts[0], 3: parts[1]}, "F2": {2: parts[0]},
                 "F3": {3: parts[0]}}[kind]
        if fmi not in calls:
            continue
        call = calls[fmi]
        if call.endswith("OtherType"):
            call = call.replace("OtherType", f"{{{_OTHER_TYPES}}}")
        states = set()
        for tok in re.findall(r"\w+", parts[-1]):
            states |= sets.get(tok, {tok})
        rows.append(f"| {call} | " + " | ".join("x" if st in states else ""
                                                for st in states_of) + " |")
    return "\n".join(rows)


def declared_min(v):
    """The ``min`` a variable declares: FMI's min is inclusive, so a range open at its
    lower bound lo, (lo, ...), declares the smallest value it accepts, the next double
    above lo (5e-324 for lo = 0)."""
    if v.type != "Real":
        return int(v.min)
    return math.nextafter(float(v.min), math.inf) if v.lo_open else float(v.min)


def _unit_and_range(v) -> dict:
    """A variable's unit (Real) and declared min / max (not Boolean) as model-description
    attributes, the same in both editions."""
    attrs = {}
    if v.type == "Real":
        attrs["unit"] = v.unit or "1"
    if v.min is not None and v.type != "Boolean":
        attrs["min"] = _fmt(declared_min(v))
    if v.max is not None and v.type != "Boolean":
        attrs["max"] = _fmt(v.max if v.type == "Real" else int(v.max))
    return attrs


def _units_logs_experiment(root, table, cls, edition: str) -> None:
    """The UnitDefinitions, LogCategories and DefaultExperiment of a model description
    (the same in both editions but for the statuses' names, ``edition`` "fmi2" or
    "fmi3")."""
    units = sorted({v.unit or "1" for v in table if v.type == "Real"})
    defs = ET.SubElement(root, "UnitDefinitions")
    for u in units:
        el = ET.SubElement(defs, "Unit", name=u)
        if UNITS[u]:
            ET.SubElement(el, "BaseUnit", {k: str(e) for k, e in UNITS[u].items()})
    cats = ET.SubElement(root, "LogCategories")
    for name, text in (("logStatusWarning", f"messages with {edition}Warning"),
                       ("logStatusDiscard", f"messages with {edition}Discard"),
                       ("logStatusError", f"messages with {edition}Error (always reported)"),
                       ("logStatusFatal", f"messages with {edition}Fatal (always reported)"),
                       ("logAll", "all messages")):
        ET.SubElement(cats, "Category", name=name, description=text)
    t0, t1, dt = cls.DEFAULT_EXPERIMENT
    ET.SubElement(root, "DefaultExperiment", startTime=_fmt(t0), stopTime=_fmt(t1),
                  stepSize=_fmt(dt))


def model_description(model: str, cls, table, guid: str) -> bytes:
    """modelDescription.xml for the slave class ``cls`` and its variable ``table``."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model, "guid": guid,
        "description": cls.DESCRIPTION, "author": "flexarm developers",
        "version": flexarm.__version__, "license": "MIT",
        "generationTool": f"flexarm_fmi {flexarm.__version__}",
        "generationDateAndTime": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "variableNamingConvention": "structured", "numberOfEventIndicators": "0"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true", "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false"})
    _units_logs_experiment(root, table, cls, "fmi2")
    mv = ET.SubElement(root, "ModelVariables")
    outputs, unknowns = [], []
    for i, v in enumerate(table):
        attrs = {"name": v.name, "valueReference": str(i), "description": v.description,
                 "causality": v.causality, "variability": v.fmi_variability}
        computed = v.causality in ("output", "calculatedParameter")
        if computed:
            attrs["initial"] = "calculated"
            unknowns.append(i + 1)
            if v.causality == "output":
                outputs.append(i + 1)
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        ta = _unit_and_range(v)
        if not computed:
            ta["start"] = _fmt(bool(v.start) if v.type == "Boolean" else
                               int(v.start) if v.type == "Integer" else float(v.start))
        ET.SubElement(sv, v.type, ta)
    ms = ET.SubElement(root, "ModelStructure")
    out_el = ET.SubElement(ms, "Outputs")
    for i in outputs:
        ET.SubElement(out_el, "Unknown", index=str(i))
    iu = ET.SubElement(ms, "InitialUnknowns")
    for i in unknowns:
        ET.SubElement(iu, "Unknown", index=str(i))
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def _start3(v3) -> str:
    """The start of an FMI 3.0 variable: its elements' starts, space-separated."""
    table_starts = v3.starts
    v = v3.var
    return " ".join(_fmt(bool(x) if v.type == "Boolean" else int(x) if v.type == "Integer"
                         else float(x)) for x in table_starts)


def model_description3(model: str, cls, table, token: str) -> bytes:
    """FMI 3.0 modelDescription.xml for the slave class ``cls`` and its variable ``table``
    (the same table as FMI 2.0's): the runs x[1..n] / x[i,j] become Float64 arrays with
    <Dimension> (:func:`flexarm_fmi.variables.fmi3_variables`), value reference = the
    table index of the first element; Real/Integer/Boolean are Float64/Int32/Boolean, with
    the same units and ranges; the model's clock (:data:`CLOCKS`) is a periodic
    time-based input Clock (intervalVariability fixed: its interval is the parameter
    T_s) at value reference len(table) + 1, and the outputs are clocked by it (and so not
    initial unknowns); the independent variable time is at len(table)."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": model, "instantiationToken": token,
        "description": cls.DESCRIPTION, "author": "flexarm developers",
        "version": flexarm.__version__, "license": "MIT",
        "generationTool": f"flexarm_fmi {flexarm.__version__}",
        "generationDateAndTime": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "variableNamingConvention": "structured"})
    clock = CLOCKS.get(model)
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model, "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false",
        "providesAdjointDerivatives": "false", "providesPerElementDependencies": "false",
        "canHandleVariableCommunicationStepSize": "true", "maxOutputDerivativeOrder": "0",
        "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
        "canReturnEarlyAfterIntermediateUpdate": "false",
        "hasEventMode": "true" if clock else "false",
        "providesEvaluateDiscreteStates": "false"})
    _units_logs_experiment(root, table, cls, "fmi3")
    mv = ET.SubElement(root, "ModelVariables")
    outputs, unknowns = [], []
    clock_vr = len(table) + 1
    ET.SubElement(mv, "Float64", {"name": "time", "valueReference": str(len(table)),
                                  "description": "simulation time", "causality":
                                  "independent", "variability": "continuous", "unit": "s"})
    for v3 in fmi3_variables(table):
        v = v3.var
        attrs = {"name": v3.name, "valueReference": str(v3.first),
                 "description": _array_description(v3, table),
                 "causality": v.causality, "variability": v.fmi_variability}
        computed = v.causality in ("output", "calculatedParameter")
        if computed:
            attrs["initial"] = "calculated"
            if v.causality == "output":
                outputs.append(v3.first)
                if clock:               # held from the last sample: clocked by the clock
                    attrs["variability"] = "discrete"
                    attrs["clocks"] = str(clock_vr)
            if "clocks" not in attrs:   # clocked variables are no initial unknowns
                unknowns.append(v3.first)
        attrs.update(_unit_and_range(v))
        if not computed:
            attrs["start"] = _start3(v3)
        el = ET.SubElement(mv, FMI3_TYPES[v.type], attrs)
        for n in v3.shape:
            ET.SubElement(el, "Dimension", start=str(n))
    if clock:
        ET.SubElement(mv, "Clock", {
            "name": clock[0], "valueReference": str(clock_vr),
            "description": f"the controller's sampling instants t_k = k {clock[1]}: a "
                           f"periodic time-based Clock of interval {clock[1]} (a fixed "
                           "parameter); with eventModeUsed the host takes each sample in "
                           "Event Mode, otherwise fmi3DoStep samples internally",
            "causality": "input", "variability": "discrete",
            "intervalVariability": "fixed", "canBeDeactivated": "false",
            "supportsFraction": "false"})
    ms = ET.SubElement(root, "ModelStructure")
    for vr in outputs:
        ET.SubElement(ms, "Output", valueReference=str(vr))
    for vr in unknowns:
        ET.SubElement(ms, "InitialUnknown", valueReference=str(vr))
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def _array_description(v3, table) -> str:
    """An FMI 3.0 variable's description: a scalar's own; an array's from its first and
    last elements' (the numbers that differ between them are the indices i, j), with the
    index ranges and, for a matrix, the element order."""
    d = v3.var.description
    if not v3.shape:
        return d
    last = table[v3.first + v3.size - 1].description
    a, b = list(re.finditer(r"\d+", d)), list(re.finditer(r"\d+", last))
    if len(a) == len(b):
        letters, out, pos = iter("ij"), [], 0
        for ma, mb in zip(a, b):
            if ma.group() != mb.group():
                out += [d[pos:ma.start()], next(letters, "k")]
                pos = ma.end()
        d = "".join(out) + d[pos:]
    if len(v3.shape) == 1:
        return d + f" (i = 1..{v3.shape[0]})"
    return d + f" (i = 1..{v3.shape[0]}, j = 1..{v3.shape[1]}; row-major)"


_HOST_NOTE = """
<h2>What a host needs</h2>
<p>The model runs as Python code behind a native FMI 2.0 layer of its own
(<code>binaries/</code>, compiled from <code>flexarm_fmi/fmi2native.c</code>). It needs
(also in <code>resources/requirements.json</code>, checked at fmi2Instantiate):</p>
<pre>{req}</pre>
<p>In a Python host (fmpy, libcosimpy) the FMU uses the host's interpreter and its
environment, and changes nothing of it (sys.path, modules, environment, signal handlers).
In any other host the FMU loads the Python it was built with, recorded at build time:</p>
<pre>{env}</pre>
<p>Override with the environment variables <code>FLEXARM_LIBPYTHON</code> (path of
libpython3.x.so), <code>FLEXARM_PYTHONHOME</code> and <code>FLEXARM_PYTHONPATH</code>
(':'-separated folders with numpy and scipy, appended to the path of a Python the FMU
started); <code>python -m orchestrator fmu-env</code> prints them for the current
environment.  No LD_PRELOAD is needed, extraction folders may
contain any characters, and the interpreter is never finalized, so nothing runs at
process exit.</p>
<h2>Status codes</h2>
<p>Every call checks the FMI 2.0 co-simulation state machine; an illegal call, an unknown
value reference or a wrong type, a parameter outside its range (set or at
exitInitializationMode, also physical consistency: reach, modes, RK4 step), a fixed
parameter set after initialization, a step size that is not finite and positive, a
communication point that is not the FMU's time, a step whose work exceeds the bound
given in the variable descriptions, or a foreign, truncated or corrupted FMU state
returns fmi2Error with a message naming the call; the instance then allows getters,
fmi2SetFMUstate, fmi2Terminate, fmi2Reset and fmi2FreeInstance.  A simulation that
leaves the model's validity (non-finite values, a link tip deflected by more than 0.3 of
its length) returns fmi2Discard on the first such step, with a message.  Error and fatal
messages are always logged; others when logging is on.</p>
"""


def _host_note(fmi: int) -> str:
    """The documentation's host notes, in the edition's call names."""
    if fmi == 2:
        return _HOST_NOTE
    return (_HOST_NOTE.replace("FMI 2.0", "FMI 3.0").replace("fmi2Instantiate",
                                                              "fmi3InstantiateCoSimulation")
            .replace("fmi2native.c", "fmi3native.c").replace("fmi2SetFMUstate",
                                                              "fmi3SetFMUState")
            .replace("exitInitializationMode", "fmi3ExitInitializationMode")
            .replace("fmi2", "fmi3"))


def _documentation(model: str, cls, table, doc: Path, fmi: int = 2) -> None:
    rows = "\n".join(
        f"<tr><td><code>{html.escape(v.name)}</code></td><td>{v.causality}</td>"
        f"<td>{v.unit or ''}</td><td>{'' if v.min is None else ('> ' if v.lo_open else '') + str(v.min)}</td>"
        f"<td>{'' if v.max is None else v.max}</td><td>{html.escape(str(v.start))}</td>"
        f"<td>{html.escape(v.description)}</td></tr>" for v in table)
    env = python_environment()
    env_text = "\n".join(f"{k}: {html.escape(v)}" for k, v in env.items())
    built = _built_with()
    req_text = "\n".join(f"{k}{html.escape(v)}" + (f"  (built and tested with {built[k]})"
                                                   if k in built else "")
                         for k, v in runtime_requirements().items())
    doc.mkdir(parents=True)
    (doc / "index.html").write_text(f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{model}</title></head><body>
<h1>{model} {flexarm.__version__}</h1>
<p>{html.escape(cls.DESCRIPTION)}</p>
<p>Reference: B. Siciliano, L. Villani, Parallel force and position control of flexible
manipulators, IEE Proc. Control Theory Appl. 147(6), 2000. Model and control laws:
the flexarm package in <code>resources/flexarm_&lt;tag&gt;</code>.</p>
<h2>Variables</h2>
<table border="1" cellspacing="0" cellpadding="3">
<tr><th>name</th><th>causality</th><th>unit</th><th>min</th><th>max</th><th>start</th>
<th>description</th></tr>
{rows}
</table>
{_host_note(fmi).format(env=env_text, req=req_text)}
</body></html>
""", encoding="utf-8")


def _load_slave_class(script: Path, model: str, res: Path):
    """The slave class, imported from its script against this process's packages (for
    the class attributes modelDescription and the documentation need)."""
    spec = importlib.util.spec_from_file_location(f"_flexarm_build_{model}", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, model)


def build_fmu(model: str, script: Path, out: Path, tag: Optional[str] = None,
              self_contained: bool = False, bundle=None, fmi: int = 2) -> Path:
    """Build one FMU ``out/<model>.fmu`` from its slave script, its packages named with
    ``tag`` (default :func:`source_tag` of the script's slave folder); returns its path.
    ``self_contained``: the FMU also carries numpy and scipy (:data:`BUNDLED`) for this
    Python's ABI in ``resources/site-packages`` (``bundle``: a folder :func:`_bundle`
    made, with its versions, to share between builds).  ``fmi``: the edition, 2 or 3 (the
    same table, slave and resources; the model description, the binary's entry points
    and its folder differ)."""
    if fmi not in EDITIONS:
        raise BuildError(f"FMI edition {fmi!r}: one of {', '.join(map(str, EDITIONS))}")
    table = dict(FMUS)[model][1]
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="flexarm_build_") as td:
        root = Path(td) / model
        res = root / "resources"
        tag = tag or source_tag(script.parent.parent)
        if self_contained and bundle is None:
            bundle = (Path(td) / "bundle", _bundle(Path(td) / "bundle"))
        module = _stage_resources(res, script, tag, bundle)
        guid = _guid(model, res, fmi)
        cls = _load_slave_class(script, model, res)
        compile_native(root / "binaries" / _platform_dir(fmi), model, module, model, guid,
                       fmi=fmi, table=table)
        md = model_description3 if fmi == 3 else model_description
        (root / "modelDescription.xml").write_bytes(md(model, cls, table, guid))
        _documentation(model, cls, table, root / "documentation", fmi)
        fmu = out / f"{model}.fmu"
        tmp = fmu.with_suffix(".fmu.tmp")
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for f in sorted(root.rglob("*")):
                rel = f.relative_to(root)
                bundled = rel.parts[:2] == ("resources", "site-packages")
                if f.is_file() and ("__pycache__" not in f.parts or bundled):
                    # the bundle is large: quick compression (about 0.45 of its size)
                    z.write(f, rel.as_posix(), compresslevel=1 if bundled else None)
        tmp.replace(fmu)
    return fmu


def build_fmus(out, fmus_dir: Optional[Path] = None, self_contained: bool = False,
               fmi: int = 2) -> List[Path]:
    """Build both FMUs of edition ``fmi`` (2 or 3) into ``out``; ``fmus_dir`` holds
    plant/ and controller/ (default: the slave scripts shipped with this package, else
    the checkout's fmus/)."""
    base = Path(fmus_dir) if fmus_dir else _slave_scripts_dir()
    tag = source_tag(base)
    with tempfile.TemporaryDirectory(prefix="flexarm_bundle_") as td:
        bundle = (Path(td), _bundle(Path(td))) if self_contained else None
        return [build_fmu(m, base / rel, Path(out).resolve(), tag, bundle=bundle, fmi=fmi)
                for m, (rel, _) in FMUS.items()]


def _slave_scripts_dir() -> Path:
    """plant/ and controller/ with the slave scripts: the checkout's fmus/ (this package
    is fmus/fmi there), else the copies installed as flexarm_fmi.slaves."""
    for base in (HERE.parent, HERE / "slaves"):
        if all((base / rel).exists() for rel, _ in FMUS.values()):
            return base
    raise BuildError("the slave scripts (plant/FlexArmPlant.py, "
                     "controller/CompositeController.py) are not found")


def _package_files(src: Path, name: str) -> List[Path]:
    """The sources of package ``name`` at ``src`` that an FMU ships: flexarm's .py and
    .c files with its subpackages (flexarm.design), flexarm_fmi's .py files but build.py."""
    files = sorted(src.rglob("*")) if name == "flexarm" else sorted(src.iterdir())
    return [f for f in files if f.is_file() and "__pycache__" not in f.parts
            and ((f.suffix == ".py" and f.name != "build.py")
                 or (name == "flexarm" and f.suffix == ".c"))]


def source_files(base: Optional[Path] = None) -> List[Path]:
    """Every file an FMU is built from (physics, FMI layer, the slave scripts under
    ``base``, default :func:`_slave_scripts_dir`)."""
    base = _slave_scripts_dir() if base is None else Path(base)
    files = [f for d in (PKG_FLEXARM, HERE) for f in sorted(d.iterdir())
             if f.suffix in (".py", ".c", ".h")]
    files += [f for f in sorted(PKG_FLEXARM.rglob("*")) if f.parent != PKG_FLEXARM
              and "__pycache__" not in f.parts and f.suffix in (".py", ".c")]
    return files + [base / rel for rel, _ in FMUS.values()]


def source_digest(base: Optional[Path] = None) -> str:
    """Digest of :func:`source_files` (each file's path inside its package or the slave
    folder, and its contents)."""
    base = _slave_scripts_dir() if base is None else Path(base)
    h = hashlib.sha256()
    for f in source_files(base):
        for root in (PKG_FLEXARM, HERE, base):
            if f.is_relative_to(root):
                h.update(f"{root.name}/{f.relative_to(root).as_posix()}".encode())
                break
        h.update(f.read_bytes())
    return h.hexdigest()
