"""The CRS A460 model (models/crs_a460.sdf) and the table (models/table.sdf)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.bodies.sphere_generation import LoadWeldedModel
from drake_safety.resources import AddDrakeSafetyPackage, models_dir

URL = "package://drake_safety/crs_a460.sdf"
TABLE_URL = "package://drake_safety/table.sdf"
JOINTS = tuple(f"joint{i}" for i in range(1, 7))
LINKS = tuple(f"link{i}" for i in range(1, 7))
DEG = np.pi / 180.0
# The numbers documented in the SDF's header.
LOWER = -np.array([175, 90, 110, 180, 105, 180]) * DEG
VELOCITY = np.array([3.0, 3.0, 3.0, 5.0, 5.0, 6.0])
EFFORT = np.array([60.0, 120.0, 60.0, 15.0, 15.0, 8.0])
AXES = ((0, 0, 1), (0, 1, 0), (0, 1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1))
REFLECTED = np.array([0.2, 0.2, 0.2, 0.08, 0.08, 0.08])
SHOULDER_HEIGHT, UPPER_ARM, FOREARM, WRIST_TO_FLANGE = 0.33, 0.305, 0.33, 0.076
REACH = UPPER_ARM + FOREARM + WRIST_TO_FLANGE
PAYLOAD = 2.0
TABLE_AT = RigidTransform([0.65, 0.0, -0.02])


def _arm(payload=0.0, weld=True):
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    (model,) = parser.AddModels(url=URL)
    if weld:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", model))
    if payload:
        body = plant.AddRigidBody("payload", model,
                                  SpatialInertia.SolidSphereWithMass(payload, 0.01))
        plant.WeldFrames(plant.GetFrameByName("tool", model), body.body_frame())
    plant.Finalize()
    return plant, model


@pytest.fixture(scope="module")
def arm():
    return _arm()


def test_files_ship_with_the_package():
    for name in ("crs_a460.sdf", "crs_a460.spheres.yaml", "table.sdf"):
        assert (models_dir() / name).is_file()


def test_joints_limits_and_drives(arm):
    plant, model = arm
    assert plant.GetModelInstanceName(model) == "crs_a460"
    assert plant.num_positions() == plant.num_velocities() == plant.num_actuators() == 6
    for name, axis in zip(JOINTS, AXES, strict=True):
        joint = plant.GetJointByName(name, model)
        assert joint.type_name() == "revolute"
        np.testing.assert_allclose(joint.revolute_axis(), axis)
        assert joint.default_damping() == pytest.approx(0.1)
    np.testing.assert_allclose(plant.GetPositionLowerLimits(), LOWER, atol=1e-12)
    np.testing.assert_allclose(plant.GetPositionUpperLimits(), -LOWER, atol=1e-12)
    np.testing.assert_allclose(plant.GetVelocityUpperLimits(), VELOCITY)
    np.testing.assert_allclose(plant.GetVelocityLowerLimits(), -VELOCITY)
    np.testing.assert_allclose(plant.GetEffortUpperLimits(), EFFORT)
    reflected = [plant.GetJointActuatorByName(name, model).default_reflected_inertia()
                 for name in JOINTS]
    np.testing.assert_allclose(reflected, REFLECTED)


def test_mass_and_root(arm):
    plant, model = arm
    masses = {plant.get_body(b).name(): plant.get_body(b).default_mass()
              for b in plant.GetBodyIndices(model)}
    assert sum(masses.values()) == pytest.approx(30.0)
    assert masses["base"] == pytest.approx(12.0)
    assert sum(masses[n] for n in LINKS) == pytest.approx(18.0)
    # The SDF does not weld the base: loaded alone it floats (a 7-position free joint).
    floating, _ = _arm(weld=False)
    assert floating.num_positions() == 6 + 7
    assert floating.GetBodyByName("base").is_floating_base_body()


def test_upright_at_zero_and_reach(arm):
    plant, model = arm
    context = plant.CreateDefaultContext()
    tool = plant.GetFrameByName("tool", model)
    assert tool.body().name() == "link6"
    p_W_tool = tool.CalcPoseInWorld(context).translation()
    np.testing.assert_allclose(p_W_tool, [0, 0, SHOULDER_HEIGHT + REACH], atol=1e-12)
    for name in LINKS:  # all link frames stacked on the z axis, parallel to the world
        X_WB = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(name, model))
        np.testing.assert_allclose(X_WB.translation()[:2], 0.0, atol=1e-12)
        np.testing.assert_allclose(X_WB.rotation().matrix(), np.eye(3), atol=1e-12)
    # Shoulder at +90 deg: stretched horizontally towards +x, the full reach.
    plant.SetPositions(context, [0, np.pi / 2, 0, 0, 0, 0])
    np.testing.assert_allclose(tool.CalcPoseInWorld(context).translation(),
                               [REACH, 0, SHOULDER_HEIGHT], atol=1e-12)
    # Elbow at +90 deg from upright: the forearm points towards +x.
    plant.SetPositions(context, [0, 0, np.pi / 2, 0, 0, 0])
    np.testing.assert_allclose(tool.CalcPoseInWorld(context).translation(),
                               [FOREARM + WRIST_TO_FLANGE, 0, SHOULDER_HEIGHT + UPPER_ARM],
                               atol=1e-12)
    rng = np.random.default_rng(3)
    shoulder = np.array([0, 0, SHOULDER_HEIGHT])
    for _ in range(300):
        plant.SetPositions(context, rng.uniform(LOWER, -LOWER))
        distance = np.linalg.norm(tool.CalcPoseInWorld(context).translation() - shoulder)
        assert distance <= REACH + 1e-12


def test_wrist_singularity_at_q5_zero(arm):
    plant, model = arm
    context = plant.CreateDefaultContext()
    tool = plant.GetFrameByName("tool", model)

    def rank(q):
        plant.SetPositions(context, q)
        J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, tool,
                                              np.zeros(3), plant.world_frame(),
                                              plant.world_frame())
        return np.linalg.matrix_rank(J, tol=1e-9)

    assert rank([0.3, 0.4, 0.8, 0.2, 0.0, 0.1]) == 5
    assert rank([0.3, 0.4, 0.8, 0.2, 0.6, 0.1]) == 6
    assert rank([0.3, 0.4, 0.0, 0.2, 0.6, 0.1]) == 5  # the stretched elbow


def test_gravity_within_effort_limits_with_payload():
    plant, _ = _arm(payload=PAYLOAD)
    bare, _ = _arm()
    context, bare_context = plant.CreateDefaultContext(), bare.CreateDefaultContext()
    grid = [np.linspace(-np.pi / 2, np.pi / 2, 9), np.linspace(-1.9, 1.9, 9),
            np.linspace(-np.pi, np.pi, 5), np.linspace(-1.8, 1.8, 7)]
    worst, worst_bare = np.zeros(6), np.zeros(6)
    for q2, q3, q4, q5 in itertools.product(*grid):
        q = [0.4, q2, q3, q4, q5, 0.7]
        plant.SetPositions(context, q)
        bare.SetPositions(bare_context, q)
        worst = np.maximum(worst, np.abs(plant.CalcGravityGeneralizedForces(context)))
        worst_bare = np.maximum(worst_bare,
                                np.abs(bare.CalcGravityGeneralizedForces(bare_context)))
    # The documented worst cases (arm stretched horizontally), reached on the grid.
    np.testing.assert_allclose(worst_bare[1:3], [35.5387, 10.1063], rtol=1e-4)
    np.testing.assert_allclose(worst[1:3], [49.4885, 18.0720], rtol=1e-4)
    assert worst_bare[4] == pytest.approx(0.247212, rel=1e-4)
    assert worst[0] < 1e-9 and worst[5] < 1e-9
    assert np.all(worst <= EFFORT / 2.4)  # margin >= 2.4 with the 2 kg payload
    assert np.all(worst_bare <= EFFORT / 3.3)


def test_mass_matrix_diagonal_bound(arm):
    plant, _ = arm
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(11)
    smallest = np.full(6, np.inf)
    for _ in range(500):
        plant.SetPositions(context, rng.uniform(LOWER, -LOWER))
        smallest = np.minimum(smallest, np.diag(plant.CalcMassMatrix(context)))
    assert np.all(smallest >= REFLECTED)
    assert smallest.min() >= 0.08
    # kd * dt / M_jj < 0.5 at dt = 1 ms for kd up to 40 N m s/rad.
    assert np.all(40.0 * 1e-3 / smallest < 0.5)


def test_sphere_file_names_the_links():
    _, plant, _, (model,) = LoadWeldedModel(URL)
    spheres = LoadRobotSpheres("package://drake_safety/crs_a460.spheres.yaml")
    assert spheres.model_name == "crs_a460"
    assert spheres.body_names == LINKS
    for name in spheres.body_names:
        assert plant.GetCollisionGeometriesForBody(plant.GetBodyByName(name, model))
    assert spheres.num_spheres <= 40


def test_table_loads_and_its_top_is_where_documented():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    (table,) = parser.AddModels(url=TABLE_URL)
    top = plant.GetBodyByName("table_top", table)
    plant.WeldFrames(plant.world_frame(), top.body_frame(), TABLE_AT)
    plant.Finalize()
    assert plant.num_positions() == 0
    assert top.default_mass() == pytest.approx(26.0)
    inspector = scene_graph.model_inspector()
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    top_box = None
    geometry_ids = plant.GetCollisionGeometriesForBody(top)
    assert len(geometry_ids) == 5
    for geometry_id in geometry_ids:
        shape = inspector.GetShape(geometry_id)
        assert isinstance(shape, Box)
        X_WG = TABLE_AT @ inspector.GetPoseInFrame(geometry_id)
        half = 0.5 * shape.size()
        corners = np.array([X_WG.multiply(half * np.array(s))
                            for s in itertools.product((-1, 1), repeat=3)])
        lo, hi = np.minimum(lo, corners.min(0)), np.maximum(hi, corners.max(0))
        if inspector.GetName(geometry_id).endswith("top_collision"):
            top_box = (corners.min(0), corners.max(0))
    assert top_box is not None
    np.testing.assert_allclose(top_box[0], [0.25, -0.6, -0.06], atol=1e-12)
    np.testing.assert_allclose(top_box[1], [1.05, 0.6, -0.02], atol=1e-12)
    np.testing.assert_allclose(lo, [0.25, -0.6, -0.75], atol=1e-12)  # legs reach the floor
    np.testing.assert_allclose(hi, [1.05, 0.6, -0.02], atol=1e-12)
    assert len(plant.GetVisualGeometriesForBody(top)) == 5
