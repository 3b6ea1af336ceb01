"""The ``micro`` section: pure-math micro-benchmarks and the safety step."""

from __future__ import annotations

import functools

import numpy as np

from drake_safety.bench.common import _best_time, _median_time, _Settings
from drake_safety.core.danger import TABLE1, danger_index
from drake_safety.core.spheres import SphereSet, find_critical_points, find_critical_points_numpy
from drake_safety.diagram import HumanBodiesOf, SafetyPlannerOf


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


def _bench_micro(settings: _Settings) -> dict:
    rng = np.random.default_rng(0)
    repeats = settings.micro_repeats
    n = 200 if settings.quick else 1000
    d = rng.uniform(0.0, 1.0, n)
    v = rng.uniform(-1.0, 1.0, n)
    i = rng.uniform(0.1, 5.0, n)
    t_vec = _best_time(lambda: danger_index(d, v, i, TABLE1), repeats)
    t_loop = _best_time(
        lambda: [danger_index(d[k], v[k], i[k], TABLE1) for k in range(n)], repeats)

    # A planar-arm-sized problem: 3 links x 5 spheres vs 2 obstacles x 10 spheres.
    p_WR = rng.uniform(-1, 1, (15, 3))
    r_R = np.full(15, 0.05)
    link = np.repeat(np.arange(3), 5)
    obs = SphereSet(rng.uniform(-1, 1, (20, 3)), np.full(20, 0.1), np.zeros((20, 3)),
                    np.repeat(np.arange(2), 10))
    t_cp = _best_time(lambda: find_critical_points(p_WR, r_R, link, obs), repeats * 10)
    t_cp_loop = _best_time(lambda: _critical_points_loop(p_WR, r_R, link, obs), repeats)
    # The compiled kernel against the NumPy reference at the CRS sizes (17 robot spheres on 6
    # links against 2 people x 38 spheres, and 640 obstacle spheres).
    kernel_vs_numpy = {}
    for m in (76, 640):
        p_R = rng.uniform(-1, 1, (17, 3))
        r = np.full(17, 0.07)
        links = np.minimum(np.arange(17) // 3, 5)
        people = SphereSet(rng.uniform(-1, 1, (m, 3)), np.full(m, 0.06), np.zeros((m, 3)),
                           np.repeat([0, 1], m // 2))
        args = (p_R, r, links, people)
        fast = _best_time(functools.partial(find_critical_points, *args), repeats * 10)
        slow = _best_time(functools.partial(find_critical_points_numpy, *args), repeats * 10)
        kernel_vs_numpy[str(m)] = {"kernel_us": fast * 1e6, "numpy_us": slow * 1e6,
                                   "speedup": slow / fast}
    return {
        "safety_step": _bench_safety_step(settings),
        "critical_points_kernel_vs_numpy": kernel_vs_numpy,
        "danger_index": {"n_points": n, "vectorised_s": t_vec, "scalar_loop_s": t_loop,
                         "speedup_vectorised_over_loop": t_loop / t_vec},
        "critical_points": {"robot_spheres": 15, "obstacle_spheres": 20,
                            "vectorised_s": t_cp, "python_loop_s": t_cp_loop,
                            "speedup_vectorised_over_loop": t_cp_loop / t_cp},
    }


def _bench_safety_step(settings: _Settings) -> dict:
    """One tick of the safety trajectory on the CRS arm against crs_two_people's people at
    2.5 s (both hands up, DI ~ 480): ``SafetyStep.evade`` with the scenario's clearance (the
    table and pedestal's primitives, the arm's self pairs; issue 15) against the same step
    with none (no fixed body, no self pair: the joint braking curves and the speed cap only),
    and the danger evaluation at the same state for scale. Medians of many calls, back to
    back in one process: the ratio is the result."""
    from drake_safety.bodies.fixed_bodies import FixedBodies
    from drake_safety.diagram import MakeSafetySimulation
    from drake_safety.safety_step import SafetyStep
    from drake_safety.scenario import LoadScenario

    diagram = MakeSafetySimulation(LoadScenario("crs_two_people"))
    planner = SafetyPlannerOf(diagram)
    evaluation, step = planner.evaluation, planner.safety_step
    obstacles = HumanBodiesOf(diagram).true_spheres_at(2.5)
    q = np.array([0.0, 0.9, 0.6, 0.0, 0.45, 0.0])
    v = np.array([0.1, -0.2, 0.3, 0.0, 0.1, 0.0])
    report, M = evaluation.evaluate(q, v, obstacles, 2.5, with_mass_matrix=True)
    lo, hi, v_lim = step.limits  # the same limits, without the clearance
    bare = SafetyStep(evaluation, planner._forces, step.clearance_params,  # noqa: SLF001
                      FixedBodies.empty(), q_lower=lo, q_upper=hi, v_limit=v_lim, dt=1e-3,
                      self_collision=False)
    samples = 2000 if settings.quick else 20000
    with_clearance = _median_time(lambda: step.evade(q, v, report, M), samples)
    without = _median_time(lambda: bare.evade(q, v, report, M), samples)
    evaluate = _median_time(
        lambda: evaluation.evaluate(q, v, obstacles, 2.5, with_mass_matrix=True), samples)
    return {"fixed_primitives": step.fixed.num_primitives, "self_pairs": step.num_self_pairs,
            "critical_points": len(report), "with_clearance_us": with_clearance * 1e6,
            "without_clearance_us": without * 1e6, "evaluate_us": evaluate * 1e6,
            "ratio_with_over_without": with_clearance / without}
