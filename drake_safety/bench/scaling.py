"""The ``scaling`` section: evaluations per tick against obstacle spheres and joints."""

from __future__ import annotations

import os
import tempfile

import numpy as np

from drake_safety.bench.common import (
    CRS_MODEL,
    CRS_SPHERES,
    PLANAR_MODEL,
    PLANAR_SPHERES,
    PRIMARY,
    _median_time,
    _Settings,
    _slope,
)
from drake_safety.core.spheres import SphereSet


def _load_arm(url, spheres_url=None):
    """(plant, RobotSpheres) of a model; spheres generated from its geometry without a file."""
    from drake_safety.bodies.robot_spheres import LoadRobotSpheres
    from drake_safety.bodies.sphere_generation import GenerateRobotSpheres, LoadWeldedModel

    _, plant, scene_graph, _ = LoadWeldedModel(url)
    if spheres_url is None:
        spheres = GenerateRobotSpheres(plant, scene_graph).to_robot_spheres()
    else:
        spheres = LoadRobotSpheres(spheres_url)
    return plant, spheres


def _limits(plant):
    from drake_safety.diagram import JointLimits

    lower, upper, _, _ = JointLimits(plant)
    return lower, upper


def _obstacles_near(p_robot, num_spheres, num_obstacles, rng, stamp=0.0) -> SphereSet:
    """Obstacle spheres each 0.2-0.5 m from a random robot sphere centre (so they spread over
    the arm's reach), radii 0.03-0.1 m, moving at ~0.3 m/s; ids 0..num_obstacles-1."""
    anchors = p_robot[rng.integers(0, len(p_robot), num_spheres)]
    u = rng.normal(size=(num_spheres, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = anchors + u * rng.uniform(0.2, 0.5, (num_spheres, 1))
    return SphereSet(p, rng.uniform(0.03, 0.1, num_spheres),
                     rng.normal(scale=0.3, size=(num_spheres, 3)),
                     np.arange(num_spheres) % num_obstacles, stamp)


def _tick_workload(plant, spheres, params, cap, num_spheres, samples, rng, states=8):
    """Median time of three evaluations (measured, planned, commanded with M) [s]."""
    from drake_safety.danger_evaluation import DangerEvaluation

    evaluation = DangerEvaluation(plant, spheres, params, cap)
    lower, upper = _limits(plant)
    mid, half = 0.5 * (lower + upper), 0.5 * (upper - lower)
    q0 = mid + 0.6 * half * rng.uniform(-1, 1, len(lower))
    obstacles = _obstacles_near(evaluation.robot_sphere_centres(q0), num_spheres, 2,
                                rng)
    xs = [(np.clip(q0 + rng.normal(scale=0.05, size=len(q0)), lower, upper),
           rng.normal(scale=0.5, size=len(q0))) for _ in range(states)]
    dt = 1e-3
    k = [0]

    def tick():
        q, v = xs[k[0] % states]
        k[0] += 1
        evaluation.evaluate(q, v, obstacles, 0.0)
        evaluation.evaluate(q + v * dt, v, obstacles, 0.0)
        evaluation.evaluate(q - v * dt, v, obstacles, 0.0, with_mass_matrix=True)

    critical = len(evaluation.evaluate(*xs[0], obstacles))
    return _median_time(tick, samples), critical


def _bench_scaling(settings: _Settings) -> dict:
    from drake_safety.bodies.chain_model import WriteChainSdf
    from drake_safety.scenario import LoadScenario

    rng = np.random.default_rng(1)
    sc = LoadScenario(PRIMARY).safety
    params, cap = sc.danger_params(), sc.effective_mass_cap_kg
    n = settings.scaling_samples
    crs_plant, crs_spheres = _load_arm(CRS_MODEL, CRS_SPHERES)
    sphere_counts = [10, 40, 160, 640]
    by_spheres, critical_by_spheres = [], []
    for m in sphere_counts:
        t, critical = _tick_workload(crs_plant, crs_spheres, params, cap, m, n, rng)
        by_spheres.append(t * 1e6)
        critical_by_spheres.append(critical)

    arms = [("planar_3dof", PLANAR_MODEL, PLANAR_SPHERES), ("crs_a460", CRS_MODEL, None),
            ("chain_12dof", 12, None), ("chain_24dof", 24, None)]
    joints, by_joints, robot_spheres, names, critical_by_joints = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for name, model, spheres_url in arms:
            if name == "crs_a460":
                plant, spheres = crs_plant, crs_spheres
            else:
                if isinstance(model, int):
                    model = str(WriteChainSdf(os.path.join(tmp, f"{name}.sdf"), model))
                plant, spheres = _load_arm(model, spheres_url)
            t, critical = _tick_workload(plant, spheres, params, cap, 40, n, rng)
            critical_by_joints.append(critical)
            names.append(name)
            joints.append(plant.num_velocities())
            by_joints.append(t * 1e6)
            robot_spheres.append(spheres.num_spheres)
    i6 = joints.index(6)
    return {
        "workload": "3 x DangerEvaluation.evaluate per tick (measured, planned, commanded "
                    "with the mass matrix), median of many calls; 2 obstacles",
        "arm": "crs_a460", "obstacle_spheres": sphere_counts,
        "tick_us_by_spheres": by_spheres, "us_per_sphere": _slope(sphere_counts, by_spheres),
        "ratio_640_over_40": by_spheres[3] / by_spheres[1],
        "critical_points_by_spheres": critical_by_spheres,
        "arms": names, "joints": joints, "robot_spheres_by_arm": robot_spheres,
        "arm_obstacle_spheres": 40, "tick_us_by_joints": by_joints,
        "us_per_joint": _slope(joints, by_joints),
        "critical_points_by_joints": critical_by_joints,
        "ratio_24_over_6_joints": by_joints[-1] / by_joints[i6],
        "targets": {"ratio_640_over_40": 4.0, "ratio_24_over_6_joints": 4.5},
    }
