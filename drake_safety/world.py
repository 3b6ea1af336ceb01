"""The simulated world and the controller's own model of the arm, both from the scenario.

Kept apart the way RussTedrake/manipulation's ``MakeHardwareStation`` keeps the station apart
from its controllers:

* the **world** plant is what is simulated: the arm of ``robot.model_url`` plus whatever the
  scenario's ``directives`` add (Drake model directives: a table, a tool, a pedestal, welds);
* the **controller plant** is the arm alone, loaded from ``robot.controller_model_url`` (default:
  the same file), welded where the world has the arm's base. Gravity compensation, the PID
  sizing check, the danger evaluations and the safety planner use it, so a user can add a table
  or a gripper to the world, study model mismatch (a controller model with other masses) and,
  later, swap the world for real hardware without touching the controllers.

The arm is always added as the first directive (with or without other directives, so its
model instance is always named the same way), ``add_model: {name: ARM, file: robot.model_url}`` with
ARM = ``robot.model_name`` (default: the file's stem, e.g. ``crs_a460``), so the scenario's own
directives can weld it (``add_weld: {parent: world, child: crs_a460::base, X_PC: ...}``; Drake's
directives only resolve names of models that directives added). An arm whose root body is still
floating after them (a URDF or SDFormat file with no world joint) is welded at the world
origin. Every degree of freedom of the world must be the arm's: a free body elsewhere is refused
(the safety system measures and commands the arm's state only).
"""

from __future__ import annotations

import pathlib

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import (
    AddModel,
    ModelDirective,
    ModelDirectives,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JointIndex

from drake_safety.resources import AddDrakeSafetyPackage


class WorldError(ValueError):
    """A world or controller model that cannot be built; the message says which field."""


def _parser(plant: MultibodyPlant) -> Parser:
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    return parser


def AddArmModel(plant: MultibodyPlant, url: str, field: str = "robot.model_url"):
    """Parses the arm at ``url`` (a ``package://`` URL or a file path) into ``plant``.

    Returns:
        The arm's ``ModelInstanceIndex``.

    Raises:
        WorldError: the file cannot be loaded or holds no model, or more than one.
    """
    parser = _parser(plant)
    try:
        instances = parser.AddModels(url=url) if "://" in url else parser.AddModels(url)
    except RuntimeError as e:  # Drake's parser: missing file, unknown package, bad SDFormat
        raise WorldError(f"{field} {url!r} cannot be loaded: {e}") from None
    if len(instances) != 1:
        raise WorldError(f"{field} {url!r} must hold exactly one model, found {len(instances)}")
    return instances[0]


def RootBody(plant: MultibodyPlant, instance):
    """The body of ``instance`` that no joint has as its child (before Finalize), or None when
    every body of the instance hangs from a joint (e.g. the model welds itself to the world)."""
    children = {plant.get_joint(JointIndex(j)).child_body().index()
                for j in range(plant.num_joints())}
    roots = [plant.get_body(BodyIndex(i)) for i in range(plant.num_bodies())
             if plant.get_body(BodyIndex(i)).model_instance() == instance
             and BodyIndex(i) not in children]
    return roots[0] if len(roots) == 1 else None


def WeldIfFloating(plant: MultibodyPlant, instance, X_WB: RigidTransform | None = None):
    """Welds the root body of ``instance`` to the world at ``X_WB`` (identity) if it is floating.

    Returns:
        The welded root body, or None when the model already hangs from a joint.
    """
    root = RootBody(plant, instance)
    if root is None:
        return None
    plant.WeldFrames(plant.world_frame(), root.body_frame(),
                     RigidTransform() if X_WB is None else X_WB)
    return root


def _CheckArmFile(url: str) -> None:
    """A missing arm file is named as such before Drake's parser sees it."""
    from drake_safety.resources import PACKAGE_URL_PREFIX, resolve_package_url

    if "://" not in url or url.startswith(PACKAGE_URL_PREFIX):
        try:
            path = resolve_package_url(url)
        except ValueError as e:
            raise WorldError(f"robot.model_url {url!r} cannot be loaded: {e}") from None
        if not path.is_file():
            raise WorldError(f"robot.model_url {url!r} cannot be loaded: no such file ({path})")


def ArmModelName(robot_url: str, model_name: str = "") -> str:
    """The arm's model-instance name: ``model_name``, or the stem of ``robot_url``."""
    return model_name or pathlib.PurePosixPath(robot_url.split("://")[-1]).stem


def ArmInstance(plant: MultibodyPlant, robot):
    """The arm's model instance in a world built by :func:`AddWorld` (``robot`` is the
    scenario's ``RobotConfig``)."""
    return plant.GetModelInstanceByName(ArmModelName(robot.model_url, robot.model_name))


def _as_url(url_or_path: str) -> str:
    return url_or_path if "://" in url_or_path else \
        "file://" + str(pathlib.Path(url_or_path).resolve())


def AddWorld(plant: MultibodyPlant, robot_url: str, directives, model_name: str = ""):
    """Fills ``plant`` (not finalized) with the arm and the scenario's model directives.

    Args:
        plant: an empty MultibodyPlant (registered with a SceneGraph).
        robot_url: ``robot.model_url`` (a URL or a file path).
        directives: a list of ``pydrake.multibody.parsing.ModelDirective`` (the scenario's
            ``directives``), processed after the arm's own ``add_model``.
        model_name: the arm's instance name (``robot.model_name``; "" = the file's stem).

    Returns:
        The arm's ``ModelInstanceIndex``.

    Raises:
        WorldError: a model that cannot be loaded, or directives that fail.
    """
    name = ArmModelName(robot_url, model_name)
    _CheckArmFile(robot_url)
    add_arm = ModelDirective(add_model=AddModel(name=name, file=_as_url(robot_url)))
    try:
        ProcessModelDirectives(ModelDirectives(directives=[add_arm, *directives]), plant,
                               _parser(plant))
    except (RuntimeError, SystemExit) as e:  # a failed Drake DEMAND arrives as SystemExit
        if not directives:
            raise WorldError(f"robot.model_url {robot_url!r} cannot be loaded: {e}") from None
        raise WorldError(f"directives (or robot.model_url): {e} (file paths in directives are "
                         f"file:// URLs; frames are named model::frame; the arm is {name!r})"
                         ) from None
    arm = plant.GetModelInstanceByName(name)
    WeldIfFloating(plant, arm)
    return arm


def AddFinalizedWorld(plant: MultibodyPlant, robot, directives):
    """``AddWorld`` with ``robot`` (a ``RobotConfig``: ``model_url``, ``model_name``), then
    ``plant.Finalize()`` and ``CheckOnlyArmMoves``: the world of a scenario, as the station
    simulates it and the controller models it. Returns the arm's model instance.

    Raises:
        WorldError: as AddWorld and CheckOnlyArmMoves.
    """
    arm = AddWorld(plant, robot.model_url, directives, robot.model_name)
    plant.Finalize()
    CheckOnlyArmMoves(plant, arm)
    return arm


def CheckOnlyArmMoves(plant: MultibodyPlant, arm) -> None:
    """Raises WorldError unless every position and velocity of the finalized world is the
    arm's (other models must be welded)."""
    nq, nv = plant.num_positions(arm), plant.num_velocities(arm)
    if plant.num_positions() != nq or plant.num_velocities() != nv:
        others = sorted({plant.GetModelInstanceName(plant.get_body(BodyIndex(i))
                                                    .model_instance())
                         for i in range(plant.num_bodies())
                         if plant.get_body(BodyIndex(i)).model_instance() != arm
                         and not plant.IsAnchored(plant.get_body(BodyIndex(i)))})
        raise WorldError(f"directives: only the arm may move, but {', '.join(others)} "
                         "has free bodies: weld them (add_weld)")


def MakeControllerPlant(world: MultibodyPlant, world_arm, controller_url: str,
                        field: str = "robot.controller_model_url") -> MultibodyPlant:
    """The controller's own finalized, continuous-time plant of the arm alone.

    Its root is welded where the (finalized) ``world`` has the arm's root, so both plants agree
    on every body pose at the same q; the controller model may differ from the world's arm in
    masses or geometry (model mismatch), but not in its joints.

    Raises:
        WorldError: the model cannot be loaded, or its joints differ from the world's arm.
    """
    plant = MultibodyPlant(time_step=0.0)
    arm = AddArmModel(plant, controller_url, field)
    root = RootBody(plant, arm)
    if root is not None:
        if not world.HasBodyNamed(root.name(), world_arm):
            raise WorldError(f"{field} {controller_url!r}: its root body {root.name()!r} is not "
                             "a body of the world's arm")
        world_root = world.GetBodyByName(root.name(), world_arm)
        X_WB = world.EvalBodyPoseInWorld(world.CreateDefaultContext(), world_root)
        plant.WeldFrames(plant.world_frame(), root.body_frame(), X_WB)
    plant.Finalize()
    if (plant.num_positions() != world.num_positions(world_arm)
            or plant.num_velocities() != world.num_velocities(world_arm)
            or plant.num_actuators() != world.num_actuators(world_arm)):
        raise WorldError(
            f"{field} {controller_url!r} has {plant.num_positions()} positions and "
            f"{plant.num_actuators()} actuators; the world's arm has "
            f"{world.num_positions(world_arm)} and {world.num_actuators(world_arm)}")
    # The PID and gravity compensation give torques in joint (velocity) order; the plant's
    # actuation port takes them in actuator order: the two must be the same.
    for name, model in ((field, plant), ("robot.model_url", world)):
        B = model.MakeActuationMatrix()
        if B.shape[0] != B.shape[1] or not np.array_equal(B, np.eye(B.shape[0])):
            raise WorldError(f"{name}: the arm's actuators must act on its joints one to one "
                             "and in joint order (one actuator per joint, declared in the "
                             "joints' order)")
    return plant
