"""The scenario: one ``Scenario`` dataclass, mirroring a file in diagrams/, composed of the
configs that live next to what they configure.

=========================  ===============================================================
``robot``, ``simulation``,  station_config.py (``RobotConfig``, ``SimulationConfig``,
``visualization``,          ``VisualizationConfig``; ``lcm_buses``: name -> Drake's
``lcm_buses``               ``DrakeLcmParams``)
``task``, ``replanner``     planning/config.py (``TaskConfig``, ``ReplannerConfig``)
``obstacles``               bodies/config.py (``ObstacleConfig``)
``people``                  bodies/person.py (``PersonConfig``)
``perception``              perception/config.py (``PerceptionConfig`` and its cameras,
                            pipeline and tracker)
``safety``                  safety_config.py (``SafetyConfig``, ``ClearanceConfig``)
``controller``              controller_config.py (``ControllerConfig``)
=========================  ===============================================================

Each config validates its own fields (``Validate(where, path)``, one rule per field);
``ValidateScenario`` calls them in turn, handing each what it needs of the others (the joint
count, ``robot.initial_q``, the control period). The YAML plumbing (parsing, tags, ``--set``
overrides, unknown keys, deprecated keys) is scenario_yaml.py.

``LoadScenario(filename=... | data=..., overrides=[...])`` parses with Drake's
``yaml_load_typed`` (unknown keys are errors), applies ``--set key.path=value`` overrides and
validates every range, raising ``ScenarioError`` that names the file and the field.

Defaults live in the dataclasses; a scenario file only states what differs. Every config class
is importable from here too (``from drake_safety.scenario import PerceptionConfig``).
"""

import dataclasses
import pathlib
import re
import warnings
from dataclasses import field

from pydrake.lcm import DrakeLcmParams
from pydrake.multibody.parsing import ModelDirective

from drake_safety.bodies.config import HumanBodyConfig, ObstacleConfig, ValidateObstacles
from drake_safety.bodies.person import PersonConfig
from drake_safety.controller_config import ControllerConfig
from drake_safety.perception.config import (
    CameraPipelineConfig,
    DepthCameraConfig,
    PerceptionConfig,
    StereoNoiseConfig,
    TrackerConfig,
)
from drake_safety.planning.config import PLANNER_NAMES, ReplannerConfig, TaskConfig
from drake_safety.safety_config import ClearanceConfig, SafetyConfig
from drake_safety.scenario_yaml import (
    ApplyOverrides,
    CheckKeys,
    LoadTyped,
    ReadMapping,
    RenameDeprecatedKeys,
    ScenarioDeprecationWarning,
)
from drake_safety.station_config import (
    DefaultLcmBuses,
    HardwareConfig,
    RobotConfig,
    SimulationConfig,
    ValidateLcmBuses,
    VisualizationConfig,
)
from drake_safety.validation import ScenarioError, require

__all__ = [
    "PLANNER_NAMES", "CameraPipelineConfig", "ClearanceConfig", "ControllerConfig",
    "DepthCameraConfig", "HardwareConfig", "HumanBodyConfig", "LoadScenario", "ObstacleConfig",
    "PerceptionConfig", "PersonConfig", "ReplannerConfig", "RobotConfig", "SafetyConfig",
    "Scenario", "ScenarioDeprecationWarning", "ScenarioError", "ScenarioSource",
    "SimulationConfig", "StereoNoiseConfig", "TaskConfig", "TrackerConfig", "ValidateScenario",
    "VisualizationConfig",
]

#: Scenario keys under their old names: old -> new. ``humans:`` held plain obstacles (spheres
#: and capsules: objects as well as body parts), never people (``people:``).
RENAMED_KEYS = {"humans": "obstacles"}


@dataclasses.dataclass
class Scenario:
    """A complete diagram to simulate. Mirrors a file in diagrams/."""

    name: str = "scenario"
    description: str = ""
    robot: RobotConfig = field(default_factory=RobotConfig)
    #: The rest of the world as Drake model directives (add_model, add_weld, add_frame), the
    #: way manipulation's scenarios write them; processed after the arm is added (world.py).
    directives: list[ModelDirective] = field(default_factory=list)
    task: TaskConfig = field(default_factory=TaskConfig)
    #: Plain obstacles (spheres and capsules on keyframes): obstacle ids 0..H-1. (The key was
    #: ``humans:``; files that still use it load, with a deprecation warning.)
    obstacles: list[ObstacleConfig] = field(default_factory=list)
    #: People (bodies/person.py: a skeleton of spheres with body regions, scripted motions):
    #: one obstacle each, ids H..H+P-1 after the plain obstacles.
    people: list[PersonConfig] = field(default_factory=list)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    replanner: ReplannerConfig = field(default_factory=ReplannerConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    visualization: VisualizationConfig = field(default_factory=VisualizationConfig)
    #: LCM buses by name (Drake's ``LcmBuses`` shape, as the manipulation course's scenarios
    #: have it), for the hardware station's drivers. The default bus is in-process
    #: (``memq://``); a file's buses are added to it (``yaml_load_typed`` merges maps).
    lcm_buses: dict[str, DrakeLcmParams] = field(default_factory=DefaultLcmBuses)
    #: The station's LCM channels, rates and watchdog (``MakeSafetyStation(hardware=True)``,
    #: ``drake-safety station``).
    hardware: HardwareConfig = field(default_factory=HardwareConfig)

    @property
    def humans(self) -> list[ObstacleConfig]:
        """Deprecated: ``obstacles``."""
        warnings.warn("Scenario.humans is deprecated: use Scenario.obstacles",
                      DeprecationWarning, stacklevel=2)
        return self.obstacles


def LoadScenario(filename=None, data: str | None = None, overrides=()) -> Scenario:
    """Load and validate a scenario from a YAML file or a YAML string.

    Args:
        filename: path, or a built-in scenario name (see ``resources.resolve_scenario_path``).
        data: YAML text (instead of ``filename``).
        overrides: ``"key.path=value"`` strings applied on top (values parsed as YAML), e.g.
            ``"safety.threshold=0.5"`` or ``"obstacles.0.radius=0.25"``.

    Raises:
        ScenarioError: malformed YAML, unknown keys, wrong types, impossible values; the message
            names the file (or "<data>") and the field.

    Warns:
        ScenarioDeprecationWarning: a key under its old name (``humans:``), in the file or
            in an override; the message names the file.
    """
    if (filename is None) == (data is None):
        raise ValueError("give exactly one of filename= or data=")
    if filename is not None:
        from drake_safety.resources import resolve_scenario_path

        path = resolve_scenario_path(filename)
        where = str(path)
        try:
            text = pathlib.Path(path).read_text(encoding="utf-8")
        except UnicodeDecodeError as e:
            raise ScenarioError(f"{where}: not a UTF-8 text file ({e.reason} at byte "
                                f"{e.start})") from None
        except OSError as e:
            raise ScenarioError(f"{where}: cannot be read: {e.strerror}") from None
    else:
        where, text = "<data>", data
    raw = ReadMapping(text, where)
    RenameDeprecatedKeys(raw, RENAMED_KEYS, where)
    ApplyOverrides(raw, overrides, where, RENAMED_KEYS)
    CheckKeys(raw, Scenario, "", where)
    if filename is not None and "name" not in raw:  # the file's stem, made a safe name
        raw["name"] = re.sub(r"[^A-Za-z0-9_.-]", "_", pathlib.Path(where).stem).strip(".")
    scenario = LoadTyped(Scenario, raw, where)
    ValidateScenario(scenario, where)
    scenario._source = where  # noqa: SLF001 - where errors found later point (ScenarioSource)
    return scenario


def ScenarioSource(scenario: Scenario) -> str:
    """Where a scenario came from, for error messages: its file (or "<data>") when it was
    loaded by :func:`LoadScenario`, else ``scenario 'NAME'``."""
    return getattr(scenario, "_source", None) or f"scenario '{scenario.name}'"


def ValidateScenario(s: Scenario, where: str = "<scenario>", num_joints: int | None = None):
    """Every config's ``Validate``, with what each needs of the others. Raises ScenarioError.

    Args:
        num_joints: the arm's joint count (the model's, once it is parsed); None: the size of
            ``robot.initial_q``.
    """
    require(re.fullmatch(r"[A-Za-z0-9_.-]+", s.name or "") is not None
            and s.name not in (".", ".."), where, "name",
            f"must be letters, digits, '_', '-' or '.', got {s.name!r} (it names the output)")
    s.robot.Validate(where, "robot", num_joints=num_joints)
    s.task.Validate(where, "task", initial_q=s.robot.initial_q)
    ValidateObstacles(s.obstacles, s.people, where)
    s.perception.Validate(where, "perception", control_period=s.simulation.control_period)
    s.safety.Validate(where, "safety")
    s.replanner.Validate(where, "replanner", control_period=s.simulation.control_period)
    s.controller.Validate(where, "controller", num_joints=len(s.robot.initial_q))
    s.simulation.Validate(where, "simulation")
    s.visualization.Validate(where, "visualization")
    ValidateLcmBuses(s.lcm_buses, where, "lcm_buses")
    s.hardware.Validate(where, "hardware", buses=s.lcm_buses)
