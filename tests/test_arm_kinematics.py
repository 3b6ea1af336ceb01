"""The compiled kinematics (core/chain.py via arm_kinematics.py) against Drake's own.

Link poses and point Jacobians at random configurations must equal MultibodyPlant's
``EvalBodyPoseInWorld`` and ``CalcJacobianTranslationalVelocity`` to 1e-12, for the planar arm,
the CRS A460, a generated 24-joint chain and a hand-built tree with offset joint frames, a
prismatic joint, a weld and a branch. DangerEvaluation gives the same reports with and without
them.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    BallRpyJoint,
    FixedOffsetFrame,
    JacobianWrtVariable,
    PrismaticJoint,
    RevoluteJoint,
    SpatialInertia,
    UnitInertia,
    WeldJoint,
)

from drake_safety.arm_kinematics import ArmKinematics, UnsupportedArmError
from drake_safety.bodies.chain_model import WriteChainSdf
from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.core.danger import TABLE2
from drake_safety.core.spheres import SphereSet
from drake_safety.danger_evaluation import DangerEvaluation
from drake_safety.resources import AddDrakeSafetyPackage


def _load(url=None, path=None, weld=None):
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    (instance,) = parser.AddModels(url=url) if url else parser.AddModels(str(path))
    if weld:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(weld, instance),
                         RigidTransform(RollPitchYaw(0.1, -0.2, 0.3), [0.2, -0.1, 0.75]))
    plant.Finalize()
    return plant


def _inertia():
    return SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))


def _tree_plant(extra_joint=None):
    """world -weld(offset)-> base -revolute(x-ish axis, offset F)-> a -prismatic-> b,
    and a -revolute-> c (a branch); frames F and M offset from the bodies."""
    plant = MultibodyPlant(0.0)
    base, a, b, c = (plant.AddRigidBody(name, _inertia()) for name in ("base", "a", "b", "c"))
    plant.AddJoint(WeldJoint("weld", plant.world_frame(), base.body_frame(),
                             RigidTransform(RollPitchYaw(0.3, 0.0, -0.5), [0.1, 0.2, 0.3])))

    def frames(parent, child, X_PF, X_CM):
        F = plant.AddFrame(FixedOffsetFrame(f"{child.name()}_F", parent.body_frame(), X_PF))
        M = plant.AddFrame(FixedOffsetFrame(f"{child.name()}_M", child.body_frame(), X_CM))
        return F, M

    F, M = frames(base, a, RigidTransform(RollPitchYaw(0.2, 0.4, 0.1), [0.0, 0.0, 0.4]),
                  RigidTransform(RollPitchYaw(-0.1, 0.0, 0.7), [0.05, 0.0, -0.1]))
    plant.AddJoint(RevoluteJoint("j_a", F, M, np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)))
    F, M = frames(a, b, RigidTransform(RollPitchYaw(0.0, 0.5, 0.0), [0.3, 0.0, 0.0]),
                  RigidTransform([0.0, 0.1, 0.0]))
    plant.AddJoint(PrismaticJoint("j_b", F, M, np.array([0.0, 0.6, 0.8])))
    F, M = frames(a, c, RigidTransform(RollPitchYaw(0.9, 0.0, 0.2), [0.0, 0.25, 0.1]),
                  RigidTransform(RollPitchYaw(0.0, 0.3, 0.0), [0.0, 0.0, 0.05]))
    plant.AddJoint(RevoluteJoint("j_c", F, M, np.array([0.0, 0.0, 1.0])))
    if extra_joint == "ball":
        d = plant.AddRigidBody("d", _inertia())
        plant.AddJoint(BallRpyJoint("j_d", c.body_frame(), d.body_frame()))
    if extra_joint == "free":
        plant.AddRigidBody("loose", _inertia())
    plant.Finalize()
    return plant


def _body_names(plant):
    from pydrake.multibody.tree import BodyIndex

    return [plant.get_body(BodyIndex(i)) for i in range(1, plant.num_bodies())]


def _compare(plant, bodies, samples=50, seed=0):
    kin = ArmKinematics.FromPlant(plant, bodies)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(seed)
    lo = np.maximum(plant.GetPositionLowerLimits(), -2.5)
    hi = np.minimum(plant.GetPositionUpperLimits(), 2.5)
    points = rng.uniform(-0.3, 0.3, size=(len(bodies) * 2, 3))
    body_of_point = np.repeat(np.arange(len(bodies)), 2)
    world = plant.world_frame()
    for _ in range(samples):
        q = rng.uniform(lo, hi)
        plant.SetPositions(context, q)
        kin.update(q)
        for k, body in enumerate(bodies):
            np.testing.assert_allclose(kin.link_poses()[kin.link_of_body[k]],
                                       plant.EvalBodyPoseInWorld(context, body).GetAsMatrix34(),
                                       rtol=0, atol=1e-12)
        p_W = kin.points_in_world(body_of_point, points, np.zeros_like(points))
        J = kin.jacobians(body_of_point, p_W, np.zeros((len(points), 3, plant.num_velocities())))
        for i, b in enumerate(body_of_point):
            frame = bodies[b].body_frame()
            np.testing.assert_allclose(
                p_W[i], plant.CalcPointsPositions(context, frame, points[i].reshape(3, 1),
                                                  world).ravel(), rtol=0, atol=1e-12)
            np.testing.assert_allclose(J[i], plant.CalcJacobianTranslationalVelocity(
                context, JacobianWrtVariable.kV, frame, points[i].reshape(3, 1), world, world),
                rtol=0, atol=1e-12)
    return kin


def test_planar_arm_matches_drake():
    plant = _load(url="package://drake_safety/planar_3dof.sdf")
    _compare(plant, _body_names(plant))


def test_crs_a460_on_a_tilted_pedestal_matches_drake():
    plant = _load(url="package://drake_safety/crs_a460.sdf", weld="base")
    kin = _compare(plant, [plant.GetBodyByName(f"link{k}") for k in range(1, 7)])
    assert kin.model.num_links == 7  # the base, welded, and six links


def test_a_24_joint_chain_matches_drake(tmp_path):
    plant = _load(path=WriteChainSdf(tmp_path / "c.sdf", 24), weld="base")
    _compare(plant, [plant.GetBodyByName(f"link{k}") for k in (3, 12, 24)], samples=20)


def test_a_tree_with_offset_frames_a_prismatic_joint_and_a_branch_matches_drake():
    plant = _tree_plant()
    kin = _compare(plant, [plant.GetBodyByName(n) for n in ("b", "c", "a")])
    # only the bodies' own chains: c is not moved by the prismatic joint of b
    links = {n: kin.link_of_body[k] for k, n in enumerate(("b", "c", "a"))}
    assert not kin.model.ancestor[links["c"], links["b"]]
    assert kin.model.ancestor[links["b"], links["a"]]


@pytest.mark.parametrize("extra", ["ball", "free"])
def test_joints_it_does_not_model_are_refused(extra):
    plant = _tree_plant(extra)
    body = plant.GetBodyByName("d" if extra == "ball" else "loose")
    with pytest.raises(UnsupportedArmError):
        ArmKinematics.FromPlant(plant, [body])


def test_a_reversed_joint_and_the_world_body_are_refused():
    """A body that is the child of two joints (a joint written from the outboard body) and the
    world body are refused with UnsupportedArmError, so DangerEvaluation falls back."""
    plant = MultibodyPlant(0.0)
    a, b = (plant.AddRigidBody(name, _inertia()) for name in ("a", "b"))
    plant.AddJoint(RevoluteJoint("j_a", plant.world_frame(), a.body_frame(), [0.0, 0.0, 1.0]))
    plant.AddJoint(RevoluteJoint("j_ba", b.body_frame(), a.body_frame(), [0.0, 1.0, 0.0]))
    plant.Finalize()
    with pytest.raises(UnsupportedArmError, match="child of two joints"):
        ArmKinematics.FromPlant(plant, [b])
    tree = _tree_plant()
    with pytest.raises(UnsupportedArmError, match="world"):
        ArmKinematics.FromPlant(tree, [tree.world_body()])


def test_danger_evaluation_is_the_same_with_drakes_per_body_calls():
    """The compiled path and Drake's per-body path give the same reports (to rounding)."""
    plant = _load(url="package://drake_safety/crs_a460.sdf", weld="base")
    spheres = LoadRobotSpheres("package://drake_safety/crs_a460.spheres.yaml")
    fast = DangerEvaluation(plant, spheres, TABLE2, 6.0)
    slow = DangerEvaluation(plant, spheres, TABLE2, 6.0)
    assert fast.kinematics is not None
    slow.kinematics = None
    rng = np.random.default_rng(3)
    for _ in range(30):
        q = rng.uniform(-1.5, 1.5, 6)
        v = rng.uniform(-1.0, 1.0, 6)
        centres = fast.robot_sphere_centres(q)
        np.testing.assert_allclose(centres, slow.robot_sphere_centres(q), atol=1e-12)
        # obstacles 0.2-0.6 m from random robot spheres, moving
        k = rng.integers(0, len(centres), 8)
        p = centres[k] + rng.normal(size=(8, 3)) * 0.3
        obstacles = SphereSet(p, np.full(8, 0.08), rng.normal(size=(8, 3)) * 0.3,
                              np.arange(8) % 2, 0.0)
        a, Ma = fast.evaluate(q, v, obstacles, with_mass_matrix=True)
        b, Mb = slow.evaluate(q, v, obstacles, with_mass_matrix=True)
        assert len(a) == len(b) > 0
        np.testing.assert_array_equal(a.link, b.link)
        np.testing.assert_array_equal(a.obstacle, b.obstacle)
        np.testing.assert_allclose(Ma, Mb, rtol=0, atol=1e-12)
        for field in ("distance", "approach_velocity", "effective_mass", "di",
                      "distance_gradient", "p_robot"):
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=1e-9,
                                       atol=1e-12, err_msg=field)
