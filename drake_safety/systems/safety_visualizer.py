"""SafetyVisualizer: Meshcat overlays of perception, critical points and the safety mode.

A publish-only LeafSystem. At ``publish_period`` (30 Hz by default, decoupled from the 1 kHz
control rate), at initialization and on ``ForcedPublish`` it draws:

* the perceived obstacle spheres (translucent blue);
* one line per critical point, from the robot point p_r to the obstacle point p_h, coloured by
  its danger index: green when DI <= DI_t / 2, orange when DI <= DI_t, red above
  (:func:`di_colour_index`);
* the arm "tinted by mode": the robot spheres of every link, drawn as a translucent overlay
  whose colour tells the safety planner's mode (nominal: faint grey, evasive: orange, holding:
  yellow, fault: red);
* the camera's point cloud (``perception.kind: camera``; the ``point_cloud`` input, the
  delivered frame's foreground points with the robot removed), in white.

Meshcat recordings (``meshcat.StartRecording()``) can animate only transforms and properties,
not object creation or line geometry. So every object is created once (at construction, again if
someone deletes the prefix) and each publish only calls ``SetTransform`` / ``SetProperty`` with
``time_in_recording = context.get_time()``:

* an obstacle sphere is a unit sphere scaled by its radius (``scale`` property);
* a critical-point line is three pre-created unit-length cylinders (one per colour, Drake's
  Cylinder runs along its z axis) under one slot node. The slot node is posed with its origin at
  the segment's midpoint and its z axis along the segment; the cylinder of the current colour is
  shown and stretched to the segment length (``scale`` = [1, 1, length]), the other two hidden;
* the robot-sphere overlay has one group per mode; a group holds one node per link, posed at the
  link's X_WB, and under it the link's spheres fixed at p_BS, so the world centres are
  p_WS = X_WB * p_BS. Only the current mode's group is visible.

The point cloud is geometry, which a recording cannot change: each new cloud is its own object,
``safety/point_cloud/<k>``, created when it first arrives (kept at most ``max_cloud_points``
points, evenly decimated, and at most one new cloud per ``cloud_period`` of simulated time),
hidden at time 0 and shown from its time until the next cloud's, so the playback shows each
cloud in its time. After ``max_cloud_objects`` clouds the slots are reused from 0 (the live
view stays right; a recording longer than ``max_cloud_objects * cloud_period`` shows the newer
cloud in a reused slot's earlier times). The ``point_cloud`` folder toggles them all.

Transforms and scales live on different nodes (Meshcat's ``set_transform`` resets a node's
scale), so the two never fight, live or in playback. Unused slots are hidden with
``visible = False``.

Meshcat paths (relative to ``/drake``), with ``prefix`` = "safety" by default::

    safety/perceived/<i>                  obstacle sphere slot i (pose, visible)
    safety/perceived/<i>/sphere           its unit sphere (scale)
    safety/critical/<k>                   critical-point slot k (pose, visible)
    safety/critical/<k>/<green|orange|red>   its cylinders (scale, visible)
    safety/arm/<nominal|evasive|holding|fault>          mode group (visible)
    safety/arm/<mode>/<body>              link overlay (pose X_WB)
    safety/arm/<mode>/<body>/<j>          robot sphere j of that link (fixed at p_BS)
    safety/point_cloud/<k>                camera point cloud k (visible)
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Cylinder, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.perception import PointCloud
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_safety.bodies.robot_spheres import RobotSpheres
from drake_safety.core.spheres import SphereSet
from drake_safety.danger_evaluation import DangerReport, SphereBodies
from drake_safety.planning.mode_machine import Mode

#: Names of the three critical-point colours, indexed by :func:`di_colour_index`.
DI_COLOUR_NAMES = ("green", "orange", "red")

#: Line colours, indexed by :func:`di_colour_index`.
DI_COLOURS = (
    Rgba(0.1, 0.75, 0.1, 1.0),
    Rgba(1.0, 0.55, 0.0, 1.0),
    Rgba(0.9, 0.05, 0.05, 1.0),
)

#: Colour of the perceived obstacle spheres.
PERCEIVED_COLOUR = Rgba(0.2, 0.45, 1.0, 0.3)

#: Robot-sphere overlay colour for each mode.
MODE_COLOURS = {
    Mode.NOMINAL: Rgba(0.6, 0.6, 0.6, 0.08),
    Mode.EVASIVE: Rgba(1.0, 0.55, 0.0, 0.35),
    Mode.HOLDING: Rgba(1.0, 0.9, 0.0, 0.35),
    Mode.FAULT: Rgba(1.0, 0.0, 0.0, 0.4),
}

#: Radius of the critical-point line cylinders [m].
LINE_RADIUS_M = 0.006

#: Smallest drawn obstacle-sphere radius [m] (a radius-0 point obstacle stays visible).
MIN_DRAWN_RADIUS_M = 0.005

#: Colour and point size [m] of the camera's point cloud.
CLOUD_COLOUR = Rgba(0.95, 0.95, 0.95, 1.0)
CLOUD_POINT_SIZE_M = 0.012

#: Smallest line length scale [m] (a zero scale would make the node's matrix singular).
MIN_LINE_LENGTH_M = 1e-4


def di_colour_index(di: float, threshold: float) -> int:
    """Colour category of a critical point.

    Args:
        di: the danger index DI of the point.
        threshold: the danger threshold DI_t (> 0).

    Returns:
        0 (green) if DI <= DI_t / 2, 1 (orange) if DI <= DI_t, 2 (red) otherwise. A NaN DI is
        red: an unknown danger is shown as the worst.
    """
    di = float(di)
    threshold = float(threshold)
    if di <= 0.5 * threshold:
        return 0
    if di <= threshold:
        return 1
    return 2


def _mode_from_value(value: float) -> Mode:
    """The Mode a mode-port value names; anything else (NaN, out of range) is FAULT."""
    if not math.isfinite(value):
        return Mode.FAULT
    k = round(value)
    if abs(value - k) > 1e-6:
        return Mode.FAULT
    try:
        return Mode(k)
    except ValueError:
        return Mode.FAULT


def _segment_pose(p_WA: np.ndarray, p_WB: np.ndarray) -> tuple[RigidTransform, float]:
    """Pose X_WL of a line frame L (origin at the midpoint, z along A->B) and the length."""
    d = p_WB - p_WA
    length = float(np.linalg.norm(d))
    if length > 1e-12:
        R_WL = RotationMatrix.MakeFromOneVector(d / length, 2)
    else:
        R_WL = RotationMatrix()
    return RigidTransform(R_WL, 0.5 * (p_WA + p_WB)), length


class SafetyVisualizer(LeafSystem):
    """Draws perceived spheres, critical-point lines and the mode-tinted arm in Meshcat.

    Input ports:
        perceived_spheres: the perceived SphereSet (abstract). Spheres beyond
            ``num_perceived_spheres`` are not drawn; an invalid set (``problems()``) hides all.
        report: DangerReport (abstract), e.g. the safety planner's ``commanded_report``. Rows
            beyond ``num_critical_slots`` are not drawn; a report with problems hides all lines.
        mode: the safety planner's Mode as a number (1). A value that names no Mode shows the
            FAULT colour; unconnected, NOMINAL.
        state: [q; v] of ``plant`` (num_positions + num_velocities); only q is used. With a
            non-finite q or unconnected, the arm overlay is hidden.
        point_cloud: (only with ``with_point_cloud``) (K, 3) float array (abstract), the
            camera's points (CameraPerception's ``point_cloud``); unconnected, none is drawn;
            non-finite points are skipped.

    An unconnected ``perceived_spheres`` or ``report`` hides its overlay. Nothing here raises
    on bad input data.

    Args:
        meshcat: the Meshcat instance to draw in.
        plant: the finalized MultibodyPlant whose state arrives on ``state``.
        robot_spheres: the spheres on the arm's bodies (their body names are looked up in the
            model instance ``robot_spheres.model_name`` when the plant has it, else by name).
        num_perceived_spheres: how many obstacle-sphere slots to create (>= 0).
        num_critical_slots: how many critical-point lines to create (>= 0); the number of links
            times the number of obstacles covers every (link, obstacle) row.
        threshold: the danger threshold DI_t (> 0) for the line colours.
        publish_period: the drawing period [s] (> 0).
        prefix: the Meshcat path all overlays live in (relative to ``/drake`` unless it starts
            with "/").
        with_point_cloud: declare the ``point_cloud`` input and draw the clouds.
        max_cloud_points: points kept of each cloud (>= 1).
        cloud_period: at most one new cloud per this much simulated time [s] (>= 0).
        max_cloud_objects: cloud objects before the slots are reused (>= 1).

    Raises:
        ValueError: on a non-finalized plant, unknown bodies or invalid counts/parameters.
    """

    def __init__(self, meshcat, plant, robot_spheres: RobotSpheres, num_perceived_spheres: int,
                 num_critical_slots: int, threshold: float, publish_period: float = 1 / 30,
                 prefix: str = "safety", with_point_cloud: bool = False,
                 max_cloud_points: int = 250, cloud_period: float = 0.1,
                 max_cloud_objects: int = 1200):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("SafetyVisualizer needs a finalized MultibodyPlant")
        if int(num_perceived_spheres) != num_perceived_spheres or num_perceived_spheres < 0:
            raise ValueError(f"num_perceived_spheres must be an integer >= 0, "
                             f"got {num_perceived_spheres!r}")
        if int(num_critical_slots) != num_critical_slots or num_critical_slots < 0:
            raise ValueError(f"num_critical_slots must be an integer >= 0, "
                             f"got {num_critical_slots!r}")
        if not (math.isfinite(threshold) and threshold > 0):
            raise ValueError(f"threshold must be finite and > 0, got {threshold!r}")
        if not (math.isfinite(publish_period) and publish_period > 0):
            raise ValueError(f"publish_period must be finite and > 0, got {publish_period!r}")
        prefix = str(prefix).rstrip("/")
        if not prefix:
            raise ValueError("prefix must be a non-empty Meshcat path")
        for name, value in (("max_cloud_points", max_cloud_points),
                            ("max_cloud_objects", max_cloud_objects)):
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not (math.isfinite(cloud_period) and cloud_period >= 0):
            raise ValueError(f"cloud_period must be finite and >= 0, got {cloud_period!r}")

        self._meshcat = meshcat
        self._plant = plant
        self._spheres = robot_spheres
        self._num_perceived = int(num_perceived_spheres)
        self._num_critical = int(num_critical_slots)
        self._threshold = float(threshold)
        self._prefix = prefix
        self._nq = plant.num_positions()
        self._max_cloud_points = int(max_cloud_points)
        self._cloud_period = float(cloud_period)
        self._max_cloud_objects = int(max_cloud_objects)
        # The cloud pool: objects drawn so far, the shown one, the last cloud and its time.
        # (Drawing state, like the Meshcat scene itself: not part of the simulation state.)
        self._clouds_drawn = 0
        self._shown_cloud = None
        self._last_cloud = None
        self._last_cloud_time = -math.inf

        self._bodies = SphereBodies(plant, robot_spheres)
        self._plant_context = plant.CreateDefaultContext()

        self.perceived_spheres_input = self.DeclareAbstractInputPort(
            "perceived_spheres", AbstractValue.Make(SphereSet.empty()))
        self.report_input = self.DeclareAbstractInputPort(
            "report", AbstractValue.Make(DangerReport.empty(plant.num_velocities())))
        self.mode_input = self.DeclareVectorInputPort("mode", 1)
        self.state_input = self.DeclareVectorInputPort(
            "state", plant.num_positions() + plant.num_velocities())
        self.point_cloud_input = (self.DeclareAbstractInputPort(
            "point_cloud", AbstractValue.Make(np.zeros((0, 3)))) if with_point_cloud else None)

        self.DeclarePeriodicPublishEvent(float(publish_period), 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)
        self.DeclareForcedPublishEvent(self._publish)

        self._create_objects()

    # ---------------------------------------------------------------------------------- paths

    @property
    def prefix(self) -> str:
        """The Meshcat path holding every overlay (relative to ``/drake`` unless absolute)."""
        return self._prefix

    def perceived_sphere_path(self, i: int) -> str:
        """Path of obstacle-sphere slot i (posed, shown or hidden)."""
        return f"{self._prefix}/perceived/{i}"

    def critical_path(self, k: int, colour: int | None = None) -> str:
        """Path of critical-point slot k, or of its cylinder of colour index ``colour``."""
        path = f"{self._prefix}/critical/{k}"
        return path if colour is None else f"{path}/{DI_COLOUR_NAMES[colour]}"

    def arm_mode_path(self, mode: Mode) -> str:
        """Path of the robot-sphere overlay group shown in ``mode``."""
        return f"{self._prefix}/arm/{Mode(mode).name.lower()}"

    def arm_link_path(self, mode: Mode, body_name: str) -> str:
        """Path of one link's overlay node (posed at X_WB) in the group of ``mode``."""
        return f"{self.arm_mode_path(mode)}/{body_name}"

    @property
    def point_cloud_root(self) -> str:
        """The folder of every point-cloud object (toggle it to show or hide the clouds)."""
        return f"{self._prefix}/point_cloud"

    def point_cloud_path(self, k: int) -> str:
        """Path of point-cloud object k (the k-th cloud drawn, modulo max_cloud_objects)."""
        return f"{self.point_cloud_root}/{k % self._max_cloud_objects}"

    @property
    def clouds_drawn(self) -> int:
        """How many point clouds have been drawn (objects created) so far."""
        return self._clouds_drawn

    # ------------------------------------------------------------------------------- objects

    def _create_objects(self) -> None:
        """Creates every overlay object (hidden until the first publish)."""
        mc = self._meshcat
        unit_sphere = Sphere(1.0)
        for i in range(self._num_perceived):
            path = self.perceived_sphere_path(i)
            mc.SetObject(f"{path}/sphere", unit_sphere, PERCEIVED_COLOUR)
            mc.SetProperty(path, "visible", False)
        unit_line = Cylinder(LINE_RADIUS_M, 1.0)
        for k in range(self._num_critical):
            for c, rgba in enumerate(DI_COLOURS):
                mc.SetObject(self.critical_path(k, c), unit_line, rgba)
            mc.SetProperty(self.critical_path(k), "visible", False)
        rs = self._spheres
        for mode in Mode:
            for b, name in enumerate(rs.body_names):
                link_path = self.arm_link_path(mode, name)
                for j, s in enumerate(np.flatnonzero(rs.link_of_sphere == b)):
                    mc.SetObject(f"{link_path}/{j}", Sphere(float(rs.radii[s])),
                                 MODE_COLOURS[mode])
                    mc.SetTransform(f"{link_path}/{j}", RigidTransform(rs.p_BS[s]))
            mc.SetProperty(self.arm_mode_path(mode), "visible", False)

    # ------------------------------------------------------------------------------- publish

    def _publish(self, context) -> EventStatus:
        if not self._meshcat.HasPath(self._prefix):  # someone deleted the overlays
            self._create_objects()
            self._shown_cloud = None
        t = context.get_time()
        self._draw_perceived(context, t)
        self._draw_critical(context, t)
        self._draw_arm(context, t)
        self._draw_cloud(context, t)
        return EventStatus.Succeeded()

    def _draw_cloud(self, context, t: float) -> None:
        """A new cloud becomes a new object shown from t; the previous one is hidden at t."""
        if self.point_cloud_input is None or not self.point_cloud_input.HasValue(context):
            return
        points = self.point_cloud_input.Eval(context)
        if points is self._last_cloud or t < self._last_cloud_time + self._cloud_period - 1e-9:
            return
        if self._last_cloud is not None and np.array_equal(points, self._last_cloud):
            return
        self._last_cloud = points
        self._last_cloud_time = t
        if not (isinstance(points, np.ndarray) and points.ndim == 2 and points.shape[1] == 3):
            return  # not a cloud: nothing drawn (bad input never raises here)
        mc = self._meshcat
        p = np.asarray(points, float)
        p = p[np.isfinite(p).all(axis=1)]
        if p.shape[0] > self._max_cloud_points:
            p = p[np.linspace(0, p.shape[0] - 1, self._max_cloud_points).astype(np.int64)]
        path = self.point_cloud_path(self._clouds_drawn)
        cloud = PointCloud(p.shape[0])
        cloud.mutable_xyzs()[:] = p.T
        mc.SetObject(path, cloud, CLOUD_POINT_SIZE_M, CLOUD_COLOUR)
        mc.SetProperty(path, "visible", False, 0.0)  # hidden in playback before its time
        mc.SetProperty(path, "visible", True, t)
        if self._shown_cloud is not None and self._shown_cloud != path:
            mc.SetProperty(self._shown_cloud, "visible", False, t)
        self._shown_cloud = path
        self._clouds_drawn += 1

    def _draw_perceived(self, context, t: float) -> None:
        mc = self._meshcat
        n, p_WC, radii = 0, None, None
        if self.perceived_spheres_input.HasValue(context):
            spheres = self.perceived_spheres_input.Eval(context)
            if isinstance(spheres, SphereSet) and not spheres.problems():
                n = min(len(spheres), self._num_perceived)
                p_WC, radii = spheres.p_WC, spheres.radii
        for i in range(self._num_perceived):
            path = self.perceived_sphere_path(i)
            if i < n:
                r = max(float(radii[i]), MIN_DRAWN_RADIUS_M)
                mc.SetTransform(path, RigidTransform(p_WC[i]), t)
                mc.SetProperty(f"{path}/sphere", "scale", [r, r, r], t)
                mc.SetProperty(path, "visible", True, t)
            else:
                mc.SetProperty(path, "visible", False, t)

    def _draw_critical(self, context, t: float) -> None:
        mc = self._meshcat
        m, p_r, p_h, di = 0, None, None, None
        if self.report_input.HasValue(context):
            report = self.report_input.Eval(context)
            if isinstance(report, DangerReport) and report.valid:
                m = min(len(report), self._num_critical)
                p_r, p_h, di = report.p_robot, report.p_obstacle, report.di
        for k in range(self._num_critical):
            path = self.critical_path(k)
            if k < m and np.isfinite(p_r[k]).all() and np.isfinite(p_h[k]).all():
                X_WL, length = _segment_pose(np.asarray(p_r[k], float),
                                             np.asarray(p_h[k], float))
                colour = di_colour_index(di[k], self._threshold)
                mc.SetTransform(path, X_WL, t)
                for c in range(len(DI_COLOURS)):
                    mc.SetProperty(self.critical_path(k, c), "visible", c == colour, t)
                mc.SetProperty(self.critical_path(k, colour), "scale",
                               [1.0, 1.0, max(length, MIN_LINE_LENGTH_M)], t)
                mc.SetProperty(path, "visible", True, t)
            else:
                mc.SetProperty(path, "visible", False, t)

    def _draw_arm(self, context, t: float) -> None:
        mc = self._meshcat
        shown = None
        if self.state_input.HasValue(context):
            q = self.state_input.Eval(context)[: self._nq]
            if np.isfinite(q).all():
                shown = Mode.NOMINAL
                if self.mode_input.HasValue(context):
                    shown = _mode_from_value(float(self.mode_input.Eval(context)[0]))
                self._plant.SetPositions(self._plant_context, q)
                for body in self._bodies:
                    X_WB = self._plant.EvalBodyPoseInWorld(self._plant_context, body)
                    mc.SetTransform(self.arm_link_path(shown, body.name()), X_WB, t)
        for mode in Mode:
            mc.SetProperty(self.arm_mode_path(mode), "visible", mode == shown, t)
