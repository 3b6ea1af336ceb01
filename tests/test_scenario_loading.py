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
    assert [h.radius for h in s.obstacles] == [0.2, 0.2]


def test_defaults_live_in_the_dataclasses():
    s = LoadScenario(data="name: x")
    assert s.perception.rate_hz == 1000.0 and s.perception.latency_s == 0.0
    assert s.simulation.control_period == 1e-3
    assert s.safety.enabled and s.safety.activation is None


def test_overrides_apply_with_yaml_values():
    s = LoadScenario("planar_clear", overrides=["safety.threshold=0.5", "safety.enabled=false",
                                                "obstacles.1.radius=0.25",
                                                "task.times=[0, 3]"])
    assert s.safety.threshold == 0.5
    assert s.safety.enabled is False
    assert s.obstacles[1].radius == 0.25
    assert s.task.times == [0.0, 3.0]


@pytest.mark.parametrize("text, field", [
    ("safety: {thresh: 1}", "safety.thresh"),
    ("obstacles: [{nme: a}]", "obstacles[0].nme"),
    ("safety: {km: abc}", "safety.km"),
    ("safety: {v_min: 0.1}", "safety.v_min"),
    ("safety: {d_min: 0.9}", "safety.d_max"),
    ("obstacles: [{radius: -1}]", "obstacles[0].radius"),
    ("obstacles: [{shape: cube}]", "obstacles[0].shape"),
    ("obstacles: [{positions: [[0, 0]]}]", "obstacles[0].positions[0]"),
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
    ("obstacles: [{shape: sphere, length: 2}]", "obstacles[0].length"),
    ("perception: {seed: -1}", "perception.seed"),
    ("perception: {velocity_filter_s: -1}", "perception.velocity_filter_s"),
])
def test_bad_values_name_the_field(text, field):
    with pytest.raises(ScenarioError, match=r"<data>") as e:
        LoadScenario(data=text)
    assert field in str(e.value)


CAMERA = "perception: {kind: camera, stale_timeout_s: 0.2, cameras: [%s]}"


@pytest.mark.parametrize("text, field, words", [
    ("perception: {kind: lidar}", "perception.kind", "'truth' or 'camera'"),
    ("perception: {drop_probability: 1.5}", "perception.drop_probability", "[0, 1]"),
    ("perception: {drop_probability: -0.1}", "perception.drop_probability", "[0, 1]"),
    ("perception: {drop_probability: .nan}", "perception.drop_probability", "[0, 1]"),
    ("perception: {frozen: [[2, 1]]}", "perception.frozen[0]", "end > start"),
    ("perception: {invalid: [[0, .inf]]}", "perception.invalid[0]", "end > start"),
    ("perception: {invalid: [[1]]}", "perception.invalid[0]", "[start, end]"),
    ("perception: {dropouts: [[0, 1], [3, 3]]}", "perception.dropouts[1]", "end > start"),
    ("perception: {latency_spikes: [[0, 1]]}", "perception.latency_spikes[0]", "extra_s"),
    ("perception: {latency_spikes: [[0, 1, -0.1]]}", "perception.latency_spikes[0]",
     "extra_s >= 0"),
    ("perception: {latency_spikes: [[1, 0, 0.1]]}", "perception.latency_spikes[0]",
     "end > start"),
    ("perception: {zero_frames: [[0, 1]]}", "perception.zero_frames", "'camera' only"),
    ("perception: {kind: camera, stale_timeout_s: 0.2}", "perception.cameras",
     "at least one camera"),
    (CAMERA % "{width: 4}", "perception.cameras[0].width", ">= 8"),
    (CAMERA % "{height: 7}", "perception.cameras[0].height", ">= 8"),
    (CAMERA % "{fov_y_deg: 180}", "perception.cameras[0].fov_y_deg", "(0, 180)"),
    (CAMERA % "{fov_y_deg: 0}", "perception.cameras[0].fov_y_deg", "(0, 180)"),
    (CAMERA % "{min_depth_m: 0}", "perception.cameras[0].min_depth_m", "> 0"),
    (CAMERA % "{min_depth_m: 2, max_depth_m: 1}", "perception.cameras[0].max_depth_m",
     "> min_depth_m"),
    (CAMERA % "{fps: 0}", "perception.cameras[0].fps", "> 0"),
    (CAMERA % "{noise: {baseline_m: 0}}", "perception.cameras[0].noise.baseline_m", "> 0"),
    (CAMERA % "{noise: {sigma_disparity_px: -1}}",
     "perception.cameras[0].noise.sigma_disparity_px", ">= 0"),
    (CAMERA % "{noise: {hole_fraction: 1.0}}", "perception.cameras[0].noise.hole_fraction",
     "[0, 1)"),
    (CAMERA % "{noise: {seed: -1}}", "perception.cameras[0].noise.seed", ">= 0"),
    (CAMERA % "{position: [0, 0]}", "perception.cameras[0].position", "3-vector"),
    (CAMERA % "{position: [1, 1, 1], look_at: [1, 1, 1]}", "perception.cameras[0].look_at",
     "differ"),
    (CAMERA % "{name: a}, {name: a}", "perception.cameras[1].name", "unique"),
    ("perception: {pipeline: {latency_s: -0.01}}", "perception.pipeline.latency_s", ">= 0"),
    ("perception: {pipeline: {background_frames: 0}}", "perception.pipeline.background_frames",
     ">= 1"),
    ("perception: {pipeline: {background_tolerance_m: 0}}",
     "perception.pipeline.background_tolerance_m", "> 0"),
    ("perception: {pipeline: {robot_margin_m: -0.1}}", "perception.pipeline.robot_margin_m",
     ">= 0"),
    ("perception: {pipeline: {voxel_size_m: 0}}", "perception.pipeline.voxel_size_m", "> 0"),
    ("perception: {pipeline: {min_cluster_points: 0}}",
     "perception.pipeline.min_cluster_points", ">= 1"),
    ("perception: {pipeline: {unseen_depth_m: -1}}", "perception.pipeline.unseen_depth_m",
     ">= 0"),
    ("perception: {pipeline: {radius_margin_m: -1}}", "perception.pipeline.radius_margin_m",
     ">= 0"),
    ("perception: {pipeline: {pixel_stride: 0}}", "perception.pipeline.pixel_stride", ">= 1"),
    ("perception: {tracker: {process_noise: 0}}", "perception.tracker.process_noise", "> 0"),
    ("perception: {tracker: {measurement_noise_m: 0}}",
     "perception.tracker.measurement_noise_m", "> 0"),
    ("perception: {tracker: {gate_m: -1}}", "perception.tracker.gate_m", "> 0"),
    ("perception: {pipeline: {min_valid_fraction: 1.0}}",
     "perception.pipeline.min_valid_fraction", "in [0, 1)"),
    ("perception: {tracker: {track_timeout_s: 0}}", "perception.tracker.track_timeout_s",
     "> 0"),
    ("perception: {tracker: {unseen_growth_m_s: -1}}", "perception.tracker.unseen_growth_m_s",
     ">= 0"),
    # the cameras share one fps (CameraPerception takes all their frames at one tick)
    (CAMERA % "{name: a, fps: 30}, {name: b, fps: 15}", "perception.cameras[1].fps",
     "share one fps"),
    # 0.09 s pipeline latency + 1/30 s frame interval of the slowest camera = 0.123 s
    ("perception: {kind: camera, stale_timeout_s: 0.12, cameras: [{name: a}, {name: b}]}",
     "perception.stale_timeout_s", "slowest camera + the control period (0.1243 s)"),
    # fresh data is up to latency + 1/fps + one control period old: 0.124 s is too little
    ("perception: {kind: camera, stale_timeout_s: 0.124, cameras: [{}]}",
     "perception.stale_timeout_s", "(0.1243 s), or a healthy camera's frames would be stale"),
])
def test_bad_perception_values_name_the_field(text, field, words):
    with pytest.raises(ScenarioError, match=r"<data>") as e:
        LoadScenario(data=text)
    assert f"{field} " in str(e.value) and words in str(e.value), str(e.value)


def test_good_perception_configs_load():
    s = LoadScenario(data=CAMERA % "{name: front}, {name: side, fps: 30}")
    assert s.perception.kind == "camera" and [c.fps for c in s.perception.cameras] == [30, 30]
    s = LoadScenario(data="perception: {kind: camera, stale_timeout_s: 0.125, cameras: [{}]}")
    assert s.perception.stale_timeout_s == 0.125
    s = LoadScenario(data="perception: {drop_probability: 0.5, frozen: [[1, 2]], invalid: "
                          "[[3, 4]], latency_spikes: [[5, 6, 0]]}")
    assert s.perception.latency_spikes == [[5.0, 6.0, 0.0]]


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
    assert LoadScenario(data=f"obstacles: [{{name: {name}}}]").obstacles[0].name == name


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
    with pytest.raises(ScenarioError, match="obstacles.9"):
        LoadScenario("planar_clear", overrides=["obstacles.9.radius=1"])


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
