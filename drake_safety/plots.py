"""Plots of a scenario run (PNG): joints, distances, danger index, tool position, mode."""

from __future__ import annotations

import pathlib

import numpy as np

from drake_safety.bodies.body_regions import region_name
from drake_safety.planning.mode_machine import Mode
from drake_safety.systems.safety_planner import STATUS_FIELDS

#: The PNG files WriteRunPlots writes.
PLOT_FILES = ("joints.png", "distance.png", "danger_index.png", "tool.png", "mode.png")


def WriteRunPlots(result, out_dir) -> list[pathlib.Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = pathlib.Path(out_dir)
    s, log = result.scenario, result.log
    t = log["t"]
    n = len(s.robot.initial_q)
    title = f"{s.name} (safety {'on' if s.safety.enabled else 'off'})"
    paths = []

    def finish(ax, what, ylabel=None, legend=True):
        """Common labels of a time plot."""
        if ylabel:
            ax.set_ylabel(ylabel)
        ax.set_xlabel("time [s]")
        ax.set_title(f"{title}: {what}")
        if legend:
            ax.legend(fontsize=8)
        ax.grid(alpha=0.3)

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        paths.append(out / name)

    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n), sharex=True)
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(t, log["planned_state"][:, j], "--", label="planned")
        ax.plot(t, log["commanded_state"][:, j], ":", label="commanded")
        ax.plot(t, log["measured_state"][:, j], "-", label="actual")
        ax.axhline(s.task.waypoints[-1][j], color="0.6", lw=0.8, label="goal")
        ax.set_ylabel(f"q{j + 1} [rad]")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(loc="best", fontsize=8)
    np.atleast_1d(axes)[0].set_title(f"{title}: joint angles, planned vs actual")
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    save(fig, "joints.png")

    fig, ax = plt.subplots(figsize=(8, 3.5))
    names = result.summary["obstacle_names"]
    for k, name in enumerate(names):
        ax.plot(t, log["true_distances"][:, k], label=f"{name} (ground truth)")
    ax.axhline(0.0, color="r", lw=1, label="contact")
    ax.axhline(s.safety.d_min, color="0.5", ls=":", label="D_min")
    finish(ax, "minimum distance per obstacle", "min distance [m]")
    save(fig, "distance.png")

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, log["max_di_measured"][:, 0], label="max DI (measured state)")
    ax.plot(t, log["max_di_planned"][:, 0], "--", alpha=0.7,
            label="max DI (planned next state; discarded while evasive)")
    for k, name in enumerate(names):  # which part of whom: the region at each one's peak
        di = log["obstacle_di"][:, k]
        peak = int(np.argmax(di))
        if di[peak] > 0:
            region = region_name(int(round(log["obstacle_region"][peak, k])))
            where = "" if region == "none" else f", peak at the {region.replace('_', ' ')}"
            ax.plot(t, di, lw=0.8, alpha=0.8, label=f"{name}{where}")
    ax.axhline(s.safety.threshold, color="r", ls=":", label="DI_t")
    ax.set_yscale("symlog", linthresh=0.1)
    ax.set_ylim(bottom=0.0)
    finish(ax, "danger index", "danger index")
    save(fig, "danger_index.png")

    fig, ax = plt.subplots(figsize=(8, 3.0))
    for j, axis in enumerate("xyz"):
        ax.plot(t, log["ee_position"][:, j], label=f"tool {axis}")
    finish(ax, f"tool position ({s.robot.tool_frame or 'last link'}, world frame)",
           "position [m]")
    save(fig, "tool.png")

    fig, ax = plt.subplots(figsize=(8, 2.8))
    ax.step(t, log["mode"][:, 0], where="post")
    ax.set_yticks([m.value for m in Mode], [m.name.lower() for m in Mode])
    # the replan protocol: when a request went out and how it was answered
    status = log["status"]
    marks = (("replan_requests", "0.5", "replan requested"),
             ("replans_executed", "tab:green", "plan executed"),
             ("replans_rejected", "tab:red", "no safe path"),
             ("replans_timed_out", "tab:orange", "timed out"))
    shown = False
    for field, colour, label in marks:
        column = status[:, STATUS_FIELDS.index(field)]
        ticks = np.flatnonzero(np.diff(column) > 0) + 1
        for k, i in enumerate(ticks):
            ax.axvline(t[i], color=colour, lw=1.0, ls="--" if field == "replan_requests"
                       else "-", alpha=0.8, label=label if k == 0 else None)
            shown = True
    finish(ax, "safety mode and replanning", legend=shown)
    save(fig, "mode.png")
    return paths
