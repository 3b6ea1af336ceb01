"""How conservative the camera perception was over a run (issue #9's acceptance figures).

``EvaluateConservativeness(scenario, station, frames)`` judges the frames a
``CameraPerception`` delivered (its ``frame_log``) against the ground truth at each frame's
capture time (the pipeline's own error; the latency is the safety system's, and the same for
the truth perception). For every used frame:

* Visibility. The scene is rendered again at each frame's capture time (the people at that
  time, the arm at the frame's measured q; noise-free). A true sphere of a person is *in
  view* when its centre projects into some camera's image within its depth range and nothing
  nearer hides it there: the rendered depth at that pixel is at least its near side,
  z_c - r - ``VISIBILITY_TOLERANCE_M`` (the rendered body is its segments, not the spheres).
  So a sphere hidden by the table, the arm, another person or the person's own body (the
  far leg behind the near one) is not in view: no single camera can see it. A frame has a
  person in view when any true sphere of a person is in view.
* Containment. For each true sphere in view, the margin it needs: the largest, over
  ``SURFACE_DIRECTIONS`` points on its surface, of the distance from the point to the union of
  the perceived spheres, max_s min_j (|s - c_j| - R_j) (<= 0: inside). A frame is covered at
  margin m when every true sphere in view needs at most m. The issue's figure: the fraction
  of frames with a person in view that are covered at the stated margin (>= 99 %), and the
  margin the 99th-percentile frame needs. The same over all the people's true spheres (seen
  or not) is reported beside it (``covered_fraction_all``).
* Distance. The perceived distance to the arm, d_p = min over robot spheres r and perceived
  spheres j of |c_r - c_j| - r_r - R_j, and the true one d_t (all true spheres, seen or not,
  so an occluded hand counts against the camera), both at the frame's q; the excess
  d_p - d_t (> 0: the camera thought the person farther than he was), 95th percentile
  <= 2 cm.
* Velocity. For each track, the true velocity of its person (the mean of the person's true
  sphere velocities; the person whose true spheres are nearest the track's centroid) against
  the track's Kalman velocity: the error's median and 95th percentile over frames in which
  the track has been seen for at least ``VELOCITY_SETTLE_S``.

``PerceivedDistanceExcess(scenario, station, frames)`` is the cheap part of the distance figure
for a run's summary (no rendering): the largest d_p - d_t over the delivered frames in which a
person is within ``safety.d_max`` of the arm, and when (issue #15, item 5).

Everything is computed after the run, from the log (nothing here runs in the simulation).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from drake_safety.core.spheres import SphereSet
from drake_safety.diagram import HumanBodiesOf, SafetyPlannerOf, WorldPlant

#: The issue's containment margin [m]: every true sphere in view lies inside the perceived
#: spheres grown by this (the pipeline's radius_margin_m is 2 cm; a voxel is 10 cm).
DEFAULT_MARGIN_M = 0.05
#: Slack of the visibility test [m] (module docstring).
VISIBILITY_TOLERANCE_M = 0.03
#: A track's velocity is judged once it has been seen this long [s] (the filter converges).
VELOCITY_SETTLE_S = 0.5


def _surface_directions() -> np.ndarray:
    """26 unit directions: the faces, edges and corners of a cube."""
    d = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)
                  if (x, y, z) != (0, 0, 0)], float)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


SURFACE_DIRECTIONS = _surface_directions()


@dataclasses.dataclass(frozen=True)
class ConservativenessReport:
    """The figures of one run (module docstring). Distances in metres, velocities in m/s.

    Attributes:
        frames_used: frames the perception delivered.
        frames_in_view: used frames with a person in view.
        margin_m: the stated containment margin.
        covered_fraction: of frames_in_view, those covered at margin_m.
        covered_fraction_all: the same with every true sphere of the people, seen or not.
        margin_p99_m: the margin the 99th-percentile frame needs (max over its spheres).
        margin_max_m: the largest margin any frame needs.
        spheres_in_view: true sphere-frames in view; spheres_hidden: those not in view.
        distance_excess_p95_m, distance_excess_max_m: d_p - d_t over frames_in_view.
        distance_excess_median_m: its median (negative: conservative).
        velocity_error_median_m_s, velocity_error_p95_m_s: |v_track - v_true| over settled
            track-frames (NaN without any).
    """

    frames_used: int
    frames_in_view: int
    margin_m: float
    covered_fraction: float
    covered_fraction_all: float
    margin_p99_m: float
    margin_max_m: float
    spheres_in_view: int
    spheres_hidden: int
    distance_excess_median_m: float
    distance_excess_p95_m: float
    distance_excess_max_m: float
    velocity_error_median_m_s: float
    velocity_error_p95_m_s: float

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class _Renderer:
    """The scenario's world, its people and its cameras, rendered at a time and an arm q."""

    def __init__(self, scenario):
        from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
        from pydrake.systems.framework import DiagramBuilder

        from drake_safety.perception.depth_camera import (
            AddDepthCameras,
            CameraIntrinsicsOf,
            CameraPoseOf,
        )
        from drake_safety.systems.human_bodies import HumanBodies
        from drake_safety.world import AddWorld

        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        self.arm = AddWorld(plant, scenario.robot.model_url, scenario.directives,
                            scenario.robot.model_name)
        plant.Finalize()
        humans = builder.AddSystem(HumanBodies(scenario.obstacles, scene_graph,
                                               people=scenario.people))
        builder.Connect(humans.geometry_pose_output,
                        scene_graph.get_source_pose_port(humans.source_id()))
        self.cameras = list(scenario.perception.cameras)
        self.sensors = AddDepthCameras(builder, scene_graph, self.cameras)
        self.plant = plant
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.intrinsics = [CameraIntrinsicsOf(c) for c in self.cameras]
        self.X_CW = [CameraPoseOf(c).inverse() for c in self.cameras]

    def visible(self, t: float, q, centres, radii) -> np.ndarray:
        """(N,) which spheres (c, r) some camera sees at time t with the arm at q."""
        from drake_safety.perception.depth_camera import DepthFrame

        self.context.SetTime(float(t))
        self.plant.SetPositions(self.plant.GetMyContextFromRoot(self.context), self.arm, q)
        seen = np.zeros(len(radii), bool)
        for camera, sensor, k, X_CW in zip(self.cameras, self.sensors, self.intrinsics,
                                           self.X_CW, strict=True):
            depth = DepthFrame(sensor, sensor.GetMyContextFromRoot(self.context))
            p_C = centres @ X_CW.rotation().matrix().T + X_CW.translation()
            z = p_C[:, 2]
            ok = (z > camera.min_depth_m) & (z < camera.max_depth_m)
            zs = np.where(ok, z, 1.0)
            col = np.rint(k.fx * p_C[:, 0] / zs + k.cx).astype(np.int64)
            row = np.rint(k.fy * p_C[:, 1] / zs + k.cy).astype(np.int64)
            ok &= (col >= 0) & (col < k.width) & (row >= 0) & (row < k.height)
            i = np.flatnonzero(ok)
            seen_depth = depth[row[i], col[i]]  # +inf: nothing there; 0: too near
            ok[i] = seen_depth >= z[i] - radii[i] - VISIBILITY_TOLERANCE_M
            seen |= ok
        return seen


def _needed_margins(true_centres, true_radii, perceived: SphereSet) -> np.ndarray:
    """(N,) the margin each true sphere needs to lie inside the perceived spheres."""
    if not len(perceived):
        return np.full(len(true_radii), np.inf)
    s = true_centres[:, None, :] + true_radii[:, None, None] * SURFACE_DIRECTIONS[None]
    s = s.reshape(-1, 3)  # (N * 26, 3)
    c = perceived.p_WC
    d2 = (np.einsum("ij,ij->i", s, s)[:, None] - 2.0 * (s @ c.T)
          + np.einsum("ij,ij->i", c, c)[None, :])
    gap = (np.sqrt(np.maximum(d2, 0.0)) - perceived.radii[None]).min(axis=1)
    return gap.reshape(len(true_radii), -1).max(axis=1)


def _min_distance(centres_a, radii_a, centres_b, radii_b) -> float:
    if not len(radii_a) or not len(radii_b):
        return np.inf
    d = np.linalg.norm(centres_a[:, None] - centres_b[None], axis=2)
    return float((d - radii_a[:, None] - radii_b[None]).min())


def EvaluateConservativeness(scenario, station, frames,
                             margin_m: float = DEFAULT_MARGIN_M) -> ConservativenessReport:
    """The module docstring's figures for one run.

    Args:
        scenario: the simulated scenario (its cameras).
        station: its ``MakeSafetySimulation`` diagram (the ``human_bodies``, ``plant`` and
            ``safety_planner`` subsystems: the truth, the world's arm and its spheres).
        frames: ``CameraPerception.frame_log`` of the run.
        margin_m: the stated containment margin [m].
    """
    from drake_safety.clearance import GroundTruth
    from drake_safety.world import ArmInstance

    humans = HumanBodiesOf(station)
    plant = WorldPlant(station)
    robot = SafetyPlannerOf(station).evaluation.spheres
    truth_judge = GroundTruth(plant, ArmInstance(plant, scenario.robot), robot, humans)
    renderer = _Renderer(scenario)
    person_ids = [i for i, is_person in enumerate(humans.obstacle_is_person) if is_person]
    used = [f for f in frames if f.used and f.spheres is not None]
    margins, margins_all, excess, in_view, hidden, v_err = [], [], [], 0, 0, []
    first = _first_seen(frames)
    for f in used:
        truth = humans.true_spheres_at(f.stamp)
        people = np.isin(truth.obstacle_ids, person_ids)
        c_t, r_t = truth.p_WC[people], truth.radii[people]
        c_r = truth_judge.robot_centres(f.q)
        r_r = robot.radii
        seen = renderer.visible(f.stamp, f.q, c_t, r_t)
        in_view += int(seen.sum())
        hidden += int((~seen).sum())
        if not seen.any():
            continue
        needed = _needed_margins(c_t, r_t, f.spheres)
        margins.append(float(needed[seen].max()))
        margins_all.append(float(needed.max()))
        excess.append(_min_distance(c_r, r_r, f.spheres.p_WC, f.spheres.radii)
                      - _min_distance(c_r, r_r, c_t, r_t))
        v_err += _velocity_errors(f, truth, person_ids, first)
    margins = np.asarray(margins)
    margins_all = np.asarray(margins_all)
    excess = np.asarray(excess)
    v_err = np.asarray(v_err)

    def pct(a, q):
        return float(np.percentile(a, q)) if a.size else float("nan")

    return ConservativenessReport(
        frames_used=len(used), frames_in_view=len(margins), margin_m=float(margin_m),
        covered_fraction=float((margins <= margin_m).mean()) if margins.size else float("nan"),
        covered_fraction_all=(float((margins_all <= margin_m).mean()) if margins_all.size
                              else float("nan")),
        margin_p99_m=pct(margins, 99), margin_max_m=pct(margins, 100),
        spheres_in_view=in_view, spheres_hidden=hidden,
        distance_excess_median_m=pct(excess, 50), distance_excess_p95_m=pct(excess, 95),
        distance_excess_max_m=pct(excess, 100), velocity_error_median_m_s=pct(v_err, 50),
        velocity_error_p95_m_s=pct(v_err, 95))


def _first_seen(frames) -> dict:
    """Track id -> the stamp of the first frame it appears in."""
    first = {}
    for f in frames:
        if f.spheres is None:
            continue
        for k in np.unique(f.spheres.obstacle_ids).tolist():
            first.setdefault(k, f.stamp)
    return first


def _velocity_errors(frame, truth: SphereSet, person_ids, first: dict) -> list:
    """|v_track - v_person| of the frame's settled tracks (module docstring); ``first``:
    ``_first_seen`` of the run."""
    out = []
    s = frame.spheres
    for k in np.unique(s.obstacle_ids).tolist():
        if frame.stamp - first.get(k, frame.stamp) < VELOCITY_SETTLE_S:
            continue
        rows = s.obstacle_ids == k
        centroid = s.p_WC[rows].mean(axis=0)
        best, v_true = np.inf, None
        for pid in person_ids:
            mine = truth.obstacle_ids == pid
            d = float(np.linalg.norm(truth.p_WC[mine] - centroid, axis=1).min())
            if d < best:
                best, v_true = d, truth.v_WC[mine].mean(axis=0)
        if v_true is not None:
            out.append(float(np.linalg.norm(s.v_WC[rows][0] - v_true)))
    return out


@dataclasses.dataclass(frozen=True)
class DistanceExcess:
    """The largest perceived-minus-true distance of a run (``PerceivedDistanceExcess``).

    Attributes:
        max_excess_m: max over the judged frames of min(d_p, d_max) - d_t [m] (> 0: the camera
            thought the person farther than he was); None without a judged frame.
        stamp_s: the capture time of that frame [s] (None without one).
        true_distance_m, perceived_distance_m: d_t and d_p in that frame (d_p None: nothing
            perceived).
        frames_judged: delivered frames with a person within d_max of the arm.
        d_max_m: the scenario's safety.d_max [m].
    """

    max_excess_m: float | None
    stamp_s: float | None
    true_distance_m: float | None
    perceived_distance_m: float | None
    frames_judged: int
    d_max_m: float

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def PerceivedDistanceExcess(scenario, station, frames) -> DistanceExcess:
    """The largest amount by which the perceived distance exceeded the true one over a run.

    For every delivered frame (``used``, with spheres) at its capture time t and its measured
    q: the true distance d_t between the world's arm (its spheres) and the people's true
    spheres at t (all of them, seen or not), and the perceived one d_p to the frame's
    delivered spheres (the tracker's: seen and unseen tracks; +inf when there are none), as
    ``EvaluateConservativeness``. A frame is judged when d_t < ``safety.d_max``: beyond d_max
    the danger index's distance factor (eq 2) is 0 whatever the camera saw. Its excess is
    min(d_p, d_max) - d_t, so a person within d_max whom the camera missed altogether counts
    as d_max - d_t (no infinity in a summary).

    No rendering: a frame costs a forward kinematics of the arm and one sphere-distance
    matrix (tens of microseconds), so it can run after every camera run.

    Args:
        scenario: the simulated scenario (its ``safety.d_max``).
        station: its ``MakeSafetySimulation`` diagram (the ``human_bodies``, ``plant`` and
            ``safety_planner`` subsystems: the truth, the world's arm and its spheres).
        frames: ``CameraPerception.frame_log`` of the run (``RunResult.perception_frames``).
    """
    from drake_safety.clearance import GroundTruth
    from drake_safety.world import ArmInstance

    d_max = float(scenario.safety.d_max)
    used = [f for f in frames if f.used and f.spheres is not None]
    humans = HumanBodiesOf(station)
    person_ids = [i for i, is_person in enumerate(humans.obstacle_is_person) if is_person]
    if not used or not person_ids:
        return DistanceExcess(None, None, None, None, 0, d_max)
    plant = WorldPlant(station)
    robot = SafetyPlannerOf(station).evaluation.spheres
    judge = GroundTruth(plant, ArmInstance(plant, scenario.robot), robot, humans)
    stamps = np.array([f.stamp for f in used])
    first = humans.true_spheres_at(float(stamps[0]))  # radii and ids do not change
    people = np.isin(first.obstacle_ids, person_ids)
    r_t = first.radii[people]
    c_t = humans.true_sphere_centres_at_times(stamps)[:, people]
    r_r = robot.radii
    best = None
    judged = 0
    for k, f in enumerate(used):
        c_r = judge.robot_centres(f.q)
        d_t = _min_distance(c_r, r_r, c_t[k], r_t)
        if not d_t < d_max:
            continue
        judged += 1
        d_p = _min_distance(c_r, r_r, f.spheres.p_WC, f.spheres.radii)
        excess = min(d_p, d_max) - d_t
        if best is None or excess > best[0]:
            best = (excess, float(f.stamp), d_t, d_p)
    if best is None:
        return DistanceExcess(None, None, None, None, 0, d_max)
    excess, stamp, d_t, d_p = best
    return DistanceExcess(float(excess), stamp, float(d_t),
                          float(d_p) if np.isfinite(d_p) else None, judged, d_max)
