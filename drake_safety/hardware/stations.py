"""The station over LCM: the controller's side (``MakeHardwareStation``) and the simulated
arm's side (``AddStationLcmServer``), after Drake's ``examples/hardware_sim`` and
RussTedrake/manipulation's ``MakeHardwareStationInterface``.

``MakeHardwareStation(scenario, lcm)`` has the simulated station's port names
(station.py) backed by LCM, so ``MakeSafetyController`` cannot tell a real arm from the
simulator:

    <arm>.desired_state (q sent), <arm>.feedforward_torque --> IiwaCommandSender
         --> lcmt_iiwa_command (``hardware.command_channel``, every control period)
    lcmt_iiwa_status (``hardware.status_channel``) --> IiwaStatusGate --> IiwaStatusReceiver
         --> <arm>.state_estimated ([q; v]), <arm>.state_commanded ([q_commanded; 0])
             --> ArmStatusWatchdog --> <arm>.status_ok
    lcmt_point_cloud (``hardware.spheres_channel``) --> LcmToSpheres --> people.spheres

A real arm runs its own joint servo and takes positions (and a feedforward torque) over the
network; so the controller sends the safety planner's commanded position and its feedforward
torque (gravity and M(q) qdd: ``<arm>.feedforward_torque``), not its PID's torque.
``AddStationLcmServer(builder, station, scenario, lcm)`` puts a simulated station behind the
same channels (what ``drake-safety station`` runs) with such a drive: a joint PID with the
controller's gains on the commanded position (its velocity by differencing,
``StateInterpolatorWithDiscreteDerivative``) plus the command's torque, saturated at the
effort limits; the arm's state goes out as the status every ``hardware.status_period_s``, and
the station's ``people.spheres`` as the sphere message at the same period.

Timing: a message published at the end of a step is dispatched at the next one: the
controller sees the arm's state one to two control periods late, and the drive gets the
command one to two periods after the controller decided it (docs/hardware.md). The servo loop
itself is local to the arm, as on real hardware, so the delay does not destabilize it. Only
the sphere perception (``perception.kind: truth``) goes over LCM for
now; depth images have their LCM blocks (lcm_systems.py) but no station wiring yet.
"""

from __future__ import annotations

import math

import drake
import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    Demultiplexer,
    Multiplexer,
    PassThrough,
    Saturation,
    StateInterpolatorWithDiscreteDerivative,
)

from drake_safety.hardware.lcm_systems import (
    AddArmLcmController,
    AddArmLcmStation,
    ArmStatusWatchdog,
    LcmToSpheres,
    SpheresToLcm,
    TolerantSubscriber,
)
from drake_safety.scenario import Scenario, ScenarioError, ScenarioSource


def ScenarioLcm(scenario: Scenario, url: str | None = None) -> DrakeLcm:
    """The LCM of ``hardware.lcm_bus`` (its ``lcm_buses`` entry), or of ``url`` if given."""
    if url is not None:
        return DrakeLcm(url)
    return DrakeLcm(scenario.lcm_buses[scenario.hardware.lcm_bus])


def _arm(scenario: Scenario):
    """(model instance name, joint count) of the scenario's arm, from the controller's own
    parse of the scenario (the hardware side has no world plant)."""
    from drake_safety.controller import MakeControllerModels

    models = MakeControllerModels(scenario)
    return models.arm, models.plant.num_velocities()


def _drive(scenario: Scenario):
    """(kp, ki, kd, effort limit) of the simulated arm's drive: the controller's PID gains
    (``controller.kp`` etc., or sized from the model as ``AutoPidGains`` sizes them)."""
    from drake_safety.controller import AutoPidGains, JointLimits, MakeControllerModels

    plant = MakeControllerModels(scenario).plant
    kp, ki, kd = AutoPidGains(plant, scenario)
    return kp, ki, kd, JointLimits(plant)[3]


def _check_kind(scenario: Scenario) -> None:
    if scenario.perception.kind == "camera":
        raise ScenarioError(
            f"{ScenarioSource(scenario)}: perception.kind {scenario.perception.kind!r}: only "
            "the sphere perception goes over LCM so far (hardware: a sphere source on "
            f"{scenario.hardware.spheres_channel!r}); run the camera kind in simulation")


def MakeHardwareStation(scenario: Scenario, lcm=None, wait_for_first_status: bool = False,
                        ) -> Diagram:
    """The station's ports (station.py) backed by LCM (module docstring).

    Args:
        lcm: a ``DrakeLcmInterface`` to use (an ``LcmInterfaceSystem`` of an enclosing diagram
            dispatches its messages; a bare ``DrakeLcm`` gets one inside this diagram), or
            None for ``ScenarioLcm(scenario)``.
        wait_for_first_status: the diagram's initialization waits (wall clock, at most
            ``hardware.first_message_timeout_s``) for the arm's first status, and raises
            RuntimeError without one (a real arm; in one process the loop primes itself,
            ``StartLcmLoop``).

    Raises:
        ScenarioError: the camera perception kind (not over LCM yet), or the scenario does not
            fit the arm.
    """
    _check_kind(scenario)
    hw = scenario.hardware
    arm, n = _arm(scenario)
    builder = DiagramBuilder()
    if not isinstance(lcm, LcmInterfaceSystem):
        lcm = builder.AddNamedSystem("lcm", LcmInterfaceSystem(
            ScenarioLcm(scenario) if lcm is None else lcm))
    dt = scenario.simulation.control_period
    ports = AddArmLcmController(
        builder, lcm, n, hw.status_channel, hw.command_channel, dt, control_mode=hw.control_mode,
        name=arm, wait_for_first_status_s=hw.first_message_timeout_s if wait_for_first_status
        else 0.0)
    watchdog = builder.AddNamedSystem("watchdog", ArmStatusWatchdog(
        n, dt, hw.status_max_age_s, hw.first_message_timeout_s, channel=hw.status_channel))
    builder.Connect(ports["status_message"], watchdog.status_input)
    receiver = builder.GetSubsystemByName(f"{arm}_status_receiver")
    commanded = builder.AddNamedSystem("state_commanded", Multiplexer([n, n]))
    zeros = builder.AddNamedSystem("no_velocity_commanded", ConstantVectorSource(np.zeros(n)))
    builder.Connect(receiver.get_position_commanded_output_port(), commanded.get_input_port(0))
    builder.Connect(zeros.get_output_port(), commanded.get_input_port(1))
    subscriber = builder.AddNamedSystem("spheres_subscriber", TolerantSubscriber(
        hw.spheres_channel, drake.lcmt_point_cloud, lcm))
    spheres = builder.AddNamedSystem("spheres_receiver", LcmToSpheres())
    builder.Connect(subscriber.get_output_port(), spheres.message_input)

    for name, key in (("desired_state", "desired_state"), ("feedforward_torque", "torque")):
        if key in ports:
            builder.ExportInput(ports[key], f"{arm}.{name}")
        else:  # a control mode without it: the port is kept (same ports), its value unused
            sink = builder.AddNamedSystem(f"unused_{name}", PassThrough(
                2 * n if name == "desired_state" else n))
            builder.ExportInput(sink.get_input_port(), f"{arm}.{name}")
    builder.ExportOutput(ports["state_estimated"], f"{arm}.state_estimated")
    builder.ExportOutput(commanded.get_output_port(), f"{arm}.state_commanded")
    builder.ExportOutput(watchdog.ok_output, f"{arm}.status_ok")
    builder.ExportOutput(watchdog.age_output, f"{arm}.status_age")
    builder.ExportOutput(spheres.spheres_output, "people.spheres")
    builder.ExportOutput(spheres.fault_output, "people.spheres_fault")
    diagram = builder.Build()
    diagram.set_name("hardware_station")
    return diagram


def AddStationLcmServer(builder: DiagramBuilder, station, scenario: Scenario, lcm) -> dict:
    """Puts the simulated ``station`` (a ``MakeSafetyStation`` diagram in ``builder``) behind
    the scenario's LCM channels (module docstring); ``lcm`` as for ``MakeHardwareStation``
    (a bare ``DrakeLcm`` gets an ``LcmInterfaceSystem`` in ``builder``).

    Returns:
        what it publishes and subscribes: {"publishes": [(channel, message type, period)],
        "subscribes": [(channel, message type)]}.
    """
    _check_kind(scenario)
    hw = scenario.hardware
    arm, n = _arm(scenario)
    if not isinstance(lcm, LcmInterfaceSystem):
        lcm = builder.AddNamedSystem("station_lcm", LcmInterfaceSystem(lcm))
    ports = AddArmLcmStation(builder, lcm, n, hw.command_channel, hw.status_channel,
                             hw.status_period_s, control_mode=hw.control_mode,
                             name=f"{arm}_server")
    state = builder.AddNamedSystem("server_state_split", Demultiplexer([n, n]))
    builder.Connect(station.GetOutputPort(f"{arm}.state_estimated"), state.get_input_port())
    builder.Connect(state.get_output_port(0), ports["position_measured"])
    builder.Connect(state.get_output_port(1), ports["velocity_estimated"])
    if "position_commanded" not in ports:
        raise ScenarioError(f"{ScenarioSource(scenario)}: hardware.control_mode "
                            f"{hw.control_mode!r}: the simulated arm's drive tracks "
                            "positions (use position_only or position_and_torque)")
    # The arm's drive, as a real arm has one: its own joint servo (the controller's PID gains)
    # on the commanded position, the command's velocity by differencing it (as the
    # manipulation course's simulated iiwa does), plus the command's feedforward torque.
    kp, ki, kd, effort = _drive(scenario)
    desired = builder.AddNamedSystem("drive_desired_state",
                                     StateInterpolatorWithDiscreteDerivative(
                                         n, scenario.simulation.control_period,
                                         suppress_initial_transient=True))
    builder.Connect(ports["position_commanded"], desired.get_input_port())
    servo = builder.AddNamedSystem("drive_pid", PidController(kp, ki, kd))
    builder.Connect(desired.get_output_port(), servo.get_input_port_desired_state())
    builder.Connect(station.GetOutputPort(f"{arm}.state_estimated"),
                    servo.get_input_port_estimated_state())
    total = builder.AddNamedSystem("drive_torque_sum", Adder(2, n))
    builder.Connect(servo.get_output_port_control(), total.get_input_port(0))
    if "torque_commanded" in ports:
        builder.Connect(ports["torque_commanded"], total.get_input_port(1))
    else:
        zeros = builder.AddNamedSystem("drive_no_feedforward", ConstantVectorSource(np.zeros(n)))
        builder.Connect(zeros.get_output_port(), total.get_input_port(1))
    limiter = builder.AddNamedSystem("drive_effort_limiter", Saturation(-effort, effort))
    builder.Connect(total.get_output_port(), limiter.get_input_port())
    builder.Connect(limiter.get_output_port(), station.GetInputPort(f"{arm}.torque"))
    builder.Connect(limiter.get_output_port(), ports["torque_measured"])
    builder.Connect(desired.get_output_port(), station.GetInputPort(f"{arm}.desired_state"))
    to_message = builder.AddNamedSystem("server_spheres_encoder", SpheresToLcm())
    builder.Connect(station.GetOutputPort("people.spheres"), to_message.spheres_input)
    publisher = builder.AddNamedSystem("server_spheres_publisher", LcmPublisherSystem.Make(
        hw.spheres_channel, drake.lcmt_point_cloud, lcm, publish_period=hw.status_period_s))
    builder.Connect(to_message.message_output, publisher.get_input_port())
    return {
        "publishes": [(hw.status_channel, "lcmt_iiwa_status", hw.status_period_s),
                      (hw.spheres_channel, "lcmt_point_cloud", hw.status_period_s)],
        "subscribes": [(hw.command_channel, "lcmt_iiwa_command")],
    }


def HardwareChannels(scenario: Scenario) -> dict:
    """What the controller's hardware station publishes and subscribes."""
    hw = scenario.hardware
    return {
        "publishes": [(hw.command_channel, "lcmt_iiwa_command",
                       scenario.simulation.control_period)],
        "subscribes": [(hw.status_channel, "lcmt_iiwa_status"),
                       (hw.spheres_channel, "lcmt_point_cloud")],
        "watchdog": {"max_age_s": hw.status_max_age_s,
                     "first_message_timeout_s": hw.first_message_timeout_s},
    }


def FormatChannels(channels: dict, url: str) -> str:
    """The publish/subscribe lists as lines for a terminal."""
    lines = [f"LCM {url}"]
    for channel, kind, period in channels["publishes"]:
        lines.append(f"  publishes  {channel:<16} {kind:<18} every {period * 1e3:g} ms")
    for channel, kind in channels["subscribes"]:
        lines.append(f"  subscribes {channel:<16} {kind}")
    if "watchdog" in channels:
        w = channels["watchdog"]
        timeout = w["first_message_timeout_s"]
        lines.append(f"  watchdog: status older than {w['max_age_s'] * 1e3:g} ms -> controlled "
                     f"stop; no first status after "
                     f"{'never' if math.isinf(timeout) else f'{timeout:g} s'} -> error")
    return "\n".join(lines)


def StartLcmLoop(simulator, lcm) -> None:
    """Initializes ``simulator`` (a loop through LCM in one process) with the first messages
    already received, as a controller waits for an arm's first status before it starts: the
    station's publishers (status, spheres) publish once from the initialized context and
    ``lcm`` delivers them; two initializations later the controller's state starts from them
    (an ``LcmSubscriberSystem`` stores a message received before its initialization, and what
    reads it initializes one round later); then the controller's command publishes and is
    delivered the same way, so the arm's drive starts from the controller's first command.
    No command is sent before the controller has the arm's status (a command decided from no
    status would be the default, all-zero, position). Without this, every run through LCM
    would start with a fault (no status, no spheres) for a control period or two."""
    from pydrake.systems.framework import Diagram

    def publishers(system):
        if isinstance(system, Diagram):
            return [p for s in system.GetSystems() for p in publishers(s)]
        return [system] if isinstance(system, LcmPublisherSystem) else []

    found = publishers(simulator.get_system())
    commands = [p for p in found if p.get_name().endswith("_command_publisher")]
    station_side = [p for p in found if p not in commands]

    def publish(which):
        context = simulator.get_context()
        for publisher in which:
            publisher.ForcedPublish(publisher.GetMyContextFromRoot(context))
        lcm.HandleSubscriptions(0)

    simulator.Initialize()
    publish(station_side)
    simulator.Initialize()
    simulator.Initialize()
    publish(commands)
    simulator.Initialize()


def InitializeWithFirstStatus(simulator) -> None:
    """Initializes a controller against an arm on LCM: twice, since what reads a subscriber
    initializes one round after the subscriber stores its first message (``StartLcmLoop``);
    with ``MakeHardwareStation(wait_for_first_status=True)`` the first round waits for it."""
    simulator.Initialize()
    simulator.Initialize()
