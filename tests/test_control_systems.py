"""EffortLimiter, GravityCompensation, ClearanceMonitor and DangerEvaluator systems."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.core.danger import TABLE1
from drake_safety.core.spheres import SphereSet
from drake_safety.danger_evaluation import DangerEvaluation
from drake_safety.resources import AddDrakeSafetyPackage
from drake_safety.systems.clearance_monitor import FAR_AWAY_M, ClearanceMonitor
from drake_safety.systems.danger_evaluator import DangerEvaluator
from drake_safety.systems.effort_limiter import EffortLimiter
from drake_safety.systems.gravity_compensation import GravityCompensation

G = 9.81


def _arm_plant(time_step=0.0):
    plant = MultibodyPlant(time_step)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    parser.AddModels(url="package://drake_safety/planar_3dof.sdf")
    plant.Finalize()
    return plant


@pytest.fixture(scope="module")
def plant():
    return _arm_plant()


@pytest.fixture(scope="module")
def spheres():
    return LoadRobotSpheres("package://drake_safety/planar_3dof.spheres.yaml")


# ------------------------------------------------------------------------------ EffortLimiter


def _limit(feedback, feedforward, limits=(10.0, 5.0, 2.0)):
    limiter = EffortLimiter(np.array(limits))
    context = limiter.CreateDefaultContext()
    limiter.feedback_input.FixValue(context, np.asarray(feedback, float))
    limiter.feedforward_input.FixValue(context, np.asarray(feedforward, float))
    return (np.array(limiter.effort_output.Eval(context)),
            np.array(limiter.saturated_output.Eval(context)))


def test_effort_limiter_sums_and_clamps():
    effort, saturated = _limit([3.0, -7.0, 1.0], [1.0, 1.0, 5.0])
    np.testing.assert_array_equal(effort, [4.0, -5.0, 2.0])
    np.testing.assert_array_equal(saturated, [0.0, 1.0, 1.0])
    effort, saturated = _limit([-9.0, 2.0, -1.0], [-0.5, 2.9, -0.9])
    np.testing.assert_allclose(effort, [-9.5, 4.9, -1.9], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(saturated, [0.0, 0.0, 0.0])


def test_effort_limiter_turns_non_finite_into_zero():
    effort, saturated = _limit([np.nan, np.inf, 1.0], [0.0, 0.0, -np.inf])
    np.testing.assert_array_equal(effort, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(saturated, [1.0, 1.0, 1.0])
    effort, saturated = _limit([np.nan, 1.0, 1.0], [0.0, 1.0, 0.5])
    np.testing.assert_array_equal(effort, [0.0, 2.0, 1.5])
    np.testing.assert_array_equal(saturated, [1.0, 0.0, 0.0])


@pytest.mark.parametrize("limits", [[1.0, 0.0], [1.0, -2.0], [np.inf, 1.0], [np.nan, 1.0]])
def test_effort_limiter_rejects_bad_limits(limits):
    with pytest.raises(ValueError, match="effort limits"):
        EffortLimiter(np.array(limits))


# ------------------------------------------------------------------------ GravityCompensation


def _gravity_torque(plant, q):
    gravity = GravityCompensation(plant)
    context = gravity.CreateDefaultContext()
    gravity.state_input.FixValue(context, np.r_[q, np.zeros(3)])
    return np.array(gravity.torque_output.Eval(context))


def test_gravity_compensation_is_minus_tau_g(plant):
    context = plant.CreateDefaultContext()
    for q in ([0.3, -0.2, 0.4], [1.2, 0.7, -2.0], [-0.5, 2.5, 1.0]):
        plant.SetPositions(context, q)
        np.testing.assert_allclose(_gravity_torque(plant, q),
                                   -plant.CalcGravityGeneralizedForces(context), rtol=1e-12,
                                   atol=1e-12)


def test_gravity_compensation_hand_check_stretched_arm(plant):
    # q = 0, arm along +x; COMs at x = 0.2 (2 kg), 0.6 (1.5 kg), 1.0 (1 kg); positive q raises
    # the arm, so holding it takes a positive torque of g * sum(m_i x_i) about each joint
    expected = G * np.array([2 * 0.2 + 1.5 * 0.6 + 1.0 * 1.0,
                             1.5 * 0.2 + 1.0 * 0.6,
                             1.0 * 0.2])
    np.testing.assert_allclose(_gravity_torque(plant, np.zeros(3)), expected, rtol=1e-9)
    np.testing.assert_allclose(expected, [22.563, 8.829, 1.962], rtol=1e-12)
    # pointing straight up: no gravity torque
    np.testing.assert_allclose(_gravity_torque(plant, [np.pi / 2, 0.0, 0.0]), np.zeros(3),
                               atol=1e-12)


def test_gravity_compensation_nan_state_gives_zero(plant):
    np.testing.assert_array_equal(_gravity_torque(plant, [np.nan, 0.0, 0.0]), np.zeros(3))
    gravity = GravityCompensation(plant)
    context = gravity.CreateDefaultContext()
    gravity.state_input.FixValue(context, [0.1, 0.2, 0.3, np.nan, 0.0, 0.0])
    # only q matters; a NaN velocity does not make the torque NaN
    assert np.isfinite(gravity.torque_output.Eval(context)).all()


def _hold_still(with_gravity: bool, duration=1.0):
    """plant + (GravityCompensation or 0) + zero PID -> EffortLimiter -> actuation."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(_arm_plant(time_step=1e-3))
    effort = plant.GetEffortUpperLimits()
    limiter = builder.AddSystem(EffortLimiter(effort))
    pid = builder.AddSystem(PidController(np.zeros(3), np.zeros(3), np.zeros(3)))
    hold = np.array([0.3, -0.2, 0.4])
    target = builder.AddSystem(ConstantVectorSource(np.r_[hold, np.zeros(3)]))
    state = plant.get_state_output_port()
    builder.Connect(state, pid.get_input_port_estimated_state())
    builder.Connect(target.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(pid.get_output_port_control(), limiter.feedback_input)
    if with_gravity:
        gravity = builder.AddSystem(GravityCompensation(plant))
        builder.Connect(state, gravity.state_input)
        builder.Connect(gravity.torque_output, limiter.feedforward_input)
    else:
        zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
        builder.Connect(zero.get_output_port(), limiter.feedforward_input)
    builder.Connect(limiter.effort_output, plant.get_actuation_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(plant_context, hold)
    simulator.AdvanceTo(duration)
    return plant.GetPositions(plant_context) - hold


def test_gravity_compensation_holds_the_arm_still():
    drift = _hold_still(with_gravity=True)
    assert np.abs(drift).max() < 1e-3
    # the control experiment: without it the arm falls
    fall = _hold_still(with_gravity=False, duration=0.3)
    assert np.abs(fall).max() > 0.05


# --------------------------------------------------------------------------- ClearanceMonitor


def _robot_centres(plant, spheres, q):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    out = []
    for i in range(spheres.num_spheres):
        body = plant.GetBodyByName(spheres.body_names[spheres.link_of_sphere[i]])
        out.append(plant.EvalBodyPoseInWorld(context, body).multiply(spheres.p_BS[i]))
    return np.array(out)


def test_clearance_monitor_matches_brute_force(plant, spheres):
    monitor = ClearanceMonitor(DangerEvaluation(plant, spheres, TABLE1), num_obstacles=3)
    context = monitor.CreateDefaultContext()
    q = np.array([0.4, -0.6, 0.9])
    # obstacle 0: two spheres; obstacle 1 absent; obstacle 2 overlapping link3; id 7 ignored
    centres = np.array([[0.3, 0.0, 0.6], [0.9, 0.0, 0.9], [1.0, 0.0, 0.2], [0.1, 0.0, 0.1]])
    radii = np.array([0.1, 0.15, 0.1, 0.2])
    ids = np.array([0, 0, 2, 7])
    true_spheres = SphereSet(centres, radii, np.zeros((4, 3)), ids, 0.0)
    monitor.state_input.FixValue(context, np.r_[q, np.zeros(3)])
    monitor.true_spheres_input.FixValue(context, true_spheres)
    distances = np.array(monitor.distances_output.Eval(context))

    c = _robot_centres(plant, spheres, q)
    expected = np.full(3, FAR_AWAY_M)
    for h in range(4):
        if ids[h] >= 3:
            continue
        for i in range(len(c)):
            d = np.linalg.norm(c[i] - centres[h]) - spheres.radii[i] - radii[h]
            expected[ids[h]] = min(expected[ids[h]], d)
    np.testing.assert_allclose(distances, expected, rtol=0, atol=1e-12)
    assert distances[1] == FAR_AWAY_M
    assert distances[2] < 0  # overlap is negative
    assert distances[0] < 1.0


def test_clearance_monitor_no_spheres_is_far_away(plant, spheres):
    monitor = ClearanceMonitor(DangerEvaluation(plant, spheres, TABLE1), num_obstacles=2)
    context = monitor.CreateDefaultContext()
    monitor.state_input.FixValue(context, np.zeros(6))
    monitor.true_spheres_input.FixValue(context, SphereSet.empty())
    np.testing.assert_array_equal(monitor.distances_output.Eval(context), [FAR_AWAY_M] * 2)


# ---------------------------------------------------------------------------- DangerEvaluator


def test_danger_evaluator_ports_equal_the_evaluation(plant, spheres):
    system = DangerEvaluator(DangerEvaluation(plant, spheres, TABLE1, 4.5))
    reference = DangerEvaluation(plant, spheres, TABLE1, 4.5)
    context = system.CreateDefaultContext()
    context.SetTime(2.5)
    q, v = np.array([0.3, -0.4, 0.6]), np.array([0.4, -0.3, 0.5])
    obstacles = SphereSet([[0.5, 0.0, 0.55], [0.8, 0.0, 0.6], [1.25, 0.0, -0.05]],
                          [0.15, 0.12, 0.1], np.zeros((3, 3)), [0, 0, 1], 2.5)
    system.state_input.FixValue(context, np.r_[q, v])
    system.obstacles_input.FixValue(context, obstacles)
    report = system.report_output.Eval(context)
    expected = reference.evaluate(q, v, obstacles, 2.5)
    assert report.time == 2.5 and len(report) == len(expected) == 6
    for name in ("link", "obstacle", "distance", "approach_velocity", "effective_mass", "di",
                 "distance_gradient", "u", "p_robot"):
        np.testing.assert_array_equal(getattr(report, name), getattr(expected, name))
    assert system.max_danger_index_output.Eval(context)[0] == pytest.approx(expected.max_di)
    assert expected.max_di > 0.3
    assert system.min_distance_output.Eval(context)[0] == pytest.approx(expected.min_distance)
    # a new state is a new report (no stale cache)
    system.state_input.FixValue(context, np.zeros(6))
    expected = reference.evaluate(np.zeros(3), np.zeros(3), obstacles, 2.5)
    assert system.max_danger_index_output.Eval(context)[0] == pytest.approx(expected.max_di)
    np.testing.assert_array_equal(system.report_output.Eval(context).di, expected.di)


def test_danger_evaluator_without_obstacles(plant, spheres):
    system = DangerEvaluator(DangerEvaluation(plant, spheres, TABLE1))
    context = system.CreateDefaultContext()
    system.state_input.FixValue(context, np.zeros(6))
    system.obstacles_input.FixValue(context, SphereSet.empty())
    assert len(system.report_output.Eval(context)) == 0
    assert system.max_danger_index_output.Eval(context)[0] == 0.0
    assert system.min_distance_output.Eval(context)[0] == 1e3


def test_danger_evaluator_invalid_input_reports_problems(plant, spheres):
    system = DangerEvaluator(DangerEvaluation(plant, spheres, TABLE1))
    context = system.CreateDefaultContext()
    system.state_input.FixValue(context, [np.nan, 0, 0, 0, 0, 0])
    system.obstacles_input.FixValue(context, SphereSet([[1.0, 0.0, 0.3]], [0.1],
                                                       [[0.0, 0.0, 0.0]], [0], 0.0))
    report = system.report_output.Eval(context)
    assert not report.valid and len(report) == 0
    assert system.max_danger_index_output.Eval(context)[0] == 0.0
