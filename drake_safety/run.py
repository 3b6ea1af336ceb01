"""Simulate a scenario and write what a run produces.

``SimulateScenario`` builds ``MakeSafetySimulation`` with loggers on its exported ports, simulates
it and returns a ``RunResult`` (the summary and the logs). ``WriteRunOutputs`` writes into one
folder:

* ``summary.json``: flat keys, documented in the README (``SUMMARY_KEYS``);
* ``log.npz``: every logged signal as a plain array (no pickles), times in ``t``;
* ``playback.html``: Meshcat StaticHtml replaying the run offline (when recorded);
* ``joints.png`` (with the joint limits and the limit impacts), ``distance.png``,
  ``danger_index.png``, ``tool.png``, ``mode.png`` and ``clearance.png`` (the arm's exact
  clearance to the world's fixed bodies and to itself, with the contacts shaded).

After the simulation, everything judged from the logs at every tick is computed there and
then, not by systems in the 1 kHz loop: the people's ground truth (clearance.py) and what the
arm touched or overran (harm.py).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import sys
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_safety.clearance import GroundTruth
from drake_safety.diagram import (
    ControllerOf,
    ControllerPlant,
    HumanBodiesOf,
    JointLimits,
    MakeSafetySimulation,
    PerceptionOf,
    ReplannerOf,
    SafetyPlannerOf,
    SimulationOf,
    StationOf,
    WorldPlant,
)
from drake_safety.harm import HARMLESS_IMPACT_SPEED_RAD_S, Harm, JudgeHarm
from drake_safety.perception.evaluation import PerceivedDistanceExcess
from drake_safety.planning.mode_machine import Mode
from drake_safety.scenario import Scenario
from drake_safety.systems.camera_perception import FrameLogArrays
from drake_safety.systems.safety_planner import FAULT_KIND_NAMES, SafetyPlanner
from drake_safety.systems.sphere_perception import NO_SAMPLE_STAMP
from drake_safety.world import ArmInstance

#: The vector ports that are logged (every control tick). Few and wide, and all of them C++
#: (no Python call per tick): ``planner_state`` carries the commanded and planned states, the
#: mode, the status and both danger summaries, split into log.npz's signals by ``SplitLogs``.
LOGGED_PORTS = ("measured_state", "planner_state", "effort")

#: log.npz's signals, as the logged ports are split after the run (LOGGED_PORTS' wide ones
#: are not saved themselves).
LOGGED_SIGNALS = (
    "measured_state", "commanded_state", "planned_state", "commanded_acceleration", "mode",
    "virtual_forces", "status",
    "max_di_measured", "max_di_planned", "obstacle_di", "obstacle_region",
    "min_perceived_distance", "effort", "plan_id",
)

#: Signals computed from the logs after the run, at every logged tick (clearance.py,
#: harm.py), rather than by a system inside the 1 kHz loop.
DERIVED_SIGNALS = ("true_distances", "human_positions", "ee_position", "world_clearance",
                   "self_clearance", "max_point_speed")

#: summary.json keys and their meaning (also in the README).
SUMMARY_KEYS = {
    "scenario": "scenario name",
    "safety_enabled": "whether the safety system was on (--no-safety turns it off)",
    "duration_s": "simulated time [s]",
    "min_distance_m": "ground-truth minimum distance, robot spheres vs true obstacle spheres [m]",
    "obstacle_names": "the scenario's obstacles, in order: its plain obstacles, then its people",
    "min_distance_per_obstacle_m": "min_distance_m per obstacle, in obstacle_names order [m]",
    "closest_person": "the obstacle (person or object) at min_distance_m (null with none)",
    "closest_body_region": "the ISO/TS 15066 body region at min_distance_m ('none' for an "
                           "object; null with no obstacle)",
    "max_danger_obstacle": "the obstacle of max_danger_index (null with no critical point)",
    "max_danger_body_region": "the body region of max_danger_index's critical point",
    "collision": "anything was touched: person_contact, or a world or self contact "
                 "(world_contacts, self_contacts not empty)",
    "person_contact": "min_distance_m <= 0 at some tick: the robot's spheres touched a person "
                      "or obstacle (ground truth)",
    "harmless": "no person contact, no world or self contact, no joint-limit impact faster "
                f"than {HARMLESS_IMPACT_SPEED_RAD_S} rad/s, and every logged state finite",
    "world_contacts": "each pair (arm collision geometry, fixed world collision geometry) "
                      "whose exact signed distance was <= 0 at some tick: {pair: [arm body, "
                      "model::body], geometries, first_s, last_s, deepest_m (largest "
                      "penetration, >= 0) [m], ticks, stretches}",
    "self_contacts": "the same for pairs of the arm's own bodies that the collision filters "
                     "do not exclude (not adjacent, not welded together)",
    "world_clearance_m": "smallest exact signed distance between the arm's and the world's "
                         "fixed collision geometry over the run (null with no such pair) [m]",
    "self_clearance_m": "smallest exact signed distance between two unfiltered bodies of the "
                        "arm over the run (null with no such pair) [m]",
    "max_danger_index": "largest DI at the measured state over the run",
    "final_danger_index": "DI at the measured state at the end",
    "cleared": "final_danger_index below the threshold DI_t",
    "time_evasive_s": "time spent evasive or holding [s]",
    "evasive_onsets": "number of times the plan was discarded for the safety trajectory",
    "goal_reached": "final configuration within task.goal_tolerance_rad of the goal, at rest",
    "goal_error_rad": "max-norm error of the final configuration to the goal [rad]",
    "goal_unreachable": "at the end the arm holds at the safest place (the last replan found "
                        "no safe path or timed out, or it is blocked)",
    "final_q": "final joint angles [rad]",
    "final_joint_speed_rad_s": "max |qdot| at the end [rad/s]",
    "replan_requests": "replans the safety system asked the replanner for",
    "replans_executed": "replans answered with a path predicted safe and executed",
    "replans_rejected": "replans answered 'no safe path' (the arm held and retried)",
    "replans_timed_out": "replans not answered by their deadline (the arm held and retried)",
    "shortcut_requests": "shortcuts asked for while a replanned detour ran (the scene had "
                         "changed and settled)",
    "shortcuts_adopted": "shortcuts taken over from their switch time (strictly earlier at the "
                         "goal, predicted safe)",
    "shortcuts_refused": "shortcuts answered 'no safe path' or late (the detour went on)",
    "planning_time_s": "wall-clock time per planning call: {max, median, calls} [s] (the "
                       "simulation models the latency as replanner.latency_s instead)",
    "time_to_goal_s": "time from which the arm stays within the goal tolerance to the end "
                      "(null if it does not end there) [s]",
    "faults": "fault onsets (stale or invalid perception, NaN input)",
    "time_in_fault_s": "time spent in the fault (controlled stop) mode [s]",
    "fault_intervals": "each fault: {start_s, end_s (null: to the end), reasons: why "
                       "(stale perception, invalid perception, invalid robot state or plan)}",
    "perceived_distance_excess": "a camera run's largest perceived-minus-true distance to a "
                                 "person within d_max: {max_excess_m (<= 0: conservative), "
                                 "stamp_s, true_distance_m, perceived_distance_m, "
                                 "frames_judged, d_max_m}; null for truth perception",
    "perception_frames": "perception's frames: {delivered (distinct stamps the safety system "
                         "used), max_age_s (largest age of the data it used)} and, for the "
                         "camera, the frame counts by outcome",
    "joint_limits_respected": "measured q stayed inside the joint limits (1 mrad tolerance); "
                              "arriving at a limit is not a violation: see "
                              "joint_limit_impacts",
    "joint_limit_impacts": "each arrival of a measured q at a joint limit (within 1 mrad, or "
                           "beyond): {joint, time_s, speed_rad_s (largest measured |qdot| over "
                           "the tick of arrival and the one before), limit: lower|upper}",
    "max_joint_speed_fraction": "largest measured |qdot_j| / the model's velocity limit",
    "max_joint_speed_joint": "the joint of max_joint_speed_fraction",
    "max_point_speed_m_s": "largest Cartesian speed of a robot sphere centre, |J(q) qdot| at "
                           "the measured state [m/s]",
    "max_point_speed_evasive_m_s": "the same over the evasive, holding and fault ticks (null "
                                   "with none) [m/s]",
    "max_effort_fraction": "largest |torque| / effort limit over the run",
    "effort_saturated_s": "time with any joint's |torque| >= 0.999 x its effort limit [s]",
    "wall_time_s": "wall-clock time of the simulation [s]",
    "real_time_factor": "simulated time / wall time",
}


@dataclasses.dataclass
class RunResult:
    """A simulated scenario: its summary (summary.json), the logs (log.npz), the diagram, the
    Meshcat it drew in, and the replanner's records (one ``PlanRecord`` per replan request:
    the request, with the obstacles it was planned against, and the answer)."""

    scenario: Scenario
    summary: dict
    log: dict
    diagram: object
    meshcat: object | None = None
    planning_records: tuple = ()
    #: The camera's frame log (``CameraPerception.frame_log``: one ``FrameRecord`` per frame,
    #: its stamp, status, detections, spheres, wall time); empty for truth perception.
    perception_frames: tuple = ()

    @property
    def simulation(self):
        """The ``MakeSafetySimulation`` diagram (inside ``diagram``, with the loggers)."""
        return SimulationOf(self.diagram)

    @property
    def station(self):
        """The station diagram (``MakeSafetyStation``)."""
        return StationOf(self.diagram)

    @property
    def controller(self):
        """The controller diagram (``MakeSafetyController``)."""
        return ControllerOf(self.diagram)

    @property
    def world_plant(self):
        """The simulated world's MultibodyPlant (the arm and the directives' bodies)."""
        return WorldPlant(self.diagram)

    @property
    def controller_plant(self):
        """The controllers' own MultibodyPlant of the arm."""
        return ControllerPlant(self.diagram)

    @property
    def human_bodies(self):
        """The people and obstacles (systems/human_bodies.py)."""
        return HumanBodiesOf(self.diagram)

    @property
    def safety_planner(self):
        """The controller's SafetyPlanner."""
        return SafetyPlannerOf(self.diagram)

    def ground_truth(self) -> GroundTruth:
        """The post-run judge (clearance.py): true distances, people's positions, contacts
        at any logged state."""
        return GroundTruthOf(self.diagram, self.scenario)


def SimulateScenario(scenario: Scenario, meshcat=None, record: bool | None = None,
                     duration: float | None = None, realtime_rate: float = 0.0,
                     lcm=None) -> RunResult:
    """Simulate ``scenario`` (its ``simulation.duration_s`` unless ``duration``).

    Args:
        meshcat: a pydrake Meshcat to draw in (None: no visualization).
        record: record a Meshcat animation for playback (default: when meshcat is given).
        realtime_rate: 0 runs as fast as possible; 1 paces the simulation to the wall clock.
        lcm: close the loop through LCM (``MakeSafetySimulation``'s ``lcm``), e.g.
            ``DrakeLcm("memq://")``: the same run, the station and the controller talking
            over the scenario's ``hardware`` channels.
    """
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeSafetySimulation(scenario, meshcat, lcm))
    station.set_name("simulation")
    dt = scenario.simulation.control_period
    loggers = {}
    for name in LOGGED_PORTS:
        logger = LogVectorOutput(station.GetOutputPort(name), builder, dt)
        logger.set_name(f"log_{name}")
        loggers[name] = logger
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(realtime_rate)
    context = simulator.get_mutable_context()
    T = scenario.simulation.duration_s if duration is None else float(duration)
    record = (meshcat is not None) if record is None else record
    if record and meshcat is not None:
        # A paced run (--meshcat) is watched live: draw while recording. Headless, only record.
        meshcat.StartRecording(frames_per_second=1.0 / scenario.visualization.publish_period,
                               set_visualizations_while_recording=realtime_rate > 0)
    if lcm is None:
        simulator.Initialize()
    else:  # the first messages received before the clock starts (hardware/stations.py)
        from drake_safety.hardware.stations import StartLcmLoop

        StartLcmLoop(simulator, lcm)
    t0 = time.perf_counter()
    if realtime_rate > 0:
        simulator.set_monitor(RealTimeWatch(realtime_rate, t0))
    simulator.AdvanceTo(T)
    wall = time.perf_counter() - t0
    if record and meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()

    log = {}
    for name, logger in loggers.items():
        data = logger.FindLog(context)
        log["t"] = data.sample_times().copy()
        log[name] = data.data().T.copy()
    SplitLogs(station, log)
    plant = WorldPlant(station)
    truth = GroundTruthOf(station, scenario)
    log["true_distances"] = truth.distances(log["t"], log["measured_state"])
    log["human_positions"] = truth.positions(log["t"])
    log["ee_position"] = ToolPositions(station, scenario, log["measured_state"])
    harm = JudgeHarm(scenario, SafetyPlannerOf(station).evaluation.spheres,
                     log)
    log.update(harm.signals())
    replanner = ReplannerOf(station)
    records = replanner.records(replanner.GetMyContextFromRoot(context))
    frames, frame_counts = _camera_frames(station, context)
    excess = None
    if frames:  # log.npz keeps every frame's stamp, status and timing
        log.update(FrameLogArrays(frames))
        excess = PerceivedDistanceExcess(scenario, station, frames).as_dict()
    summary = Summarize(scenario, log, plant, wall, T, station,
                        truth.closest_contact(log["t"], log["measured_state"],
                                              log["true_distances"]), records, frame_counts,
                        harm, excess)
    return RunResult(scenario, summary, log, diagram, meshcat, records, frames)


def SplitLogs(station, log: dict) -> None:
    """Replaces the wide logged ports by the signals of LOGGED_SIGNALS (in place)."""
    planner = SafetyPlannerOf(station)
    parts = planner.split_state(log.pop("planner_state"))
    for name in ("commanded_state", "virtual_forces", "mode", "status", "planned_state",
                 "commanded_acceleration"):
        log[name] = parts[name]
    measured = SafetyPlanner.split_summary(parts["measured_summary"])
    log["max_di_measured"] = measured["max_danger_index"]
    log["min_perceived_distance"] = measured["min_distance"]
    log["obstacle_di"] = measured["obstacle_danger_index"]
    log["obstacle_region"] = measured["obstacle_region"]
    log["max_di_planned"] = SafetyPlanner.split_summary(
        parts["planned_summary"])["max_danger_index"]
    log["plan_id"] = SafetyPlanner.status_field(parts["status"], "plan_id")[:, None]


class RealTimeWatch:
    """A Simulator monitor for a paced (watched) run: says once, on stderr, when the simulation
    falls behind the wall clock (below 90 % of ``realtime_rate`` after the first second), and
    how far. It looks at the clock every ``every`` steps only, so it costs next to nothing."""

    def __init__(self, realtime_rate: float, wall_start: float, every: int = 250,
                 stream=None):
        self.rate = float(realtime_rate)
        self.start = wall_start
        self.every = every
        self.stream = stream if stream is not None else sys.stderr
        self.warned = False
        self._calls = 0

    def __call__(self, root_context):
        from pydrake.systems.framework import EventStatus

        self._calls += 1
        if not self.warned and self._calls % self.every == 0:
            wall = time.perf_counter() - self.start
            t = root_context.get_time()
            if wall > 1.0 and t / wall < 0.9 * self.rate:
                print(f"drake-safety: the simulation cannot keep up with real time: it runs "
                      f"at {t / wall:.2f}x real time (asked for {self.rate:g}x); the live "
                      "view lags, the results are unaffected", file=self.stream, flush=True)
                self.warned = True
        return EventStatus.Succeeded()


def GroundTruthOf(station, scenario: Scenario) -> GroundTruth:
    """The post-run judge (clearance.py) of a ``MakeSafetySimulation`` station."""
    plant = WorldPlant(station)
    spheres = SafetyPlannerOf(station).evaluation.spheres
    return GroundTruth(plant, ArmInstance(plant, scenario.robot), spheres,
                       HumanBodiesOf(station))


def ToolFrame(plant, scenario: Scenario, spheres_body_names):
    """The frame logged as ``ee_position``: ``robot.tool_frame`` if the world's arm has it, else
    the body frame of the last body carrying spheres (the arm's outermost link)."""
    arm = ArmInstance(plant, scenario.robot)
    frame = scenario.robot.tool_frame
    if frame and plant.HasFrameNamed(frame, arm):
        return plant.GetFrameByName(frame, arm)
    return plant.GetBodyByName(spheres_body_names[-1], arm).body_frame()


def ToolPositions(station, scenario: Scenario, measured_state) -> np.ndarray:
    """(T, 3) world position of the tool frame's origin at every logged state (after the run,
    from the world plant's kinematics: ground truth, not the controller's model)."""
    plant = WorldPlant(station)
    spheres = SafetyPlannerOf(station).evaluation.spheres
    frame = ToolFrame(plant, scenario, spheres.body_names)
    context = plant.CreateDefaultContext()
    nq = plant.num_positions()
    out = np.zeros((len(measured_state), 3))
    for k, x in enumerate(measured_state):
        if not np.isfinite(x[:nq]).all():
            out[k] = np.nan
            continue
        plant.SetPositions(context, x[:nq])
        out[k] = frame.CalcPoseInWorld(context).translation()
    return out


def _planning_times(records) -> dict:
    times = [r.answer.planning_time_s for r in records]
    return {"max": float(max(times)) if times else None,
            "median": float(np.median(times)) if times else None, "calls": len(times)}


def _fault_intervals(t, mode, status) -> list[dict]:
    """The FAULT stretches of the mode log, each with the reasons of its ticks (the status
    field ``fault_kind``, SafetyPlanner.FAULT_KIND_NAMES)."""
    fault = mode == Mode.FAULT
    kinds = SafetyPlanner.status_field(status, "fault_kind").round().astype(int)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], fault.astype(int), [0]])))
    out = []
    for start, end in zip(edges[::2], edges[1::2], strict=True):
        bits = int(np.bitwise_or.reduce(kinds[start:end])) if end > start else 0
        out.append({"start_s": float(t[start]),
                    "end_s": float(t[end]) if end < len(t) else None,
                    "reasons": [name for bit, name in FAULT_KIND_NAMES.items() if bits & bit]})
    return out


def _perception_frames(t, status, counts: dict | None) -> dict:
    """How many distinct perception stamps the safety system used and the largest age of
    its data (status field ``perception_stamp``; the log keeps every tick's stamp)."""
    stamps = SafetyPlanner.status_field(status, "perception_stamp")
    seen = stamps > NO_SAMPLE_STAMP / 2
    out = {"delivered": int(np.unique(stamps[seen]).size),
           "max_age_s": float((t[seen] - stamps[seen]).max()) if seen.any() else None}
    out.update(counts or {})
    return out


def _time_to_goal(t, q, goal, tolerance: float):
    """The time from which q stays within ``tolerance`` of the goal to the end, or None."""
    near = np.abs(q - goal).max(axis=1) <= tolerance
    if not len(near) or not near[-1]:
        return None
    away = np.flatnonzero(~near)
    return float(t[away[-1] + 1]) if len(away) else float(t[0])


def _finite_or_none(x):
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _camera_frames(station, context) -> tuple[tuple, dict | None]:
    """The camera's frame records and frame counts (``CameraPerception.frame_log`` and
    ``frame_counts``); ((), None) for truth perception."""
    perception = PerceptionOf(station)
    if not hasattr(perception, "frame_log"):
        return (), None
    own = perception.GetMyContextFromRoot(context)
    return tuple(perception.frame_log(own)), perception.frame_counts(own)


def Summarize(scenario: Scenario, log: dict, plant, wall_time: float, duration: float,
              station, closest=(None, None), planning_records=(),
              perception_counts: dict | None = None, harm: Harm | None = None,
              perceived_excess: dict | None = None) -> dict:
    """The summary.json dict (keys in SUMMARY_KEYS) from the logs; ``closest`` is the
    (obstacle, region) of the smallest ground-truth distance (GroundTruth.closest_contact);
    ``planning_records`` the replanner's answers (Replanner.records); ``perception_counts``
    the perception system's frame counts by outcome (a camera's); ``harm`` what the arm
    touched or overran (harm.JudgeHarm; judged here from the log if not given);
    ``perceived_excess`` a camera run's ``PerceivedDistanceExcess`` (as a dict)."""
    from drake_safety.bodies.body_regions import region_name

    names = list(HumanBodiesOf(station).body_names)
    n = plant.num_positions()
    x = log["measured_state"]
    q, v = x[:, :n], x[:, n:]
    mode = log["mode"][:, 0].round().astype(int)
    status = log["status"]
    dt = scenario.simulation.control_period
    dist = log["true_distances"][:, : max(len(names), 1)]
    has_humans = len(names) > 0
    min_dist = float(dist.min()) if has_humans else math.inf
    goal = np.asarray(scenario.task.waypoints[-1], float)
    goal_error = float(np.abs(q[-1] - goal).max())
    final_speed = float(np.abs(v[-1]).max())
    lower, upper, _, effort_limit = JointLimits(plant)
    final_di = float(log["max_di_measured"][-1, 0])
    obstacle_di = log["obstacle_di"][:, : max(len(names), 1)]
    k_worst, worst_obstacle = np.unravel_index(int(np.argmax(obstacle_di)), obstacle_di.shape)
    worst_di = float(obstacle_di[k_worst, worst_obstacle]) if names else 0.0
    worst_region = int(round(log["obstacle_region"][k_worst, worst_obstacle]))
    if harm is None:
        harm = JudgeHarm(scenario,
                         SafetyPlannerOf(station).evaluation.spheres, log)
    harmed = harm.summary(person_contact=bool(has_humans and min_dist <= 0.0))

    def final(field):  # one status field at the end of the run (SafetyPlanner.STATUS_FIELDS)
        return float(SafetyPlanner.status_field(status[-1], field))

    summary = {
        "scenario": scenario.name,
        "safety_enabled": bool(scenario.safety.enabled),
        "duration_s": float(duration),
        "min_distance_m": _finite_or_none(min_dist),
        "obstacle_names": names,
        "min_distance_per_obstacle_m": [float(dist[:, k].min()) for k in range(len(names))],
        "closest_person": closest[0],
        "closest_body_region": closest[1],
        "max_danger_obstacle": names[worst_obstacle] if worst_di > 0 else None,
        "max_danger_body_region": (region_name(worst_region) if worst_di > 0 else None),
        **{key: harmed[key] for key in ("collision", "person_contact", "harmless",
                                        "world_contacts", "self_contacts",
                                        "world_clearance_m", "self_clearance_m")},
        "max_danger_index": float(log["max_di_measured"].max()),
        "final_danger_index": final_di,
        "cleared": bool(final_di < scenario.safety.threshold),
        "time_evasive_s": float(np.isin(mode, (Mode.EVASIVE, Mode.HOLDING)).sum() * dt),
        "evasive_onsets": int(final("evasive_onsets")),
        "goal_reached": bool(goal_error <= scenario.task.goal_tolerance_rad
                             and final_speed < 0.05),
        "goal_error_rad": goal_error,
        "goal_unreachable": bool(final("goal_unreachable") > 0.5),
        "final_q": q[-1].tolist(),
        "final_joint_speed_rad_s": final_speed,
        "replan_requests": int(final("replan_requests")),
        "replans_executed": int(final("replans_executed")),
        "replans_rejected": int(final("replans_rejected")),
        "replans_timed_out": int(final("replans_timed_out")),
        "shortcut_requests": int(final("shortcut_requests")),
        "shortcuts_adopted": int(final("shortcuts_adopted")),
        "shortcuts_refused": int(final("shortcuts_refused")),
        "planning_time_s": _planning_times(planning_records),
        "time_to_goal_s": _time_to_goal(log["t"], q, goal, scenario.task.goal_tolerance_rad),
        "faults": int(final("faults")),
        "time_in_fault_s": float((mode == Mode.FAULT).sum() * dt),
        "fault_intervals": _fault_intervals(log["t"], mode, status),
        "perception_frames": _perception_frames(log["t"], status, perception_counts),
        "perceived_distance_excess": perceived_excess,
        "joint_limits_respected": bool(((q >= lower - 1e-3) & (q <= upper + 1e-3)).all()),
        **{key: harmed[key] for key in ("joint_limit_impacts", "max_joint_speed_fraction",
                                        "max_joint_speed_joint", "max_point_speed_m_s",
                                        "max_point_speed_evasive_m_s")},
        "max_effort_fraction": float((np.abs(log["effort"]) / effort_limit).max()),
        "effort_saturated_s": harmed["effort_saturated_s"],
        "wall_time_s": float(wall_time),
        "real_time_factor": float(duration / wall_time) if wall_time > 0 else None,
    }
    assert set(summary) == set(SUMMARY_KEYS), set(summary) ^ set(SUMMARY_KEYS)
    return summary


def WriteRunOutputs(result: RunResult, out_dir) -> pathlib.Path:
    """Write summary.json, log.npz, playback.html (if recorded) and the plots."""
    from drake_safety.plots import WriteRunPlots

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(result.summary, indent=2) + "\n")
    np.savez_compressed(out / "log.npz", **{k: np.asarray(v, float) for k, v in
                                            result.log.items()})
    if result.meshcat is not None:
        (out / "playback.html").write_text(result.meshcat.StaticHtml())
    elif (out / "playback.html").exists():
        (out / "playback.html").unlink()  # never leave a stale page from an earlier run
    WriteRunPlots(result, out)
    return out
