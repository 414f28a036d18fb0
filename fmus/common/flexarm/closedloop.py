"""In-process sampled closed loop: controller at T_s, plant RK4 at h_int, and its
linearization as a one-sample map (the stability judge of the controller design).

The loop, at each sample t_k = k T_s: the controller reads the plant state (theta,
dtheta, delta, ddelta) and the contact force f, its torques are held while the plant
integrates :func:`sample_steps` (T_s, h_int) RK4 steps.  This is the reference that the
FMU co-simulation must reproduce.
"""
from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from .control import CompositeController, ControlOutput, ControllerState
from .plant import Plant, substeps
from .statics import static_equilibrium

__all__ = ["ClosedLoopResult", "simulate_closed_loop", "initial_plant_state",
           "SampledLoop", "contact_equilibrium", "sample_advance", "equilibrium_eqn25",
           "SteadyState", "steady_state", "settled", "SETTLE_WINDOW", "SETTLE_FORCE",
           "SETTLE_POSITION", "measured_modes", "above", "sample_steps", "central_jacobian",
           "newton_fixed_point", "TipForce", "tip_force_schedule", "Recovery", "recovery"]

#: The settling criterion, "settled" (:func:`settled`; the orchestrator's summary and
#: sweep, the envelope and the tests): over the last SETTLE_WINDOW [s] of a run, every
#: component of f - f_inf below SETTLE_FORCE times |f_inf| and every tip coordinate
#: within SETTLE_POSITION [m] of p_inf (eqns 25-26).
SETTLE_WINDOW = 1.0
SETTLE_FORCE = 0.01
SETTLE_POSITION = 1e-3


def equilibrium_eqn25(contact, p_d, f_d):
    """(p_inf, f_inf), each (2,), of eqns 25-26 for the plane ``contact``
    (:class:`ContactParams`) and the final set points p_d [m], f_d [N]:
    p_inf = (I - n n^T) p_d + n n^T (f_d / k_e + p_o), f_inf = k_e n n^T (p_inf - p_o).
    None when k_e = 0 (no plane: no equilibrium with a force along n)."""
    if contact.k_e <= 0.0:
        return None
    n = np.asarray(contact.n, dtype=float)
    p_o = np.asarray(contact.p_o, dtype=float)
    N = np.outer(n, n)
    p_inf = (np.eye(2) - N) @ np.asarray(p_d, float) + N @ (np.asarray(f_d, float)
                                                            / contact.k_e + p_o)
    return p_inf, contact.k_e * N @ (p_inf - p_o)


def settled(force_error: float, position_error: float, f_inf) -> bool:
    """The settling criterion: the largest component of |f - f_inf| [N] over the last
    SETTLE_WINDOW of a run below SETTLE_FORCE |f_inf| (f_inf (2,) [N], eqn 26), and
    that of |p - p_inf| [m] below SETTLE_POSITION."""
    return bool(force_error < SETTLE_FORCE * float(np.linalg.norm(f_inf))
                and position_error < SETTLE_POSITION)


@dataclass(frozen=True)
class TipForce:
    """A disturbance: an external force on the tip, f (2,) [N] in the base frame (the
    plant's input f_ext, entering eqn 5 as +J^T f_ext like the contact force), applied
    from t [s] on for dt [s] (a pulse) or for good (dt = inf: a step).  It acts on whole
    plant steps: t and dt must be multiples of the plant step (:meth:`steps`)."""
    t: float
    f: tuple
    dt: float = math.inf

    def __post_init__(self) -> None:
        f = tuple(float(v) for v in self.f)
        object.__setattr__(self, "f", f)
        if len(f) != 2 or not all(math.isfinite(v) for v in f):
            raise ValueError(f"the force f = {self.f!r} must be two finite values [N]")
        if not (math.isfinite(self.t) and self.t >= 0.0):
            raise ValueError(f"t = {self.t!r} s must be finite and >= 0")
        if not self.dt > 0.0:
            raise ValueError(f"dt = {self.dt!r} s must be > 0")

    @property
    def kind(self) -> str:
        """'pulse' or 'step'."""
        return "step" if math.isinf(self.dt) else "pulse"

    @property
    def t_end(self) -> float:
        """When the force ends [s] (inf for a step)."""
        return self.t + self.dt

    @classmethod
    def parse(cls, spec: str) -> "TipForce":
        """``pulse:t=T,dt=DT,fx=FX,fy=FY`` or ``step:t=T,fx=FX,fy=FY`` (s, s, N, N; fx, fy
        default 0).  Raises ValueError with one line naming what is wrong."""
        kind, colon, rest = spec.partition(":")
        form = "pulse:t=T,dt=DT,fx=FX,fy=FY or step:t=T,fx=FX,fy=FY"
        if kind not in ("pulse", "step") or not colon:
            raise ValueError(f"{spec!r}: expected {form}")
        allowed = ("t", "dt", "fx", "fy") if kind == "pulse" else ("t", "fx", "fy")
        vals = {}
        for item in rest.split(","):
            key, eq, text = item.partition("=")
            key = key.strip()
            if not eq or key not in allowed or key in vals:
                what = ("expected KEY=VALUE" if not eq else "repeated" if key in vals
                        else f"a {kind} takes {', '.join(allowed)}")
                raise ValueError(f"{spec!r}: {item!r}: {what}")
            try:
                vals[key] = float(text)
            except ValueError:
                raise ValueError(f"{spec!r}: {key} = {text!r} is not a number") from None
            if not math.isfinite(vals[key]):
                raise ValueError(f"{spec!r}: {key} = {text!r} must be finite")
        need = ("t", "dt") if kind == "pulse" else ("t",)
        missing = [k for k in need if k not in vals]
        if missing:
            raise ValueError(f"{spec!r}: {kind} needs {', '.join(missing)} ({form})")
        try:
            return cls(vals["t"], (vals.get("fx", 0.0), vals.get("fy", 0.0)),
                       vals.get("dt", math.inf))
        except ValueError as exc:
            raise ValueError(f"{spec!r}: {exc}") from None

    def spec(self) -> str:
        """The text :meth:`parse` reads."""
        dt = "" if self.kind == "step" else f",dt={self.dt:g}"
        return f"{self.kind}:t={self.t:g}{dt},fx={self.f[0]:g},fy={self.f[1]:g}"

    def steps(self, h: float):
        """(i_on, i_off): the plant steps i, each from t_i = i h [s], that the force acts
        on, i_on <= i < i_off (i_off inf for a step).  Raises ValueError unless t and dt
        are whole multiples of h (to 1e-9 relative)."""
        out = []
        for name, v in (("t", self.t), ("dt", self.dt)):
            if math.isinf(v):
                out.append(math.inf)
                continue
            i = round(v / h)
            if abs(i * h - v) > 1e-9 * max(v, h):
                raise ValueError(f"{self.spec()}: {name} = {v:g} s is not a multiple of the "
                                 f"plant step {h:g} s")
            out.append(i)
        return out[0], out[0] + out[1]


def tip_force_schedule(forces: Sequence[TipForce], h: float, n_steps: int) -> np.ndarray:
    """f_ext held over each plant step i = 0 .. n_steps - 1 (from t_i = i h [s]): the sum
    of the ``forces`` acting on it, (n_steps, 2) [N].  The one rule of the in-process
    loop (:func:`simulate_closed_loop`) and the co-simulation master, so both apply the
    same values to the same steps."""
    F = np.zeros((n_steps, 2))
    for d in forces:
        i_on, i_off = d.steps(h)
        if i_on < n_steps:
            F[i_on:n_steps if math.isinf(i_off) else min(i_off, n_steps)] += d.f
    return F


class Recovery(NamedTuple):
    """After a disturbance acting from t_on to t_from: the largest component of
    |f - f_inf| [N] and of |p - p_inf| [m] from t_on on, and the time [s] from t_from
    after which every sample is :func:`settled` against eqn 25 (0: it never left; None:
    not by the end of the window), both in the window up to t_until (the run's end or
    the next disturbance)."""
    peak_force: float
    peak_position: float
    time: float | None


def recovery(t, f, p, p_inf, f_inf, t_on: float, t_from: float,
             t_until: float = math.inf) -> Recovery:
    """:class:`Recovery` of samples t (N,) [s], f, p (N, 2) against eqn 25's p_inf,
    f_inf (2,), for a disturbance acting from t_on [s] to t_from [s], over the samples
    before t_until [s]."""
    t = np.asarray(t, float)
    win = t < t_until - 1e-9
    t, f, p = t[win], np.asarray(f)[win], np.asarray(p)[win]
    ef = np.abs(f - f_inf).max(axis=1)
    ep = np.abs(p - p_inf).max(axis=1)
    after = t >= t_on - 1e-9
    if not after.any():
        return Recovery(0.0, 0.0, None)
    ok = np.array([settled(a, b, f_inf) for a, b in zip(ef, ep)])
    late = t >= t_from - 1e-9
    bad = np.nonzero(late & ~ok)[0]
    if not late.any() or (bad.size and bad[-1] == len(t) - 1):
        rec = None
    else:
        rec = 0.0 if bad.size == 0 else float(t[bad[-1] + 1] - t_from)
    return Recovery(float(ef[after].max()), float(ep[after].max()), rec)


class SteadyState(NamedTuple):
    """Largest |f - f_inf| [N] and |p - p_inf| [m] (over components) in the window, and
    whether the run is :func:`settled`."""
    force_error: float
    position_error: float
    settled: bool


def steady_state(t, f, p, p_inf, f_inf, window: float = SETTLE_WINDOW) -> SteadyState:
    """The errors of samples t (N,) [s], f, p (N, 2) over the last ``window`` s against
    eqn 25's p_inf, f_inf (2,) (:func:`equilibrium_eqn25`), and :func:`settled`."""
    t = np.asarray(t, float)
    last = t >= t[-1] - window - 1e-9
    ef = float(np.abs(np.asarray(f)[last] - f_inf).max())
    ep = float(np.abs(np.asarray(p)[last] - p_inf).max())
    return SteadyState(ef, ep, settled(ef, ep, f_inf))


def above(u, T_s: float, f_c: float = 1.0) -> np.ndarray:
    """The part of samples u (N, ...) [any unit], spaced T_s [s], above f_c [Hz]: u less
    its zero-phase 2nd-order Butterworth low-pass (filtered forth and back along axis
    0).  For analysis of a finished run, e.g. the vibration carried by u_s and u_f."""
    from scipy.signal import butter, filtfilt
    b, a = butter(2, f_c, fs=1.0 / T_s)
    u = np.asarray(u, dtype=float)
    return u - filtfilt(b, a, u, axis=0)


class ClosedLoopResult(NamedTuple):
    """Samples at t_k, k = 0..N: t (N+1,); x (N+1, 2n) plant state; f, p (N+1, 2);
    tau, u_s, u_f, p_d, f_d (N+1, 2) controller outputs computed at t_k.
    ``error`` is None, or the message of the failure that ended the run early.
    ``f_ext`` (N+1, 2) [N]: the external tip force held over the plant step from t_k
    (None without a disturbance)."""
    t: np.ndarray
    x: np.ndarray
    f: np.ndarray
    p: np.ndarray
    tau: np.ndarray
    u_s: np.ndarray
    u_f: np.ndarray
    p_d: np.ndarray
    f_d: np.ndarray
    error: str | None
    f_ext: np.ndarray | None = None

    def steady_state(self, contact, window: float = SETTLE_WINDOW):
        """:func:`steady_state` against eqn 25 for the plane ``contact`` and the run's
        final set points (the last row's p_d, f_d); None if the run stopped early or
        there is no plane (k_e = 0)."""
        eq = equilibrium_eqn25(contact, self.p_d[-1], self.f_d[-1])
        if self.error is not None or eq is None:
            return None
        return steady_state(self.t, self.f, self.p, *eq, window=window)


def initial_plant_state(plant: Plant, p_start=(0.55, -0.55)) -> np.ndarray:
    """Static equilibrium under gravity with the tip at p_start, at rest: x (2n,)."""
    s = static_equilibrium(plant.arm, p_start)
    return np.concatenate([s.theta, s.delta, np.zeros(plant.arm.n_q)])


def sample_steps(T_s: float, h_int: float):
    """(n, h): one sample T_s [s] as n = :func:`flexarm.plant.substeps` (T_s, h_int)
    RK4 steps of h [s]; h = h_int when it divides T_s (n h_int = T_s to 1e-9), else the
    equal split T_s / n (as the plant FMU splits a communication step)."""
    n = substeps(T_s, h_int)
    return n, (h_int if abs(n * h_int - T_s) <= 1e-9 * T_s else T_s / n)


def sample_advance(plant: Plant, h_int: float, nsub: int, delay: int = 0,
                   f_ext: np.ndarray | None = None):
    """``advance(x, tau_prev, tau_new, k=0)``: the plant over sample k, nsub RK4 steps
    of h_int, receiving the new torque ``delay`` steps late (tau_prev before).

    delay = 0 is a controller-first master; a master that steps the FMUs in parallel
    and exchanges values afterwards (OSP libcosim) gives one plant step (1 ms base
    step) or a whole sample (controller stepped at T_s).

    ``f_ext`` (a :func:`tip_force_schedule`, (n_steps, 2) [N]): the external tip force
    held over plant step i = k nsub + j of the sample (steps with equal inputs in one
    call: the same bits as one call per step, as the plant FMU takes them).
    """
    if not 0 <= delay <= nsub:
        raise ValueError(f"delay = {delay} plant steps must be in [0, {nsub}]")

    def advance(x, tau_prev, tau_new, k=0):
        if delay:
            x = plant.advance(x, tau_prev, h_int, delay)
        return plant.advance(x, tau_new, h_int, nsub - delay) if delay < nsub else x

    if f_ext is None:
        return advance

    def advance_disturbed(x, tau_prev, tau_new, k=0):
        F = f_ext[k * nsub:(k + 1) * nsub]
        j = 0
        while j < nsub:
            e = j + 1
            while e < nsub and (e < delay) == (j < delay) and (F[e] == F[j]).all():
                e += 1
            x = plant.advance(x, tau_prev if j < delay else tau_new, h_int, e - j, F[j])
            j = e
        return x

    return advance_disturbed


def measured_modes(plant_arm, ctrl_arm) -> np.ndarray:
    """Indices into the plant's delta of the modes a controller measures: the first
    modes of each link, as many as its own arm model has (it may have fewer than the
    plant: unmodelled dynamics).  Raises ValueError if it models more."""
    mp = (plant_arm.params.link1.n_modes, plant_arm.params.link2.n_modes)
    mc = (ctrl_arm.params.link1.n_modes, ctrl_arm.params.link2.n_modes)
    if mc[0] > mp[0] or mc[1] > mp[1]:
        raise ValueError(f"the controller models {mc} modes per link, the plant has {mp}")
    return np.r_[np.arange(mc[0]), mp[0] + np.arange(mc[1])]


def _measure(x, n: int, modes):
    """(theta, dtheta, delta, ddelta) a controller reads from a plant state x (2n,):
    the modes of :func:`measured_modes`."""
    return x[:2], x[n:n + 2], x[2:n][modes], x[n + 2:][modes]


def _native_samples(plant, ctrl, modes, delay, nsub, h, k, N, guard, F, x, cs, held,
                    out, xs, R):
    """Samples k .. of :func:`simulate_closed_loop`'s loop in the compiled kernel
    (``flexarm_closed_loop``) until it ends or reaches a sample it leaves to the Python
    loop; returns (that sample or N + 1, x, cs, out) with ``held`` (the loop's previous
    torque and sample count), xs and R (the record) updated."""
    x = np.array(x, dtype=float)
    S = ctrl.pack_state(cs)
    tau = np.array(held.get("tau", np.zeros(2)), dtype=float)
    has = ctypes.c_int(1 if "tau" in held else 0)
    last = np.zeros(12) if out is None else np.concatenate(
        [out.tau, out.u_s, out.u_f, out.p_d, out.f_d, out.p])
    m32 = np.ascontiguousarray(modes, dtype=np.int32)
    Fc = None if F is None else np.ascontiguousarray(F, dtype=float)
    k1 = plant._lib.flexarm_closed_loop(
        plant._struct_ref, ctrl._law_ref, m32.ctypes.data, int(delay), int(nsub), float(h),
        int(k), int(N), int(bool(guard)), None if Fc is None else Fc.ctypes.data,
        x.ctypes.data, S.ctypes.data, tau.ctypes.data, ctypes.byref(has), last.ctypes.data,
        xs.ctypes.data, R.ctypes.data)
    if has.value:
        held["tau"] = tau
    held["k"] = min(k1, N)
    if k1 > k:                                   # the last sample it took
        out = ControlOutput(*(last[2 * i:2 * i + 2].copy() for i in range(6)))
    return k1, x, ctrl.unpack_state(S), out


def simulate_closed_loop(plant: Plant, ctrl: CompositeController, t_end: float,
                         h_int: float = 1e-3, x0=None, advance=None,
                         delay: int = 0, first_inputs=None,
                         tau_pulse=None, guard: bool = True,
                         disturbance: Sequence[TipForce] = (),
                         compiled: bool = True) -> ClosedLoopResult:
    """Run the sampled closed loop for t_end [s]; stops early (``error`` set) if the
    plant diverges or, with ``guard`` (default), if at a sample its state leaves the
    model's validity (:meth:`Plant.invalid_state`: a link tip deflected by more than 0.3
    of its length), as the plant FMU stops a co-simulation there.

    Row k holds the plant at t_k and the controller outputs computed at t_k; the last
    row (t_end) holds those of the last sample, as a co-simulation master that stops at
    t_end records them.

    ``advance(x, tau)`` integrates the plant over one sample with tau held; default:
    the RK4 steps of :func:`sample_steps` (T_s, h_int) (h_int when it divides T_s:
    what the plant FMU does with 1 ms steps), the new
    torque reaching the plant ``delay`` steps late (see :func:`sample_advance`; the
    first sample's torque acts at once).

    The controller's arm model may have fewer modes per link than the plant's
    (unmodelled dynamics): it measures the first ones of each link
    (:func:`measured_modes`), as the controller FMU reads delta[1..4] from a 3-mode
    plant FMU.

    Disturbances (what a master may do; :mod:`benchmarks.kick_recovery`):
    ``first_inputs`` = (theta, dtheta, delta, ddelta, f), shapes (2,), (2,), (m,), (m,),
    (2,), replaces the first sample's measurements (a master that starts every
    connector at 0 passes zeros); ``tau_pulse`` = (tau (2,) [N m], n) holds tau instead
    of the controller's torque over the first n samples (the controller still runs);
    ``disturbance``: a sequence of :class:`TipForce`, the external tip force f_ext of the plant
    FMU, applied to the plant steps of :func:`tip_force_schedule` (as the co-simulation
    master applies them: the same bits) and returned as ``f_ext``.

    With the compiled kernel in plant and controller (and the default integrator) the
    samples run in one kernel call (``flexarm_closed_loop``), those it cannot take here;
    ``compiled=False`` takes every sample here: the reference, the same bits
    (tests/test_kernel.py), about ten times slower.
    """
    T_s = ctrl.params.T_s
    nsub, h = sample_steps(T_s, h_int)
    N = int(round(t_end / T_s))
    F = tip_force_schedule(disturbance, h, N * nsub + 1) if disturbance else None
    native = compiled and advance is None and plant._lib is not None \
        and ctrl._law is not None
    if advance is None:
        late = sample_advance(plant, h, nsub, delay, F)
        held = {"k": 0}

        def advance(x, tau):
            x = late(x, held.get("tau", tau), tau, held["k"])
            held["tau"] = tau
            held["k"] += 1
            return x
    elif delay or disturbance:
        raise ValueError("delay and disturbance apply to the default integrator, not to "
                         "advance")
    x = initial_plant_state(plant, ctrl.params.trajectory.p_start) if x0 is None \
        else np.array(x0, dtype=float)
    cs = ctrl.initial_state()
    n, modes = plant.arm.n_q, measured_modes(plant.arm, ctrl.arm)
    R = np.full((N + 1, 14), np.nan)               # f, p, tau, u_s, u_f, p_d, f_d
    rec = {k: R[:, 2 * i:2 * i + 2] for i, k in
           enumerate(("f", "p", "tau", "u_s", "u_f", "p_d", "f_d"))}
    xs = np.full((N + 1, plant.n_x), np.nan)
    error, out = None, None
    # the samples the compiled loop cannot take (the first ones with first_inputs or
    # tau_pulse, one where the law declines, the plant fails or nears its validity
    # bound) are taken here, the others by flexarm_closed_loop: the same kernel calls on
    # the same values either way, so the same bits (tests/test_kernel.py)
    python_until = max(1 if first_inputs is not None else 0,
                       tau_pulse[1] if tau_pulse is not None else 0)
    k = 0
    while k <= N:
        if native and k >= python_until:
            k, x, cs, out = _native_samples(plant, ctrl, modes, delay, nsub, h, k, N, guard,
                                            F, x, cs, held, out, xs, R)
            if k > N:
                break
        p, _, f = plant.outputs(x)
        if k < N or N == 0:           # no sample at t_end: its row holds the last one
            if k == 0 and first_inputs is not None:
                out, cs = ctrl.step(cs, *first_inputs)
            else:
                out, cs = ctrl.step(cs, *_measure(x, n, modes), f)
            if tau_pulse is not None and k < tau_pulse[1]:
                out = out._replace(tau=np.asarray(tau_pulse[0], dtype=float))
        xs[k] = x
        rec["f"][k], rec["p"][k] = f, p
        for name in ("tau", "u_s", "u_f", "p_d", "f_d"):
            rec[name][k] = getattr(out, name)
        if k == N:
            break
        try:
            x = advance(x, out.tau)
            why = plant.invalid_state(x) if guard else None
        except FloatingPointError as exc:
            why = str(exc)
        if why:
            error = f"t = {(k + 1) * T_s:.3f} s: {why}"
            N = k
            break
        k += 1
    rec = {k_: np.ascontiguousarray(v) for k_, v in rec.items()}
    t = np.arange(N + 1) * T_s
    cut = slice(0, N + 1)
    return ClosedLoopResult(t, xs[cut], *(rec[k][cut] for k in
                                          ("f", "p", "tau", "u_s", "u_f", "p_d", "f_d")),
                            error, None if F is None else F[:(N + 1) * nsub:nsub].copy())


def central_jacobian(phi, X, steps) -> np.ndarray:
    """d phi / dX (N, N) at X (N,) by central differences, with step steps[i] along
    coordinate i: column i is (phi(X + s e_i) - phi(X - s e_i)) / (2 s), s = steps[i]."""
    X = np.asarray(X, dtype=float)
    cols = []
    for i, s in enumerate(np.broadcast_to(np.asarray(steps, dtype=float), X.shape)):
        e = np.zeros(X.size)
        e[i] = s
        cols.append((phi(X + e) - phi(X - e)) / (2 * s))
    return np.column_stack(cols)


def newton_fixed_point(phi, X0, jacobian, tol: float = 1e-11, max_iter: int = 30,
                       what: str = "fixed point") -> np.ndarray:
    """X (N,) with phi(X) = X to max |phi(X) - X| < tol, by Newton's method from X0
    (least-squares steps, so a map with neutral directions, eigenvalue 1, still
    converges); ``jacobian(X)`` gives d phi / dX (N, N).  Raises RuntimeError ("no
    <what>") after ``max_iter`` steps.  The fixed point of :class:`SampledLoop` and of
    the design's slow system (:func:`flexarm.design.slow_system_eigenvalues`)."""
    X = np.array(X0, dtype=float)
    for _ in range(max_iter):
        r = phi(X) - X
        if np.abs(r).max() < tol:
            return X
        A = jacobian(X)
        X = X + np.linalg.lstsq(A - np.eye(X.size), -r, rcond=None)[0]
    raise RuntimeError(f"no {what} (residual {np.abs(phi(X) - X).max():.2e})")


def contact_equilibrium(plant: Plant, p_tip, f_tip, elbow: int = 1) -> np.ndarray:
    """Static state in contact: tip at p_tip (2,) pressing with force f_tip (2,) [N]
    (consistent with eqn 23), at rest.  Returns x (2n,)."""
    arm = plant.arm
    n = arm.n_q
    f_tip = np.asarray(f_tip, dtype=float)
    s0 = static_equilibrium(arm, p_tip, elbow)
    zero = np.zeros(n)

    def res(z):
        t = arm.terms(z, zero)
        return np.concatenate([t.p - p_tip, arm.K * z[2:] + t.g[2:] + t.J[:, 2:].T @ f_tip])

    from scipy.optimize import root      # here: importing flexarm stays light
    sol = root(res, np.r_[s0.theta, s0.delta], method="hybr", options={"xtol": 1e-14})
    if np.abs(res(sol.x)).max() > 1e-9:
        raise ValueError("no static contact equilibrium found")
    return np.concatenate([sol.x, zero])


class SampledLoop:
    """The closed loop as a map X_{k+1} = Phi(X_k) over one sample, at a fixed time
    after the trajectories have ended (time-invariant).

    X = [x (2n); xi (2); p_c (2); dp_c (2); w (m); v (m); eta (2)], and with ``delay`` > 0 (the plant gets each
    new torque ``delay`` plant steps late, see :func:`sample_advance`) also the torque
    of the previous sample (2).  ``t_hold`` [s] is the time at which the trajectories
    are evaluated (default: after both have ended).
    """

    def __init__(self, plant: Plant, ctrl: CompositeController, h_int: float = 1e-3,
                 t_hold: float | None = None, delay: int = 0):
        self.plant, self.ctrl = plant, ctrl
        self._modes = measured_modes(plant.arm, ctrl.arm)
        self._modes32 = self._modes.astype(np.int32)     # for the kernel
        self.nsub, h = sample_steps(ctrl.params.T_s, h_int)
        self.h_int, self.h = h_int, h
        self.delay = int(delay)
        self.advance = sample_advance(plant, h, self.nsub, self.delay)
        tr = ctrl.params.trajectory
        self.t_hold = max(tr.t_move, tr.t_force) + 1.0 if t_hold is None else t_hold
        self.k_hold = int(round(self.t_hold / ctrl.params.T_s))

    def measure(self, x):
        """(theta, dtheta, delta, ddelta) the controller reads from a plant state x."""
        return _measure(x, self.plant.arm.n_q, self._modes)

    def _control(self, cs, x):
        return self.ctrl.step(cs, *self.measure(x), self.plant.outputs(x)[2])

    def pack(self, x, cs: ControllerState, tau_prev=None) -> np.ndarray:
        eta = np.zeros(2) if cs.eta is None else cs.eta
        parts = [x, cs.xi, cs.p_c, cs.dp_c, cs.w, cs.v, eta] + ([tau_prev] if self.delay
                                                               else [])
        return np.concatenate(parts)

    @property
    def n_ctrl(self) -> int:
        """Number of controller states in X (xi, p_c, dp_c, w, v, eta); the previous
        torque, if any, follows them."""
        return 8 + 2 * self.ctrl.arm.n_delta

    def unpack(self, X):
        """(x, controller state) of X; the previous torque, if any, is X[-2:]."""
        nx, m = self.plant.n_x, self.ctrl.arm.n_delta
        return X[:nx], ControllerState(self.k_hold, X[nx:nx + 2], X[nx + 2:nx + 4],
                                       X[nx + 4:nx + 6], X[nx + 6:nx + 6 + m],
                                       X[nx + 6 + m:nx + 6 + 2 * m],
                                       X[nx + 6 + 2 * m:nx + 8 + 2 * m])

    def __call__(self, X) -> np.ndarray:
        """Phi(X) (N,): :meth:`call_reference` in the compiled kernel when plant and
        controller have it (the same kernel calls, so the same bits:
        tests/test_kernel.py)."""
        X = np.asarray(X, dtype=float)
        Y = self._kernel(X)
        return Y if Y is not None else self.call_reference(X)

    def call_reference(self, X) -> np.ndarray:
        """Phi(X) (N,) through the plant's and the controller's Python methods."""
        X = np.asarray(X, dtype=float)
        x, cs = self.unpack(X)
        out, cs = self._control(cs, x)
        tau_prev = X[-2:] if self.delay else out.tau
        return self.pack(self.advance(x, tau_prev, out.tau), cs, out.tau)

    def fixed_point(self, X0, tol: float = 1e-11) -> np.ndarray:
        """Newton iteration on Phi(X) = X from a close guess X0
        (:func:`newton_fixed_point`)."""
        return newton_fixed_point(self, X0, self.jacobian, tol)

    def jacobian(self, X, eps: float = 1e-7) -> np.ndarray:
        """dPhi/dX by central differences with steps eps max(1, |X_i|), (N, N):
        :meth:`jacobian_reference` in one call of the compiled kernel when it can
        (``flexarm_loop_jacobian``, the same bits)."""
        X = np.asarray(X, dtype=float)
        steps = eps * np.maximum(1.0, np.abs(X))
        J = self._kernel(X, steps)
        return J if J is not None else central_jacobian(self.call_reference, X, steps)

    def jacobian_reference(self, X, eps: float = 1e-7) -> np.ndarray:
        """:meth:`jacobian` by :func:`central_jacobian` over :meth:`call_reference`."""
        X = np.asarray(X, dtype=float)
        return central_jacobian(self.call_reference, X, eps * np.maximum(1.0, np.abs(X)))

    def _kernel(self, X, steps=None):
        """Phi(X) (N,), or with ``steps`` its Jacobian (N, N), in the compiled kernel
        (``flexarm_loop_jacobian``); None without the kernel in both models, for X of
        another size, or where the kernel declines (a singular system, a non-finite
        state: the reference then takes it and says why)."""
        lib, law = self.plant._lib, getattr(self.ctrl, "_law", None)
        N = X.size
        if lib is None or law is None or X.shape != (self.plant.n_x + self.n_ctrl
                                                     + (2 if self.delay else 0),):
            return None
        X = np.ascontiguousarray(X, dtype=float)
        Y = np.empty(N)
        jac = None if steps is None else np.empty((N, N))
        st = None if steps is None else np.ascontiguousarray(steps, dtype=float)
        err = lib.flexarm_loop_jacobian(
            self.plant._struct_ref, self.ctrl._law_ref, self._modes32.ctypes.data,
            self.delay, self.nsub, self.h, float(self.k_hold), N, X.ctypes.data,
            None if st is None else st.ctypes.data, Y.ctypes.data,
            None if jac is None else jac.ctypes.data)
        if err:
            return None
        return Y if steps is None else jac

    def case_fixed_point(self, p_eq, f_eq) -> np.ndarray:
        """Fixed point near the static contact equilibrium (p_eq, f_eq), with the
        controller states that hold it."""
        x = contact_equilibrium(self.plant, p_eq, f_eq)
        prm = self.ctrl.params
        p_d = prm.trajectory.p_d(self.k_hold * prm.T_s)[0]
        xi = prm.k_P * (np.asarray(p_eq) - p_d) / prm.k_I if prm.k_I > 0 else np.zeros(2)
        p_c = np.asarray(p_eq) - p_d
        cs = ControllerState(self.k_hold, xi if prm.scheme == 1 else np.zeros(2),
                             p_c if prm.scheme == 2 else np.zeros(2), np.zeros(2),
                             np.zeros(self.ctrl.arm.n_delta), np.zeros(self.ctrl.arm.n_delta),
                             np.zeros(2))
        if not self.delay:
            return self.fixed_point(self.pack(x, cs))
        # with a delay the fixed point is the undelayed one plus its (constant) torque
        X = SampledLoop(self.plant, self.ctrl, self.h_int, self.t_hold).case_fixed_point(
            p_eq, f_eq)
        x, cs = self.unpack(X)
        tau = self._control(cs, x)[0].tau
        return np.concatenate([X, tau])

    def reduction(self):
        """(T, keep): T rotates the controller states into the plane's (normal,
        tangential) axes; ``keep`` lists the reduced coordinates: the plant state and
        the controller states the scheme uses, less the exactly neutral tangential
        integrator (xi_t in scheme 1, p_c,t in scheme 2: f stays normal to the plane,
        so f_d - f has no tangential part); without contact (k_e = 0) the normal one
        is neutral too.  The washout states w, v are kept when they move (tau_w > 0,
        tau_v > 0), and the tangential component of eta when k_It > 0 (its normal one
        too when the law's projector P_t integrates along the normal: f_goal = 0 or off
        the plane's normal; else it is neutral)."""
        nx, nc = self.plant.n_x, self.n_ctrl
        nv = np.asarray(self.plant.contact.n, dtype=float)
        Rn = np.array([nv, [-nv[1], nv[0]]])
        T = np.eye(nx + nc + (2 if self.delay else 0))
        m = self.ctrl.arm.n_delta
        for off in (nx, nx + 2, nx + 4, nx + 6 + 2 * m):
            T[off:off + 2, off:off + 2] = Rn
        free = self.plant.contact.k_e == 0.0        # no contact: f = 0, all neutral
        if self.ctrl.params.scheme == 1:
            keep = list(range(nx)) + ([] if free else [nx])
        else:
            keep = list(range(nx)) + ([] if free else [nx + 2]) + [nx + 4, nx + 5]
        prm = self.ctrl.params
        if prm.tau_w > 0 and prm.fast_control:
            keep += list(range(nx + 6, nx + 6 + m))
        if prm.tau_v > 0 and prm.fast_control:
            keep += list(range(nx + 6 + m, nx + 6 + 2 * m))
        if prm.k_It > 0:
            # eta along the plane; its normal component too when the law integrates it
            # (P_t n != 0: a free-space task, f_goal = 0, or a goal force off the normal)
            if np.linalg.norm(self.ctrl._P_t @ nv) > 1e-12:
                keep += [nx + 6 + 2 * m]
            keep += [nx + 7 + 2 * m]
        if self.delay:
            keep += [nx + nc, nx + nc + 1]           # the previous torque
        return T, keep

    def reduced_jacobian(self, X_star) -> np.ndarray:
        """dPhi/dX at a fixed point in the reduced coordinates of :meth:`reduction`."""
        T, keep = self.reduction()
        A = T @ self.jacobian(X_star) @ T.T
        return A[np.ix_(keep, keep)]

    def eigenvalues(self, X_star) -> np.ndarray:
        """Eigenvalues of the one-sample map at a fixed point, reduced coordinates
        (|lambda| < 1 for all: asymptotically stable)."""
        return np.linalg.eigvals(self.reduced_jacobian(X_star))
