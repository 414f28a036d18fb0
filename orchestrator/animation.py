"""An animation of a run: the arm with its deflected links, the plane, the tip's trace
and the contact force (GIF, ``python -m orchestrator run CASE --animate``)."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Dict, Optional

import numpy as np

__all__ = ["animate_arm"]


def animate_arm(result, plant_vals: Dict, path: Path, title: str = "", fps: int = 20,
                speed: float = 1.0, deflection_scale: float = 1.0,
                progress: Optional[Callable[[int, int], None]] = None,
                comment: str = "") -> Path:
    """Write a GIF of ``result`` (a CoSimResult) for the plant of ``plant_vals`` (FMI
    names, :mod:`flexarm_fmi.convert`).  The links are drawn from the recorded theta and
    delta (the first two modes of each link; with modes_per_link > 2 the others, not
    outputs, are drawn at zero, the tip trace is the recorded p).  One frame every
    ``speed / fps`` simulated seconds; deflections drawn ``deflection_scale`` times
    their size; ``progress(frame, n_frames)`` is called as frames are drawn; ``comment``
    (e.g. the run id of summary.json) goes into the GIF's comment.  Returns the path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from flexarm import FlexibleArm
    from flexarm_fmi.convert import arm_params, contact_params, recorded_configuration

    arm = FlexibleArm(arm_params(plant_vals))
    contact = contact_params(plant_vals)
    t = result.time
    q = recorded_configuration(result.vector("plant.theta", 2),
                               deflection_scale * result.vector("plant.delta", 4),
                               arm.params.link1.n_modes)
    f = result.vector("plant.f", 2)
    p = result.vector("plant.p", 2)
    step = max(1, int(round(speed / fps / max(t[1] - t[0], 1e-12)))) if len(t) > 1 else 1
    frames = list(range(0, len(t), step))
    if frames[-1] != len(t) - 1:
        frames.append(len(t) - 1)

    reach = arm.l1 + arm.l2
    fig, ax = plt.subplots(figsize=(5.0, 5.0))
    ax.set(xlim=(-0.25 * reach, 1.1 * reach), ylim=(-1.1 * reach, 0.35 * reach),
           aspect="equal", xlabel="x [m]", ylabel="y [m]")
    ax.grid(alpha=0.3)
    n, p_o = np.asarray(contact.n), np.asarray(contact.p_o)
    along = np.array([-n[1], n[0]])                    # the plane: p_o + s along
    s = np.array([-2.0, 2.0]) * reach
    ax.plot(p_o[0] + s * along[0], p_o[1] + s * along[1], color="0.4", lw=3,
            label=f"plane (k_e = {contact.k_e:g} N/m)")
    trace, = ax.plot([], [], color="C2", lw=1, label="tip trace")
    links = [ax.plot([], [], lw=4, color=c, solid_capstyle="round")[0] for c in ("C0", "C1")]
    joints, = ax.plot([], [], "o", color="k", ms=6)
    fmax = max(float(np.abs(f).max()), 1e-9)
    arrow = ax.quiver([0.0], [0.0], [0.0], [0.0], angles="xy", scale_units="xy",
                      scale=fmax / (0.25 * reach), color="C3", width=0.012,
                      label="force on the plane")
    label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower left", fontsize=8)

    def draw(k):
        pts = arm.link_points(q[k])
        for i, ln in enumerate(links):
            ln.set_data(pts[i, :, 0], pts[i, :, 1])
        joints.set_data([0.0, pts[0, -1, 0]], [0.0, pts[0, -1, 1]])
        trace.set_data(p[:k + 1, 0], p[:k + 1, 1])
        arrow.set_offsets([p[k]])
        arrow.set_UVC([f[k, 0]], [f[k, 1]])
        label.set_text(f"t = {t[k]:.2f} s   |f| = {np.linalg.norm(f[k]):.2f} N")
        return (*links, joints, trace, arrow, label)

    # the axes, grid, plane and legend drawn once; each frame restores them and draws
    # only what moves (blitting on the Agg canvas): one draw of a few artists a frame
    moving = (*links, joints, trace, arrow, label)
    for a in moving:
        a.set_animated(True)
    fig.set_dpi(80)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for i, k in enumerate(frames):
        canvas.restore_region(background)
        for a in draw(k):
            ax.draw_artist(a)
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
        if progress is not None:
            progress(i, len(frames))
    plt.close(fig)
    images[0].save(str(path), format="GIF", save_all=True, append_images=images[1:],
                   duration=int(1000 / fps), loop=0, comment=comment.encode())
    return Path(path)
