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
