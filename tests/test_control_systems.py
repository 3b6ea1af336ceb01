"""The diagram's torque path (gravity compensation, sum, saturation) and DangerEvaluator."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics, PidController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, Saturation

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.core.danger import TABLE1
from drake_safety.core.spheres import SphereSet
from drake_safety.danger_evaluation import DangerEvaluation
from drake_safety.diagram import ControllerOf, MakeSafetySimulation, SafetyPlannerOf
from drake_safety.resources import AddDrakeSafetyPackage
from drake_safety.scenario import LoadScenario
from drake_safety.systems.danger_evaluator import DangerEvaluator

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


# ------------------------------------------------- the diagram's torque path (Drake's C++)


@pytest.fixture(scope="module")
def station():
    return MakeSafetySimulation(LoadScenario("planar_pass"))


def _limit(station, feedback, feedforward):
    """torque_sum (Adder) then effort_limiter (Saturation) of the diagram, in isolation."""
    adder = ControllerOf(station).GetSubsystemByName("torque_sum")
    context = adder.CreateDefaultContext()
    adder.get_input_port(0).FixValue(context, np.asarray(feedback, float))
    adder.get_input_port(1).FixValue(context, np.asarray(feedforward, float))
    total = np.array(adder.get_output_port().Eval(context))
    saturation = ControllerOf(station).GetSubsystemByName("effort_limiter")
    context = saturation.CreateDefaultContext()
    saturation.get_input_port().FixValue(context, total)
    return np.array(saturation.get_output_port().Eval(context))


def test_efforts_are_summed_and_clamped_to_the_models_limits(station):
    # planar_3dof.sdf: effort limits 60 / 30 / 12 N m
    np.testing.assert_array_equal(_limit(station, [30.0, -70.0, 1.0], [1.0, 1.0, 15.0]),
                                  [31.0, -30.0, 12.0])
    np.testing.assert_allclose(_limit(station, [-59.0, 2.0, -1.0], [-0.5, 2.9, -0.9]),
                               [-59.5, 4.9, -1.9], rtol=0, atol=1e-15)


def _feedforward(station, q, v=(0.0, 0.0, 0.0), a=(0.0, 0.0, 0.0)):
    """The station's feedforward torque at state (q, v) and commanded acceleration a."""
    feedforward = ControllerOf(station).GetSubsystemByName("feedforward")
    context = feedforward.CreateDefaultContext()
    feedforward.get_input_port_estimated_state().FixValue(context, np.r_[q, v])
    feedforward.get_input_port_desired_acceleration().FixValue(context, np.asarray(a, float))
    return np.array(feedforward.get_output_port_generalized_force().Eval(context))


def _gravity_torque(station, q):
    return _feedforward(station, q)


def test_the_feedforward_is_the_inverse_dynamics_at_the_commanded_acceleration(station, plant):
    """tau = M(q) a + C(q, v) v - tau_g(q) + B v (controller.acceleration_feedforward, the
    default), from the plant's own mass matrix, bias term and gravity, and the joints' viscous
    damping B (0.1 N m s/rad in planar_3dof.sdf), which Drake's inverse dynamics compensate."""
    from pydrake.multibody.tree import JointIndex

    joints = [plant.get_joint(JointIndex(j)) for j in range(plant.num_joints())]
    damping = np.array([j.default_damping() for j in joints if j.num_velocities() == 1])
    np.testing.assert_array_equal(damping, [0.1, 0.1, 0.1])
    context = plant.CreateDefaultContext()
    for q, v, a in (([0.3, -0.2, 0.4], [0.5, -1.0, 2.0], [3.0, -7.0, 20.0]),
                    ([1.2, 0.7, -2.0], [0.0, 0.0, 0.0], [-20.0, 5.0, 0.0])):
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        expected = (plant.CalcMassMatrix(context) @ a + plant.CalcBiasTerm(context)
                    - plant.CalcGravityGeneralizedForces(context) + damping * v)
        np.testing.assert_allclose(_feedforward(station, q, np.array(v), np.array(a)),
                                   expected, rtol=1e-12, atol=1e-12)


def test_without_acceleration_feedforward_it_is_gravity_compensation_alone():
    diagram = MakeSafetySimulation(LoadScenario(
        "planar_pass", overrides=["controller.acceleration_feedforward=false"]))
    feedforward = ControllerOf(diagram).GetSubsystemByName("feedforward")
    assert feedforward.num_input_ports() == 1  # no desired acceleration: gravity mode
    context = feedforward.CreateDefaultContext()
    feedforward.get_input_port_estimated_state().FixValue(context, np.r_[np.zeros(3),
                                                                         np.ones(3)])
    # q = 0 (stretched along +x), moving: gravity only (no velocity or inertia term)
    np.testing.assert_allclose(feedforward.get_output_port_generalized_force().Eval(context),
                               G * np.array([2.3, 0.9, 0.2]), rtol=1e-9)


def test_gravity_compensation_is_minus_tau_g(station, plant):
    context = plant.CreateDefaultContext()
    for q in ([0.3, -0.2, 0.4], [1.2, 0.7, -2.0], [-0.5, 2.5, 1.0]):
        plant.SetPositions(context, q)
        np.testing.assert_allclose(_gravity_torque(station, q),
                                   -plant.CalcGravityGeneralizedForces(context), rtol=1e-12,
                                   atol=1e-12)


def test_gravity_compensation_hand_check_stretched_arm(station):
    # q = 0, arm along +x; COMs at x = 0.2 (2 kg), 0.6 (1.5 kg), 1.0 (1 kg); positive q raises
    # the arm, so holding it takes a positive torque of g * sum(m_i x_i) about each joint
    expected = G * np.array([2 * 0.2 + 1.5 * 0.6 + 1.0 * 1.0,
                             1.5 * 0.2 + 1.0 * 0.6,
                             1.0 * 0.2])
    np.testing.assert_allclose(_gravity_torque(station, np.zeros(3)), expected, rtol=1e-9)
    np.testing.assert_allclose(expected, [22.563, 8.829, 1.962], rtol=1e-12)
    # pointing straight up: no gravity torque
    np.testing.assert_allclose(_gravity_torque(station, [np.pi / 2, 0.0, 0.0]), np.zeros(3),
                               atol=1e-12)


def _hold_still(with_gravity: bool, duration=1.0):
    """plant + (InverseDynamics gravity compensation or 0) + zero PID -> Adder -> Saturation."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(_arm_plant(time_step=1e-3))
    effort = plant.GetEffortUpperLimits()
    adder = builder.AddSystem(Adder(2, 3))
    limiter = builder.AddSystem(Saturation(-effort, effort))
    pid = builder.AddSystem(PidController(np.zeros(3), np.zeros(3), np.zeros(3)))
    hold = np.array([0.3, -0.2, 0.4])
    target = builder.AddSystem(ConstantVectorSource(np.r_[hold, np.zeros(3)]))
    state = plant.get_state_output_port()
    builder.Connect(state, pid.get_input_port_estimated_state())
    builder.Connect(target.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(pid.get_output_port_control(), adder.get_input_port(0))
    if with_gravity:
        model = _arm_plant()  # InverseDynamics keeps a pointer: the plant must outlive it
        gravity = builder.AddSystem(InverseDynamics(
            model, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        builder.Connect(state, gravity.get_input_port_estimated_state())
        builder.Connect(gravity.get_output_port_generalized_force(), adder.get_input_port(1))
    else:
        zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
        builder.Connect(zero.get_output_port(), adder.get_input_port(1))
    builder.Connect(adder.get_output_port(), limiter.get_input_port())
    builder.Connect(limiter.get_output_port(), plant.get_actuation_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(plant_context, hold)
    simulator.AdvanceTo(duration)
    drift = plant.GetPositions(plant_context) - hold
    del simulator, diagram  # before the controller model they point to
    return drift


def test_gravity_compensation_holds_the_arm_still():
    drift = _hold_still(with_gravity=True)
    assert np.abs(drift).max() < 1e-3
    # the control experiment: without it the arm falls
    fall = _hold_still(with_gravity=False, duration=0.3)
    assert np.abs(fall).max() > 0.05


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


def test_a_gated_evaluator_evaluates_only_in_its_modes(plant, spheres):
    system = DangerEvaluator(DangerEvaluation(plant, spheres, TABLE1, 4.5), active_modes=(0,))
    context = system.CreateDefaultContext()
    system.state_input.FixValue(context, np.r_[np.zeros(3), 0.5, 0.0, 0.0])
    near = SphereSet([[0.9, 0.0, 0.3]], [0.1], [[0.0, 0.0, -0.5]], [0], 0.0)
    system.obstacles_input.FixValue(context, near)
    system.mode_input.FixValue(context, [0.0])  # NOMINAL: evaluated
    report = system.report_output.Eval(context)
    assert len(report) == 3 and report.max_di > 0
    for mode in (1.0, 2.0, 3.0):  # evasive, holding, fault: not needed, not computed
        system.mode_input.FixValue(context, [mode])
        report = system.report_output.Eval(context)
        assert len(report) == 0 and report.valid and report.max_di == 0.0


def test_the_split_planner_state_gives_each_export_its_slice():
    """The C++ Demultiplexers of planner_state give the PID, the feedforward and the exported
    ports exactly their slices of the planner's state (offsets written out by hand for n = 3,
    K = 1: commanded 0-5, forces 6-8, mode 9, status 10-29, planned 30-35, measured summary
    36-39 = [max DI, min distance, DI, region], planned summary 40-43, commanded acceleration
    44-46)."""
    from drake_safety.systems.safety_planner import STATUS_FIELDS, SafetyPlanner

    diagram = MakeSafetySimulation(LoadScenario("planar_pass"))
    context = diagram.CreateDefaultContext()
    safety = SafetyPlannerOf(diagram)
    assert len(STATUS_FIELDS) == 20
    assert SafetyPlanner.state_layout(3, 1) == (6, 3, 1, 20, 6, 4, 4, 3)
    x = np.arange(47, dtype=float) * 0.1  # a made-up planner state
    safety.GetMyMutableContextFromRoot(context).SetDiscreteState(x)
    expected = {"commanded_state": x[0:6], "virtual_forces": x[6:9], "mode": x[9:10],
                "status": x[10:30], "planned_state": x[30:36], "measured_summary": x[36:40],
                "max_di_measured": x[36:37], "min_perceived_distance": x[37:38],
                "obstacle_di": x[38:39], "obstacle_region": x[39:40],
                "planned_summary": x[40:44], "max_di_planned": x[40:41],
                "commanded_acceleration": x[44:47], "planner_state": x}
    for port, value in expected.items():
        np.testing.assert_array_equal(diagram.GetOutputPort(port).Eval(context), value,
                                      err_msg=port)
    pid = ControllerOf(diagram).GetSubsystemByName("pid")
    np.testing.assert_array_equal(
        pid.get_input_port_desired_state().Eval(pid.GetMyContextFromRoot(context)), x[:6])
    feedforward = ControllerOf(diagram).GetSubsystemByName("feedforward")
    np.testing.assert_array_equal(feedforward.get_input_port_desired_acceleration().Eval(
        feedforward.GetMyContextFromRoot(context)), x[44:47])
    parts = safety.split_state(x)
    for name, value in expected.items():
        if name in parts:
            np.testing.assert_array_equal(parts[name], value)
    assert SafetyPlanner.status_field(x[10:30], "plan_id") == x[10 + 10]
    assert SafetyPlanner.status_field(x[10:24], "perception_stamp") == x[10 + 13]


def test_the_summary_port_carries_the_four_signals(plant, spheres):
    system = DangerEvaluator(DangerEvaluation(plant, spheres, TABLE1, 4.5), num_obstacles=2)
    context = system.CreateDefaultContext()
    system.state_input.FixValue(context, np.r_[np.zeros(3), 0.5, 0.0, 0.0])
    system.obstacles_input.FixValue(context, SphereSet(
        [[0.9, 0.0, 0.3], [0.3, 0.0, -0.3]], [0.1, 0.1], np.zeros((2, 3)), [0, 1], 0.0))
    parts = system.split_summary(system.summary_output.Eval(context))
    np.testing.assert_array_equal(parts["max_danger_index"],
                                  system.max_danger_index_output.Eval(context))
    np.testing.assert_array_equal(parts["min_distance"], system.min_distance_output.Eval(context))
    np.testing.assert_array_equal(parts["obstacle_danger_index"],
                                  system.obstacle_danger_output.Eval(context))
    np.testing.assert_array_equal(parts["obstacle_region"],
                                  system.obstacle_region_output.Eval(context))
    assert parts["max_danger_index"][0] > 0


def test_worst_point_per_obstacle_matches_a_row_scan(plant, spheres):
    """The per-obstacle worst DI and its region against a plain scan of the report's rows."""
    from drake_safety.danger_evaluation import DangerReport

    system = DangerEvaluator(DangerEvaluation(plant, spheres, TABLE1, 4.5), num_obstacles=3)
    rng = np.random.default_rng(3)
    for _ in range(50):
        m = int(rng.integers(0, 12))
        z = np.zeros(m)
        z3 = np.zeros((m, 3))
        di = rng.choice([0.0, 0.2, 0.5, 1.0], m)  # ties and zeros on purpose
        report = DangerReport(0.0, rng.integers(0, 3, m), rng.integers(-1, 5, m), z3, z3, z3,
                              z, z, z, z, z, z, di, np.zeros((m, 3)),
                              region=rng.integers(-1, 12, m))
        expected_di, expected_region = np.zeros(3), np.full(3, -1.0)
        for row in range(m):
            k = report.obstacle[row]
            if 0 <= k < 3 and report.di[row] > expected_di[k]:
                expected_di[k], expected_region[k] = report.di[row], report.region[row]
        got_di, got_region = system._worst_per_obstacle(report)
        np.testing.assert_array_equal(got_di, expected_di)
        np.testing.assert_array_equal(got_region, expected_region)
