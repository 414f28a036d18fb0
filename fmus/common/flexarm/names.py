"""The parameters of the arm and of the controller by the names the FMUs and the command
line use (``EI[1]``, ``m_h[2]``, ``k_P``, ``p_goal[1]``, ...), below the FMI layer, so that
the design command (:mod:`flexarm.design.cli`) takes the names ``--set`` takes.

- :data:`ARM_NAMES`, :data:`CONTROLLER_NAMES`: name -> :class:`Name` (the dataclass field,
  its type, unit and range, read from the field as flexarm_fmi.tables reads them);
  tests/test_names.py holds them equal to the FMUs' tables;
- :data:`PAIRS`: one name for a quantity the two FMUs name differently (``env.k_e``: the
  plant's contact stiffness k_e and the controller's assumed k_e_nominal);
- :func:`arm_params`, :func:`trajectory`, :func:`controller_params`: a mapping name ->
  value to the dataclasses (flexarm_fmi.convert builds on these);
- :func:`parse_value`, :func:`check_value`, :func:`unknown_name`, :func:`malformed`: the
  one-line messages of ``--set`` (the orchestrator's and the design's).
"""
from __future__ import annotations

import difflib
import math
import re
from dataclasses import fields
from typing import Dict, Iterable, Mapping, NamedTuple, Optional

from .control import ControllerParams
from .params import ArmParams, LinkParams, field_range
from .trajectory import Trajectory

__all__ = ["Name", "ARM_NAMES", "CONTROLLER_NAMES", "PAIRS", "arm_values",
           "controller_values", "arm_params", "trajectory", "controller_params",
           "parse_value", "check_value", "range_text", "suggest", "unknown_name", "malformed"]

Values = Mapping[str, object]


class Name(NamedTuple):
    """One named parameter: ``owner`` (the dataclass), ``field`` of it, ``index`` into a
    tuple field (None for a scalar), ``link`` (0, 1: a LinkParams field of that link),
    ``type`` ('Real', 'Integer', 'Boolean'), unit, lo, hi, lo_open (the field's range)."""
    owner: type
    field: str
    index: Optional[int]
    link: Optional[int]
    type: str
    unit: str
    lo: Optional[float]
    hi: Optional[float]
    lo_open: bool


def _name(owner, fld, index=None, link=None, type_="Real") -> Name:
    r = field_range(owner, fld)
    return Name(owner, fld, index, link, type_, r.unit, r.lo, r.hi, r.lo_open)


def _arm_names() -> Dict[str, Name]:
    out = {}
    for sym, fld in (("l", "length"), ("rho", "rho"), ("EI", "EI")):
        for i in (0, 1):
            out[f"{sym}[{i + 1}]"] = _name(LinkParams, fld, link=i)
    for k in range(4):                       # D: delta11 delta12 delta21 delta22
        out[f"D[{k + 1}]"] = _name(LinkParams, "damping", k % 2, k // 2)
    for sym in ("m_h", "J_h"):
        for i in (1, 2):
            out[f"{sym}[{i}]"] = _name(ArmParams, f"{sym}{i}")
    for fld in ("J_h2_rotor", "m_p", "J_p", "J_modes_1"):
        out[fld] = _name(ArmParams, fld)
    out["J_modes_1_computed"] = Name(ArmParams, "J_modes_1", None, None, "Boolean", "",
                                     None, None, False)
    out["g0"] = _name(ArmParams, "g0")
    return out


def _controller_names() -> Dict[str, Name]:
    out = {"scheme": _name(ControllerParams, "scheme", type_="Integer"),
           "fast_control": Name(ControllerParams, "fast_control", None, None, "Boolean",
                                "", None, None, False)}
    for k in ("k_P", "k_D", "k_F", "k_I", "k_A", "k_V", "T_s"):
        out[k] = _name(ControllerParams, k)
    for f in fields(Trajectory):
        if isinstance(f.default, tuple):
            for i in (0, 1):
                out[f"{f.name}[{i + 1}]"] = _name(Trajectory, f.name, i)
        else:
            out[f.name] = _name(Trajectory, f.name)
    for k in ("q_z", "q_dz", "r"):
        out[k] = _name(ControllerParams, k)
    out["z_s_at_state"] = Name(ControllerParams, "z_s_at_state", None, None, "Boolean", "",
                               None, None, False)
    for i in (0, 1):
        out[f"tau_max[{i + 1}]"] = _name(ControllerParams, "tau_max", i)
    for k in ("u_f_share", "k_e_nominal", "tau_w", "tau_v", "k_It"):
        out[k] = _name(ControllerParams, k)
    out["bumpless"] = Name(ControllerParams, "bumpless", None, None, "Boolean", "", None,
                           None, False)
    return out


#: the arm's physical parameters (both FMUs; ``arm.NAME``), by name
ARM_NAMES: Dict[str, Name] = _arm_names()
#: the controller's own parameters (the FMU's table less the arm and the fast-gain
#: choice fast_gains, K1[i,j], K2[i,j]), by name
CONTROLLER_NAMES: Dict[str, Name] = _controller_names()
#: names that set a quantity the two FMUs name differently: group.name -> {FMU: name}
PAIRS: Dict[str, Dict[str, str]] = {"env.k_e": {"plant": "k_e", "controller": "k_e_nominal"}}


def _get(obj, nm: Name):
    if nm.link is not None:
        obj = obj.links[nm.link]
    if nm.owner is Trajectory:
        obj = obj.trajectory
    v = getattr(obj, nm.field)
    if nm.type == "Boolean" and nm.field == "J_modes_1":
        return v is None
    return v[nm.index] if nm.index is not None else v


def arm_values(arm: ArmParams) -> Dict[str, object]:
    """name -> value of ``arm`` (the first two modes' damping of each link in D[1..4]);
    :func:`arm_params` inverts it."""
    out = {n: _get(arm, nm) for n, nm in ARM_NAMES.items()}
    if arm.J_modes_1 is None:
        out["J_modes_1"] = field_range(ArmParams, "J_modes_1").default
    return out


def controller_values(prm: ControllerParams) -> Dict[str, object]:
    """name -> value of ``prm`` for :data:`CONTROLLER_NAMES`."""
    return {n: _get(prm, nm) for n, nm in CONTROLLER_NAMES.items()}


def _vec(values: Values, name: str, n: int):
    return tuple(float(values[f"{name}[{i}]"]) for i in range(1, n + 1))


def arm_params(values: Values, n_modes: int = 2) -> ArmParams:
    """ArmParams from the values of :data:`ARM_NAMES` with ``n_modes`` modes per link
    (D[1..4] damp the first two of each link, the others undamped)."""
    l, rho, EI, D = (_vec(values, k, n) for k, n in (("l", 2), ("rho", 2), ("EI", 2),
                                                       ("D", 4)))
    m_h, J_h = _vec(values, "m_h", 2), _vec(values, "J_h", 2)
    links = [LinkParams(length=l[i], rho=rho[i], EI=EI[i], n_modes=n_modes,
                        damping=D[2 * i:2 * i + 2] + (0.0,) * (n_modes - 2)) for i in (0, 1)]
    return ArmParams(link1=links[0], link2=links[1], m_h1=m_h[0], m_h2=m_h[1], J_h1=J_h[0],
                     J_h2=J_h[1], J_h2_rotor=float(values["J_h2_rotor"]),
                     m_p=float(values["m_p"]), J_p=float(values["J_p"]),
                     J_modes_1=None if values["J_modes_1_computed"]
                     else float(values["J_modes_1"]),
                     g0=float(values["g0"]))


def trajectory(values: Values) -> Trajectory:
    """The set points p_d, f_d of the controller's values (quintics, eqns 27-31)."""
    return Trajectory(p_start=_vec(values, "p_start", 2), p_goal=_vec(values, "p_goal", 2),
                      t_move=float(values["t_move"]), f_goal=_vec(values, "f_goal", 2),
                      t_force=float(values["t_force"]))


def controller_params(values: Values, **extra) -> ControllerParams:
    """ControllerParams from the values of :data:`CONTROLLER_NAMES`; ``extra`` gives the
    other fields (fast_gains, K1, K2)."""
    return ControllerParams(
        scheme=int(values["scheme"]), fast_control=bool(values["fast_control"]),
        **{k: float(values[k]) for k in ("k_P", "k_D", "k_F", "k_I", "k_A", "k_V", "T_s",
                                         "q_z", "q_dz", "r")},
        trajectory=trajectory(values), z_s_at_state=bool(values["z_s_at_state"]),
        tau_max=_vec(values, "tau_max", 2), k_e_nominal=float(values["k_e_nominal"]),
        tau_w=float(values["tau_w"]), tau_v=float(values["tau_v"]),
        u_f_share=float(values["u_f_share"]), k_It=float(values["k_It"]),
        bumpless=bool(values["bumpless"]), **extra)


# --- the one-line messages of --set ----------------------------------------------------

def parse_value(type_name: str, name: str, raw):
    """A value for a variable of type 'Real', 'Integer' or 'Boolean' (Boolean:
    true/false/1/0); ValueError naming the variable when ``raw`` does not fit."""
    if type_name == "Boolean":
        s = str(raw).strip().lower()
        if s not in ("1", "0", "true", "false"):
            raise ValueError(f"{name} = {raw!r} is not a Boolean (true/false/1/0)")
        return s in ("1", "true")
    try:
        x = float(raw)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {raw!r} is not a number") from None
    if type_name == "Integer":
        if x != int(x):
            raise ValueError(f"{name} = {raw!r} is not an integer")
        return int(x)
    return x


def range_text(lo, hi, lo_open: bool = False, boolean: bool = False) -> str:
    """A range as text, '[0.0, inf)' or '(0.0, 0.1]' ('{false, true}' for a Boolean)."""
    if boolean:
        return "{false, true}"
    return (("(" if lo_open or lo is None else "[") + ("-inf" if lo is None else repr(lo))
            + ", " + ("inf" if hi is None else repr(hi)) + ("]" if hi is not None else ")"))


def check_value(name: str, nm: Name, raw):
    """The value of ``raw`` for the parameter ``name`` (:class:`Name` ``nm``), or
    ValueError with the message the FMU tables' range check gives."""
    v = parse_value(nm.type, name, raw)
    x = float(v)
    bad = nm.type == "Real" and not math.isfinite(x)
    if nm.lo is not None:
        bad = bad or (x <= nm.lo if nm.lo_open else x < nm.lo)
    if nm.hi is not None:
        bad = bad or x > nm.hi
    if bad:
        raise ValueError(f"{name} = {v!r} is outside the valid range "
                         f"{range_text(nm.lo, nm.hi, nm.lo_open)}")
    return v


def suggest(name: str, known: Iterable[str]) -> list:
    """Near names of ``name`` among ``known``: EI_1 -> EI[1], EI -> EI[1], EI[2], close
    spellings."""
    known = sorted(known)
    cands = []
    m = re.fullmatch(r"(.+?)_?(\d)(?:_?(\d))?", name)
    if m:
        cands.append(f"{m.group(1)}[{','.join(g for g in m.groups()[1:] if g)}]")
    cands += [k for k in known if k.startswith(name + "[")]
    cands += difflib.get_close_matches(name, known, n=3, cutoff=0.6)
    return [c for i, c in enumerate(cands) if c in known and c not in cands[:i]]


def _owner(group: str) -> str:
    return "the arm's physical parameters" if group == "arm" else f"a {group} parameter"


def unknown_name(flag: str, item: str, target: str, name: str,
                 groups: Mapping[str, Iterable[str]], listing: str) -> str:
    """The one line for ``item`` (``target.name=...``) naming no parameter of ``target``:
    where the name belongs if another group has it (k_e is a plant parameter; the
    controller's is k_e_nominal, or env.k_e for both), else near names.  ``groups``:
    group -> its names; ``listing``: the command that lists them (``flexarm params``; the
    group is appended)."""
    what = ("arm has no physical parameter" if target == "arm" else
            "environment has no parameter" if target == "env" else f"{target} has no parameter")
    hint = ""
    for both, names in PAIRS.items():
        for g, n in names.items():
            if n == name and g != target and target in names:
                hint = (f" ({name} is a {g} parameter; the {target}'s is {names[target]}, "
                        f"or {both} for both)")
    if not hint:
        where = [g for g, names in groups.items() if g not in (target, "env")
                 and name in set(names)]
        if where:
            hint = f" ({name} is {_owner(where[0])}: {where[0]}.{name})"
    if not hint:
        near = suggest(name, groups[target])
        hint = f" (did you mean {' or '.join(near)}?)" if near else ""
    listing += f" {target}" if target != "env" else ""
    return f"{flag} {item!r}: the {what} '{name}'{hint}; list them with '{listing}'"


def malformed(flag: str, item: str, groups: Mapping[str, Iterable[str]]) -> str:
    """The one line for an ``item`` that is not GROUP.NAME=VALUE; a bare NAME=VALUE gets
    the groups that have NAME."""
    forms = [f"{g}.NAME=VALUE" for g in groups if g != "env"] + \
        [p + "=VALUE" for p in PAIRS if p.split(".")[0] in groups]
    name = item.partition("=")[0]
    where = [f"{g}.{name}" for g, names in groups.items() if name in set(names)]
    hint = f" (did you mean {' or '.join(where)}?)" if where else ""
    return f"{flag} {item!r}: expected {', '.join(forms[:-1])} or {forms[-1]}{hint}"
