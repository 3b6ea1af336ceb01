"""The simulated depth cameras: Drake ``RgbdSensor``s on a headless VTK renderer.

``AddDepthCameras(builder, scene_graph, cameras)`` adds the VTK renderer (once per SceneGraph,
named ``RENDERER_NAME``) and one ``RgbdSensor`` per ``DepthCameraConfig``, fixed in the world
at ``X_WC = camera_model.camera_pose(position, look_at)`` (Drake's camera frame: +Cz along the
optical axis, +Cx right, +Cy down; the sensor body B is C, X_BC = I). Its image is
``width x height`` with the vertical field of view ``fov_y_deg`` (square pixels,
``CameraIntrinsics.FromFov``) and reports depth in ``[min_depth_m, max_depth_m]`` (0 nearer,
+inf farther or nothing hit).

The sensors render when their ``depth_image_32f`` port is evaluated: the camera's sensor
model (``DepthCameraSensor``, systems/depth_camera_sensor.py: the stereo noise and the faults)
evaluates it at its ticks at ``fps``, only for a frame that needs a render, so each camera
renders at most once per frame and the frame's capture time is the tick's time (an
``RgbdSensorDiscrete`` would add a zero-order hold whose sample a same-time consumer sees one
period late).

What a camera sees: every geometry with a perception role. MultibodyPlant gives the visual
geometry of the models (the arm, the pedestal, the table) illustration and perception roles;
``HumanBodies`` gives the people's segments a perception role when it is given the SceneGraph
(the diagram always gives it for ``perception.kind: camera``).

The background model ("captured without people", ``CaptureBackgrounds``): the scenario's world
is built again through ``world.AddWorld`` without people or obstacles, the arm at
``robot.initial_q``, and each camera renders it; ``pipeline.background_frames`` noisy copies
(``apply_stereo_noise``, frame indices ``BACKGROUND_FRAME_INDEX_BASE + k``, never a run's) are
the frames ``DepthPipeline.set_background`` takes. The arm's moving links are left out of the
background (their perception role removed in that world only): they move, so where they stood
at capture would otherwise hide a person later standing behind that spot; the self-filter
removes the arm's points at the measured state instead. Anchored bodies (the arm's base, the
pedestal, the table) stay in the background.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import (
    ClippingRange,
    DepthRange,
    DepthRenderCamera,
    GeometryInstance,
    MakeRenderEngineVtk,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import RgbdSensor

from drake_safety.perception.camera_model import (
    CameraIntrinsics,
    apply_stereo_noise,
    camera_pose,
)
from drake_safety.perception.config import DepthCameraConfig, ValidateCameras
from drake_safety.scenario import Scenario

#: The name of the VTK render engine the cameras use.
RENDERER_NAME = "depth_vtk"

#: Facets around the axis of the low-poly render meshes of curved shapes (LowPolyShape).
PERCEPTION_SEGMENTS = 16

#: The people's poses are sampled this long before each frame (AddSampledPoses) [s].
POSE_SAMPLE_LEAD_S = 1e-4

#: Noise frame indices of the background frames: ``BACKGROUND_FRAME_INDEX_BASE + k`` (a run's
#: frame k at 30 Hz would need a year to reach them), so they never repeat a run's noise.
BACKGROUND_FRAME_INDEX_BASE = 1_000_000_000


def CameraIntrinsicsOf(camera: DepthCameraConfig) -> CameraIntrinsics:
    """The pinhole intrinsics of ``camera`` (square pixels, centred principal point)."""
    return CameraIntrinsics.FromFov(camera.width, camera.height, camera.fov_y_deg)


def CameraPoseOf(camera: DepthCameraConfig) -> RigidTransform:
    """X_WC of ``camera`` (``camera_model.camera_pose``)."""
    return camera_pose(camera.position, camera.look_at)


def _check_camera(camera: DepthCameraConfig) -> None:
    camera.Validate(f"camera {camera.name!r}", "camera")  # perception/config.py's rules


def MakeDepthRenderCamera(camera: DepthCameraConfig,
                          renderer_name: str = RENDERER_NAME) -> DepthRenderCamera:
    """The ``DepthRenderCamera`` of ``camera`` (X_BC = I: the sensor body is the camera).

    The clipping range encloses the depth range (near at half the minimum depth, far 10 %
    beyond the maximum), as Drake requires.
    """
    _check_camera(camera)
    core = RenderCameraCore(renderer_name, CameraIntrinsicsOf(camera).to_camera_info(),
                            ClippingRange(0.5 * camera.min_depth_m, 1.1 * camera.max_depth_m),
                            RigidTransform())
    return DepthRenderCamera(core, DepthRange(camera.min_depth_m, camera.max_depth_m))


def _lathe_obj(profile, segments: int, name: str, scale=(1.0, 1.0, 1.0)) -> str:
    """OBJ text of the surface of revolution about z of ``profile`` ((rho, z) points from the
    bottom to the top; rho = 0 at a pole), ``segments`` vertices per ring, scaled per axis,
    faces wound counter-clockwise seen from outside, one (flat) normal per face."""
    theta = 2.0 * np.pi * np.arange(segments) / segments
    vertices, rings = [], []
    for rho, z in profile:
        if rho == 0.0:
            rings.append([len(vertices)])
            vertices.append((0.0, 0.0, z))
        else:
            rings.append(list(range(len(vertices), len(vertices) + segments)))
            vertices.extend((rho * np.cos(a), rho * np.sin(a), z) for a in theta)
    faces = []
    for lower, upper in zip(rings[:-1], rings[1:], strict=True):
        for k in range(segments):
            k1 = (k + 1) % segments
            if len(lower) == 1:
                faces.append((lower[0], upper[k1], upper[k]))
            elif len(upper) == 1:
                faces.append((lower[k], lower[k1], upper[0]))
            else:
                faces.append((lower[k], lower[k1], upper[k1]))
                faces.append((lower[k], upper[k1], upper[k]))
    v = np.asarray(vertices) * np.asarray(scale, float)
    f = np.asarray(faces)
    normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    lines = [f"# {name}"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in normals]
    lines += [f"f {a + 1}//{n + 1} {b + 1}//{n + 1} {c + 1}//{n + 1}"
              for n, (a, b, c) in enumerate(f)]
    return "\n".join(lines) + "\n"


def _arc(radius: float, rings: int, z_offset: float, start: float, stop: float):
    """Profile points of a circular arc (angles from the equator [rad]) whose chords lie
    outside the circle (vertices at radius / cos(half the step))."""
    phi = np.linspace(start, stop, rings + 1)
    r = radius / np.cos(0.5 * (stop - start) / rings)
    return [(0.0 if abs(abs(f) - np.pi / 2) < 1e-12 else r * np.cos(f), r * np.sin(f) + z_offset)
            for f in phi]


def LowPolyShape(shape, segments: int = PERCEPTION_SEGMENTS):
    """A ``Mesh`` that encloses ``shape`` (Sphere, Capsule, Cylinder, Ellipsoid) with
    ``segments`` facets around its axis (and segments / 2 from pole to pole), or None for
    any other shape. Every facet lies outside the exact surface (vertices pushed out by
    1 / cos of half the facet angle), so a rendered body is never smaller than its shape: at
    16 segments at most 4 % larger."""
    from pydrake.common import MemoryFile
    from pydrake.geometry import Capsule, Cylinder, Ellipsoid, InMemoryMesh, Mesh, Sphere

    if segments < 6 or segments % 2:
        raise ValueError(f"segments must be an even number >= 6, got {segments}")
    grow = 1.0 / np.cos(np.pi / segments)  # the polygon around the axis encloses the circle
    half = segments // 2
    scale = np.ones(3)
    if isinstance(shape, Sphere | Ellipsoid):
        if isinstance(shape, Sphere):
            profile = _arc(shape.radius(), half, 0.0, -np.pi / 2, np.pi / 2)
        else:
            profile = _arc(1.0, half, 0.0, -np.pi / 2, np.pi / 2)
            scale = np.array([shape.a(), shape.b(), shape.c()])
    elif isinstance(shape, Capsule):
        r, h = shape.radius(), 0.5 * shape.length()
        profile = (_arc(r, half // 2 or 1, -h, -np.pi / 2, 0.0)
                   + _arc(r, half // 2 or 1, h, 0.0, np.pi / 2))
    elif isinstance(shape, Cylinder):
        r, h = shape.radius(), 0.5 * shape.length()
        profile = [(0.0, -h), (r, -h), (r, h), (0.0, h)]
    else:
        return None
    profile = [(rho * grow, z) for rho, z in profile]
    obj = _lathe_obj(profile, segments, type(shape).__name__, scale)
    return Mesh(InMemoryMesh(mesh_file=MemoryFile(obj, ".obj", type(shape).__name__)), 1.0)


def SimplifyPerceptionGeometry(scene_graph: SceneGraph,
                               segments: int = PERCEPTION_SEGMENTS) -> int:
    """Replaces, for the renderers only, every curved geometry with a perception role (spheres,
    capsules, cylinders, ellipsoids) by ``LowPolyShape``: a new geometry on the same frame, at
    the same pose, with the same perception properties (render label, colour) and no other
    role, while the original keeps its other roles (Meshcat, contact) and loses only its
    perception role. Returns how many were replaced.

    Why: VTK tessellates a sphere or capsule finely, and on the headless (software) renderer
    each costs about 1 ms per frame, a box 0.1 ms: the 16 segments of a person and the arm's 13
    links cost ~30 ms per frame; low-poly meshes cost a few ms for all.
    """
    inspector = scene_graph.model_inspector()
    sources = {inspector.GetName(s): s for s in inspector.GetAllSourceIds()}
    replaced = 0
    for geometry_id in inspector.GetAllGeometryIds(Role.kPerception):
        mesh = LowPolyShape(inspector.GetShape(geometry_id), segments)
        if mesh is None:
            continue
        source_id = sources[inspector.GetOwningSourceName(geometry_id)]
        frame_id = inspector.GetFrameId(geometry_id)
        properties = inspector.GetPerceptionProperties(geometry_id)
        instance = GeometryInstance(inspector.GetPoseInFrame(geometry_id), mesh,
                                    f"{inspector.GetName(geometry_id)}/render")
        if frame_id == scene_graph.world_frame_id():
            new_id = scene_graph.RegisterAnchoredGeometry(source_id, instance)
        else:
            new_id = scene_graph.RegisterGeometry(source_id, frame_id, instance)
        scene_graph.AssignRole(source_id, new_id, PerceptionProperties(properties))
        scene_graph.RemoveRole(source_id, geometry_id, Role.kPerception)
        replaced += 1
    return replaced


def AddDepthRenderer(scene_graph: SceneGraph, name: str = RENDERER_NAME) -> str:
    """Adds the headless VTK renderer ``name`` to ``scene_graph`` unless it has it."""
    if not scene_graph.HasRenderer(name):
        scene_graph.AddRenderer(name, MakeRenderEngineVtk(RenderEngineVtkParams()))
    return name


def AddDepthCameras(builder: DiagramBuilder, scene_graph: SceneGraph,
                    cameras: list[DepthCameraConfig]) -> list[RgbdSensor]:
    """One world-fixed ``RgbdSensor`` per camera, connected to ``scene_graph``'s query port.

    Each sensor is named ``camera_<name>``; its ``depth_image_32f`` output is the camera's
    depth image. Returns the sensors in ``cameras`` order.

    Raises:
        ValueError: two cameras with one name, or a camera with an impossible range or rate.
    """
    ValidateCameras(cameras, "AddDepthCameras", "cameras")  # unique names, each camera's rules
    renderer = AddDepthRenderer(scene_graph)
    SimplifyPerceptionGeometry(scene_graph)
    sensors = []
    for camera in cameras:
        sensor = RgbdSensor(scene_graph.world_frame_id(), CameraPoseOf(camera),
                            MakeDepthRenderCamera(camera, renderer))
        sensor.set_name(f"camera_{camera.name}")
        builder.AddSystem(sensor)
        builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
        sensors.append(sensor)
    return sensors


def AddSampledPoses(builder: DiagramBuilder, humans, fps: float):
    """The people's ``geometry_pose`` through a zero-order hold sampled at the camera rate,
    ``POSE_SAMPLE_LEAD_S`` before each frame; returns the hold's output (connect it to the
    SceneGraph's pose port of ``humans.source_id()``).

    SceneGraph evaluates every source's poses on every plant step (the plant's contact
    queries), and the people's poses cost a Python call each time (~0.5 ms at 1 kHz). A camera
    needs them only at its frames: the hold makes that one call per frame, and SceneGraph reads
    the held value in C++. Sampled just before the frame (not at its time: a hold updated at
    the frame's tick would be read by the camera's same-time update before it changes, one
    frame late), the people in a frame are ``POSE_SAMPLE_LEAD_S`` old (0.2 mm at 2 m/s). The
    hold starts with the poses at t = 0.
    """
    from pydrake.common.value import AbstractValue
    from pydrake.systems.primitives import ZeroOrderHold

    period = 1.0 / float(fps)
    initial = humans.geometry_pose_output.Eval(humans.CreateDefaultContext())
    hold = ZeroOrderHold(period, AbstractValue.Make(initial), period - POSE_SAMPLE_LEAD_S)
    hold.set_name("human_poses_at_frames")
    builder.AddSystem(hold)
    builder.Connect(humans.geometry_pose_output, hold.get_input_port())
    return hold.get_output_port()


def DepthFrame(sensor: RgbdSensor, sensor_context) -> np.ndarray:
    """The sensor's depth image in ``sensor_context`` as a float32 (H, W) array (a copy)."""
    image = sensor.depth_image_32F_output_port().Eval(sensor_context)
    return np.array(image.data, dtype=np.float32)[:, :, 0]


def _hide_moving_arm_links(plant, scene_graph) -> None:
    """Removes the perception role of every geometry on a body that is not anchored (the
    arm's moving links) in this world, so the background shows only the static scene."""
    inspector = scene_graph.model_inspector()
    for i in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(i))
        if plant.IsAnchored(body):
            continue
        frame_id = plant.GetBodyFrameIdIfExists(body.index())
        if frame_id is None:
            continue
        for geometry_id in inspector.GetGeometries(frame_id, Role.kPerception):
            scene_graph.RemoveRole(plant.get_source_id(), geometry_id, Role.kPerception)


def RenderStaticScene(scenario: Scenario,
                      cameras: list[DepthCameraConfig] | None = None) -> list[np.ndarray]:
    """Noise-free depth images (float32 (H, W), 0 / +inf outside the range) of the scenario's
    world without people, obstacles or the arm's moving links, one per camera (default: the
    scenario's ``perception.cameras``)."""
    from drake_safety.world import AddWorld

    cameras = list(scenario.perception.cameras if cameras is None else cameras)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    AddWorld(plant, scenario.robot.model_url, scenario.directives, scenario.robot.model_name)
    plant.Finalize()
    _hide_moving_arm_links(plant, scene_graph)
    sensors = AddDepthCameras(builder, scene_graph, cameras)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return [DepthFrame(s, s.GetMyContextFromRoot(context)) for s in sensors]


def CaptureBackgrounds(scenario: Scenario) -> dict[str, list[np.ndarray]]:
    """The background frames of every camera of ``scenario``: name -> the
    ``pipeline.background_frames`` noisy depth frames of the static scene (module docstring),
    for ``DepthPipeline.set_background``."""
    cameras = list(scenario.perception.cameras)
    scenario.perception.pipeline.Validate("CaptureBackgrounds", "perception.pipeline")
    n = int(scenario.perception.pipeline.background_frames)
    clean = RenderStaticScene(scenario, cameras)
    frames = {}
    for camera, depth in zip(cameras, clean, strict=True):
        intrinsics = CameraIntrinsicsOf(camera)
        frames[camera.name] = [
            apply_stereo_noise(depth, intrinsics, camera.noise, BACKGROUND_FRAME_INDEX_BASE + k,
                               camera.min_depth_m, camera.max_depth_m) for k in range(n)]
    return frames

