"""The world from the scenario's directives, and the controller's own plant (world.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from drake_safety.diagram import ControllerPlant, MakeSafetySimulation, WorldPlant
from drake_safety.scenario import LoadScenario, ScenarioError
from drake_safety.world import AddWorld, MakeControllerPlant, RootBody, WorldError

PLANAR = "package://drake_safety/planar_3dof.sdf"

FLOATING_BOX = """<?xml version="1.0"?>
<sdf version="1.9"><model name="box"><link name="box_link">
  <inertial><mass>1</mass><inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.01</izz>
  <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>
  <collision name="c"><geometry><box><size>0.1 0.1 0.1</size></box></geometry></collision>
</link></model></sdf>
"""


def _planar_without_weld(tmp_path) -> str:
    """The planar arm's SDFormat with its world weld removed: a floating root."""
    from drake_safety.resources import resolve_package_url

    text = resolve_package_url(PLANAR).read_text()
    start = text.index('<joint name="world_weld"')
    end = text.index("</joint>", start) + len("</joint>")
    path = tmp_path / "floating_planar.sdf"
    path.write_text(text[:start] + text[end:])
    return str(path)


def test_a_floating_root_is_welded_at_the_origin(tmp_path):
    plant = MultibodyPlant(0.0)
    arm = AddWorld(plant, _planar_without_weld(tmp_path), [])
    plant.Finalize()
    assert plant.num_positions() == 3  # no 7 floating-base positions
    X_WB = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(),
                                     plant.GetBodyByName("base", arm))
    assert np.allclose(X_WB.GetAsMatrix4(), np.eye(4))


def test_a_self_welded_model_has_no_root_to_weld():
    plant = MultibodyPlant(0.0)
    arm = AddWorld(plant, PLANAR, [])
    assert RootBody(plant, arm) is None  # world_weld holds its base


def test_directives_weld_the_arm_and_the_controller_plant_follows(tmp_path):
    url = _planar_without_weld(tmp_path)
    scenario = LoadScenario("planar_pass", overrides=[
        f"robot.model_url={url}", "robot.model_name=planar_3dof",
        "directives=[{add_weld: {parent: world, child: planar_3dof::base, "
        "X_PC: {translation: [0.5, 0.2, 0.3], rotation: !Rpy {deg: [0, 0, 90]}}}}]"])
    diagram = MakeSafetySimulation(scenario)
    world = WorldPlant(diagram)
    controller = ControllerPlant(diagram)
    assert controller is not world
    assert controller.time_step() == 0.0 and world.time_step() > 0
    q = np.array([0.3, -0.4, 0.5])
    poses = []
    for plant in (world, controller):
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, q)
        poses.append(plant.EvalBodyPoseInWorld(context, plant.GetBodyByName("link3"))
                     .GetAsMatrix4())
    np.testing.assert_allclose(poses[0], poses[1], atol=1e-12)
    base = world.EvalBodyPoseInWorld(world.CreateDefaultContext(), world.GetBodyByName("base"))
    np.testing.assert_allclose(base.translation(), [0.5, 0.2, 0.3])
    np.testing.assert_allclose(base.rotation().matrix() @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_the_world_may_hold_more_than_the_controller_plant(tmp_path):
    box = tmp_path / "box.sdf"
    box.write_text(FLOATING_BOX)
    scenario = LoadScenario("planar_pass", overrides=[
        f"directives=[{{add_model: {{name: box, file: \"file://{box}\"}}}}, "
        "{add_weld: {parent: world, child: box::box_link, X_PC: {translation: [2, 0, 0]}}}]"])
    diagram = MakeSafetySimulation(scenario)
    world = WorldPlant(diagram)
    assert world.HasModelInstanceNamed("box")
    assert not ControllerPlant(diagram).HasModelInstanceNamed("box")
    # The controller's model carries the arm's mass only: the box does not change tau_g.
    assert world.num_bodies() == ControllerPlant(diagram).num_bodies() + 1


def test_a_free_body_in_the_world_is_refused(tmp_path):
    box = tmp_path / "box.sdf"
    box.write_text(FLOATING_BOX)
    scenario = LoadScenario("planar_pass", overrides=[
        f"directives=[{{add_model: {{name: box, file: \"file://{box}\"}}}}]"])
    with pytest.raises(ScenarioError, match="only the arm may move.*box"):
        MakeSafetySimulation(scenario)


def test_a_second_moving_arm_is_refused():
    with pytest.raises(ScenarioError, match="only the arm may move.*other"):
        MakeSafetySimulation(LoadScenario("planar_pass", overrides=[
            "directives=[{add_model: {name: other, file: " + PLANAR + "}}]"]))


def test_bad_directives_name_the_field():
    with pytest.raises(ScenarioError, match="directives"):
        MakeSafetySimulation(LoadScenario("planar_pass", overrides=[
            "directives=[{add_weld: {parent: world, child: nope::base}}]"]))


def test_controller_model_mismatch_is_allowed_but_joints_must_agree(tmp_path):
    from drake_safety.resources import resolve_package_url

    heavy = tmp_path / "heavy.sdf"
    heavy.write_text(resolve_package_url(PLANAR).read_text()
                     .replace("<mass>1</mass>", "<mass>1.3</mass>"))
    assert heavy.read_text() != resolve_package_url(PLANAR).read_text()
    diagram = MakeSafetySimulation(LoadScenario("planar_pass", overrides=[
        f"robot.controller_model_url={heavy}"]))
    world = WorldPlant(diagram)
    controller = ControllerPlant(diagram)
    masses = [sum(p.GetBodyByName(f"link{i}").default_mass() for i in (1, 2, 3))
              for p in (world, controller)]
    assert masses[1] == pytest.approx(masses[0] + 0.3)

    plant = MultibodyPlant(0.001)
    arm = AddWorld(plant, PLANAR, [])
    plant.Finalize()
    box = tmp_path / "box.sdf"
    box.write_text(FLOATING_BOX)
    with pytest.raises(WorldError, match="root body 'box_link'"):
        MakeControllerPlant(plant, arm, str(box))


def test_world_pose_of_a_welded_base_is_kept():
    plant = MultibodyPlant(0.0)
    arm = AddWorld(plant, PLANAR, [])
    plant.Finalize()
    controller = MakeControllerPlant(plant, arm, PLANAR)
    assert isinstance(controller.EvalBodyPoseInWorld(
        controller.CreateDefaultContext(), controller.GetBodyByName("base")), RigidTransform)


def test_actuators_out_of_joint_order_are_refused(tmp_path):
    """The PID's torques are in joint order; an arm whose actuators are declared in another
    order would put each joint's torque on another joint."""
    from drake_safety.resources import resolve_package_url

    text = resolve_package_url(PLANAR).read_text()
    # Declare joint3 (with its link) before joint1: actuators follow declaration order.
    start = text.index('    <joint name="joint1"')
    j3 = text.index('    <joint name="joint3"')
    tail_end = text.index("  </model>")
    swapped = text[:start] + text[j3:tail_end] + text[start:j3] + text[tail_end:]
    path = tmp_path / "swapped.sdf"
    path.write_text(swapped)
    plant = MultibodyPlant(0.001)
    arm = AddWorld(plant, str(path), [])
    plant.Finalize()
    B = plant.MakeActuationMatrix()
    assert not np.array_equal(B, np.eye(3)), "the model's actuators did not change order"
    with pytest.raises(WorldError, match="in joint order"):
        MakeControllerPlant(plant, arm, str(path))


def test_a_package_url_without_a_file_names_the_field():
    with pytest.raises(ScenarioError, match="robot.model_url 'package://drake_safety/'"):
        MakeSafetySimulation(LoadScenario("planar_pass", overrides=[
            "robot.model_url=package://drake_safety/"]))
