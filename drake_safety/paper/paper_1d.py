"""The paper's one-dimensional figures 2-4 and the numbers behind them (section II.B).

``write_paper_figures(out_dir)`` writes fig2_li_vs_di.png, fig3_phase_portrait.png,
fig4_time_trajectory.png and paper_1d.json; ``drake-safety paper --out DIR`` calls it.
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from drake_safety.core.danger import TABLE1, DangerParams, danger_index
from drake_safety.paper.one_dof import (
    DEFAULT_KM,
    LinearImpedance1D,
    PointRobot1D,
    linearise_two_obstacles,
    matched_linear_impedance,
    settling_time,
    simulate,
)

#: Fig. 2 setting (paper): 0.2 m from the obstacle, 1 m/s towards it.
FIG2_D0, FIG2_V0, FIG2_DURATION = 0.2, 1.0, 1.5
#: Figs. 3-4: obstacles 1 m apart.
SEPARATION = 1.0
FIG3_D = np.linspace(0.1, 0.9, 9)
FIG3_V = np.linspace(-1.0, 1.0, 9)
FIG3_DURATION = 10.0
FIG4_D0, FIG4_V0, FIG4_DURATION = 0.2, 0.0, 6.0


def _static(x):
    return lambda t: (x, 0.0)


def _peak_push(model, traj) -> float:
    """Largest acceleration away from the obstacle before any contact [m/s^2]."""
    n = len(traj.t) if not bool(traj.contact) else int(np.argmin(traj.x))
    n = max(n, 1)
    return float(np.max(model.acceleration(0.0, traj.x[:n], traj.xdot[:n])))


def compute_paper_1d(params: DangerParams = TABLE1, km: float = DEFAULT_KM,
                     mass: float = 1.0) -> dict:
    """Simulate Figs. 2-4; returns the trajectories (arrays) and the summary numbers."""
    one = PointRobot1D(params=params, km=km, mass=mass, left=_static(0.0))
    k_li, b_li = matched_linear_impedance(one)
    li = LinearImpedance1D(k_li, b_li, params.d_max, mass=mass, left=_static(0.0))
    fig2_di = simulate(one, FIG2_D0, -FIG2_V0, FIG2_DURATION, stop_distance=0.0)
    fig2_li = simulate(li, FIG2_D0, -FIG2_V0, FIG2_DURATION, stop_distance=0.0)

    two = PointRobot1D.between(SEPARATION, params=params, km=km, mass=mass)
    grid_d, grid_v = np.meshgrid(FIG3_D, FIG3_V)
    fig3 = simulate(two, grid_d.ravel(), grid_v.ravel(), FIG3_DURATION, stop_distance=0.0)
    fig4 = simulate(two, FIG4_D0, FIG4_V0, FIG4_DURATION)
    lin = linearise_two_obstacles(two, SEPARATION)
    eq = lin.equilibrium_d

    def stopped_at(traj):
        return None if not bool(traj.contact) else float(traj.t[np.argmin(traj.x)])

    summary = {
        "params": {
            "d_min": params.d_min, "d_max": params.d_max, "v_min": params.v_min,
            "v_max": params.v_max, "i_max": params.i_max, "threshold": params.threshold,
            "km": km, "mass": mass,
        },
        "fig2": {
            "d0_m": FIG2_D0, "v0_towards_mps": FIG2_V0,
            "li_stiffness_n_per_m": k_li, "li_damping_ns_per_m": b_li,
            "di_closest_approach_m": float(fig2_di.x.min()),
            "li_closest_approach_m": float(fig2_li.x.min()),
            "di_contact": bool(fig2_di.contact), "li_contact": bool(fig2_li.contact),
            "li_contact_time_s": stopped_at(fig2_li),
            "di_peak_deceleration_mps2": _peak_push(one, fig2_di),
            "li_peak_deceleration_mps2": _peak_push(li, fig2_li),
        },
        "fig3": {
            "separation_m": SEPARATION,
            "grid_d_m": FIG3_D.tolist(), "grid_v_mps": FIG3_V.tolist(),
            "duration_s": FIG3_DURATION,
            "equilibrium_d_m": eq,
            "max_final_error_m": float(np.abs(fig3.x[-1] - eq).max()),
            "max_final_speed_mps": float(np.abs(fig3.xdot[-1]).max()),
            "any_contact": bool(fig3.contact.any()),
            "closest_approach_m": float(min(fig3.x.min(), SEPARATION - fig3.x.max())),
        },
        "fig4": {
            "d0_m": FIG4_D0, "v0_mps": FIG4_V0,
            "settling_time_s": settling_time(fig4, eq),
            "overshoot_m": float(max(0.0, fig4.x.max() - eq)),
            "final_d_m": float(fig4.x[-1]),
        },
        "stability": {
            "equilibrium_d_m": eq, "equilibrium_v_mps": 0.0,
            "stiffness_n_per_m": lin.stiffness, "damping_ns_per_m": lin.damping,
            "natural_frequency_rad_s": lin.natural_frequency,
            "damping_ratio": lin.damping_ratio, "underdamped": lin.underdamped,
        },
    }
    return {"summary": summary, "fig2_di": fig2_di, "fig2_li": fig2_li, "fig3": fig3,
            "fig4": fig4, "robot": two}


def write_paper_figures(out_dir, params: DangerParams = TABLE1, km: float = DEFAULT_KM,
                        mass: float = 1.0) -> dict:
    """Write the three figures and paper_1d.json into out_dir; return the summary dict."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r = compute_paper_1d(params, km, mass)
    s = r["summary"]

    # Fig. 2: LI vs DI.
    fig, (ax_d, ax_v) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for traj, label, style in ((r["fig2_li"], "linear impedance (LI)", "--"),
                               (r["fig2_di"], "danger index (DI)", "-")):
        ax_d.plot(traj.t, traj.x, style, label=label)
        ax_v.plot(traj.t, traj.xdot, style, label=label)
    ax_d.axhline(0.0, color="k", lw=0.8)
    ax_d.text(0.02, 0.005, "obstacle surface", fontsize=8)
    ax_d.set_ylabel("distance to obstacle d [m]")
    ax_v.set_ylabel("robot velocity [m/s]\n(negative = towards obstacle)")
    ax_v.set_xlabel("time [s]")
    ax_d.legend()
    k_li, b_li = s["fig2"]["li_stiffness_n_per_m"], s["fig2"]["li_damping_ns_per_m"]
    ax_d.set_title(f"Fig. 2: LI vs DI, start {FIG2_D0} m away at {FIG2_V0} m/s towards the "
                   f"obstacle\n(Km={km} N, m={mass} kg; LI K={k_li:.2f} N/m, "
                   f"B={b_li:.2f} N s/m)", fontsize=9)
    ax_d.grid(alpha=0.3)
    ax_v.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "fig2_li_vs_di.png", dpi=120)
    plt.close(fig)

    # Fig. 3: phase portrait.
    fig3 = r["fig3"]
    fig, ax = plt.subplots(figsize=(7, 6))
    dd, vv = np.meshgrid(np.linspace(0.05, 0.95, 25), np.linspace(-1.2, 1.2, 25))
    acc = r["robot"].acceleration(0.0, dd, vv)
    speed = np.hypot(vv, acc)
    ax.quiver(dd, vv, vv / np.maximum(speed, 1e-9), acc / np.maximum(speed, 1e-9),
              color="0.75", width=0.002)
    for b in range(fig3.x.shape[1]):
        ax.plot(fig3.x[:, b], fig3.xdot[:, b], lw=0.9)
        ax.plot(fig3.x[0, b], fig3.xdot[0, b], "k.", ms=3)
    ax.plot([s["stability"]["equilibrium_d_m"]], [0.0], "r*", ms=14, label="equilibrium")
    ax.set_xlim(0.0, SEPARATION)
    ax.set_xlabel("distance to obstacle 1, d [m]")
    ax.set_ylabel("velocity v [m/s]")
    ax.set_title(f"Fig. 3: phase portrait, obstacles {SEPARATION} m apart "
                 f"(damping ratio {s['stability']['damping_ratio']:.2f})", fontsize=10)
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "fig3_phase_portrait.png", dpi=120)
    plt.close(fig)

    # Fig. 4: time trajectory.
    f4 = r["fig4"]
    p = params
    di1 = danger_index(f4.x, -f4.xdot, mass, p)
    di2 = danger_index(SEPARATION - f4.x, f4.xdot, mass, p)
    fig, (ax_x, ax_v, ax_di) = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    ax_x.plot(f4.t, f4.x)
    ax_x.axhline(s["stability"]["equilibrium_d_m"], color="r", ls=":", label="equilibrium")
    ax_x.set_ylabel("d to obstacle 1 [m]")
    ax_x.legend()
    ax_v.plot(f4.t, f4.xdot)
    ax_v.set_ylabel("v [m/s]")
    ax_di.plot(f4.t, di1, label="DI obstacle 1")
    ax_di.plot(f4.t, di2, label="DI obstacle 2")
    ax_di.set_ylabel("danger index")
    ax_di.set_xlabel("time [s]")
    ax_di.legend()
    for a in (ax_x, ax_v, ax_di):
        a.grid(alpha=0.3)
    st = s["fig4"]["settling_time_s"]
    ax_x.set_title(f"Fig. 4: two-obstacle time trajectory from d={FIG4_D0} m at rest "
                   f"(settles in {st:.2f} s)" if math.isfinite(st) else "Fig. 4", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "fig4_time_trajectory.png", dpi=120)
    plt.close(fig)

    def clean(o):
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, list):
            return [clean(v) for v in o]
        return o

    (out / "paper_1d.json").write_text(json.dumps(clean(s), indent=2) + "\n")
    return s
