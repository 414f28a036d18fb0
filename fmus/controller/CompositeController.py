"""FMI 2.0 co-simulation slave: the discrete composite force/position controller of
Siciliano & Villani (2000), sampled at T_s.  A thin adapter over
flexarm.control.CompositeController (bundled in resources/)."""
import copy

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

import flexarm
from flexarm import FlexibleArm, interface
from flexarm.control import CompositeController as ControlLaw, ControllerState
from flexarm.fmi_support import get_reals, parameters_of, register

_INPUTS = ("theta", 2), ("dtheta", 2), ("delta", 4), ("ddelta", 4), ("f", 2)
_OUTPUTS = ("tau", "u_s", "u_f", "p_d", "f_d", "p")


class CompositeController(Fmi2Slave):
    author = "flexarm developers"
    description = ("Discrete composite controller: static-torque compensation (eqn 7), "
                   "parallel force/position control (scheme 1, eqns 20-21, or scheme 2, "
                   "eqns 27-31) and fast control on z = K delta (eqn 19), sampled at T_s. "
                   "Siciliano & Villani, IEE Proc. CTA 147 (2000).")
    version = flexarm.__version__
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.005)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.values = {}
        self._names, self._reals = register(self, interface.CONTROLLER_TABLE, self.values)
        self.law = None
        self._built_from = None
        self._error = None
        self._start_time = 0.0
        self._configure()

    def _build(self):
        params = parameters_of(interface.CONTROLLER_TABLE, self.values)
        if params == self._built_from:
            return
        msgs = interface.invalid_parameters(interface.CONTROLLER_TABLE, self.values)
        if msgs:
            raise ValueError("; ".join(msgs))
        self.law = ControlLaw(FlexibleArm(interface.arm_params(self.values)),
                              interface.controller_params(self.values))
        self._built_from = params
        self._error = None

    def _configure(self):
        self._build()
        T_s = self.law.params.T_s
        k0 = int(np.ceil(self._start_time / T_s - 1e-9))
        self.state = self.law.initial_state()._replace(k=k0)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = float(start_time)

    def exit_initialization_mode(self):
        # No exception may leave an FMI call (pythonfmu: fmi2Fatal, then a crash on
        # freeInstance).  A bad parameter is logged; doStep then refuses.
        try:
            self._configure()
        except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
            self._error = f"invalid parameters: {exc}"
            self.log(self._error, Fmi2Status.error)
            return
        # preview of the first sample (pure function, the state does not advance)
        meas = self._inputs()
        if meas is not None:
            try:
                self._publish(self.law.step(self.state, *meas)[0])
            except (np.linalg.LinAlgError, FloatingPointError, ValueError):
                pass                  # e.g. inputs still at a singular configuration

    def _inputs(self):
        v = self.values
        arrs = [np.array([v[f"{name}[{i}]"] for i in range(1, n + 1)]) for name, n in _INPUTS]
        for (name, _), a in zip(_INPUTS, arrs):
            if not np.all(np.isfinite(a)):
                self.log(f"input {name} = {a.tolist()} is not finite; valid range "
                         "(-inf, inf)", Fmi2Status.error)
                return None
        return arrs

    def _publish(self, out):
        v = self.values
        for name in _OUTPUTS:
            for i, val in enumerate(getattr(out, name), 1):
                v[f"{name}[{i}]"] = float(val)

    def do_step(self, current_time, step_size):
        """Sample at every t_k = k T_s in [t, t + h); hold the last sample's outputs."""
        if self._error:
            self.log(f"cannot step: {self._error}", Fmi2Status.error)
            return False
        T_s = self.law.params.T_s
        tol = 1e-9 * T_s
        while self.state.k * T_s < current_time - tol:       # the master started later
            self.state = self.state._replace(k=self.state.k + 1)
        while self.state.k * T_s < current_time + step_size - tol:
            meas = self._inputs()
            if meas is None:
                return False
            try:
                out, self.state = self.law.step(self.state, *meas)
            except (np.linalg.LinAlgError, FloatingPointError, ValueError) as exc:
                self.log(f"control law failed at t = {self.state.k * T_s} s: {exc!r} "
                         "(a singular Jacobian means the arm is at a kinematic "
                         "singularity)", Fmi2Status.error)
                return False
            if not np.all(np.isfinite(out.tau)):
                self.log(f"control law gave tau = {out.tau.tolist()} at t = "
                         f"{(self.state.k - 1) * T_s} s", Fmi2Status.error)
                return False
            self._publish(out)
        return True

    def get_real(self, vrs):
        if self._reals.issuperset(vrs):                  # fast path: plain lookups
            return get_reals(self.values, self._names, vrs)
        return super().get_real(vrs)                     # raises for a non-Real

    def _get_fmu_state(self):
        s = self.state
        return {"values": copy.deepcopy(self.values), "start": self._start_time,
                "state": [s.k, s.xi.tolist(), s.p_c.tolist(), s.dp_c.tolist()]}

    def _set_fmu_state(self, state):
        self.values.clear()
        self.values.update(copy.deepcopy(state["values"]))
        self._start_time = state["start"]
        self._build()
        k, xi, p_c, dp_c = state["state"]
        self.state = ControllerState(int(k), np.array(xi), np.array(p_c), np.array(dp_c))
