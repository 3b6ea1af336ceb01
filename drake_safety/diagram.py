"""MakeSafetyDiagram: the whole safety system of the paper as one Drake diagram.

A station-like builder (after RussTedrake/manipulation's MakeHardwareStation): every part is a
named subsystem and the signals a script or notebook needs are exported ports, so the diagram
can be built, inspected, partly swapped and simulated.

The simulated world ("plant": the arm plus the scenario's model directives) and the
controllers' own model of the arm (``controller_plant``, world.py) are separate plants: gravity
compensation, the PID sizing check, the danger evaluations and the safety planner use the
controller plant; only the simulation uses the world (and, after the run, the ground-truth
clearance of clearance.py, which is computed from the logs rather than by a 1 kHz system).

    HumanBodies --poses (only with Meshcat)--> SceneGraph --> MeshcatVisualizer
         | true spheres --> SpherePerception --perceived SphereSet--> SafetyPlanner
    MultibodyPlant --measured [q; v]--> SafetyPlanner, PID, gravity compensation
    SafetyPlanner (danger at the measured state and at the plan's next or the commanded
         state, the mode machine, the plan) --planner_state--> Demultiplexer (C++)
         --commanded [q; v]--> PidController; the other pieces --> exported ports, loggers
    SafetyPlanner --request--> Replanner (off the tick, 100 Hz) --answer--> SafetyPlanner
    PID + gravity compensation (InverseDynamics) --> Adder --> Saturation --> plant actuation

Everything after the safety planner is Drake's C++ (Demultiplexer, PidController,
InverseDynamics in gravity-compensation mode, Adder, Saturation): the 1 kHz Python work is the
safety planner (its danger evaluations and mode logic), the perception sample and the people's
spheres. The PID's inputs are the safety planner's commanded state (clamped, never NaN: a NaN
input is a fault and a controlled stop) and the plant's own state, so nothing non-finite
enters it unless the simulated plant itself diverged (Saturation would pass a NaN on: it does
not clamp NaN).

Exported output ports: measured_state, commanded_state, planned_state, commanded_acceleration
(the feedforward's qddot), mode, virtual_forces,
status (SafetyPlanner.STATUS_FIELDS), planner_state, measured_summary, planned_summary,
max_di_measured, max_di_planned, obstacle_di (per obstacle, at the measured state),
obstacle_region (body region of each obstacle's worst point), min_perceived_distance,
replan_request, plan_answer, human_positions, effort, perceived_spheres, true_spheres,
measured_report, commanded_report, query_object; with ``perception.kind: camera`` also
point_cloud (CameraPerception's decimated foreground points). The camera kind replaces
SpherePerception by depth cameras (``AddCameraSensors``: RgbdSensor, VTK, and the sensor
model DepthCameraSensor: noise and faults -> ``<camera>.depth_image`` and
``<camera>.frame_time``) and CameraPerception reading only those images, their capture times
and the measured state (``AddCameraPerception``); HumanBodies then always registers its
geometry.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.controllers import InverseDynamics, PidController
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, Demultiplexer, Saturation

from drake_safety.bodies.fixed_bodies import FixedBodies, FixedBodiesOfWorld
from drake_safety.bodies.robot_spheres import LoadRobotSpheres, RobotSpheres
from drake_safety.core import kernels
from drake_safety.core.virtual_force import VirtualForceParams
from drake_safety.danger_evaluation import DangerEvaluation
from drake_safety.perception.depth_camera import AddSampledPoses
from drake_safety.planning.mode_machine import ModeParams
from drake_safety.planning.planners import DirectPlanner, RrtConnectPlanner
from drake_safety.planning.problem import JointLimits as PlanningJointLimits
from drake_safety.planning.problem import PathDanger
from drake_safety.planning.registry import PLANNERS
from drake_safety.planning.task_plan import ActivePlan, TaskTrajectory
from drake_safety.safety_step import ClearanceParams, SafetyStep
from drake_safety.scenario import Scenario, ScenarioError, ScenarioSource, ValidateScenario
from drake_safety.systems.camera_perception import (
    DISPLAYED_SPHERES_PER_OBSTACLE,
    AddCameraPerception,
)
from drake_safety.systems.depth_camera_sensor import AddCameraSensors
from drake_safety.systems.human_bodies import HumanBodies
from drake_safety.systems.replanner import Replanner
from drake_safety.systems.safety_planner import SafetyPlanner
from drake_safety.systems.safety_visualizer import SafetyVisualizer
from drake_safety.systems.sphere_perception import SpherePerception
from drake_safety.world import AddWorld, CheckOnlyArmMoves, MakeControllerPlant, WorldError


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


def MakeSafetyDiagram(scenario: Scenario, meshcat=None) -> Diagram:
    """Builds the safety diagram of ``scenario``; with ``meshcat``, adds the visualizers.

    Raises:
        ScenarioError: the scenario does not fit the model (joint count, limits).
    """
    kernels.warm_up()  # compile or load the 1 kHz kernels now, never inside a control tick
    builder = DiagramBuilder()
    where = ScenarioSource(scenario)
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, scenario.simulation.time_step)
    try:
        arm = AddWorld(plant, scenario.robot.model_url, scenario.directives,
                       scenario.robot.model_name)
        plant.Finalize()
        CheckOnlyArmMoves(plant, arm)
        controller_plant = MakeControllerPlant(
            plant, arm, scenario.robot.controller_model_url or scenario.robot.model_url)
    except WorldError as e:
        raise ScenarioError(f"{where}: {e}") from None
    spheres = LoadArmSpheres(scenario, where)
    n = controller_plant.num_velocities()
    if controller_plant.num_positions() != n or controller_plant.num_actuators() != n:
        raise ScenarioError(f"{where}: the arm must have one actuated 1-DoF joint per velocity")
    ValidateScenario(scenario, where, num_joints=n)
    plant.SetDefaultPositions(arm, np.asarray(scenario.robot.initial_q, float))

    q_lower, q_upper, v_limit, effort = JointLimits(controller_plant)
    configurations = [("robot.initial_q", scenario.robot.initial_q)] + [
        (f"task.waypoints[{i}]", w) for i, w in enumerate(scenario.task.waypoints)]
    for field, q_field in configurations:
        for k, q in enumerate(q_field):
            if not q_lower[k] <= q <= q_upper[k]:
                raise ScenarioError(f"{where}: {field}[{k}] = {q} is outside the joint limits "
                                    f"[{q_lower[k]:.3f}, {q_upper[k]:.3f}]")
    kp, ki, kd = AutoPidGains(controller_plant, scenario)
    _CheckPidStability(controller_plant, scenario, kd, where)

    sf = scenario.safety
    params = sf.danger_params()
    dt = scenario.simulation.control_period

    def evaluation(model=controller_plant, instance=None):
        # cap None = the arm's moving mass (danger_evaluation.MovingMass)
        try:
            return DangerEvaluation(model, spheres, params, sf.effective_mass_cap_kg,
                                    model_instance=instance, region_weights=sf.region_weights)
        except ValueError as e:  # the sphere file names bodies the model does not have
            raise ScenarioError(f"{where}: robot.spheres_url: {e}") from None

    def add(system, name):
        system.set_name(name)
        return builder.AddSystem(system)

    # People and obstacles are geometry only where something draws or renders them: SceneGraph
    # evaluates every source's poses on every plant step, which a headless run need not pay.
    # The camera perception renders them (perception role), so it always registers them.
    camera = scenario.perception.kind == "camera"
    if camera and not scenario.perception.cameras:
        raise ScenarioError(f"{where}: perception.cameras: kind camera needs a camera")
    humans = add(HumanBodies(scenario.humans,
                             scene_graph if (meshcat is not None or camera) else None,
                             people=scenario.people,
                             sample_period=scenario.simulation.control_period),
                 "human_bodies")
    if humans.source_id() is not None:
        poses = humans.geometry_pose_output
        if camera:  # one Python pose call per frame, not per plant step (depth_camera.py)
            poses = AddSampledPoses(builder, humans, scenario.perception.cameras[0].fps)
        builder.Connect(poses, scene_graph.get_source_pose_port(humans.source_id()))
    if camera:  # depth cameras (systems/depth_camera_sensor.py) -> CameraPerception
        images = AddCameraSensors(builder, scenario, scene_graph)
        perception = AddCameraPerception(builder, scenario, evaluation(),
                                         plant.get_state_output_port(arm), images, q_lower,
                                         q_upper)
    else:
        perception = add(SpherePerception(scenario.perception), "perception")
        builder.Connect(humans.true_spheres_output, perception.true_spheres_input)

    n_obstacles = max(humans.num_bodies, 1)
    forces = VirtualForceParams(
        km=sf.km, damping=sf.damping, extra_damping=sf.extra_damping,
        activation=sf.threshold if sf.activation is None else sf.activation,
        min_gradient=sf.min_distance_gradient, max_acceleration=sf.max_acceleration)
    fixed = WorldFixedBodies(scenario, plant, scene_graph, arm, where)
    v_safety = v_limit * sf.velocity_limit_scale

    def safety_step(evaluation):
        return SafetyStep(evaluation, forces, ScenarioClearance(scenario), fixed,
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

    state = plant.get_state_output_port(arm)
    perceived = perception.perceived_spheres_output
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
    commanded_state, mode = piece["commanded_state"], piece["mode"]
    builder.Connect(state, safety.measured_state_input)
    builder.Connect(perceived, safety.obstacles_input)
    builder.Connect(safety.request_output, replanner.request_input)
    builder.Connect(replanner.answer_output, safety.answer_input)
    builder.Connect(state, pid.get_input_port_estimated_state())
    builder.Connect(commanded_state, pid.get_input_port_desired_state())
    builder.Connect(pid.get_output_port_control(), torques.get_input_port(0))
    builder.Connect(state, gravity.get_input_port_estimated_state())
    if feedforward:
        builder.Connect(piece["commanded_acceleration"],
                        gravity.get_input_port_desired_acceleration())
    if c.gravity_compensation:
        builder.Connect(gravity.get_output_port_generalized_force(), torques.get_input_port(1))
    else:
        zero = add(ConstantVectorSource(np.zeros(n)), "no_feedforward")
        builder.Connect(zero.get_output_port(), torques.get_input_port(1))
    builder.Connect(torques.get_output_port(), limiter.get_input_port())
    builder.Connect(limiter.get_output_port(), plant.get_actuation_input_port(arm))

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat,
            MeshcatVisualizerParams(publish_period=scenario.visualization.publish_period,
                                    role=Role.kIllustration, prefix="visualizer"))
        if not scenario.visualization.show_grid:
            meshcat.SetProperty("/Grid", "visible", False)
        vis = add(SafetyVisualizer(
            meshcat, controller_plant, spheres, num_perceived_spheres=(
                DISPLAYED_SPHERES_PER_OBSTACLE * max(humans.num_bodies, 1) if camera
                else humans.num_spheres),
            num_critical_slots=len(spheres.body_names) * max(humans.num_bodies, 1),
            threshold=sf.threshold, publish_period=scenario.visualization.publish_period,
            with_point_cloud=camera), "safety_visualizer")
        builder.Connect(perceived, vis.GetInputPort("perceived_spheres"))
        builder.Connect(safety.commanded_report_output, vis.GetInputPort("report"))
        builder.Connect(mode, vis.GetInputPort("mode"))
        builder.Connect(state, vis.GetInputPort("state"))
        if camera:
            builder.Connect(perception.point_cloud_output, vis.GetInputPort("point_cloud"))

    exports = {
        "measured_state": state,
        "commanded_state": commanded_state,
        "planned_state": piece["planned_state"],
        "commanded_acceleration": piece["commanded_acceleration"],
        "mode": mode,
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
        "human_positions": humans.positions_output,
        "effort": limiter.get_output_port(),
        "perceived_spheres": perceived,
        "true_spheres": humans.true_spheres_output,
        "measured_report": safety.measured_report_output,
        "commanded_report": safety.commanded_report_output,
        "query_object": scene_graph.get_query_output_port(),
    }
    if camera:
        exports["point_cloud"] = perception.point_cloud_output
    for name, port in exports.items():
        builder.ExportOutput(port, name)
    diagram = builder.Build()
    diagram.set_name(f"safety_diagram[{scenario.name}]")
    return diagram


def ControllerPlant(diagram: Diagram) -> MultibodyPlant:
    """The controllers' own plant of the arm inside a ``MakeSafetyDiagram`` diagram."""
    return diagram.GetSubsystemByName("safety_planner").evaluation.plant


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

