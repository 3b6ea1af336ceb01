"""The depth cameras (VTK), their sensor model (DepthCameraSensor: noise and faults) and
CameraPerception (depth images -> tracked spheres).

The CameraPerception tests feed it analytic depth images: a test LeafSystem ray-casts a moving
sphere (the "person"), the planar arm's spheres at its measured state and a wall, so every
expected value (where the person is, what the camera sees, when a frame is delivered) is known
independently of the renderer and the pipeline. The synthetic render goes through the
sensor model (the station side) into the perception (the controller side), as the VTK
render does in the diagram; the sensor model and the perception are also tested alone.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.geometry import Capsule, Cylinder, Ellipsoid, Sphere
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.systems.sensors import ImageDepth32F

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.core.danger import TABLE1
from drake_safety.danger_evaluation import DangerEvaluation
from drake_safety.perception.camera_model import CameraIntrinsics, apply_stereo_noise, camera_pose
from drake_safety.perception.depth_camera import (
    BACKGROUND_FRAME_INDEX_BASE,
    AddDepthCameras,
    CaptureBackgrounds,
    DepthFrame,
    LowPolyShape,
    RenderStaticScene,
)
from drake_safety.scenario import (
    CameraPipelineConfig,
    DepthCameraConfig,
    LoadScenario,
    PerceptionConfig,
    StereoNoiseConfig,
    TrackerConfig,
)
from drake_safety.systems.camera_perception import (
    FRAME_COUNT_KEYS,
    ArmReachZone,
    CameraPerception,
    ReachZone,
)
from drake_safety.systems.depth_camera_sensor import (
    NO_FRAME_TIME,
    CameraFrame,
    CameraPortNames,
    DepthCameraSensor,
)
from drake_safety.systems.human_bodies import HUMAN_RENDER_LABEL_BASE, HumanBodies
from drake_safety.systems.sphere_perception import NO_SAMPLE_STAMP
from drake_safety.world import AddWorld

FPS = 30.0
LATENCY = 0.09
PERSON_RADIUS = 0.25
#: The synthetic camera looks along +x from behind the planar arm's base; a wall at x = 4 m.
CAMERA = DepthCameraConfig(
    name="synthetic", position=[-1.0, 0.0, 0.5], look_at=[2.0, 0.0, 0.5], width=128,
    height=96, fov_y_deg=60.0, min_depth_m=0.2, max_depth_m=6.0, fps=FPS,
    noise=StereoNoiseConfig(baseline_m=0.05, sigma_disparity_px=0.02, hole_fraction=0.01,
                            seed=3))
WALL_X = 4.0
HOME = np.array([2.0, 0.0, 0.6])  # the person's place, in view and in the arm's reach zone


def _config(**faults) -> PerceptionConfig:
    return PerceptionConfig(
        kind="camera", cameras=[CAMERA], stale_timeout_s=0.15,
        pipeline=CameraPipelineConfig(latency_s=LATENCY, min_cluster_points=20),
        tracker=TrackerConfig(track_timeout_s=0.3), **faults)


def _ray_cast(camera, spheres, wall_x=WALL_X) -> np.ndarray:
    """Depth z (along Cz) of the nearest of ``spheres`` [(centre, radius)] and the wall x =
    wall_x for every pixel; +inf where nothing is hit."""
    k = CameraIntrinsics.FromFov(camera.width, camera.height, camera.fov_y_deg)
    X_WC = camera_pose(camera.position, camera.look_at)
    R, p = X_WC.rotation().matrix(), X_WC.translation()
    cols, rows = np.meshgrid(np.arange(k.width), np.arange(k.height))
    d_C = np.stack([(cols - k.cx) / k.fx, (rows - k.cy) / k.fy, np.ones(cols.shape)], -1)
    w = d_C @ R.T  # the ray with z_C = 1: the hit's parameter is its depth
    with np.errstate(divide="ignore"):
        z = np.where(w[..., 0] > 0, (wall_x - p[0]) / w[..., 0], np.inf)
    for c, r in spheres:
        m = p - np.asarray(c, float)
        a = np.einsum("ijk,ijk->ij", w, w)
        b = 2.0 * (w @ m)
        disc = b * b - 4.0 * a * (m @ m - r * r)
        hit = disc >= 0
        lam = np.where(hit, (-b - np.sqrt(np.where(hit, disc, 0.0))) / (2.0 * a), np.inf)
        z = np.where((lam > 0) & (lam < z), lam, z)
    return z.astype(np.float32)


class SyntheticDepthCamera(LeafSystem):
    """An ImageDepth32F of the wall, the robot spheres and the person at ``path(t)`` (a centre:
    a sphere of PERSON_RADIUS; a list of (centre, radius); None: nobody)."""

    def __init__(self, camera, path, robot_centres, robot_radii):
        super().__init__()
        self._camera, self._path = camera, path
        self._robot = list(zip(robot_centres, robot_radii, strict=True))
        self.DeclareAbstractOutputPort(
            "depth", lambda: AbstractValue.Make(ImageDepth32F(camera.width, camera.height)),
            self._calc, prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context, output):
        people = self._path(context.get_time())
        if people is None:
            people = []
        elif not isinstance(people, list):
            people = [(people, PERSON_RADIUS)]
        spheres = self._robot + people
        image = ImageDepth32F(self._camera.width, self._camera.height)
        image.mutable_data[:, :, 0] = _ray_cast(self._camera, spheres)
        output.set_value(image)


@pytest.fixture(scope="module")
def evaluation(arm):
    plant, spheres = arm
    return DangerEvaluation(plant, spheres, TABLE1, 100.0)


def _background():
    wall = _ray_cast(CAMERA, [])
    k = CameraIntrinsics.FromFov(CAMERA.width, CAMERA.height, CAMERA.fov_y_deg)
    return {CAMERA.name: [apply_stereo_noise(wall, k, CAMERA.noise,
                                             BACKGROUND_FRAME_INDEX_BASE + i,
                                             CAMERA.min_depth_m, CAMERA.max_depth_m)
                          for i in range(5)]}


def _add_camera(builder, config, render):
    """The sensor model of config's camera 0 reading ``render`` (an ImageDepth32F port) and
    connected to ``perception`` later: returns the sensor."""
    sensor = builder.AddSystem(DepthCameraSensor(config, 0))
    builder.Connect(render, sensor.rendered_depth_input)
    return sensor


def _connect(builder, sensor, perception):
    for output, name in zip((sensor.depth_image_output, sensor.frame_time_output,
                             sensor.warmup_frames_output), CameraPortNames(CAMERA.name),
                            strict=True):
        builder.Connect(output, perception.GetInputPort(name))


def _run(evaluation, config, path, until, zone="arm"):
    """Simulates the synthetic camera + its sensor model + CameraPerception (arm at q = 0) to
    ``until``; returns (system, its context, the simulator)."""
    builder = DiagramBuilder()
    q0 = np.zeros(evaluation.nq)
    if zone == "arm":
        zone = ArmReachZone(evaluation, -np.pi * np.ones(3), np.pi * np.ones(3), TABLE1.d_max)
    camera = builder.AddSystem(SyntheticDepthCamera(
        CAMERA, path, evaluation.robot_sphere_centres(q0), evaluation.spheres.radii))
    sensor = _add_camera(builder, config, camera.get_output_port())
    perception = builder.AddSystem(CameraPerception(config, evaluation, _background(), zone))
    state = builder.AddSystem(ConstantVectorSource(np.zeros(evaluation.nq + evaluation.nv)))
    _connect(builder, sensor, perception)
    builder.Connect(state.get_output_port(), perception.measured_state_input)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    if until > 0:
        simulator.AdvanceTo(until)
    return perception, perception.GetMyContextFromRoot(simulator.get_context()), simulator


def _still(t):
    return HOME


def _stamps(perception, simulator, times):
    """The delivered stamp at each of ``times`` (advancing the simulator)."""
    out = []
    for t in times:
        simulator.AdvanceTo(t)
        context = perception.GetMyContextFromRoot(simulator.get_context())
        out.append(perception.perceived_spheres_output.Eval(context).stamp)
    return np.array(out)


# ------------------------------------------------------------------------ the VTK cameras


def _render_fig7(t: float, q):
    """crs_fig7_camera's world, person and camera rendered at time t with the arm at q:
    depth, label image, the HumanBodies, the scenario, the plant and its context."""
    scenario = LoadScenario("diagrams/crs_fig7_camera.yaml")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    arm = AddWorld(plant, scenario.robot.model_url, scenario.directives,
                   scenario.robot.model_name)
    plant.Finalize()
    humans = builder.AddSystem(HumanBodies([], scene_graph, people=scenario.people))
    builder.Connect(humans.geometry_pose_output,
                    scene_graph.get_source_pose_port(humans.source_id()))
    (sensor,) = AddDepthCameras(builder, scene_graph, scenario.perception.cameras)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    context.SetTime(t)
    plant.SetPositions(plant.GetMyContextFromRoot(context), arm, q)
    sensor_context = sensor.GetMyContextFromRoot(context)
    label = np.array(sensor.label_image_output_port().Eval(sensor_context).data)[:, :, 0]
    return (DepthFrame(sensor, sensor_context), label, humans, scenario,
            plant.GetMyContextFromRoot(context), plant)


def _pixel(camera, p_W):
    """(row, col, z) of a world point, by the pinhole formula (f = (h / 2) / tan(fov_y / 2))."""
    X_CW = camera_pose(camera.position, camera.look_at).inverse()
    x, y, z = X_CW.multiply(np.asarray(p_W, float))
    f = 0.5 * camera.height / math.tan(math.radians(camera.fov_y_deg) / 2)
    return (int(round(f * y / z + camera.height / 2 - 0.5)),
            int(round(f * x / z + camera.width / 2 - 0.5)), z)


def test_the_camera_sees_the_person_and_the_arm_and_the_background_only_the_static_scene():
    # The arm at its goal, reaching over the table towards the person (in the camera's view).
    goal = [0.0, 1.2, 0.8, 0.0, 0.6, 0.0]
    depth, label, humans, scenario, plant_context, plant = _render_fig7(0.0, goal)
    camera = scenario.perception.cameras[0]
    assert depth.shape == (camera.height, camera.width)
    truth = humans.true_spheres_at(0.0)
    # The person's chest: its pixel shows the person, at the sphere's near side (a few cm).
    i = humans.sphere_labels.index("operator/chest_left")
    row, col, z = _pixel(camera, truth.p_WC[i])
    assert label[row, col] == HUMAN_RENDER_LABEL_BASE
    assert z - truth.radii[i] - 0.05 < depth[row, col] < z
    assert (label == HUMAN_RENDER_LABEL_BASE).sum() > 1500  # the person is well in view
    # The arm's forearm (link3 of the CRS): its label, at its depth, at its robot spheres'
    # centres (an independent model of the same link).
    robot = LoadRobotSpheres(scenario.robot.spheres_url)
    link3 = plant.GetBodyByName("link3")
    X_WB = plant.EvalBodyPoseInWorld(plant_context, link3)
    rows = np.flatnonzero(robot.link_of_sphere == robot.body_names.index("link3"))
    pixels = [(_pixel(camera, X_WB.multiply(robot.p_BS[s])), robot.radii[s]) for s in rows]
    pixels = [(p, r) for p, r in pixels if 0 <= p[0] < camera.height and 0 <= p[1] < camera.width]
    assert len(pixels) >= 2
    for (row_a, col_a, z_a), r in pixels:
        assert label[row_a, col_a] == int(link3.index())
        assert z_a - r - 0.02 < depth[row_a, col_a] < z_a
    # The background: no person, no moving link; the table and the base stay.
    (static,) = RenderStaticScene(scenario)
    assert not static[row, col] < z + 0.3  # behind the person: far (+inf or the floor)
    assert not static[row_a, col_a] < z_a + 0.3  # the arm's link3 is gone
    table = _pixel(camera, [1.0, 0.3, 0.73])  # the table top's far side, by the person
    assert depth[table[0], table[1]] == pytest.approx(table[2], abs=0.01)
    assert static[table[0], table[1]] == pytest.approx(depth[table[0], table[1]], abs=1e-4)
    assert label[table[0], table[1]] not in (HUMAN_RENDER_LABEL_BASE, int(link3.index()))


def test_background_frames_are_noisy_copies_of_the_static_scene():
    scenario = LoadScenario("diagrams/crs_fig7_camera.yaml")
    frames = CaptureBackgrounds(scenario)["front"]
    assert len(frames) == scenario.perception.pipeline.background_frames
    assert not np.array_equal(frames[0], frames[1])  # independent noise per frame
    (static,) = RenderStaticScene(scenario)
    both = (frames[0] > 0) & np.isfinite(static)
    assert both.mean() > 0.05  # the table and the pedestal (the world has no floor or walls)
    # The stereo noise is small next to the depth: within 5 sigma (sigma_z = z^2 s / (f b)).
    camera = scenario.perception.cameras[0]
    f = 0.5 * camera.height / math.tan(math.radians(camera.fov_y_deg) / 2)
    sigma = static[both] ** 2 * camera.noise.sigma_disparity_px / (f * camera.noise.baseline_m)
    assert (np.abs(frames[0][both] - static[both]) < 5 * sigma + 1e-6).mean() > 0.999


def _obj_vertices_and_faces(mesh):
    text = mesh.source().in_memory().mesh_file.contents().decode()
    v = np.array([list(map(float, line.split()[1:])) for line in text.splitlines()
                  if line.startswith("v ")])
    faces = np.array([[int(x.split("/")[0]) - 1 for x in line.split()[1:]]
                      for line in text.splitlines() if line.startswith("f ")])
    return v, faces


def _surface_samples(shape, n=400):
    rng = np.random.default_rng(1)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if isinstance(shape, Sphere):
        return shape.radius() * u
    if isinstance(shape, Ellipsoid):
        return u * [shape.a(), shape.b(), shape.c()]
    if isinstance(shape, Capsule):
        p = shape.radius() * u
        p[:, 2] += np.sign(u[:, 2]) * shape.length() / 2
        return p
    theta = rng.uniform(0, 2 * np.pi, n)  # a cylinder's side and rims
    z = rng.uniform(-shape.length() / 2, shape.length() / 2, n)
    z[: n // 4] = shape.length() / 2
    return np.column_stack([shape.radius() * np.cos(theta), shape.radius() * np.sin(theta), z])


@pytest.mark.parametrize("shape", [Sphere(0.1), Capsule(0.05, 0.3), Cylinder(0.04, 0.2),
                                   Ellipsoid(0.1, 0.2, 0.05)])
def test_low_poly_render_meshes_enclose_their_shapes(shape):
    v, faces = _obj_vertices_and_faces(LowPolyShape(shape))
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # Outward normals (the shapes are convex and centred): the centre is behind every face.
    assert (np.einsum("ij,ij->i", n, -a) < 0).all()
    p = _surface_samples(shape)
    assert (np.einsum("fk,pk->pf", n, p) - np.einsum("fk,fk->f", n, a) <= 1e-9).all()
    # ... and hardly larger: no vertex more than 4 % beyond the shape's extent.
    extent = np.abs(_surface_samples(shape, 4000)).max(axis=0)
    assert (np.abs(v).max(axis=0) <= 1.04 * extent + 1e-3).all()


def test_low_poly_leaves_boxes_alone_and_rejects_odd_segments():
    from pydrake.geometry import Box

    assert LowPolyShape(Box(1, 1, 1)) is None
    with pytest.raises(ValueError, match="even"):
        LowPolyShape(Sphere(1.0), segments=7)


# ------------------------------------------------------------------ CameraPerception itself


def test_reach_zone_of_the_planar_arm(evaluation):
    # Fully stretched (q = 0, any straight configuration): three 0.4 m links and the last
    # sphere's radius, from the base joint at the origin.
    zone = ArmReachZone(evaluation, -np.pi * np.ones(3), np.pi * np.ones(3), d_max=0.8)
    np.testing.assert_allclose(zone.centre, [0.0, 0.0, 0.0], atol=1e-12)
    assert zone.radius == pytest.approx(1.2 + 0.065 + 0.8, abs=1e-9)
    from drake_safety.core.spheres import SphereSet

    inside = SphereSet([[2.3, 0.0, 0.0]], [0.3], [[0.0, 0.0, 0.0]], [0])
    outside = SphereSet([[2.3, 0.0, 0.0]], [0.2], [[0.0, 0.0, 0.0]], [0])
    assert zone.touches(inside) and not zone.touches(outside)
    with pytest.raises(ValueError):
        ReachZone((0.0, 0.0), 1.0)


def test_output_is_fresh_at_start_and_a_frame_arrives_latency_after_capture(evaluation):
    perception, context, simulator = _run(evaluation, _config(), _still, 0.0)
    # Warm-up: frames captured before t = 0 (ceil(0.09 * 30) + 1 = 4 of them) of the still
    # scene; at t = 0 the newest at least 0.09 s old is the one of t = -3/30.
    assert perception.warmup_frames == 4
    first = perception.perceived_spheres_output.Eval(context)
    assert first.stamp == pytest.approx(-3 / FPS)
    times = np.arange(1, 30) * 0.01 + 0.0005
    stamps = _stamps(perception, simulator, times)
    expected = np.floor((times - LATENCY) * FPS + 1e-9) / FPS
    np.testing.assert_allclose(stamps, expected, atol=1e-9)


def test_the_person_is_enveloped_and_the_arm_filtered_out(evaluation):
    perception, context, _ = _run(evaluation, _config(), _still, 0.5)
    spheres = perception.perceived_spheres_output.Eval(context)
    assert not spheres.problems()
    assert len(np.unique(spheres.obstacle_ids)) == 1  # one track: the person, not the arm
    # Every point of the person the camera can see is inside a perceived sphere.
    p_C = np.asarray(CAMERA.position)
    u = np.random.default_rng(0).normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    surface = HOME + PERSON_RADIUS * u
    facing = np.einsum("ij,ij->i", u, p_C - surface) > 0  # the visible hemisphere
    gap = (np.linalg.norm(surface[facing, None] - spheres.p_WC[None], axis=2)
           - spheres.radii[None]).min(axis=1)
    assert (gap <= 0.0).all()
    # Nothing perceived near the arm (links along +x at z = 0, spheres r = 0.065).
    robot = evaluation.robot_sphere_centres(np.zeros(3))
    clearance = (np.linalg.norm(spheres.p_WC[:, None] - robot[None], axis=2)
                 - spheres.radii[:, None] - 0.065)
    assert clearance.min() > 0.0
    # A still person: the Kalman velocity is near zero.
    assert np.abs(spheres.v_WC).max() < 0.2
    cloud = perception.point_cloud_output.Eval(context)
    assert cloud.ndim == 2 and cloud.shape[1] == 3 and 50 < len(cloud) <= 500
    # The person's points, and some of the far wall's speckle (the stereo noise beyond the
    # foreground tolerance's 3 sigma: scattered single points, too few to make a cluster).
    assert (np.linalg.norm(cloud - HOME, axis=1) < PERSON_RADIUS + 0.05).mean() > 0.8
    counts = perception.frame_counts(context)
    assert set(counts) == set(FRAME_COUNT_KEYS)
    # 4 warm-up frames, then t = 0, 1/30 .. 14/30 (AdvanceTo(0.5) stops before the events at 0.5)
    assert counts["frames"] == counts["used"] == 4 + 15


def test_a_person_walking_gets_the_filter_velocity(evaluation):
    v = np.array([0.0, 0.5, 0.0])

    def walk(t):
        return HOME + v * max(t - 0.2, 0.0)

    perception, context, _ = _run(evaluation, _config(), walk, 1.8)
    log = perception.frame_log(context)
    assert {int(k) for r in log for k in r.spheres.obstacle_ids} == {0}  # one track
    # The track's Kalman velocity (one for all its spheres): its mean over the last second
    # is the walk's; a frame's estimate scatters with the voxel quantisation of the centroid.
    late = np.array([r.spheres.v_WC[0] for r in log if r.stamp > 0.8])
    np.testing.assert_allclose(late.mean(axis=0), v, atol=0.05)
    assert np.linalg.norm(late - v, axis=1).max() < 0.4


@pytest.mark.parametrize("fault, status", [
    ({"dropouts": [[0.3, 0.5]]}, "dropped"),
    ({"frozen": [[0.3, 0.5]]}, "frozen"),
    ({"invalid": [[0.3, 0.5]]}, "invalid"),
    ({"zero_frames": [[0.3, 0.5]]}, "empty"),
])
def test_a_faulty_frame_delivers_nothing_new(evaluation, fault, status):
    perception, context, simulator = _run(evaluation, _config(**fault), _still, 0.0)
    times = np.arange(0.2, 0.8, 1 / FPS) + 0.002
    stamps = _stamps(perception, simulator, times)
    context = perception.GetMyContextFromRoot(simulator.get_context())
    log = perception.frame_log(context)
    in_window = [r for r in log if 0.3 - 1e-9 <= r.stamp < 0.5 - 1e-9]
    assert len(in_window) == 6 and all(r.status == status and not r.used for r in in_window)
    assert all(r.status == "ok" and r.used for r in log if r not in in_window)
    counts = perception.frame_counts(context)
    assert counts[status] == 6 and counts["used"] == counts["frames"] - 6
    # While the window's frames would be delivered, the output keeps the last good one
    # (stale), with no NaN; then fresh frames return.
    last_good = 8 / FPS  # the frame of t = 0.2667 s (the one of 0.3 s is in the window)
    during = (times >= 0.3 + LATENCY) & (times < 0.5 + LATENCY)
    np.testing.assert_allclose(stamps[during], last_good, atol=1e-9)
    assert stamps[-1] == pytest.approx(np.floor((times[-1] - LATENCY) * FPS) / FPS)
    spheres = perception.perceived_spheres_output.Eval(context)
    assert not spheres.problems() and len(spheres) > 0


def test_a_noise_free_camera_of_a_still_scene_reads_as_frozen(evaluation):
    # Frames of a camera without noise never change in a still scene: indistinguishable from a
    # hung driver, so they are "frozen" (stale: the safe reading).
    still_camera = dataclasses.replace(CAMERA, noise=StereoNoiseConfig(
        sigma_disparity_px=0.0, hole_fraction=0.0))
    config = dataclasses.replace(_config(), cameras=[still_camera])
    perception, context, _ = _run(evaluation, config, _still, 0.2)
    statuses = [r.status for r in perception.frame_log(context)]
    assert statuses[0] == "ok" and set(statuses[1:]) == {"frozen"}


def test_drop_probability_loses_about_that_share_of_frames(evaluation):
    perception, context, _ = _run(evaluation, _config(drop_probability=0.3, seed=5),
                                  _still, 3.0)
    counts = perception.frame_counts(context)
    share = counts["dropped"] / counts["frames"]
    assert 0.2 < share < 0.4  # 95 frames: 3 sigma of the binomial is 0.14
    # Reproducible: the same seed drops the same frames.
    again, context2, _ = _run(evaluation, _config(drop_probability=0.3, seed=5), _still, 3.0)
    assert [r.status for r in perception.frame_log(context)] == [
        r.status for r in again.frame_log(context2)]


def test_a_latency_spike_delays_the_frames_captured_in_it(evaluation):
    perception, _, simulator = _run(
        evaluation, _config(latency_spikes=[[0.3, 0.5, 0.1]]), _still, 0.0)
    times = np.arange(0.3, 0.8, 0.01) + 0.0005
    stamps = _stamps(perception, simulator, times)
    age = times - stamps
    # Each frame of the window arrives 0.1 s later than usual: the age grows by the spike.
    assert age.max() == pytest.approx(LATENCY + 0.1 + 1 / FPS, abs=0.011)
    assert age[-1] < LATENCY + 1 / FPS + 1e-9  # back to the normal latency


def _leave(to, start=0.3, duration=1.2, back=None, home=HOME):
    """The person walks from ``home`` to ``to`` (out of view) from ``start`` in ``duration``;
    from ``back`` (if given) back home."""
    to, home = np.asarray(to, float), np.asarray(home, float)

    def path(t):
        if back is not None and t >= back:
            s = min((t - back) / duration, 1.0)
            return to + s * (home - to)
        s = min(max((t - start) / duration, 0.0), 1.0)
        return home + s * (to - home)

    return path


def test_a_person_lost_near_the_arm_holds_the_output_until_seen_again(evaluation):
    # Out of view to the side (0.3, -1.6) at 1.9 m/s: 1.6 m from the base, inside the reach
    # zone (2.07 m); back from 2.2 s.
    path = _leave([0.3, -1.6, 0.6], back=2.2)
    perception, _, simulator = _run(evaluation, _config(), path, 0.0)
    times = np.arange(0.05, 3.6, 0.05)
    stamps = _stamps(perception, simulator, times)
    context = perception.GetMyContextFromRoot(simulator.get_context())
    log = perception.frame_log(context)
    held = [r.stamp for r in log if r.held]
    assert held, "the output must be held"
    # Held from the track's timeout (0.3 s unseen) until the person is back in view.
    unseen = [r.stamp for r in log if r.status == "ok" and r.num_detections == 0]
    assert held[0] == pytest.approx(unseen[0] + 0.3, abs=1.5 / FPS)
    assert held[-1] < 3.0 and log[-1].used
    age = times - stamps
    assert age.max() > 0.5  # stale: the safety planner stops the arm
    assert age[-1] < LATENCY + 1 / FPS + 1e-9  # fresh again
    # Until the hold the lost track stayed in the output, grown by 2 m/s times its time unseen.
    before = [r for r in log if r.used and r.num_detections == 0]
    assert before and all(len(r.spheres) > 0 for r in before)
    growth = before[-1].spheres.radii.max() - before[0].spheres.radii.max()
    assert growth == pytest.approx(2.0 * (before[-1].stamp - before[0].stamp), abs=1e-9)


def test_a_person_leaving_far_from_the_arm_is_simply_dropped(evaluation):
    # From (3, 1.5) out of view at (3, 3.8) at 1.5 m/s, last seen ~4.4 m from the base: more
    # than the zone (2.07 m) and the growth while unseen (0.6 m) away: no hold.
    path = _leave([3.0, 3.8, 0.6], duration=1.5, home=[3.0, 1.5, 0.6])
    perception, context, _ = _run(evaluation, _config(), path, 2.5)
    log = perception.frame_log(context)
    assert all(r.used for r in log) and not any(r.held for r in log)
    spheres = perception.perceived_spheres_output.Eval(context)
    assert len(spheres) == 0 and spheres.stamp > 2.3  # fresh, and nobody there


def test_a_part_that_vanishes_beside_a_body_still_seen_is_kept_as_a_possible_person(evaluation):
    # A "hand" 0.6 m beside the body (a cluster, a track of its own) disappears at 0.3 s. It
    # may be a hand gone behind the body, or a second person hidden by the first: nothing
    # seen contains its last spheres, so it is kept, grown, until its timeout (0.3 s), and
    # it is not simply forgotten.
    hand = HOME + [0.0, 0.6, 0.0]

    def path(t):
        return [(HOME, PERSON_RADIUS)] + ([(hand, 0.12)] if t < 0.3 else [])

    perception, context, _ = _run(evaluation, _config(), path, 1.0)
    log = perception.frame_log(context)
    before = [r for r in log if r.stamp < 0.3]
    kept = [r for r in log if 0.3 <= r.stamp < 0.55]
    assert all(len(np.unique(r.spheres.obstacle_ids)) == 2 for r in before)
    assert kept and all(len(np.unique(r.spheres.obstacle_ids)) == 2 for r in kept if r.used)
    hand_id = before[-1].spheres.obstacle_ids[np.argmax(before[-1].spheres.p_WC[:, 1])]
    grown = [r.spheres.radii[r.spheres.obstacle_ids == hand_id].max() for r in kept if r.used]
    assert all(b > a for a, b in zip(grown, grown[1:], strict=False))  # growing while unseen


def test_a_track_contained_in_the_spheres_seen_is_the_same_body(evaluation):
    """An unseen track whose last spheres lie inside the spheres seen this frame is the same
    body seen under another track (two clusters merged into one): dropped at once, no hold."""
    from drake_safety.core.spheres import SphereSet
    from drake_safety.perception.tracker import Track
    from drake_safety.systems.camera_perception import _contained

    def track(centres, radii):
        c = np.asarray(centres, float)
        return Track(7, -1, c, np.asarray(radii, float), np.full(len(c), -1), np.zeros_like(c),
                     np.zeros(3), c.mean(axis=0), (0.0, 0.0, 0.0), 0.0)

    seen = SphereSet([[1.0, 0.0, 1.0], [1.0, 0.3, 1.0]], [0.15, 0.15], np.zeros((2, 3)),
                     [1, 1], 0.0)
    inside = track([[1.0, 0.05, 1.0], [1.0, 0.35, 1.1]], [0.1, 0.1])
    behind = track([[1.5, 0.0, 1.0], [1.5, 0.3, 1.0]], [0.1, 0.1])  # 0.5 m behind the seen
    assert _contained(inside, seen, 0.12)
    assert not _contained(behind, seen, 0.12)  # an occluded person next to a seen one
    assert not _contained(inside, SphereSet.empty(), 0.12)
    # at least half of the centres: 1 of 2 is the same body, 1 of 3 is not
    assert _contained(track([[1.0, 0.05, 1.0], [1.5, 0.0, 1.0]], [0.1, 0.1]), seen, 0.12)
    assert not _contained(track([[1.0, 0.05, 1.0], [1.5, 0.0, 1.0], [1.5, 0.3, 1.0]],
                                [0.1, 0.1, 0.1]), seen, 0.12)


def test_a_held_person_is_seen_again_within_the_gate_plus_his_possible_walk(evaluation):
    """The hold ends when something is seen within gate_m (0.4 m) + 2 m/s x the time since
    the lost person was last seen of his last spheres, and not farther."""
    from drake_safety.core.spheres import SphereSet
    from drake_safety.perception.tracker import Track

    perception = CameraPerception(_config(), evaluation, _background())
    c = np.array([[2.0, 0.0, 1.0]])
    lost = Track(3, -1, c, np.array([0.1]), np.array([-1]), np.zeros((1, 3)), np.zeros(3),
                 c[0], (0.0, 0.0, 0.0), 1.0)  # last seen at t = 1 s

    def seen_at(gap):  # one sphere (radius 0.1) whose surface is gap from the lost sphere's
        return SphereSet(c + [[0.0, gap + 0.2, 0.0]], [0.1], np.zeros((1, 3)), [5], 2.0)

    # 1 s later: within 0.4 + 2.0 = 2.4 m of surface distance
    assert perception.seen_again((lost,), seen_at(0.3), 2.0)
    assert perception.seen_again((lost,), seen_at(2.3), 2.0)
    assert not perception.seen_again((lost,), seen_at(2.5), 2.0)
    # at once (t = last seen): the gate alone
    assert not perception.seen_again((lost,), seen_at(0.5), 1.0)
    assert not perception.seen_again((), seen_at(0.0), 2.0)


def test_without_a_reach_zone_every_lost_track_holds(evaluation):
    path = _leave([3.0, 3.8, 0.6], duration=1.5, home=[3.0, 1.5, 0.6])
    perception, context, _ = _run(evaluation, _config(), path, 2.5, zone=None)
    assert any(r.held for r in perception.frame_log(context))


def test_a_non_finite_measured_state_is_an_invalid_frame(evaluation):
    builder = DiagramBuilder()
    camera = builder.AddSystem(SyntheticDepthCamera(CAMERA, _still, [], []))
    sensor = _add_camera(builder, _config(), camera.get_output_port())
    perception = builder.AddSystem(CameraPerception(_config(), evaluation, _background()))
    state = builder.AddSystem(ConstantVectorSource(np.full(6, np.nan)))
    _connect(builder, sensor, perception)
    builder.Connect(state.get_output_port(), perception.measured_state_input)
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    simulator.AdvanceTo(0.2)
    context = perception.GetMyContextFromRoot(simulator.get_context())
    assert {r.status for r in perception.frame_log(context)} == {"invalid"}
    spheres = perception.perceived_spheres_output.Eval(context)
    assert spheres.stamp == NO_SAMPLE_STAMP and len(spheres) == 0


def test_rejects_bad_configurations(evaluation):
    background = _background()
    with pytest.raises(ValueError, match="at least one camera"):
        CameraPerception(dataclasses.replace(_config(), cameras=[]), evaluation, background)
    other = dataclasses.replace(CAMERA, name="other", fps=15.0)
    with pytest.raises(ValueError, match="one fps"):
        CameraPerception(dataclasses.replace(_config(), cameras=[CAMERA, other]), evaluation,
                         background)
    with pytest.raises(ValueError, match="no background"):
        CameraPerception(_config(), evaluation, {})
    with pytest.raises(ValueError, match="frozen"):
        CameraPerception(_config(frozen=[[0.5, 0.2]]), evaluation, background)
    with pytest.raises(ValueError, match="latency_spikes"):
        CameraPerception(_config(latency_spikes=[[0.1, 0.2]]), evaluation, background)
    with pytest.raises(ValueError, match="drop_probability"):  # the sensor model's
        DepthCameraSensor(_config(drop_probability=1.5), 0)
    with pytest.raises(ValueError, match="frozen"):
        DepthCameraSensor(_config(frozen=[[0.5, 0.2]]), 0)
    with pytest.raises(ValueError, match="camera_index"):
        DepthCameraSensor(_config(), 1)


# ------------------------------------------------------------------ the Meshcat point cloud


class _Clouds(LeafSystem):
    """Cloud A (1000 points) before t = 0.1 s, cloud B (40 points) from then on."""

    A = np.random.default_rng(0).random((1000, 3))
    B = np.random.default_rng(1).random((40, 3)) + [0.0, 0.0, 1.0]

    def __init__(self):
        super().__init__()
        self.DeclareAbstractOutputPort(
            "cloud", lambda: AbstractValue.Make(np.zeros((0, 3))),
            lambda context, out: out.set_value(self.A if context.get_time() < 0.1 else self.B),
            prerequisites_of_calc={self.time_ticket()})


def test_the_visualizer_records_each_cloud_as_its_own_object_shown_in_its_time(arm):
    from pydrake.geometry import Meshcat
    from test_safety_visualizer import _static_html_commands, _visible

    from drake_safety.systems.safety_visualizer import SafetyVisualizer

    meshcat = Meshcat(port=0)
    plant, spheres = arm
    builder = DiagramBuilder()
    vis = builder.AddSystem(SafetyVisualizer(meshcat, plant, spheres, 0, 0, 0.3,
                                             with_point_cloud=True, max_cloud_points=250))
    clouds = builder.AddSystem(_Clouds())
    builder.Connect(clouds.get_output_port(), vis.point_cloud_input)
    simulator = Simulator(builder.Build())
    meshcat.StartRecording(frames_per_second=30.0, set_visualizations_while_recording=True)
    simulator.AdvanceTo(0.25)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    # Two clouds, two objects: the live view shows the newest only.
    assert vis.clouds_drawn == 2
    assert vis.point_cloud_path(0) == "safety/point_cloud/0"
    assert not _visible(meshcat, vis.point_cloud_path(0))
    assert _visible(meshcat, vis.point_cloud_path(1))
    commands = _static_html_commands(meshcat.StaticHtml())
    sizes = {c["path"]: len(c["object"]["geometries"][0]["data"]["attributes"]["position"]
                            ["array"]) // 12
             for c in commands if c.get("type") == "set_object"
             and "point_cloud" in c.get("path", "")}
    assert sizes == {"/drake/safety/point_cloud/0": 250, "/drake/safety/point_cloud/1": 40}
    (animation,) = [c for c in commands if c.get("type") == "set_animation"]
    tracks = {a["path"]: {t["name"]: t["keys"] for t in a["clip"]["tracks"]}
              for a in animation["animations"]}
    first = [(k["time"], k["value"]) for k in tracks["/drake/safety/point_cloud/0"][".visible"]]
    second = [(k["time"], k["value"]) for k in tracks["/drake/safety/point_cloud/1"][".visible"]]
    frame_b = 3  # t = 0.1 s at 30 frames per second
    assert first == [(0, True), (frame_b, False)]
    assert second == [(0, False), (frame_b, True)]


def test_a_person_lost_during_a_dropout_near_the_arm_still_holds_the_output(evaluation):
    # He walks out of view beside the arm (0.3, -1.6) in 0.4 s from 0.3 s, while the camera
    # delivers nothing from 0.5 s to 1.2 s: his track times out inside the dropout (no frame
    # to judge it by). The output must stay held after the dropout (nobody came back), not
    # turn into a fresh, empty set.
    path = _leave([0.3, -1.6, 0.6], duration=0.4)
    perception, context, simulator = _run(evaluation, _config(dropouts=[[0.5, 1.2]]), path, 2.0)
    log = perception.frame_log(context)
    after = [r for r in log if r.stamp >= 1.25]
    assert after and all(r.status == "ok" and r.held and not r.used for r in after)
    spheres = perception.perceived_spheres_output.Eval(context)
    assert spheres.stamp < 0.5  # stale: the safety planner stops the arm


# ------------------------------------- the sensor model alone (the station side of a camera)


def _sensor_run(config, until):
    """The synthetic camera (the person still at HOME, no arm) and its sensor model alone:
    (sensor, simulator)."""
    builder = DiagramBuilder()
    camera = builder.AddSystem(SyntheticDepthCamera(CAMERA, _still, [], []))
    sensor = _add_camera(builder, config, camera.get_output_port())
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    if until > 0:
        simulator.AdvanceTo(until)
    return sensor, simulator


def _delivered(sensor, simulator, ticks):
    """(capture time, depth) on the sensor's outputs just after each tick."""
    out = []
    for k in ticks:
        simulator.AdvanceTo(k / FPS + 0.002)
        context = sensor.GetMyContextFromRoot(simulator.get_context())
        image = sensor.depth_image_output.Eval(context)
        out.append((sensor.frame_time_output.Eval(context)[0],
                    np.array(image.data, np.float32)[:, :, 0]))
    return out


def test_the_sensor_model_delivers_its_faults_in_the_image():
    config = _config(dropouts=[[0.3, 0.4]], frozen=[[0.5, 0.6]], invalid=[[0.7, 0.8]],
                     zero_frames=[[0.9, 1.0]])
    sensor, simulator = _sensor_run(config, 0.0)
    assert sensor.depth_image_output.get_name() == "synthetic.depth_image"
    frames = dict(zip(range(0, 33), _delivered(sensor, simulator, range(0, 33)), strict=True))

    def window(k, a, b):
        return a - 1e-9 <= k / FPS < b - 1e-9

    for k, (stamp, depth) in frames.items():
        if window(k, 0.3, 0.4):  # dropped: no new frame, the last one (of tick 8) stays
            assert stamp == pytest.approx(8 / FPS) and np.array_equal(depth, frames[8][1])
            continue
        assert stamp == pytest.approx(k / FPS, abs=1e-12)
        if window(k, 0.5, 0.6):  # frozen: the last frame (of tick 14) again, a new time
            assert np.array_equal(depth, frames[14][1])
        elif window(k, 0.7, 0.8):  # invalid: NaN and +inf pixels
            assert np.isnan(depth[::7, ::5]).all() and np.isposinf(depth[3::7, 2::5]).all()
        elif window(k, 0.9, 1.0):
            assert not depth.any()
        else:  # a live camera: finite, the person in view, fresh noise in every frame
            assert np.isfinite(depth).all() and (depth > 0).mean() > 0.9
            assert k == 0 or not np.array_equal(depth, frames[k - 1][1])
    # The noise of tick k is frame index k + W (W = 4 warm-up frames), as the background's
    # model: the image is the stereo noise of the render and nothing else.
    k = CameraIntrinsics.FromFov(CAMERA.width, CAMERA.height, CAMERA.fov_y_deg)
    clean = _ray_cast(CAMERA, [(HOME, PERSON_RADIUS)])
    np.testing.assert_array_equal(frames[3][1], apply_stereo_noise(
        clean, k, CAMERA.noise, 3 + 4, CAMERA.min_depth_m, CAMERA.max_depth_m))


def test_the_sensor_model_warms_up_and_a_same_time_reader_sees_the_new_frame():
    sensor, simulator = _sensor_run(_config(dropouts=[[-2.5 / FPS, -1.5 / FPS]]), 0.0)
    context = sensor.GetMyContextFromRoot(simulator.get_context())
    warmup = sensor.warmup_frames_output.Eval(context)
    # W = 4 frames before t = 0, of the scene at t = 0; the one of tick -2 was dropped.
    assert sensor.warmup_frames == 4
    assert [f.time for f in warmup] == pytest.approx([-4 / FPS, -3 / FPS, -1 / FPS])
    assert all(isinstance(f, CameraFrame) and not f.depth.flags.writeable for f in warmup)
    assert sensor.frame_time_output.Eval(context)[0] == 0.0
    simulator.AdvanceTo(0.2 + 0.002)
    # At tick 7's time, before the tick's update, the output already is the frame of tick 7
    # (a consumer's update at that tick reads it), made from the render at that time.
    at_tick = simulator.get_context().Clone()
    at_tick.SetTime(7 / FPS)
    own = sensor.GetMyContextFromRoot(at_tick)
    assert sensor.get_state(own).tick == 6
    assert sensor.frame_time_output.Eval(own)[0] == 7 / FPS
    before = sensor.frame_time_output.Eval(sensor.GetMyContextFromRoot(
        simulator.get_context()))[0]
    assert before == 6 / FPS
    # A camera that has not delivered yet: no frame time.
    config = _config(dropouts=[[0.0, 1.0]])
    dropped = DepthCameraSensor(config, 0)
    c = dropped.CreateDefaultContext()
    dropped.rendered_depth_input.FixValue(c, ImageDepth32F(CAMERA.width, CAMERA.height))
    c.SetTime(0.5)
    assert dropped.frame_time_output.Eval(c)[0] == NO_FRAME_TIME


# ------------------------------ the perception alone: images on its ports, no SceneGraph


def _image(depth):
    image = ImageDepth32F(CAMERA.width, CAMERA.height)
    image.mutable_data[:, :, 0] = depth
    return image


def test_the_perception_runs_from_images_on_its_ports(evaluation):
    """CameraPerception alone, its inputs fixed (no camera, no renderer, no SceneGraph): the
    warm-up frames and the frame at t = 0 make the output fresh at t = 0; a frame is new
    when its capture time advances, a repeated time is a dropped frame, a repeated content a
    frozen one; the spheres cover the person the images show."""
    perception = CameraPerception(_config(), evaluation, _background())
    image_port, time_port, warmup_port = perception.camera_ports(CAMERA.name)
    context = perception.CreateDefaultContext()
    perception.measured_state_input.FixValue(context, np.zeros(evaluation.nq + evaluation.nv))
    k = CameraIntrinsics.FromFov(CAMERA.width, CAMERA.height, CAMERA.fov_y_deg)
    robot = list(zip(evaluation.robot_sphere_centres(np.zeros(3)), evaluation.spheres.radii,
                     strict=True))
    clean = _ray_cast(CAMERA, robot + [(HOME, PERSON_RADIUS)])

    def noisy(i):
        return apply_stereo_noise(clean, k, CAMERA.noise, i, CAMERA.min_depth_m,
                                  CAMERA.max_depth_m)

    def show(t, depth):
        time_port.FixValue(context, [t])
        image_port.FixValue(context, _image(depth))

    warmup_port.FixValue(context, tuple(CameraFrame(-j / FPS, noisy(4 - j))
                                        for j in (4, 3, 2, 1)))
    show(0.0, noisy(4))
    perception.ExecuteInitializationEvents(context)
    first = perception.perceived_spheres_output.Eval(context)
    assert first.stamp == pytest.approx(-3 / FPS)  # fresh at t = 0: latency old
    gap = np.linalg.norm(first.p_WC - HOME, axis=1) - first.radii
    assert len(first) and gap.min() < 0 and np.linalg.norm(first.p_WC - HOME, axis=1).max() < 0.5

    def tick(j, t_frame=None, depth=None):
        context.SetTime(j / FPS)
        if t_frame is not None:
            show(t_frame, depth)
        perception.ExecuteForcedEvents(context)
        return perception.frame_log(context)[-1]

    assert tick(1, 1 / FPS, noisy(5)).status == "ok"
    same_time = tick(2)  # the inputs still show the frame of tick 1: no new frame
    assert same_time.status == "dropped" and not same_time.used
    frozen = tick(3, 3 / FPS, noisy(5))  # a new time, the content of tick 1's frame
    assert frozen.status == "frozen" and not frozen.used
    broken = noisy(6)
    broken[::7, ::5] = np.nan
    assert tick(4, 4 / FPS, broken).status == "invalid"
    record = tick(5, 5 / FPS, noisy(7))
    assert record.status == "ok" and record.used and record.stamp == 5 / FPS
    assert record.release_time == pytest.approx(5 / FPS + LATENCY)
    assert [r.status for r in perception.frame_log(context)][:5] == ["ok"] * 5
    counts = perception.frame_counts(context)
    assert counts["frames"] == 5 + 5 and counts["dropped"] == counts["frozen"] == 1
    context.SetTime(5 / FPS + LATENCY)
    assert perception.perceived_spheres_output.Eval(context).stamp == 5 / FPS


def test_without_warm_up_frames_the_perception_starts_stale(evaluation):
    """A real camera has no warm-up port: the initialization sees only the frame at t = 0,
    the ticks before it had none (dropped), and the output is stale until it is latency
    old."""
    perception = CameraPerception(_config(), evaluation, _background())
    image_port, time_port, _ = perception.camera_ports(CAMERA.name)
    context = perception.CreateDefaultContext()
    perception.measured_state_input.FixValue(context, np.zeros(evaluation.nq + evaluation.nv))
    k = CameraIntrinsics.FromFov(CAMERA.width, CAMERA.height, CAMERA.fov_y_deg)
    time_port.FixValue(context, [0.0])
    image_port.FixValue(context, _image(apply_stereo_noise(
        _ray_cast(CAMERA, [(HOME, PERSON_RADIUS)]), k, CAMERA.noise, 0, CAMERA.min_depth_m,
        CAMERA.max_depth_m)))
    perception.ExecuteInitializationEvents(context)
    assert [r.status for r in perception.frame_log(context)] == ["dropped"] * 4 + ["ok"]
    assert perception.perceived_spheres_output.Eval(context).stamp == NO_SAMPLE_STAMP
    context.SetTime(LATENCY)
    assert perception.perceived_spheres_output.Eval(context).stamp == 0.0
