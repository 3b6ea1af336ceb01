"""MakeSafetyDiagram: named subsystems, exported ports, and what only the model can check."""

from __future__ import annotations

import pytest

from drake_safety.diagram import MakeSafetyDiagram
from drake_safety.scenario import LoadScenario, ScenarioError

SUBSYSTEMS = {"plant", "scene_graph", "human_bodies", "perception", "task_planner",
              "planned_danger", "measured_danger", "safety_planner", "pid",
              "gravity_compensation", "torque_sum", "effort_limiter"}
EXPORTS = {"measured_state", "commanded_state", "planned_state", "mode", "virtual_forces",
           "status", "replan_request", "plan_id", "max_di_measured", "max_di_planned",
           "obstacle_di", "obstacle_region", "planner_state", "measured_summary", "planned_summary",
           "min_perceived_distance", "human_positions", "effort",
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


def test_errors_found_while_building_name_the_scenario_file(tmp_path):
    path = tmp_path / "my_arm.yaml"
    path.write_text("name: mine\ntask: {waypoints: [[0, 0, 0], [0, 3.0, 0]], times: [0, 2]}\n")
    with pytest.raises(ScenarioError, match=r"my_arm\.yaml: task\.waypoints\[1\]\[1\]"):
        MakeSafetyDiagram(LoadScenario(path))


def test_empty_gains_are_sized_from_the_controller_plants_mass_matrix():
    """kp = M_max w^2 and kd = 2 M_max w, kd capped at 0.2 M_min / dt (AutoPidGains)."""
    import numpy as np

    from drake_safety.diagram import ControllerPlant

    scenario = LoadScenario("planar_pass", overrides=[
        "controller.kp=[]", "controller.ki=[]", "controller.kd=[]",
        "controller.auto_bandwidth_rad_s=10"])
    diagram = MakeSafetyDiagram(scenario)
    plant = ControllerPlant(diagram)
    context = plant.CreateDefaultContext()
    # M_11 is largest stretched out: link inertias about joint 1 (rods, COM at mid-length)
    # m (L^2/12 + r^2/4... ) ~ the planar SDF's inertias; compare with the model's own value
    # at q = 0 against the hand-computed rod sum 2(0.4^2/3) + 1.5(0.4^2/12 + 0.6^2)
    # + 1.0(0.4^2/12 + 1.0^2) = 1.88 kg m^2 (thin rods; the SDF's radius adds < 1 %).
    plant.SetPositions(context, np.zeros(3))
    m11 = plant.CalcMassMatrix(context)[0, 0]
    assert m11 == pytest.approx(2 * 0.16 / 3 + 1.5 * (0.16 / 12 + 0.36) + 1.0 * (0.16 / 12 + 1),
                                rel=0.01)
    pid = diagram.GetSubsystemByName("pid")
    kp, kd = pid.get_Kp_vector(), pid.get_Kd_vector()
    assert kp[0] == pytest.approx(m11 * 100, rel=1e-9)   # the arm is stretched at q = 0
    assert kd[0] == pytest.approx(2 * m11 * 10, rel=1e-9)
    assert (pid.get_Ki_vector() == 0).all()
    # Stability: every joint's kd dt / M_jj stays inside the bound MakeSafetyDiagram checks.
    for q in ([0, 0, 0], [0, 2.5, 2.5], [0, -2.5, -2.5]):
        plant.SetPositions(context, np.asarray(q, float))
        assert (kd * 1e-3 / np.diag(plant.CalcMassMatrix(context)) < 0.5).all()


def test_given_gains_are_used_as_they_are():
    diagram = MakeSafetyDiagram(LoadScenario("planar_pass"))
    pid = diagram.GetSubsystemByName("pid")
    assert list(pid.get_Kp_vector()) == [400.0, 250.0, 100.0]
    assert list(pid.get_Kd_vector()) == [40.0, 25.0, 10.0]


def test_auto_gains_cap_kd_inside_the_discrete_stability_bound():
    """At a high bandwidth kd = 2 M_max w would break kd dt / M_jj < 0.5: it is capped at
    0.4 * 0.5 * M_min / dt, and kp lowered to kd^2 / (4 M_max) (critically damped)."""
    import numpy as np

    from drake_safety.diagram import ControllerPlant, _MassMatrixDiagonalRange

    scenario = LoadScenario("planar_pass", overrides=[
        "controller.kp=[]", "controller.ki=[]", "controller.kd=[]",
        "controller.auto_bandwidth_rad_s=2000"])
    diagram = MakeSafetyDiagram(scenario)
    lo, hi = _MassMatrixDiagonalRange(ControllerPlant(diagram), scenario)
    pid = diagram.GetSubsystemByName("pid")
    np.testing.assert_allclose(pid.get_Kd_vector(), 0.2 * lo / 1e-3, rtol=1e-12)
    np.testing.assert_allclose(pid.get_Kp_vector(), (0.2 * lo / 1e-3) ** 2 / (4 * hi),
                               rtol=1e-12)
