"""The build's renaming of the packages an FMU carries (flexarm_fmi.build.vendored) and
the tag that names them."""
import shutil
import subprocess
from pathlib import Path

import pytest

from flexarm_fmi.build import BuildError, source_tag, vendored

ROOT = Path(__file__).resolve().parents[1]


def test_imports_are_renamed_to_the_fmus_copies():
    src = ("from flexarm import A\nfrom flexarm.plant import substeps\n"
           "from flexarm_fmi import convert, tables\nimport flexarm\nimport flexarm    as fa\n"
           "    from flexarm import _ckernel  # in a function\nimport flexarmish\n"
           "x = 'from flexarm import y'\n")
    assert vendored(src, "t0") == (
        "from flexarm_t0 import A\nfrom flexarm_t0.plant import substeps\n"
        "from flexarm_fmi_t0 import convert, tables\nimport flexarm_t0 as flexarm\n"
        "import flexarm_t0    as fa\n    from flexarm_t0 import _ckernel  # in a function\n"
        "import flexarmish\nx = 'from flexarm import y'\n")


@pytest.mark.parametrize("line", ["import numpy as np, flexarm", "import os, flexarm_fmi"])
def test_an_import_it_cannot_rename_stops_the_build(line):
    with pytest.raises(BuildError, match="cannot carry"):
        vendored(line + "\n", "t0")


def test_every_shipped_source_vendors(tmp_path):
    for f in list((ROOT / "fmus/common/flexarm").rglob("*.py")) + \
            list((ROOT / "fmus/fmi").glob("*.py")) + [ROOT / "fmus/plant/FlexArmPlant.py",
                                                      ROOT / "fmus/controller/CompositeController.py"]:
        vendored(f.read_text(encoding="utf-8"), "t0")


def test_the_tag_covers_the_slave_scripts(tmp_path):
    """Two slave folders that differ in one script give two tags (so two such builds
    never share module names in a process); the same sources give the same tag."""
    base = tmp_path / "fmus"
    for kind in ("plant", "controller"):
        shutil.copytree(ROOT / "fmus" / kind, base / kind,
                        ignore=shutil.ignore_patterns("__pycache__"))
    assert source_tag(base) == source_tag(ROOT / "fmus")
    script = base / "controller" / "CompositeController.py"
    script.write_text(script.read_text() + "\n# another build\n")
    assert source_tag(base) != source_tag(ROOT / "fmus")


@pytest.mark.integration
def test_the_binaries_load_on_older_glibc(plant_fmu, controller_fmu, tmp_path):
    """The FMUs' native libraries (the FMI layer and flexarm's kernel) reference no glibc
    symbol version newer than GLIBC_2.17 (the oldest glibc docs/fmi.md names; in
    particular not dlopen@GLIBC_2.34), and the FMI layer keeps libdl.so.2 as a
    dependency for the systems where dlopen lives there."""
    import re
    import shutil
    import zipfile

    if not shutil.which("objdump") or not shutil.which("readelf"):
        pytest.skip("needs binutils (objdump, readelf)")
    newest = {}
    for path in (plant_fmu, controller_fmu):
        z = zipfile.ZipFile(path)
        for name in z.namelist():
            if name.endswith(".so"):
                f = tmp_path / Path(name).name
                f.write_bytes(z.read(name))
                out = subprocess.run(["objdump", "-T", str(f)], capture_output=True,
                                     text=True, check=True).stdout
                versions = [tuple(map(int, v.split("."))) for v in
                            re.findall(r"GLIBC_([0-9.]+)\)?\s", out)]
                newest[(Path(path).name, name)] = max(versions)
                if name.startswith("binaries/"):
                    dyn = subprocess.run(["readelf", "-d", str(f)], capture_output=True,
                                         text=True, check=True).stdout
                    assert "[libdl.so.2]" in dyn, dyn
    assert len(newest) == 4, newest
    assert all(v <= (2, 17) for v in newest.values()), newest
