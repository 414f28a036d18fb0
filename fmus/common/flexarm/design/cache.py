"""A cache of quick designs, and of the self-checks, on disk, by the content of what
they are designed or computed for.

An entry is the result of :func:`flexarm.design.quick_design` (K1, K2 and the radius at
each design point) for one arm model, one set of controller parameters and the
design's own settings (:class:`flexarm.design.QuickSettings`, :data:`DESIGN_VERSION`):
its name is a digest of all of them (:func:`design_key`), so a second run, or a sweep's
next point with the same controller, designs nothing.  Safe under concurrent workers:
an entry is written to a temporary file in the same folder and renamed over its name
(``os.replace``, atomic), so a reader sees a whole entry or none; two workers that
design the same entry both write the same content.  An entry that cannot be read (cut
short, edited, of another shape) is ignored, designed again and overwritten.  The
folder is an argument: this module knows nothing of where a host keeps it.

The self-checks of a controller (:func:`flexarm.design.checks.checks_for`: rho_goal,
rho_slow, rho_robust, robust_task, seconds off a preset point) are kept the same way under
:func:`checks_key`, the digest of the arm model, every controller parameter, the gains
in use and the plant step of the linearization, at :data:`CHECKS_VERSION`.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import asdict, replace
from pathlib import Path
from typing import Optional, Tuple

import numpy as np

from ..control import ControllerParams
from ..params import ArmParams

__all__ = ["DESIGN_VERSION", "CHECKS_VERSION", "design_key", "checks_key", "load", "store",
           "load_checks", "store_checks"]

#: version of the quick design's method, part of every key: raise it when the design
#: (points, linearization, optimizer, warm start) changes its results, so old entries
#: are not used (3: the presets designed over the model error, issue 21, warm-start it)
DESIGN_VERSION = 3

#: version of the self-checks' method (flexarm.design.checks), part of every checks key:
#: raise it when a check (its points, linearization, uncertainty set) changes its results
CHECKS_VERSION = 2


def design_key(arm_params: ArmParams, prm: ControllerParams, settings) -> str:
    """Hex digest (64 characters) naming the design for ``arm_params``, ``prm`` and the
    design's ``settings`` (a NamedTuple) at :data:`DESIGN_VERSION`.  ``prm``'s
    fast_gains, K1, K2 are not part of it (they say whether to design, not what)."""
    # what says whether to design, or does not enter the design, is not part of the key
    # (the LQ weights, the washouts' first sample); the design's own data (K_E_SET, the
    # warm start, the gain margin) is covered by DESIGN_VERSION: raise it when they change
    prm = replace(prm, fast_gains="quick", K1=None, K2=None, fast_control=True,
                  bumpless=False, q_z=1.0, q_dz=1.0, r=1.0)
    content = {"version": DESIGN_VERSION, "arm": asdict(arm_params), "controller": asdict(prm),
               "settings": settings._asdict()}
    text = json.dumps(content, sort_keys=True, default=repr)   # floats as repr: exact
    return hashlib.sha256(text.encode()).hexdigest()


def checks_key(arm_params: ArmParams, prm: ControllerParams, K1, K2, h_int: float) -> str:
    """Hex digest naming the self-checks of the controller with ``arm_params``, ``prm``
    (all of it) and the gains in use K1, K2 (2, m), linearized with plant steps of
    ``h_int`` [s], at :data:`CHECKS_VERSION`."""
    content = {"version": CHECKS_VERSION, "what": "checks", "arm": asdict(arm_params),
               "controller": asdict(prm), "K1": np.asarray(K1, float).tolist(),
               "K2": np.asarray(K2, float).tolist(), "h_int": float(h_int)}
    text = json.dumps(content, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def _path(directory, key: str) -> Path:
    return Path(directory) / f"{key}.json"


def load(directory, key: str, m: int) -> Optional[Tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(K1 (2, m), K2 (2, m), rho (n,)) of the entry ``key`` in ``directory``, or None
    when there is none or it cannot be read as one (then it is designed again)."""
    try:
        data = json.loads(_path(directory, key).read_text())
        K1, K2 = (np.array(data[k], dtype=float) for k in ("K1", "K2"))
        rho = np.array(data["rho"], dtype=float)
        ok = (data["key"] == key and K1.shape == K2.shape == (2, m) and rho.ndim == 1
              and rho.size > 0 and np.all(np.isfinite(K1)) and np.all(np.isfinite(K2))
              and np.all(np.isfinite(rho)))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return (K1, K2, rho) if ok else None


def load_checks(directory, key: str) -> Optional[dict]:
    """{'rho_goal': (3,), 'rho_slow': (n,), 'k_e': (n,) [N/m], 'rho_robust': float,
    'robust_task': (plant, why) strings or None} of the checks entry ``key`` in
    ``directory``, or None when there is none or it cannot be read as one (the checks
    are then computed again)."""
    try:
        data = json.loads(_path(directory, key).read_text())
        out = {k: np.array(data[k], dtype=float) for k in ("rho_goal", "rho_slow", "k_e")}
        out["rho_robust"] = float(data["rho_robust"])
        task = data["robust_task"]
        ok = (data["key"] == key and out["rho_goal"].shape == (3,)
              and out["rho_slow"].ndim == 1 and out["rho_slow"].shape == out["k_e"].shape
              and all(np.all(np.isfinite(v)) for v in out.values())
              and (task is None or (isinstance(task, list) and len(task) == 2
                                    and all(isinstance(s, str) for s in task))))
        out["robust_task"] = None if task is None else tuple(task)
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return out if ok else None


def store_checks(directory, key: str, rho_goal, rho_slow, k_e, rho_robust,
                 robust_task: Optional[Tuple[str, str]] = None) -> bool:
    """Write the checks entry ``key`` into ``directory`` as :func:`store` does
    (``robust_task``: the lost run's plant and why, or None)."""
    return _write(directory, key, {"key": key, "rho_goal": np.asarray(rho_goal, float).tolist(),
                                   "rho_slow": np.asarray(rho_slow, float).tolist(),
                                   "k_e": np.asarray(k_e, float).tolist(),
                                   "rho_robust": float(rho_robust),
                                   "robust_task": None if robust_task is None
                                   else list(robust_task)})


def store(directory, key: str, K1, K2, rho) -> bool:
    """Write the entry ``key`` (gains (2, m), radius per design point (n,)) into
    ``directory`` (made if need be), atomically.  False when it cannot be written (a
    read-only folder, a full disk): the design is then used without being kept."""
    return _write(directory, key, {"key": key, "K1": np.asarray(K1, float).tolist(),
                                   "K2": np.asarray(K2, float).tolist(),
                                   "rho": np.asarray(rho, float).tolist()})


def _write(directory, key: str, data: dict) -> bool:
    """``data`` as the JSON entry ``key`` of ``directory``, through a temporary file
    renamed over it; False when it cannot be written."""
    text = json.dumps(data)
    tmp = None
    try:
        Path(directory).mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{key[:16]}.", suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, _path(directory, key))
        return True
    except BaseException as exc:         # also Ctrl-C: no temporary file stays behind
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        if isinstance(exc, OSError):
            return False
        raise
