"""FMI 2.0 co-simulation slave: the flexible two-link arm in contact with a compliant
plane (Siciliano & Villani 2000, eqns 1-6, 23).  A thin adapter over flexarm.Plant; the
FMI state machine and value access are in the native layer (flexarm_fmi/fmi2native.c),
the common lifecycle in flexarm_fmi.slave.Slave."""
import math

import numpy as np

from flexarm import FlexibleArm, Plant
from flexarm.feasibility import contact_step
from flexarm.plant import substeps
from flexarm_fmi import convert, tables
from flexarm_fmi.slave import DISCARD, WARNING, FmiError, Slave

#: Most RK4 substeps one doStep may take (bounds the work of a call).
MAX_SUBSTEPS = 100_000
#: RK4's stability limit on the imaginary axis is 2.83; h_int omega_max stays below this.
RK4_LIMIT = 2.5

_OUT = tuple(f"{n}[{i}]" for n, k in (("theta", 2), ("delta", 4), ("dtheta", 2),
                                      ("ddelta", 4), ("p", 2), ("dp", 2), ("f", 2))
             for i in range(1, k + 1)) + ("energy",)
_CALC = tuple(f"{n}[{i}]" for n, k in (("k", 4), ("m", 2), ("d", 2), ("f_n", 4))
              for i in range(1, k + 1)) + ("epsilon",)


class FlexArmPlant(Slave):
    TABLE = tables.PLANT_TABLE
    DESCRIPTION = ("Planar two-link flexible arm (clamped-mass assumed modes, 2 per link), "
                   "hubs, payload, gravity, unilateral compliant contact; RK4 at h_int. "
                   "Siciliano & Villani, IEE Proc. CTA 147 (2000).")
    DEFAULT_EXPERIMENT = (0.0, 10.0, 0.001)

    def __init__(self, *args):
        super().__init__(*args)
        off = {v.name: self._info[self.vr[v.name], 2] for v in self.TABLE}
        self._out = np.array([off[n] for n in _OUT], dtype=np.intp)
        self._calc = np.array([off[n] for n in _CALC], dtype=np.intp)
        self._out_x = convert.output_indices(2)     # which entries of x are outputs
        # p, dp, f, energy: one block, where the kernel's observe writes after a native step
        assert self._out[12:].tolist() == list(range(self._out[12], self._out[12] + 7))
        # the inputs [tau, f_ext] (eqn 5: torques, external tip force), where the host sets
        # them: gathered for each step (the native stepper gathers them itself)
        self._u_at = np.array([off[n] for n in ("tau[1]", "tau[2]", "f_ext[1]", "f_ext[2]")],
                              dtype=np.intp)
        self.plant = None
        self.x = None
        self._start = None         # (what x(0) depends on, x(0)) of the last initialization

    def configure(self, values):
        ap = convert.arm_params(values)
        # the arm of the last build when only other parameters changed (a sweep over the
        # plane): FlexibleArm is immutable and its modes cost most of a configuration
        arm = self.plant.arm if self.plant is not None and self.plant.arm.params == ap \
            else FlexibleArm(ap)
        if not (np.all(np.isfinite(arm.K)) and np.all(arm.K > 0)
                and math.isfinite(arm.epsilon)):
            raise ValueError(f"the link parameters give no valid modes (K = "
                             f"{arm.K.tolist()}); check l, rho, EI")
        omega = max(float(mo.omega.max()) for mo in arm.modes)
        h_int = values["h_int"]
        if h_int * omega > RK4_LIMIT:
            raise ValueError(f"h_int = {h_int!r} s is too large for the fastest mode "
                             f"({omega / (2 * math.pi):.4g} Hz): RK4 needs h_int <= "
                             f"{RK4_LIMIT / omega:.3g} s")
        self.plant = Plant(arm, convert.contact_params(values))
        self._h_int = h_int
        if values["zeta_unmodelled"] and values["modes_per_link"] <= 2:
            self.log(f"zeta_unmodelled = {values['zeta_unmodelled']!r} has no effect: it "
                     "damps the modes beyond the second, and modes_per_link = "
                     f"{values['modes_per_link']}", WARNING)
        m = arm.params.link1.n_modes
        self._out_x = convert.output_indices(m)
        first2 = [0, 1, m, m + 1]                     # the first two modes of each link
        freq = np.concatenate([mo.freq_hz for mo in arm.modes])[first2]
        self.real[self._calc] = np.concatenate(
            [arm.K[first2], [lk.mass for lk in arm.params.links],
             [lk.d for lk in arm.params.links], freq, [arm.epsilon]])

    def initialize(self):
        self.x = self._initial_state()
        self._use_buffer()
        why = self.plant.invalid_state(self.x)
        if why:
            raise FmiError(f"the initial state is outside the model's validity: {why}")
        errors, warnings = contact_step(self.plant.arm, self.plant.contact, self._h_int,
                                        [self.x[:self.plant.arm.n_q]])
        if errors:
            raise FmiError(errors[0])
        for w in warnings:
            self.log(w, WARNING)
        self.publish()

    def _initial_state(self) -> np.ndarray:
        """x(0) (:func:`convert.plant_initial_state`); the last initialization's again, bit
        for bit, when the arm and the start values are the same. A sweep over the plane
        or the controller then re-initializes without solving the static equilibrium
        again: the plant's initialization took 1.1 ms instead of 2.4 ms
        (``benchmarks/sweep_speed.py --phases``)."""
        values = self.values()
        key = (self.plant.arm.params,) + tuple(values[n]
                                               for n in convert.INITIAL_STATE_VALUES)
        if self._start is None or self._start[0] != key:
            self._start = (key, np.ascontiguousarray(
                convert.plant_initial_state(self.plant, values), dtype=float))
        return self._start[1].copy()

    def publish(self):
        p, dp, f, energy = self.plant.observe(self.x)
        self.real[self._out] = np.concatenate([self.x[self._out_x], p, dp, f, [energy]])
        self.flags[0] = 0

    def step(self, t, h):
        """The Python path of doStep (the native stepper takes the step when it can):
        the same substeps and stepper; on failure x is unchanged: the last valid state."""
        n = substeps(h, self._h_int)
        if n > MAX_SUBSTEPS:
            raise FmiError(f"a step of {h!r} s needs {n} RK4 substeps of h_int = "
                           f"{self._h_int!r} s, more than {MAX_SUBSTEPS} per doStep; "
                           "use a smaller communication step")
        u = self.real[self._u_at]
        tau, f_ext = u[:2], u[2:]
        err = self.plant.step(self.x, tau, h / n, n, f_ext=f_ext)
        self.flags[0] = 1                     # outputs are computed when a host reads them
        if err:
            ext = f", f_ext = {f_ext.tolist()} N" if f_ext.any() else ""
            self.log(f"the simulation diverged in the step from t = {t:.9g} s "
                     f"(tau = {tau.tolist()} N.m{ext}): "
                     f"{self.plant.why(err, self.x, tau, h / n, n, f_ext)}", DISCARD)
            return DISCARD
        return None

    def internal_state(self):
        return self.x

    def restore_internal(self, arr):
        if arr.shape != (self.plant.n_x,):
            raise FmiError(f"the state has {arr.size} values, the plant needs "
                           f"{self.plant.n_x}")
        self.x = arr.copy()
        self._use_buffer()

    def _use_buffer(self):
        """The kernel's stepper on self.x as doStep's native fast path, with the outputs
        computed by the kernel after each step (no Python on the fast path; :meth:`step`
        and :meth:`publish` are the Python path)."""
        self.set_native_stepper(self.plant.native_stepper(), self.x, self._u_at,
                                self._h_int, MAX_SUBSTEPS, keep=self.plant,
                                observe=self.plant.native_observer(),
                                x_outputs=np.c_[self._out[:12], self._out_x],
                                obs_offset=int(self._out[12]))

