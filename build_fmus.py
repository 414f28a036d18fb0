"""Build the two FMI 2.0 co-simulation FMUs with pythonfmu.

    python build_fmus.py [--out DIR]          # default DIR: dist/

writes DIR/FlexArmPlant.fmu and DIR/CompositeController.fmu.  Steps:

1. stage the flexarm package (fmus/common/flexarm) with its C kernel compiled for this
   platform into flexarm/_lib (the FMU falls back to numpy elsewhere);
2. write each FMU's documentation/index.html from its variable table;
3. build with pythonfmu (state get/set and serialization declared);
4. add to modelDescription.xml what pythonfmu 0.7 cannot write: UnitDefinitions, a
   unit on every Real, min/max from the variable table.
"""
from __future__ import annotations

import argparse
import html
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

ROOT = Path(__file__).resolve().parent
PKG = ROOT / "fmus" / "common" / "flexarm"
FMUS = {
    "FlexArmPlant": (ROOT / "fmus" / "plant" / "FlexArmPlant.py", "PLANT_TABLE"),
    "CompositeController": (ROOT / "fmus" / "controller" / "CompositeController.py",
                            "CONTROLLER_TABLE"),
}

_HOST_NOTE = """
<h2>What a host needs</h2>
<p>The FMU runs Python code through pythonfmu: the host needs CPython &gt;= 3.11 with
numpy and scipy importable.  fmpy and other Python hosts provide this themselves.
A C/C++ host (OMSimulator, fmusim, FMU checkers, Simulink) must load libpython before
the FMU and point the embedded interpreter at an environment with numpy and scipy:</p>
<pre>LD_PRELOAD=&lt;path of libpython3.x.so.1.0&gt;
PYTHONHOME=&lt;prefix of that Python&gt;      (or have its python3 first on PATH)
PYTHONPATH=&lt;site-packages with numpy and scipy&gt;</pre>
<p><code>python -m orchestrator fmu-env</code> prints these lines for the current
environment.  Extract the FMU to a path of plain ASCII characters (no <code>#</code>,
<code>+</code> or non-ASCII): the pythonfmu wrapper fails on others.</p>
<p>pythonfmu 0.7's exit-time library destructor touches freed memory; now and then this
aborts the host process at exit (after all FMI calls, with the results complete), in
Python and C hosts alike.  Write your results before the process exits; leaving with
<code>_exit</code> once they are written avoids it.</p>
<p>Status codes: pythonfmu cannot return fmi2Error, and it turns a Python exception into
fmi2Fatal, after which freeing the instance crashes the host.  So these FMUs never
raise.  An invalid parameter is logged at error level at exitInitializationMode, naming
the variable and its valid range, and every doStep then returns fmi2Discard.  A
non-finite input or a diverging simulation makes doStep return fmi2Discard with an
error-level log message.</p>
"""


def _stage_package(dest: Path) -> Path:
    """Copy the package sources and a compiled kernel into dest/flexarm."""
    sys.path.insert(0, str(PKG.parent))
    from flexarm import _ckernel

    out = dest / "flexarm"
    out.mkdir(parents=True)
    for f in PKG.iterdir():
        if f.suffix in (".py", ".c"):
            shutil.copy2(f, out / f.name)
    try:
        _ckernel.compile_kernel(out / "_lib")
    except RuntimeError as exc:
        print(f"warning: {exc}; the FMUs will run the numpy path", file=sys.stderr)
    return out


def _documentation(name: str, table, dest: Path) -> Path:
    import flexarm

    module = sys.modules[f"fmu_{name}"]
    cls = getattr(module, name)
    rows = "\n".join(
        f"<tr><td><code>{html.escape(v.name)}</code></td><td>{v.causality}</td>"
        f"<td>{v.unit or ''}</td><td>{'' if v.min is None else v.min}</td>"
        f"<td>{'' if v.max is None else v.max}</td><td>{html.escape(str(v.start))}</td>"
        f"<td>{html.escape(v.description)}</td></tr>" for v in table)
    doc = dest / f"doc_{name}"
    doc.mkdir()
    (doc / "index.html").write_text(f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{name}</title></head><body>
<h1>{name} {flexarm.__version__}</h1>
<p>{html.escape(cls.description)}</p>
<p>Reference: B. Siciliano, L. Villani, Parallel force and position control of flexible
manipulators, IEE Proc. Control Theory Appl. 147(6), 2000. Model and control laws:
the flexarm package in <code>resources/flexarm</code> (see its README for the equations,
the parameter table and where the model differs from the paper).</p>
<h2>Variables</h2>
<table border="1" cellspacing="0" cellpadding="3">
<tr><th>name</th><th>causality</th><th>unit</th><th>min</th><th>max</th><th>start</th>
<th>description</th></tr>
{rows}
</table>
{_HOST_NOTE}
</body></html>
""")
    return doc


def _postprocess(fmu: Path, table) -> None:
    """Units, UnitDefinitions, min/max and InitialUnknowns into modelDescription.xml."""
    from flexarm.fmi_support import UNITS

    with zipfile.ZipFile(fmu) as z:
        files = {n: z.read(n) for n in z.namelist()}
    root = ET.fromstring(files["modelDescription.xml"])
    by_name = {v.name: v for v in table}
    used = set()
    for sv in root.iter("ScalarVariable"):
        spec = by_name[sv.get("name")]
        real = sv.find("Real")
        if real is None:
            continue
        unit = spec.unit or "1"
        real.set("unit", unit)
        used.add(unit)
        if spec.min is not None:
            real.set("min", repr(float(spec.min)))
        if spec.max is not None:
            real.set("max", repr(float(spec.max)))
    # InitialUnknowns: calculated parameters (pythonfmu lists outputs only)
    svs = list(root.find("ModelVariables"))
    calc = [i + 1 for i, sv in enumerate(svs) if sv.get("causality") == "calculatedParameter"]
    if calc:
        structure = root.find("ModelStructure")
        iu = ET.SubElement(structure, "InitialUnknowns")
        for i in calc:
            ET.SubElement(iu, "Unknown", index=str(i))
    defs = ET.Element("UnitDefinitions")
    for u in sorted(used):
        unit_el = ET.SubElement(defs, "Unit", name=u)
        if UNITS[u]:
            ET.SubElement(unit_el, "BaseUnit", {k: str(e) for k, e in UNITS[u].items()})
    # FMI 2 order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
    children = list(root)
    pos = next(i for i, c in enumerate(children) if c.tag == "CoSimulation") + 1
    root.insert(pos, defs)
    ET.indent(root)
    files["modelDescription.xml"] = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for n, data in files.items():
            z.writestr(n, data)
    tmp.replace(fmu)


def build(out: Path) -> list[Path]:
    """Build both FMUs into ``out``; returns their paths."""
    import importlib.util

    from pythonfmu import FmuBuilder

    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    built = []
    with tempfile.TemporaryDirectory(prefix="flexarm_build_") as td:
        td = Path(td)
        pkg = _stage_package(td / "stage")
        from flexarm import interface
        for name, (script, table_name) in FMUS.items():
            spec = importlib.util.spec_from_file_location(f"fmu_{name}", script)
            module = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = module
            spec.loader.exec_module(module)
            table = getattr(interface, table_name)
            doc = _documentation(name, table, td)
            fmu = FmuBuilder.build_FMU(script, dest=out / f"{name}.fmu", project_files=[pkg],
                                       documentation_folder=doc, canGetAndSetFMUstate=True,
                                       canSerializeFMUstate=True)
            _postprocess(Path(fmu), table)
            built.append(Path(fmu))
    return built


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "dist"), help="output folder (default dist/)")
    args = ap.parse_args(argv)
    for f in build(Path(args.out)):
        print(f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
