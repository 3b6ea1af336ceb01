"""MakeSafetyDiagram: named subsystems, exported ports, and what only the model can check."""

from __future__ import annotations

import pytest

from drake_safety.diagram import MakeSafetyDiagram
from drake_safety.scenario import LoadScenario, ScenarioError

SUBSYSTEMS = {"plant", "scene_graph", "human_bodies", "perception", "task_planner",
              "planned_danger", "measured_danger", "safety_planner", "clearance_monitor", "pid",
              "gravity_compensation", "effort_limiter"}
EXPORTS = {"measured_state", "commanded_state", "planned_state", "mode", "virtual_forces",
           "status", "replan_request", "plan_id", "max_di_measured", "max_di_planned",
           "min_perceived_distance", "true_distances", "human_positions", "effort",
           "perceived_spheres", "true_spheres", "measured_report", "commanded_report",
           "query_object"}


def test_named_subsystems_and_exported_ports():
    diagram = MakeSafetyDiagram(LoadScenario("planar_clear"))
    names = {s.get_name() for s in diagram.GetSystems()}
    assert SUBSYSTEMS <= names
    exported = {diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())}
    assert exported == EXPORTS
    # A script can reach in: the safety planner is wired to the task planner's plan id.
    planner = diagram.GetSubsystemByName("safety_planner")
    assert planner.GetInputPort("plan_complete").size() == 1


@pytest.mark.parametrize("override, field", [
    ("controller.kd=[40, 25, 400]", "controller.kd[2]"),
    # fine stretched out (the initial configuration) but unstable once the arm folds
    ("controller.kd=[350, 25, 10]", "controller.kd[0]"),
    ("task.waypoints=[[0, 0, 0], [0, 3.0, 0]]", "task.waypoints[1][1]"),
    ("robot.model_url=package://drake_safety/nope.sdf", "robot.model_url"),
    ("robot.model_url=/nonexistent/arm.sdf", "robot.model_url"),
    ("robot.spheres_url=/nonexistent/spheres.yaml", "robot.spheres_url"),
    ("robot.initial_q=[0, 0]", "robot.initial_q must have 3 entries"),
])
def test_model_dependent_errors_name_the_field(override, field):
    overrides = [override]
    if override.startswith("robot.initial_q"):
        overrides.append("task.waypoints=[[0, 0], [1, 0]]")
        overrides.append("controller.kp=[1, 1]")
        overrides.append("controller.ki=[0, 0]")
        overrides.append("controller.kd=[1, 1]")
    with pytest.raises(ScenarioError) as e:
        MakeSafetyDiagram(LoadScenario("planar_clear", overrides=overrides))
    assert field in str(e.value)
