"""Plots of a scenario run (PNG): joints, distances, danger index, tool position, mode,
clearance to the world and to itself."""

from __future__ import annotations

import pathlib

import numpy as np

from drake_safety.bodies.body_regions import region_name
from drake_safety.diagram import JointLimits, WorldPlant
from drake_safety.harm import JointNames
from drake_safety.planning.mode_machine import Mode
from drake_safety.systems.safety_planner import STATUS_FIELDS

#: The PNG files WriteRunPlots writes.
PLOT_FILES = ("joints.png", "distance.png", "danger_index.png", "tool.png", "mode.png",
              "clearance.png")
#: A joint's limit is inside its plot's view when the joint comes this close to it [rad]
#: (further away it would only squash the trajectories; the dashed line is drawn anyway).
LIMIT_VIEW_RAD = 0.5
#: Impacts labelled with their speed per joint (the fastest; every impact has a marker).
LABELLED_IMPACTS = 4


def Stretches(t, mask) -> list[tuple[float, float]]:
    """(start, end) times of each run of consecutive True ticks in ``mask`` (end: the last
    such tick's time plus one period, so a single tick shows)."""
    t = np.asarray(t, float)
    mask = np.asarray(mask, bool)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return [(float(t[a]), float(t[b - 1]) + dt) for a, b in zip(edges[::2], edges[1::2],
                                                                  strict=True)]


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
    plant = WorldPlant(result.diagram)
    lower, upper, _, _ = JointLimits(plant)  # harm.py's limits: finite defaults
    joint_names = JointNames(plant)
    impacts = result.summary.get("joint_limit_impacts", [])
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(t, log["planned_state"][:, j], "--", label="planned")
        ax.plot(t, log["commanded_state"][:, j], ":", label="commanded")
        ax.plot(t, log["measured_state"][:, j], "-", label="actual")
        ax.axhline(s.task.waypoints[-1][j], color="0.6", lw=0.8, label="goal")
        _mark_limits(ax, t, log, j, lower[j], upper[j],
                     [i for i in impacts if i["joint"] == joint_names[j]])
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

    fig, (ax, below) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True,
                                    height_ratios=(3, 2))
    lines = (("world_clearance", "tab:brown", "the world's fixed bodies"),
             ("self_clearance", "tab:purple", "its own links"))
    for key, colour, label in lines:
        d = log[key][:, 0]
        if np.isfinite(d).any():
            ax.plot(t, d, color=colour, label=f"arm to {label}")
            for k, (a, b) in enumerate(Stretches(t, d <= 0.0)):
                ax.axvspan(a, b, color=colour, alpha=0.25,
                           label=f"contact with {label}" if k == 0 else None)
        else:
            ax.plot([], [], " ", label=f"(no pair of the arm and {label})")
    ax.axhline(0.0, color="r", lw=1, label="contact")
    ax.set_ylim(bottom=min(-0.01, ax.get_ylim()[0]))
    ax.set_ylabel("exact signed distance [m]")
    ax.set_title(f"{title}: clearance (contacts shaded)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if names:
        person = log["true_distances"][:, : len(names)].min(axis=1)
        below.plot(t, person, color="tab:blue", label="to the nearest person or obstacle")
        for k, (a, b) in enumerate(Stretches(t, person <= 0.0)):
            below.axvspan(a, b, color="tab:blue", alpha=0.2,
                          label="contact" if k == 0 else None)
    below.axhline(0.0, color="r", lw=1)
    below.set_ylim(bottom=min(-0.01, below.get_ylim()[0]))
    finish(below, "robot spheres to the people (ground truth)", "distance [m]",
           legend=bool(names))
    below.set_title("robot spheres to the people (ground truth)", fontsize=10)
    save(fig, "clearance.png")
    return paths


def _mark_limits(ax, t, log, j, lower, upper, impacts) -> None:
    """Joint j's limits (dashed; inside the view when the joint comes within LIMIT_VIEW_RAD)
    and its limit impacts (markers, the fastest labelled with their speed)."""
    seen = np.concatenate([log[k][:, j] for k in ("planned_state", "commanded_state",
                                                  "measured_state")])
    seen = seen[np.isfinite(seen)]
    lo, hi = (seen.min(), seen.max()) if seen.size else (lower, upper)
    view = [lo, hi]
    for limit in (lower, upper):
        if np.isfinite(limit):
            ax.axhline(limit, color="k", ls="--", lw=0.8,
                       label="joint limit" if limit == lower else None)
            if min(abs(limit - lo), abs(limit - hi)) <= LIMIT_VIEW_RAD:
                view += [limit]
    pad = 0.08 * (max(view) - min(view)) + 0.02
    ax.set_ylim(min(view) - pad, max(view) + pad)
    for k, impact in enumerate(sorted(impacts, key=lambda i: -i["speed_rad_s"])):
        q = lower if impact["limit"] == "lower" else upper
        ax.plot(impact["time_s"], q, "rv" if impact["limit"] == "upper" else "r^", ms=6,
                label="limit impact" if k == 0 else None)
        if k < LABELLED_IMPACTS:  # stacked away from the limit, so close ones stay legible
            offset = 4 + 9 * k
            ax.annotate(f"{impact['speed_rad_s']:.2f} rad/s", (impact["time_s"], q),
                        textcoords="offset points",
                        xytext=(4, -offset - 6 if q == upper else offset), fontsize=7,
                        color="r")
