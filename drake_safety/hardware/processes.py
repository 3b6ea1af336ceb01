"""The two processes of the loop through LCM: ``drake-safety station`` (the simulated arm,
people and their sensor behind LCM, as Drake's ``hardware_sim`` serves a simulated iiwa) and
``drake-safety run --hardware`` (the controller alone, against whatever answers on the bus:
that station process or a real arm's driver). Both run paced to the wall clock.

The controller waits (wall clock) for the arm's first status before its clock starts; none
within ``hardware.first_message_timeout_s`` is a clear error, never a hang. Once running, the
watchdog turns a status older than ``hardware.status_max_age_s`` into a fault and a
controlled stop (the summary's ``fault_intervals``). There is no ground truth on hardware: the
controller's summary says what the controller knew (its perceived distances, modes, faults),
not whether anything was touched.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem
from pydrake.systems.primitives import LogVectorOutput

from drake_safety.scenario import Scenario


class NoArmStatusError(RuntimeError):
    """No arm status arrived on the status channel in time."""


def _lcm(scenario: Scenario, url: str | None):
    from drake_safety.hardware.stations import ScenarioLcm

    lcm = ScenarioLcm(scenario, url)
    return lcm, (url if url is not None else scenario.lcm_buses[scenario.hardware.lcm_bus]
                 .lcm_url or "(LCM's default)")


def RunStation(scenario: Scenario, url: str | None = None, duration: float | None = None,
               realtime_rate: float = 1.0, meshcat=None, out=print) -> dict:
    """``drake-safety station``: the simulated station behind the scenario's channels, for
    ``duration`` (the scenario's) at ``realtime_rate``. Returns what it published and
    subscribed (and prints it with ``out``)."""
    from drake_safety.hardware.stations import AddStationLcmServer, FormatChannels
    from drake_safety.station import MakeSafetyStation

    lcm, shown = _lcm(scenario, url)
    builder = DiagramBuilder()
    interface = builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    station = builder.AddSystem(MakeSafetyStation(scenario, meshcat))
    channels = AddStationLcmServer(builder, station, scenario, interface)
    out(FormatChannels(channels, shown))
    simulator = Simulator(builder.Build())
    simulator.set_target_realtime_rate(realtime_rate)
    simulator.Initialize()
    T = scenario.simulation.duration_s if duration is None else float(duration)
    simulator.AdvanceTo(T)
    out(f"station: ran {T:g} s of simulated time")
    return channels


def RunController(scenario: Scenario, url: str | None = None, duration: float | None = None,
                  realtime_rate: float = 1.0, out=print) -> dict:
    """``drake-safety run --hardware``: the controller against the hardware station on the
    scenario's channels (module docstring). Returns the controller's summary."""
    from drake_safety.controller import MakeControllerModels, MakeSafetyController
    from drake_safety.diagram import ConnectByPortName
    from drake_safety.hardware.stations import (
        FormatChannels,
        HardwareChannels,
        InitializeWithFirstStatus,
        MakeHardwareStation,
    )
    from drake_safety.run import _fault_intervals
    from drake_safety.systems.safety_planner import SafetyPlanner

    lcm, shown = _lcm(scenario, url)
    out(FormatChannels(HardwareChannels(scenario), shown))
    models = MakeControllerModels(scenario)
    builder = DiagramBuilder()
    interface = builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    station = builder.AddSystem(MakeHardwareStation(scenario, interface,
                                                    wait_for_first_status=True))
    controller = builder.AddSystem(MakeSafetyController(scenario, models))
    ConnectByPortName(builder, station=station, controller=controller)
    dt = scenario.simulation.control_period
    arm = models.arm
    logged = {"measured_state": station.GetOutputPort(f"{arm}.state_estimated"),
              "mode": controller.GetOutputPort("mode"),
              "status": controller.GetOutputPort("status"),
              "min_perceived_distance": controller.GetOutputPort("min_perceived_distance")}
    loggers = {name: LogVectorOutput(port, builder, dt) for name, port in logged.items()}
    simulator = Simulator(builder.Build())
    simulator.set_target_realtime_rate(realtime_rate)
    hw = scenario.hardware
    try:  # the status subscriber's initialization waits for the arm's first status
        InitializeWithFirstStatus(simulator)
    except RuntimeError as e:
        if "Timed out without receiving any message" not in str(e):
            raise
        raise NoArmStatusError(
            f"no lcmt_iiwa_status on channel {hw.status_channel!r} after "
            f"{hw.first_message_timeout_s:g} s: is the arm's driver (or `drake-safety "
            "station`) running on the same LCM URL?") from None
    T = scenario.simulation.duration_s if duration is None else float(duration)
    simulator.AdvanceTo(T)
    context = simulator.get_context()
    log = {}
    for name, logger in loggers.items():
        data = logger.FindLog(context)
        log["t"], log[name] = data.sample_times(), data.data().T
    status = log["status"]
    field = SafetyPlanner.status_field
    goal = np.asarray(scenario.task.waypoints[-1], float)
    final_error = float(np.abs(log["measured_state"][-1, :len(goal)] - goal).max())
    summary = {
        "scenario": scenario.name, "hardware": True, "lcm_url": shown, "duration_s": T,
        "evasive_onsets": int(field(status[-1], "evasive_onsets")),
        "faults": int(field(status[-1], "faults")),
        "fault_intervals": _fault_intervals(log["t"], log["mode"][:, 0], status),
        "replans_executed": int(field(status[-1], "replans_executed")),
        "min_perceived_distance_m": float(np.min(log["min_perceived_distance"])),
        "final_goal_error_rad": final_error,
        "ground_truth": None,  # no world plant on hardware: nothing here says what was touched
    }
    out(f"controller: ran {T:g} s; {summary['evasive_onsets']} evasions, "
        f"{summary['faults']} faults")
    return summary
