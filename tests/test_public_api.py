"""``import drake_safety`` gives the public API (lazily: importing the package loads none of
it), and a RunResult gives the parts of its diagram without subsystem names."""

from __future__ import annotations

import subprocess
import sys

import pytest

import drake_safety


def test_the_public_names_are_the_modules_own():
    from drake_safety import controller, diagram, run, scenario, station

    assert drake_safety.LoadScenario is scenario.LoadScenario
    assert drake_safety.MakeSafetyStation is station.MakeSafetyStation
    assert drake_safety.MakeSafetyController is controller.MakeSafetyController
    assert drake_safety.MakeSafetySimulation is diagram.MakeSafetySimulation
    assert drake_safety.SimulateScenario is run.SimulateScenario
    assert drake_safety.RunResult is run.RunResult
    assert set(drake_safety.__all__) <= set(dir(drake_safety))
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        drake_safety.Nope  # noqa: B018


def test_importing_the_package_loads_no_drake():
    out = subprocess.run([sys.executable, "-c", "import sys, drake_safety; "
                          "print('pydrake' in sys.modules, 'drake_safety.run' in sys.modules)"],
                         capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_a_run_result_gives_its_parts():
    import drake_safety as ds

    result = ds.SimulateScenario(ds.LoadScenario("planar_clear"), duration=0.05)
    assert result.station.get_name() == "station"
    assert result.controller.get_name() == "controller"
    assert result.world_plant is result.station.GetSubsystemByName("plant")
    assert result.controller_plant is result.safety_planner.evaluation.plant
    assert result.controller_plant is not result.world_plant
    assert result.human_bodies.num_bodies == 2  # Fig. 5: two obstacles
    truth = result.ground_truth()
    d = truth.distances(result.log["t"], result.log["measured_state"])
    assert d.shape[0] == len(result.log["t"]) and (d > 0).all()
