"""The bootstrap of the native FMI layer: how an FMU's Python slave is made.

fmi2native.c compiles this file's source (embedded at build time) into a module of the
process's interpreter named ``_flexarm_fmi_boot_<module>`` and calls :func:`create` at
every fmi2Instantiate.  It imports nothing of flexarm, and changes nothing of the host:

- the FMU's packages are imported from its resources folder under names of their own
  (``flexarm_<tag>``, ``flexarm_fmi_<tag>``, ``<Model>_<tag>``, listed in
  ``resources/requirements.json``), by finders placed in ``sys.path_importer_cache`` for
  the FMU's own folders only: ``sys.path``, ``sys.meta_path`` and the host's
  ``sys.modules`` entries are left as they are;
- nothing is written into the resources folder (no ``__pycache__``);
- imports are serialized by one lock per bootstrap, so threads that instantiate at once
  never see a partially initialized module (a thread waiting for it releases the GIL);
- the runtime requirements the build recorded (Python, numpy, scipy) are checked first,
  and a missing or incompatible one is named with the version found and how to provide
  it; a self-contained FMU (``build_fmus.py --self-contained``) provides numpy and scipy
  from its ``resources/site-packages`` where the process has none (:func:`_provide_bundled`;
  in a Python host what it provides is imported under the package's own name and stays
  for the life of the process).

Everything here is standard library; it runs in any Python >= 3.8.
"""
import importlib.machinery as _machinery
import importlib.util as _util
import json
import os
import re
import sys
import threading

_LOCK = threading.RLock()
_REQUIREMENTS = "requirements.json"


class _SourceOnly(_machinery.SourceFileLoader):
    """Reads the FMU's sources (and any bytecode it ships), never writes bytecode."""

    def set_data(self, path, data, *, _mode=0o666):
        pass


def _finder(path):
    return _machinery.FileFinder(path, (_machinery.ExtensionFileLoader,
                                        _machinery.EXTENSION_SUFFIXES),
                                 (_SourceOnly, _machinery.SOURCE_SUFFIXES),
                                 (_machinery.SourcelessFileLoader,
                                  _machinery.BYTECODE_SUFFIXES))


def _own(folder):
    """Finders of their own for ``folder`` and every folder below it (no bytecode is
    written there; Python's import machinery uses them for these paths only)."""
    for d, dirs, _ in os.walk(folder):
        dirs[:] = [x for x in dirs if x != "__pycache__"]
        if d not in sys.path_importer_cache:
            sys.path_importer_cache[d] = _finder(d)


def _provide_bundled(req, resources, started):
    """A self-contained FMU's numpy and scipy (resources/site-packages): in an
    interpreter this FMU started they come first on its path; in a Python host only
    what the host lacks is imported from the bundle (under its own name: the host has
    no such module), and what the host has is its own."""
    bundled = req.get("bundled")
    if not bundled:
        return
    site = os.path.join(resources, "site-packages")
    abi = req.get("bundled_abi")
    if abi and abi != sys.implementation.cache_tag:
        if started:
            raise ImportError(f"this FMU carries numpy and scipy for {abi}, but the Python "
                              f"it started is {sys.implementation.cache_tag}: set "
                              "FLEXARM_LIBPYTHON to a libpython of the build's version")
        return                                    # the host's own packages are checked
    _own(site)
    if started:
        if site not in sys.path:
            sys.path.insert(0, site)
        return
    missing = [name for name in sorted(bundled)
               if name not in sys.modules and _util.find_spec(name) is None]
    for name in missing:               # what the bundled package needs of the host's
        for dep, spec in req.get("bundled_requires", {}).get(name, {}).items():
            if dep in missing:
                continue
            try:
                found = _installed(dep)
            except ImportError:
                continue               # checked with the FMU's own requirements
            if not _satisfies(found, spec):
                raise ImportError(f"this FMU carries {name} {bundled[name]} for a host "
                                  f"without it, which needs {dep}{spec}; this host has "
                                  f"{dep} {found}: {_how(started)} ({name} or a {dep} it "
                                  "supports)")
    for name in missing:
        _load(name, site)


def _version(text):
    """Leading release numbers of a version string: '1.26.4rc1' -> (1, 26, 4)."""
    m = re.match(r"\d+(?:\.\d+)*", text.strip())
    return tuple(int(x) for x in m.group(0).split(".")) if m else ()


def _installed(name):
    """The version of importable package ``name`` (ImportError when it is not)."""
    return str(getattr(__import__(name), "__version__", "0"))


def _satisfies(found, spec):
    """Whether version string ``found`` meets ``spec`` ('>=1.26,<3')."""
    v = _version(found)
    for clause in spec.split(","):
        clause = clause.strip()
        if not clause:
            continue
        for op in (">=", "<=", "==", "!=", "<", ">"):
            if clause.startswith(op):
                ref = _version(clause[len(op):])
                n = max(len(v), len(ref))
                a, b = v + (0,) * (n - len(v)), ref + (0,) * (n - len(ref))
                ok = {">=": a >= b, "<=": a <= b, "==": a == b, "!=": a != b, "<": a < b,
                      ">": a > b}[op]
                if not ok:
                    return False
                break
        else:
            raise ImportError(f"requirement {spec!r}: {clause!r} is not understood")
    return True


def _how(started):
    if started:
        return ("this FMU started its own Python (a C host): install it into that Python's "
                "environment, or set FLEXARM_PYTHONPATH to a site-packages folder that has "
                "it (FLEXARM_LIBPYTHON and FLEXARM_PYTHONHOME choose another Python)")
    return "install it into the environment of the Python that runs this host"


def check_requirements(req, started):
    """Raise ImportError naming the first requirement of ``req`` (the build's
    requirements.json) this interpreter does not meet."""
    need, built = req.get("requires", {}), req.get("built_with", {})
    here = f"{sys.executable or 'this process'} (Python {sys.version.split()[0]})"
    spec = need.get("python")
    if spec and not _satisfies(sys.version.split()[0], spec):
        raise ImportError(f"this FMU needs Python {spec} (built with "
                          f"{built.get('python', '?')}); the process runs {here}")
    for name in sorted(k for k in need if k != "python"):
        spec = need[name]
        with_ = f" (built and tested with {name} {built[name]})" if name in built else ""
        try:
            found = _installed(name)
        except ImportError as exc:
            raise ImportError(f"{name} is not importable in {here}: {exc}; this FMU needs "
                              f"{name}{spec}{with_}: {_how(started)}") from None
        if not _satisfies(found, spec):
            raise ImportError(f"{name} {found} found in {here}, but this FMU needs "
                              f"{name}{spec}{with_}: {_how(started)}")


def _load(name, folder):
    """Module or package ``name`` from ``folder`` (the lock is held)."""
    mod = sys.modules.get(name)
    if mod is not None:
        return mod
    spec = _machinery.PathFinder.find_spec(name, [folder])
    if spec is None:
        raise ImportError(f"{name} is not in {folder}")
    for sub in spec.submodule_search_locations or ():
        _own(sub)                                 # the package's own folders only
    mod = _util.module_from_spec(spec)
    before = set(sys.modules)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:              # no half-imported package or submodule stays
        for key in set(sys.modules) - before:
            if key == name or key.startswith(name + "."):
                del sys.modules[key]
        raise
    return mod


def create(resources, module, cls, name, extra_path, started, log_address, component):
    """A slave ``cls`` of the FMU's module ``module`` for instance ``name``.
    ``resources``: the FMU's resources folder (checked: it must hold this build's
    module); ``extra_path``: ':'-separated folders appended to sys.path, used only in an
    interpreter this FMU started (``started``: a C host)."""
    if not os.path.isfile(os.path.join(resources, module + ".py")):
        raise ImportError(f"fmuResourceLocation {resources!r} is not the resources folder "
                          f"of this FMU (it has no {module}.py)")
    with _LOCK:
        if module not in sys.modules:
            if started:
                for p in (extra_path or "").split(":"):
                    if p and p not in sys.path:
                        sys.path.append(p)
            path = os.path.join(resources, _REQUIREMENTS)
            try:
                with open(path, encoding="utf-8") as f:
                    req = json.load(f)
            except (OSError, ValueError) as exc:
                raise ImportError(f"cannot read {path}: {exc}") from None
            sys.path_importer_cache.setdefault(resources, _finder(resources))
            _provide_bundled(req, resources, started)
            check_requirements(req, started)
            for top in req.get("load", [module]):
                _load(top, resources)
        mod = sys.modules[module]
    return getattr(mod, cls)(name, resources, log_address, component)
