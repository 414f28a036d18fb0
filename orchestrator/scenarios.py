"""The paper's case studies (section 6) as FMU parameter sets, by FMI variable name.

Parameter values come from flexarm.presets (one source for the FMUs, the in-process
reference and the tests).  Overrides use the CLI form ``plant.k_e=100`` /
``controller.k_P=50``.
"""
from __future__ import annotations

from typing import Dict, Iterable, Tuple

from flexarm_fmi.tables import CONTROLLER_TABLE, PLANT_TABLE
from flexarm.cases import scheme_defaults

__all__ = ["CASES", "scenario", "scenario_with", "parse_overrides", "table_values",
           "checked_values", "model_mismatch"]

CASES = {
    "case1": "force/position regulation, scheme 1 (eqns 20-21), Figs 3-10",
    "case2": "force regulation and position tracking, scheme 2 (eqns 27-31), Figs 11-18",
}


def scenario(case: str, fast_control: bool = True) -> Tuple[Dict[str, object], Dict[str, object]]:
    """(plant parameters, controller parameters) of a case; defaults are omitted."""
    if case not in CASES:
        raise ValueError(f"unknown case '{case}' (cases: {', '.join(CASES)})")
    scheme = 1 if case == "case1" else 2
    ctrl: Dict[str, object] = {"scheme": scheme, **scheme_defaults(scheme)}
    if not fast_control:
        ctrl["fast_control"] = False
    return {}, ctrl


def scenario_with(case: str, combo: Dict[str, object], fast_control: bool = True
                  ) -> Tuple[Dict[str, object], Dict[str, object]]:
    """:func:`scenario` with the overrides ``combo`` ({"plant.k_e": "100", ...}, the CLI
    form as a mapping: a sweep's or the envelope's row) applied."""
    plant_set, ctrl_set = scenario(case, fast_control)
    over_p, over_c = parse_overrides(f"{k}={v}" for k, v in combo.items())
    plant_set.update(over_p)
    ctrl_set.update(over_c)
    return plant_set, ctrl_set


def _suggest(name: str, known) -> str:
    """' (did you mean ...?)' for a near name: EI_1 -> EI[1], close spellings."""
    import difflib
    import re

    cands = []
    m = re.fullmatch(r"(.+?)_?(\d)(?:_?(\d))?", name)
    if m:
        idx = ",".join(g for g in m.groups()[1:] if g)
        cands.append(f"{m.group(1)}[{idx}]")
    cands += difflib.get_close_matches(name, sorted(known), n=3, cutoff=0.6)
    cands = [c for i, c in enumerate(cands) if c in known and c not in cands[:i]]
    return f" (did you mean {' or '.join(cands)}?)" if cands else ""


def parse_overrides(items: Iterable[str], flag: str = "--set"
                    ) -> Tuple[Dict[str, str], Dict[str, str]]:
    """``plant.NAME=VALUE`` / ``controller.NAME=VALUE`` / ``arm.NAME=VALUE`` (a physical
    parameter of the arm, set on both FMUs) strings -> two dicts.

    Each value is checked against the parameter's type and range.  Raises ValueError
    with one readable line (naming ``flag``) for a malformed item, an unknown name
    (with near names) or a bad value.
    """
    from flexarm_fmi.tables import ARM_VARS
    from flexarm_fmi.variables import check_range

    from .values import parse_value

    out = {"plant": {}, "controller": {}}
    tables = {"plant": PLANT_TABLE, "controller": CONTROLLER_TABLE, "arm": ARM_VARS}
    for item in items:
        target, dot, rest = item.partition(".")
        name, eq, value = rest.partition("=")
        if not dot or not eq or target not in tables or not name:
            raise ValueError(f"{flag} {item!r}: expected plant.NAME=VALUE, "
                             "controller.NAME=VALUE or arm.NAME=VALUE")
        known = {v.name: v for v in tables[target] if v.causality == "parameter"}
        if name not in known:
            what = "arm has no physical parameter" if target == "arm" else \
                f"{target} has no parameter"
            raise ValueError(f"{flag} {item!r}: the {what} '{name}'"
                             f"{_suggest(name, known)}; list them with "
                             "'python -m orchestrator params'")
        try:
            msg = check_range(known[name], parse_value(known[name].type, name, value))
        except ValueError as exc:
            msg = str(exc)
        if msg:
            raise ValueError(f"{flag} {item!r}: {msg}")
        for t in (("plant", "controller") if target == "arm" else (target,)):
            out[t][name] = value
    return out["plant"], out["controller"]


def model_mismatch(plant: Dict[str, object], controller: Dict[str, object]) -> list:
    """Physical parameters of the arm set to different values on the plant and on the
    controller (the controller's model then differs from the plant)."""
    from flexarm_fmi.tables import ARM_VARS

    start = {v.name: v.start for v in ARM_VARS}
    return [n for n in start if str(plant.get(n, start[n])) != str(controller.get(n, start[n]))]


def table_values(table, overrides: Dict[str, object]) -> Dict[str, object]:
    """Every variable's value: the table's start values with ``overrides`` applied
    (converted to the variable's type), as the FMU would hold them."""
    from .values import parse_value

    vals = {v.name: v.start for v in table}
    for v in table:
        if v.name in overrides:
            vals[v.name] = parse_value(v.type, v.name, overrides[v.name])
    return vals


def checked_values(plant_over: Dict[str, object], ctrl_over: Dict[str, object]
                   ) -> Tuple[Dict[str, object], Dict[str, object]]:
    """(plant values, controller values) of :func:`table_values`, checked as the FMUs
    check them at initialization, without building a model
    (:func:`flexarm_fmi.convert.check_values`: ranges, the parameters' own checks, the
    reach).  Raises ValueError naming what is wrong."""
    from flexarm_fmi.convert import check_values

    pv, cv = table_values(PLANT_TABLE, plant_over), table_values(CONTROLLER_TABLE, ctrl_over)
    check_values(pv, cv)
    return pv, cv
