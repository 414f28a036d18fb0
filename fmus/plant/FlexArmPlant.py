"""FMI 2.0 co-simulation slave: the flexible two-link arm in contact with a compliant
plane (Siciliano & Villani 2000, eqns 1-6, 23).  A thin adapter over flexarm.Plant: the
physics, the variable table and the parameter conversion live in the flexarm package
bundled in resources/."""
import copy
import math

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

import flexarm
from flexarm import FlexibleArm, Plant, interface
from flexarm.fmi_support import get_reals, parameters_of, register


class FlexArmPlant(Fmi2Slave):
    author = "flexarm developers"
    description = ("Planar two-link flexible arm (clamped-mass assumed modes, 2 per link), "
                   "hubs, payload, gravity, unilateral compliant contact; RK4 at h_int. "
                   "Siciliano & Villani, IEE Proc. CTA 147 (2000).")
    version = flexarm.__version__
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.values = {}
        self._names, self._reals = register(self, interface.PLANT_TABLE, self.values)
        self.plant = None
        self._built_from = None
        self._error = None
        self._configure()

    # ---------------------------------------------------------------- lifecycle
    def _build(self):
        """(Re)build the model from the parameters; raises ValueError naming the bad one."""
        params = parameters_of(interface.PLANT_TABLE, self.values)
        if params == self._built_from:
            return
        msgs = interface.invalid_parameters(interface.PLANT_TABLE, self.values)
        if msgs:
            raise ValueError("; ".join(msgs))
        self.plant = Plant(FlexibleArm(interface.arm_params(self.values)),
                           interface.contact_params(self.values))
        self._built_from = params
        self._error = None
        arm, v = self.plant.arm, self.values
        for name, arr in (("k", arm.K), ("m", [lk.mass for lk in arm.params.links]),
                          ("d", [lk.d for lk in arm.params.links]),
                          ("f_n", np.concatenate([mo.freq_hz for mo in arm.modes]))):
            for i, val in enumerate(arr, 1):
                v[f"{name}[{i}]"] = float(val)
        v["epsilon"] = float(arm.epsilon)

    def _configure(self):
        self._build()
        self.x = interface.plant_initial_state(self.plant, self.values)
        self._publish()

    def exit_initialization_mode(self):
        # No exception may leave an FMI call: pythonfmu turns it into fmi2Fatal and then
        # crashes on freeInstance.  A bad parameter is logged; doStep then refuses.
        try:
            self._configure()
        except (ValueError, RuntimeError) as exc:
            self._error = f"invalid parameters: {exc}"
            self.log(self._error, Fmi2Status.error)

    def do_step(self, current_time, step_size):
        if self._error:
            self.log(f"cannot step: {self._error}", Fmi2Status.error)
            return False
        v = self.values
        t1, t2 = v["tau[1]"], v["tau[2]"]
        if not (math.isfinite(t1) and math.isfinite(t2)):
            self.log(f"input tau = {[t1, t2]} is not finite; valid range (-inf, inf) "
                     f"N.m, at t = {current_time}", Fmi2Status.error)
            return False
        tau = np.array([t1, t2])
        n = max(1, math.ceil(step_size / v["h_int"] - 1e-9))
        try:
            self.x = self.plant.advance(self.x, tau, step_size / n, n)
        except (FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
            self.log(f"{exc} in the step from t = {current_time} s (tau = {tau.tolist()}); "
                     "the simulation diverged", Fmi2Status.error)
            return False
        self._stale = True            # outputs are computed when a host reads them
        return True

    _OUT = tuple(f"{n}[{i}]" for n, k in (("theta", 2), ("delta", 4), ("dtheta", 2),
                                          ("ddelta", 4), ("p", 2), ("dp", 2), ("f", 2))
                 for i in range(1, k + 1)) + ("energy",)

    def _publish(self):
        """Copy the state and what follows from it into the output variables."""
        p, dp, f, energy = self.plant.observe(self.x)
        vec = np.concatenate([self.x, p, dp, f, [energy]])
        self.values.update(zip(self._OUT, vec.tolist()))
        self._stale = False

    # ---------------------------------------------------------------- FMU state
    def get_real(self, vrs):
        if self._stale:
            self._publish()
        if self._reals.issuperset(vrs):                  # fast path: plain lookups
            return get_reals(self.values, self._names, vrs)
        return super().get_real(vrs)                     # raises for a non-Real

    def _get_fmu_state(self):
        if self._stale:
            self._publish()
        return {"values": copy.deepcopy(self.values), "x": self.x.tolist()}

    def _set_fmu_state(self, state):
        self.values.clear()
        self.values.update(copy.deepcopy(state["values"]))
        self._build()
        self.x = np.array(state["x"], dtype=float)
        self._stale = False
