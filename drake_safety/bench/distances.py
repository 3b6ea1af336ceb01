"""The ``distances`` section: sphere-set distances against SceneGraph's signed distances."""

from __future__ import annotations

import gc
import math
import time

import numpy as np

from drake_safety.bench.common import PRIMARY, _best_time, _Settings
from drake_safety.bench.scaling import _limits
from drake_safety.core.spheres import SphereSet


def _bench_distances(settings: _Settings, person_time: float = 3.0) -> dict:
    """Sphere distances (DangerEvaluation's critical points) against SceneGraph's exact signed
    distances, CRS arm vs the two people of crs_two_people at ``person_time``."""
    from pydrake.geometry import (
        Capsule,
        CollisionFilterDeclaration,
        GeometrySet,
        Role,
        Sphere,
    )
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
    from pydrake.systems.framework import DiagramBuilder

    from drake_safety.bodies.person import PersonModel
    from drake_safety.bodies.robot_spheres import LoadRobotSpheres
    from drake_safety.danger_evaluation import DangerEvaluation
    from drake_safety.scenario import LoadScenario
    from drake_safety.world import AddWorld

    scenario = LoadScenario(PRIMARY)
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    arm = AddWorld(plant, scenario.robot.model_url, scenario.directives,
                   scenario.robot.model_name)
    people = [PersonModel(cfg, k) for k, cfg in enumerate(scenario.people)]
    person_ids = []
    p_list, r_list, id_list = [], [], []
    for k, person in enumerate(people):
        R_WG, p_WG = person.segment_poses_at(person_time)
        ids = []
        for s, shape in enumerate(person.segment_shapes):
            geometry = Sphere(shape.radius) if shape.kind == "sphere" else \
                Capsule(shape.radius, shape.length)
            ids.append(plant.RegisterCollisionGeometry(
                plant.world_body(), RigidTransform(RotationMatrix(R_WG[s]), p_WG[s]), geometry,
                f"{person.name}/{shape.name}", CoulombFriction(0.5, 0.5)))
        person_ids.append(ids)
        p, _ = person.spheres_at(person_time)
        p_list.append(p)
        r_list.append(person.radii)
        id_list.append(np.full(len(person.radii), k))
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    sg_context = sg.GetMyMutableContextFromRoot(context)
    obstacles = SphereSet(np.concatenate(p_list), np.concatenate(r_list),
                          np.zeros((sum(len(r) for r in r_list), 3)), np.concatenate(id_list),
                          person_time)

    spheres = LoadRobotSpheres(scenario.robot.spheres_url)
    evaluation = DangerEvaluation(plant, spheres, scenario.safety.danger_params(),
                                  scenario.safety.effective_mass_cap_kg, model_instance=arm)
    link_ids = [list(plant.GetCollisionGeometriesForBody(plant.GetBodyByName(b, arm)))
                for b in spheres.body_names]
    # One-call alternative: SceneGraph's pairwise query with every pair but (link, person)
    # filtered out.
    robot_set = GeometrySet([g for ids in link_ids for g in ids])
    all_people = [g for ids in person_ids for g in ids]
    inspector = sg.model_inspector()
    others = [g for g in inspector.GetAllGeometryIds(Role.kProximity)
              if g not in set(all_people) and g not in {x for ids in link_ids for x in ids}]
    sg.collision_filter_manager(sg_context).Apply(
        CollisionFilterDeclaration().ExcludeWithin(robot_set)
        .ExcludeBetween(robot_set, GeometrySet(others))
        .ExcludeWithin(GeometrySet(all_people))
        .ExcludeBetween(GeometrySet(all_people), GeometrySet(others)))
    owner = {}
    for k, ids in enumerate(link_ids):
        owner.update({g: ("link", k) for g in ids})
    for k, ids in enumerate(person_ids):
        owner.update({g: ("person", k) for g in ids})

    rng = np.random.default_rng(2)
    lower, upper = _limits(plant)
    n_cfg = settings.distance_configs
    Q = lower + (upper - lower) * rng.uniform(size=(n_cfg, len(lower)))
    v0 = np.zeros(plant.num_velocities())
    query_port = sg.get_query_output_port()
    L, P = len(link_ids), len(people)

    # Warm-ups: first calls (JIT-compiled kernels, SceneGraph's caches) are not timed.
    plant.SetPositions(plant_context, arm, Q[0])
    query_port.Eval(sg_context).ComputeSignedDistancePairClosestPoints(link_ids[0][0],
                                                                       person_ids[0][0])
    for _ in range(3):
        evaluation.evaluate(Q[0], v0, obstacles)
    exact = np.full((n_cfg, L, P), np.inf)

    def pair_queries():
        for c, q in enumerate(Q):
            plant.SetPositions(plant_context, arm, q)
            query = query_port.Eval(sg_context)
            for k, a_ids in enumerate(link_ids):
                for p, b_ids in enumerate(person_ids):
                    exact[c, k, p] = min(
                        query.ComputeSignedDistancePairClosestPoints(a, b).distance
                        for a in a_ids for b in b_ids)

    reports = []

    def sphere_evaluations():
        reports.clear()
        for q in Q:
            reports.append(evaluation.evaluate(q, v0, obstacles))

    # The two passes the speed-up compares, alternated and each the best of its repeats: a
    # slow phase of a shared machine during one pass would otherwise decide the ratio.
    gc.collect()
    t_pairs = t_eval = math.inf
    for _ in range(settings.distance_repeats):
        t_pairs = min(t_pairs, _best_time(pair_queries, 1))
        t_eval = min(t_eval, _best_time(sphere_evaluations, 1))

    pairwise = np.full((n_cfg, L, P), np.inf)
    t0 = time.perf_counter()
    try:
        for c, q in enumerate(Q):
            plant.SetPositions(plant_context, arm, q)
            for r in query_port.Eval(sg_context).ComputeSignedDistancePairwiseClosestPoints():
                a, b = owner.get(r.id_A), owner.get(r.id_B)
                if a is None or b is None or a[0] == b[0]:
                    continue
                (k, p) = (a[1], b[1]) if a[0] == "link" else (b[1], a[1])
                pairwise[c, k, p] = min(pairwise[c, k, p], r.distance)
        t_pairwise = time.perf_counter() - t0
        pairwise_diff = float(np.nanmax(np.abs(pairwise - exact)))
    except RuntimeError:  # a shape pair SceneGraph cannot do in one call
        t_pairwise, pairwise_diff = math.nan, math.nan

    sphere = np.full((n_cfg, L, P), np.inf)
    for c, report in enumerate(reports):
        for k, p, d in zip(report.link, report.obstacle, report.distance, strict=True):
            sphere[c, int(k), int(p)] = min(sphere[c, int(k), int(p)], d)

    t0 = time.perf_counter()
    for q in Q:  # sphere pairs directly: centres from the kinematics, min per (link, person)
        p_R = evaluation.robot_sphere_centres(np.asarray(q))
        d = np.linalg.norm(p_R[:, None] - obstacles.p_WC[None], axis=2) \
            - spheres.radii[:, None] - obstacles.radii[None]
        np.minimum.reduceat(np.minimum.reduceat(d, [0] + list(
            np.flatnonzero(np.diff(spheres.link_of_sphere)) + 1), axis=0),
            [0] + list(np.flatnonzero(np.diff(obstacles.obstacle_ids)) + 1), axis=1)
    t_direct = time.perf_counter() - t0

    over = sphere > np.maximum(exact, 0.0) + 1e-9
    clear = exact >= 0.0
    under = (exact - sphere)[clear & np.isfinite(sphere)]
    return {
        "robot": plant.GetModelInstanceName(arm), "people": [p.name for p in people],
        "person_time_s": person_time,
        "configurations": n_cfg, "pairs": int(L * P * n_cfg),
        "geometry_pairs_per_configuration": int(sum(len(a) for a in link_ids)
                                                * len(all_people)),
        "robot_spheres": spheres.num_spheres, "person_spheres": len(obstacles),
        "exact_pair_queries_s": t_pairs, "exact_pairwise_query_s": t_pairwise,
        "sphere_evaluate_s": t_eval, "sphere_distances_only_s": t_direct,
        "speedup_vs_scenegraph": t_pairs / t_eval,
        "speedup_pairwise_query_vs_evaluate": t_pairwise / t_eval,
        "speedup_vs_scenegraph_distances_only": t_pairs / t_direct,
        "pairwise_query_max_difference_m": pairwise_diff,
        "over_estimates": int(over.sum()),
        "over_estimate_rule": "sphere distance > max(exact, 0) + 1e-9 (in penetration the "
                              "spheres must say penetration too)",
        "penetrating_pairs": int((~clear).sum()),
        "max_under_estimate_m": float(under.max()) if under.size else math.nan,
        "median_under_estimate_m": float(np.median(under)) if under.size else math.nan,
    }
