"""CameraPerception: depth images -> tracked person spheres for the safety system (issue #9).

The camera counterpart of ``SpherePerception``, with the same output contract: the newest
processed frame at least its latency old, stamped with the frame's capture time; before any
frame is that old, an empty ``SphereSet`` stamped ``NO_SAMPLE_STAMP`` (stale).

The controller side of the camera (issue #16): it reads, per camera, a depth image and its
capture time (``<name>.depth_image``, ``<name>.frame_time``) and the measured arm state, and
nothing else; it never renders or reads a SceneGraph. The world side, the camera itself (the
render, the stereo noise and the fault injection: dropped, frozen, invalid and zero frames),
is ``DepthCameraSensor`` (systems/depth_camera_sensor.py) in simulation, or a real camera's
images over LCM.

One frame, at every tick of the cameras' rate (a periodic unrestricted update; all cameras
share one ``fps``), for each camera:

1. A camera's frame is new when its capture time is later than the last one seen; otherwise
   the camera gave nothing new ("dropped": the camera lost the frame, or it is late). The
   frame's stamp is its cameras' oldest capture time (the tick's time in simulation; the
   tick's time if that would not be after the last frame's stamp, or no camera gave a frame).
2. ``DepthPipeline.process`` with the robot's spheres at the measured state (the same
   ``DangerEvaluation.robot_sphere_centres`` the safety system uses): "invalid" (NaN/inf) and
   "empty" (no return at all) frames are no data. A frame equal, bit for bit, to the camera's
   previous frame is "frozen": no data either. Noisy frames of a live camera never repeat
   exactly (every pixel's noise is a fresh draw), so a repeat means the camera or its driver
   hangs; it is detected by content, whatever caused it.

The frame is used when every camera gave data: their detections go to one
``PersonTracker(per_sphere_velocity=False)`` update (Kalman-filter velocities on each track's
centroid, never the simulator's truth) and the tracker's spheres, stamped with the capture
time, enter the delivery queue, released ``pipeline.latency_s`` (+ the ``latency_spikes``
extra of a frame captured inside a spike window: a fault injected here, on the delivery of
the frame's spheres, not on the image) after capture. Otherwise the tracker only
predicts (unseen tracks grow) and nothing new is delivered: the output goes stale, and the
safety planner stops the arm once it is older than ``perception.stale_timeout_s``. Any camera
without data makes the whole frame unused (a camera's failure is never hidden by another's
view).

A person out of view is not "no person": the tracker keeps a track it no longer sees, grown by
``tracker.unseen_growth_m_s`` times the time unseen, for ``tracker.track_timeout_s``. One
exception: an unseen track at least half of whose last seen sphere centres lie inside the
spheres seen in this frame (grown by a voxel and ``pipeline.radius_margin_m``; "seen": not
the pipeline's cover of what lies beyond the view, ``Detection.num_seen``) is the same body seen
under another track (two people whose hands meet make one cluster, a new track, and split
again later): it is left out of the output at once (grown, it would soon engulf the arm and
make the planner flail at a phantom) and never holds it. A track that is merely near a body
seen (a second person occluded behind the first) is not contained and is kept.

When a track times out (in any frame, with or without data: a person lost during a dropout
counts) and any of its grown spheres reaches into the ``ReachZone`` (centred at the arm's
base, radius the arm's reach + ``safety.d_max``: where a person could be in danger whatever
the arm does), the output is held: frames are still processed but nothing is delivered
(stale => controlled stop) until something is seen where the lost person may be by now: a
sphere seen within ``gate_m`` + ``unseen_growth_m_s`` times the time since he was last seen of
a held track's last spheres. Someone seen far from there does not end the hold. A track lost
outside the zone is dropped. Without a zone every lost track holds (the conservative
default). The grown spheres decide because they are where the person may be by now: with the
defaults (1 s, 2 m/s) a track lost within about 2 m of the zone holds.

Warm-up: the camera runs before the simulation starts (``DepthCameraSensor``: the frames of
ticks -W .. -1, W = ceil(latency fps) + 1, show the scene at t = 0). The initialization event
processes ticks -W .. 0, each with the newest frame the camera had delivered by then (the
``<name>.warmup_frames`` input, then the frame on the image input at t = 0), so the output is
fresh at t = 0 instead of a fault at every start. Without that input (a real camera) the
ticks before t = 0 have no frame (dropped) and the output is stale until the first frame is
latency old.

Timing (``SpherePerception``'s): a frame captured at tick t_k enters the state by the update
at t_k; it is delivered at t_k + latency (+ spike). The delivered frame's age at time t is in
[latency, latency + 1/fps) plus a control period for a consumer updating at the same tick, so
``stale_timeout_s`` must exceed latency + 1/fps + a margin (one dropped frame then already
stops the arm; the camera scenarios derive their value in their files).

Every frame is logged (``frame_log``: capture time, status, used or held, detections, the
delivered spheres, the measured q, the update's wall time) and counted (``frame_counts``: the
``perception_frames`` entry of summary.json).

Frame statuses (``FRAME_STATUSES``) keep their meaning across the split: "dropped" is a tick
without a new frame from some camera, "frozen" a new frame equal to that camera's last,
"invalid" NaN/inf depth (or a non-finite measured state), "empty" no return.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from drake_safety.core.spheres import SphereSet
from drake_safety.perception.config import PerceptionConfig
from drake_safety.perception.depth_camera import CameraIntrinsicsOf, CameraPoseOf
from drake_safety.perception.fault_windows import (
    TIME_TOLERANCE_S,
    FaultWindows,
    NewestDelivered,
)
from drake_safety.perception.pipeline import DepthPipeline
from drake_safety.perception.tracker import PersonTracker, TrackerState
from drake_safety.systems.depth_camera_sensor import (
    NO_FRAME_TIME,
    CameraPortNames,
    WarmupFrameCount,
)
from drake_safety.systems.sphere_perception import NO_SAMPLE_STAMP

#: A frame's status in the log. "ok": every camera gave data; "dropped": a camera's frame was
#: lost; "frozen": a camera repeated its last frame; "invalid": NaN/inf depth (or a
#: non-finite measured state: no self-filter possible); "empty": a frame with no return.
FRAME_STATUSES = ("ok", "dropped", "frozen", "invalid", "empty")

#: The keys of ``frame_counts`` (summary.json's ``perception_frames``).
FRAME_COUNT_KEYS = ("frames", "used", "dropped", "frozen", "invalid", "empty", "held")

#: The camera statuses, worst first: a frame's status is its worst camera's.
_STATUS_ORDER = ("invalid", "empty", "frozen", "dropped", "ok")


def _seen_spheres(detections, stamp: float) -> SphereSet:
    """The spheres the cameras saw in a frame: every detection's seen spheres
    (``Detection.num_seen``), without the pipeline's cover of what lies beyond the view (a
    cover is where a person may be, not where someone was seen). These are the spheres of
    the tracks the frame updated, less the covers."""
    if not detections:
        return SphereSet.empty(stamp)
    centres = np.vstack([d.centres[:d.num_seen] for d in detections])
    radii = np.concatenate([d.radii[:d.num_seen] for d in detections])
    return SphereSet(centres, radii, np.zeros_like(centres), np.zeros(len(radii), np.int64),
                     stamp)


def _near(track, seen: SphereSet, gap_m: float) -> bool:
    """Whether a sphere of ``seen`` comes within gap_m (surface to surface) of the track's
    last spheres."""
    if not len(seen):
        return False
    d = np.linalg.norm(track.centres[:, None, :] - seen.p_WC[None], axis=2)
    return bool((d - track.radii[:, None] - seen.radii[None] <= gap_m).any())


#: An unseen track is the same body seen under another track when at least this share of
#: its last sphere centres lies inside the seen spheres (grown by a voxel and the margin).
CONTAINED_FRACTION = 0.5


def _contained(track, seen: SphereSet, tolerance_m: float) -> bool:
    """Whether the seen spheres (grown by tolerance_m) contain at least CONTAINED_FRACTION
    of the track's last sphere centres: the same body, now seen under another track (two
    people merged into one cluster and split again, a limb cut off by an occlusion). A
    person merely standing near a body that is seen (occluded behind it) is not contained:
    his centres lie behind the seen surfaces' spheres."""
    if not len(seen) or not len(track.radii):
        return False
    centres = track.centres[:track.num_seen]  # not the cover beyond the view (pipeline step 7)
    d = np.linalg.norm(centres[:, None, :] - seen.p_WC[None], axis=2)
    inside = (d <= seen.radii[None] + tolerance_m).any(axis=1)
    return bool(inside.mean() >= CONTAINED_FRACTION)


@dataclasses.dataclass(frozen=True)
class ReachZone:
    """Where a lost person may be in danger: a sphere at the arm's base [m, W].

    Attributes:
        centre: (3,) the arm's base point p_WBase.
        radius: the arm's reach plus ``safety.d_max``.
    """

    centre: tuple[float, float, float]
    radius: float

    def __post_init__(self):
        c = np.asarray(self.centre, float)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise ValueError(f"ReachZone.centre must be 3 finite numbers, got {self.centre}")
        if not (math.isfinite(self.radius) and self.radius >= 0):
            raise ValueError(f"ReachZone.radius must be finite and >= 0, got {self.radius}")
        object.__setattr__(self, "centre", tuple(float(x) for x in c))

    def touches(self, spheres: SphereSet) -> bool:
        """Whether any sphere of ``spheres`` reaches into the zone."""
        if not len(spheres):
            return False
        gap = np.linalg.norm(spheres.p_WC - np.asarray(self.centre), axis=1) - spheres.radii
        return bool((gap <= self.radius).any())


def ArmReachZone(evaluation, q_lower, q_upper, d_max: float, samples: int = 512,
                 seed: int = 0) -> ReachZone:
    """The ``ReachZone`` of the arm of ``evaluation`` (a DangerEvaluation).

    The base point is the origin of the first body carrying robot spheres at q = 0 (the first
    link, whose joint axis passes through the base); the reach is the largest |p_WS - p_base|
    + r_S over the robot spheres at q = 0, the limits' corners' midpoint and ``samples``
    uniform random configurations within [q_lower, q_upper] (a sampled estimate: with 512
    samples it misses an arm's true reach by a few centimetres at most, well inside d_max).
    """
    plant = evaluation.plant
    q_lower = np.asarray(q_lower, float)
    q_upper = np.asarray(q_upper, float)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.zeros(plant.num_positions()))
    base = plant.EvalBodyPoseInWorld(context, evaluation.bodies[0]).translation()
    rng = np.random.default_rng(seed)
    qs = [np.clip(np.zeros_like(q_lower), q_lower, q_upper), 0.5 * (q_lower + q_upper)]
    qs += list(q_lower + rng.random((int(samples), q_lower.size)) * (q_upper - q_lower))
    radii = evaluation.spheres.radii
    reach = max(float((np.linalg.norm(evaluation.robot_sphere_centres(q) - base, axis=1)
                       + radii).max()) for q in qs)
    return ReachZone(tuple(base), reach + float(d_max))


@dataclasses.dataclass(frozen=True, eq=False)
class FrameRecord:
    """One frame in the log (immutable).

    Attributes:
        stamp: capture time [s] (negative for the warm-up frames).
        tick: the frame's tick index (stamp = tick / fps).
        status: one of FRAME_STATUSES (its worst camera's).
        camera_status: each camera's status.
        used: the frame's spheres entered the delivery queue.
        held: the frame gave data but was held back (a person lost near the arm).
        num_detections: clusters found (all cameras).
        release_time: when the frame is delivered [s] (NaN unless used).
        spheres: the tracker's spheres of this frame (None unless the tracker was updated
            with data).
        q: the measured arm configuration at capture.
        wall_time_s: wall-clock time of the update (reading the images, pipeline, tracker;
            the render and the noise are the sensor model's, unless this update is the
            first to evaluate its image).
    """

    stamp: float
    tick: int
    status: str
    camera_status: tuple[str, ...]
    used: bool
    held: bool
    num_detections: int
    release_time: float
    spheres: SphereSet | None
    q: np.ndarray
    wall_time_s: float


def FrameLogArrays(frames) -> dict:
    """A frame log (``CameraPerception.frame_log``) as plain arrays, e.g. for log.npz:
    ``frame_stamp`` [s], ``frame_status`` (index into FRAME_STATUSES), ``frame_used``,
    ``frame_held`` (0/1), ``frame_detections``, ``frame_release_time`` [s] (NaN unless used),
    ``frame_wall_time`` [s]."""
    return {
        "frame_stamp": np.array([f.stamp for f in frames], float),
        "frame_status": np.array([FRAME_STATUSES.index(f.status) for f in frames], float),
        "frame_used": np.array([f.used for f in frames], float),
        "frame_held": np.array([f.held for f in frames], float),
        "frame_detections": np.array([f.num_detections for f in frames], float),
        "frame_release_time": np.array([f.release_time for f in frames], float),
        "frame_wall_time": np.array([f.wall_time_s for f in frames], float),
    }


@dataclasses.dataclass(frozen=True, eq=False)
class _Delivery:
    release_time: float
    spheres: SphereSet
    cloud: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class CameraState:
    """The abstract state of ``CameraPerception`` (immutable; contexts may share it).

    Attributes:
        tick: the last processed tick (None before the first).
        queue: frames awaiting or in delivery, oldest first.
        tracker: the PersonTracker's state.
        last_frames: each camera's last frame (None before its first).
        frame_times: each camera's last frame's capture time (empty before the first tick).
        log: the frame log as a linked list (previous, FrameRecord) (None: empty).
        held_tracks: the lost tracks (``tracker.Track``, their last spheres) that hold the
            output (empty: not held).
    """

    tick: int | None = None
    queue: tuple[_Delivery, ...] = ()
    tracker: TrackerState = dataclasses.field(default_factory=TrackerState)
    last_frames: tuple = ()
    frame_times: tuple = ()
    log: tuple | None = None
    held_tracks: tuple = ()

    def __deepcopy__(self, memo):
        return self


class CameraPerception(LeafSystem):
    """Depth images -> a stamped, tracked ``SphereSet`` (module docstring).

    Input ports, per camera of ``config.cameras`` (``<name>`` its name; a
    ``DepthCameraSensor``'s outputs of the same names, or a real camera's):
        <name>.depth_image: ``ImageDepth32F`` (abstract): the camera's newest frame.
        <name>.frame_time: 1-vector: its capture time [s] (-inf: none yet). A frame is new
            when its capture time is later than the last one seen.
        <name>.warmup_frames: (abstract, optional: unconnected, no warm-up) the
            ``CameraFrame``s the camera delivered before t = 0, read by the initialization.
    and:
        measured_state: the arm's [q; v] (for the robot self-filter).

    Output ports:
        perceived_spheres: ``SphereSet`` (abstract), as ``SpherePerception``'s.
        point_cloud: (K, 3) float array (abstract): the delivered frame's decimated
            foreground points (robot removed), for Meshcat; (0, 3) before the first.

    Args:
        config: the perception config (kind "camera"): cameras, pipeline, tracker, faults.
        evaluation: a DangerEvaluation of the arm (its own instance): robot sphere centres
            at q and their radii.
        backgrounds: camera name -> frames captured without people
            (``depth_camera.CaptureBackgrounds``).
        reach_zone: where a lost track holds the output (``ArmReachZone``); None: everywhere.

    Raises:
        ValueError: another kind than "camera", a camera without background frames, or a
            config that ``PerceptionConfig.Validate`` refuses (a ``ScenarioError`` naming the
            field: no camera, cameras with different fps or names used twice, malformed
            fault windows, a bad latency).
    """

    def __init__(self, config: PerceptionConfig, evaluation, backgrounds: dict,
                 reach_zone: ReachZone | None = None):
        super().__init__()
        if config.kind != "camera":
            raise ValueError(f"CameraPerception needs perception.kind 'camera', got "
                             f"{config.kind!r}")
        config.Validate("CameraPerception")  # the rules of every field (perception/config.py)
        cameras = list(config.cameras)
        rates = {float(c.fps) for c in cameras}
        latency = float(config.pipeline.latency_s)
        self._config = config
        self._cameras = cameras
        self._fps = rates.pop()
        self._period = 1.0 / self._fps
        self._latency = latency
        self._windows = FaultWindows.FromConfig(config)  # all validated; used: latency_spikes
        self._evaluation = evaluation
        self._radii = np.asarray(evaluation.spheres.radii, float)
        self._nq = evaluation.nq
        self._reach_zone = reach_zone
        self._tracker = PersonTracker(config.tracker, per_sphere_velocity=False)
        self._gate = float(config.tracker.gate_m)
        self._growth = float(config.tracker.unseen_growth_m_s)
        self._contain_tol = float(config.pipeline.radius_margin_m + config.pipeline.voxel_size_m)
        self._warmup = WarmupFrameCount(config)
        self._pipelines = []
        for camera in cameras:
            if camera.name not in backgrounds or not len(backgrounds[camera.name]):
                raise ValueError(f"camera {camera.name!r} has no background frames")
            pipeline = DepthPipeline(CameraIntrinsicsOf(camera), CameraPoseOf(camera),
                                     config.pipeline, camera)
            pipeline.set_background(backgrounds[camera.name])
            self._pipelines.append(pipeline)

        self.image_inputs, self.frame_time_inputs, self.warmup_inputs = [], [], []
        for c in cameras:
            image, frame_time, warmup = CameraPortNames(c.name)
            self.image_inputs.append(self.DeclareAbstractInputPort(
                image, AbstractValue.Make(ImageDepth32F(c.width, c.height))))
            self.frame_time_inputs.append(self.DeclareVectorInputPort(frame_time, 1))
            self.warmup_inputs.append(self.DeclareAbstractInputPort(
                warmup, AbstractValue.Make(())))
        self.measured_state_input = self.DeclareVectorInputPort(
            "measured_state", evaluation.nq + evaluation.nv)
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(CameraState()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._on_tick)
        # Manual stepping without a Simulator: context.SetTime(t); ExecuteForcedEvents(context).
        self.DeclareForcedUnrestrictedUpdateEvent(self._on_tick)
        prerequisites = {self.time_ticket(), self.abstract_state_ticket(self._state_index)}
        self.perceived_spheres_output = self.DeclareAbstractOutputPort(
            "perceived_spheres", lambda: AbstractValue.Make(SphereSet.empty(NO_SAMPLE_STAMP)),
            self._calc_perceived, prerequisites_of_calc=prerequisites)
        self.point_cloud_output = self.DeclareAbstractOutputPort(
            "point_cloud", lambda: AbstractValue.Make(np.zeros((0, 3))),
            self._calc_cloud, prerequisites_of_calc=prerequisites)

    # ------------------------------------------------------------------------- properties

    @property
    def config(self) -> PerceptionConfig:
        return self._config

    @property
    def warmup_frames(self) -> int:
        """Frames processed before t = 0 (module docstring): ``WarmupFrameCount``."""
        return self._warmup

    def camera_ports(self, name: str) -> tuple:
        """(depth image, frame time, warm-up frames) input ports of the camera ``name``."""
        i = [c.name for c in self._cameras].index(name)
        return self.image_inputs[i], self.frame_time_inputs[i], self.warmup_inputs[i]

    def get_state(self, context) -> CameraState:
        return context.get_abstract_state(self._state_index).get_value()

    def frame_log(self, context) -> tuple[FrameRecord, ...]:
        """Every frame processed so far, oldest first."""
        records, node = [], self.get_state(context).log
        while node is not None:
            node, record = node
            records.append(record)
        return tuple(reversed(records))

    def frame_counts(self, context) -> dict:
        """{frames, used, dropped, frozen, invalid, empty, held}: frames processed (warm-up
        included), frames delivered, frames by non-ok status, and ok frames held back."""
        log = self.frame_log(context)
        counts = {key: 0 for key in FRAME_COUNT_KEYS}
        counts["frames"] = len(log)
        for r in log:
            counts["used"] += r.used
            counts["held"] += r.held
            if r.status != "ok":
                counts[r.status] += 1
        return counts

    def in_window(self, kind: str, t: float) -> bool:
        """Whether t lies in a fault window of ``kind`` (dropouts, frozen, invalid,
        zero_frames, latency_spikes)."""
        return self._windows.holds(kind, t)

    def extra_latency(self, t: float) -> float:
        """The latency spike of a frame captured at t [s] (the largest window's)."""
        return self._windows.extra_latency(t)

    # ---------------------------------------------------------------------------- frames

    def _tick(self, t: float) -> int:
        return math.floor(t * self._fps + 1e-6)

    def _process(self, old: CameraState, tick: int, t: float, q, frames,
                 start: float) -> CameraState:
        """One frame at tick (time t): the module docstring's steps, the tracker, the log.

        ``frames``: per camera, its new frame as (capture time, float32 (H, W) depth), or
        None (no new frame: "dropped"); ``start``: the update's perf_counter at its start."""
        n = len(self._cameras)
        last = list(old.last_frames) or [None] * n
        times = list(old.frame_times) or [NO_FRAME_TIME] * n
        new = [f[0] for f in frames if f is not None]
        stamp = min(new) if new else t  # the frame's oldest capture time (the tick's time)
        if not stamp > old.tracker.stamp:  # cameras whose clocks disagree: never backwards
            stamp = t
        t = stamp
        statuses, detections, clouds = [], [], []
        centres = None
        if np.isfinite(q).all():
            centres = self._evaluation.robot_sphere_centres(q)
        for i in range(n):
            if frames[i] is None:
                statuses.append("dropped")
                continue
            times[i], frame = frames[i]
            repeated = last[i] is not None and np.array_equal(frame, last[i])
            last[i] = frame
            if centres is None:
                statuses.append("invalid")
                continue
            result = self._pipelines[i].process(frame, centres, self._radii)
            status = result.status
            if status == "ok" and repeated:
                status = "frozen"
            statuses.append(status)
            if status == "ok":
                detections.extend(result.detections)
                clouds.append(result.cloud)
        status = min(statuses, key=_STATUS_ORDER.index)
        usable = status == "ok"
        tracker_state, out = self._tracker.step(old.tracker, t, detections if usable else ())
        seen = _seen_spheres(detections if usable else (), t)
        spheres = self._without_accounted(tracker_state, out, seen)
        held_tracks = old.held_tracks
        if out.lost:  # also in frames without data: nothing seen accounts for them then
            held_tracks = held_tracks + self._unaccounted(old.tracker, out, seen)
        if held_tracks and usable and self.seen_again(held_tracks, seen, t):
            held_tracks = ()
        used = usable and not held_tracks
        queue = old.queue
        release = math.nan
        if used:
            release = t + self._latency + self.extra_latency(t)
            cloud = (np.concatenate(clouds) if clouds else np.zeros((0, 3)))
            cloud.setflags(write=False)
            queue = self._pruned(queue + (_Delivery(release, spheres, cloud),), t)
        record = FrameRecord(
            stamp=t, tick=tick, status=status, camera_status=tuple(statuses), used=used,
            held=usable and not used, num_detections=len(detections) if usable else 0,
            release_time=release, spheres=spheres if usable else None,
            q=np.array(q, float), wall_time_s=time.perf_counter() - start)
        return CameraState(tick, queue, tracker_state, tuple(last), tuple(times),
                           (old.log, record), held_tracks)

    def seen_again(self, held_tracks, seen: SphereSet, t: float) -> bool:
        """Whether something seen at time t is where a held (lost) person may be by now:
        within ``gate_m`` + ``unseen_growth_m_s`` (t - last seen) of his last spheres."""
        return any(_near(track, seen, self._gate + self._growth * (t - track.last_seen))
                   for track in held_tracks)

    def _without_accounted(self, tracker: TrackerState, out, seen: SphereSet) -> SphereSet:
        """``out.spheres`` without the unseen tracks the spheres seen contain (``_contained``):
        the same body seen under another track (two people merged into one cluster and split
        again), whose growing copy would otherwise engulf the arm. Any other unseen track (a
        person out of view, or occluded next to one seen) stays, grown."""
        if not out.unseen or not len(seen):
            return out.spheres
        unseen = set(out.unseen)
        drop = [t.track_id for t in tracker.tracks
                if t.track_id in unseen and _contained(t, seen, self._contain_tol)]
        if not drop:
            return out.spheres
        s = out.spheres
        keep = ~np.isin(s.obstacle_ids, drop)
        return SphereSet(s.p_WC[keep], s.radii[keep], s.v_WC[keep], s.obstacle_ids[keep],
                         s.stamp, regions=s.regions[keep])

    def _unaccounted(self, tracker: TrackerState, out, seen: SphereSet) -> tuple:
        """The tracks lost at this update (``out.lost``; ``tracker`` is the state before it)
        that hold the output: those whose grown spheres (``out.lost_spheres``) reach into the
        reach zone and that the spheres seen in this frame do not contain (a contained track
        is a body still in view under another track, not a person gone)."""
        lost = set(out.lost)
        held = []
        for track in tracker.tracks:
            if track.track_id not in lost:
                continue
            if self._reach_zone is not None:
                rows = out.lost_spheres.obstacle_ids == track.track_id
                grown = out.lost_spheres
                grown = SphereSet(grown.p_WC[rows], grown.radii[rows], grown.v_WC[rows],
                                  grown.obstacle_ids[rows], grown.stamp)
                if not self._reach_zone.touches(grown):
                    continue
            if not _contained(track, seen, self._contain_tol):
                held.append(track)
        return tuple(held)

    @staticmethod
    def _delivered_index(queue, now: float) -> int:
        return NewestDelivered([d.release_time for d in queue], now)

    def _pruned(self, queue, now: float):
        """Drops the deliveries older than the one delivered at ``now`` (never needed again)."""
        return queue[max(self._delivered_index(queue, now), 0):]

    def _frames(self, context, old: CameraState):
        """Per camera, its new frame on the input ports as (capture time, depth), or None
        when its capture time is not after the last one seen (no new frame)."""
        times = old.frame_times or (NO_FRAME_TIME,) * len(self._cameras)
        frames = []
        for image_port, time_port, last in zip(self.image_inputs, self.frame_time_inputs,
                                               times, strict=True):
            captured = float(time_port.Eval(context)[0])
            if not captured > last:
                frames.append(None)
                continue
            image = image_port.Eval(context)
            frames.append((captured, np.array(image.data, np.float32)[:, :, 0]))
        return frames

    def _warmup_frames(self, context):
        """Per camera, the frames delivered before t = 0 and the one at t = 0 (capture
        time, depth), oldest first."""
        out = []
        for port, now in zip(self.warmup_inputs, self._frames(context, CameraState()),
                             strict=True):
            early = port.Eval(context) if port.HasValue(context) else ()
            frames = [(f.time, f.depth) for f in early]
            if now is not None and (not frames or now[0] > frames[-1][0]):
                frames.append(now)
            out.append(frames)
        return out

    def _measured_q(self, context):
        return np.array(self.measured_state_input.Eval(context)[: self._nq], float)

    def _initialize(self, context, state):
        """The warm-up: ticks -W .. 0, each with the newest frame the camera had delivered
        by then (``<name>.warmup_frames``, then the frame on the input at t = 0)."""
        if context.get_time() != 0.0:  # initialised later: no warm-up (the world moves)
            return self._on_tick(context, state)
        start = time.perf_counter()
        delivered = self._warmup_frames(context)
        q = self._measured_q(context)
        s = CameraState()
        for tick in range(-self._warmup, 1):
            t = tick * self._period
            times = s.frame_times or (NO_FRAME_TIME,) * len(self._cameras)
            frames = []
            for camera_frames, last in zip(delivered, times, strict=True):
                shown = [f for f in camera_frames if f[0] <= t + TIME_TOLERANCE_S]
                frames.append(shown[-1] if shown and shown[-1][0] > last else None)
            s = self._process(s, tick, t, q, frames, start)
            start = time.perf_counter()
        state.get_mutable_abstract_state(self._state_index).set_value(s)
        return EventStatus.Succeeded()

    def _on_tick(self, context, state):
        start = time.perf_counter()
        t = context.get_time()
        old = self.get_state(context)
        tick = self._tick(t)
        if old.tick is not None and tick <= old.tick:
            return EventStatus.DidNothing()
        new = self._process(old, tick, t, self._measured_q(context),
                            self._frames(context, old), start)
        state.get_mutable_abstract_state(self._state_index).set_value(new)
        return EventStatus.Succeeded()

    # --------------------------------------------------------------------------- outputs

    def _delivered(self, context) -> _Delivery | None:
        queue = self.get_state(context).queue
        i = self._delivered_index(queue, context.get_time())
        return queue[i] if i >= 0 else None

    def _calc_perceived(self, context, output):
        d = self._delivered(context)
        output.set_value(d.spheres if d is not None else SphereSet.empty(NO_SAMPLE_STAMP))

    def _calc_cloud(self, context, output):
        d = self._delivered(context)
        output.set_value(d.cloud if d is not None else np.zeros((0, 3)))


#: Perceived-sphere slots the Meshcat overlay draws per obstacle for ``kind: camera`` (the
#: pipeline makes one sphere per occupied 10 cm voxel: ~100-150 for a person seen whole).
DISPLAYED_SPHERES_PER_OBSTACLE = 200


def MakeCameraPerception(scenario, evaluation, q_lower, q_upper) -> CameraPerception:
    """A ``CameraPerception`` named "perception" for ``scenario``: the background frames are
    captured first (``CaptureBackgrounds``: the scenario's world without people, rendered
    once at build time); the reach zone is ``ArmReachZone(evaluation, q_lower, q_upper,
    scenario.safety.d_max)``. Nothing here renders or reads the SceneGraph of the run."""
    from drake_safety.perception.depth_camera import CaptureBackgrounds

    config = scenario.perception
    backgrounds = CaptureBackgrounds(scenario)
    zone = ArmReachZone(evaluation, q_lower, q_upper, scenario.safety.d_max)
    perception = CameraPerception(config, evaluation, backgrounds, zone)
    perception.set_name("perception")
    return perception


def AddCameraPerception(builder, scenario, evaluation, measured_state_port, image_ports,
                        q_lower, q_upper) -> CameraPerception:
    """``MakeCameraPerception`` in ``builder``, reading the cameras' ports.

    ``image_ports``: port name -> output port, with ``<name>.depth_image`` and
    ``<name>.frame_time`` of every camera of ``scenario.perception`` and, optionally,
    ``<name>.warmup_frames`` (``AddCameraSensors``' result, or a station's exported ports of
    those names). ``measured_state_port`` (the arm's [q; v]) feeds the self-filter.

    Raises:
        ValueError: a camera's depth image or frame time port missing from ``image_ports``.
    """
    perception = builder.AddSystem(MakeCameraPerception(scenario, evaluation, q_lower, q_upper))
    for camera in scenario.perception.cameras:
        names = CameraPortNames(camera.name)
        for name, port, required in zip(names, perception.camera_ports(camera.name),
                                        (True, True, False), strict=True):
            if name in image_ports:
                builder.Connect(image_ports[name], port)
            elif required:
                raise ValueError(f"AddCameraPerception: no port {name!r} in image_ports "
                                 f"(has {sorted(image_ports)})")
    builder.Connect(measured_state_port, perception.measured_state_input)
    return perception
