"""Scenario YAML: schema, defaults, overrides, and errors that name the file and the field."""

from __future__ import annotations

import pytest

from drake_safety.resources import available_scenarios, diagrams_dir
from drake_safety.scenario import LoadScenario, Scenario, ScenarioError


def test_builtin_scenarios_load_by_name_and_path():
    names = available_scenarios()
    assert {"planar_clear", "planar_pass", "planar_blocked"} <= set(names)
    for name in names:
        by_name = LoadScenario(name)
        by_path = LoadScenario(diagrams_dir() / f"{name}.yaml")
        assert isinstance(by_name, Scenario)
        assert by_name.name == by_path.name == name


def test_builtin_scenarios_use_table1():
    s = LoadScenario("planar_clear")
    p = s.safety.danger_params()
    assert (p.d_min, p.d_max, p.v_min, p.v_max, p.threshold) == (0.4, 0.8, -0.2, 1.0, 0.3)
    assert [h.radius for h in s.humans] == [0.2, 0.2]


def test_defaults_live_in_the_dataclasses():
    s = LoadScenario(data="name: x")
    assert s.perception.rate_hz == 1000.0 and s.perception.latency_s == 0.0
    assert s.simulation.control_period == 1e-3
    assert s.safety.enabled and s.safety.activation is None


def test_overrides_apply_with_yaml_values():
    s = LoadScenario("planar_clear", overrides=["safety.threshold=0.5", "safety.enabled=false",
                                                "humans.1.radius=0.25",
                                                "task.times=[0, 3]"])
    assert s.safety.threshold == 0.5
    assert s.safety.enabled is False
    assert s.humans[1].radius == 0.25
    assert s.task.times == [0.0, 3.0]


@pytest.mark.parametrize("text, field", [
    ("safety: {thresh: 1}", "safety.thresh"),
    ("humans: [{nme: a}]", "humans[0].nme"),
    ("safety: {km: abc}", "safety.km"),
    ("safety: {v_min: 0.1}", "safety.v_min"),
    ("safety: {d_min: 0.9}", "safety.d_max"),
    ("humans: [{radius: -1}]", "humans[0].radius"),
    ("humans: [{shape: cube}]", "humans[0].shape"),
    ("humans: [{positions: [[0, 0]]}]", "humans[0].positions[0]"),
    ("task: {times: [0, 1, 2]}", "task.times"),
    ("task: {times: [1, 0]}", "task.times"),
    ("perception: {rate_hz: 0}", "perception.rate_hz"),
    ("perception: {latency_s: 0.1, stale_timeout_s: 0.05}", "perception.stale_timeout_s"),
    ("perception: {dropouts: [[2, 1]]}", "perception.dropouts[0]"),
    ("controller: {kp: [1, 2]}", "controller.kp"),
    ("simulation: {duration_s: -1}", "simulation.duration_s"),
    ("safety: {max_replans: 3}", "unknown key 'safety.max_replans'"),
    ("replanner: {planner: prm}", "replanner.planner"),
    ("replanner: {latency_s: -0.1}", "replanner.latency_s"),
    ("replanner: {timeout_s: 0}", "replanner.timeout_s"),
    ("replanner: {danger_margin: 1.5}", "replanner.danger_margin"),
    ("replanner: {backoff_initial_s: 5.0, backoff_cap_s: 1.0}", "replanner.backoff_cap_s"),
    ("replanner: {max_iterations: 0}", "replanner.max_iterations"),
    ("replanner: {latency_s: 1.0, timeout_s: 1.0}", "replanner.timeout_s"),
    ("safety: {enabled: 1}", "safety.enabled"),
    ("safety: {activation: 0.5}", "safety.activation"),
    ("safety: {blocked_time_s: 0}", "safety.blocked_time_s"),
    ("name: ../escape", "name"),
    ("robot: {initial_q: [0.1, 0, 0]}", "task.waypoints[0]"),
    ("task: {times: [-1, 4]}", "task.times"),
    ("simulation: {time_step: 0.01}", "simulation.time_step"),
    ("simulation: {time_step: 0.0003}", "simulation.time_step"),
    ("humans: [{shape: sphere, length: 2}]", "humans[0].length"),
    ("perception: {seed: -1}", "perception.seed"),
    ("perception: {velocity_filter_s: -1}", "perception.velocity_filter_s"),
])
def test_bad_values_name_the_field(text, field):
    with pytest.raises(ScenarioError, match=r"<data>") as e:
        LoadScenario(data=text)
    assert field in str(e.value)


def test_exponent_floats_are_numbers():
    """YAML 1.2 floats: PyYAML alone reads 1e-3 as a string."""
    s = LoadScenario(data="safety: {min_distance_gradient: 1e-4}\nsimulation: {time_step: 5e-4}",
                     overrides=["safety.hold_time_s=2.5e-1"])
    assert s.safety.min_distance_gradient == 1e-4
    assert s.simulation.time_step == 5e-4
    assert s.safety.hold_time_s == 0.25


@pytest.mark.parametrize("text, expected", [
    ("1e3", 1000.0), ("1E3", 1000.0), ("1.e3", 1000.0), (".5e1", 5.0), ("+.5e-3", 5e-4),
    ("6.02e23", 6.02e23)])
def test_exponent_forms(text, expected):
    assert LoadScenario(data=f"simulation: {{duration_s: {text}}}").simulation.duration_s \
        == expected


def test_negative_exponent_float():
    assert LoadScenario(data="safety: {v_min: -1e-3}").safety.v_min == -1e-3


@pytest.mark.parametrize("name", ["-e3", "e5", "1e", "run.e3"])
def test_strings_that_look_like_exponents_stay_strings(name):
    assert LoadScenario(data=f"humans: [{{name: {name}}}]").humans[0].name == name


def test_name_from_a_file_stem_is_made_safe(tmp_path):
    path = tmp_path / "my scenario.yaml"
    path.write_text("simulation: {duration_s: 1.0}\n")
    assert LoadScenario(path).name == "my_scenario"


def test_a_finer_plant_step_is_allowed():
    assert LoadScenario(data="simulation: {time_step: 0.0005}").simulation.time_step == 5e-4


def test_top_level_must_be_a_mapping():
    with pytest.raises(ScenarioError, match="mapping"):
        LoadScenario(data="[1, 2]", overrides=["simulation.duration_s=1"])


def test_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("safety: {threshold: -1}\n")
    with pytest.raises(ScenarioError, match=r"bad\.yaml.*safety\.threshold"):
        LoadScenario(bad)
    broken = tmp_path / "broken.yaml"
    broken.write_text("safety: [\n")
    with pytest.raises(ScenarioError, match=r"broken\.yaml: malformed YAML"):
        LoadScenario(broken)


def test_bad_override_is_an_error():
    with pytest.raises(ScenarioError, match="key.path=value"):
        LoadScenario("planar_clear", overrides=["safety.threshold"])
    with pytest.raises(ScenarioError, match="unknown key 'safety.nope'"):
        LoadScenario("planar_clear", overrides=["safety.nope=1"])
    with pytest.raises(ScenarioError, match="humans.9"):
        LoadScenario("planar_clear", overrides=["humans.9.radius=1"])


def test_unknown_scenario_lists_the_builtins():
    with pytest.raises(FileNotFoundError, match="planar_clear"):
        LoadScenario("no_such_scenario")


def test_exactly_one_source():
    with pytest.raises(ValueError):
        LoadScenario()
    with pytest.raises(ValueError):
        LoadScenario("planar_clear", data="name: x")


def test_an_empty_scenario_file_is_an_error(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("# nothing but a comment\n")
    with pytest.raises(ScenarioError, match=r"empty\.yaml: the scenario is empty"):
        LoadScenario(path)


def test_a_file_that_is_not_utf8_names_the_file(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("name: caf\xe9\n".encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"latin1\.yaml: not a UTF-8 text file"):
        LoadScenario(path)


def test_tagged_values_in_directives_reach_drake():
    scenario = LoadScenario(data="""
name: tagged
directives:
  - add_weld: {parent: world, child: a::b, X_PC: {rotation: !Rpy {deg: [0, 0, 90]}}}
""")
    rotation = scenario.directives[0].add_weld.X_PC.rotation
    assert list(rotation.value.deg) == [0.0, 0.0, 90.0]


@pytest.mark.parametrize("weights, message", [
    ("{elbow: 2.0}", "unknown body region 'elbow'"),
    ("{hand: 0.0}", "must be a finite number > 0"),
    ("{hand: -1}", "must be a finite number > 0"),
])
def test_bad_region_weights_are_refused(weights, message):
    with pytest.raises(ScenarioError, match=f"safety.region_weights.*{message}"):
        LoadScenario(data=f"name: w\nsafety: {{region_weights: {weights}}}\n")
