import numpy as np
import pytest

from flexarm.trajectory import Trajectory, quintic


def test_quintic_end_points_and_derivatives():
    tr = Trajectory()
    p0, dp0, ddp0 = tr.p_d(0.0)
    p1, dp1, ddp1 = tr.p_d(5.0)
    np.testing.assert_allclose(p0, [0.55, -0.55])
    np.testing.assert_allclose(p1, [0.55, -0.35], atol=1e-15)
    for v in (dp0, ddp0, dp1, ddp1):
        np.testing.assert_allclose(v, 0.0, atol=1e-15)
    f1, df1, ddf1 = tr.f_d(1.0)
    np.testing.assert_allclose(f1, [5.0, 0.0])
    np.testing.assert_allclose(np.r_[df1, ddf1], 0.0, atol=1e-15)
    # continuity of the derivatives at the end (approaching from inside)
    _, dpe, ddpe = tr.p_d(5.0 - 1e-6)
    assert np.abs(dpe).max() < 1e-9 and np.abs(ddpe).max() < 1e-4


def test_quintic_derivatives_against_finite_differences():
    h = 1e-6
    for t in (0.3, 1.7, 2.5, 4.2):
        s, ds, dds = quintic(t, 5.0, [0.0, 1.0], [2.0, -1.0])
        sp, dsp, _ = quintic(t + h, 5.0, [0.0, 1.0], [2.0, -1.0])
        sm, dsm, _ = quintic(t - h, 5.0, [0.0, 1.0], [2.0, -1.0])
        np.testing.assert_allclose(ds, (sp - sm) / (2 * h), rtol=1e-7)
        np.testing.assert_allclose(dds, (dsp - dsm) / (2 * h), rtol=1e-6, atol=1e-9)
    # midpoint is half way, with the peak velocity 15/8 (goal - start) / T
    s, ds, dds = quintic(2.5, 5.0, 0.0, 1.0)
    assert s == pytest.approx(0.5) and ds == pytest.approx(15 / 8 / 5) and dds == pytest.approx(0)


def test_invalid_trajectory():
    with pytest.raises(ValueError, match="t_move"):
        Trajectory(t_move=-1.0)
