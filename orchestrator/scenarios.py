"""The paper's case studies (section 6) as FMU parameter sets, by FMI variable name.

Parameter values come from flexarm.presets (one source for the FMUs, the in-process
reference and the tests).  Overrides use the CLI form ``plant.k_e=100`` /
``controller.k_P=50``.
"""
from __future__ import annotations

from typing import Dict, Iterable, Tuple

from flexarm_fmi.tables import CONTROLLER_TABLE, PLANT_TABLE
from flexarm.presets import SLOW

__all__ = ["CASES", "scenario", "parse_overrides", "table_values"]

CASES = {
    "case1": "force/position regulation, scheme 1 (eqns 20-21), Figs 3-10",
    "case2": "force regulation and position tracking, scheme 2 (eqns 27-31), Figs 11-18",
}


def scenario(case: str, fast_control: bool = True) -> Tuple[Dict[str, object], Dict[str, object]]:
    """(plant parameters, controller parameters) of a case; defaults are omitted."""
    if case not in CASES:
        raise ValueError(f"unknown case '{case}' (cases: {', '.join(CASES)})")
    scheme = 1 if case == "case1" else 2
    ctrl: Dict[str, object] = {"scheme": scheme, "fast_gains": 1, **SLOW[scheme]}
    if not fast_control:
        ctrl["fast_control"] = False
    return {}, ctrl


def parse_overrides(items: Iterable[str]) -> Tuple[Dict[str, str], Dict[str, str]]:
    """``plant.NAME=VALUE`` / ``controller.NAME=VALUE`` strings -> two dicts.

    Raises ValueError with a readable message for a malformed item or unknown name.
    """
    out = {"plant": {}, "controller": {}}
    tables = {"plant": PLANT_TABLE, "controller": CONTROLLER_TABLE}
    for item in items:
        target, dot, rest = item.partition(".")
        name, eq, value = rest.partition("=")
        if not dot or not eq or target not in out or not name:
            raise ValueError(f"--set {item!r}: expected plant.NAME=VALUE or "
                             "controller.NAME=VALUE")
        known = {v.name for v in tables[target] if v.causality == "parameter"}
        if name not in known:
            raise ValueError(f"--set {item!r}: the {target} has no parameter '{name}'")
        out[target][name] = value
    return out["plant"], out["controller"]


def table_values(table, overrides: Dict[str, object]) -> Dict[str, object]:
    """Every variable's value: the table's start values with ``overrides`` applied
    (converted to the variable's type), as the FMU would hold them."""
    from .master import parse_value

    vals = {v.name: v.start for v in table}
    for v in table:
        if v.name in overrides:
            vals[v.name] = parse_value(v.type, v.name, overrides[v.name])
    return vals
