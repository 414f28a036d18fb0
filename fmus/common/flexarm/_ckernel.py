"""Loader of the compiled plant kernel (``_kernel.c``), with a pure-Python fallback.

The kernel is a plain C shared library (no Python API), found in this order:

1. ``_lib/flexarm_kernel-<platform>-<hash>.so`` beside this file: shipped prebuilt in
   the FMUs by ``flexarm_fmi.build``;
2. the user cache (``$FLEXARM_CACHE`` or ``~/.cache/flexarm``), compiled there on first
   use with the C compiler ``$CC`` (default ``cc``) when one is available.

``<hash>`` is a digest of the C source, so a stale library is never loaded.  Set
``FLEXARM_KERNEL=python`` to force the numpy reference path.  When no library can be
had the plant runs on the numpy path (same results, about 300x slower:
``python benchmarks/kernel_speedup.py``) and a warning
says why.
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

__all__ = ["load_kernel", "library_name", "compile_kernel", "ModelStruct", "pack_model",
           "LawStruct", "pack_law"]

_HERE = Path(__file__).resolve().parent
_SOURCE = _HERE / "_kernel.c"
MAXM = 6
MAXN = 2 + 2 * MAXM


class ModelStruct(ctypes.Structure):
    """Mirror of ``model_t`` in _kernel.c."""
    _fields_ = [
        ("m1", ctypes.c_int), ("m2", ctypes.c_int), ("n", ctypes.c_int),
        ("l1", ctypes.c_double), ("l2", ctypes.c_double), ("g0", ctypes.c_double),
        ("M2", ctypes.c_double), ("md1", ctypes.c_double), ("md2", ctypes.c_double),
        ("v1", ctypes.c_double * MAXM), ("v2", ctypes.c_double * MAXM),
        ("Z1", ctypes.c_double * (MAXM * MAXM)), ("Z2", ctypes.c_double * (MAXM * MAXM)),
        ("phi1e", ctypes.c_double * MAXM), ("dphi1e", ctypes.c_double * MAXM),
        ("phi2e", ctypes.c_double * MAXM),
        ("a2", ctypes.c_double * MAXN), ("B0", ctypes.c_double * (MAXN * MAXN)),
        ("K", ctypes.c_double * (2 * MAXM)), ("D", ctypes.c_double * (2 * MAXM)),
        ("k_e", ctypes.c_double), ("nx", ctypes.c_double), ("ny", ctypes.c_double),
        ("pox", ctypes.c_double), ("poy", ctypes.c_double),
        ("w_max", ctypes.c_double * 2),
    ]


class LawStruct(ctypes.Structure):
    """Mirror of ``law_t`` in _kernel.c: one composite controller (control.py)."""
    _fields_ = [
        ("arm", ModelStruct),
        ("scheme", ctypes.c_int), ("fast_control", ctypes.c_int),
        ("z_s_at_state", ctypes.c_int), ("slow_kinematics", ctypes.c_int),
        ("k_P", ctypes.c_double), ("k_D", ctypes.c_double), ("k_F", ctypes.c_double),
        ("k_I", ctypes.c_double), ("k_A", ctypes.c_double), ("k_V", ctypes.c_double),
        ("T_s", ctypes.c_double), ("epsilon", ctypes.c_double),
        ("pc", ctypes.c_double * 5), ("a_w", ctypes.c_double), ("a_v", ctypes.c_double),
        ("u_f_share", ctypes.c_double), ("tau_max", ctypes.c_double * 2),
        ("K1", ctypes.c_double * (4 * MAXM)), ("K2", ctypes.c_double * (4 * MAXM)),
        ("p_start", ctypes.c_double * 2), ("p_goal", ctypes.c_double * 2),
        ("t_move", ctypes.c_double), ("f_goal", ctypes.c_double * 2),
        ("t_force", ctypes.c_double), ("k_It", ctypes.c_double),
        ("P_t", ctypes.c_double * 4), ("bumpless", ctypes.c_int),
        ("bumpless_tol", ctypes.c_double),
    ]


_SLOW_KINEMATICS = {"exact": 0, "rigid": 1, "first_order": 2}


def pack_law(arm, prm, K1, K2, pc_map, a_w: float, a_v: float, P_t,
             bumpless_tol: float) -> LawStruct:
    """Fill a :class:`LawStruct` for the controller on ``arm`` (FlexibleArm) with
    ControllerParams ``prm``, fast gains K1, K2 (2, m), eqn 31's discretization
    ``pc_map`` ((a11, a12, b1), (0, a22, b2)), the washouts' low-pass gains, the
    projector P_t (2, 2) onto the plane of the integral along it (``prm.k_It``) and the
    distance [m] from p_start within which ``bumpless`` takes the first sample
    (control.BUMPLESS_TIP_TOLERANCE)."""
    L = LawStruct()
    L.arm = pack_model(arm)
    L.scheme, L.fast_control = int(prm.scheme), int(bool(prm.fast_control))
    L.z_s_at_state = int(bool(prm.z_s_at_state))
    L.slow_kinematics = _SLOW_KINEMATICS[prm.slow_kinematics]
    for name in ("k_P", "k_D", "k_F", "k_I", "k_A", "k_V", "T_s"):
        setattr(L, name, float(getattr(prm, name)))
    L.epsilon = float(arm.epsilon)
    (a11, a12, b1), (_, a22, b2) = pc_map
    L.pc[:] = [float(a11), float(a12), float(b1), float(a22), float(b2)]
    L.a_w, L.a_v, L.u_f_share = float(a_w), float(a_v), float(prm.u_f_share)
    L.tau_max[:] = [float(v) for v in prm.tau_max]
    K1 = np.ascontiguousarray(K1, dtype=float).ravel()
    K2 = np.ascontiguousarray(K2, dtype=float).ravel()
    L.K1[:K1.size] = K1.tolist()
    L.K2[:K2.size] = K2.tolist()
    tr = prm.trajectory
    L.p_start[:], L.p_goal[:] = list(tr.p_start), list(tr.p_goal)
    L.f_goal[:] = list(tr.f_goal)
    L.t_move, L.t_force = float(tr.t_move), float(tr.t_force)
    L.k_It, L.bumpless = float(prm.k_It), int(bool(prm.bumpless))
    L.bumpless_tol = float(bumpless_tol)
    L.P_t[:] = [float(v) for v in np.asarray(P_t, dtype=float).ravel()]
    return L


def pack_model(arm, contact=None, max_deflection: float = math.inf) -> ModelStruct:
    """Fill a :class:`ModelStruct` from a FlexibleArm and ContactParams (None: no
    contact, for the arm's terms alone); ``max_deflection``: the validity bound on each
    link's tip deflection as a fraction of its length (``flexarm_step``'s check)."""
    s = ModelStruct()
    m1, m2 = arm.params.n_modes
    s.m1, s.m2, s.n = m1, m2, arm.n_q
    for name in ("l1", "l2", "M2", "md1", "md2"):
        setattr(s, name, float(getattr(arm, name)))
    s.g0 = float(arm.params.g0)

    def put(field, arr):
        arr = np.ascontiguousarray(arr, dtype=float).ravel()
        getattr(s, field)[:arr.size] = arr.tolist()

    put("v1", arm.v1); put("v2", arm.v2); put("Z1", arm.Z1); put("Z2", arm.Z2)
    put("phi1e", arm.phi1e); put("dphi1e", arm.dphi1e); put("phi2e", arm.phi2e)
    put("a2", arm.a2); put("B0", arm.B0); put("K", arm.K); put("D", arm.D)
    if contact is not None:
        s.k_e = float(contact.k_e)
        s.nx, s.ny = (float(v) for v in contact.n)
        s.pox, s.poy = (float(v) for v in contact.p_o)
    s.w_max[:] = [max_deflection * float(arm.l1), max_deflection * float(arm.l2)]
    return s


def _source_hash() -> str:
    return hashlib.sha256(_SOURCE.read_bytes()).hexdigest()[:16]


def library_name() -> str:
    """File name of the kernel for this platform and source."""
    tag = f"{sys.platform}-{platform.machine()}".lower()
    ext = {"win32": ".dll", "darwin": ".dylib"}.get(sys.platform, ".so")
    return f"flexarm_kernel-{tag}-{_source_hash()}{ext}"


def compile_kernel(out_dir: Path) -> Path:
    """Compile _kernel.c into out_dir; returns the library path.

    Raises RuntimeError with the compiler's message when compilation fails.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / library_name()
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise RuntimeError(f"no C compiler '{cc}' on PATH")
    fd, tmp = tempfile.mkstemp(dir=out_dir, suffix=".tmp")
    os.close(fd)
    cmd = [cc, "-O2", "-std=c99", "-shared", "-fPIC", str(_SOURCE), "-o", tmp, "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        os.unlink(tmp)
        raise RuntimeError(f"{' '.join(cmd)} failed: {res.stderr.strip()}")
    os.replace(tmp, target)                       # atomic: safe with parallel workers
    return target


def _bind(path: Path):
    lib = ctypes.CDLL(str(path))
    vp = ctypes.c_void_p                 # arrays passed by address (ndarray.ctypes.data)
    mptr = ctypes.POINTER(ModelStruct)
    lib.flexarm_derivative.argtypes = [mptr, vp, vp, vp]
    lib.flexarm_derivative.restype = ctypes.c_int
    lib.flexarm_step.argtypes = [mptr, vp, vp, ctypes.c_double, ctypes.c_int, ctypes.c_int]
    lib.flexarm_step.restype = ctypes.c_int
    lib.flexarm_terms.argtypes = [mptr, vp]
    lib.flexarm_terms.restype = None
    lib.flexarm_observe.argtypes = [vp, vp, vp]
    lib.flexarm_observe.restype = None
    lib.flexarm_control_step.argtypes = [ctypes.POINTER(LawStruct), vp, vp, vp]
    lib.flexarm_control_step.restype = ctypes.c_int
    lib.flexarm_rigid_step.argtypes = [vp, vp, vp, ctypes.c_double, ctypes.c_int]
    lib.flexarm_rigid_step.restype = ctypes.c_int
    lib.flexarm_fast_variables.argtypes = [ctypes.POINTER(LawStruct), vp, vp, vp]
    lib.flexarm_fast_variables.restype = ctypes.c_int
    lib.flexarm_step_valid.argtypes = [vp, vp, vp, ctypes.c_double, ctypes.c_int]
    lib.flexarm_step_valid.restype = ctypes.c_int
    lib.flexarm_loop_jacobian.argtypes = [vp, vp, vp, ctypes.c_int, ctypes.c_int,
                                          ctypes.c_double, ctypes.c_double, ctypes.c_int,
                                          vp, vp, vp, vp]
    lib.flexarm_loop_jacobian.restype = ctypes.c_int
    lib.flexarm_closed_loop.argtypes = [vp, vp, vp, ctypes.c_int, ctypes.c_int,
                                        ctypes.c_double, ctypes.c_int, ctypes.c_int,
                                        ctypes.c_int, vp, vp, vp, vp, vp, vp, vp, vp]
    lib.flexarm_closed_loop.restype = ctypes.c_int
    return lib


@functools.lru_cache(maxsize=None)
def load_kernel():
    """The bound C library, or None when the numpy path must be used."""
    if os.environ.get("FLEXARM_KERNEL", "").lower() == "python":
        return None
    try:
        shipped = _HERE / "_lib" / library_name()       # reads the C source: may fail
        if shipped.exists():
            return _bind(shipped)
        cache = Path(os.environ.get("FLEXARM_CACHE", Path.home() / ".cache" / "flexarm"))
        cached = cache / library_name()
        if not cached.exists():
            compile_kernel(cache)
        return _bind(cached)
    except (OSError, RuntimeError, AttributeError) as exc:
        warnings.warn(f"flexarm: compiled kernel unavailable ({exc}); using the numpy "
                      "path, about 300x slower", RuntimeWarning, stacklevel=2)
        return None
