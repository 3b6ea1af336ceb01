"""MakeSafetyController: everything that decides, as one Drake diagram with named ports.

The controller side of the station/controller split (after RussTedrake/manipulation's hardware
station and Drake's ``examples/hardware_sim``): it reads the arm's estimated state and the
people's perceived spheres, and decides the arm's desired state and torque. It never touches
the simulated world's plant: it builds its own models from the scenario (``ControllerModels``:
the controllers' plant of the arm, welded where the directives put its base, and the world's
fixed bodies the safety step keeps clear of), so the same controller drives the simulated
station (station.py) or a real arm.

    people.spheres (a SphereSet) --> SafetyPlanner
      (or: <camera>.depth_image, .frame_time --> CameraPerception --> SafetyPlanner)
    <arm>.state_estimated --> SafetyPlanner, PID, feedforward (InverseDynamics)
    SafetyPlanner (the danger index, eqs 1-6 at each link's critical point; the virtual-force
         planner, eqs 7-10; the mode machine) --planner_state--> Demultiplexer (C++)
         --commanded [q; v]--> PidController; --commanded qddot--> InverseDynamics
    SafetyPlanner --request--> Replanner (off the tick) --answer--> SafetyPlanner
    PID + feedforward --> Adder --> Saturation --> <arm>.torque

Input ports: ``<arm>.state_estimated`` ([q; v], the arm's 2n state), ``people.spheres``
(a ``SphereSet``) or, for ``perception.kind: camera``, per camera ``<camera>.depth_image``,
``<camera>.frame_time`` and the optional ``<camera>.warmup_frames``, which the controller's
CameraPerception (the depth pipeline and the tracker, systems/camera_perception.py) turns into
spheres, ``<arm>.status_ok`` (1 while the arm's status is
fresh; 0 is a fault and a controlled stop; unconnected: always fresh).

Output ports: ``<arm>.desired_state`` (the safety planner's commanded [q; v], what a
position-controlled arm tracks), ``<arm>.torque`` (the saturated PID + feedforward torque, what
a torque-driven simulated arm takes), ``<arm>.feedforward_torque`` (the feedforward alone:
gravity and M(q) qdd_commanded, what an arm with its own joint servo adds to it; over LCM),
and the planner's signals: commanded_state,
planned_state, commanded_acceleration, mode, virtual_forces, status, planner_state,
measured_summary, planned_summary, max_di_measured, max_di_planned, obstacle_di,
obstacle_region, min_perceived_distance, replan_request, plan_answer, measured_report,
commanded_report (camera: also perceived_spheres, the camera perception's, and
point_cloud). ``<arm>`` is the arm's model instance name (``ControllerModels.arm``).

Everything after the safety planner is Drake's C++ (Demultiplexer, PidController,
InverseDynamics, Adder, Saturation): the 1 kHz Python work is the safety planner (its danger
evaluations and mode logic). The PID's inputs are the safety planner's commanded state
(clamped, never NaN: a NaN input is a fault and a controlled stop) and the measured state.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.controllers import InverseDynamics, PidController
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    Demultiplexer,
    Saturation,
)

from drake_safety.bodies.fixed_bodies import FixedBodies, FixedBodiesOfWorld
from drake_safety.bodies.robot_spheres import LoadRobotSpheres, RobotSpheres
from drake_safety.core import kernels
from drake_safety.core.virtual_force import VirtualForceParams
from drake_safety.danger_evaluation import DangerEvaluation
from drake_safety.planning.mode_machine import ModeParams
from drake_safety.planning.planners import DirectPlanner, RrtConnectPlanner
from drake_safety.planning.problem import JointLimits as PlanningJointLimits
from drake_safety.planning.problem import PathDanger
from drake_safety.planning.registry import PLANNERS
from drake_safety.planning.task_plan import ActivePlan, TaskTrajectory
from drake_safety.safety_step import ClearanceParams, SafetyStep
from drake_safety.scenario import Scenario, ScenarioError, ScenarioSource, ValidateScenario
from drake_safety.systems.camera_perception import MakeCameraPerception
from drake_safety.systems.depth_camera_sensor import CameraPortNames
from drake_safety.systems.replanner import Replanner
from drake_safety.systems.safety_planner import SafetyPlanner
from drake_safety.world import AddFinalizedWorld, MakeControllerPlant, WorldError


def LoadArmSpheres(scenario: Scenario, where: str) -> RobotSpheres:
    """The sphere sets of ``robot.spheres_url``; ScenarioError naming ``where`` if unusable."""
    try:
        return LoadRobotSpheres(scenario.robot.spheres_url)
    except (OSError, ValueError) as e:
        raise ScenarioError(f"{where}: robot.spheres_url: {e}") from None


def _MassMatrixDiagonalRange(plant, scenario: Scenario):
    """(min, max) of each M_jj over the initial configuration, the task waypoints and a spread
    of configurations within the joint limits (a folded arm has the smallest M_jj)."""
    context = plant.CreateDefaultContext()
    q_lower, q_upper, _, _ = JointLimits(plant)
    samples = [scenario.robot.initial_q, *scenario.task.waypoints]
    samples += [q_lower + f * (q_upper - q_lower) for f in np.linspace(0.0, 1.0, 7)]
    samples += [np.r_[0.0, q_upper[1:]], np.r_[0.0, q_lower[1:]]]
    samples += [np.zeros(plant.num_positions())]
    lo = np.full(plant.num_velocities(), np.inf)
    hi = np.zeros(plant.num_velocities())
    for q in samples:
        plant.SetPositions(context, np.clip(np.asarray(q, float), q_lower, q_upper))
        diag = np.diag(plant.CalcMassMatrix(context))
        lo, hi = np.minimum(lo, diag), np.maximum(hi, diag)
    return lo, hi


#: Auto-sized kd stays below this fraction of the discrete stability bound kd dt / M_jj < 0.5.
AUTO_KD_STABILITY_FRACTION = 0.4


def AutoPidGains(plant, scenario: Scenario):
    """PID gains for the controller plant where the scenario leaves them empty ([]).

    Per joint j, with M_jj's range over the configurations of :func:`_MassMatrixDiagonalRange`
    and the bandwidth ω = ``controller.auto_bandwidth_rad_s``: a critically damped joint of
    the largest inertia, ``kp = M_max ω²``, ``kd = 2 M_max ω``, then kd capped at
    ``0.4 · 0.5 · M_min / dt`` (inside the explicit-PID bound of ``_CheckPidStability``) with kp
    lowered to keep the damping ratio (``kp = kd² / (4 M_max)``); ki = 0. Gravity is
    compensated separately, so no integral action is needed to hold a pose.

    Returns:
        (kp, ki, kd) arrays, the scenario's own numbers wherever it gives them.
    """
    c = scenario.controller
    lo, hi = _MassMatrixDiagonalRange(plant, scenario)
    w = c.auto_bandwidth_rad_s
    dt = scenario.simulation.time_step
    kd = np.minimum(2.0 * hi * w, AUTO_KD_STABILITY_FRACTION * 0.5 * lo / dt)
    kp = np.minimum(hi * w * w, kd * kd / (4.0 * hi))
    n = plant.num_velocities()
    def pick(given, auto):
        return (np.asarray(given, float) if len(given) else auto)
    return pick(c.kp, kp), pick(c.ki, np.zeros(n)), pick(c.kd, kd)


def _CheckPidStability(plant, scenario: Scenario, kd, where: str) -> None:
    """An explicit PD on a discrete plant goes unstable when kd dt / M_jj >~ 1: refuse such
    gains. M_jj is taken as its smallest over the initial configuration, the task
    waypoints and a spread of configurations within the joint limits (a folded arm has the
    smallest M_jj)."""
    m_jj, _ = _MassMatrixDiagonalRange(plant, scenario)
    ratio = np.asarray(kd, float) * scenario.simulation.time_step / m_jj
    for j, r in enumerate(ratio):
        if r >= 0.5:
            raise ScenarioError(
                f"{where}: controller.kd[{j}] = {kd[j]:g} gives "
                f"kd*dt/M_jj = {r:.2f} >= 0.5 on joint {j + 1} (M_jj = {m_jj[j]:.4f} kg m^2): "
                "the discrete PID would go unstable; lower kd or the time step")


def JointLimits(plant: MultibodyPlant):
    """(q_lower, q_upper, v_limit, effort_limit) with finite defaults where the model has none
    (+-pi rad, 2 rad/s, 100 N m)."""
    return (_limits(plant, "GetPositionLowerLimits", -np.pi),
            _limits(plant, "GetPositionUpperLimits", np.pi),
            _limits(plant, "GetVelocityUpperLimits", 2.0),
            _limits(plant, "GetEffortUpperLimits", 100.0))


def _limits(plant, name, default):
    a = np.asarray(getattr(plant, name)(), float)
    return np.where(np.isfinite(a), a, default)


def NumObstacles(scenario: Scenario) -> int:
    """The obstacles the safety planner keeps one danger index for: the plain moving bodies
    and the people (HumanBodies' order), at least one slot."""
    return max(len(scenario.obstacles) + len(scenario.people), 1)


@dataclasses.dataclass(frozen=True)
class ControllerModels:
    """What the controller knows of the world, built from the scenario alone.

    Attributes:
        plant: the controllers' own finalized continuous plant of the arm
            (``robot.controller_model_url`` or the model), its base welded where the
            directives put the arm's.
        fixed_bodies: the world's fixed collision geometry (``safety.clearance.world``),
            taken from the controller's own parse of the directives.
        spheres: the arm's sphere sets (``robot.spheres_url``).
        arm: the arm's name in port names (``ControllerModels.arm``).
    """

    plant: MultibodyPlant
    fixed_bodies: FixedBodies
    spheres: RobotSpheres
    arm: str


def MakeControllerModels(scenario: Scenario) -> ControllerModels:
    """Parses the scenario's world (the directives and the arm) into a model of the
    controller's own, checks it (one actuated 1-DoF joint per velocity, the scenario's joint
    counts and limits) and derives the controller plant and the fixed bodies from it. This is
    the controller's copy of the world description, not the simulated plant.

    Raises:
        ScenarioError: the scenario does not fit the model (joint count, limits).
    """
    where = ScenarioSource(scenario)
    builder = DiagramBuilder()  # only to own the parse's SceneGraph; never built
    world, scene_graph = AddMultibodyPlantSceneGraph(builder, scenario.simulation.time_step)
    try:
        arm = AddFinalizedWorld(world, scenario.robot, scenario.directives)
        plant = MakeControllerPlant(
            world, arm, scenario.robot.controller_model_url or scenario.robot.model_url)
    except WorldError as e:
        raise ScenarioError(f"{where}: {e}") from None
    spheres = LoadArmSpheres(scenario, where)
    n = plant.num_velocities()
    if plant.num_positions() != n or plant.num_actuators() != n:
        raise ScenarioError(f"{where}: the arm must have one actuated 1-DoF joint per velocity")
    ValidateScenario(scenario, where, num_joints=n)
    q_lower, q_upper, _, _ = JointLimits(plant)
    configurations = [("robot.initial_q", scenario.robot.initial_q)] + [
        (f"task.waypoints[{i}]", w) for i, w in enumerate(scenario.task.waypoints)]
    for field, q_field in configurations:
        for k, q in enumerate(q_field):
            if not q_lower[k] <= q <= q_upper[k]:
                raise ScenarioError(f"{where}: {field}[{k}] = {q} is outside the joint limits "
                                    f"[{q_lower[k]:.3f}, {q_upper[k]:.3f}]")
    fixed = WorldFixedBodies(scenario, world, scene_graph, arm, where)
    return ControllerModels(plant, fixed, spheres, world.GetModelInstanceName(arm))


def MakeEvaluation(scenario: Scenario, models: ControllerModels) -> DangerEvaluation:
    """A DangerEvaluation (eqs 1-6) of the controller plant with the scenario's safety
    parameters; each user (safety planner, replanner, camera self-filter) owns its own."""
    sf = scenario.safety
    try:  # cap None = the arm's moving mass (danger_evaluation.MovingMass)
        return DangerEvaluation(models.plant, models.spheres, sf.danger_params(),
                                sf.effective_mass_cap_kg, region_weights=sf.region_weights)
    except ValueError as e:  # the sphere file names bodies the model does not have
        raise ScenarioError(f"{ScenarioSource(scenario)}: robot.spheres_url: {e}") from None


def MakeSafetyController(scenario: Scenario, models: ControllerModels | None = None) -> Diagram:
    """Builds the controller of ``scenario`` (module docstring); ``models`` from
    ``MakeControllerModels(scenario)`` unless given.

    Raises:
        ScenarioError: the scenario does not fit the model (joint count, limits, PID gains).
    """
    kernels.warm_up()  # compile or load the 1 kHz kernels now, never inside a control tick
    models = MakeControllerModels(scenario) if models is None else models
    where = ScenarioSource(scenario)
    controller_plant, arm = models.plant, models.arm
    n = controller_plant.num_velocities()
    q_lower, q_upper, v_limit, effort = JointLimits(controller_plant)
    kp, ki, kd = AutoPidGains(controller_plant, scenario)
    _CheckPidStability(controller_plant, scenario, kd, where)

    builder = DiagramBuilder()
    sf = scenario.safety
    dt = scenario.simulation.control_period

    def evaluation():
        return MakeEvaluation(scenario, models)

    def add(system, name):
        system.set_name(name)
        return builder.AddSystem(system)

    camera = scenario.perception.kind == "camera"
    if camera:  # the depth images -> CameraPerception (its robot self-filter: the state)
        perception = add(MakeCameraPerception(scenario, evaluation(), q_lower, q_upper),
                         "perception")
        perceived = perception.perceived_spheres_output
    else:  # the station's sphere sensor delivers the spheres: the planner reads its input
        perception = perceived = None  # (a PassThrough would deep-copy the set every tick)
    forces = VirtualForceParams(
        km=sf.km, damping=sf.damping, extra_damping=sf.extra_damping,
        activation=sf.threshold if sf.activation is None else sf.activation,
        min_gradient=sf.min_distance_gradient, max_acceleration=sf.max_acceleration)
    v_safety = v_limit * sf.velocity_limit_scale

    def safety_step(evaluation):
        return SafetyStep(evaluation, forces, ScenarioClearance(scenario), models.fixed_bodies,
                          q_lower=q_lower, q_upper=q_upper, v_limit=v_safety, dt=dt,
                          self_collision=sf.clearance.self_collision)
    rp = scenario.replanner
    modes = ModeParams(threshold=sf.threshold, dt=dt, hold_time=sf.hold_time_s,
                       blocked_time=sf.blocked_time_s, replan_timeout=rp.timeout_s,
                       backoff_initial=rp.backoff_initial_s, backoff_cap=rp.backoff_cap_s,
                       shortcut_period=rp.shortcut_period_s,
                       shortcut_lead=ShortcutLead(scenario),
                       shortcut_gain=rp.shortcut_min_gain_s)
    plan_limits = PlanLimits(scenario, (q_lower, q_upper, v_limit))
    task_trajectory = TaskTrajectory(scenario.task.times, scenario.task.waypoints)
    initial_plan = ActivePlan.sample(task_trajectory, 0, task_trajectory.start_time(), dt)
    n_obstacles = NumObstacles(scenario)
    planner_evaluation = evaluation()
    safety = add(SafetyPlanner(
        planner_evaluation, forces, modes, initial_plan, q_lower=q_lower, q_upper=q_upper,
        v_limit=v_safety, num_obstacles=n_obstacles,
        rest_speed=sf.rest_speed_rad_s, stale_timeout=scenario.perception.stale_timeout_s,
        enabled=sf.enabled, step=safety_step(planner_evaluation),
        shortcut_limits=plan_limits, scene_change_m=rp.shortcut_scene_change_m,
        settled_speed=rp.shortcut_settled_speed_m_s), "safety_planner")
    replanner_evaluation = evaluation()
    replanner = add(MakeReplanner(scenario, replanner_evaluation, task_trajectory,
                                  (q_lower, q_upper, v_limit),
                                  safety_step(replanner_evaluation)), "replanner")

    c = scenario.controller
    pid = add(PidController(kp, ki, kd), "pid")
    # InverseDynamics keeps a pointer to controller_plant; the DangerEvaluations (Python
    # objects the safety planner and the replanner own) keep the plant alive as long as the
    # diagram.
    feedforward = c.gravity_compensation and c.acceleration_feedforward
    gravity = add(InverseDynamics(
        controller_plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics if feedforward
        else InverseDynamics.InverseDynamicsMode.kGravityCompensation), "feedforward")
    torques = add(Adder(2, n), "torque_sum")
    limiter = add(Saturation(-effort, effort), "effort_limiter")

    # The planner's state, split in C++: what the PID and the loggers read every tick costs
    # no Python call.
    layout = SafetyPlanner.state_layout(n, n_obstacles)
    parts = add(Demultiplexer(list(layout)), "planner_state_split")
    builder.Connect(safety.planner_state_output, parts.get_input_port(0))
    piece = {name: parts.get_output_port(k)
             for k, name in enumerate(SafetyPlanner.LAYOUT_NAMES)}
    summaries = {}
    for which in ("measured", "planned"):
        split = add(Demultiplexer([1, 1, n_obstacles, n_obstacles]), f"{which}_summary_split")
        builder.Connect(piece[f"{which}_summary"], split.get_input_port(0))
        summaries[which] = [split.get_output_port(k) for k in range(4)]
    commanded_state = piece["commanded_state"]
    state = f"{arm}.state_estimated"  # one exported input feeds every reader of it
    builder.ExportInput(safety.measured_state_input, state)
    if perceived is not None:
        builder.Connect(perceived, safety.obstacles_input)
    builder.Connect(safety.request_output, replanner.request_input)
    builder.Connect(replanner.answer_output, safety.answer_input)
    builder.ConnectInput(state, pid.get_input_port_estimated_state())
    builder.Connect(commanded_state, pid.get_input_port_desired_state())
    builder.Connect(pid.get_output_port_control(), torques.get_input_port(0))
    builder.ConnectInput(state, gravity.get_input_port_estimated_state())
    if feedforward:
        builder.Connect(piece["commanded_acceleration"],
                        gravity.get_input_port_desired_acceleration())
    if c.gravity_compensation:
        feedforward_torque = gravity.get_output_port_generalized_force()
    else:
        feedforward_torque = add(ConstantVectorSource(np.zeros(n)),
                                 "no_feedforward").get_output_port()
    builder.Connect(feedforward_torque, torques.get_input_port(1))
    builder.Connect(torques.get_output_port(), limiter.get_input_port())

    if camera:
        builder.ConnectInput(state, perception.measured_state_input)
        for name in scenario.perception.cameras:
            names = CameraPortNames(name.name)
            for port_name, port in zip(names, perception.camera_ports(name.name), strict=True):
                builder.ExportInput(port, port_name)
    else:
        builder.ExportInput(safety.obstacles_input, "people.spheres")
    builder.ExportInput(safety.arm_status_ok_input, f"{arm}.status_ok")
    exports = {
        f"{arm}.desired_state": commanded_state,
        f"{arm}.torque": limiter.get_output_port(),
        f"{arm}.feedforward_torque": feedforward_torque,
        "commanded_state": commanded_state,
        "planned_state": piece["planned_state"],
        "commanded_acceleration": piece["commanded_acceleration"],
        "mode": piece["mode"],
        "virtual_forces": piece["virtual_forces"],
        "status": piece["status"],
        "max_di_measured": summaries["measured"][0],
        "max_di_planned": summaries["planned"][0],
        "planner_state": safety.planner_state_output,
        "measured_summary": piece["measured_summary"],
        "planned_summary": piece["planned_summary"],
        "obstacle_di": summaries["measured"][2],
        "obstacle_region": summaries["measured"][3],
        "min_perceived_distance": summaries["measured"][1],
        "replan_request": safety.request_output,
        "plan_answer": replanner.answer_output,
        "measured_report": safety.measured_report_output,
        "commanded_report": safety.commanded_report_output,
    }
    if camera:
        exports["perceived_spheres"] = perceived
        exports["point_cloud"] = perception.point_cloud_output
    for name, port in exports.items():
        builder.ExportOutput(port, name)
    diagram = builder.Build()
    diagram.set_name("controller")
    return diagram


def WorldFixedBodies(scenario: Scenario, plant, scene_graph, arm, where: str) -> FixedBodies:
    """The fixed bodies the safety system keeps clear of (``safety.clearance.world``): every
    collision geometry welded to the world plant (bodies/fixed_bodies.py), taken once."""
    if not scenario.safety.clearance.world:
        return FixedBodies.empty()
    try:
        return FixedBodiesOfWorld(plant, scene_graph.model_inspector(), arm)
    except ValueError as e:
        raise ScenarioError(f"{where}: directives: {e}") from None


def ScenarioClearance(scenario: Scenario) -> ClearanceParams:
    """``safety.clearance``, ``max_point_speed_m_s`` and ``joint_limit_margin_rad`` as the
    safety step's ClearanceParams."""
    sf, cl = scenario.safety, scenario.safety.clearance
    return ClearanceParams(cl.standoff_m, cl.influence_m, cl.full_m,
                           cl.approach_deceleration_m_s2, sf.max_point_speed_m_s,
                           sf.joint_limit_margin_rad)


def PlanLimits(scenario: Scenario, limits) -> PlanningJointLimits:
    """The limits of replanned paths: the model's joint box, ``task.replan_speed_rad_s``
    (capped by the model's velocity limits, scaled as the safety planner clamps them) and
    ``replanner.acceleration_limit_rad_s2``. ``limits``: (q_lower, q_upper, v_limit)."""
    q_lower, q_upper, v_limit = limits
    # the safety planner clamps commanded speeds to the scaled limits: plans stay inside them
    speed = np.minimum(scenario.task.replan_speed_rad_s,
                       v_limit * scenario.safety.velocity_limit_scale)
    return PlanningJointLimits(q_lower, q_upper, speed,
                               np.full(len(speed), scenario.replanner.acceleration_limit_rad_s2))


def ShortcutLead(scenario: Scenario) -> float:
    """How far ahead of its request a shortcut takes over: the replanner's latency and poll
    period plus two control periods (its answer is published at the first poll after the
    latency and read on the next tick), on the control grid [s]."""
    rp, dt = scenario.replanner, scenario.simulation.control_period
    return float(np.ceil((rp.latency_s + rp.poll_period_s) / dt - 1e-9) + 2) * dt


def MakeReplanner(scenario: Scenario, evaluation: DangerEvaluation, task_trajectory,
                  limits, clearance: SafetyStep | None = None) -> Replanner:
    """The scenario's replanner (``replanner:``): its planner, checked by ``PathDanger`` with
    its own DangerEvaluation (and, with ``clearance``, against the world's fixed bodies and
    the arm itself), for paths within ``PlanLimits``. Shortcuts (plans from a moving start)
    are planned by the same planner, or by RRT-Connect when it is ``trajopt`` (whose program
    starts at rest)."""
    rp = scenario.replanner
    danger = PathDanger(evaluation, scenario.safety.threshold, rp.danger_margin,
                        check_step_s=rp.check_step_s, clearance=clearance,
                        clearance_limit_m=scenario.safety.clearance.standoff_m)
    planner = PLANNERS[rp.planner](danger)
    if isinstance(planner, RrtConnectPlanner):
        planner.max_iterations = rp.max_iterations
    shortcut_planner = (planner if isinstance(planner, (RrtConnectPlanner, DirectPlanner))
                        else RrtConnectPlanner(danger, max_iterations=rp.max_iterations))
    return Replanner(planner, scenario.task.waypoints[-1], PlanLimits(scenario, limits),
                     task_trajectory, latency=rp.latency_s, poll_period=rp.poll_period_s,
                     seed=rp.seed, control_period=scenario.simulation.control_period,
                     shortcut_planner=shortcut_planner)

