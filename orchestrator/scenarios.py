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


def parse_overrides(items: Iterable[str], flag: str = "--set"
                    ) -> Tuple[Dict[str, str], Dict[str, str]]:
    """``plant.NAME=VALUE`` / ``controller.NAME=VALUE`` / ``arm.NAME=VALUE`` (a physical
    parameter of the arm, set on both FMUs) / ``env.k_e=VALUE`` (the plant's contact
    stiffness k_e and the stiffness the controller assumes, k_e_nominal: one name for
    both, :data:`flexarm.names.PAIRS`) strings -> two dicts.

    Each value is checked against the parameter's type and range.  Raises ValueError
    with one readable line (naming ``flag``) for a malformed item, an unknown name
    (where it belongs, or near names: :func:`flexarm.names.unknown_name`) or a bad value.
    """
    from flexarm.names import PAIRS, malformed, unknown_name
    from flexarm_fmi.tables import ARM_VARS
    from flexarm_fmi.variables import check_range

    from .values import parse_value

    out = {"plant": {}, "controller": {}}
    tables = {"plant": PLANT_TABLE, "controller": CONTROLLER_TABLE, "arm": ARM_VARS}
    known = {t: {v.name: v for v in tab if v.causality == "parameter"}
             for t, tab in tables.items()}
    known["env"] = {p.split(".", 1)[1]: None for p in PAIRS}
    for item in items:
        target, dot, rest = item.partition(".")
        name, eq, value = rest.partition("=")
        if not dot or not eq or target not in known or not name:
            raise ValueError(malformed(flag, item, known))
        if name not in known[target]:
            raise ValueError(unknown_name(flag, item, target, name, known,
                                          "flexarm params"))
        pairs = PAIRS[f"{target}.{name}"].items() if target == "env" else \
            [(t, name) for t in (("plant", "controller") if target == "arm" else (target,))]
        for t, n in pairs:
            var = known[t][n]
            try:
                msg = check_range(var, parse_value(var.type, n, value))
            except ValueError as exc:
                msg = str(exc)
            if msg:
                raise ValueError(f"{flag} {item!r}: {msg}")
            out[t][n] = value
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
