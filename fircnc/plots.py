"""PNG figures a motion engineer would draw (like the paper's Figures 6-8). matplotlib is an
optional extra (``pip install fircnc[plot]``); it is imported only here."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fircnc.errors import FircncError
from fircnc.writers.atomic import atomic_path


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise FircncError("plots need matplotlib: pip install 'fircnc[plot]'", "--plot") from None
    return plt


def plot_interpolation(interp, out: str | Path) -> None:
    """One PNG with four panels: path and tool axes in 3D, P/Q feeds with the velocity pulses,
    joint velocity/acceleration/jerk over their limits, tool-tip and tool-axis errors."""
    from fircnc.measure import joint_derivatives
    from fircnc.trajectory import evaluate

    plt = _pyplot()
    traj, plan, machine = interp.trajectory, interp.result.plan, interp.machine
    fig = plt.figure(figsize=(16, 11))
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    prog = interp.program.tip
    ax.plot(*prog.T, "b.-", lw=0.8, ms=3, label="programmed")
    ax.plot(*traj.tip.T, color="orange", lw=1.2, label="smoothed")
    step = max(1, len(traj.t) // 40)
    ax.quiver(*traj.tip[::step].T, *traj.axis[::step].T, length=max(np.ptp(prog, axis=0).max() * 0.08, 0.5),
              color="grey", lw=0.6)
    ax.set_xlabel("X mm"), ax.set_ylabel("Y mm"), ax.set_zlabel("Z mm"), ax.legend()
    ax.set_title("tool path and tool axes (workpiece frame)")

    ax = fig.add_subplot(2, 2, 2)
    vel = evaluate(plan, traj.t, derivative=1)
    ax.plot(traj.t, np.linalg.norm(vel[:, :3], axis=1), label="P feed (filtered)")
    ax.plot(traj.t, np.linalg.norm(vel[:, 3:], axis=1), label="Q feed (filtered)")
    for k in range(len(plan.pulse)):
        ax.plot([plan.start[k], plan.start[k], plan.start[k] + plan.pulse[k], plan.start[k] + plan.pulse[k]],
                [0, plan.feed[k], plan.feed[k], 0], "k:", lw=0.6)
    ax.set_xlabel("t s"), ax.set_ylabel("mm/s"), ax.legend(), ax.set_title("feeds and velocity pulses")

    derivs = joint_derivatives(traj.joints, traj.rate)
    limits = machine.limit_table()
    sub = fig.add_gridspec(2, 2)[1, 0].subgridspec(3, 1, hspace=0.05)
    for q, name in enumerate(("velocity", "acceleration", "jerk")):
        axq = fig.add_subplot(sub[q])
        ratio = np.abs(derivs[q]) / limits[:, q]
        for j, joint in enumerate(machine.joints):
            axq.plot(traj.t[: len(ratio)], ratio[:, j], lw=0.8, label=joint.name)
        axq.axhline(1.0, color="r", lw=1)
        axq.set_ylabel(f"{name}\n/ limit")
        if q == 0:
            axq.legend(ncol=5, fontsize=7), axq.set_title("joint motion against the limits")
    axq.set_xlabel("t s")

    ax = fig.add_subplot(2, 2, 4)
    tol_p = float(np.max(interp.result.position_tolerance))
    tol_o = float(np.max(interp.result.orientation_tolerance))
    ax.plot(traj.t, interp.result.tip_error / tol_p, label=f"tool tip / {tol_p:g} mm")
    ax.plot(traj.t, interp.result.axis_error / tol_o, label=f"tool axis / {tol_o:g} rad")
    ax.axhline(1.0, color="r", lw=1)
    ax.set_xlabel("t s"), ax.set_ylabel("error / tolerance"), ax.legend(), ax.set_title("measured errors")
    fig.suptitle(f"{interp.program.source} on {machine.name}: cycle {plan.duration:.3f} s")
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
