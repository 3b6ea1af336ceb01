"""The configs next to what they configure: one rule per field, checked the same way by the
loader and by the systems that take a config; the planner names; the renamed ``humans:``
key; Drake's config types (``lcm_buses``, the plant config); ``--set`` for every key."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

from drake_safety.scenario import (
    LoadScenario,
    PerceptionConfig,
    Scenario,
    ScenarioDeprecationWarning,
    ScenarioError,
    StereoNoiseConfig,
)

# ------------------------------------------------------------------- one rule per field


def _load_file(tmp_path, text, name="bad.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return LoadScenario(path)


@pytest.mark.parametrize("text, field, words", [
    # drop_probability: [0, 1] (it was [0, 1) in scenario.py and sphere_perception.py, [0, 1]
    # in camera_perception.py)
    ("perception: {drop_probability: 1.01}", "perception.drop_probability", "[0, 1]"),
    ("perception: {drop_probability: -0.01}", "perception.drop_probability", "[0, 1]"),
    # the cameras' fps: > 0 each, and one fps for all (was checked at build time only)
    ("perception: {kind: camera, stale_timeout_s: 0.3, cameras: [{fps: -30}]}",
     "perception.cameras[0].fps", "> 0"),
    ("perception: {kind: camera, stale_timeout_s: 0.3, cameras: [{name: a}, "
     "{name: b, fps: 60}]}", "perception.cameras[1].fps", "share one fps"),
    # camera names: unique and non-empty
    ("perception: {kind: camera, stale_timeout_s: 0.3, cameras: [{name: a}, {name: a}]}",
     "perception.cameras[1].name", "unique"),
    ("perception: {kind: camera, stale_timeout_s: 0.3, cameras: [{name: ''}]}",
     "perception.cameras[0].name", "non-empty"),
    # hole_fraction: [0, 1) (camera_model.py had [0, 1])
    ("perception: {cameras: [{noise: {hole_fraction: 1.0}}]}",
     "perception.cameras[0].noise.hole_fraction", "[0, 1)"),
    # background_tolerance_m: > 0 (DepthPipeline had >= 0)
    ("perception: {pipeline: {background_tolerance_m: 0.0}}",
     "perception.pipeline.background_tolerance_m", "> 0"),
    ("replanner: {planner: prm}", "replanner.planner", "'direct', 'rrt_connect', 'trajopt'"),
    ("lcm_buses: {default: {lcm_url: 'not a url'}}", "lcm_buses.default.lcm_url",
     "'memq://'"),
    ("lcm_buses: {'bad name': {lcm_url: 'memq://'}}", "lcm_buses.bad name", "bus name"),
    ("lcm_buses: {hw: {channel_suffix: 'a b'}}", "lcm_buses.hw.channel_suffix", "spaces"),
])
def test_a_malformed_value_names_the_field_and_the_file(tmp_path, text, field, words):
    with pytest.raises(ScenarioError) as e:
        _load_file(tmp_path, f"name: bad\n{text}\n")
    message = str(e.value)
    assert message.startswith(str(tmp_path / "bad.yaml")), message
    assert f"{field} " in message and words in message, message


def test_every_frame_dropped_is_a_valid_fault_test():
    """drop_probability 1: a sensor dead from the start. The scenario loads, and the output
    is stale from the first tick on: a controlled stop, and the arm never moves."""
    from drake_safety.planning.mode_machine import Mode
    from drake_safety.run import SimulateScenario

    scenario = LoadScenario("planar_pass", overrides=["perception.drop_probability=1.0"])
    assert scenario.perception.drop_probability == 1.0
    result = SimulateScenario(scenario, duration=0.3)
    mode, x = result.log["mode"][:, 0], result.log["measured_state"]
    assert (mode[1:] == Mode.FAULT).all() and result.summary["faults"] == 1
    nq = len(scenario.robot.initial_q)
    assert np.abs(x[:, :nq] - scenario.robot.initial_q).max() < 1e-3
    assert not result.summary["goal_reached"]


def test_the_systems_refuse_with_the_loaders_rule():
    """SpherePerception and the stereo noise check their config with its Validate: the
    loader's message, the field's path."""
    from drake_safety.perception.camera_model import CameraIntrinsics, stereo_depth_sigma
    from drake_safety.systems.sphere_perception import SpherePerception

    with pytest.raises(ScenarioError, match=r"^SpherePerception: perception.drop_probability "
                                            r"must be in \[0, 1\]"):
        SpherePerception(PerceptionConfig(drop_probability=1.5))
    SpherePerception(PerceptionConfig(drop_probability=1.0))  # a dead sensor: allowed
    k = CameraIntrinsics.FromFov(64, 48, 58.0)
    with pytest.raises(ScenarioError, match=r"noise.hole_fraction must be in \[0, 1\)"):
        stereo_depth_sigma(1.0, k, StereoNoiseConfig(hole_fraction=1.0))


def test_add_depth_cameras_refuses_names_used_twice():
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from drake_safety.perception.config import DepthCameraConfig
    from drake_safety.perception.depth_camera import AddDepthCameras

    builder = DiagramBuilder()
    _, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    with pytest.raises(ScenarioError, match=r"cameras\[1\].name must be a unique"):
        AddDepthCameras(builder, scene_graph, [DepthCameraConfig(name="a"),
                                               DepthCameraConfig(name="a")])


def test_every_config_validates_its_defaults():
    s = Scenario()
    for f in dataclasses.fields(s):
        value = getattr(s, f.name)
        if hasattr(value, "Validate"):
            value.Validate("<defaults>", f.name)


# --------------------------------------------------------------------------- planner names


def test_planner_names_match_the_registry():
    from drake_safety.planning.config import PLANNER_NAMES
    from drake_safety.planning.registry import PLANNERS

    assert sorted(PLANNER_NAMES) == sorted(PLANNERS)


def test_the_scenario_does_not_import_the_planners():
    code = ("import sys; from drake_safety.scenario import LoadScenario; "
            "LoadScenario(data='replanner: {planner: trajopt}'); "
            "print(sorted(m for m in sys.modules if m.startswith('drake_safety.planning')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert json.loads(out.replace("'", '"')) == ["drake_safety.planning",
                                                  "drake_safety.planning.config"]


# ----------------------------------------------------------------- humans: -> obstacles:

OLD = """name: old
humans:
  - {name: ball, radius: 0.25, positions: [[1.0, 0.0, 0.5]], times: [0.0]}
"""


def test_the_old_humans_key_loads_with_a_deprecation_warning(tmp_path):
    path = tmp_path / "old_key.yaml"
    path.write_text(OLD)
    with pytest.warns(DeprecationWarning, match=r"old_key\.yaml: the key 'humans' is "
                                                r"deprecated: it is 'obstacles' now"):
        s = LoadScenario(path)
    assert [(o.name, o.radius) for o in s.obstacles] == [("ball", 0.25)]
    new = LoadScenario(data=OLD.replace("humans:", "obstacles:"))
    assert s.obstacles == new.obstacles


def test_the_new_key_loads_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = LoadScenario(data=OLD.replace("humans:", "obstacles:"))
    assert s.obstacles[0].name == "ball"


def test_the_deprecation_is_a_note_on_stderr(tmp_path):
    """Python hides DeprecationWarnings of library code; this one is about the user's file."""
    path = tmp_path / "old_key.yaml"
    path.write_text(OLD)
    code = f"from drake_safety.scenario import LoadScenario; LoadScenario({str(path)!r})"
    err = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stderr
    assert "DeprecationWarning" in err and "old_key.yaml" in err and "'obstacles'" in err


def test_both_keys_are_an_error():
    with pytest.raises(ScenarioError, match="both 'humans' .deprecated. and 'obstacles'"):
        LoadScenario(data=OLD + "obstacles: []\n")


def test_an_old_override_still_works_with_a_warning():
    with pytest.warns(ScenarioDeprecationWarning, match="override 'humans.0.radius=0.3'"):
        s = LoadScenario("planar_clear", overrides=["humans.0.radius=0.3"])
    assert s.obstacles[0].radius == 0.3
    with pytest.warns(ScenarioDeprecationWarning), pytest.raises(ScenarioError,
                                                                 match="'humans.9.radius=1'"):
        LoadScenario("planar_clear", overrides=["humans.9.radius=1"])


def test_scenario_humans_is_a_deprecated_alias():
    s = LoadScenario("planar_clear")
    with pytest.warns(DeprecationWarning, match="Scenario.obstacles"):
        assert s.humans is s.obstacles


def test_no_builtin_scenario_uses_the_old_key():
    from drake_safety.resources import available_scenarios

    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioDeprecationWarning)
        for name in available_scenarios():
            LoadScenario(name)


# ------------------------------------------------------------------- Drake's config types


def test_lcm_buses_default_to_one_in_process_bus():
    s = LoadScenario(data="name: x")
    assert list(s.lcm_buses) == ["default"] and s.lcm_buses["default"].lcm_url == "memq://"


def test_lcm_buses_from_a_file_and_an_override_reach_drake():
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import ApplyLcmBusConfig

    s = LoadScenario(data="lcm_buses: {hardware: {lcm_url: 'memq://hw', channel_suffix: _HW}}",
                     overrides=["lcm_buses.default.defer_initialization=true"])
    assert sorted(s.lcm_buses) == ["default", "hardware"]  # added to the default bus
    assert s.lcm_buses["hardware"].channel_suffix == "_HW"
    assert s.lcm_buses["default"].defer_initialization
    buses = ApplyLcmBusConfig(lcm_buses=s.lcm_buses, builder=DiagramBuilder())
    assert sorted(buses.GetAllBusNames()) == ["default", "hardware"]


def test_an_unknown_lcm_key_names_its_path():
    with pytest.raises(ScenarioError, match="unknown key 'lcm_buses.hw.lcm_uri'"):
        LoadScenario(data="lcm_buses: {hw: {lcm_uri: 'memq://'}}")
    with pytest.raises(ScenarioError, match="'lcm_buses.hw.defer_initialization' must be bool"):
        LoadScenario(data="lcm_buses: {hw: {defer_initialization: 3}}")


def test_the_plant_config_makes_the_diagrams_plant():
    """simulation.time_step as Drake's MultibodyPlantConfig: AddMultibodyPlant with it makes
    the plant AddMultibodyPlantSceneGraph(builder, time_step) makes (diagram.py's)."""
    from pydrake.multibody.plant import AddMultibodyPlant, AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    sim = LoadScenario(data="simulation: {time_step: 5e-4}").simulation
    ours, _ = AddMultibodyPlant(sim.plant_config(), DiagramBuilder())
    theirs, _ = AddMultibodyPlantSceneGraph(DiagramBuilder(), sim.time_step)
    for getter in ("time_step", "get_contact_model", "get_discrete_contact_approximation",
                   "get_contact_surface_representation", "get_adjacent_bodies_collision_filters",
                   "get_sap_near_rigid_threshold"):
        assert getattr(ours, getter)() == getattr(theirs, getter)(), getter


# ------------------------------------------------------------------ --set for every key


def _leaves(value, path):
    """(dotted path, value) of every leaf field of a loaded scenario (lists of configs by
    index, as --set addresses them; directives and lcm_buses are Drake types: left out)."""
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            if f.name in ("directives", "lcm_buses"):
                continue
            yield from _leaves(getattr(value, f.name), f"{path}.{f.name}" if path else f.name)
    elif isinstance(value, list) and value and dataclasses.is_dataclass(value[0]):
        for k, item in enumerate(value):
            yield from _leaves(item, f"{path}.{k}")
    else:
        yield path, value


@pytest.mark.parametrize("name", ["planar_clear", "crs_two_people_camera"])
def test_set_works_for_every_key(name):
    """Every leaf of a built-in scenario (plain obstacles, people and their motions, cameras),
    addressed by its dotted path and set to its own value as YAML: it loads and holds it."""
    base = LoadScenario(name)
    leaves = list(_leaves(base, ""))
    assert len(leaves) > 100
    assert any(p.startswith("obstacles.") for p, _ in leaves) or name != "planar_clear"
    for path, value in leaves:
        s = LoadScenario(name, overrides=[f"{path}={json.dumps(value)}"])
        got = s
        for part in path.split("."):
            got = got[int(part)] if part.isdigit() else getattr(got, part)
        assert got == value, path


@pytest.mark.parametrize("override, check", [
    ("safety.clearance.standoff_m=0.01", lambda s: s.safety.clearance.standoff_m == 0.01),
    ("obstacles.1.positions=[[1, 0, 0.5], [0.5, 0, 0.5]]",
     lambda s: s.obstacles[1].positions[1] == [0.5, 0.0, 0.5]),
    ("obstacles.0.positions.0.2=0.75", lambda s: s.obstacles[0].positions[0][2] == 0.75),
    ("safety.region_weights={hand: 0.5}", lambda s: s.safety.region_weights == {"hand": 0.5}),
    ("perception.dropouts=[[1.0, 1.5]]", lambda s: s.perception.dropouts == [[1.0, 1.5]]),
    ("safety.activation=null", lambda s: s.safety.activation is None),
    ("lcm_buses.default.lcm_url=udpm://239.255.76.67:7667?ttl=0",
     lambda s: s.lcm_buses["default"].lcm_url == "udpm://239.255.76.67:7667?ttl=0"),
])
def test_set_nested_list_and_map_keys(override, check):
    assert check(LoadScenario("planar_clear", overrides=[override]))


def test_the_cli_set_reaches_the_scenario(tmp_path):
    from drake_safety.cli import main

    out = tmp_path / "d.dot"
    assert main(["diagram", "planar_clear", "--out", str(out), "--set", "obstacles.0.radius=0.3",
                 "--set", "perception.cameras=[]", "--set", "safety.clearance.full_m=0.03"]) == 0
    assert out.exists()
    assert main(["diagram", "planar_clear", "--out", str(out),
                 "--set", "perception.drop_probability=2"]) == 2
