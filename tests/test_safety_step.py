"""The world's fixed bodies (bodies/fixed_bodies.py) and the bounded safety step (safety_step.py)
on the CRS A460 beside its table: what the safety system keeps clear of, checked against
Drake's exact geometry and by hand, and an escape that points into the table stopping short.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import Ellipsoid, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from drake_safety.bodies.fixed_bodies import FixedBodies, FixedBodiesOfWorld
from drake_safety.core import clearance_kernels as ck
from drake_safety.core.spheres import SphereSet
from drake_safety.diagram import JointLimits, MakeSafetySimulation, SafetyPlannerOf
from drake_safety.safety_step import ClearanceParams, SafetyStep, SelfSpherePairs
from drake_safety.scenario import LoadScenario
from drake_safety.world import AddWorld


@pytest.fixture(scope="module")
def crs():
    """The CRS world (plant + SceneGraph, finalized) of crs_fig7 and its diagram's safety
    step, evaluation and limits."""
    scenario = LoadScenario("crs_fig7")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    arm = AddWorld(plant, scenario.robot.model_url, scenario.directives,
                   scenario.robot.model_name)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    safety = SafetyPlannerOf(MakeSafetySimulation(scenario))
    return dict(plant=plant, scene_graph=scene_graph, arm=arm, diagram=diagram,
                context=context, step=safety.safety_step, evaluation=safety.evaluation)


def _query(crs, q=None):
    plant, scene_graph = crs["plant"], crs["scene_graph"]
    if q is not None:
        plant.SetPositions(plant.GetMyMutableContextFromRoot(crs["context"]), q)
    return scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(crs["context"]))


def test_the_crs_world_is_the_table_and_the_pedestal(crs):
    fixed = FixedBodiesOfWorld(crs["plant"], crs["scene_graph"].model_inspector(), crs["arm"])
    assert set(fixed.body_names) == {"table::table_top", "pedestal::pedestal_top"}
    kinds = {name: sorted(fixed.kind[fixed.body == k].tolist())
             for k, name in enumerate(fixed.body_names)}
    assert kinds["table::table_top"] == [ck.BOX] * 5  # the top and four legs
    assert kinds["pedestal::pedestal_top"] == sorted([ck.CYLINDER, ck.BOX])  # column, plate
    # the arm's base carries no collision geometry: no fixed body of the arm, no adjacency
    assert all(not a for a in fixed.adjacent)


def test_fixed_primitives_give_drakes_distances_from_any_point(crs):
    """For random world points, the smallest distance to each fixed body's primitives (through
    the kernel, a sphere of radius 0 at the point) is Drake's exact distance to that body's
    collision geometry."""
    fixed = FixedBodiesOfWorld(crs["plant"], crs["scene_graph"].model_inspector(), crs["arm"])
    inspector = crs["scene_graph"].model_inspector()
    plant = crs["plant"]
    query = _query(crs)
    rng = np.random.default_rng(3)
    points = rng.uniform([-0.4, -0.8, 0.0], [1.2, 0.8, 1.4], size=(150, 3))
    allowed = np.ones((1, len(fixed.body_names)), bool)
    for p in points:
        d, _, _, _ = ck.clearance_points(p[None], np.zeros(1), np.zeros(1, np.int64),
                                         fixed.kind, fixed.X_GW, fixed.dims, fixed.body,
                                         allowed, *(np.zeros(0, np.int64),) * 3, 0)
        exact = {}
        for r in query.ComputeSignedDistanceToPoint(p, 10.0):
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(r.id_G))
            name = f"{plant.GetModelInstanceName(body.model_instance())}::{body.name()}"
            exact[name] = min(exact.get(name, np.inf), r.distance)
        for k, name in enumerate(fixed.body_names):
            nearest = d[fixed.body == k].min()
            assert nearest == pytest.approx(exact[name], abs=1e-9), (p, name)


def test_an_ellipsoid_is_its_bounding_box_which_never_overestimates_the_distance():
    """A shape the kernels do not model exactly (an ellipsoid) becomes the box around it: the
    distance to it is never more than Drake's to the ellipsoid, and at most the box corner's
    distance from the ellipsoid less."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    body = plant.world_body()
    X = RigidTransform([0.5, 0.0, 0.3])
    plant.RegisterCollisionGeometry(body, X, Ellipsoid(0.3, 0.15, 0.1), "blob",
                                    ProximityProperties())
    plant.Finalize()
    diagram = builder.Build()
    fixed = FixedBodiesOfWorld(plant, scene_graph.model_inspector())
    assert fixed.body_names == ("WorldModelInstance::world",)
    assert fixed.kind.tolist() == [ck.BOX]
    np.testing.assert_allclose(fixed.dims, [[0.3, 0.15, 0.1]])
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(diagram.CreateDefaultContext()))
    rng = np.random.default_rng(4)
    allowed = np.ones((1, 1), bool)
    for p in X.translation() + rng.uniform(-0.6, 0.6, size=(100, 3)):
        (exact,) = query.ComputeSignedDistanceToPoint(p, 10.0)
        if exact.distance < 0:
            continue
        d, _, _, _ = ck.clearance_points(p[None], np.zeros(1), np.zeros(1, np.int64),
                                         fixed.kind, fixed.X_GW, fixed.dims, fixed.body,
                                         allowed, *(np.zeros(0, np.int64),) * 3, 0)
        assert d.min() <= exact.distance + 1e-9
        corner = np.linalg.norm([0.3, 0.15, 0.1]) - 0.1  # the box corner's excess at most
        assert d.min() >= exact.distance - corner - 1e-9


def test_fixed_bodies_refuse_inconsistent_arrays():
    with pytest.raises(ValueError, match="FixedBodies.X_GW must have shape"):
        FixedBodies(("x",), np.zeros(2), np.zeros((1, 3, 4)), np.zeros((1, 3)), np.zeros(1),
                    (frozenset(),))
    with pytest.raises(ValueError, match="must index body_names"):
        FixedBodies(("x",), np.zeros(1), np.zeros((1, 3, 4)), np.zeros((1, 3)), np.ones(1),
                    (frozenset(),))
    with pytest.raises(ValueError, match="finite"):
        FixedBodies(("x",), np.zeros(1), np.full((1, 3, 4), np.nan), np.zeros((1, 3)),
                    np.zeros(1), (frozenset(),))
    assert FixedBodies.empty().num_primitives == 0


def test_self_pairs_leave_out_neighbours_and_constant_distances(crs):
    """The CRS self pairs: only bodies no joint connects, and only pairs whose distance
    changes with q. The wrist centre's sphere (link4's last, on joint 5's axis) against the
    flange's spheres (which joint 5 turns about that centre) stays at a constant -2.4 cm:
    left out; link4's next sphere against the flange: in (the folded wrist)."""
    ev = crs["evaluation"]
    lo, hi, _, _ = JointLimits(ev.plant)
    i, j, group, names = SelfSpherePairs(ev, lo, hi)
    link = ev.spheres.link_of_sphere
    bodies = ev.spheres.body_names
    pairs = {(bodies[link[a]], bodies[link[b]]) for a, b in zip(i, j, strict=True)}
    assert pairs == set(names)
    for a, b in pairs:
        assert abs(int(a[-1]) - int(b[-1])) >= 2  # link k and link k+1 share a joint
    assert ("link4", "link6") in pairs
    link4 = ev.spheres.sphere_indices("link4")
    flange = set(ev.spheres.sphere_indices("link6").tolist())
    chosen = set(zip(i.tolist(), j.tolist(), strict=True))
    assert all((int(link4[-1]), f) not in chosen for f in flange)  # constant: out
    assert all((int(link4[-2]), f) in chosen for f in flange)  # varies with q5: in
    np.testing.assert_array_equal(np.unique(group), np.arange(len(names)))


def test_clearance_is_the_smallest_sphere_distance_by_brute_force(crs):
    """SafetyStep.clearance(q) against a brute force: the world part from Drake's exact
    distance of each robot sphere's centre (minus its radius), the self part from the sphere
    pairs written out here."""
    step, ev = crs["step"], crs["evaluation"]
    plant, inspector = crs["plant"], crs["scene_graph"].model_inspector()
    lo, hi, _, _ = JointLimits(ev.plant)
    i, j, _, _ = SelfSpherePairs(ev, lo, hi)
    r = ev.spheres.radii
    rng = np.random.default_rng(5)
    for q in rng.uniform(lo, hi, size=(25, 6)):
        world, own = step.clearance(q)
        centres = ev.robot_sphere_centres(q)
        query = _query(crs, q)
        expected_world = np.inf
        for k, c in enumerate(centres):
            for res in query.ComputeSignedDistanceToPoint(c, 10.0):
                body = plant.GetBodyFromFrameId(inspector.GetFrameId(res.id_G))
                if plant.IsAnchored(body):
                    expected_world = min(expected_world, res.distance - r[k])
        expected_self = min(np.linalg.norm(centres[a] - centres[b]) - r[a] - r[b]
                            for a, b in zip(i, j, strict=True))
        assert world == pytest.approx(expected_world, abs=1e-9)
        assert own == pytest.approx(expected_self, abs=1e-12)


def test_drakes_kinematics_give_the_same_step_and_clearance(crs):
    """An arm the compiled kinematics do not model takes Drake's sphere centres and Jacobians:
    the same step and clearance to rounding."""
    import copy

    step = crs["step"]
    slow = copy.copy(step)
    slow.evaluation = copy.copy(step.evaluation)
    slow.evaluation.kinematics = None
    slow._context = step.evaluation.plant.CreateDefaultContext()  # noqa: SLF001
    slow._p_WS = np.zeros_like(step._p_WS)  # noqa: SLF001
    slow.info = np.zeros(ck.NUM_INFO)
    rng = np.random.default_rng(6)
    lo, hi, _, _ = JointLimits(step.evaluation.plant)
    for q in rng.uniform(lo, hi, size=(10, 6)):
        v = rng.normal(size=6)
        M = step.evaluation.mass_matrix(q)
        np.testing.assert_allclose(slow.clearance(q), step.clearance(q), atol=1e-12)
        fast = step.stop(q, v, M)
        np.testing.assert_allclose(slow.stop(q, v, M), fast, atol=1e-12)


# ------------------------------------------------ an escape whose gradient points into the table

def _tool_point(step, q):
    return step.evaluation.robot_sphere_centres(q)[step.evaluation.spheres.sphere_indices(
        "link6")].mean(axis=0)


def test_an_escape_pushed_into_the_table_stops_short_of_it(crs):
    """A person's hand comes down on the flange from above (from 0.45 m to 0.12 m over it at
    0.5 m/s; the tool 9 cm over the table top) and pushes the escape straight down: run tick
    by tick on the safety step alone, the arm's spheres never come nearer the table than the
    standoff (to 0.1 mm), while without the world's clearance they enter it."""
    step, ev = crs["step"], crs["evaluation"]
    q0 = np.array([0.0, 1.35, 1.1, 0.0, 0.7, 0.0])
    start_world, _ = step.clearance(q0)
    assert 0.05 < start_world < 0.15
    flange = _tool_point(step, q0)

    def run(safety_step):  # the clearance is always measured with the table
        q, v = q0.copy(), np.zeros(6)
        lowest, pushed = np.inf, 0.0
        for k in range(2000):
            height = max(0.45 - 0.5 * k * 1e-3, 0.12)
            obstacles = SphereSet([flange + [0.0, 0.0, height]], [0.04],
                                  [[0.0, 0.0, -0.5 if height > 0.12 else 0.0]], [0], 0.0)
            report, M = ev.evaluate(q, v, obstacles, with_mass_matrix=True)
            pushed = max(pushed, report.max_di)
            q, v, _ = safety_step.evade(q, v, report, M)
            lowest = min(lowest, step.clearance(q)[0])
        return q, v, lowest, pushed

    _, _, lowest, pushed = run(step)
    assert pushed > 1.0  # the hand pushed hard
    assert lowest >= step.clearance_params.standoff_m - 1e-4
    blind = SafetyStep(ev, _forces(step), step.clearance_params, FixedBodies.empty(),
                       q_lower=step.limits[0], q_upper=step.limits[1],
                       v_limit=step.limits[2], dt=1e-3)
    _, _, lowest_blind, _ = run(blind)
    assert lowest_blind < 0  # without it, the spheres enter the table (sphere distance)


def _forces(step):
    from drake_safety.core.virtual_force import VirtualForceParams

    p = step.params
    return VirtualForceParams(km=p[ck.KM], damping=p[ck.DAMPING],
                              extra_damping=p[ck.EXTRA_DAMPING], activation=p[ck.ACTIVATION],
                              min_gradient=p[ck.MIN_GRADIENT],
                              max_acceleration=p[ck.MAX_ACCELERATION])


def test_clearance_params_are_validated():
    ClearanceParams()
    for bad in (dict(standoff_m=-0.1), dict(full_m=0.001, standoff_m=0.005),
                dict(influence_m=0.01), dict(approach_deceleration_m_s2=0.0),
                dict(max_point_speed_m_s=0.0), dict(limit_margin_rad=-1.0),
                dict(influence_m=float("nan"))):
        with pytest.raises(ValueError, match="ClearanceParams"):
            ClearanceParams(**bad)
    assert ClearanceParams(full_m=0.02, influence_m=0.05).k_repulsion == pytest.approx(
        (0.02 * 0.05 / 0.03) ** 2)


def test_the_replanners_clearance_floor_is_per_clearance_point(crs):
    """PathDanger refuses a configuration nearer than the standoff to a fixed body or to the
    arm itself; where the plan's start is already nearer (the flange 3 mm over the table, at
    rest after an escape), that one clearance point may not get nearer than it is at the
    start, and every other keeps the full standoff."""
    from drake_safety.core.spheres import SphereSet
    from drake_safety.planning.problem import JointLimits as PlanLimits
    from drake_safety.planning.problem import PathDanger, PlanningProblem

    step, ev = crs["step"], crs["evaluation"]
    danger = PathDanger(ev, 0.3, 0.7, clearance=step,
                        clearance_limit_m=step.clearance_params.standoff_m)
    far = SphereSet([[5.0, 5.0, 5.0]], [0.1], [[0.0, 0.0, 0.0]], [0], 0.0)

    def flange_table(q):
        return step.clearance(q)[0]

    # lean forward until the flange is 3 mm over the table (bisection on the shoulder)
    lo_q2, hi_q2 = 1.35, 1.57
    base = np.array([0.0, 1.35, 1.1, 0.0, 0.7, 0.0])
    for _ in range(60):
        mid = 0.5 * (lo_q2 + hi_q2)
        if flange_table(np.r_[0.0, mid, base[2:]]) > 0.003:
            lo_q2 = mid
        else:
            hi_q2 = mid
    q_start = np.r_[0.0, lo_q2, base[2:]]
    assert 0.0029 < flange_table(q_start) < 0.0031 < step.clearance_params.standoff_m
    zero = np.zeros(6)
    assert danger.di(q_start, zero, far) == float("inf")  # before limit(): the full standoff
    lo, hi, v_lim, _ = JointLimits(ev.plant)
    problem = PlanningProblem(q_start, base, 0.0, far,
                              PlanLimits(lo, hi, v_lim, np.full(6, 2.0)))
    danger.limit(problem)
    assert danger.di(q_start, zero, far) == 0.0  # the start itself: allowed
    assert danger.di(q_start - [0, 0.01, 0, 0, 0, 0], zero, far) == 0.0  # leaving it
    assert danger.di(q_start + [0, 0.005, 0, 0, 0, 0], zero, far) == float("inf")  # nearer
    # another clearance point (the flange against the forearm: the folded wrist) keeps the
    # full standoff, though the start's smallest clearance is below it
    folded = q_start.copy()
    for q5 in np.arange(0.7, 1.8, 0.01):
        folded[4] = q5
        if step.clearance(folded)[1] < step.clearance_params.standoff_m:
            break
    assert step.clearance(folded)[1] < step.clearance_params.standoff_m
    assert flange_table(folded) > 0.003  # the table is no nearer there
    assert danger.di(folded, zero, far) == float("inf")
