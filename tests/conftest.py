"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.resources import AddDrakeSafetyPackage


@pytest.fixture(scope="session")
def arm():
    """The planar 3-DoF arm: a finalized continuous MultibodyPlant and its sphere sets."""
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    parser.AddModels(url="package://drake_safety/planar_3dof.sdf")
    plant.Finalize()
    spheres = LoadRobotSpheres("package://drake_safety/planar_3dof.spheres.yaml")
    return plant, spheres


@pytest.fixture(scope="module")
def runs(request):
    """``runs(name, safety=True)``: a built-in scenario simulated once per test module.

    Runs without safety last ``NO_SAFETY_DURATION[name]`` of the test module (their contacts
    happen early; shorter runs keep the suite fast); runs with safety, the scenario's own.
    """
    from drake_safety.run import SimulateScenario
    from drake_safety.scenario import LoadScenario

    no_safety_duration = request.module.NO_SAFETY_DURATION
    cache = {}

    def get(name, safety=True):
        key = (name, safety)
        if key not in cache:
            scenario = LoadScenario(name, overrides=[] if safety else ["safety.enabled=false"])
            cache[key] = SimulateScenario(
                scenario, duration=None if safety else no_safety_duration[name])
        return cache[key]

    return get
