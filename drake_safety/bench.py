"""``drake-safety bench``: timings of the pure math, as ratios measured in one run.

The machines this runs on are shared and noisy, so each comparison is reported as a ratio of
two timings taken back to back in the same process (best of several repeats), with the absolute
times alongside for context. Nothing here is asserted in the tests.
"""

from __future__ import annotations

import platform
import time

import numpy as np

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.core.danger import TABLE1, danger_index
from drake_safety.core.spheres import SphereSet, find_critical_points


def _best_time(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _critical_points_loop(p_WR, r_R, link, obs: SphereSet):
    """Reference: the same search as find_critical_points with Python loops over pairs."""
    best = {}
    for i in range(len(r_R)):
        for j in range(len(obs)):
            d = np.linalg.norm(obs.p_WC[j] - p_WR[i]) - r_R[i] - obs.radii[j]
            key = (int(link[i]), int(obs.obstacle_ids[j]))
            if key not in best or d < best[key][0]:
                best[key] = (d, i, j)
    return best


def run_benchmarks(quick: bool = False) -> dict:
    rng = np.random.default_rng(0)
    repeats = 3 if quick else 7
    n = 200 if quick else 1000
    d = rng.uniform(0.0, 1.0, n)
    v = rng.uniform(-1.0, 1.0, n)
    i = rng.uniform(0.1, 5.0, n)

    t_vec = _best_time(lambda: danger_index(d, v, i, TABLE1), repeats)
    t_loop = _best_time(
        lambda: [danger_index(d[k], v[k], i[k], TABLE1) for k in range(n)], repeats
    )

    # A planar-arm-sized problem: 3 links x 5 spheres vs 2 obstacles x 10 spheres.
    p_WR = rng.uniform(-1, 1, (15, 3))
    r_R = np.full(15, 0.05)
    link = np.repeat(np.arange(3), 5)
    obs = SphereSet(rng.uniform(-1, 1, (20, 3)), np.full(20, 0.1), np.zeros((20, 3)),
                    np.repeat(np.arange(2), 10))
    t_cp = _best_time(lambda: find_critical_points(p_WR, r_R, link, obs), repeats * 10)
    t_cp_loop = _best_time(lambda: _critical_points_loop(p_WR, r_R, link, obs), repeats)
    results = {
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "danger_index": {
            "n_points": n,
            "vectorised_s": t_vec,
            "scalar_loop_s": t_loop,
            "speedup_vectorised_over_loop": t_loop / t_vec,
        },
        "critical_points": {
            "robot_spheres": 15,
            "obstacle_spheres": 20,
            "vectorised_s": t_cp,
            "python_loop_s": t_cp_loop,
            "speedup_vectorised_over_loop": t_cp_loop / t_cp,
            "fraction_of_1khz_tick": t_cp / 1e-3,
        },
    }
    results.update(_bench_diagram(quick))
    return results


def _bench_diagram(quick: bool) -> dict:
    """One danger evaluation on the planar arm, and the whole diagram with and without safety."""
    from drake_safety.danger_evaluation import DangerEvaluation
    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    scenario = LoadScenario("planar_clear")
    off = LoadScenario("planar_clear", overrides=["safety.enabled=false"])
    duration = 0.5 if quick else 2.0
    r_on = SimulateScenario(scenario, duration=duration)
    r_off = SimulateScenario(off, duration=duration)
    plant = r_on.diagram.GetSubsystemByName("station").GetSubsystemByName("plant")

    evaluation = DangerEvaluation(plant, LoadRobotSpheres(scenario.robot.spheres_url),
                                  scenario.safety.danger_params())
    humans = r_on.diagram.GetSubsystemByName("station").GetSubsystemByName("human_bodies")
    obstacles = humans.true_spheres_at(1.0)
    q, v = np.array([0.3, 0.1, -0.2]), np.array([0.5, 0.0, 0.0])
    repeats = 200 if quick else 2000

    def many():
        for _ in range(repeats):
            evaluation.evaluate(q, v, obstacles, 0.0, with_mass_matrix=True)

    t_eval = _best_time(many, 3) / repeats
    return {
        "danger_evaluation": {
            "critical_points": len(evaluation.evaluate(q, v, obstacles)),
            "per_call_s": t_eval,
            "fraction_of_1khz_tick": t_eval / 1e-3,
        },
        "diagram": {
            "scenario": "planar_clear",
            "simulated_s": duration,
            "real_time_factor_safety_on": r_on.summary["real_time_factor"],
            "real_time_factor_safety_off": r_off.summary["real_time_factor"],
            "wall_time_ratio_on_over_off": r_on.summary["wall_time_s"]
            / r_off.summary["wall_time_s"],
        },
    }
