"""FMI 2.0 co-simulation slave: the discrete composite force/position controller of
Siciliano & Villani (2000), sampled at T_s.  A thin adapter over
flexarm.control.CompositeController; the FMI state machine and value access are in the
native layer (flexarm_fmi/fmi2native.c), the common lifecycle in flexarm_fmi.slave.Slave."""
import math
import os
import time
from pathlib import Path

import numpy as np

from flexarm import FlexibleArm
from flexarm.cases import scheme_defaults
from flexarm.control import ControllerState
from flexarm.design import (BEYOND_REACH, at_preset_point, instability_cause,
                            nominal_plant, task_check)
from flexarm.design.checks import MODEL_ITSELF, UNCERTAINTY_SET, checks_for
from flexarm.feasibility import path_demand, static_torque
from flexarm.gains import controller_for, off_preset_point, resolved
from flexarm_fmi import convert, tables
from flexarm_fmi.slave import DISCARD, WARNING, FmiError, Slave

#: Most samples one doStep may take (bounds the work of a call).
MAX_SAMPLES = 20_000


def design_cache(kind: str = "designs"):
    """The folder of the fast-gain design cache (flexarm.design.cache): designs/ in
    $FLEXARM_CACHE when set, else in ~/.cache/flexarm (``kind = "checks"``: checks/,
    the self-checks' cache, beside it); never inside the FMU; None (no cache) in a
    process without a home folder."""
    base = os.environ.get("FLEXARM_CACHE")
    if not base:
        try:
            base = str(Path.home() / ".cache" / "flexarm")
        except RuntimeError:
            return None
    return str(Path(base) / kind)

_IN = tuple(f"{n}[{i}]" for n, k in (("theta", 2), ("dtheta", 2), ("delta", 4),
                                     ("ddelta", 4), ("f", 2)) for i in range(1, k + 1))
_OUT_NAMES = ("tau", "u_s", "u_f", "p_d", "f_d", "p")
_OUT = tuple(f"{n}[{i}]" for n in _OUT_NAMES for i in (1, 2))


class CompositeController(Slave):
    TABLE = tables.CONTROLLER_TABLE
    DESCRIPTION = ("Discrete composite controller: static-torque compensation (eqn 7), "
                   "parallel force/position control (scheme 1, eqns 20-21, or scheme 2, "
                   "eqns 27-31) and fast control on z = K delta (eqn 19), sampled at T_s. "
                   "Siciliano & Villani, IEE Proc. CTA 147 (2000).")
    DEFAULT_EXPERIMENT = (0.0, 10.0, 0.005)

    def __init__(self, *args):
        super().__init__(*args)
        off = [self._info[self.vr[n], 2] for n in _IN + _OUT]
        i0, o0 = off[0], off[len(_IN)]
        assert off[:len(_IN)] == list(range(i0, i0 + len(_IN)))          # contiguous:
        assert off[len(_IN):] == list(range(o0, o0 + len(_OUT)))         # views, no copies
        x = self._u = self.real[i0:i0 + len(_IN)]
        self._meas = (x[0:2], x[2:4], x[4:8], x[8:12], x[12:14])
        y = self._y = self.real[o0:o0 + len(_OUT)]
        self._outs = tuple(y[2 * k:2 * k + 2] for k in range(len(_OUT_NAMES)))
        self.law = None
        self._cs = None           # the law's state, packed (ControlLaw.pack_state)
        self._made = {}           # (arm, controller params) -> what configure made

    @property
    def state(self) -> ControllerState:
        return self.law.unpack_state(self._cs)

    @state.setter
    def state(self, value: ControllerState) -> None:
        self._cs[:] = self.law.pack_state(value)

    def _use_buffers(self, state: ControllerState) -> None:
        """A fresh state buffer holding ``state``, and the compiled law on it as doStep's
        native fast path (no Python per sample; :meth:`step` is the Python path)."""
        self._cs = self.law.pack_state(state)
        self.set_native_sampler(self.law.native_law(), self._cs, self._u, self._y,
                                self.law.params.T_s, MAX_SAMPLES, keep=self.law)

    def resolve_defaults(self):
        """Slow gains (and tau_v, u_f_share) the host left alone take the preset of the
        chosen scheme (so ``scheme = 2`` alone gives scheme 2's gains, for which its fast
        gains are designed); the values used are published in the parameters."""
        for name, value in scheme_defaults(int(self["scheme"])).items():
            if not self.was_set(name):
                self[name] = value

    def configure(self, values):
        key = (convert.arm_params(values), convert.controller_params(values))
        made = self._made.pop(key, None) or self._make(*key)
        self._made[key] = made            # the latest last; a few kept (fmi2Reset keeps
        while len(self._made) > 4:        # them: a sweep's next run with the same
            self._made.pop(next(iter(self._made)))   # controller designs nothing again)
        self.law, why, where, (rho, rho_s, kes), (rho_r, task), warnings = made
        prm = self.law.params
        for w in warnings:           # values that may not work (flexarm.feasibility)
            self.log(w, WARNING)
        if int(values["fast_gains"]) != 0:      # publish the gains in use
            for name, K in (("K1", self.law.K1), ("K2", self.law.K2)):
                for i in (1, 2):
                    for j in (1, 2, 3, 4):
                        self[f"{name}[{i},{j}]"] = float(K[i - 1, j - 1])
        if why is not None:          # no controller can hold it: say so before the run
            self.log(f"{where}, {why}; the plant stops with fmi2Discard when it gets there",
                     WARNING)
        self["rho_slow"] = float(rho_s.max())
        if rho_s.max() > 1.0:        # Tikhonov's premise: the slow law alone must be stable
            bad = ", ".join(f"k_e = {k:g} N/m ({r:.4f})" for k, r in zip(kes, rho_s) if r > 1)
            self.log(f"the slow law alone (eqn 13 with the slow gains on the equivalent rigid "
                     f"arm) is unstable at the goal on the planes {bad}: the composite "
                     f"design's premise fails there, and u_f has to stabilize the slow loop "
                     f"(it will not die out); the presets' slow gains hold k_e = 20-500 "
                     f"(docs/controller.md, \"The slow system alone\")", WARNING)
        self["rho_robust"] = rho_r        # published, not warned about: a margin against
                                          # plants other than the model, not a fault of the
                                          # loop it runs (docs/robustness.md, "A wrong model")
        self["robust_task"] = task is None
        if task is not None and why is None and rho.max() <= 1.0:   # else said below/above
            if task.plant == MODEL_ITSELF:
                self.log(f"the task, run at initialization on this controller's own model, "
                         f"is lost: {task.why} (stable at the goal, "
                         f"rho_goal {rho.max():.4f}: the motion loses it)", WARNING)
            else:
                self.log(f"the task, run at initialization on the plants of rho_robust "
                         f"({'; '.join(UNCERTAINTY_SET)} of this controller's model), is "
                         f"lost on one: {task} (rho_robust, at the path's start and goal, "
                         f"is {rho_r:.4f}{': the motion loses it' if rho_r < 1 else ''}); "
                         f"this controller does not hold the model error it declares "
                         f"(docs/robustness.md, \"A wrong model\")", WARNING)
        self["rho_goal"] = float(rho.max())
        if rho.max() > 1.0:
            self.log(f"the sampled closed loop is unstable at the goal equilibrium: spectral "
                     f"radius {rho.max():.4f} (torque at once {rho[0]:.4f}, 1 ms late "
                     f"{rho[1]:.4f}, one sample late {rho[2]:.4f}); cause: "
                     f"{instability_cause(prm)}", WARNING)

    def _make(self, arm_params, prm):
        """(law, task check, where, self-checks, robust radius, warnings) for these
        parameters: the gains (the quick design for fast_gains = 4, and for 5, the
        default, off the presets' design point; from the design cache when it has them)
        and the checks, the costly part of configure; values that cannot work
        (flexarm.feasibility) refused first.  A design logs each stage (status OK:
        category logAll)."""
        arm = FlexibleArm(arm_params)
        convert.check_reach(arm, prm.trajectory)
        errors, warnings = ([], []) if at_preset_point(arm_params, prm) else (
            sum(m, []) for m in zip(static_torque(arm, prm), path_demand(arm, prm)))
        if errors:                   # (the presets pass: tests/test_names.py)
            raise ValueError("; ".join(errors))
        plane = nominal_plant(arm, prm)
        why = task_check(arm, prm)
        where = (f"on the plane this controller assumes (k_e_nominal = {plane.contact.k_e:g} "
                 "N/m)" if plane.contact.k_e else "in free space")
        if why is not None and why.endswith(BEYOND_REACH):   # nothing to design or check
            raise ValueError(f"{where}, {why}: no controller can hold this task (a smaller "
                             "f_goal, a stiffer k_e_nominal or a path further inside)")
        t0 = time.perf_counter()

        def progress(message):
            self.log(f"[{time.perf_counter() - t0:5.1f} s] designing K1, K2: {message}")

        if prm.fast_gains == "auto" and resolved(arm, prm).fast_gains == "quick":
            off = off_preset_point(arm_params, prm)
            self.log("fast_gains = 5: the preset K1, K2 are designed for another point "
                     f"(here {', '.join(off)} differ from it): designing K1, K2 for these "
                     "parameters")
        law = controller_for(arm, prm, cache_dir=design_cache(), progress=progress)
        checks, rho_r, task = checks_for(law, cache_dir=design_cache("checks"))
        return law, why, where, checks, (rho_r, task), warnings

    def _inputs(self):
        """theta, dtheta, delta, ddelta, f as copies (the host may set new inputs)."""
        return tuple(m.copy() for m in self._meas)

    def _publish(self, out):
        for view, value in zip(self._outs, out):     # ControlOutput is in _OUT_NAMES order
            view[:] = value

    def initialize(self):
        T_s = self.law.params.T_s
        k0 = int(math.ceil(self.start_time / T_s - 1e-9))
        self._use_buffers(self.law.initial_state()._replace(k=k0))
        # the first sample's outputs for the present inputs (the state does not advance)
        try:
            self._publish(self.law.step(self.state, *self._inputs())[0])
        except (np.linalg.LinAlgError, FloatingPointError, ValueError):
            pass                      # e.g. inputs not yet set: a singular configuration

    def publish(self):
        self.flags[0] = 0             # outputs are held from the last sample

    def step(self, t, h):
        """Sample at every t_k = k T_s in [t, t + h); hold the last sample's outputs (the
        Python path of doStep: the native sampler does the same without Python)."""
        T_s = self.law.params.T_s
        tol = min(1e-9 * max(T_s, abs(t)), 1e-3 * T_s)   # as core_sample_tol (C)
        k = max(self.state.k, int(math.ceil((t - tol) / T_s)))
        k_end = int(math.ceil((t + h - tol) / T_s))
        if k_end - k > MAX_SAMPLES:
            raise FmiError(f"a step of {h!r} s holds {k_end - k} samples of T_s = {T_s!r} "
                           f"s, more than {MAX_SAMPLES} per doStep; use a smaller "
                           "communication step")
        if k_end > 2 ** 52:
            raise FmiError(f"t + h = {t + h!r} s is {float(k_end):.4g} samples of T_s = "
                           f"{T_s!r} s: beyond 2^52 samples the sample count is not exact")
        state = self.state._replace(k=k)
        meas = self._inputs()
        while state.k < k_end:
            try:
                out, state = self.law.step(state, *meas)
            except (np.linalg.LinAlgError, FloatingPointError, ValueError) as exc:
                self.log(f"the control law failed at t = {state.k * T_s:.9g} s: {exc} (a "
                         "singular Jacobian means the arm is at a kinematic singularity)",
                         DISCARD)
                return DISCARD
            if not np.all(np.isfinite(out.tau)):
                self.log(f"the control law gave tau = {out.tau.tolist()} at t = "
                         f"{(state.k - 1) * T_s:.9g} s", DISCARD)
                return DISCARD
            self._publish(out)
        self.state = state
        return None

    def internal_state(self):
        s = self.state
        return np.concatenate([[s.k], s.xi, s.p_c, s.dp_c, s.w, s.v, s.eta,
                               [float(bool(s.first)), self.start_time]])

    def restore_internal(self, arr):
        m = self.law.arm.n_delta
        n = 11 + 2 * m
        if arr.shape != (n,) or arr[0] != int(arr[0]):
            raise FmiError(f"the state is not a controller state ({n} values, integer k)")
        self._use_buffers(self.law.unpack_state(arr[:n - 1]))
        self.start_time = float(arr[n - 1])

