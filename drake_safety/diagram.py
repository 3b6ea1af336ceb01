"""MakeSafetySimulation: the simulated station and the safety controller, wired.

The station (station.py: the world plant, the people, their sensor) and the controller
(controller.py: the safety planner, the replanner, PID and feedforward) are separate diagrams
with named ports, after RussTedrake/manipulation's hardware-station pattern; this builder
connects them by name and exports the signals a script, notebook or logger needs:

    station <arm>.state_estimated --> controller <arm>.state_estimated
    station people.spheres        --> controller people.spheres
      (camera: station <camera>.depth_image, .frame_time, .warmup_frames --> controller)
    station <arm>.status_ok       --> controller <arm>.status_ok
    controller <arm>.desired_state --> station <arm>.desired_state
    controller <arm>.torque        --> station <arm>.torque

The simulated world ("plant": the arm plus the scenario's model directives) and the
controllers' own model of the arm (the controller plant, built by the controller from the
scenario) are separate plants: gravity compensation, the PID sizing check, the danger
evaluations and the safety planner use the controller plant; only the simulation uses the
world (and, after the run, the ground truth of clearance.py and harm.py, computed from the
logs rather than by a 1 kHz system).

Exported output ports: measured_state, commanded_state, planned_state, commanded_acceleration
(the feedforward's qddot), mode, virtual_forces, status (SafetyPlanner.STATUS_FIELDS),
planner_state, measured_summary, planned_summary, max_di_measured, max_di_planned,
obstacle_di (per obstacle, at the measured state), obstacle_region (body region of each
obstacle's worst point), min_perceived_distance, replan_request, plan_answer,
human_positions, effort, perceived_spheres, true_spheres, measured_report, commanded_report,
query_object; with ``perception.kind: camera`` also point_cloud (CameraPerception's
decimated foreground points).

The parts, for scripts and notebooks (never ``GetSubsystemByName``): ``SimulationOf``,
``StationOf``,
``ControllerOf``, ``WorldPlant``,
``ControllerPlant``, ``HumanBodiesOf``, ``SafetyPlannerOf``, ``ReplannerOf``,
``PerceptionOf``; each takes this diagram or a diagram that holds it as "simulation"
(``SimulateScenario``'s).
"""

from __future__ import annotations

from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_safety.controller import (  # noqa: F401  (the builders' helpers, re-exported)
    AutoPidGains,
    ControllerModels,
    JointLimits,
    LoadArmSpheres,
    MakeControllerModels,
    MakeReplanner,
    MakeSafetyController,
    PlanLimits,
    ScenarioClearance,
    ShortcutLead,
    WorldFixedBodies,
    _MassMatrixDiagonalRange,
)
from drake_safety.scenario import Scenario
from drake_safety.station import MakeSafetyStation
from drake_safety.systems.camera_perception import DISPLAYED_SPHERES_PER_OBSTACLE
from drake_safety.systems.safety_visualizer import SafetyVisualizer

#: Controller outputs exported as they are.
CONTROLLER_EXPORTS = (
    "commanded_state", "planned_state", "commanded_acceleration", "mode", "virtual_forces",
    "status", "planner_state", "measured_summary", "planned_summary", "max_di_measured",
    "max_di_planned", "obstacle_di", "obstacle_region", "min_perceived_distance",
    "replan_request", "plan_answer", "measured_report", "commanded_report")
#: Station outputs exported as they are (the ground truth, in simulation).
STATION_EXPORTS = ("true_spheres", "human_positions", "query_object")


def MakeSafetySimulation(scenario: Scenario, meshcat=None, lcm=None) -> Diagram:
    """The station and the controller of ``scenario``, wired (module docstring); with
    ``meshcat``, the world's and the safety system's visualizers.

    With ``lcm`` (a ``DrakeLcmInterface``, e.g. ``DrakeLcm("memq://")``), the loop goes
    through LCM as two processes would run it: the simulated station behind the scenario's
    ``hardware`` channels (``AddStationLcmServer``) and the controller against a hardware
    station on the same channels (``MakeHardwareStation``), one ``LcmInterfaceSystem``
    dispatching both sides' messages. The exported ports are the same.

    Raises:
        ScenarioError: the scenario does not fit the model (joint count, limits, gains).
    """
    models = MakeControllerModels(scenario)  # checks the scenario against the arm first
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeSafetyStation(scenario, meshcat))
    controller = builder.AddSystem(MakeSafetyController(scenario, models))
    arm = models.arm
    near = station  # what the controller talks to: the station, or LCM's side of it
    if lcm is not None:
        from pydrake.systems.lcm import LcmInterfaceSystem

        from drake_safety.hardware.stations import AddStationLcmServer, MakeHardwareStation

        interface = builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
        AddStationLcmServer(builder, station, scenario, interface)
        near = builder.AddSystem(MakeHardwareStation(scenario, interface))
    ConnectByPortName(builder, station=near, controller=controller)
    state = station.GetOutputPort(f"{arm}.state_estimated")

    camera = scenario.perception.kind == "camera"
    # what the safety planner reads: the camera perception's spheres, or the station's sensor's
    perceived = (controller.GetOutputPort("perceived_spheres") if camera
                 else near.GetOutputPort("people.spheres"))
    if meshcat is not None:
        humans = station.GetSubsystemByName("human_bodies")
        sf = scenario.safety
        vis = builder.AddSystem(SafetyVisualizer(
            meshcat, models.plant, models.spheres, num_perceived_spheres=(
                DISPLAYED_SPHERES_PER_OBSTACLE * max(humans.num_bodies, 1) if camera
                else humans.num_spheres),
            num_critical_slots=len(models.spheres.body_names) * max(humans.num_bodies, 1),
            threshold=sf.threshold, publish_period=scenario.visualization.publish_period,
            with_point_cloud=camera))
        vis.set_name("safety_visualizer")
        builder.Connect(perceived, vis.GetInputPort("perceived_spheres"))
        builder.Connect(controller.GetOutputPort("commanded_report"), vis.GetInputPort("report"))
        builder.Connect(controller.GetOutputPort("mode"), vis.GetInputPort("mode"))
        builder.Connect(state, vis.GetInputPort("state"))
        if camera:
            builder.Connect(controller.GetOutputPort("point_cloud"),
                            vis.GetInputPort("point_cloud"))

    builder.ExportOutput(state, "measured_state")
    builder.ExportOutput(perceived, "perceived_spheres")
    builder.ExportOutput(controller.GetOutputPort(f"{arm}.torque"), "effort")
    for name in CONTROLLER_EXPORTS + (("point_cloud",) if camera else ()):
        builder.ExportOutput(controller.GetOutputPort(name), name)
    for name in STATION_EXPORTS:
        builder.ExportOutput(station.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name(f"safety_simulation[{scenario.name}]")
    return diagram


def ConnectByPortName(builder: DiagramBuilder, station, controller) -> None:
    """Every controller input from the station's output of that name, and every station
    input from the controller's output of that name (station.py, controller.py: the ports
    are named alike on both sides, in simulation and on hardware)."""
    for i in range(controller.num_input_ports()):
        name = controller.get_input_port(i).get_name()
        builder.Connect(station.GetOutputPort(name), controller.get_input_port(i))
    for i in range(station.num_input_ports()):
        name = station.get_input_port(i).get_name()
        builder.Connect(controller.GetOutputPort(name), station.get_input_port(i))


#: The name the whole closed loop had before the station/controller split.
MakeSafetyDiagram = MakeSafetySimulation


def SimulationOf(diagram: Diagram) -> Diagram:
    """The ``MakeSafetySimulation`` diagram: ``diagram`` itself, or its "simulation"
    subsystem (``SimulateScenario``'s diagram adds the loggers around it)."""
    return (diagram.GetSubsystemByName("simulation")
            if diagram.HasSubsystemNamed("simulation") else diagram)


def StationOf(diagram: Diagram) -> Diagram:
    """The station diagram (MakeSafetyStation's) in a simulation."""
    return SimulationOf(diagram).GetSubsystemByName("station")


def ControllerOf(diagram: Diagram) -> Diagram:
    """The controller diagram (MakeSafetyController's) in a simulation."""
    return SimulationOf(diagram).GetSubsystemByName("controller")


def WorldPlant(diagram: Diagram) -> MultibodyPlant:
    """The simulated world's plant (the arm and the directives' bodies) in the station."""
    return StationOf(diagram).GetSubsystemByName("plant")


def HumanBodiesOf(diagram: Diagram):
    """The station's people and obstacles (systems/human_bodies.py)."""
    return StationOf(diagram).GetSubsystemByName("human_bodies")


def PerceptionOf(diagram: Diagram):
    """The perception: the camera perception (CameraPerception, the controller's) or the
    truth sphere sensor (SpherePerception, the station's)."""
    station = StationOf(diagram)
    if station.HasSubsystemNamed("sphere_sensor"):
        return station.GetSubsystemByName("sphere_sensor")
    return ControllerOf(diagram).GetSubsystemByName("perception")


def SafetyPlannerOf(diagram: Diagram):
    """The controller's SafetyPlanner."""
    return ControllerOf(diagram).GetSubsystemByName("safety_planner")


def ReplannerOf(diagram: Diagram):
    """The controller's Replanner."""
    return ControllerOf(diagram).GetSubsystemByName("replanner")


def ControllerPlant(diagram: Diagram) -> MultibodyPlant:
    """The controllers' own plant of the arm."""
    return SafetyPlannerOf(diagram).evaluation.plant
