"""The figures the docs quote, recomputed: each test parses numbers from a doc's text or
table and fails when the code disagrees beyond the last printed digit.

In process, a few seconds each; the long benchmarks (envelope, design runs, disturbance
and spillover sweeps) are not rerun here, only the counts of their stored output.
"""
from __future__ import annotations

import csv
import importlib.util
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexarm import (PAPER_DELTA0, PAPER_THETA0, ArmParams, FlexibleArm, Plant,
                     static_equilibrium)
from flexarm.closedloop import SampledLoop, simulate_closed_loop
from flexarm.control import CompositeController, ControllerParams
from flexarm.design import goal_spectral_radius, slow_goal_radius

from flexarm.cases import case_params

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
P_EQ, F_EQ = (0.65, -0.35), (5.0, 0.0)


def text(name: str) -> str:
    return (ROOT / name).read_text(encoding="utf-8")


def numbers(s: str) -> list[str]:
    """The decimal numbers in s, as printed (signs kept)."""
    return re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", s)


def agrees(printed: str, value: float) -> bool:
    """value rounds to ``printed`` (within half a unit of its last digit)."""
    if "e" in printed:
        mant, exp = printed.split("e")
        digits = len(mant.split(".")[1]) if "." in mant else 0
        half = 0.5 * 10.0 ** (int(exp) - digits)
    else:
        digits = len(printed.split(".")[1]) if "." in printed else 0
        half = 0.5 * 10.0 ** -digits
    return abs(value - float(printed)) <= half * (1 + 1e-9)


def check(printed, values, what: str):
    printed, values = list(printed), list(np.ravel(values))
    assert len(printed) == len(values), f"{what}: {printed} against {values}"
    bad = [(p, v) for p, v in zip(printed, values) if not agrees(p, v)]
    assert not bad, f"{what}: the docs print {printed}, the code gives " \
                    f"{[float(f'{v:.6g}') for v in values]}"


def table(doc: str, header_start: str) -> list[list[str]]:
    """Rows (cells stripped of ** and spaces) of the first markdown table in ``doc``
    whose header line starts with ``header_start``."""
    lines = text(doc).splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.strip().startswith(header_start))
    rows = []
    for ln in lines[i + 2:]:
        ln = ln.strip()
        if not ln.startswith("|"):
            break
        cells = re.split(r"(?<!\\)\|", ln[1:-1])               # "\|" is a cell's own
        rows.append([c.strip().replace("**", "") for c in cells])
    return rows


def benchmark(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def arm():
    return FlexibleArm(ArmParams())


@pytest.fixture(scope="module")
def plant(arm):
    return Plant(arm)


# --- docs/model.md -------------------------------------------------------------------

def test_model_stiffness_epsilon_frequencies(arm):
    s = text("docs/model.md")
    k = re.search(r"K =\s*diag\(([^)]*)\) N/m", s).group(1)
    check(numbers(k), arm.K, "K = diag(k11, k12, k21, k22)")
    check(numbers(re.search(r"epsilon = ([\d.]+)", s).group(1)), [1 / np.sqrt(arm.K.min())],
          "epsilon")
    f = re.search(r"natural frequencies ([\d., ]+) Hz", s).group(1)
    omega = np.concatenate([m.omega for m in arm.modes])
    check(numbers(f), omega / (2 * np.pi), "natural frequencies")


def test_model_static_start_and_papers_state(arm):
    s = text("docs/model.md")
    st = static_equilibrium(arm, [0.55, -0.55])
    check(numbers(re.search(r"theta = \[([^\]]*)\] rad", s).group(1)), st.theta, "theta(0)")
    check(numbers(re.search(r"delta = \[([^\]]*)\] m", s).group(1)), st.delta, "delta(0)")
    check(numbers(re.search(r"\(paper (-1\.\d+, \d\.\d+)\)", s).group(1)), PAPER_THETA0,
          "the paper's theta(0)")
    tip = re.search(r"put the tip at \[([^\]]*)\]", s).group(1)
    q = np.r_[PAPER_THETA0, PAPER_DELTA0]
    check(numbers(tip), arm.terms(q, np.zeros_like(q)).p, "tip at the paper's state")


# --- docs/design.md ------------------------------------------------------------------

def _final_radius(plant, prm) -> float:
    L = SampledLoop(plant, CompositeController(plant.arm, prm))
    return float(np.abs(L.eigenvalues(L.case_fixed_point(P_EQ, F_EQ))).max())


def test_design_papers_gains_at_the_final_equilibrium(plant):
    rows = table("docs/design.md", "| slow gains | fast gains | spectral radius |")
    got = {}
    for case in (1, 2):
        paper, preset = case_params(case, paper=True), case_params(case)
        scheme = f"scheme {case}"
        got[(f"paper, {scheme}", "none")] = _final_radius(plant, replace(paper, fast_control=False))
        got[(f"paper, {scheme}", "paper's K1, K2")] = _final_radius(plant, paper)
        got[(f"{scheme} presets", "none")] = _final_radius(plant, replace(preset, fast_control=False))
        got[(f"{scheme} presets", "designed (presets)")] = _final_radius(plant, preset)
    seen = 0
    for slow, fast, rho in rows:
        key = (slow.split(" (")[0], fast)
        if key in got:
            check([rho], [got[key]], f"design.md radius of {key}")
            seen += 1
    assert seen == len(got)


def test_design_paper_gains_variants():
    """Every row of the variants table against benchmarks/paper_gains_variants.py (the
    whole script, some 6 s; at 156f9ec 15 of the 17 rows differed from the docs)."""
    mod = benchmark("paper_gains_variants")
    rows = {r[0]: r[1:] for r in table("docs/design.md", "| variant (paper's slow gains")}
    variants = list(mod.variants())
    assert [v[0] for v in variants] == list(rows)
    for name, arm_prm, ctrl_for in variants:
        arm = FlexibleArm(arm_prm)
        vals = []
        for c in (1, 2):
            rho = goal_spectral_radius(CompositeController(arm, ctrl_for(c)),
                                       h_int=min(1e-3, ctrl_for(c).T_s))
            vals += [rho[0], rho.max()]
        check([n for cell in rows[name] for n in numbers(cell)], vals, name)


def test_design_slow_system_table(arm):
    mod = benchmark("slow_system")
    rows = table("docs/design.md", "| slow gains | k_e = 20 |")
    assert len(rows) == len(mod.GAINS)
    for (label, scheme, gains), row in zip(mod.GAINS, rows):
        prm = case_params(scheme, **gains)
        vals = [mod.worst(arm, prm, k) for k in mod.K_E_SET] + [mod.worst(arm, prm)]
        assert row[0] == re.sub(r"previous preset \(([^)]*)\)", r"\1", label) or \
            numbers(row[0]) == numbers(label), (row[0], label)
        check(row[1:], vals, row[0])


# --- docs/controller.md --------------------------------------------------------------

def test_controller_self_check_figures(arm):
    rows = {r[0]: r[1:] for r in table("docs/controller.md", "| controller | `rho_goal`")}

    def goal(prm):
        return goal_spectral_radius(CompositeController(arm, prm)).max()

    def slow(prm):
        return slow_goal_radius(CompositeController(arm, prm))[0].max()

    check([rows["case 1 presets"][0], rows["case 1 presets"][1]],
          [goal(case_params(1)), slow(case_params(1))], "case 1 rho_goal, rho_slow")
    check([rows["case 2 presets"][0], rows["case 2 presets"][1]],
          [goal(case_params(2)), slow(case_params(2))], "case 2 rho_goal, rho_slow")
    check([rows["case 1, the paper's slow gains and K1, K2 (`case_params(1, paper=True)`)"][0]],
          [goal(case_params(1, paper=True))], "rho_goal with the paper's gains")
    check([rows["case 1, no fast control"][0]],
          [goal(replace(case_params(1), fast_control=False))], "rho_goal without u_f")
    check([rows["scheme 2 presets with k_D = 4"][0]],
          [goal(replace(case_params(2), k_D=4.0))], "rho_goal, k_D = 4")
    check([rows["scheme 1 presets with k_I = 30 (slow loop fails on k_e = 500)"][1]],
          [slow(case_params(1, k_I=30.0))], "rho_slow, k_I = 30")


def test_controller_quick_design_presets_column():
    """The quick-design table's "presets (goal)" column: rho_goal of the presets with the
    change told to the controller."""
    rows = table("docs/controller.md", "| change, told to both FMUs |")
    by_change = {r[0]: r[1] for r in rows}
    ap = ArmParams()
    cases = {
        "scheme 1, `--set arm.EI[1]=20 --set arm.EI[2]=20`": (
            replace(ap, link1=replace(ap.link1, EI=20.0), link2=replace(ap.link2, EI=20.0)),
            case_params(1)),
        "scheme 1, `--set controller.k_P=150`": (ap, case_params(1, k_P=150.0)),
        "scheme 1, `--set arm.m_p=0.3`": (replace(ap, m_p=0.3), case_params(1)),
        "scheme 2, `--set arm.m_p=0.3`": (replace(ap, m_p=0.3), case_params(2)),
    }
    for change, (arm_prm, prm) in cases.items():
        rho = goal_spectral_radius(CompositeController(FlexibleArm(arm_prm), prm)).max()
        check([by_change[change]], [rho], change)


def test_controller_preset_table_is_the_presets():
    rows = {r[0]: r[1:] for r in table("docs/controller.md", "| scheme | k_P | k_D |")}
    names = ("k_P", "k_D", "k_F", "k_I", "k_A", "k_V")
    for label, case, paper in (("1 (case 1)", 1, False), ("2 (case 2)", 2, False),
                               ("paper, scheme 1", 1, True), ("paper, scheme 2", 2, True)):
        prm = case_params(case, paper=paper)
        for name, cell in zip(names, rows[label]):
            if cell:
                check(numbers(cell)[:1], [getattr(prm, name)], f"{label} {name}")
        if not paper:
            check(numbers(rows[label][6]), [prm.tau_w, prm.tau_v], f"{label} tau_w, tau_v")
            check(numbers(rows[label][7]), [prm.u_f_share], f"{label} u_f_share")


@pytest.fixture(scope="module")
def static_runs(plant):
    return {c: simulate_closed_loop(plant, CompositeController(plant.arm, case_params(c)),
                                    10.0) for c in (1, 2)}


@pytest.fixture(scope="module")
def paper_runs(plant):
    x0 = np.r_[PAPER_THETA0, PAPER_DELTA0, np.zeros(plant.arm.n_q)]
    return {c: simulate_closed_loop(plant, CompositeController(plant.arm, case_params(c)),
                                    10.0, x0=x0) for c in (1, 2)}


def test_controller_case_study_table(static_runs):
    rows = {r[0]: r[1:] for r in table("docs/controller.md", "| | case 1 (scheme 1) |")}
    for i, c in enumerate((1, 2)):
        r = static_runs[c]
        t, f = r.t, r.f[:, 0]
        after = lambda s: t >= s - 1e-9                                # noqa: E731
        check(numbers(rows["force error from 7 s (relative)"][i]),
              [np.abs(f[after(7)] - 5.0).max() / 5.0], f"case {c} force error from 7 s")
        check(numbers(rows["force error from 3.5 s (relative)"][i]),
              [np.abs(f[after(3.5)] - 5.0).max() / 5.0], f"case {c} force error from 3.5 s")
        check(numbers(rows["tip error from 7 s vs eqn 25 [0.65, -0.35]"][i])[:1],
              [np.abs(r.p[after(7)] - P_EQ).max()], f"case {c} tip error from 7 s")
        motion = t <= 5.0 + 1e-9
        check(numbers(rows["largest y tracking error during the motion"][i])[:1],
              [1e3 * np.abs(r.p[motion, 1] - r.p_d[motion, 1]).max()], f"case {c} y tracking")
        n = np.linalg.norm(r.u_f, axis=1)
        check(numbers(rows["max \\|u_f\\| after 6 s / peak"][i]), [n[after(6)].max() / n.max()],
              f"case {c} u_f after 6 s")


def test_controller_peak_torques(static_runs):
    s = " ".join(text("docs/controller.md").split())
    m = re.search(r"largest torques per joint are ([\d.]+) and ([\d.]+) N m in case 1, "
                  r"([\d.]+) and ([\d.]+) N m in case 2", s)
    check(m.groups(), np.r_[np.abs(static_runs[1].tau).max(axis=0),
                            np.abs(static_runs[2].tau).max(axis=0)], "peak torques")


def test_controller_u_f_claim(paper_runs):
    rows = {r[0]: r[1:] for r in table("docs/controller.md", "| | \\|u_f\\| after 1 s")}
    for c in (1, 2):
        r = paper_runs[c]
        n = np.linalg.norm(r.u_f, axis=1)
        vals = [100 * n[r.t >= 1 - 1e-9].max() / n.max(), 100 * n[r.t >= 6 - 1e-9].max() / n.max()]
        check(numbers(rows[f"case {c}"][0]) + numbers(rows[f"case {c}"][1]), vals,
              f"case {c} u_f after 1 s and 6 s [%]")


# --- docs/envelope, README -----------------------------------------------------------

def test_envelope_counts_match_its_csv():
    with open(DOCS / "envelope" / "envelope.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    md = (DOCS / "envelope" / "envelope.md").read_text()
    settle_key = next(k for k in rows[0] if k.lower() in ("settles", "settled", "stable"))
    for case in ("case1", "case2"):
        mine = [r for r in rows if r["case"] == case]
        settled = sum(r[settle_key].lower() in ("yes", "true", "1") for r in mine)
        m = re.search(rf"{case}: (\d+) of (\d+) settle", md)
        assert m and (int(m.group(1)), int(m.group(2))) == (settled, len(mine)), case
        n = case[-1]
        for doc in ("README.md", "docs/robustness.md"):
            s = " ".join(text(doc).split())
            m = re.search(rf"case {n} (?:settles )?in (\d+) of (\d+)", s)
            assert m and (int(m.group(1)), int(m.group(2))) == (settled, len(mine)), (doc, case)


def test_envelope_table_is_its_csv():
    """envelope.md's table is envelope.csv as benchmarks/envelope.py prints it (two
    digits, one after '~' for designed rows: RESIDUAL_DIGITS says why)."""
    mod = benchmark("envelope")
    with open(DOCS / "envelope" / "envelope.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    md = (DOCS / "envelope" / "envelope.md").read_text()
    assert md.endswith("\n".join(mod.table_lines(rows)) + "\n")


@pytest.mark.integration
@pytest.mark.parametrize("case, combo", [("case1", {"plant.k_e": "20"}),
                                         ("case2", {"plant.k_e": "500"})])
def test_envelope_rows_rerun(case, combo, plant_fmu, controller_fmu):
    """Rows of the envelope the controller is not told, rerun through the FMUs as
    benchmarks/envelope.py runs them: the residuals agree with envelope.md's digits."""
    from orchestrator.sweep import run_one

    row = next(r for r in table("docs/envelope/envelope.md", "| case | dimension |")
               if r[0] == case and r[2] == " ".join(f"{k}={v}" for k, v in combo.items()))
    r = run_one(case, combo, plant_fmu, controller_fmu, 10.0, cache={})
    assert r["settled"] and row[4] == "yes"
    check(row[5:7], [r["steady_force_error"], r["steady_position_error"]], f"{case} {combo}")


def test_readme_controller_defaults():
    """The README's parameter table against ControllerParams and the scheme-2 preset."""
    s = text("README.md")
    row = next(ln for ln in s.splitlines() if ln.startswith("| controller: `scheme`, `k_P`"))
    d = ControllerParams()
    check(numbers(row.split("|")[2]),
          [d.scheme, d.k_P, d.k_D, d.k_F, d.k_I, d.k_A, d.k_V, d.T_s], "README defaults")
    m = re.search(r"`scheme = 2`\s+alone gives k_P = (\S+), k_D = (\S+), k_A = (\S+), "
                  r"k_V = (\S+), tau_v = (\S+) and u_f_share = (\S+),", s)
    p2 = case_params(2)
    check([v.rstrip(",") for v in m.groups()],
          [p2.k_P, p2.k_D, p2.k_A, p2.k_V, p2.tau_v, p2.u_f_share], "README scheme 2 preset")


def test_docs_link_only_inside_the_repository():
    for doc in ["README.md", "CHANGELOG.md", *(str(p.relative_to(ROOT))
                                              for p in DOCS.rglob("*.md"))]:
        base = (ROOT / doc).parent
        for target in re.findall(r"\]\(([^)#\s]+)", text(doc)):
            if target.startswith(("http://", "https://")):
                continue
            path = (base / target).resolve()
            assert path.is_relative_to(ROOT) and path.exists(), (doc, target)
        assert "../shared" not in text(doc), doc


def test_fmi_calls_table_is_the_native_layers():
    """docs/fmi.md's table of calls and states is the one fmi2_calls.h holds."""
    from flexarm_fmi.build import calls_table

    doc = text("docs/fmi.md")
    m = re.search(r"<!-- calls table: flexarm_fmi.build.calls_table\(\) -->\n(.*?)\n"
                  r"<!-- end calls table -->", doc, re.S)
    assert m and m.group(1) == calls_table()


def test_misuse_case_counts():
    """The number of misuse cases and case-FMU pairs README and docs/fmi.md quote."""
    spec = importlib.util.spec_from_file_location("misuse", ROOT / "tests/test_fmi_misuse.py")
    misuse = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(misuse)
    n, pairs = len(misuse.CASES), sum(2 if c[1] == "both" else 1 for c in misuse.CASES)
    assert f"holds {n} such cases ({pairs} case-FMU pairs)" in text("docs/fmi.md")
    assert f"{n} misuse cases ({pairs} case-FMU pairs)" in text("README.md")
