"""drake_safety: Kulić & Croft's real-time safety for human–robot interaction, on Drake.

The public API (imported on first use, so ``import drake_safety`` stays cheap)::

    import drake_safety as ds

    scenario = ds.LoadScenario("crs_fig7", overrides=["safety.threshold=0.4"])
    station = ds.MakeSafetyStation(scenario)          # the world (or hardware=True: LCM)
    controller = ds.MakeSafetyController(scenario)    # everything that decides
    diagram = ds.MakeSafetySimulation(scenario)       # both, wired by port name
    result = ds.SimulateScenario(scenario)            # a RunResult
    result.summary["harmless"], result.world_plant, result.controller_plant

See docs/architecture.md for the ports and docs/hardware.md for the LCM side.
"""

from __future__ import annotations

import importlib

#: Public name -> the module that defines it.
_EXPORTS = {
    "LoadScenario": "drake_safety.scenario",
    "Scenario": "drake_safety.scenario",
    "ScenarioError": "drake_safety.scenario",
    "MakeSafetyStation": "drake_safety.station",
    "MakeSafetyController": "drake_safety.controller",
    "MakeSafetySimulation": "drake_safety.diagram",
    "SimulateScenario": "drake_safety.run",
    "RunResult": "drake_safety.run",
    "WriteRunOutputs": "drake_safety.run",
    "SimulationOf": "drake_safety.diagram",
    "StationOf": "drake_safety.diagram",
    "ControllerOf": "drake_safety.diagram",
    "WorldPlant": "drake_safety.diagram",
    "ControllerPlant": "drake_safety.diagram",
    "HumanBodiesOf": "drake_safety.diagram",
    "PerceptionOf": "drake_safety.diagram",
    "SafetyPlannerOf": "drake_safety.diagram",
    "ReplannerOf": "drake_safety.diagram",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'drake_safety' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
