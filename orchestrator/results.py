"""Results of a run: results.csv, summary.json (against eqns 25-26) and figures."""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Dict, Optional, Sequence

import numpy as np

__all__ = ["write_csv", "summarize", "write_summary", "expected_equilibrium", "plot_case",
           "case_figures", "controller_record", "figure_caption", "SUMMARY_UNITS"]


def write_csv(result, path: Path) -> Path:
    """FMI cross-check conventions: comma separated, quoted variable names, time first.
    The columns' units go to a sidecar ``<name>_units.json`` beside it."""
    names = list(result.columns)
    data = np.column_stack([result.time] + [result.columns[n] for n in names])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, quoting=csv.QUOTE_NONNUMERIC)
        w.writerow(["time"] + names)
        for row in data:
            w.writerow([float(f"{v:.17g}") for v in row])
    units = {"time": "s", **{n: result.units.get(n, "1") for n in names}}
    Path(path).with_name(Path(path).stem + "_units.json").write_text(
        json.dumps(units, indent=1) + "\n")
    return Path(path)


def expected_equilibrium(plant_vals: Dict, ctrl_vals: Dict):
    """(p_inf, f_inf) of eqns 25-26 from the plane and the final set points; None when
    k_e = 0 (the plane exerts no force: no equilibrium with a force along n)."""
    from flexarm.closedloop import equilibrium_eqn25
    from flexarm_fmi.convert import contact_params
    return equilibrium_eqn25(contact_params(plant_vals),
                             (ctrl_vals["p_goal[1]"], ctrl_vals["p_goal[2]"]),
                             (ctrl_vals["f_goal[1]"], ctrl_vals["f_goal[2]"]))


def _last_outside(t, err, band):
    """Time from which err stays within band (0 if always; None if it does not by the
    end)."""
    out = np.nonzero(err > band)[0]
    if out.size == 0:
        return 0.0
    if out[-1] == len(t) - 1:
        return None
    return float(t[out[-1] + 1])


#: unit of each summary key (see the README's table of keys)
SUMMARY_UNITS = {
    "t_end": "s", "diverged_at": "s", "equilibrium_eqn25.p_inf": "m",
    "equilibrium_eqn25.f_inf": "N", "final.p": "m", "final.f": "N",
    "steady_state_last_1s.max_force_error": "N",
    "steady_state_last_1s.max_position_error": "m", "steady_state_last_1s.settled": "1",
    "force_error_during_motion": "N",
    "max_tracking_error_y_during_motion": "m", "force_within_2pct_from": "s",
    "force_within_0.1pct_from": "s", "position_within_2mm_from": "s",
    "peak_abs_u_f": "N.m", "t_peak_u_f": "s", "u_f_below_1pct_of_peak_from": "s",
    "wall_time_s": "s", "real_time_factor": "1", "rho_goal": "1", "rho_slow": "1",
    "rho_robust": "1", "robust_task": "1",
    "gains.K1": "1", "gains.K2": "1", "gains.slow.k_P": "N/m (scheme 1), 1/s2 (scheme 2)",
    "gains.slow.k_D": "N.m.s/rad (scheme 1), 1/s (scheme 2)", "gains.slow.k_F": "1",
    "gains.slow.k_I": "1/s", "gains.slow.k_A": "N.s2/m", "gains.slow.k_V": "N.s/m",
    "disturbance.t": "s", "disturbance.dt": "s", "disturbance.f": "N",
    "disturbance.peak_force_deviation": "N", "disturbance.peak_position_deviation": "m",
    "disturbance.recovered_after": "s",
}


def _versions() -> Dict[str, str]:
    import platform

    import fmpy
    import scipy

    import flexarm
    return {"flexarm": flexarm.__version__, "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "fmpy": fmpy.__version__}


def _changed(values: Dict, table) -> Dict:
    """The parameters of ``values`` that differ from the FMU's defaults."""
    start = {v.name: v.start for v in table if v.causality == "parameter"}
    return {k: values[k] for k in start if k in values and values[k] != start[k]
            and not (isinstance(start[k], bool) and bool(values[k]) == start[k])}


def summarize(result, plant_vals: Dict, ctrl_vals: Dict, case: str,
              controller: Optional[Dict] = None, run_id: Optional[str] = None) -> Dict:
    """Figures of merit of a run (SI units, see SUMMARY_UNITS); on a run that stopped
    early the figures that need the whole run are None.  ``controller`` (from
    :func:`controller_record`: rho_goal, rho_slow, the gains used and their sources)
    and ``run_id`` (the name of this command's outputs) are recorded as given."""
    from flexarm.closedloop import recovery, steady_state
    from flexarm_fmi.tables import CONTROLLER_TABLE, PLANT_TABLE

    t = result.time
    f = result.vector("plant.f", 2)
    p = result.vector("plant.p", 2)
    f_d = result.vector("controller.f_d", 2)
    p_d = result.vector("controller.p_d", 2)
    u_f = result.vector("controller.u_f", 2)
    eq = expected_equilibrium(plant_vals, ctrl_vals)
    p_inf, f_inf = eq if eq is not None else (np.full(2, np.nan), np.full(2, np.nan))
    t_end = float(t[-1])
    done = result.error is None and eq is not None     # figures of the whole run exist
    t_force, t_move = float(ctrl_vals["t_force"]), float(ctrl_vals["t_move"])
    motion = (t >= t_force) & (t <= t_move)
    ufn = np.linalg.norm(u_f, axis=1)
    peak = float(ufn.max()) if ufn.size else 0.0
    fnorm = max(float(np.linalg.norm(f_inf)), 1e-12)
    wall = result.wall_time

    steady = steady_state(t, f, p, p_inf, f_inf) if done else None

    def whole(x):
        return x if done else None

    starts = sorted(d.t for d in getattr(result, "disturbance", ()))

    def disturbed(d):
        """A disturbance and the run after it against eqn 25, up to the next disturbance
        (recovered_after: from its end until settled for good,
        :func:`flexarm.closedloop.recovery`)."""
        until = min([s for s in starts if s > d.t] + [np.inf])
        r = recovery(t, f, p, p_inf, f_inf, d.t, d.t_end, until) if done else None
        return {"kind": d.kind, "t": d.t, "dt": None if d.kind == "step" else d.dt,
                "f": list(d.f),
                "peak_force_deviation": r.peak_force if r else None,
                "peak_position_deviation": r.peak_position if r else None,
                "recovered_after": r.time if r else None}

    out = {
        "run_id": run_id,
        "case": case,
        "fast_control": bool(ctrl_vals["fast_control"]),
        "parameters": {"plant": _changed(plant_vals, PLANT_TABLE),
                       "controller": _changed(ctrl_vals, CONTROLLER_TABLE)},
        "versions": _versions(),
        "t_end": t_end,
        "completed": result.error is None,
        "interrupted": bool(getattr(result, "interrupted", False)),
        "error": result.error,
        "diverged_at": result.failed_at if result.diverged else None,
        "equilibrium_eqn25": None if eq is None else {"p_inf": p_inf.tolist(),
                                                      "f_inf": f_inf.tolist()},
        "final": {"p": p[-1].tolist(), "f": f[-1].tolist()},
        "steady_state_last_1s": None if steady is None else {
            "max_force_error": steady.force_error,
            "max_position_error": steady.position_error,
            "settled": steady.settled,
        },
        "force_error_during_motion": float(np.abs(f[motion] - f_d[motion]).max())
        if motion.any() else None,
        "max_tracking_error_y_during_motion": float(np.abs(p[t <= t_move, 1]
                                                           - p_d[t <= t_move, 1]).max()),
        # bands, not the settling criterion (steady_state_last_1s.settled)
        "force_within_2pct_from": whole(_last_outside(
            t, np.linalg.norm(f - f_inf, axis=1), 0.02 * fnorm)),
        "force_within_0.1pct_from": whole(_last_outside(
            t, np.linalg.norm(f - f_inf, axis=1), 0.001 * fnorm)),
        "position_within_2mm_from": whole(_last_outside(t, np.abs(p - p_inf).max(axis=1),
                                                        2e-3)),
        "peak_abs_u_f": peak,
        "t_peak_u_f": float(t[ufn.argmax()]) if ufn.size else None,
        "u_f_below_1pct_of_peak_from": whole(_last_outside(t, ufn, 0.01 * peak)
                                             if peak > 0 else 0.0),
        # the controller's margin against a 10 % wrong model (docs/robustness.md)
        "rho_robust": ctrl_vals.get("rho_robust"),
        "robust_task": (None if ctrl_vals.get("robust_task") is None
                        else bool(ctrl_vals["robust_task"])),
        "wall_time_s": wall,
        "real_time_factor": t_end / wall if wall > 0 else None,
        "disturbance": [disturbed(d) for d in getattr(result, "disturbance", ())],
    }
    if controller is not None:
        out.update(controller)
    out["units"] = SUMMARY_UNITS
    return out


#: slow gains of each scheme (eqns 20-21; 27-31)
SLOW_GAINS = {1: ("k_P", "k_D", "k_F", "k_I"), 2: ("k_P", "k_D", "k_A", "k_V")}

#: where the controller FMU takes K1, K2 from, by fast_gains
FAST_SOURCES = {0: "the K1, K2 parameters", 1: "preset: designed for the scheme's preset "
                "slow gains (fast_gains = 1)", 2: "paper: the matrices printed in section 6 "
                "(fast_gains = 2)", 3: "LQ on eqn 15 with q_z, q_dz, r (fast_gains = 3)",
                4: "designed at initialization for these parameters (fast_gains = 4)"}
#: fast_gains = 5 (the default): the presets at their design point, else designed


def controller_record(ctrl_set: Dict, ctrl_vals: Dict, published: Dict,
                      overridden=(), gains_file: Optional[str] = None) -> Dict:
    """What summary.json records of the controller: rho_goal, rho_slow (calculated
    parameters the controller FMU publishes at initialization, [1]), the gains used (K1,
    K2 2 x 4 as the FMU published them, eqn 19; the scheme's slow gains) and where each
    came from.  ``ctrl_set``: the parameters given to the FMU; ``ctrl_vals``: all its
    values; ``published``: values read from the FMU after initialization;
    ``overridden``: names set by the user (--set, --grid); ``gains_file``: --gains."""
    from flexarm.cases import scheme_defaults

    scheme = int(ctrl_vals["scheme"])
    fg = int(ctrl_vals["fast_gains"])
    if fg == 0 and gains_file:
        fast_from = f"file {gains_file} (--gains)"
    elif fg == 0 and any(k.startswith(("K1[", "K2[")) for k in overridden):
        fast_from = "--set controller.K1[i,j], K2[i,j]"
    elif fg in FAST_SOURCES:
        fast_from = FAST_SOURCES[fg]
    if fg == 5:                          # the FMU's own rule
        from flexarm_fmi.convert import auto_designs
        off = auto_designs(ctrl_vals)
        fast_from = ("designed at initialization for these parameters (fast_gains = 5; "
                     f"off the presets' design point: {', '.join(off)})" if off else
                     "preset: the parameters are the presets' design point (fast_gains = 5)")
    preset = scheme_defaults(scheme)
    slow = {k: float(ctrl_vals[k]) for k in SLOW_GAINS[scheme]}
    slow_from = {k: "--set" if k in overridden else
                 f"preset of scheme {scheme}" if k in preset else "default"
                 for k in slow}
    K = {n: [[float(published[f"{n}[{i},{j}]"]) for j in (1, 2, 3, 4)] for i in (1, 2)]
         for n in ("K1", "K2")}
    return {"rho_goal": float(published["rho_goal"]),
            "rho_slow": float(published["rho_slow"]),
            "gains": {"scheme": scheme, "K1": K["K1"], "K2": K["K2"],
                      "fast_from": fast_from, "slow": slow, "slow_from": slow_from}}


def write_summary(summary: Dict, path: Path) -> Path:
    Path(path).write_text(json.dumps(summary, indent=2) + "\n")
    return Path(path)


def figure_caption(overrides: Sequence[str], width: int = 80) -> str:
    """The --set overrides as a figure caption: 'plant.k_e=100, controller.k_P=50', in
    the order given, wrapped at ``width`` characters ('' for none)."""
    import textwrap
    return "\n".join(textwrap.wrap(", ".join(overrides), width))


def png_metadata(run_id: Optional[str], title: str) -> Dict[str, str]:
    """PNG text chunks of a figure: its title and the run id of summary.json."""
    return {"Title": title, "Software": "flexarm", **({"flexarm run": run_id}
                                                       if run_id else {})}


def plot_case(result, out_dir: Path, case: str, fast_control: bool = True,
              overrides: Sequence[str] = (), run_id: Optional[str] = None) -> list[Path]:
    """The figures of :func:`case_figures` as PNG files in out_dir, each with the run id
    in its metadata ('flexarm run' text chunk); returns their paths."""
    import matplotlib.pyplot as plt

    paths = []
    for name, fig in case_figures(result, case, fast_control, overrides):
        path = Path(out_dir) / name
        fig.savefig(path, dpi=110, metadata=png_metadata(run_id, fig._suptitle.get_text()))
        plt.close(fig)
        paths.append(path)
    return paths


def case_figures(result, case: str, fast_control: bool = True,
                 overrides: Sequence[str] = ()) -> list:
    """The paper's figures for a case (3-10 for case 1, 11-18 for case 2) as (file
    name, matplotlib Figure) pairs.  Each is titled with the case, the ``overrides``
    (--set items), "no fast control" where it applies, and the failure of a run that
    stopped early (its data up to that point); every axis names its quantity and
    unit."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = 3 if case == "case1" else 11
    t = result.time
    v = result.vector
    f, f_d = v("plant.f", 2), v("controller.f_d", 2)
    p, p_d = v("plant.p", 2), v("controller.p_d", 2)
    th, de = v("plant.theta", 2), v("plant.delta", 4)
    u = v("controller.u_s", 2) + v("controller.u_f", 2)
    u_f = v("controller.u_f", 2)
    what = case + ("" if fast_control else ", no fast control")
    if result.error is not None:
        how = "interrupted" if getattr(result, "interrupted", False) else \
            "diverged" if result.diverged else "failed"
        at = "" if result.failed_at is None else f" at t = {result.failed_at:.3f} s"
        what += f"; {how}{at}"
    figs = []
    T = "time t [s]"

    if overrides:                                      # the --set items, in order
        text = figure_caption(overrides)
        what += ("; " if len(what) + len(text) < 70 else "\n") + text

    def save(fig, name, title):
        fig.suptitle(f"{title}\n({what})", fontsize=10)
        fig.tight_layout()
        figs.append((name, fig))

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.plot(t, f[:, 0], label="f_x")
    ax.plot(t, f_d[:, 0], "--", label="f_d,x")
    ax.plot(t, f[:, 1], label="f_y")
    ext = "plant.f_ext[1]" in result.columns
    if ext:                                            # the disturbance, on its own scale
        f_ext = v("plant.f_ext", 2)
        for i, c in enumerate("xy"):
            ax.plot(t, f_ext[:, i], ":", color=f"C{3 + i}", label=f"f_ext,{c}")
    ax.set(xlabel=T, ylabel="contact force f, external force f_ext [N]" if ext
           else "contact force f [N]")
    ax.legend(); ax.grid(alpha=0.3)
    save(fig, "fig_force.png", f"Fig {first}: contact force")

    fig, axs = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    for i, (ax, c) in enumerate(zip(axs, "xy")):       # each on its own scale
        ax.plot(t, (p - p_d)[:, i] * 1e3, color=f"C{i}")
        ax.set(ylabel=f"{c} error p_{c} - p_d,{c} [mm]")
        ax.grid(alpha=0.3)
        for d in getattr(result, "disturbance", ()):       # when the tip force acts
            ax.axvspan(d.t, min(d.t_end, t[-1]) if d.kind == "pulse" else t[-1],
                       color="C3", alpha=0.3, lw=0,
                       label="f_ext acting" if d is result.disturbance[0] else None)
    if getattr(result, "disturbance", ()):
        axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel(T)
    save(fig, "fig_position_error.png", f"Fig {first + 1}: position error p - p_d")

    fig, axs = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    for i, ax in enumerate(axs):
        ax.plot(t, th[:, i])
        ax.set(ylabel=f"joint angle theta_{i + 1} [rad]")
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel(T)
    save(fig, "fig_joint_angles.png", f"Figs {first + 2}-{first + 3}: joint angles")

    fig, axs = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    for i, ax in enumerate(axs):
        for j in range(2):
            ax.plot(t, de[:, 2 * i + j] * 1e3, label=f"delta_{i + 1}{j + 1}")
        ax.set(ylabel=f"link {i + 1} modal coordinates [mm]")   # not w_i(l_i)
        ax.legend(); ax.grid(alpha=0.3)
    axs[-1].set_xlabel(T)
    save(fig, "fig_deflections.png",
         f"Figs {first + 4}-{first + 5}: modal coordinates delta_ij (eqn 2)")

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for i in range(2):
        ax.plot(t, u[:, i], label=f"u_{i + 1}")
    ax.set(xlabel=T, ylabel="joint torque u [N m]")
    ax.legend(); ax.grid(alpha=0.3)
    save(fig, "fig_torques.png", f"Fig {first + 6}: joint torques u = u_s + u_f")

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    early = t <= 0.5
    for i in range(2):
        ax.plot(t[early], u_f[early, i], label=f"u_f,{i + 1}")
    ax.set(xlabel=T, ylabel="fast torque u_f [N m]")
    ax.legend(); ax.grid(alpha=0.3)
    save(fig, "fig_fast_torque.png", f"Fig {first + 7}: fast torque u_f, first 0.5 s")
    return figs
