import math
from dataclasses import replace

import pytest

from flexarm import ArmParams, ContactParams, LinkParams


@pytest.mark.parametrize("factory, field, pattern", [
    (lambda: ArmParams(m_p=-0.1), "m_p", r"\[0\.0, inf\)"),
    (lambda: ArmParams(J_h2=math.nan), "J_h2", "range"),
    (lambda: ArmParams(J_h2_rotor=1.5), "J_h2_rotor", r"\[0\.0, 1\.0\]"),
    (lambda: LinkParams(EI=0.0), "EI", r"\(0\.0, inf\)"),
    (lambda: LinkParams(length=-1.0), "length", "range"),
    (lambda: LinkParams(rho=math.inf), "rho", "range"),
    (lambda: LinkParams(damping=(0.0, -1.0)), r"damping\[2\]", "range"),
    (lambda: LinkParams(n_modes=0), "n_modes", r"\[1, 6\]"),
    (lambda: ContactParams(n=(1.0, 1.0)), "n", "unit vector"),
    (lambda: ContactParams(k_e=-5.0), "k_e", "range"),
    (lambda: ContactParams(p_o=(math.nan, 0.0)), r"p_o\[1\]", "range"),
])
def test_invalid_values_name_field_and_range(factory, field, pattern):
    with pytest.raises(ValueError, match=field) as err:
        factory()
    assert __import__("re").search(pattern, str(err.value)), str(err.value)


def test_defaults_are_the_papers_arm():
    p = ArmParams()
    assert p.link1.mass == pytest.approx(0.5) and p.link2.d == pytest.approx(0.25)
    assert p.modal_tip_loads[0][0] == pytest.approx(1.6)       # m_h2 + m_2 + m_p
    assert p.modal_tip_loads[0][1] == pytest.approx(0.13383)
    assert p.modal_tip_loads[1] == (pytest.approx(0.1), pytest.approx(0.0005))
    assert ContactParams().n == (1.0, 0.0)


def test_computed_modal_tip_inertia():
    p = replace(ArmParams(), J_modes_1=None)
    # J_h2 + m_2 l^2 / 3 + J_p + m_p l^2 with the present m_2 = 0.5 kg
    assert p.modal_tip_loads[0][1] == pytest.approx(0.1 + 0.5 * 0.25 / 3 + 0.0005 + 0.025)
