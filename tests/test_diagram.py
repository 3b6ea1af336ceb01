"""MakeSafetySimulation: named subsystems, exported ports, and what only the model can check."""

from __future__ import annotations

import pytest

from drake_safety.diagram import (
    ControllerOf,
    HumanBodiesOf,
    MakeSafetySimulation,
    SafetyPlannerOf,
    StationOf,
)
from drake_safety.scenario import LoadScenario, ScenarioError

ARM = "planar_3dof"  # the planar arm's model instance name: the prefix of the arm's ports
STATION_SUBSYSTEMS = {"plant", "scene_graph", "human_bodies", "sphere_sensor", "desired_state",
                      "status_ok"}
STATION_INPUTS = {f"{ARM}.desired_state", f"{ARM}.torque"}
STATION_OUTPUTS = {f"{ARM}.state_estimated", f"{ARM}.state_commanded", f"{ARM}.status_ok",
                   "people.spheres",
                   "true_spheres", "human_positions", "query_object"}
CONTROLLER_SUBSYSTEMS = {"replanner", "safety_planner", "planner_state_split",
                         "measured_summary_split", "planned_summary_split", "pid",
                         "feedforward", "torque_sum", "effort_limiter"}
CONTROLLER_INPUTS = {f"{ARM}.state_estimated", "people.spheres", f"{ARM}.status_ok"}
PLANNER_OUTPUTS = {"commanded_state", "planned_state", "commanded_acceleration", "mode",
                   "virtual_forces", "status", "replan_request", "plan_answer",
                   "max_di_measured", "max_di_planned", "obstacle_di", "obstacle_region",
                   "planner_state", "measured_summary", "planned_summary",
                   "min_perceived_distance", "measured_report", "commanded_report"}
CONTROLLER_OUTPUTS = PLANNER_OUTPUTS | {f"{ARM}.desired_state", f"{ARM}.torque",
                                       f"{ARM}.feedforward_torque"}
EXPORTS = PLANNER_OUTPUTS | {"measured_state", "effort", "human_positions", "true_spheres",
                             "query_object", "perceived_spheres"}

#: (input system, input port) <- (output system, output port): the controller's wiring.
CONTROLLER_WIRING = {
    ("safety_planner", "answer"): ("replanner", "answer"),
    ("replanner", "request"): ("safety_planner", "request"),
    ("planner_state_split", "u0"): ("safety_planner", "planner_state"),
    ("pid", "desired_state"): ("planner_state_split", "y0"),  # commanded [q; v]
    ("feedforward", "desired_acceleration"): ("planner_state_split", "y7"),  # commanded qddot
    ("torque_sum", "u0"): ("pid", "control"),
    ("torque_sum", "u1"): ("feedforward", "generalized_force"),
    ("effort_limiter", "u0"): ("torque_sum", "sum"),
    ("measured_summary_split", "u0"): ("planner_state_split", "y5"),
    ("planned_summary_split", "u0"): ("planner_state_split", "y6"),
}
#: The controller's exported inputs and what each feeds.
CONTROLLER_INPUT_WIRING = {
    f"{ARM}.state_estimated": {("safety_planner", "measured_state"),
                               ("pid", "estimated_state"), ("feedforward", "estimated_state")},
    "people.spheres": {("safety_planner", "obstacles")},  # no copy in between
    f"{ARM}.status_ok": {("safety_planner", "arm_status_ok")},
}
#: The station's exported inputs and what each feeds.
STATION_INPUT_WIRING = {
    f"{ARM}.desired_state": {("desired_state", "u")},
    f"{ARM}.torque": {("plant", f"{ARM}_actuation")},
}
#: The station's internal wiring.
STATION_WIRING = {("sphere_sensor", "true_spheres"): ("human_bodies", "true_spheres")}
#: The simulation: the station and the controller, by port name.
SIMULATION_WIRING = {
    ("controller", f"{ARM}.state_estimated"): ("station", f"{ARM}.state_estimated"),
    ("controller", "people.spheres"): ("station", "people.spheres"),
    ("controller", f"{ARM}.status_ok"): ("station", f"{ARM}.status_ok"),
    ("station", f"{ARM}.desired_state"): ("controller", f"{ARM}.desired_state"),
    ("station", f"{ARM}.torque"): ("controller", f"{ARM}.torque"),
}


def _port_names(diagram, kind):
    count = diagram.num_input_ports() if kind == "input" else diagram.num_output_ports()
    get = diagram.get_input_port if kind == "input" else diagram.get_output_port
    return {get(i).get_name() for i in range(count)}


def _wires(diagram):
    return {(s.get_name(), s.get_input_port(i).get_name()):
            (s2.get_name(), s2.get_output_port(o).get_name())
            for (s, i), (s2, o) in diagram.connection_map().items()}


def _input_wiring(diagram):
    return {diagram.get_input_port(i).get_name():
            {(s.get_name(), s.get_input_port(k).get_name())
             for s, k in diagram.GetInputPortLocators(diagram.get_input_port(i).get_index())}
            for i in range(diagram.num_input_ports())}


def test_named_subsystems_and_exported_ports():
    diagram = MakeSafetySimulation(LoadScenario("planar_clear"))
    assert {s.get_name() for s in diagram.GetSystems()} == {"station", "controller"}
    station, controller = StationOf(diagram), ControllerOf(diagram)
    assert STATION_SUBSYSTEMS <= {s.get_name() for s in station.GetSystems()}
    assert CONTROLLER_SUBSYSTEMS <= {s.get_name() for s in controller.GetSystems()}
    assert _port_names(station, "input") == STATION_INPUTS
    assert _port_names(station, "output") == STATION_OUTPUTS
    assert _port_names(controller, "input") == CONTROLLER_INPUTS
    assert _port_names(controller, "output") == CONTROLLER_OUTPUTS
    assert _port_names(diagram, "input") == set()
    assert _port_names(diagram, "output") == EXPORTS


def test_the_safety_loop_is_wired_as_drawn():
    """Every connection of the loop, by name (a swapped or missing wire fails here): inside
    the controller, inside the station, and between the two."""
    diagram = MakeSafetySimulation(LoadScenario("planar_pass"))
    station, controller = StationOf(diagram), ControllerOf(diagram)
    for where, wiring in ((controller, CONTROLLER_WIRING), (station, STATION_WIRING),
                          (diagram, SIMULATION_WIRING)):
        wires = _wires(where)
        for sink, source in wiring.items():
            assert wires.get(sink) == source, (where.get_name(), sink)
    assert _input_wiring(controller) == CONTROLLER_INPUT_WIRING
    assert _input_wiring(station) == STATION_INPUT_WIRING
    # the commanded state is the first 2n entries of the planner's state (state_layout)
    split = controller.GetSubsystemByName("planner_state_split")
    assert split.get_output_port(0).size() == 6
    assert split.get_output_port(7).size() == 3  # ... and the last n its acceleration


def test_the_hardware_station_has_the_ports_the_controller_needs():
    """MakeSafetyStation(hardware=True): every controller input has an output of its name, and
    the arm takes the desired state and the feedforward torque (its own servo tracks)."""
    from pydrake.lcm import DrakeLcm

    from drake_safety.station import MakeSafetyStation

    station = MakeSafetyStation(LoadScenario("planar_clear"), hardware=True,
                                lcm=DrakeLcm("memq://"))
    assert CONTROLLER_INPUTS <= _port_names(station, "output")
    assert f"{ARM}.state_commanded" in _port_names(station, "output")
    assert _port_names(station, "input") == {f"{ARM}.desired_state",
                                             f"{ARM}.feedforward_torque"}
    assert not station.HasSubsystemNamed("plant")  # no simulated world behind it


def test_the_camera_kind_goes_over_lcm_not_yet():
    from pydrake.lcm import DrakeLcm

    from drake_safety.station import MakeSafetyStation

    with pytest.raises(ScenarioError, match="only the sphere perception goes over LCM"):
        MakeSafetyStation(LoadScenario("crs_fig7_camera"), hardware=True,
                          lcm=DrakeLcm("memq://"))


def test_the_controller_and_the_station_build_alone():
    """Each builder on its own: the controller has no world plant (its plant is the
    controllers' own model of the arm) and the station no safety planner."""
    from drake_safety.controller import MakeSafetyController
    from drake_safety.station import MakeSafetyStation

    scenario = LoadScenario("planar_clear")
    controller = MakeSafetyController(scenario)
    station = MakeSafetyStation(scenario)
    assert not controller.HasSubsystemNamed("plant")
    assert not station.HasSubsystemNamed("safety_planner")
    assert _port_names(controller, "input") == CONTROLLER_INPUTS
    assert _port_names(station, "output") == STATION_OUTPUTS
    plant = controller.GetSubsystemByName("safety_planner").evaluation.plant
    assert plant is not station.GetSubsystemByName("plant")
    assert plant.num_positions() == 3 and plant.time_step() == 0.0


def test_each_danger_summary_is_taken_at_the_state_it_is_named_for(tmp_path):
    """In the diagram, the measured summary is the DI at the measured state and the planned one
    at the plan's next state (the one-step-ahead trigger), checked against an independent
    DangerEvaluation on the logs. A logger samples before the tick's updates, so row k holds
    the planner's result of tick k-1: from the measured state of row k-1, and the plan at
    t_(k-1) + dt, which is the planned state of row k+1 (row k holds the plan at t_(k-1))."""
    import numpy as np
    import yaml

    from drake_safety.danger_evaluation import DangerEvaluation
    from drake_safety.diagram import ControllerPlant, LoadArmSpheres
    from drake_safety.resources import resolve_scenario_path
    from drake_safety.run import SimulateScenario

    data = yaml.safe_load(resolve_scenario_path("planar_pass").read_text())
    data["obstacles"][0].update(positions=[[0.75, 0.0, 0.75]], times=[0.0])  # standing still
    (tmp_path / "still.yaml").write_text(yaml.safe_dump(data))
    scenario = LoadScenario(tmp_path / "still.yaml")
    result = SimulateScenario(scenario, duration=0.6)
    log = result.log
    station = result.diagram
    obstacles = HumanBodiesOf(station).true_spheres_output.Eval(
        HumanBodiesOf(station).GetMyContextFromRoot(
            result.diagram.CreateDefaultContext()))
    sf = scenario.safety
    reference = DangerEvaluation(ControllerPlant(station), LoadArmSpheres(scenario, "test"),
                                 sf.danger_params(), sf.effective_mass_cap_kg)
    nominal = np.flatnonzero(log["mode"][:, 0] == 0)
    rows = [k for k in range(2, len(log["t"]) - 1) if k in set(nominal) and k - 1 in set(nominal)]
    assert len(rows) > 100
    measured_di = [reference.evaluate(log["measured_state"][k - 1, :3],
                                      log["measured_state"][k - 1, 3:], obstacles).max_di
                   for k in rows]
    planned_di = [reference.evaluate(log["planned_state"][k + 1, :3],
                                     log["planned_state"][k + 1, 3:], obstacles).max_di
                  for k in rows]
    assert max(planned_di) > 0.05  # the arm comes near the obstacle
    np.testing.assert_allclose(log["max_di_measured"][rows, 0], measured_di, rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_allclose(log["max_di_planned"][rows, 0], planned_di, rtol=1e-9,
                               atol=1e-12)
    # ... and not at the other states: the plan's current state gives other numbers
    current = [reference.evaluate(log["planned_state"][k, :3],
                                  log["planned_state"][k, 3:], obstacles).max_di
               for k in rows]
    assert np.abs(np.asarray(current) - log["max_di_planned"][rows, 0]).max() > 1e-4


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
        MakeSafetySimulation(LoadScenario("planar_clear", overrides=overrides))
    assert field in str(e.value)


def test_errors_found_while_building_name_the_scenario_file(tmp_path):
    path = tmp_path / "my_arm.yaml"
    path.write_text("name: mine\ntask: {waypoints: [[0, 0, 0], [0, 3.0, 0]], times: [0, 2]}\n")
    with pytest.raises(ScenarioError, match=r"my_arm\.yaml: task\.waypoints\[1\]\[1\]"):
        MakeSafetySimulation(LoadScenario(path))


def test_empty_gains_are_sized_from_the_controller_plants_mass_matrix():
    """kp = M_max w^2 and kd = 2 M_max w, kd capped at 0.2 M_min / dt (AutoPidGains)."""
    import numpy as np

    from drake_safety.diagram import ControllerPlant

    scenario = LoadScenario("planar_pass", overrides=[
        "controller.kp=[]", "controller.ki=[]", "controller.kd=[]",
        "controller.auto_bandwidth_rad_s=10"])
    diagram = MakeSafetySimulation(scenario)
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
    pid = ControllerOf(diagram).GetSubsystemByName("pid")
    kp, kd = pid.get_Kp_vector(), pid.get_Kd_vector()
    assert kp[0] == pytest.approx(m11 * 100, rel=1e-9)   # the arm is stretched at q = 0
    assert kd[0] == pytest.approx(2 * m11 * 10, rel=1e-9)
    assert (pid.get_Ki_vector() == 0).all()
    # Stability: every joint's kd dt / M_jj stays inside the bound MakeSafetySimulation checks.
    for q in ([0, 0, 0], [0, 2.5, 2.5], [0, -2.5, -2.5]):
        plant.SetPositions(context, np.asarray(q, float))
        assert (kd * 1e-3 / np.diag(plant.CalcMassMatrix(context)) < 0.5).all()


def test_given_gains_are_used_as_they_are():
    diagram = MakeSafetySimulation(LoadScenario("planar_pass"))
    pid = ControllerOf(diagram).GetSubsystemByName("pid")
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
    diagram = MakeSafetySimulation(scenario)
    lo, hi = _MassMatrixDiagonalRange(ControllerPlant(diagram), scenario)
    pid = ControllerOf(diagram).GetSubsystemByName("pid")
    np.testing.assert_allclose(pid.get_Kd_vector(), 0.2 * lo / 1e-3, rtol=1e-12)
    np.testing.assert_allclose(pid.get_Kp_vector(), (0.2 * lo / 1e-3) ** 2 / (4 * hi),
                               rtol=1e-12)


def test_replan_speed_is_capped_by_the_scaled_velocity_limits():
    """Plans go no faster than the safety planner's scaled limits: with limits of 2 rad/s,
    velocity_limit_scale 0.5 and a replan speed of 100 rad/s, the plans' limit is 1 rad/s."""
    import numpy as np

    from drake_safety.diagram import MakeReplanner
    from drake_safety.planning.task_plan import TaskTrajectory
    from drake_safety.systems.replanner import NoRequest

    scenario = LoadScenario("planar_pass", overrides=[
        "safety.velocity_limit_scale=0.5", "task.replan_speed_rad_s=100"])
    diagram = MakeSafetySimulation(scenario)
    planner = SafetyPlannerOf(diagram)
    replanner = MakeReplanner(scenario, planner.evaluation,
                              TaskTrajectory(scenario.task.times, scenario.task.waypoints),
                              (np.full(3, -3.0), np.full(3, 3.0), np.full(3, 2.0)))
    np.testing.assert_array_equal(replanner.problem_for(NoRequest(3)).limits.v_limit,
                                  np.full(3, 1.0))
