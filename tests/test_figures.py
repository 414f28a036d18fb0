"""Figures checked for what they show: titles, axis labels with units, lines."""
import numpy as np
import pytest

from orchestrator.master import CoSimResult
from orchestrator.results import case_figures
from orchestrator.sweep import sweep_figure


def _result(error=None, n=201):
    t = np.linspace(0.0, 1.0, n)
    cols = {}
    for name, k in (("plant.f", 2), ("plant.p", 2), ("plant.theta", 2), ("plant.delta", 4),
                    ("controller.f_d", 2), ("controller.p_d", 2), ("controller.u_s", 2),
                    ("controller.u_f", 2)):
        for i in range(1, k + 1):
            cols[f"{name}[{i}]"] = np.sin(t * i) * 1e-3
    return CoSimResult(t, cols, error, 0.1, failed_at=0.98 if error else None,
                       diverged=bool(error))


def test_case_figures_label_quantities_units_and_failure():
    figs = dict(case_figures(_result("plant: diverged"), "case2", fast_control=False))
    assert set(figs) == {"fig_force.png", "fig_position_error.png", "fig_joint_angles.png",
                         "fig_deflections.png", "fig_torques.png", "fig_fast_torque.png"}
    for name, fig in figs.items():
        title = fig._suptitle.get_text()
        assert "case2, no fast control; diverged at t = 0.980 s" in title, (name, title)
        for ax in fig.axes:
            assert "[" in ax.get_ylabel() and ax.lines, (name, ax.get_ylabel())
        assert fig.axes[-1].get_xlabel() == "time t [s]"
    # the x and y position errors each on its own axes (case 2's 0.5 mm y error shows)
    ax_x, ax_y = figs["fig_position_error.png"].axes
    assert ax_x.get_ylabel().startswith("x error") and ax_y.get_ylabel().startswith("y error")
    assert [len(ax.lines) for ax in figs["fig_deflections.png"].axes] == [2, 2]
    assert all("modal coordinates [mm]" in ax.get_ylabel()      # what is plotted: delta,
               for ax in figs["fig_deflections.png"].axes)      # not the tip deflection
    assert len(figs["fig_force.png"].axes[0].lines) == 3
    import matplotlib.pyplot as plt
    plt.close("all")


def test_completed_run_is_not_marked_failed():
    figs = dict(case_figures(_result(), "case1"))
    title = figs["fig_force.png"]._suptitle.get_text()
    assert title.endswith("(case1)") and "diverged" not in title


@pytest.mark.parametrize("grid", [{"plant.k_e": ["20", "50", "100"]},
                                  {"plant.k_e": ["20", "50"], "controller.k_P": ["50", "100"]}])
def test_sweep_figure_one_and_two_parameters(grid):
    import itertools
    keys = list(grid)
    rows = [dict(zip(keys, vals), within_5pct_2mm=i != 1,
                 steady_force_error=1e-4 * (i + 1))
            for i, vals in enumerate(itertools.product(*grid.values()))]
    fig = sweep_figure(rows, grid, "title")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "plant.k_e [N/m]"
    if len(keys) == 1:
        assert ax.get_ylabel() == "steady-state force error, last second [N]"
        assert [len(ln.get_xdata()) for ln in ax.lines] == [2, 1]   # within the band, outside
    else:
        assert ax.get_ylabel() == "controller.k_P"
    import matplotlib.pyplot as plt
    plt.close("all")


def test_link_points_end_at_the_tip(arm):
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = np.r_[rng.uniform(-3, 3, 2), rng.uniform(-0.1, 0.1, arm.n_delta)]
        pts = arm.link_points(q)
        np.testing.assert_allclose(pts[1, -1], arm.tip_position(q), atol=1e-14)
        np.testing.assert_allclose(pts[0, 0], [0.0, 0.0], atol=0)
        np.testing.assert_allclose(pts[1, 0], pts[0, -1], atol=0)     # joint 2
        # the deflected link is longer than its chord by second-order terms only
        assert abs(np.linalg.norm(pts[0, -1]) - arm.l1) < 0.02


def test_animation_is_a_gif_with_one_frame_per_twentieth_of_a_second(tmp_path):
    from PIL import Image

    from flexarm_fmi.tables import PLANT_TABLE
    from orchestrator.animation import animate_arm

    res = _result(n=101)                                  # 1 s at 10 ms
    pv = {v.name: v.start for v in PLANT_TABLE}
    path = animate_arm(res, pv, tmp_path / "arm.gif", title="t")
    im = Image.open(path)
    assert im.format == "GIF" and im.n_frames == 21         # 0, 0.05, ..., 1.0 s
