"""Host mistakes and hostile inputs, through the C host (tests/c_host/fmi2_host.c:
dlopen, clean environment, no LD_PRELOAD) and through fmpy (tests/fmi_script.py), with
the FMUs extracted into a folder whose name has a space, '#', '+' and a non-ASCII
letter.  Each case gives the status every call must return (0 OK, 2 Discard, 3 Error;
-1: no instance) and a text the log must contain.  The process must end normally (exit
status 0) in every case.

Where isolation is not the point, one process per host and FMU runs every case in turn
(the hosts' ``case`` command frees the previous instance and splits the log), and each
case is still its own test reading its part of that batch.  The cases in ISOLATED run
in a fresh process each: the first instantiation in a process, and how a process ends
after a normal run, a discarded step, an error with a state left allocated, and a
resume in another process.

The FMI 3.0 builds (the same core, tables and slaves) run a representative subset of
the cases, SUBSET3, and the cases of FMI 3.0 alone, CASES3, through
tests/c_host/fmi3_host.c and fmpy's FMU3Slave (tests/fmi3_script.py): a script's
``{x[i]}`` is then the whole array x (``VR*N``: a set gives every element the value,
which is what these cases need), ``setup T`` gives the start time of
fmi3EnterInitializationMode, and the expected texts name the FMI 3.0 calls, states and
types (:func:`_text3`).  The rest of the cases exercise the same core code through the
FMI 2.0 entry points.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent

pytestmark = pytest.mark.integration

INIT = "inst\nsetup 0\nenter\nexit\n"
OK4 = [0, 0, 0, 0]

#: per FMU: a fixed Real parameter with a good and a bad value, an input, an output, a
#: Boolean parameter, a calculated parameter (or None), an Integer parameter (or None)
NAMES = {
    "plant": dict(param="k_e", good="100", bad="-5", range="[0.0, inf)", inp="tau[1]",
                  out="p[1]", boolean="static_start", calc="k[1]", integer=None),
    "controller": dict(param="T_s", good="0.002", bad="0.5", range="[0.0001, 0.1]",
                       inp="theta[1]", out="tau[1]", boolean="fast_control", calc=None,
                       integer="scheme"),
}

# (id, FMUs, script, expected statuses, text in the log)
CASES = [
    ("happy_path", "both", INIT + "step 0 0.001\nstep 0.001 0.001\ngetr {out}\nterm\nfree\n",
     OK4 + [0, 0, 0, 0, 0], None),
    # ---- the state machine
    ("doStep_before_initialization", "both", "inst\nstep 0 0.001\nterm\nfree\n", [0, 3, 0, 0],
     "fmi2DoStep is not allowed in state Instantiated"),
    ("doStep_in_initialization_mode_then_reset", "both",
     "inst\nsetup 0\nenter\nstep 0 0.001\nreset\nsetup 0\nenter\nexit\nstep 0 0.001\n",
     [0, 0, 0, 3, 0, 0, 0, 0, 0], "fmi2DoStep is not allowed in state InitializationMode"),
    ("doStep_after_terminate", "both", INIT + "term\nstep 0 0.001\nfree\n", OK4 + [0, 3, 0],
     "fmi2DoStep is not allowed in state Terminated"),
    ("getReal_before_initialization", "both", "inst\ngetr {out}\n", [0, 3],
     "fmi2GetReal is not allowed in state Instantiated"),
    ("exitInitializationMode_twice", "both", INIT + "exit\n", OK4 + [3],
     "fmi2ExitInitializationMode is not allowed in state StepComplete"),
    ("terminate_twice", "both", INIT + "term\nterm\n", OK4 + [0, 3],
     "fmi2Terminate is not allowed in state Terminated"),
    ("setupExperiment_after_initialization", "both", INIT + "setup 0\n", OK4 + [3],
     "fmi2SetupExperiment is not allowed"),
    ("instantiate_with_a_wrong_GUID", "both", "inst_guid {{0000}}\nstep 0 1\n", [3, -1],
     "does not match this FMU's"),
    ("instantiate_for_model_exchange", "both", "inst_me\n", [3], "co-simulation only"),
    # ---- value references, types, causality, variability, ranges
    ("setReal_unknown_value_reference", "both", "inst\nsetr 99999 1\n", [0, 3],
     "unknown value reference 99999"),
    ("getReal_unknown_value_reference", "both", INIT + "getr 99999\n", OK4 + [3],
     "unknown value reference 99999"),
    ("setReal_on_a_Boolean", "both", "inst\nsetr {boolean} 1\n", [0, 3],
     "is a Boolean variable, not Real"),
    ("setInteger_on_a_Real", "both", "inst\nseti {param} 1\n", [0, 3],
     "is a Real variable, not Integer"),
    ("setReal_on_an_output", "both", "inst\nsetr {out} 1\n", [0, 3],
     "computed by the FMU and cannot be set"),
    ("setReal_on_a_calculated_parameter", "plant", "inst\nsetr {calc} 1\n", [0, 3],
     "computed by the FMU and cannot be set"),
    ("fixed_parameter_after_initialization", "both", INIT + "setr {param} {good}\n",
     OK4 + [3], "is a fixed parameter: set it before fmi2ExitInitializationMode"),
    ("parameter_out_of_range", "both", "inst\nsetr {param} {bad}\n", [0, 3],
     "outside the valid range {range}"),
    ("parameter_nan", "both", "inst\nsetr {param} nan\n", [0, 3], "outside the valid range"),
    ("input_nan", "both", INIT + "setr {inp} nan\n", OK4 + [3], "outside the valid range"),
    ("input_inf", "both", INIT + "setr {inp} inf\n", OK4 + [3], "outside the valid range"),
    ("Integer_out_of_range", "controller", "inst\nseti {integer} 3\n", [0, 3],
     "scheme = 3 is outside the valid range [1, 2]"),
    ("T_s_below_its_bound", "controller", "inst\nsetr {T_s} 1e-9\n", [0, 3],
     "T_s = 1e-09 is outside the valid range [0.0001, 0.1]"),
    ("h_int_below_its_bound", "plant", "inst\nsetr {h_int} 1e-12\n", [0, 3],
     "h_int = 1e-12 is outside the valid range [1e-06, 0.1]"),
    ("h_int_too_large_for_RK4", "plant", "inst\nsetr {h_int} 0.05\nsetup 0\nenter\nexit\n",
     [0, 0, 0, 0, 3], "too large for the fastest mode"),
    ("link_length_1e300", "both", "inst\nsetr {l[1]} 1e300\nsetup 0\nenter\nexit\nterm\nfree\n",
     [0, 0, 0, 0, 3, 0, 0], "invalid parameters"),
    ("link_length_1e-300", "both", "inst\nsetr {l[1]} 1e-300\nsetup 0\nenter\nexit\n",
     [0, 0, 0, 0, 3], "invalid parameters"),
    ("start_beyond_reach", "plant", "inst\nsetr {p_start[1]} 5\nsetr {p_start[2]} 5\nsetup 0\n"
     "enter\nexit\n", [0, 0, 0, 0, 0, 3], "outside the workspace"),
    ("goal_beyond_reach", "controller", "inst\nsetr {p_goal[1]} 5\nsetr {p_goal[2]} 5\nsetup 0\n"
     "enter\nexit\n", [0, 0, 0, 0, 0, 3], "p_goal = [5.0, 5.0]"),
    ("force_goal_beyond_reach_on_the_assumed_plane", "controller",
     "inst\nsetr {f_goal[1]} 30\nsetup 0\nenter\nexit\n", [0, 0, 0, 0, 3],
     "k_e_nominal = 50 N/m), the task's static equilibrium at 0% of the path (tip at "
     "(1.15, -0.55) m pressing 30 N) does not exist: beyond the arm's reach"),
    # ---- doStep arguments
    ("step_size_zero", "both", INIT + "step 0 0\n", OK4 + [3],
     "communicationStepSize = 0.0 must be finite and > 0"),
    ("step_size_negative", "both", INIT + "step 0 -0.001\n", OK4 + [3], "must be finite and > 0"),
    ("step_size_nan", "both", INIT + "step 0 nan\n", OK4 + [3], "must be finite and > 0"),
    ("step_size_inf", "both", INIT + "step 0 inf\n", OK4 + [3], "must be finite and > 0"),
    ("step_size_1e300", "both", INIT + "step 0 1e300\n", OK4 + [3], "per doStep"),
    ("step_size_1e7", "both", INIT + "step 0 1e7\n", OK4 + [3], "per doStep"),
    ("start_beyond_2_52_samples", "controller", "inst\nsetup 3e13\nenter\nexit\n"
     "step 3e13 0.005\n", OK4 + [3], "beyond 2^52 samples the sample count is not exact"),
    ("communication_point_jumps_forward", "both", INIT + "step 1e7 0.001\n", OK4 + [3],
     "= 10000000.0 is not the FMU's time 0.0"),
    ("communication_point_goes_back", "both",
     INIT + "step 0 0.001\nstep 0.001 0.001\nstep 0 0.001\n", OK4 + [0, 0, 3],
     "is not the FMU's time 0.002"),
    ("communication_point_nan", "both", INIT + "step nan 0.001\n", OK4 + [3],
     "is not the FMU's time"),
    ("diverging_plant_is_discarded", "plant",
     INIT + "setr {tau[1]} 1e12\nstep 0 0.001\nrstatus\ngetr {theta[1]}\nstep 0.001 0.001\n"
     "term\nfree\n", OK4 + [0, 2, 0, 0, 3, 0, 0], "the simulation diverged"),
    # ---- FMU states
    ("state_round_trip", "both", INIT + "step 0 0.001\ngets\nser\ndeser\nsets\nstep 0.001 0.001\n"
     "getr {out}\n", OK4 + [0] * 7, None),
    ("state_corrupted", "both", INIT + "gets\nser\nmangle flip\ndeser\n", OK4 + [0, 0, 0, 3],
     "checksum does not match"),
    ("state_truncated", "both", INIT + "gets\nser\nmangle truncate\ndeser\n", OK4 + [0, 0, 0, 3],
     "not a valid state"),
    ("state_padded", "both", INIT + "gets\nser\nmangle grow\ndeser\n", OK4 + [0, 0, 0, 3],
     "its length does not match"),
    ("state_empty", "both", INIT + "gets\nser\nmangle empty\ndeser\n", OK4 + [0, 0, 0, 3],
     "too short"),
    ("state_garbage", "both", INIT + "mangle garbage\ndeser\n", OK4 + [0, 3],
     "not a flexarm FMU state"),
    ("state_of_the_other_FMU", "both", INIT + "load {foreign}\ndeser\n", OK4 + [0, 3],
     "saved by another FMU"),
    ("setFMUstate_with_a_foreign_pointer", "both", INIT + "sets_bogus\n", OK4 + [3],
     "not a state of this instance"),
    ("freeFMUstate_with_a_foreign_pointer", "both", INIT + "frees_bogus\n", OK4 + [3],
     "not a state of this instance"),
    ("freeFMUstate_twice", "both", INIT + "gets\nfrees\nfrees_stale\nfree\n",
     OK4 + [0, 0, 3, 0], "not a state of this instance"),
    ("restore_a_state_after_fmi2Error", "both",
     INIT + "step 0 0.001\ngets\nstep 0.001 0.001\nstep 5 0.001\nsets\nstep 0.001 0.001\n",
     OK4 + [0, 0, 0, 3, 0, 0], "is not the FMU's time"),
    ("getFMUstate_in_Instantiated_then_restore", "both",
     "inst\ngets\nsetr {param} {good}\nsets\nsetup 0\nenter\nexit\nstep 0 0.001\nterm\n",
     [0] * 9, None),
    ("getFMUstate_in_initialization_mode_then_restore", "both",
     "inst\nsetup 0\nenter\ngets\nexit\nstep 0 0.001\nsets\nexit\nstep 0 0.001\n",
     [0] * 9, None),
    ("getFMUstate_in_Error_resumes_in_StepComplete", "both",
     INIT + "step 0 0.001\nstep 5 0.001\ngets\nsets\nstep 0.001 0.001\n",
     OK4 + [0, 3, 0, 0, 0], "is not the FMU's time"),
    ("getFMUstate_in_Error_before_initialization_ended", "both",
     "inst\nsetup 0\nenter\nstep 0 0.001\ngets\nsets\nexit\nstep 0 0.001\n",
     [0, 0, 0, 3, 0, 0, 0, 0], "fmi2DoStep is not allowed in state InitializationMode"),
    ("getFMUstate_after_terminate", "both",
     INIT + "step 0 0.001\nterm\ngets\nsets\nstep 0.001 0.001\nterm\n", OK4 + [0] * 6, None),
    ("getFMUstate_twice_into_the_same_state", "both", INIT + "gets\ngets\nfrees\n",
     OK4 + [0] * 3, None),
    ("state_forged_parameter_out_of_range", "both",
     INIT + "gets\nser\nmangle forge_f64 {@l[1]} -1\ndeser\n", OK4 + [0, 0, 0, 3],
     "l[1] = -1.0 is outside the valid range"),
    ("state_forged_huge_modes_per_link", "plant",
     INIT + "gets\nser\nmangle forge_i32 {@modes_per_link} 100000000\ndeser\n",
     OK4 + [0, 0, 0, 3], "modes_per_link = 100000000 is outside the valid range"),
    ("state_forged_nan_output", "plant",
     INIT + "gets\nser\nmangle forge_f64 {@p[1]} nan\ndeser\n", OK4 + [0, 0, 0, 3],
     "p[1] = nan is not finite"),
    ("state_forged_nan_output_of_the_controller", "controller",
     INIT + "gets\nser\nmangle forge_f64 {@tau[1]} nan\ndeser\n", OK4 + [0, 0, 0, 3],
     "tau[1] = nan is not finite"),
    ("state_refused_by_the_slave_keeps_the_previous_values", "plant",
     INIT + "step 0 0.001\ngets\nser\nmangle forge_i32 {@modes_per_link} 3\ndeser\n"
     "sets\ngetr {theta[1]}\nstep 0.001 0.001\n", OK4 + [0, 0, 0, 0, 0, 3, 0, 3],
     "the instance keeps its previous values"),
    ("failed_deserialize_leaves_the_state_valid", "both",
     INIT + "step 0 0.001\ngets\nser\nmangle flip\ndeser\nsets\nstep 0.001 0.001\n",
     OK4 + [0, 0, 0, 0, 3, 0, 0], "checksum does not match"),
    ("resume_from_a_saved_state_in_a_new_instance", "both",
     "inst\nload {saved}\ndeser\nsets\nstep 0.004 0.001\ngetr {out}\n", [0] * 6, None),
]


#: the cases also run against the FMI 3.0 builds (the module's docstring): every kind of
#: misuse (state machine, value references and types, ranges, step arguments, the
#: communication point, a discarded step, FMU states and their serialization, forged
#: and refused states, a resume in a new process)
SUBSET3 = {
    "doStep_before_initialization", "doStep_in_initialization_mode_then_reset",
    "doStep_after_terminate", "getReal_before_initialization", "exitInitializationMode_twice",
    "terminate_twice", "instantiate_with_a_wrong_GUID", "setReal_unknown_value_reference",
    "setReal_on_a_Boolean", "setInteger_on_a_Real", "setReal_on_an_output",
    "fixed_parameter_after_initialization", "parameter_out_of_range", "input_nan",
    "Integer_out_of_range", "link_length_1e300", "start_beyond_reach", "step_size_zero",
    "step_size_1e300", "communication_point_goes_back", "diverging_plant_is_discarded",
    "state_round_trip", "state_truncated", "state_of_the_other_FMU",
    "setFMUstate_with_a_foreign_pointer", "freeFMUstate_twice",
    "restore_a_state_after_fmi2Error", "getFMUstate_in_initialization_mode_then_restore",
    "getFMUstate_in_Error_resumes_in_StepComplete", "state_forged_parameter_out_of_range",
    "state_refused_by_the_slave_keeps_the_previous_values",
    "resume_from_a_saved_state_in_a_new_instance",
}

#: cases of FMI 3.0 alone (the same form as CASES; run by the FMI 3.0 hosts only)
CASES3 = [
    ("nValues_of_an_array_short", "both", INIT + "getr {out_head}\n", OK4 + [3],
     "nValues = 1, but the 1 variables have 2 values"),
    ("an_array_element_is_no_value_reference", "both", "inst\nsetr {out_second} 1\n",
     [0, 3], "unknown value reference"),
    ("Float32_on_a_Float64", "both", INIT + "getf32 {param}\n", OK4 + [3],
     "is a Float64 variable, not Float32"),
    ("time_cannot_be_set", "both", "inst\nsetr {time} 1\n", [0, 3],
     "is the independent variable time"),
    ("configuration_mode_refused", "both", "inst\nconfig\n", [0, 3],
     "has no structural parameters"),
    ("event_mode_without_eventModeUsed", "controller", INIT + "event\n", OK4 + [3],
     "the instance was created with eventModeUsed = false"),
    ("eventModeUsed_on_the_plant", "plant", "inst_em\n", [3],
     "has no Event Mode (hasEventMode = false"),
    ("event_mode_samples_at_the_tick", "controller",
     "inst_em\nsetup 0\nenter\ninterval {sample}\nexit\nupdate\nstepmode\nstep 0 0.005\n"
     "event\nsetclock {sample}\nupdate\nstepmode\nstep 0.005 0.002\n",
     [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], None),
    ("clock_set_off_the_tick", "controller",
     "inst_em\nsetup 0\nenter\nexit\nupdate\nstepmode\nstep 0 0.002\nevent\n"
     "setclock {sample}\n", [0, 0, 0, 0, 0, 0, 0, 0, 3], "ticks at t_k = k T_s only"),
    ("doStep_in_event_mode", "controller", "inst_em\nsetup 0\nenter\nexit\nstep 0 0.005\n",
     [0, 0, 0, 0, 3], "fmi3DoStep is not allowed in state EventMode"),
]


def _text3(text):
    """An expected FMI 2.0 text in FMI 3.0's names."""
    for a, b in (("fmi2", "fmi3"), ("GetReal", "GetFloat64"), ("SetReal", "SetFloat64"),
                 ("state StepComplete", "state StepMode"),
                 ("variable, not Real", "variable, not Float64"),
                 ("is a Real variable, not Integer", "is a Float64 variable, not Int32")):
        text = text.replace(a, b)
    return text


#: cases run in a fresh process each (see the module's docstring)
ISOLATED = {"instantiate_with_a_wrong_GUID", "instantiate_for_model_exchange", "happy_path",
            "diverging_plant_is_discarded", "state_corrupted",
            "resume_from_a_saved_state_in_a_new_instance"}


def _edition(request, edition):
    """(C host, extracted FMUs) of an FMI edition (the FMI 3.0 ones built on first use)."""
    if edition == 3:
        return request.getfixturevalue("host3_binary"), request.getfixturevalue("extracted3")
    return request.getfixturevalue("host_binary"), request.getfixturevalue("extracted")


@pytest.fixture(scope="module")
def saved_states(request, run_fmi, tmp_path_factory):
    """saved_states(edition) -> kind -> a serialized state of each FMU at t = 0.004 s
    (made on first use)."""
    done = {}

    def get(edition=2):
        if edition not in done:
            host, extracted = _edition(request, edition)
            d = tmp_path_factory.mktemp(f"states{edition}")
            out = {}
            for kind in ("plant", "controller"):
                path = d / f"{kind}.state"
                st, _, err, rc = run_fmi(host, extracted[kind], INIT + "step 0 0.004\ngets\n"
                                         "ser\nsave " + str(path) + "\n")
                assert rc == 0 and st == OK4 + [0, 0, 0, 0], err
                out[kind] = str(path)
            done[edition] = out
        return done[edition]

    return get


def _applies(which):
    return ("plant", "controller") if which == "both" else (which,)


def _state_offsets(kind, guid):
    """name -> byte offset of the variable's value in a serialized state
    (fmi2_states.c's layout: header, real[], int32[], ...)."""
    from flexarm_fmi import tables

    table = tables.PLANT_TABLE if kind == "plant" else tables.CONTROLLER_TABLE
    head = 8 + 4 + len(guid) + 4 * 8 + 2 * 8 + 4
    n_real = sum(v.type == "Real" for v in table)
    out, k = {}, {"Real": 0, "Integer": 0}
    for v in table:
        store = "Real" if v.type == "Real" else "Integer"
        out["@" + v.name] = str(head + 8 * k["Real"] if store == "Real"
                                else head + 8 * n_real + 4 * k["Integer"])
        k[store] += 1
    return out


def _body(script, kind, fmu, saved_states):
    """The case's script with {name} replaced by the FMU's value reference (or by the
    value NAMES gives), {@name} by the byte offset of its value in a serialized state,
    {foreign}/{saved} by state files, {{ }} by braces."""
    names = dict(fmu[3])
    if "time" in names:                       # FMI 3.0: the tokens CASES3 uses
        out = NAMES[kind]["out"]
        head = names[out].split("*")[0]
        names.update(out_head=head, out_second=str(int(head) + 1))
    other = "controller" if kind == "plant" else "plant"
    subst = {**{k: (str(names[v]) if v in names else v) for k, v in NAMES[kind].items()
                if v is not None}, **{k: str(v) for k, v in names.items()},
             **_state_offsets(kind, fmu[2]),
             "foreign": saved_states[other], "saved": saved_states[kind]}
    body = script.replace("{{", "\x00").replace("}}", "\x01")
    for key in sorted(subst, key=len, reverse=True):
        body = body.replace("{" + key + "}", subst[key])
    return body.replace("\x00", "{").replace("\x01", "}")


def _split(stdout: str, stderr: str):
    """case name -> (statuses, stderr) of a batch's output, split at its ``case`` lines."""
    out, name = {}, None
    for ln in stdout.splitlines():
        tok = ln.split()
        if tok[0] == "case":
            name = tok[2] if len(tok) > 2 else ""
            out[name] = ([], "")
        elif name is not None:
            out[name][0].append(int(tok[1]))
    name = None
    for ln in stderr.splitlines(keepends=True):
        if ln.startswith("--- case "):
            name = ln[len("--- case "):].strip()
        elif name in out:
            out[name] = (out[name][0], out[name][1] + ln)
    return out


def _cases(edition):
    """(id, FMUs, script, statuses, text) of the cases an edition runs."""
    if edition == 2:
        return CASES
    return [c for c in CASES if c[0] in SUBSET3] + CASES3


@pytest.fixture(scope="module")
def batch(request, saved_states):
    """batch(host, kind, edition) -> (case -> (statuses, stderr), exit status, whole
    stderr): every case of the edition not in ISOLATED that applies to the FMU, run in
    one process of that host (run once, on first use)."""
    done = {}

    def get(host, kind, edition=2):
        if (host, kind, edition) not in done:
            host_binary, extracted = _edition(request, edition)
            fmu = extracted[kind]
            script = "".join(f"case {cid}\n"
                             + _body(sc, kind, fmu, saved_states(edition))
                             for cid, which, sc, _, _ in _cases(edition)
                             if cid not in ISOLATED and kind in _applies(which))
            d, model, guid, _ = fmu
            py = "fmi3_script.py" if edition == 3 else "fmi_script.py"
            cmd = ([sys.executable, str(HERE / py), d, model, guid]
                   if host == "fmpy" else [host_binary, d, model, guid])
            env = None if host == "fmpy" else {"PATH": "/usr/bin:/bin"}
            res = subprocess.run(cmd, input=script, capture_output=True, text=True,
                                 timeout=900, env=env)
            done[host, kind, edition] = (_split(res.stdout, res.stderr), res.returncode,
                                         res.stderr)
        return done[host, kind, edition]

    return get


def _params():
    for edition in (2, 3):
        for cid, which, script, expected, text in _cases(edition):
            for kind in _applies(which):
                for host in ("c", "fmpy"):
                    yield pytest.param(cid, kind, host, script, expected, text, edition,
                                       id=f"{cid}-{kind}-{host}" + ("-fmi3" if edition == 3
                                                                    else ""))


@pytest.mark.parametrize("cid,kind,host,script,expected,text,edition", list(_params()))
def test_misuse(cid, kind, host, script, expected, text, edition, request, saved_states,
                run_fmi, batch):
    host_binary, extracted = _edition(request, edition)
    fmu = extracted[kind]
    text = text.format(**NAMES[kind]) if text else None
    if text and edition == 3:
        text = _text3(text)
    if cid in ISOLATED:
        body = _body(script, kind, fmu, saved_states(edition))
        statuses, _, err, rc = run_fmi(host_binary if host == "c" else "fmpy", fmu, body)
    else:
        cases, rc, log = batch(host, kind, edition)
        assert cid in cases, f"the batch (exit status {rc}) never reached this case:\n{log}"
        statuses, err = cases[cid]
    assert rc == 0, f"the host process ended with {rc}:\n{err}"
    assert statuses == expected, err
    if text:
        assert text in err, err


def test_outputs_in_initialization_mode_follow_the_parameters(host_binary, extracted, run_fmi):
    """Outputs and calculated parameters read in Initialization Mode reflect the
    parameters set so far (masters that exchange values during initialization)."""
    vr = extracted["plant"][3]
    st, vals, err, rc = run_fmi(host_binary, extracted["plant"],
                                   f"inst\nsetr {vr['p_start[2]']} -0.6\nsetr {vr['EI[1]']} 20\n"
                                   f"setup 0\nenter\ngetr {vr['p[2]']} {vr['k[1]']}\n"
                                   f"setr {vr['EI[1]']} 10\ngetr {vr['k[1]']}\n")
    assert rc == 0 and st == [0] * 8, err
    p2, k1_stiff = map(float, vals[5])
    assert abs(p2 + 0.6) < 1e-9
    assert abs(float(vals[7][0]) - 38.787) < 1e-3 and k1_stiff > 70.0
    vr = extracted["controller"][3]
    st, vals, err, rc = run_fmi(host_binary, extracted["controller"],
                                   f"inst\nsetr {vr['p_start[2]']} -0.6\nsetup 0\nenter\n"
                                   f"getr {vr['p_d[2]']}\n")
    assert rc == 0 and st == [0] * 5 and float(vals[4][0]) == -0.6, err


@pytest.mark.parametrize("kind", ["plant", "controller"])
def test_declared_bounds_are_the_ones_enforced(kind, host_binary, extracted, plant_fmu,
                                               controller_fmu):
    """Every parameter with a min or max in the FMU's modelDescription.xml: the FMU
    accepts the bound itself and the value just inside it, and refuses the value just
    outside it (fmi2Error): the declared bounds are exactly what the FMU accepts (a range
    open at 0 declares min = 5e-324); the Python model (the dataclasses behind the
    adapters) refuses the same outside Real values.  One C-host process per FMU."""
    import math
    from xml.etree import ElementTree as ET
    import zipfile

    from flexarm_fmi import convert as cv, tables

    path = plant_fmu if kind == "plant" else controller_fmu
    root = ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
    fmu = extracted[kind]
    probes, script = [], []
    for vr, sv in enumerate(root.iter("ScalarVariable")):
        typ = sv[0]
        if sv.get("causality") != "parameter" or typ.tag not in ("Real", "Integer"):
            continue
        name, cmd = sv.get("name"), "setr" if typ.tag == "Real" else "seti"
        for side, key in ((-1, "min"), (1, "max")):
            if typ.get(key) is None or typ.get(key) in ("inf", "-inf"):
                continue
            bound = float(typ.get(key)) if typ.tag == "Real" else int(typ.get(key))
            step = (lambda b, d: math.nextafter(b, d * math.inf)) if typ.tag == "Real" \
                else (lambda b, d: b + d)
            for what, value in (("inside", step(bound, -side)), ("bound", bound),
                                ("outside", step(bound, side))):
                probes.append((name, key, what, value))
                script.append(f"case {len(probes) - 1}\ninst\n{cmd} {vr} {value!r}\n")
    assert len(probes) >= 3 * 25 if kind == "plant" else len(probes) >= 3 * 20
    res = subprocess.run([host_binary, fmu[0], fmu[1], fmu[2]], input="".join(script),
                         capture_output=True, text=True, timeout=600,
                         env={"PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr
    cases = _split(res.stdout, res.stderr)
    table = tables.PLANT_TABLE if kind == "plant" else tables.CONTROLLER_TABLE
    base = {v.name: v.start for v in table}
    convert = (lambda v: (cv.arm_params(v), cv.contact_params(v))) \
        if kind == "plant" else (lambda v: (cv.arm_params(v), cv.controller_params(v)))
    wrong = []
    for i, (name, key, what, value) in enumerate(probes):
        st, err = cases[str(i)]
        expect = 3 if what == "outside" else 0           # FMI's min and max are inclusive
        if st[1] != expect:
            wrong.append(f"{name} = {value!r} ({what} {key}): status {st[1]}\n{err}")
        # h_int and zeta_unmodelled are the adapter's alone; Integers are mapped by the
        # tables (fast_gains = 6 there is a KeyError, not a ValueError)
        if what == "outside" and isinstance(value, float) \
                and name not in ("h_int", "zeta_unmodelled"):
            try:
                convert(dict(base, **{name: value}))
                wrong.append(f"{name} = {value!r}: accepted by the Python model")
            except ValueError:
                pass
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("host", ["c", "fmpy"])
def test_a_refused_restore_keeps_the_values_and_a_state_before_initialization_restores_them(
        host, host_binary, extracted, run_fmi):
    """Two-phase restore: a state whose values are valid but whose internal state does
    not fit the model they make (modes_per_link forged 2 -> 3) is refused and the
    outputs are those before the call; a state taken in Instantiated brings back the
    parameters of then (the state machine too: initialization follows)."""
    fmu = extracted["plant"]
    vr = fmu[3]
    off = _state_offsets("plant", fmu[2])["@modes_per_link"]
    h = host_binary if host == "c" else "fmpy"
    st, vals, err, rc = run_fmi(h, fmu, INIT + f"step 0 0.01\ngetr {vr['theta[1]']} "
                                f"{vr['p[2]']}\ngets\nser\nmangle forge_i32 {off} 3\ndeser\n"
                                f"sets\ngetr {vr['theta[1]']} {vr['p[2]']}\n")
    assert rc == 0 and st == OK4 + [0, 0, 0, 0, 0, 0, 3, 0], err
    assert vals[5] == vals[11] and float(vals[5][0]) != 0.0, (vals[5], vals[11])
    st, vals, err, rc = run_fmi(h, fmu, f"inst\ngets\nsetr {vr['k_e']} 77\nsets\nsetup 0\n"
                                f"enter\ngetr {vr['k_e']}\nexit\nstep 0 0.001\n")
    assert rc == 0 and st == [0] * 9, err
    assert float(vals[6][0]) == 50.0, vals[6]            # the start value, not 77
