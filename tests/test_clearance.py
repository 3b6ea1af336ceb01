"""GroundTruth (clearance.py): the run judged after it, at every logged tick, by brute force."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from drake_safety.bodies.robot_spheres import LoadRobotSpheres
from drake_safety.clearance import FAR_AWAY_M, GroundTruth
from drake_safety.resources import AddDrakeSafetyPackage
from drake_safety.scenario import HumanBodyConfig
from drake_safety.systems.human_bodies import HumanBodies


@pytest.fixture(scope="module")
def world():
    plant = MultibodyPlant(0.001)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    (arm,) = parser.AddModels(url="package://drake_safety/planar_3dof.sdf")
    plant.Finalize()
    return plant, arm, LoadRobotSpheres("package://drake_safety/planar_3dof.spheres.yaml")


def _brute_force(plant, spheres, q, centres, radii, ids, k):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    out = np.full(k, FAR_AWAY_M)
    for i in range(spheres.num_spheres):
        body = plant.GetBodyByName(spheres.body_names[spheres.link_of_sphere[i]])
        c = plant.EvalBodyPoseInWorld(context, body).multiply(spheres.p_BS[i])
        for h in range(len(radii)):
            d = np.linalg.norm(c - centres[h]) - spheres.radii[i] - radii[h]
            out[ids[h]] = min(out[ids[h]], d)
    return out


def test_distances_at_every_tick_match_brute_force(world):
    plant, arm, spheres = world
    bodies = [
        HumanBodyConfig(name="mover", radius=0.1, positions=[[0.3, 0, 0.6], [0.9, 0, 0.9]],
                        times=[0.0, 1.0]),
        HumanBodyConfig(name="far", radius=0.2, positions=[[5.0, 0, 5.0]], times=[0.0]),
        HumanBodyConfig(name="overlapping", radius=0.1, positions=[[1.0, 0, 0.2]],
                        times=[0.0]),
    ]
    humans = HumanBodies(bodies, None)  # no SceneGraph: the headless diagram's way
    truth = GroundTruth(plant, arm, spheres, humans)
    t = np.array([0.0, 0.5, 1.0])
    q = np.array([[0.4, -0.6, 0.9], [0.2, 0.1, 0.0], [0.0, 0.0, 0.0]])
    x = np.hstack([q, np.zeros((3, 3))])
    distances = truth.distances(t, x)
    assert distances.shape == (3, 3)
    for row in range(3):
        s = humans.true_spheres_at(t[row])
        expected = _brute_force(plant, spheres, q[row], s.p_WC, s.radii, s.obstacle_ids, 3)
        np.testing.assert_allclose(distances[row], expected, rtol=0, atol=1e-12)
    assert (distances[:, 2] < 0).any()  # an overlap is negative
    name, region = truth.closest_contact(t, x, distances)
    assert name == "overlapping" and region == "none"
    np.testing.assert_allclose(truth.positions(t)[1], [0.6, 0, 0.75, 5, 0, 5, 1, 0, 0.2])


def test_no_obstacles_is_far_away(world):
    plant, arm, spheres = world
    truth = GroundTruth(plant, arm, spheres, HumanBodies([], None))
    distances = truth.distances(np.zeros(2), np.zeros((2, 6)))
    np.testing.assert_array_equal(distances, FAR_AWAY_M)
    assert truth.closest_contact(np.zeros(2), np.zeros((2, 6)), distances) == (None, None)
    assert truth.positions(np.zeros(2)).shape == (2, 0)


def test_a_non_finite_state_is_not_a_contact(world):
    plant, arm, spheres = world
    humans = HumanBodies([HumanBodyConfig(name="b", radius=0.1, positions=[[0.5, 0, 0]],
                                          times=[0.0])], None)
    x = np.full((1, 6), np.nan)
    assert GroundTruth(plant, arm, spheres, humans).distances(np.zeros(1), x)[0, 0] == FAR_AWAY_M
