"""The planar 3-DoF model, its sphere sets, and the resource helpers."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import Capsule, ProximityProperties, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import PackageMap, Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from drake_safety.bodies.robot_spheres import LoadRobotSpheres, RobotSpheres
from drake_safety.resources import (
    AddDrakeSafetyPackage,
    diagrams_dir,
    models_dir,
    resolve_scenario_path,
)

SDF_URL = "package://drake_safety/planar_3dof.sdf"
SPHERES_URL = "package://drake_safety/planar_3dof.spheres.yaml"
LINKS = ("link1", "link2", "link3")
LINK_LENGTH = 0.4
CAPSULE_RADIUS = 0.04


def _load_plant(time_step=1e-3):
    plant = MultibodyPlant(time_step)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    (model,) = parser.AddModels(url=SDF_URL)
    plant.Finalize()
    return plant, model


@pytest.fixture(scope="module")
def plant_and_model():
    return _load_plant()


@pytest.fixture(scope="module")
def spheres():
    return LoadRobotSpheres(SPHERES_URL)


# ---------------------------------------------------------------- the model


def test_resources_dirs_hold_the_files():
    assert (models_dir() / "package.xml").is_file()
    assert (models_dir() / "planar_3dof.sdf").is_file()
    assert (models_dir() / "planar_3dof.spheres.yaml").is_file()
    assert diagrams_dir().is_dir()


def test_add_package_is_idempotent_and_accepts_package_map():
    package_map = PackageMap.MakeEmpty()
    AddDrakeSafetyPackage(package_map)
    AddDrakeSafetyPackage(package_map)
    assert package_map.Contains("drake_safety")
    assert package_map.GetPath("drake_safety") == str(models_dir())
    with pytest.raises(TypeError):
        AddDrakeSafetyPackage(object())


def test_package_xml_is_found_by_drake():
    package_map = PackageMap.MakeEmpty()
    package_map.PopulateFromFolder(str(models_dir()))
    assert package_map.Contains("drake_safety")


def test_model_sizes_and_names(plant_and_model):
    plant, model = plant_and_model
    assert plant.GetModelInstanceName(model) == "planar_3dof"
    assert plant.num_positions() == 3
    assert plant.num_velocities() == 3
    assert plant.num_actuators() == 3
    for name in ("joint1", "joint2", "joint3"):
        joint = plant.GetJointByName(name, model)
        np.testing.assert_allclose(joint.revolute_axis(), [0.0, -1.0, 0.0])
        assert joint.default_damping() == pytest.approx(0.1)
    base = plant.GetBodyByName("base", model)
    # Welded to the world at the origin: not floating, no positions of its own.
    assert not base.is_floating_base_body()
    masses = [plant.GetBodyByName(n, model).default_mass() for n in LINKS]
    np.testing.assert_allclose(masses, [2.0, 1.5, 1.0])


@pytest.mark.parametrize(
    "q, p_W_tip",
    [
        ([0.0, 0.0, 0.0], [1.2, 0.0, 0.0]),
        ([np.pi / 2, 0.0, 0.0], [0.0, 0.0, 1.2]),
        ([0.0, np.pi / 2, 0.0], [0.4, 0.0, 0.8]),
        ([np.pi / 2, -np.pi / 2, np.pi / 2], [0.4, 0.0, 0.8]),
    ],
)
def test_tip_position(plant_and_model, q, p_W_tip):
    plant, model = plant_and_model
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    frame = plant.GetBodyByName("link3", model).body_frame()
    p = plant.CalcPointsPositions(context, frame, [LINK_LENGTH, 0.0, 0.0], plant.world_frame())
    np.testing.assert_allclose(p.ravel(), p_W_tip, atol=1e-12)


def test_joints_at_chain_positions(plant_and_model):
    plant, model = plant_and_model
    context = plant.CreateDefaultContext()
    for k, name in enumerate(LINKS):
        X_WB = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(name, model))
        np.testing.assert_allclose(X_WB.translation(), [LINK_LENGTH * k, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(X_WB.rotation().matrix(), np.eye(3), atol=1e-12)


def test_limits(plant_and_model):
    plant, _ = plant_and_model
    np.testing.assert_allclose(plant.GetPositionLowerLimits(), [-np.pi, -2.6, -2.6])
    np.testing.assert_allclose(plant.GetPositionUpperLimits(), [np.pi, 2.6, 2.6])
    np.testing.assert_allclose(plant.GetVelocityLowerLimits(), [-2.0] * 3)
    np.testing.assert_allclose(plant.GetVelocityUpperLimits(), [2.0] * 3)
    np.testing.assert_allclose(plant.GetEffortUpperLimits(), [60.0, 30.0, 12.0])


def test_effort_limits_hold_stretched_arm_with_margin(plant_and_model):
    plant, _ = plant_and_model
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, [0.0, 0.0, 0.0])  # the worst case: horizontal, stretched out
    tau_g = plant.CalcGravityGeneralizedForces(context)
    g = 9.81
    expected = -g * np.array([
        2.0 * 0.2 + 1.5 * 0.6 + 1.0 * 1.0,
        1.5 * 0.2 + 1.0 * 0.6,
        1.0 * 0.2,
    ])
    np.testing.assert_allclose(tau_g, expected, rtol=1e-9)
    assert np.all(np.abs(tau_g) < 0.5 * plant.GetEffortUpperLimits())


# ---------------------------------------------------------------- sphere sets


def test_sphere_file_matches_model(plant_and_model, spheres):
    plant, model = plant_and_model
    assert spheres.model_name == plant.GetModelInstanceName(model)
    assert spheres.body_names == LINKS
    for name in spheres.body_names:
        plant.GetBodyByName(name, model)  # throws if unknown
    for k in range(len(LINKS)):
        assert np.count_nonzero(spheres.link_of_sphere == k) == 5
    assert not spheres.p_BS.flags.writeable
    assert not spheres.radii.flags.writeable
    assert not spheres.link_of_sphere.flags.writeable


def _capsule_segments(plant, model, scene_graph_inspector):
    """Per link: (p_BA, p_BB, radius) of its single capsule collision geometry."""
    out = {}
    for name in LINKS:
        body = plant.GetBodyByName(name, model)
        (geometry_id,) = plant.GetCollisionGeometriesForBody(body)
        shape = scene_graph_inspector.GetShape(geometry_id)
        assert isinstance(shape, Capsule)
        X_BG = scene_graph_inspector.GetPoseInFrame(geometry_id)
        half = np.array([0.0, 0.0, shape.length() / 2])
        out[name] = (X_BG.multiply(-half), X_BG.multiply(half), shape.radius(), geometry_id)
    return out


def _distance_to_segment(p, a, b):
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def test_spheres_do_not_stick_out_too_far(spheres):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    (model,) = parser.AddModels(url=SDF_URL)
    plant.Finalize()
    capsules = _capsule_segments(plant, model, scene_graph.model_inspector())
    for name in spheres.body_names:
        a, b, r, _ = capsules[name]
        np.testing.assert_allclose([a, b], [[0, 0, 0], [LINK_LENGTH, 0, 0]], atol=1e-12)
        assert r == pytest.approx(CAPSULE_RADIUS)
        idx = spheres.sphere_indices(name)
        # The farthest point of sphere S from the capsule is |c - segment| + R - r outside it.
        protrusion = _distance_to_segment(spheres.p_BS[idx], a, b) + spheres.radii[idx] - r
        assert np.max(protrusion) <= 0.03, (name, protrusion)
        # Analytic envelopment of the capsule's axis segment by consecutive spheres: every point of
        # the capsule within the slab between two centres is inside one of the two spheres.
        centres = spheres.p_BS[idx]
        order = np.argsort(centres @ (b - a))
        c, R = centres[order], spheres.radii[idx][order]
        np.testing.assert_allclose([c[0], c[-1]], [a, b], atol=1e-12)
        gaps = np.linalg.norm(np.diff(c, axis=0), axis=1)
        assert np.all(np.minimum(R[:-1], R[1:]) >= np.sqrt(r**2 + (gaps / 2) ** 2))
        assert R[0] >= r and R[-1] >= r  # the hemispherical end caps


def _build_envelopment_diagram(obstacle_radii):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    (model,) = parser.AddModels(url=SDF_URL)
    obstacle_model = plant.AddModelInstance("obstacles")
    obstacles = []
    for i, r_obs in enumerate(obstacle_radii):
        body = plant.AddRigidBody(
            f"obstacle{i}", obstacle_model, SpatialInertia.SolidSphereWithMass(1.0, r_obs))
        geometry_id = plant.RegisterCollisionGeometry(
            body, RigidTransform(), Sphere(r_obs), f"obstacle{i}", ProximityProperties())
        obstacles.append((body, geometry_id, r_obs))
    plant.Finalize()
    diagram = builder.Build()
    return diagram, plant, scene_graph, model, obstacles


def _sample_distances(spheres, radii_scale=1.0, num_configs=60, seed=1234):
    """Random (configuration, obstacle) samples.

    Returns:
        (exact, analytic, d_spheres): per (configuration, link, obstacle) sample, Drake's exact
        signed distance capsule-obstacle, the same computed analytically, and the sphere-set
        distance min over the link's spheres S of |p_WS - p_WO| - R_S - r_O.
    """
    rng = np.random.default_rng(seed)
    obstacle_radii = rng.uniform(0.005, 0.3, size=6)
    diagram, plant, scene_graph, model, obstacles = _build_envelopment_diagram(obstacle_radii)
    capsules = _capsule_segments(plant, model, scene_graph.model_inspector())
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    sg_context = scene_graph.GetMyContextFromRoot(context)
    radii = spheres.radii * radii_scale
    joints = [plant.GetJointByName(f"joint{k}", model) for k in (1, 2, 3)]
    lower = [joint.position_lower_limit() for joint in joints]
    upper = [joint.position_upper_limit() for joint in joints]
    exact, analytic, d_spheres = [], [], []
    for _ in range(num_configs):
        q = rng.uniform(lower, upper)
        for joint, qk in zip(joints, q, strict=True):
            joint.set_angle(plant_context, qk)
        X_W = {n: plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName(n, model))
               for n in LINKS}
        # Place each obstacle near a random point of a random link's surface (so the distances
        # are small, positive or negative), or uniformly in the workspace.
        for body, _, r_obs in obstacles:
            if rng.uniform() < 0.8:
                name = LINKS[rng.integers(3)]
                a, b, r, _ = capsules[name]
                p_B = a + rng.uniform(-0.1, 1.1) * (b - a)
                direction = rng.normal(size=3)
                direction /= np.linalg.norm(direction)
                offset = r + r_obs + rng.uniform(-0.05, 0.1)
                p_W = X_W[name].multiply(p_B) + offset * direction
            else:
                p_W = rng.uniform([-1.5, -0.5, -1.5], [1.5, 0.5, 1.5])
            plant.SetFreeBodyPose(plant_context, body, RigidTransform(p_W))
        query = scene_graph.get_query_output_port().Eval(sg_context)
        for k, name in enumerate(spheres.body_names):
            idx = np.flatnonzero(spheres.link_of_sphere == k)
            p_WS = X_W[name].multiply(spheres.p_BS[idx].T).T  # (n, 3)
            a, b, r, geometry_id = capsules[name]
            p_WA, p_WB = X_W[name].multiply(a), X_W[name].multiply(b)
            for body, obstacle_id, r_obs in obstacles:
                exact.append(query.ComputeSignedDistancePairClosestPoints(
                    geometry_id, obstacle_id).distance)
                p_WO = plant.EvalBodyPoseInWorld(plant_context, body).translation()
                analytic.append(_distance_to_segment(p_WO, p_WA, p_WB) - r - r_obs)
                d_spheres.append(
                    np.min(np.linalg.norm(p_WS - p_WO, axis=1) - radii[idx] - r_obs))
    return np.array(exact), np.array(analytic), np.array(d_spheres)


def _envelopment_violation(exact, d_spheres):
    """How much the sphere distance exceeds what envelopment guarantees (<= 0 is fine).

    Envelopment (capsule inside the union of spheres) guarantees d_spheres <= exact when the
    shapes are apart (exact >= 0), and d_spheres <= 0 when they touch (exact < 0): a point common
    to obstacle and capsule lies in some robot sphere. It does NOT give d_spheres <= exact inside:
    an obstacle centred on the axis midway between two centres (spacing s) has d_spheres =
    s/2 - R - r_O > exact = -r - r_O. Penetration depth is not preserved, only its sign, which
    is all the danger index needs (d <= 0 is clamped to a floor).
    """
    return d_spheres - np.maximum(exact, 0.0)


def test_spheres_envelop_collision_geometry(spheres):
    exact, analytic, d_spheres = _sample_distances(spheres)
    assert exact.size == 60 * 3 * 6
    # Drake's exact distance is the analytic capsule-sphere distance (also inside).
    np.testing.assert_allclose(exact, analytic, atol=1e-9)
    # The samples exercise both sides of contact, close to the surface.
    assert np.count_nonzero(exact < 0) > 50
    assert np.count_nonzero((exact > 0) & (exact < 0.05)) > 50
    assert np.max(_envelopment_violation(exact, d_spheres)) <= 1e-9
    outside = exact >= 0
    assert np.all(d_spheres[outside] <= exact[outside] + 1e-9)
    assert np.all(d_spheres[~outside] <= 1e-9)
    # Conservative but not absurd: spheres underestimate distance by at most R - r = 0.025 m.
    assert np.max(exact[outside] - d_spheres[outside]) <= 0.025 + 1e-9


def test_envelopment_check_catches_too_small_spheres(spheres):
    # The check is not vacuous: spheres barely bigger than the capsule radius leave gaps.
    exact, _, d_spheres = _sample_distances(
        spheres, radii_scale=0.045 / 0.065, num_configs=20, seed=7)
    assert np.max(_envelopment_violation(exact, d_spheres)) > 1e-3


# ---------------------------------------------------------------- LoadRobotSpheres


GOOD_YAML = """\
model: m
links:
  - body: a
    spheres:
      - {center: [0.0, 0.0, 0.0], radius: 0.1}
      - {center: [0.1, 0.0, 0.0], radius: 0.1}
  - body: b
    spheres:
      - {center: [0.0, 0.2, 0.0], radius: 0.05}
"""


def _write(tmp_path, text, name="spheres.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_load_good_file(tmp_path):
    s = LoadRobotSpheres(_write(tmp_path, GOOD_YAML))
    assert s.body_names == ("a", "b")
    np.testing.assert_array_equal(s.link_of_sphere, [0, 0, 1])
    np.testing.assert_allclose(s.p_BS, [[0, 0, 0], [0.1, 0, 0], [0, 0.2, 0]])
    np.testing.assert_allclose(s.radii, [0.1, 0.1, 0.05])
    assert s.num_spheres == 3
    np.testing.assert_array_equal(s.sphere_indices("b"), [2])
    with pytest.raises(KeyError):
        s.sphere_indices("c")
    with pytest.raises(ValueError):
        s.radii[0] = 1.0


@pytest.mark.parametrize(
    "text, match",
    [
        ("model: m\nlinks: [\n", "malformed YAML"),
        ("- just\n- a list\n", "expected a mapping"),
        (GOOD_YAML + "extra: 1\n", r"unknown key\(s\) \['extra'\]"),
        (GOOD_YAML.replace("body: b", "bdy: b"), r"links\[1\]: unknown key\(s\) \['bdy'\]"),
        (GOOD_YAML.replace("radius: 0.05", "radius: 0.05, colour: red"),
         r"links\[1\] \(body 'b'\)\.spheres\[0\]: unknown key"),
        (GOOD_YAML.replace("model: m\n", ""), r"missing key\(s\) \['model'\]"),
        (GOOD_YAML.replace("radius: 0.05", "radius: -0.05"),
         r"links\[1\] \(body 'b'\)\.spheres\[0\]\.radius must be a finite number > 0"),
        (GOOD_YAML.replace("radius: 0.05", "radius: .nan"), r"radius must be a finite"),
        (GOOD_YAML.replace("radius: 0.05", "radius: '0.05'"), r"radius must be a finite"),
        (GOOD_YAML.replace("[0.0, 0.2, 0.0]", "[0.0, 0.2]"), r"center must be a list of 3"),
        (GOOD_YAML.replace("body: b", "body: a"), r"links\[1\] \(body 'a'\): duplicate body"),
        (GOOD_YAML.replace("      - {center: [0.0, 0.2, 0.0], radius: 0.05}\n", ""),
         r"spheres must be a non-empty list"),
    ],
)
def test_load_errors_name_file_and_entry(tmp_path, text, match):
    path = _write(tmp_path, text, name="bad_spheres.yaml")
    with pytest.raises(ValueError, match=match) as info:
        LoadRobotSpheres(path)
    assert "bad_spheres.yaml" in str(info.value)


def test_load_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        LoadRobotSpheres(tmp_path / "nope.yaml")
    with pytest.raises(FileNotFoundError):
        LoadRobotSpheres("package://drake_safety/nope.yaml")
    with pytest.raises(ValueError, match="package://other"):
        LoadRobotSpheres("package://other/spheres.yaml")


def test_robot_spheres_validation():
    ok = dict(body_names=("a",), link_of_sphere=[0], p_BS=[[0.0, 0.0, 0.0]], radii=[0.1])
    RobotSpheres(**ok)
    with pytest.raises(ValueError, match="radii"):
        RobotSpheres(**{**ok, "radii": [0.0]})
    with pytest.raises(ValueError, match="p_BS"):
        RobotSpheres(**{**ok, "p_BS": [[0.0, 0.0]]})
    with pytest.raises(ValueError, match="p_BS"):
        RobotSpheres(**{**ok, "p_BS": [[np.inf, 0.0, 0.0]]})
    with pytest.raises(ValueError, match="link_of_sphere"):
        RobotSpheres(**{**ok, "link_of_sphere": [1]})
    with pytest.raises(ValueError, match="duplicate"):
        RobotSpheres(**{**ok, "body_names": ("a", "a")})


# ---------------------------------------------------------------- resolve_scenario_path


def test_resolve_existing_path(tmp_path):
    path = _write(tmp_path, "a: 1\n", name="my_scenario.yaml")
    assert resolve_scenario_path(path) == path
    assert resolve_scenario_path(str(path)) == path


def test_resolve_unknown_name_lists_builtins():
    available = sorted(p.stem for p in diagrams_dir().glob("*.yaml"))
    with pytest.raises(FileNotFoundError, match="no_such_scenario") as info:
        resolve_scenario_path("no_such_scenario")
    message = str(info.value)
    assert "built-in scenarios" in message
    for name in available:
        assert name in message
    if not available:
        assert "(none)" in message
    with pytest.raises(FileNotFoundError):
        resolve_scenario_path("no_such_scenario.yaml")
    with pytest.raises(FileNotFoundError):
        resolve_scenario_path("some/dir/no_such_scenario.yaml")


def test_resolve_builtin_names():
    # Whatever built-in scenarios exist (maybe none yet) resolve by bare name, with or without
    # the .yaml suffix.
    for path in sorted(diagrams_dir().glob("*.yaml")):
        assert resolve_scenario_path(path.stem) == path
        assert resolve_scenario_path(path.name) == path
