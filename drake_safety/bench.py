"""``drake-safety bench``: how fast the safety system is, measured in one run.

Sections (keys of the JSON ``run_benchmarks`` returns; ``format_table`` prints them):

* ``safety_tick``: everything the safety systems compute in one control tick (the danger
  evaluations at the measured and planned states, at the commanded state while evasive, the
  planner's update), timed as the Simulator calls it: the real diagram (``MakeSafetySimulation``
  with loggers on ``run.LOGGED_PORTS``) runs headless over nominal and evasive phases while
  timing wrappers accumulate ``perf_counter`` time per (subsystem, tick). The wrappers are put
  on the callbacks the systems hand to Drake (output-port calcs, periodic / per-step events):
  those are bound at construction, so the bench patches the ``Declare*`` methods of the
  diagram's Python system classes while it builds the diagram and restores them at once; the
  wrappers time only while the bench runs the simulator. Time is exclusive (a calc that pulls an
  upstream calc is not charged for it), keyed by subsystem name (``SAFETY_SYSTEMS``) and by the
  context time in control periods. ``DangerEvaluation.evaluate`` is also wrapped per instance,
  to count evaluations per tick. Primary scenario crs_two_people, also planar_clear.
* ``closed_loop``: ``SimulateScenario`` (headless, its loggers) against a bare Drake loop of
  the same world and duration (discrete MultibodyPlant + SceneGraph from ``world.AddWorld``,
  PidController with the diagram's gains, gravity compensation when the scenario has it, a
  TrajectorySource of the nominal task trajectory, two loggers), built and timed in this run,
  in pairs back to back: the median of the pairs' ratios (a slow phase of a shared machine
  slows both runs of a pair).
* ``scaling``: three evaluations per tick (measured, planned, commanded with the mass matrix)
  timed directly against obstacle sphere count (CRS arm) and joint count (planar 3, CRS 6,
  generated 12- and 24-joint chains).
* ``distances``: sphere-set distances against SceneGraph's exact signed distances for the CRS
  arm and the two people of crs_two_people (conservativeness and speed: the pair queries and
  the evaluations alternated, each the best of three passes).
* ``startup``: ``python -c`` subprocesses from start to the first simulated tick of crs_fig7.
* ``micro``: the pure-math micro-benchmarks (vectorised against loops).
* ``replanning``: every replan request of a run of ``REPLAN_SCENARIOS``, planned again by each
  planner (planning/planners.py) with several seeds: planning time and success.
* ``floor``: what the 1 kHz path costs before the safety system computes anything: a Python
  LeafSystem that only reads a 12-vector input and writes an 80-vector state each tick
  (periodic discrete update; unrestricted update with an abstract state, as the planner and
  the perception have), and the package's three 1 kHz Python systems wired as in the
  diagram with empty callbacks, per tick of the simulator's wall time; the run's loggers
  (``run.LOGGED_PORTS``' widths at 1 kHz); and one crs_two_people
  evaluation (measured state, 76 obstacle spheres) in a tight loop, whole and its Drake calls
  (SetPositions + CalcMassMatrix) and its compiled kernel call alone (also for planar_clear's
  2 obstacle spheres: the call's fixed cost), to set against ``safety_tick``'s in-simulator
  ``evaluate_mean_us``.
* ``camera``: the depth-camera pipeline's cost per frame (``CAMERA_SCENARIOS`` headless: the
  wall time of each ``CameraPerception`` update, i.e. depth pipeline and tracker, from the
  frame log; since issue #16 the render and the stereo noise are the sensor model's update,
  ``DepthCameraSensor``, and not in it), the spheres it delivers and the run's real-time
  factor.

The machines this runs on are shared and noisy: comparisons are ratios of timings taken back
to back in the same process; nothing here is asserted in the tests.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import gc
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

from drake_safety.core.danger import TABLE1, danger_index
from drake_safety.core.spheres import SphereSet, find_critical_points, find_critical_points_numpy
from drake_safety.diagram import HumanBodiesOf, ReplannerOf, SafetyPlannerOf, WorldPlant
from drake_safety.planning.task_plan import TaskTrajectory

#: The depth-camera scenarios of the ``camera`` section.
CAMERA_SCENARIOS = ("crs_fig7_camera", "crs_two_people_camera")
#: The subsystems whose work is "the safety tick" (those present in the diagram are summed).
SAFETY_SYSTEMS = ("safety_planner",)
#: Scenarios whose replan requests the ``replanning`` section plans again with every planner.
REPLAN_SCENARIOS = ("planar_clear", "planar_return", "crs_fig7", "crs_two_people")
#: trajopt only on these: on the CRS requests one call takes 30-145 s (measured once, with
#: this bench before the restriction; docs/planning.md), which would blow the bench's budget.
TRAJOPT_SCENARIOS = ("planar_clear", "planar_return")
#: Scenarios of safety_tick and closed_loop; the first is the issue's primary.
SCENARIOS = ("crs_two_people", "planar_clear")
PRIMARY = SCENARIOS[0]
#: The CRS arm (scaling and distances).
CRS_MODEL = "package://drake_safety/crs_a460.sdf"
CRS_SPHERES = "package://drake_safety/crs_a460.spheres.yaml"
PLANAR_MODEL = "package://drake_safety/planar_3dof.sdf"
PLANAR_SPHERES = "package://drake_safety/planar_3dof.spheres.yaml"

#: LeafSystem methods that hand Drake a callback bound at construction.
_CALLBACK_DECLARATIONS = (
    "DeclareVectorOutputPort", "DeclareAbstractOutputPort",
    "DeclarePeriodicDiscreteUpdateEvent", "DeclarePeriodicUnrestrictedUpdateEvent",
    "DeclarePeriodicPublishEvent", "DeclarePerStepDiscreteUpdateEvent",
    "DeclarePerStepUnrestrictedUpdateEvent", "DeclarePerStepPublishEvent",
)


class _Settings:
    def __init__(self, quick: bool):
        self.quick = quick
        # Simulated seconds: crs_two_people turns evasive at ~1.53 s, planar_clear at ~1.29 s.
        self.tick_duration = {"crs_two_people": 1.8, "planar_clear": 1.5} if quick else \
            {"crs_two_people": 4.0, "planar_clear": 3.0}
        self.loop_duration = 0.3 if quick else 3.0
        self.loop_pairs = 1 if quick else 3
        self.scaling_samples = 40 if quick else 300
        self.distance_configs = 100 if quick else 1000
        self.distance_repeats = 1 if quick else 3
        self.startup_runs = 2
        self.micro_repeats = 3 if quick else 7
        self.replan_scenarios = REPLAN_SCENARIOS[:1] if quick else REPLAN_SCENARIOS
        self.replan_seeds = 1 if quick else 5
        self.camera_duration = 1.0 if quick else 4.0
        self.floor_duration = 0.5 if quick else 3.0


# ------------------------------------------------------------------------------ helpers


def _stats_us(seconds) -> dict:
    a = np.asarray(seconds, float) * 1e6
    if a.size == 0:
        return {"ticks": 0, "median_us": math.nan, "p99_us": math.nan, "max_us": math.nan,
                "mean_us": math.nan}
    return {"ticks": int(a.size), "median_us": float(np.median(a)),
            "p99_us": float(np.percentile(a, 99)), "max_us": float(a.max()),
            "mean_us": float(a.mean())}


def _best_time(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _median_time(fn, samples: int, warmup: int = 5) -> float:
    for _ in range(warmup):
        fn()
    times = np.empty(samples)
    for k in range(samples):
        t0 = time.perf_counter()
        fn()
        times[k] = time.perf_counter() - t0
    return float(np.median(times))


def _slope(x, y) -> float:
    return float(np.polyfit(np.asarray(x, float), np.asarray(y, float), 1)[0])


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None  # strict JSON has no NaN / inf
    return x


# ------------------------------------------------------------------- safety tick timing


class _TickTimer:
    """Exclusive time per (subsystem name, tick) of wrapped Drake callbacks: wall
    (perf_counter) and this thread's CPU time (thread_time: not charged for preemption by other
    processes on a shared machine)."""

    def __init__(self, period: float):
        self.period = float(period)
        self.active = False
        self.time = collections.defaultdict(lambda: collections.defaultdict(float))
        self.cpu = collections.defaultdict(lambda: collections.defaultdict(float))
        self.calls = collections.defaultdict(lambda: collections.defaultdict(int))
        self.evals = collections.defaultdict(lambda: collections.defaultdict(int))
        self.eval_time = collections.defaultdict(lambda: collections.defaultdict(float))
        self._stack: list[list[float]] = []  # [child wall, child cpu] per frame
        self._tick = None

    def timed(self, system, fn):
        """``fn`` (a callback of ``system`` taking a Context first) timed while active."""
        if getattr(fn, "_bench_timed", False):
            return fn
        timer = self

        def wrapper(*args, **kwargs):
            if not timer.active or not args:
                return fn(*args, **kwargs)
            get_time = getattr(args[0], "get_time", None)
            if get_time is None:
                return fn(*args, **kwargs)
            tick = int(round(get_time() / timer.period))
            stack = timer._stack
            outer = timer._tick
            timer._tick = tick
            stack.append([0.0, 0.0])
            c0 = time.thread_time()
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - t0
                cpu = time.thread_time() - c0
                child, child_cpu = stack.pop()
                if stack:
                    stack[-1][0] += elapsed
                    stack[-1][1] += cpu
                timer._tick = outer
                name = system.get_name()
                timer.time[name][tick] += elapsed - child
                timer.cpu[name][tick] += cpu - child_cpu
                timer.calls[name][tick] += 1

        wrapper._bench_timed = True
        return wrapper

    def count_evaluations(self, name: str, obj) -> bool:
        """Wraps ``obj.evaluate`` (instance attribute) to count calls per tick; False if not
        possible."""
        fn = getattr(obj, "evaluate", None)
        if fn is None or getattr(fn, "_bench_timed", False):
            return False
        timer = self

        def evaluate(*args, **kwargs):
            tick = timer._tick
            if not timer.active or tick is None:
                return fn(*args, **kwargs)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                timer.eval_time[name][tick] += time.perf_counter() - t0
                timer.evals[name][tick] += 1

        evaluate._bench_timed = True
        try:
            obj.evaluate = evaluate
        except (AttributeError, TypeError):
            return False
        return True


def _is_callback(x) -> bool:
    return callable(x) and not isinstance(x, type)


def _declaring(original, timer: _TickTimer):
    def declare(self, *args, **kwargs):
        args = [timer.timed(self, a) if _is_callback(a) else a for a in args]
        kwargs = {k: timer.timed(self, v) if _is_callback(v) else v for k, v in kwargs.items()}
        return original(self, *args, **kwargs)
    return declare


@contextlib.contextmanager
def _timed_declarations(classes, timer: _TickTimer):
    """While open, systems of ``classes`` constructed get their Drake callbacks wrapped by
    ``timer``; the classes are restored on exit."""
    saved = []
    try:
        for cls in classes:
            for name in _CALLBACK_DECLARATIONS:
                original = getattr(cls, name, None)
                if original is None:
                    continue
                saved.append((cls, name, name in cls.__dict__, cls.__dict__.get(name)))
                setattr(cls, name, _declaring(original, timer))
        yield
    finally:
        for cls, name, had_own, value in reversed(saved):
            if had_own:
                setattr(cls, name, value)
            else:
                delattr(cls, name)


def _leaf_systems(diagram) -> list:
    """Every leaf system of a diagram, through its nested diagrams (station, controller)."""
    from pydrake.systems.framework import Diagram

    leaves = []
    for system in diagram.GetSystems():
        leaves += _leaf_systems(system) if isinstance(system, Diagram) else [system]
    return leaves


def _python_system_classes(diagram) -> list[type]:
    """The Python-defined LeafSystem classes of a diagram (not pydrake's own)."""
    from pydrake.systems.framework import LeafSystem

    classes = []
    for system in _leaf_systems(diagram):
        cls = type(system)
        if (isinstance(system, LeafSystem) and not cls.__module__.startswith("pydrake")
                and cls not in classes):
            classes.append(cls)
    return classes


def _evaluation_objects(system) -> list:
    """Attributes of a system with an ``evaluate`` method (its DangerEvaluation(s))."""
    found = []
    for value in getattr(system, "__dict__", {}).values():
        if not isinstance(value, type) and callable(getattr(value, "evaluate", None)) \
                and all(value is not f for f in found):
            found.append(value)
    return found


def _bench_safety_tick(name: str, duration: float) -> dict:
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from drake_safety.diagram import MakeSafetySimulation
    from drake_safety.run import LOGGED_PORTS
    from drake_safety.scenario import LoadScenario

    scenario = LoadScenario(name)
    dt = scenario.simulation.control_period
    timer = _TickTimer(dt)
    classes = _python_system_classes(MakeSafetySimulation(scenario))  # a probe, discarded
    with _timed_declarations(classes, timer):
        station = MakeSafetySimulation(scenario)
    builder = DiagramBuilder()
    builder.AddSystem(station)
    station.set_name("simulation")
    for port in LOGGED_PORTS:  # as SimulateScenario logs them
        if station.HasOutputPort(port):
            LogVectorOutput(station.GetOutputPort(port), builder, dt)
    # The mode, to tell nominal from evasive ticks (a C++ port: adds no Python work).
    mode_logger = LogVectorOutput(station.GetOutputPort("mode"), builder, dt)
    diagram = builder.Build()
    leaves = {system.get_name(): system for system in _leaf_systems(station)}
    present = [s for s in SAFETY_SYSTEMS if s in leaves]
    counted = {}
    for s in present:
        objs = _evaluation_objects(leaves[s])
        counted[s] = sum(timer.count_evaluations(s, o) for o in objs)

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    gc.collect()
    timer.active = True
    t0 = time.perf_counter()
    try:
        simulator.AdvanceTo(duration)
    finally:
        timer.active = False
    wall = time.perf_counter() - t0

    station_context = station.GetMyContextFromRoot(context)
    obstacle_spheres = len(station.GetOutputPort("true_spheres").Eval(station_context)) \
        if station.HasOutputPort("true_spheres") else None
    modes = {}
    if mode_logger is not None:
        log = mode_logger.FindLog(context)
        for t, m in zip(log.sample_times(), log.data()[0], strict=True):
            modes[int(round(t / dt))] = int(round(m))

    timed = [s for s in present if timer.time.get(s)]
    method = "simulator_hooks"
    ticks = sorted({k for s in timed for k in timer.time[s]})
    if ticks:
        ticks = ticks[:-1]  # the last tick's planner update is after AdvanceTo's end
    if not timed or not ticks:
        return _fallback_safety_tick(scenario, duration, station, wall)
    per_tick = np.array([sum(timer.time[s].get(k, 0.0) for s in timed) for k in ticks])
    # Tick k's work follows the mode its update leaves (logged at k + 1).
    mode_after = np.array([modes.get(k + 1, modes.get(k, -1)) for k in ticks])
    nominal = mode_after == 0
    evasive = np.isin(mode_after, (1, 2))
    fault = mode_after == 3

    def per_system(table, how):
        return {s: float(how([table[s].get(k, 0) for k in ticks])) for s in present}

    out = {"scenario": name, "obstacle_spheres": obstacle_spheres,
           "robot_spheres": _robot_sphere_count(scenario),
           "joints": len(scenario.robot.initial_q), "simulated_s": float(duration),
           "control_period_s": dt, "method": method, "systems_timed": timed}
    out.update(_stats_us(per_tick))
    out["fraction_of_tick"] = out["median_us"] * 1e-6 / dt
    cpu_tick = np.array([sum(timer.cpu[s].get(k, 0.0) for s in timed) for k in ticks])
    out["cpu"] = _stats_us(cpu_tick)
    out["nominal"] = _stats_us(per_tick[nominal])
    out["evasive"] = _stats_us(per_tick[evasive])
    if fault.any():
        out["fault"] = _stats_us(per_tick[fault])
    out["median_us_by_system"] = {
        s: float(np.median([timer.time[s].get(k, 0.0) for k in ticks]) * 1e6) for s in timed}
    for phase, mask in (("nominal", nominal), ("evasive", evasive)):
        if mask.any():
            sel = [k for k, m in zip(ticks, mask, strict=True) if m]
            out[phase]["median_us_by_system"] = {
                s: float(np.median([timer.time[s].get(k, 0.0) for k in sel]) * 1e6)
                for s in timed}
            out[phase]["evaluations_per_tick"] = {
                s: float(np.mean([timer.evals[s].get(k, 0) for k in sel]))
                for s in present if counted.get(s)}
    out["evaluations_per_tick"] = per_system(timer.evals, np.mean) if any(counted.values()) \
        else {}
    out["evaluate_mean_us"] = {
        s: float(np.sum([timer.eval_time[s][k] for k in ticks])
                 / max(sum(timer.evals[s][k] for k in ticks), 1) * 1e6)
        for s in present if counted.get(s)}
    others = sorted(set(timer.time) - set(SAFETY_SYSTEMS))
    out["other_python_systems_median_us"] = {
        s: float(np.median([timer.time[s].get(k, 0.0) for k in ticks]) * 1e6) for s in others}
    out["other_python_systems_mean_us"] = {
        s: float(np.mean([timer.time[s].get(k, 0.0) for k in ticks]) * 1e6) for s in others}
    out["timed_run_real_time_factor"] = duration / wall
    return out


def _robot_sphere_count(scenario):
    from drake_safety.bodies.robot_spheres import LoadRobotSpheres

    try:
        return LoadRobotSpheres(scenario.robot.spheres_url).num_spheres
    except (OSError, ValueError):
        return None


def _fallback_safety_tick(scenario, duration, station, wall) -> dict:
    """No Python callbacks to hook (the systems moved to C++ or were renamed): time the three
    evaluations per tick directly at states along the nominal trajectory, against the
    diagram's true spheres at each time."""
    from drake_safety.bodies.robot_spheres import LoadRobotSpheres
    from drake_safety.danger_evaluation import DangerEvaluation
    from drake_safety.world import ArmInstance

    plant = WorldPlant(station)
    arm = ArmInstance(plant, scenario.robot)
    evaluation = DangerEvaluation(plant, LoadRobotSpheres(scenario.robot.spheres_url),
                                  scenario.safety.danger_params(),
                                  scenario.safety.effective_mass_cap_kg, model_instance=arm)
    traj = TaskTrajectory(scenario.task.times, scenario.task.waypoints)
    dtraj = traj.derivative(1)
    ctx = station.CreateDefaultContext()
    port = station.GetOutputPort("true_spheres")
    dt = scenario.simulation.control_period
    times = []
    for t in np.linspace(0.0, duration, 200):
        ctx.SetTime(t)
        obstacles = port.Eval(ctx)
        q, v = traj.value(t).ravel(), dtraj.value(t).ravel()
        t0 = time.perf_counter()
        evaluation.evaluate(q, v, obstacles, t)
        evaluation.evaluate(q + v * dt, v, obstacles, t)
        evaluation.evaluate(q, v, obstacles, t, with_mass_matrix=True)
        times.append(time.perf_counter() - t0)
    out = {"scenario": scenario.name, "obstacle_spheres": len(port.Eval(ctx)),
           "robot_spheres": evaluation.spheres.num_spheres,
           "joints": len(scenario.robot.initial_q), "simulated_s": float(duration),
           "control_period_s": dt, "method": "direct_fallback (no hookable callbacks)",
           "systems_timed": []}
    out.update(_stats_us(times))
    out["fraction_of_tick"] = out["median_us"] * 1e-6 / dt
    out["timed_run_real_time_factor"] = duration / wall
    return out


# --------------------------------------------------------------------------- closed loop


def _pid_gains(station, scenario):
    from drake_safety.diagram import AutoPidGains, ControllerOf, ControllerPlant

    pid = ControllerOf(station).GetSubsystemByName("pid")
    if hasattr(pid, "get_Kp_vector"):
        return pid.get_Kp_vector(), pid.get_Ki_vector(), pid.get_Kd_vector()

    return AutoPidGains(ControllerPlant(station), scenario)


def _bare_loop(scenario, gains, duration: float) -> tuple[float, str]:
    """Wall time of AdvanceTo(duration) of the bare Drake loop, and what it holds."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.controllers import InverseDynamics, PidController
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder, LogVectorOutput, TrajectorySource

    from drake_safety.world import AddWorld

    dt = scenario.simulation.control_period
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, scenario.simulation.time_step)
    arm = AddWorld(plant, scenario.robot.model_url, scenario.directives,
                   scenario.robot.model_name)
    plant.Finalize()
    plant.SetDefaultPositions(arm, np.asarray(scenario.robot.initial_q, float))
    n = plant.num_velocities(arm)
    kp, ki, kd = gains
    pid = builder.AddSystem(PidController(kp, ki, kd))
    task = TaskTrajectory(scenario.task.times, scenario.task.waypoints)
    source = builder.AddSystem(TrajectorySource(task, 1, True))
    state = plant.get_state_output_port(arm)
    builder.Connect(state, pid.get_input_port_estimated_state())
    builder.Connect(source.get_output_port(), pid.get_input_port_desired_state())
    parts = "discrete MultibodyPlant+SceneGraph (world), PidController, TrajectorySource"
    control = pid.get_output_port_control()
    if scenario.controller.gravity_compensation:
        gravity = builder.AddSystem(InverseDynamics(
            plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        adder = builder.AddSystem(Adder(2, n))
        builder.Connect(state, gravity.get_input_port_estimated_state())
        builder.Connect(control, adder.get_input_port(0))
        builder.Connect(gravity.get_output_port_generalized_force(), adder.get_input_port(1))
        control = adder.get_output_port()
        parts += ", gravity compensation (InverseDynamics)"
    builder.Connect(control, plant.get_actuation_input_port(arm))
    LogVectorOutput(state, builder, dt)
    LogVectorOutput(control, builder, dt)
    parts += ", 2 loggers"
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    t0 = time.perf_counter()
    simulator.AdvanceTo(duration)
    return time.perf_counter() - t0, parts


def _bench_closed_loop(name: str, duration: float, pairs: int) -> dict:
    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    scenario = LoadScenario(name)
    walls, bares, calls = [], [], []
    gains = parts = None
    for _ in range(pairs):  # back to back: a slow phase of the machine hits both
        gc.collect()
        t0 = time.perf_counter()
        result = SimulateScenario(scenario, duration=duration)
        calls.append(time.perf_counter() - t0)
        walls.append(float(result.summary["wall_time_s"]))
        if gains is None:
            gains = _pid_gains(result.diagram, scenario)
        bare, parts = _bare_loop(scenario, gains, duration)
        bares.append(bare)
    ratios = [w / b for w, b in zip(walls, bares, strict=True)]
    wall, bare = float(np.median(walls)), float(np.median(bares))
    return {"scenario": name, "simulated_s": float(duration), "pairs": pairs,
            "wall_s": wall, "bare_wall_s": bare,
            "wall_ratio_to_bare_loop": float(np.median(ratios)),
            "wall_ratios": ratios, "ratio_of_fastest": min(walls) / min(bares),
            "real_time_factor": duration / wall, "bare_real_time_factor": duration / bare,
            "simulate_scenario_call_s": float(np.median(calls)), "bare_loop": parts}


# ------------------------------------------------------------------------------ scaling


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


# ---------------------------------------------------------------------------- distances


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


# ------------------------------------------------------------------------------ startup


_STARTUP_SCRIPT = r"""
import json, time
t0 = time.perf_counter()
import drake_safety.cli, drake_safety.cli_run
from drake_safety.diagram import MakeSafetySimulation
from drake_safety.scenario import LoadScenario
from pydrake.systems.analysis import Simulator
t1 = time.perf_counter()
scenario = LoadScenario("crs_fig7")
diagram = MakeSafetySimulation(scenario)
t2 = time.perf_counter()
simulator = Simulator(diagram)
simulator.Initialize()
simulator.AdvanceTo(scenario.simulation.control_period)
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "build_s": t2 - t1, "first_tick_s": t3 - t2}))
"""


def _bench_startup(settings: _Settings) -> dict:
    import importlib.util

    with tempfile.TemporaryDirectory() as cache:
        # Quick: the package's own caches (a JIT compile into an empty cache takes seconds).
        env = None if settings.quick else dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = []
        for _ in range(settings.startup_runs):
            t0 = time.perf_counter()
            done = subprocess.run([sys.executable, "-c", _STARTUP_SCRIPT], env=env, check=True,
                                  capture_output=True, text=True)
            total = time.perf_counter() - t0
            split = json.loads(done.stdout.strip().splitlines()[-1])
            runs.append({"total_s": total, **split})
    has_kernels = importlib.util.find_spec("drake_safety.core.kernels") is not None
    extra = {}
    if has_kernels and not settings.quick:  # also with the package's own kernel caches
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", _STARTUP_SCRIPT], check=True,
                              capture_output=True, text=True)
        extra["default_cache"] = {"total_s": time.perf_counter() - t0,
                                  **json.loads(done.stdout.strip().splitlines()[-1])}
        extra["default_cache_s"] = extra["default_cache"]["total_s"]
    return {
        "scenario": "crs_fig7", "cold_s": runs[0]["total_s"], "warm_s": runs[-1]["total_s"],
        "cold": runs[0], "warm": runs[-1],
        "what": "python -c: import, LoadScenario + MakeSafetySimulation, Simulator + Initialize + "
                "AdvanceTo(one control period); timed by the parent around subprocess.run. "
                + ("Quick: two runs with the package's own JIT caches." if settings.quick else
                   "Cold = first run with an empty NUMBA_CACHE_DIR (JIT caches cold; OS file "
                   "caches warm), warm = the next run with that cache."),
        "kernels_module": has_kernels, **extra,
    }


# -------------------------------------------------------------------------------- micro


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


# --------------------------------------------------------------------------------- main


def _bench_replanning(settings: _Settings) -> dict:
    """Every replan request of a scenario's run, planned again by every planner with several
    seeds: wall time per call (median, max) and how often each planner answers OK. A request
    counts as solvable if any planner found a path for it with any seed (some requests have
    none: the person is still there), so ``success_on_solvable`` compares the planners."""
    from pydrake.systems.analysis import Simulator

    from drake_safety.diagram import MakeSafetySimulation
    from drake_safety.planning.problem import PlanStatus
    from drake_safety.planning.registry import PLANNERS
    from drake_safety.scenario import LoadScenario

    out = {"seeds": settings.replan_seeds, "by_scenario": {}}  # per planner: see below
    for name in settings.replan_scenarios:
        scenario = LoadScenario(name)
        diagram = MakeSafetySimulation(scenario)
        simulator = Simulator(diagram)
        simulator.AdvanceTo(scenario.simulation.duration_s)
        replanner = ReplannerOf(diagram)
        records = replanner.records(replanner.GetMyContextFromRoot(simulator.get_context()))
        # the requests from rest (a shortcut asked while a plan ran starts moving: trajopt
        # plans from rest only)
        records = [r for r in records if r.request.start_time is None]
        danger = replanner.planner.danger
        results = {}  # planner -> [(request index, ok, seconds)]
        for planner_name, planner_class in PLANNERS.items():
            if planner_name == "trajopt" and name not in TRAJOPT_SCENARIOS:
                continue
            planner = planner_class(danger)
            # direct is deterministic; trajopt's seed only reaches its RRT guess
            seeds = {"direct": 1, "trajopt": min(2, settings.replan_seeds)}.get(
                planner_name, settings.replan_seeds)
            for k, record in enumerate(records):
                problem = replanner.problem_for(record.request)
                for seed in range(seeds):
                    started = time.perf_counter()
                    answer = planner.plan(dataclasses.replace(problem, seed=seed))
                    ok = answer.status == PlanStatus.OK
                    results.setdefault(planner_name, []).append(
                        (k, ok, time.perf_counter() - started,
                         answer.trajectory.end_time() - answer.trajectory.start_time()
                         if ok else None))
        solvable = {k for rows in results.values() for k, ok, _, _ in rows if ok}
        entry = {"requests": len(records), "solvable_requests": len(solvable),
                 "in_the_run": [r.answer.status.name.lower() for r in records]}
        for planner_name, rows in results.items():
            times = np.array([t for _, _, t, _ in rows])
            durations = [d for _, ok, _, d in rows if ok]
            on_solvable = [ok for k, ok, _, _ in rows if k in solvable]
            entry[planner_name] = {
                "calls": len(rows), "ok": int(sum(ok for _, ok, _, _ in rows)),
                "success_on_solvable": (float(np.mean(on_solvable)) if on_solvable
                                        else None),
                "median_s": float(np.median(times)) if len(times) else None,
                "max_s": float(times.max()) if len(times) else None,
                "median_plan_duration_s": (float(np.median(durations)) if durations
                                           else None)}
        out["by_scenario"][name] = entry
    return out


def _empty_python_systems_tick_us(kind: str, duration: float) -> float:
    """Wall time per 1 ms tick [us] of a diagram of Python LeafSystems that compute nothing:

    * "discrete": one system whose periodic discrete update reads a 12-vector input and
      writes one entry of its 80-vector state;
    * "unrestricted": the same as an unrestricted update, with an abstract state it sets;
    * "topology": the package's 1 kHz Python topology, empty: a source with an abstract output
      at the context time (HumanBodies) -> a sampler with an unrestricted update, an abstract
      state and an abstract output (SpherePerception) -> a consumer with an unrestricted
      update reading it and a 12-vector, writing a discrete and an abstract state
      (SafetyPlanner)."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import DiagramBuilder, LeafSystem
    from pydrake.systems.primitives import ConstantVectorSource

    class Held:
        def __deepcopy__(self, memo):
            return self  # as the package's abstract states

    held = Held()

    def abstract_output(system, calc, *tickets):
        return system.DeclareAbstractOutputPort(
            "out", lambda: AbstractValue.Make(held), calc,
            prerequisites_of_calc={system.time_ticket(), *tickets})

    class Source(LeafSystem):
        def __init__(self):
            super().__init__()
            self.out = abstract_output(self, lambda context, output: output.set_value(held))

    class Sampler(LeafSystem):
        def __init__(self):
            super().__init__()
            self.inp = self.DeclareAbstractInputPort("in", AbstractValue.Make(held))
            self.s = self.DeclareAbstractState(AbstractValue.Make(held))
            self.DeclarePeriodicUnrestrictedUpdateEvent(1e-3, 0.0, self.update)
            self.out = abstract_output(self, self.calc, self.abstract_state_ticket(self.s))

        def update(self, context, state):
            self.inp.Eval(context)
            state.get_mutable_abstract_state(self.s).set_value(Held())

        def calc(self, context, output):
            output.set_value(context.get_abstract_state(self.s).get_value())

    class Consumer(LeafSystem):
        def __init__(self, update_kind, abstract_input):
            super().__init__()
            self.inp = (self.DeclareAbstractInputPort("in", AbstractValue.Make(held))
                        if abstract_input else None)
            self.u = self.DeclareVectorInputPort("u", 12)
            self.x = self.DeclareDiscreteState(80)
            if update_kind == "discrete":
                self.DeclarePeriodicDiscreteUpdateEvent(1e-3, 0.0, self.discrete)
            else:
                self.s = self.DeclareAbstractState(AbstractValue.Make(held))
                self.DeclarePeriodicUnrestrictedUpdateEvent(1e-3, 0.0, self.unrestricted)

        def discrete(self, context, discrete_state):
            u = self.u.Eval(context)
            discrete_state.get_mutable_vector().get_mutable_value()[0] = u[0]

        def unrestricted(self, context, state):
            if self.inp is not None:
                self.inp.Eval(context)
            u = self.u.Eval(context)
            state.get_mutable_discrete_state(self.x).get_mutable_value()[0] = u[0]
            state.get_mutable_abstract_state(self.s).set_value(Held())

    builder = DiagramBuilder()
    topology = kind == "topology"
    consumer = builder.AddSystem(Consumer("discrete" if kind == "discrete" else "unrestricted",
                                          topology))
    constant = builder.AddSystem(ConstantVectorSource(np.ones(12)))
    builder.Connect(constant.get_output_port(), consumer.u)
    if topology:
        source, sampler = builder.AddSystem(Source()), builder.AddSystem(Sampler())
        builder.Connect(source.out, sampler.inp)
        builder.Connect(sampler.out, consumer.inp)
    return _simulated_tick_us(builder.Build(), duration)


def _simulated_tick_us(diagram, duration: float) -> float:
    """Wall time per 1 ms tick [us] of simulating ``diagram`` for ``duration`` s."""
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(diagram)
    simulator.Initialize()
    t0 = time.perf_counter()
    simulator.AdvanceTo(duration)
    return (time.perf_counter() - t0) / (duration / 1e-3) * 1e6


def _bench_floor(settings: _Settings) -> dict:
    from drake_safety.diagram import MakeSafetySimulation
    from drake_safety.run import LOGGED_PORTS
    from drake_safety.scenario import LoadScenario

    out = {f"empty_{kind}_update_tick_us": _empty_python_systems_tick_us(
        kind, settings.floor_duration) for kind in ("discrete", "unrestricted")}
    out["empty_topology_tick_us"] = _empty_python_systems_tick_us(
        "topology", settings.floor_duration)
    scenario = LoadScenario(PRIMARY)
    station = MakeSafetySimulation(scenario)
    out["loggers_tick_us"] = _loggers_tick_us(
        [station.GetOutputPort(p).size() for p in LOGGED_PORTS], settings.floor_duration)
    context = station.CreateDefaultContext()
    context.SetTime(2.0)  # both people near the arm
    obstacles = station.GetOutputPort("true_spheres").Eval(context)
    evaluation = SafetyPlannerOf(station).evaluation
    q = np.array(scenario.robot.initial_q, float)
    v = np.full(q.shape, 0.3)
    plant, plant_context = evaluation.plant, evaluation._context  # noqa: SLF001

    def drake_calls():
        plant.SetPositions(plant_context, q)
        plant.CalcMassMatrix(plant_context)

    samples = 200 if settings.quick else 2000
    out["evaluation"] = {
        "scenario": PRIMARY, "obstacle_spheres": len(obstacles),
        "tight_loop_us": _median_time(lambda: evaluation.evaluate(q, v, obstacles, 2.0),
                                      samples) * 1e6,
        "drake_calls_tight_loop_us": _median_time(drake_calls, samples) * 1e6,
        "kernel_call_us": _kernel_call_us(evaluation, q, v, obstacles, samples)}
    planar = LoadScenario("planar_clear")
    station = MakeSafetySimulation(planar)
    context = station.CreateDefaultContext()
    context.SetTime(1.5)
    obstacles = station.GetOutputPort("true_spheres").Eval(context)
    evaluation = SafetyPlannerOf(station).evaluation
    q = np.array(planar.robot.initial_q, float)
    out["evaluation_planar"] = {
        "scenario": "planar_clear", "obstacle_spheres": len(obstacles),
        "kernel_call_us": _kernel_call_us(evaluation, q, np.full(q.shape, 0.3), obstacles,
                                          samples)}
    return out


def _loggers_tick_us(widths, duration: float) -> float:
    """Wall time per 1 ms tick [us] of one ``LogVectorOutput`` at 1 kHz per width (constant
    sources of those widths), less the same diagram without the loggers: what logging every
    tick costs (``run.LOGGED_PORTS``)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

    def tick_us(logged: bool) -> float:
        builder = DiagramBuilder()
        for width in widths:
            source = builder.AddSystem(ConstantVectorSource(np.ones(width)))
            if logged:
                LogVectorOutput(source.get_output_port(), builder, 1e-3)
        return _simulated_tick_us(builder.Build(), duration)

    return tick_us(True) - tick_us(False)


def _kernel_call_us(evaluation, q, v, obstacles, samples: int) -> float:
    """The median time [us] of one ``evaluation_kernel.evaluate_state`` call from Python at
    (q, v), as ``DangerEvaluation._fused`` makes it (the mass matrix computed beforehand)."""
    from drake_safety.core import evaluation_kernel

    evaluation.plant.SetPositions(evaluation._context, q)  # noqa: SLF001
    args = evaluation.kernel_arguments(
        q, v, obstacles, evaluation.plant.CalcMassMatrix(evaluation._context))  # noqa: SLF001
    return _median_time(lambda: evaluation_kernel.evaluate_state(*args), samples) * 1e6


def _bench_camera(settings: _Settings) -> dict:
    """Per-frame cost of the camera perception in each CAMERA_SCENARIOS run (frame log)."""
    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    out = {}
    for name in CAMERA_SCENARIOS:
        r = SimulateScenario(LoadScenario(name), duration=settings.camera_duration)
        frames = [f for f in r.perception_frames if f.stamp >= 0]  # not the warm-up frames
        wall = np.array([f.wall_time_s for f in frames])
        spheres = [len(f.spheres) for f in frames if f.spheres is not None]
        out[name] = {"frames": len(frames),
                     "median_ms": float(np.median(wall) * 1e3),
                     "p99_ms": float(np.percentile(wall, 99) * 1e3),
                     "median_spheres": float(np.median(spheres)) if spheres else 0.0,
                     "real_time_factor": r.summary["real_time_factor"]}
    return {"by_scenario": out}


def _machine() -> dict:
    try:
        from importlib.metadata import version

        drake = version("drake")
    except Exception:  # pragma: no cover - a source build of drake
        drake = "unknown"
    return {"python": platform.python_version(), "processor": platform.machine(),
            "drake": drake, "cpus": os.cpu_count()}


def _primary(entries: list[dict]) -> dict:
    """The primary scenario's entry with every scenario's under ``by_scenario``."""
    first = next((e for e in entries if e["scenario"] == PRIMARY), entries[0])
    return {**first, "by_scenario": entries}


def run_benchmarks(quick: bool = False) -> dict:
    """Every section (module docstring); ``quick``: shorter simulations, fewer repeats."""
    settings = _Settings(quick)
    t0 = time.perf_counter()
    results = {"machine": _machine(), "quick": bool(quick)}
    results["safety_tick"] = _primary([_bench_safety_tick(name, settings.tick_duration[name])
                                       for name in SCENARIOS])
    results["closed_loop"] = _primary([
        _bench_closed_loop(name, settings.loop_duration, settings.loop_pairs)
        for name in SCENARIOS])
    results["scaling"] = _bench_scaling(settings)
    results["distances"] = _bench_distances(settings)
    results["startup"] = _bench_startup(settings)
    results["micro"] = _bench_micro(settings)
    results["replanning"] = _bench_replanning(settings)
    results["floor"] = _bench_floor(settings)
    results["camera"] = _bench_camera(settings)
    results["elapsed_s"] = time.perf_counter() - t0
    return _jsonable(results)


def _us(x) -> str:
    return f"{x:,.0f} us" if x >= 100 else f"{x:.1f} us"


def format_table(results: dict) -> list[str]:
    """The results as one aligned, human-readable table (lines)."""
    rows = []
    add = rows.append
    for e in results["safety_tick"]["by_scenario"]:
        case = f"{e['scenario']} ({e['obstacle_spheres']} obst. spheres)"
        add(("safety_tick", case, "per tick median / p99",
             f"{_us(e['median_us'])} / {_us(e['p99_us'])}"))
        add(("", "", "fraction of the 1 kHz tick", f"{e['fraction_of_tick']:.3f}"))
        for phase in ("nominal", "evasive"):
            p = e.get(phase)
            if p and p["ticks"]:
                evals = sum(p.get("evaluations_per_tick", {}).values())
                add(("", "", f"  {phase} median / p99 ({p['ticks']} ticks, "
                     f"{evals:.1f} evals/tick)", f"{_us(p['median_us'])} / {_us(p['p99_us'])}"))
        if "cpu" in e:
            add(("", "", "  thread CPU time median / p99",
                 f"{_us(e['cpu']['median_us'])} / {_us(e['cpu']['p99_us'])}"))
        by = e.get("median_us_by_system", {})
        if by:
            add(("", "", "  median by system",
                 ", ".join(f"{k} {_us(v)}" for k, v in by.items())))
        other = e.get("other_python_systems_median_us", {})
        if other:
            add(("", "", "  other Python systems (not in the tick), median",
                 ", ".join(f"{k} {_us(v)}" for k, v in other.items())))
        other = e.get("other_python_systems_mean_us", {})
        if other:
            add(("", "", "  other Python systems (not in the tick), mean",
                 ", ".join(f"{k} {_us(v)}" for k, v in other.items())))
    for e in results["closed_loop"]["by_scenario"]:
        add(("closed_loop", f"{e['scenario']} ({e['simulated_s']:g} s)",
             f"wall / bare loop (median of {e['pairs']} pairs)",
             f"{e['wall_ratio_to_bare_loop']:.1f}x ({e['wall_s']:.2f} s / "
             f"{e['bare_wall_s']:.3f} s; pairs "
             + ", ".join(f"{r:.1f}x" for r in e["wall_ratios"]) + ")"))
        add(("", "", "real-time factor (diagram / bare)",
             f"{e['real_time_factor']:.2f} / {e['bare_real_time_factor']:.1f}"))
    s = results["scaling"]
    add(("scaling", "crs_a460, obstacle spheres",
         " / ".join(str(n) for n in s["obstacle_spheres"]),
         " / ".join(_us(x) for x in s["tick_us_by_spheres"])))
    add(("", "", "us per sphere; tick(640)/tick(40)",
         f"{s['us_per_sphere']:.2f}; {s['ratio_640_over_40']:.2f} (target <= 4)"))
    add(("", "40 obstacle spheres, joints", " / ".join(str(n) for n in s["joints"]),
         " / ".join(_us(x) for x in s["tick_us_by_joints"])))
    add(("", "", "us per joint; tick(24)/tick(6)",
         f"{s['us_per_joint']:.1f}; {s['ratio_24_over_6_joints']:.2f} (target <= 4.5)"))
    d = results["distances"]
    add(("distances", f"{d['robot']} vs {len(d['people'])} people, {d['configurations']} cfgs",
         "speedup vs SceneGraph (pair queries / evaluate)",
         f"{d['speedup_vs_scenegraph']:.1f}x (one pairwise call: "
         f"{d['speedup_pairwise_query_vs_evaluate']:.1f}x)"))
    add(("", "", "over-estimates; max / median under-estimate",
         f"{d['over_estimates']} of {d['pairs']}; {d['max_under_estimate_m']:.3f} m / "
         f"{d['median_under_estimate_m']:.3f} m"))
    st = results["startup"]
    add(("startup", "crs_fig7, run to first tick", "cold / warm",
         f"{st['cold_s']:.2f} s / {st['warm_s']:.2f} s"))
    if "default_cache_s" in st:
        add(("", "", "with the package's own kernel caches", f"{st['default_cache_s']:.2f} s"))
    w = st["warm"]
    add(("", "", "warm: import / build / first tick",
         f"{w['import_s']:.2f} / {w['build_s']:.2f} / {w['first_tick_s']:.2f} s"))
    m = results["micro"]
    ss = m["safety_step"]
    add(("micro", f"safety step, CRS ({ss['fixed_primitives']} fixed primitives, "
         f"{ss['self_pairs']} self pairs)", "with / without clearance; evaluation",
         f"{ss['with_clearance_us']:.1f} / {ss['without_clearance_us']:.1f} us "
         f"({ss['ratio_with_over_without']:.1f}x); {ss['evaluate_us']:.0f} us"))
    add(("", "danger_index", "vectorised over loop",
         f"{m['danger_index']['speedup_vectorised_over_loop']:.0f}x"))
    add(("", "critical_points", "vectorised over loop",
         f"{m['critical_points']['speedup_vectorised_over_loop']:.0f}x"))
    for size, k in m["critical_points_kernel_vs_numpy"].items():
        add(("", f"critical_points 17 x {size}", "compiled kernel / NumPy reference",
             f"{k['kernel_us']:.1f} us / {k['numpy_us']:.0f} us ({k['speedup']:.0f}x)"))
    rp = results.get("replanning", {"by_scenario": {}})
    for name, e in rp["by_scenario"].items():
        add(("replanning", f"{name} ({e['requests']} requests, {e['solvable_requests']} "
             "solvable)", "in the run", ", ".join(e["in_the_run"]) or "-"))
        for planner in (k for k, v in e.items() if isinstance(v, dict)):
            p = e[planner]
            rate = ("-" if p["success_on_solvable"] is None
                    else f"{100 * p['success_on_solvable']:.0f} %")
            plan = ("-" if p["median_plan_duration_s"] is None
                    else f"{p['median_plan_duration_s']:.1f} s")
            add(("", "", f"  {planner}: OK on solvable / median / max; plan length",
                 f"{rate} / {p['median_s']:.3f} s / {p['max_s']:.3f} s; {plan}"
                 if p["calls"] else "-"))
    fl = results.get("floor")
    if fl:
        add(("floor", "an empty Python system at 1 kHz", "per tick: discrete / unrestricted "
             "update", f"{_us(fl['empty_discrete_update_tick_us'])} / "
             f"{_us(fl['empty_unrestricted_update_tick_us'])}"))
        add(("", "the 3 Python systems' topology, empty", "per tick",
             _us(fl["empty_topology_tick_us"])))
        if "loggers_tick_us" in fl:
            add(("", "the run's loggers at 1 kHz", "per tick", _us(fl["loggers_tick_us"])))
        ev = fl["evaluation"]
        add(("", f"one {ev['scenario']} evaluation", "tight loop: whole / Drake's "
             "SetPositions + M / the kernel call", f"{_us(ev['tight_loop_us'])} / "
             f"{_us(ev['drake_calls_tight_loop_us'])} / {_us(ev['kernel_call_us'])}"))
        ep = fl.get("evaluation_planar")
        if ep:
            add(("", f"one {ep['scenario']} evaluation ({ep['obstacle_spheres']} obstacle "
                 "spheres)", "tight loop: the kernel call", _us(ep["kernel_call_us"])))
    for name, e in results.get("camera", {"by_scenario": {}})["by_scenario"].items():
        add(("camera", f"{name} ({e['frames']} frames)", "per frame median / p99",
             f"{e['median_ms']:.1f} ms / {e['p99_ms']:.1f} ms"))
        add(("", "", "spheres per frame (median); real-time factor",
             f"{e['median_spheres']:.0f}; {e['real_time_factor']:.2f}"))
    head = ("section", "case", "metric", "value")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(3)]
    mach = results["machine"]
    lines = [f"drake-safety bench{' --quick' if results['quick'] else ''}: python "
             f"{mach['python']}, drake {mach['drake']}, {mach['cpus']} cpus, "
             f"{results['elapsed_s']:.0f} s"]
    for r in [head, *rows]:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r[:3], widths, strict=True))
                     + "  " + r[3])
        if r is head:
            lines.append("-" * (sum(widths) + 6 + 10))
    return lines


def profile_scenario(name: str, duration: float = 3.0, top: int = 18, stream=None) -> float:
    """cProfile of ``name`` simulated headless for ``duration`` s (loggers on, no Meshcat):
    prints the ``top`` functions by own time; returns the profiled wall time [s]. What
    docs/performance.md's profiles were made with (``drake-safety profile NAME``)."""
    import cProfile
    import io
    import pstats
    import sys

    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    scenario = LoadScenario(name)
    profiler = cProfile.Profile()
    t0 = time.perf_counter()
    profiler.enable()
    SimulateScenario(scenario, duration=duration)
    profiler.disable()
    wall = time.perf_counter() - t0
    text = io.StringIO()
    pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(top)
    out = stream if stream is not None else sys.stdout
    print(f"{name}: {duration:g} s simulated in {wall:.2f} s wall (profiled)", file=out)
    print(text.getvalue(), file=out)
    return wall
