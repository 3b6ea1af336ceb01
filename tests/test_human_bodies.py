"""Keyframe motion, obstacle sphere sets and the HumanBodies system."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.geometry import SceneGraph
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_safety.bodies.body_regions import BODY_REGIONS, NO_REGION, region_code
from drake_safety.bodies.motion import KeyframeMotion
from drake_safety.bodies.obstacle_spheres import body_spheres, capsule_spheres
from drake_safety.bodies.person import PART_NAMES, PersonConfig, PersonModel
from drake_safety.bodies.person import PersonMotionConfig as Move
from drake_safety.core.spheres import SphereSet
from drake_safety.scenario import HumanBodyConfig
from drake_safety.systems.human_bodies import HUMAN_RENDER_LABEL_BASE, HumanBodies

TIMES = [0.5, 1.5, 2.0]
POSITIONS = [[0.0, 0.0, 0.0], [1.0, -2.0, 0.5], [1.0, 0.0, 0.5]]


@pytest.fixture
def motion():
    return KeyframeMotion(TIMES, POSITIONS)


# ------------------------------------------------------------------------------------ motion


def test_motion_reaches_keyframes_at_rest(motion):
    np.testing.assert_allclose(motion.position(np.array(TIMES)), POSITIONS, atol=1e-15)
    np.testing.assert_allclose(motion.velocity(np.array(TIMES)), 0.0, atol=1e-15)
    # Zero acceleration at both ends of every segment (central difference of the velocity).
    # Near a segment end a(t) ~ 60 (h / T^2) |dp|: O(h), far below 1e-4 for h = 1e-7.
    h = 1e-7
    for t in TIMES:
        a = (motion.velocity(t + h) - motion.velocity(t - h)) / (2 * h)
        np.testing.assert_allclose(a, 0.0, atol=1e-4)


def test_motion_is_minimum_jerk_within_a_segment(motion):
    # s(1/2) = 1/2 and the peak speed is 15/8 of the average speed, at the middle.
    p0, p1 = np.array(POSITIONS[0]), np.array(POSITIONS[1])
    np.testing.assert_allclose(motion.position(1.0), 0.5 * (p0 + p1), atol=1e-15)
    np.testing.assert_allclose(motion.velocity(1.0), 15 / 8 * (p1 - p0) / 1.0, atol=1e-14)
    tau = 0.3
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    np.testing.assert_allclose(motion.position(0.5 + tau), p0 + s * (p1 - p0), atol=1e-15)


def test_motion_velocity_is_the_derivative_of_position(motion):
    t = np.linspace(0.0, 2.5, 2001)
    h = 1e-6
    numeric = (motion.position(t + h) - motion.position(t - h)) / (2 * h)
    np.testing.assert_allclose(motion.velocity(t), numeric, atol=1e-6)


def test_motion_holds_before_and_after(motion):
    t = np.array([-10.0, 0.0, 0.5])
    np.testing.assert_array_equal(motion.position(t), np.tile(POSITIONS[0], (3, 1)))
    np.testing.assert_array_equal(motion.velocity(t), 0.0)
    t = np.array([2.0, 2.1, 1e6])
    np.testing.assert_allclose(motion.position(t), np.tile(POSITIONS[-1], (3, 1)), atol=1e-15)
    np.testing.assert_array_equal(motion.velocity(t), 0.0)


def test_motion_shapes_and_single_keyframe(motion):
    assert motion.position(0.7).shape == (3,)
    assert motion.velocity(0.7).shape == (3,)
    assert motion.position(np.zeros((4, 2))).shape == (4, 2, 3)
    still = KeyframeMotion([1.0], [[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(still.position([0.0, 5.0]), [[1, 2, 3], [1, 2, 3]])
    np.testing.assert_array_equal(still.velocity(5.0), [0, 0, 0])


@pytest.mark.parametrize("times, positions, match", [
    ([], np.zeros((0, 3)), "at least one"),
    ([0.0, 1.0], [[0, 0, 0]], "shape"),
    ([0.0], [[0, 0]], "shape"),
    ([0.0, 1.0, 1.0], np.zeros((3, 3)), "increasing"),
    ([1.0, 0.0], np.zeros((2, 3)), "increasing"),
    ([0.0, math.nan], np.zeros((2, 3)), "finite"),
    ([0.0, 1.0], [[0, 0, 0], [0, math.inf, 0]], "finite"),
])
def test_motion_validation(times, positions, match):
    with pytest.raises(ValueError, match=match):
        KeyframeMotion(times, positions)


def test_motion_is_immutable(motion):
    with pytest.raises(ValueError):
        motion.positions[0, 0] = 1.0


# -------------------------------------------------------------------------- obstacle spheres


def test_sphere_body_is_one_sphere():
    p_BS, radii = body_spheres(HumanBodyConfig(shape="sphere", radius=0.3, length=2.0))
    np.testing.assert_array_equal(p_BS, np.zeros((1, 3)))
    np.testing.assert_array_equal(radii, [0.3])


def test_capsule_spheres_layout():
    cfg = HumanBodyConfig(shape="capsule", radius=0.1, length=0.45, axis=[0.0, 3.0, 4.0])
    p_BS, radii = body_spheres(cfg)
    n = math.ceil(0.45 / 0.1) + 1
    assert p_BS.shape == (n, 3) and radii.shape == (n,)
    axis = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(p_BS, np.linspace(-0.225, 0.225, n)[:, None] * axis, atol=1e-15)
    spacing = 0.45 / (n - 1)
    np.testing.assert_allclose(radii, math.hypot(0.1, spacing / 2))
    assert radii.max() <= math.sqrt(1.25) * 0.1 + 1e-15  # default count: spacing <= r
    p_BS, radii = body_spheres(HumanBodyConfig(shape="capsule", radius=0.1, length=0.45,
                                               sphere_count=3))
    assert len(radii) == 3


def _random_capsule_points(rng, length, radius, axis, count):
    """Uniform points inside a capsule (rejection sampling), plus points on its surface."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    half = 0.5 * length
    x = rng.uniform(-half - radius, half + radius, count)
    yz = rng.uniform(-radius, radius, (count, 2))
    gap = np.maximum(np.abs(x) - half, 0.0)
    inside = gap**2 + (yz**2).sum(axis=1) <= radius**2
    x, yz = x[inside], yz[inside]
    q = x[:, None] * a + yz[:, :1] * e1 + yz[:, 1:] * e2
    # Surface points: push each point radially out to distance r from the segment.
    c = np.clip(x, -half, half)[:, None] * a
    w = q - c
    surface = c + radius * w / np.linalg.norm(w, axis=1, keepdims=True)
    return np.vstack([q, surface])


@pytest.mark.parametrize("length, radius, axis, count", [
    (0.8, 0.15, [0, 0, 1], 0),
    (0.8, 0.15, [1, 2, -0.5], 0),
    (1.0, 0.05, [1, 0, 0], 0),
    (0.6, 0.2, [0, 1, 1], 2),
    (0.6, 0.2, [0, 1, 1], 1),
    (0.3, 0.3, [1, 1, 1], 0),
    (0.0, 0.2, [0, 0, 1], 0),
])
def test_capsule_spheres_envelop_the_capsule(length, radius, axis, count):
    rng = np.random.default_rng(7)
    q = _random_capsule_points(rng, length, radius, axis, 20000)
    assert len(q) > 5000
    p_BS, radii = capsule_spheres(length, radius, axis, count)
    # Signed distance of each point to the nearest sphere surface: <= 0 means covered.
    gap = (np.linalg.norm(q[:, None, :] - p_BS[None], axis=2) - radii[None]).min(axis=1)
    assert gap.max() <= 1e-12


@pytest.mark.parametrize("cfg, match", [
    (HumanBodyConfig(shape="cube"), "shape"),
    (HumanBodyConfig(shape="capsule", length=0.5, axis=[0, 0, 0]), "axis"),
    (HumanBodyConfig(shape="capsule", length=-0.5), "length"),
    (HumanBodyConfig(shape="capsule", length=0.5, radius=0.0), "radius"),
    (HumanBodyConfig(shape="sphere", radius=-1.0), "radius"),
    (HumanBodyConfig(shape="capsule", length=0.5, sphere_count=-1), "count"),
])
def test_body_spheres_validation(cfg, match):
    with pytest.raises(ValueError, match=match):
        body_spheres(cfg)


# ---------------------------------------------------------------------------- HumanBodies


HUMANS = [
    HumanBodyConfig(name="head", shape="sphere", radius=0.12,
                    positions=[[0.6, 0.3, 0.5], [0.6, 0.0, 0.5]], times=[0.1, 0.6]),
    HumanBodyConfig(name="arm", shape="capsule", radius=0.05, length=0.4, axis=[1, 1, 0],
                    positions=[[1.0, 0.0, 0.2], [0.5, 0.0, 0.9], [0.5, 0.5, 0.9]],
                    times=[0.0, 0.4, 1.0], rgba=[0.1, 0.2, 0.3, 1.0]),
]


def _build(humans, with_arm=False, people=()):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    if with_arm:
        from drake_safety.resources import AddDrakeSafetyPackage

        parser = Parser(plant)
        AddDrakeSafetyPackage(parser)
        parser.AddModels(url="package://drake_safety/planar_3dof.sdf")
    plant.Finalize()
    bodies = builder.AddSystem(HumanBodies(humans, scene_graph, people=people))
    builder.Connect(bodies.geometry_pose_output,
                    scene_graph.get_source_pose_port(bodies.source_id()))
    diagram = builder.Build()
    return diagram, plant, scene_graph, bodies


@pytest.fixture(scope="module")
def built():
    return _build(HUMANS)


def test_human_bodies_ports_and_names(built):
    _, _, _, bodies = built
    assert bodies.body_names == ["head", "arm"]
    assert len(bodies.frame_ids) == 2 and len(bodies.geometry_ids) == 2
    assert bodies.GetOutputPort("geometry_pose") is bodies.geometry_pose_output
    assert bodies.GetOutputPort("true_spheres") is bodies.true_spheres_output
    assert bodies.GetOutputPort("positions").size() == 6
    assert bodies.num_spheres == 1 + len(body_spheres(HUMANS[1])[1])


@pytest.mark.parametrize("t", [0.0, 0.2, 0.35, 0.5, 0.8, 2.0])
def test_true_spheres_follow_the_motion(built, t):
    diagram, _, _, bodies = built
    context = diagram.CreateDefaultContext()
    context.SetTime(t)
    sub = bodies.GetMyContextFromRoot(context)
    spheres = bodies.true_spheres_output.Eval(sub)
    assert isinstance(spheres, SphereSet)
    assert spheres.stamp == t
    p_BS_arm, r_arm = body_spheres(HUMANS[1])
    n_arm = len(r_arm)
    np.testing.assert_array_equal(spheres.obstacle_ids, [0] + [1] * n_arm)
    head, arm = (KeyframeMotion.from_config(h) for h in HUMANS)
    np.testing.assert_allclose(spheres.p_WC[0], head.position(t), atol=1e-15)
    np.testing.assert_allclose(spheres.p_WC[1:], arm.position(t) + p_BS_arm, atol=1e-15)
    np.testing.assert_allclose(spheres.v_WC[0], head.velocity(t), atol=1e-15)
    np.testing.assert_allclose(spheres.v_WC[1:], np.tile(arm.velocity(t), (n_arm, 1)),
                               atol=1e-15)
    np.testing.assert_allclose(spheres.radii, np.concatenate([[0.12], r_arm]))
    # The pure helper and the positions port agree with the port.
    helper = bodies.true_spheres_at(t)
    np.testing.assert_array_equal(helper.p_WC, spheres.p_WC)
    np.testing.assert_array_equal(helper.v_WC, spheres.v_WC)
    np.testing.assert_allclose(bodies.positions_output.Eval(sub),
                               np.concatenate([head.position(t), arm.position(t)]))


def test_scene_graph_poses_follow_the_motion(built):
    diagram, _, scene_graph, bodies = built
    context = diagram.CreateDefaultContext()
    sg_context = scene_graph.GetMyContextFromRoot(context)
    for t in (0.0, 0.3, 0.7):
        context.SetTime(t)
        query = scene_graph.get_query_output_port().Eval(sg_context)
        for frame_id, geometry_id, cfg in zip(bodies.frame_ids, bodies.geometry_ids, HUMANS,
                                              strict=True):
            p_WB = KeyframeMotion.from_config(cfg).position(t)
            X_WB = query.GetPoseInWorld(frame_id)
            np.testing.assert_allclose(X_WB.translation(), p_WB, atol=1e-15)
            np.testing.assert_allclose(X_WB.rotation().matrix(), np.eye(3))
            X_WG = query.GetPoseInWorld(geometry_id)
            np.testing.assert_allclose(X_WG.translation(), p_WB, atol=1e-15)
    # Drake's capsule lies along its geometry frame's z: it must be mapped onto cfg.axis.
    R_WG = query.GetPoseInWorld(bodies.geometry_ids[1]).rotation().matrix()
    np.testing.assert_allclose(R_WG[:, 2], np.array([1, 1, 0]) / math.sqrt(2), atol=1e-15)


def test_geometry_roles(built):
    diagram, _, scene_graph, bodies = built
    inspector = scene_graph.model_inspector()
    for i, (geometry_id, cfg) in enumerate(zip(bodies.geometry_ids, HUMANS, strict=True)):
        assert inspector.GetFrameId(geometry_id) == bodies.frame_ids[i]
        assert inspector.GetName(bodies.frame_ids[i]) == cfg.name
        assert inspector.GetProximityProperties(geometry_id) is None
        illustration = inspector.GetIllustrationProperties(geometry_id)
        rgba = illustration.GetProperty("phong", "diffuse")
        np.testing.assert_allclose([rgba.r(), rgba.g(), rgba.b(), rgba.a()], cfg.rgba)
        perception = inspector.GetPerceptionProperties(geometry_id)
        assert perception is not None
        assert int(perception.GetProperty("label", "id")) == HUMAN_RENDER_LABEL_BASE + i
    assert inspector.GetShape(bodies.geometry_ids[1]).length() == pytest.approx(0.4)


def test_zero_humans():
    diagram, _, scene_graph, bodies = _build([])
    context = diagram.CreateDefaultContext()
    context.SetTime(1.5)
    sub = bodies.GetMyContextFromRoot(context)
    spheres = bodies.true_spheres_output.Eval(sub)
    assert len(spheres) == 0 and spheres.stamp == 1.5
    assert bodies.positions_output.Eval(sub).shape == (0,)
    scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    Simulator(diagram).AdvanceTo(0.01)


def test_two_sources_on_one_scene_graph():
    scene_graph = SceneGraph()
    a = HumanBodies(HUMANS[:1], scene_graph, source_name="people")
    b = HumanBodies(HUMANS[1:], scene_graph, source_name="objects")
    assert a.source_id() != b.source_id()


def test_human_overlapping_the_arm_does_not_crash_the_plant():
    pytest.importorskip("drake_safety.resources")
    # A sphere on link 2 of the stretched-out planar arm (links along +x, 0.4 m each).
    on_arm = HumanBodyConfig(name="intruder", radius=0.1, positions=[[0.6, 0.0, 0.0]])
    diagram, plant, scene_graph, bodies = _build([on_arm], with_arm=True)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    np.testing.assert_allclose(query.GetPoseInWorld(bodies.frame_ids[0]).translation(),
                               [0.6, 0.0, 0.0])
    simulator.AdvanceTo(0.05)
    q = plant.GetPositions(plant.GetMyContextFromRoot(context))
    assert np.isfinite(q).all()
    # The human is invisible to contact: no point pair involves it.
    pairs = query.ComputePointPairPenetration()
    assert all(bodies.geometry_ids[0] not in (p.id_A, p.id_B) for p in pairs)


def test_a_depth_camera_sees_the_human():
    from pydrake.geometry import (
        ClippingRange,
        DepthRange,
        DepthRenderCamera,
        MakeRenderEngineVtk,
        RenderCameraCore,
        RenderEngineVtkParams,
    )
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.systems.sensors import CameraInfo, RgbdSensor

    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    human = HumanBodyConfig(name="a", radius=0.2, positions=[[0, 0, 0], [0, 0, 0.5]],
                            times=[0.0, 1.0])
    bodies = builder.AddSystem(HumanBodies([human], scene_graph))
    builder.Connect(bodies.geometry_pose_output,
                    scene_graph.get_source_pose_port(bodies.source_id()))
    core = RenderCameraCore("vtk", CameraInfo(64, 48, np.pi / 3), ClippingRange(0.01, 10.0),
                            RigidTransform())
    # The camera at (2, 0, 0) looks along -x (a camera looks along its z).
    X_WC = RigidTransform(RotationMatrix.MakeFromOneVector([-1.0, 0.0, 0.0], 2), [2.0, 0, 0])
    sensor = builder.AddSystem(RgbdSensor(scene_graph.world_frame_id(), X_WC,
                                          DepthRenderCamera(core, DepthRange(0.05, 5.0))))
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    sensor_context = sensor.GetMyContextFromRoot(context)

    def centre_pixel():
        depth = sensor.depth_image_32F_output_port().Eval(sensor_context).data
        label = sensor.label_image_output_port().Eval(sensor_context).data
        return float(depth[24, 32, 0]), int(label[24, 32, 0])

    depth, label = centre_pixel()
    assert depth == pytest.approx(1.8, abs=0.02)  # the sphere's near surface
    assert label == HUMAN_RENDER_LABEL_BASE
    context.SetTime(1.0)  # moved up 0.5 m: out of the centre pixel's ray
    depth, label = centre_pixel()
    assert not np.isfinite(depth) and label != HUMAN_RENDER_LABEL_BASE


# --------------------------------------------------------------------------------- people

TARGET = [0.45, 0.0, 1.1]
PEOPLE = [
    PersonConfig(name="operator", position=[0.9, 0.0], heading_deg=180.0, motions=[
        Move(action="raise_hands", start=0.2, duration=0.5, target=TARGET)]),
    PersonConfig(name="visitor", height=1.6, position=[-1.0, 2.0], heading_deg=-90.0,
                 rgba=[0.2, 0.4, 0.9, 0.7], motions=[
                     Move(action="walk", start=0.0, duration=1.0, to=[-1.0, 1.0])]),
]
N_PERSON = 38  # spheres per person (bodies/person.py)
N_ARM = len(body_spheres(HUMANS[1])[1])


@pytest.fixture(scope="module")
def with_people():
    return _build(HUMANS, people=PEOPLE)


def test_people_get_obstacle_ids_after_the_plain_bodies(with_people):
    diagram, _, _, bodies = with_people
    assert bodies.body_names == ["head", "arm", "operator", "visitor"]
    assert bodies.num_bodies == 4 and bodies.num_people == 2 and bodies.num_plain_bodies == 2
    assert bodies.obstacle_is_person == [False, False, True, True]
    assert bodies.GetOutputPort("positions").size() == 12
    assert bodies.num_spheres == 1 + N_ARM + 2 * N_PERSON
    context = diagram.CreateDefaultContext()
    spheres = bodies.true_spheres_output.Eval(bodies.GetMyContextFromRoot(context))
    np.testing.assert_array_equal(
        spheres.obstacle_ids, [0] + [1] * N_ARM + [2] * N_PERSON + [3] * N_PERSON)
    assert (spheres.regions[:1 + N_ARM] == NO_REGION).all()
    for obstacle in (2, 3):
        codes = spheres.regions[spheres.obstacle_ids == obstacle]
        assert sorted(set(codes.tolist())) == list(range(len(BODY_REGIONS)))
        np.testing.assert_array_equal(bodies.obstacle_regions[obstacle],
                                      np.arange(len(BODY_REGIONS)))
    np.testing.assert_array_equal(bodies.obstacle_regions[0], [NO_REGION])
    np.testing.assert_array_equal(bodies.sphere_regions, spheres.regions)
    np.testing.assert_array_equal(bodies.sphere_obstacle_ids, spheres.obstacle_ids)
    assert bodies.sphere_labels[0] == "head"
    assert "operator/hand_right" in bodies.sphere_labels


@pytest.mark.parametrize("t", [0.0, 0.45, 0.7, 1.0, 2.0])
def test_people_spheres_and_positions(with_people, t):
    diagram, _, _, bodies = with_people
    context = diagram.CreateDefaultContext()
    context.SetTime(t)
    sub = bodies.GetMyContextFromRoot(context)
    spheres = bodies.true_spheres_output.Eval(sub)
    assert spheres.stamp == t
    # The plain bodies are unchanged by the people.
    np.testing.assert_allclose(spheres.p_WC[0], KeyframeMotion.from_config(HUMANS[0]).position(t))
    operator = spheres.obstacle_ids == 2
    hands = spheres.p_WC[operator & (spheres.regions == region_code("hand"))]
    if t >= 0.7:  # raise_hands ended: both hand centres at the target, at rest
        np.testing.assert_allclose(hands, [TARGET, TARGET], atol=1e-9)
        np.testing.assert_allclose(spheres.v_WC[operator], 0.0, atol=1e-12)
    # The visitor (1.6 m) walks from (-1, 2) to (-1, 1) over [0, 1] s (min-jerk).
    tau = min(t, 1.0)
    y = 2.0 - (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    pelvis = [-1.0, y, 0.530 * 1.6]
    positions = bodies.positions_output.Eval(sub).reshape(4, 3)
    np.testing.assert_allclose(positions[3], pelvis, atol=1e-12)
    np.testing.assert_allclose(positions[2], [0.9, 0.0, 0.530 * 1.75], atol=1e-12)
    np.testing.assert_allclose(bodies.body_positions_at(t), positions, atol=1e-15)
    # The same as the models on their own.
    for k, cfg in enumerate(PEOPLE):
        p, v = PersonModel(cfg).spheres_at(t)
        mask = spheres.obstacle_ids == 2 + k
        np.testing.assert_allclose(spheres.p_WC[mask], p, atol=1e-15)
        np.testing.assert_allclose(spheres.v_WC[mask], v, atol=1e-15)


def test_people_poses_are_published(with_people):
    diagram, _, scene_graph, bodies = with_people
    context = diagram.CreateDefaultContext()
    sg_context = scene_graph.GetMyContextFromRoot(context)
    inspector = scene_graph.model_inspector()
    for t in (0.0, 0.45, 0.8):
        context.SetTime(t)
        query = scene_graph.get_query_output_port().Eval(sg_context)
        for k, cfg in enumerate(PEOPLE):
            model = PersonModel(cfg)
            R_WG, p_WG = model.segment_poses_at(t)
            geometry_ids = bodies.obstacle_geometry_ids[2 + k]
            assert len(geometry_ids) == len(model.segment_shapes) == 16
            assert len(bodies.obstacle_frame_ids[2 + k]) == len(PART_NAMES)
            for g, geometry_id in enumerate(geometry_ids):
                X_WG = query.GetPoseInWorld(geometry_id)
                np.testing.assert_allclose(X_WG.translation(), p_WG[g], atol=1e-12)
                np.testing.assert_allclose(X_WG.rotation().matrix(), R_WG[g], atol=1e-12)
                assert inspector.GetName(geometry_id) == \
                    f"{cfg.name}/{model.segment_shapes[g].name}"
        if t == 0.8:  # the operator's hand geometries (their centres) at the target
            for side in ("left", "right"):
                g = [s.name for s in PersonModel(PEOPLE[0]).segment_shapes].index(f"hand_{side}")
                X_WG = query.GetPoseInWorld(bodies.obstacle_geometry_ids[2][g])
                np.testing.assert_allclose(X_WG.translation(), TARGET, atol=1e-9)


def test_people_geometry_roles(with_people):
    _, _, scene_graph, bodies = with_people
    inspector = scene_graph.model_inspector()
    for k, cfg in enumerate(PEOPLE):
        obstacle = 2 + k
        frames = bodies.obstacle_frame_ids[obstacle]
        assert [inspector.GetName(f) for f in frames] == [f"{cfg.name}/{p}" for p in PART_NAMES]
        for geometry_id in bodies.obstacle_geometry_ids[obstacle]:
            assert inspector.GetFrameId(geometry_id) in frames
            assert inspector.GetProximityProperties(geometry_id) is None
            rgba = inspector.GetIllustrationProperties(geometry_id).GetProperty("phong",
                                                                                 "diffuse")
            np.testing.assert_allclose([rgba.r(), rgba.g(), rgba.b(), rgba.a()], cfg.rgba)
            perception = inspector.GetPerceptionProperties(geometry_id)
            assert int(perception.GetProperty("label", "id")) == \
                HUMAN_RENDER_LABEL_BASE + obstacle


def test_people_only_and_next_to_the_arm():
    pytest.importorskip("drake_safety.resources")
    # The operator's raised hands reach into the planar arm's workspace: no crash, no contact.
    diagram, plant, scene_graph, bodies = _build([], with_arm=True, people=PEOPLE[:1])
    assert bodies.body_names == ["operator"]
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.05)
    context = simulator.get_context()
    spheres = bodies.true_spheres_output.Eval(bodies.GetMyContextFromRoot(context))
    np.testing.assert_array_equal(spheres.obstacle_ids, np.zeros(N_PERSON, int))
    assert np.isfinite(plant.GetPositions(plant.GetMyContextFromRoot(context))).all()
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    person_geometries = set(bodies.obstacle_geometry_ids[0])
    assert all(not {p.id_A, p.id_B} & person_geometries
               for p in query.ComputePointPairPenetration())


def test_people_validation():
    scene_graph = SceneGraph()
    with pytest.raises(ValueError, match=r"people\[1\] \(operator\)\.name is used"):
        HumanBodies([], scene_graph, people=[PEOPLE[0], PEOPLE[0]])
    bad = PersonConfig(name="visitor", motions=[Move(action="walk", duration=-1.0, to=[0, 0])])
    with pytest.raises(ValueError,
                       match=r"people\[1\] \(visitor\)\.motions\[0\]\.duration must be > 0"):
        HumanBodies([], scene_graph, people=[PEOPLE[0], bad])


# ----------------------------------------------------------------------- many times at once

BUSY_PERSON = PersonConfig(name="busy", height=1.8, position=[0.2, -1.0], heading_deg=30.0,
                           motions=[
    Move(action="walk", start=0.1, duration=1.2, to=[0.8, -0.4], profile="constant",
         ramp_s=0.3),
    Move(action="reach", start=0.5, duration=0.6, target=[1.0, 0.0, 1.2]),
    Move(action="turn", start=1.5, duration=0.4, face_deg=-120.0),
    Move(action="lower_hands", start=1.6, duration=0.5),
])
STILL = HumanBodyConfig(name="still", radius=0.1, positions=[[0.3, 0.3, 1.0]], times=[0.5])


def _all_keyframe_times(bodies):
    times = [t for m in bodies.motions for t in m.times]
    return times + [t for m in bodies.person_models for t in m.event_times]


def test_time_batch_matches_the_per_time_queries():
    bodies = HumanBodies(HUMANS + [STILL], None, people=PEOPLE + [BUSY_PERSON])
    rng = np.random.default_rng(8)
    times = np.concatenate([rng.uniform(-0.5, 2.5, 300), [-3.0, 50.0],
                            _all_keyframe_times(bodies)])
    centres = bodies.true_sphere_centres_at_times(times)
    positions = bodies.body_positions_at_times(times)
    assert centres.shape == (len(times), bodies.num_spheres, 3)
    assert positions.shape == (len(times), bodies.num_bodies, 3)
    for k, t in enumerate(times):
        np.testing.assert_allclose(centres[k], bodies.true_spheres_at(t).p_WC, rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(positions[k], bodies.body_positions_at(t), rtol=0,
                                   atol=1e-12)
    assert bodies.true_sphere_centres_at_times([]).shape == (0, bodies.num_spheres, 3)
    # People only, plain bodies only, nothing at all.
    for humans, people in (([], PEOPLE), (HUMANS, ()), ([], ())):
        sub = HumanBodies(humans, None, people=people)
        np.testing.assert_allclose(sub.true_sphere_centres_at_times(times[:20]),
                                   np.stack([sub.true_spheres_at(t).p_WC for t in times[:20]]),
                                   rtol=0, atol=1e-12)
        assert sub.body_positions_at_times(times[:20]).shape == (20, sub.num_bodies, 3)


def test_plain_bodies_per_time_match_their_keyframe_motion():
    bodies = HumanBodies(HUMANS + [STILL], None)
    offsets = np.concatenate([body_spheres(h)[0] for h in HUMANS + [STILL]])
    body = bodies.sphere_obstacle_ids
    rng = np.random.default_rng(9)
    for t in np.concatenate([rng.uniform(-0.5, 1.5, 100), _all_keyframe_times(bodies)]):
        p = np.stack([m.position(t) for m in bodies.motions])
        v = np.stack([m.velocity(t) for m in bodies.motions])
        spheres = bodies.true_spheres_at(t)
        np.testing.assert_allclose(spheres.p_WC, p[body] + offsets, rtol=0, atol=1e-15)
        np.testing.assert_allclose(spheres.v_WC, v[body], rtol=0, atol=1e-15)
        np.testing.assert_allclose(bodies.body_positions_at(t), p, rtol=0, atol=1e-15)
        np.testing.assert_allclose(bodies.body_velocities_at(t), v, rtol=0, atol=1e-15)


def test_headless_bodies_skip_the_part_poses_and_agree(with_people):
    _, _, _, registered = with_people
    headless = HumanBodies(HUMANS, None, people=PEOPLE)
    assert headless.source_id() is None
    for t in (0.0, 0.3, 0.45, 0.8, 2.0):
        a, b = headless._snapshot_at(t), registered._snapshot_at(t)
        assert a.part_poses == [] and len(b.part_poses) == 2
        np.testing.assert_array_equal(a.spheres.p_WC, b.spheres.p_WC)
        np.testing.assert_array_equal(a.spheres.v_WC, b.spheres.v_WC)
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(headless.body_velocities_at(t),
                                      registered.body_velocities_at(t))
        for k, cfg in enumerate(PEOPLE):
            R_WF, p_WF = PersonModel(cfg).part_poses_at(t)
            np.testing.assert_allclose(b.part_poses[k][0], R_WF, rtol=0, atol=1e-15)
            np.testing.assert_allclose(b.part_poses[k][1], p_WF, rtol=0, atol=1e-15)
            v_WR = PersonModel(cfg).evaluate(t, frames=False).v_WR
            np.testing.assert_array_equal(headless.body_velocities_at(t)[2 + k], v_WR)


# -------------------------------------------------------------- the sampled table (1 kHz path)


def test_sampled_table_matches_the_direct_evaluation_on_its_grid():
    period = 1e-3
    sampled = HumanBodies(HUMANS + [STILL], None, people=PEOPLE + [BUSY_PERSON],
                          sample_period=period)
    direct = HumanBodies(HUMANS + [STILL], None, people=PEOPLE + [BUSY_PERSON])
    block = HumanBodies.TABLE_BLOCK
    # both sides of a block boundary, and the grid's own float times
    ticks = [0, 1, block // 2, block - 1, block, block + 1, 2 * block + 7, 5 * block + 3]
    for k in ticks:
        t = k * period
        got = sampled.true_spheres_at(t)
        want = direct.true_spheres_at(t)
        assert got.stamp == t and got.problems() == []
        np.testing.assert_allclose(got.p_WC, want.p_WC, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.v_WC, want.v_WC, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got.radii, want.radii)
        np.testing.assert_array_equal(got.obstacle_ids, want.obstacle_ids)
        np.testing.assert_array_equal(got.regions, want.regions)
        assert not got.p_WC.flags.writeable and not got.v_WC.flags.writeable
    # the port reads the same table as true_spheres_at
    context = sampled.CreateDefaultContext()
    t = (block // 2) * period
    context.SetTime(t)
    port = sampled.true_spheres_output.Eval(context)
    np.testing.assert_array_equal(port.p_WC, sampled.true_spheres_at(t).p_WC)
    assert sampled._table[0] == 0  # noqa: SLF001 - the block of that tick is the one kept


def test_sampled_table_is_used_on_the_grid_only():
    sampled = HumanBodies(HUMANS, None, people=PEOPLE, sample_period=1e-3)
    assert sampled._sampled_spheres(0.25) is not None  # noqa: SLF001
    for t in (0.2505, 1.0 / 30.0, -1e-3):  # off the grid, or before it: evaluated directly
        assert sampled._sampled_spheres(t) is None  # noqa: SLF001
        np.testing.assert_array_equal(sampled.true_spheres_at(t).p_WC,
                                      sampled._snapshot_at(t).spheres.p_WC)  # noqa: SLF001
    assert HumanBodies(HUMANS, None)._sampled_spheres(0.25) is None  # noqa: SLF001
    for t in (math.inf, math.nan):  # as without a table: a set whose stamp is a problem
        assert sampled._sampled_spheres(t) is None  # noqa: SLF001
        assert any("stamp" in p for p in sampled.true_spheres_at(t).problems())


def test_sampled_table_with_a_non_finite_value_falls_back_to_the_direct_evaluation():
    sampled = HumanBodies([], None, people=PEOPLE, sample_period=1e-3)
    model = sampled.person_models[0]

    def corrupt(times, p_out, v_out=None):
        p_out[...] = np.nan
        if v_out is not None:
            v_out[...] = 0.0
    model.spheres_into = corrupt
    spheres = sampled.true_spheres_at(0.1)
    assert np.isfinite(spheres.p_WC).all()  # the direct evaluation, not the table
    np.testing.assert_array_equal(spheres.p_WC, sampled._snapshot_at(0.1).spheres.p_WC)  # noqa: SLF001


@pytest.mark.parametrize("period", [0.0, -1e-3, math.inf, math.nan])
def test_sampled_table_period_validation(period):
    with pytest.raises(ValueError, match="sample_period"):
        HumanBodies(HUMANS, None, sample_period=period)
