"""MakeSafetyStation: the world side of the safety system, as one Drake diagram with named ports.

After RussTedrake/manipulation's ``MakeHardwareStation`` and Drake's ``examples/hardware_sim``:
the station is what the controller (controller.py) talks to. In simulation it holds the world
plant (the arm and the scenario's model directives: table, pedestal, walls), the people and
obstacles (HumanBodies), their sensor (the truth "sphere sensor", SpherePerception: the
people's spheres sampled with the perception's rate, latency, noise and faults) and, with
Meshcat, the world's visualizer.

    <arm>.torque --> MultibodyPlant (the world) --> <arm>.state_estimated
    <arm>.desired_state --> PassThrough --> <arm>.state_commanded
    HumanBodies --true spheres--> SpherePerception (the sensor) --> people.spheres
      (or: SceneGraph --> RgbdSensor --> DepthCameraSensor --> <camera>.depth_image, ...)
    HumanBodies --poses (only with Meshcat or cameras)--> SceneGraph --> MeshcatVisualizer

Input ports: ``<arm>.desired_state`` (the controller's desired [q; v]; a simulated arm is torque
driven, so it is only reported back, as manipulation's station reports
``iiwa.position_commanded``), ``<arm>.torque`` (the joint torques applied to the arm, in joint
order). Output ports: ``<arm>.state_estimated`` ([q; v]), ``<arm>.state_commanded``,
``<arm>.status_ok`` (1: the state is fresh; always 1 in simulation, a watchdog's verdict on
hardware),
``people.spheres`` (a ``SphereSet`` as the sensor delivers it), and, in simulation only, the
ground truth: ``true_spheres``, ``human_positions``, ``query_object``. ``<arm>`` is the arm's
model instance name. With ``perception.kind: camera`` the station has depth cameras instead
of the sphere sensor: per camera an RgbdSensor and its sensor model (DepthCameraSensor: stereo
noise and the camera's faults, before any algorithm sees the image), with the outputs
``<camera>.depth_image`` (ImageDepth32F [m]), ``<camera>.frame_time`` (its capture time [s])
and, in simulation, ``<camera>.warmup_frames`` (the frames before t = 0); the perception
algorithm is the controller's.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, PassThrough

from drake_safety.perception.depth_camera import AddSampledPoses
from drake_safety.scenario import Scenario, ScenarioError, ScenarioSource, ValidateScenario
from drake_safety.systems.depth_camera_sensor import AddCameraSensors
from drake_safety.systems.human_bodies import HumanBodies
from drake_safety.systems.sphere_perception import SpherePerception
from drake_safety.world import AddFinalizedWorld, WorldError


def MakeSafetyStation(scenario: Scenario, meshcat=None, hardware: bool = False,
                      lcm=None) -> Diagram:
    """Builds the simulated station of ``scenario`` (module docstring); with ``meshcat``, adds
    the world's visualizer. With ``hardware``, the same ports backed by LCM instead
    (hardware/stations.py ``MakeHardwareStation``: a real arm's driver, or ``drake-safety
    station``, on the scenario's ``hardware`` channels; ``lcm`` as there).

    Raises:
        ScenarioError: the directives or the arm cannot be loaded, or the scenario does not fit
            the arm (joint count).
    """
    if hardware:
        from drake_safety.hardware.stations import MakeHardwareStation

        return MakeHardwareStation(scenario, lcm)
    builder = DiagramBuilder()
    where = ScenarioSource(scenario)
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, scenario.simulation.time_step)
    try:
        arm = AddFinalizedWorld(plant, scenario.robot, scenario.directives)
    except WorldError as e:
        raise ScenarioError(f"{where}: {e}") from None
    n = plant.num_velocities(arm)
    ValidateScenario(scenario, where, num_joints=n)
    plant.SetDefaultPositions(arm, np.asarray(scenario.robot.initial_q, float))
    name = plant.GetModelInstanceName(arm)

    def add(system, system_name):
        system.set_name(system_name)
        return builder.AddSystem(system)

    # People and obstacles are geometry only where something draws or renders them: SceneGraph
    # evaluates every source's poses on every plant step, which a headless run need not pay.
    # The camera perception renders them (perception role), so it always registers them.
    camera = scenario.perception.kind == "camera"  # with a camera (PerceptionConfig.Validate)
    humans = add(HumanBodies(scenario.obstacles,
                             scene_graph if (meshcat is not None or camera) else None,
                             people=scenario.people,
                             sample_period=scenario.simulation.control_period),
                 "human_bodies")
    if humans.source_id() is not None:
        poses = humans.geometry_pose_output
        if camera:  # one Python pose call per frame, not per plant step (depth_camera.py)
            poses = AddSampledPoses(builder, humans, scenario.perception.cameras[0].fps)
        builder.Connect(poses, scene_graph.get_source_pose_port(humans.source_id()))
    state = plant.get_state_output_port(arm)
    exports = {}
    if camera:  # depth cameras and their sensor model -> <camera>.depth_image, .frame_time
        exports.update(AddCameraSensors(builder, scenario, scene_graph))
    else:  # the truth sphere sensor -> people.spheres
        sensor = add(SpherePerception(scenario.perception), "sphere_sensor")
        builder.Connect(humans.true_spheres_output, sensor.true_spheres_input)
        exports["people.spheres"] = sensor.perceived_spheres_output

    status_ok = add(ConstantVectorSource([1.0]), "status_ok")  # a simulated arm never lags
    commanded = add(PassThrough(2 * n), "desired_state")
    builder.ExportInput(commanded.get_input_port(), f"{name}.desired_state")
    builder.ExportInput(plant.get_actuation_input_port(arm), f"{name}.torque")

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat,
            MeshcatVisualizerParams(publish_period=scenario.visualization.publish_period,
                                    role=Role.kIllustration, prefix="visualizer"))
        if not scenario.visualization.show_grid:
            meshcat.SetProperty("/Grid", "visible", False)

    exports.update({
        f"{name}.state_estimated": state,
        f"{name}.state_commanded": commanded.get_output_port(),
        f"{name}.status_ok": status_ok.get_output_port(),
        "true_spheres": humans.true_spheres_output,
        "human_positions": humans.positions_output,
        "query_object": scene_graph.get_query_output_port(),
    })
    for port_name, port in exports.items():
        builder.ExportOutput(port, port_name)
    diagram = builder.Build()
    diagram.set_name("station")
    return diagram
