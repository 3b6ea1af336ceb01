"""The station's configs: the arm (``robot:``), the simulation's clocks (``simulation:``),
Meshcat (``visualization:``) and the LCM buses (``lcm_buses:``), with their validation.

Drake's own config types where a field maps onto one: ``lcm_buses`` is Drake's
``LcmBuses`` shape, a map of bus name -> ``DrakeLcmParams`` (as the manipulation course's
``Scenario`` has it), for the hardware station's drivers; ``SimulationConfig.plant_config()``
is the ``MultibodyPlantConfig`` of ``simulation.time_step`` (Drake's other plant defaults).
"""

import dataclasses
import re
from dataclasses import field

from pydrake.lcm import DrakeLcmParams
from pydrake.multibody.plant import MultibodyPlantConfig

from drake_safety.validation import finite, join, require

#: The in-process LCM (no network traffic) of the default bus: a simulation talks to nobody
#: unless a scenario names a bus (``lcm_buses: {default: {lcm_url: "udpm://..."}}``).
DEFAULT_LCM_URL = "memq://"


def DefaultLcmBuses() -> dict[str, DrakeLcmParams]:
    """``{"default": DrakeLcmParams(lcm_url="memq://")}``."""
    return {"default": DrakeLcmParams(lcm_url=DEFAULT_LCM_URL)}


def ValidateLcmBuses(buses: dict, where: str = "<config>", path: str = "lcm_buses"):
    """Bus names are non-empty words; each ``lcm_url`` is "" (LCM's default: $LCM_DEFAULT_URL
    or udpm) or a ``provider://`` URL (memq://, udpm://239.255.76.67:7667?ttl=0, file://...);
    ``channel_suffix`` is a string and ``defer_initialization`` a bool (the loader's types)."""
    require(isinstance(buses, dict), where, path, f"must be a mapping of bus names, got {buses!r}")
    for name, params in buses.items():
        f = f"{path}.{name}"
        require(isinstance(name, str) and re.fullmatch(r"[A-Za-z0-9_.-]+", name) is not None,
                where, f,
                f"is not a bus name (letters, digits, '_', '-' or '.'), got {name!r}")
        require(isinstance(params, DrakeLcmParams), where, f,
                f"must be DrakeLcmParams (lcm_url, channel_suffix, defer_initialization), got "
                f"{params!r}")
        url = params.lcm_url
        require(url == "" or re.fullmatch(r"[a-z][a-z0-9+.-]*://\S*", url) is not None, where,
                f"{f}.lcm_url",
                f"must be '' (LCM's default) or a URL such as 'memq://' or "
                f"'udpm://239.255.76.67:7667?ttl=0', got {url!r}")
        require(re.fullmatch(r"\S*", params.channel_suffix) is not None, where,
                f"{f}.channel_suffix", f"must not contain spaces, got {params.channel_suffix!r}")


@dataclasses.dataclass
class RobotConfig:
    """The arm: model, sphere sets, initial configuration."""

    #: The arm (SDFormat or URDF; a ``package://`` URL or a file path). It is added to the
    #: world before the ``directives``; a floating root body is welded at the world origin.
    model_url: str = "package://drake_safety/planar_3dof.sdf"
    #: Its sphere sets (``drake-safety spheres MODEL --out FILE`` generates them).
    spheres_url: str = "package://drake_safety/planar_3dof.spheres.yaml"
    initial_q: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    #: The arm's model-instance name in the world, as ``directives`` refer to it
    #: (``crs_a460::base``); "" = the stem of ``model_url``.
    model_name: str = ""
    #: The controller's own model of the arm (world.py): "" = ``model_url``. Another file with
    #: the same joints (other masses, say) studies model mismatch.
    controller_model_url: str = ""
    #: A frame of the arm whose origin is logged as ``ee_position``; when the model has no such
    #: frame, the origin of the last body carrying spheres is logged instead.
    tool_frame: str = "tool"



    def Validate(self, where: str = "<config>", path: str = "robot",
                 num_joints: int | None = None):
        """Args: num_joints: the arm's joints (None: ``initial_q``'s size)."""
        n = len(self.initial_q) if num_joints is None else num_joints
        require(finite(self.initial_q), where, join(path, "initial_q"), "must be finite numbers")
        require(len(self.initial_q) == n, where, join(path, "initial_q"),
                f"must have {n} entries")


@dataclasses.dataclass
class SimulationConfig:
    """How long, and the two clocks: the plant's step and the control period."""

    duration_s: float = 8.0
    #: Discrete MultibodyPlant step [s].
    time_step: float = 1e-3
    #: Control (danger evaluation, planner) period [s]: 1 kHz in the paper.
    control_period: float = 1e-3

    def plant_config(self) -> MultibodyPlantConfig:
        """Drake's ``MultibodyPlantConfig`` of this plant step (``AddMultibodyPlant(config,
        builder)``): the plant ``AddMultibodyPlantSceneGraph(builder, time_step)`` makes."""
        return MultibodyPlantConfig(time_step=self.time_step)

    def Validate(self, where: str = "<config>", path: str = "simulation"):
        for name in ("duration_s", "time_step", "control_period"):
            v = getattr(self, name)
            require(finite([v]) and v > 0, where, join(path, name), f"must be > 0, got {v}")
        ratio = self.control_period / self.time_step
        require(ratio >= 1 - 1e-9 and abs(ratio - round(ratio)) < 1e-6, where,
                join(path, "time_step"),
                f"must divide {join(path, 'control_period')} ({self.control_period}) a whole "
                f"number of times, got {self.time_step}: a coarser plant step would run the PID "
                "slower than the control rate")


@dataclasses.dataclass
class VisualizationConfig:
    """What Meshcat shows, and how often."""

    #: Meshcat publish period [s] (~30 Hz, decoupled from the 1 kHz control rate).
    publish_period: float = 1.0 / 30.0
    show_spheres: bool = True
    show_critical_points: bool = True
    #: Meshcat's floor grid at z = 0. The planar worlds turn it off: their arm and obstacles
    #: reach below z = 0 and would look buried in it.
    show_grid: bool = True

    def Validate(self, where: str = "<config>", path: str = "visualization"):
        require(finite([self.publish_period]) and self.publish_period > 0, where,
                join(path, "publish_period"), f"must be > 0, got {self.publish_period}")


@dataclasses.dataclass
class HardwareConfig:
    """The station's LCM interface (``hardware:``): what a real arm's driver, a real sphere
    source or ``drake-safety station`` speaks with ``MakeSafetyStation(scenario,
    hardware=True)`` (docs/hardware.md has the messages' fields and units)."""

    #: The bus of ``lcm_buses`` the channels are on.
    lcm_bus: str = "default"
    #: ``drake.lcmt_iiwa_status`` from the arm (any joint count: ``num_joints``).
    status_channel: str = "ARM_STATUS"
    #: ``drake.lcmt_iiwa_command`` to the arm: positions and torques (``control_mode``).
    command_channel: str = "ARM_COMMAND"
    #: ``drake.lcmt_point_cloud``, one point per sphere of the people (hardware/sphere_messages).
    spheres_channel: str = "PEOPLE_SPHERES"
    #: Drake's ``IiwaControlMode``: "position_only", "torque_only" or "position_and_torque".
    control_mode: str = "position_and_torque"
    #: How often the station publishes the arm's status and its spheres [s] (the controller's
    #: command goes out every ``simulation.control_period``).
    status_period_s: float = 1e-3
    #: An arm status older than this is a fault and a controlled stop [s] (the watchdog;
    #: default: a few control periods).
    status_max_age_s: float = 5e-3
    #: No first arm status within this time after the start: a clear error, not a hang [s].
    first_message_timeout_s: float = 5.0

    def Validate(self, where: str = "<config>", path: str = "hardware",
                 buses: dict | None = None):
        """Args: buses: the scenario's ``lcm_buses`` (``lcm_bus`` must name one)."""
        if buses is not None:
            require(self.lcm_bus in buses, where, join(path, "lcm_bus"),
                    f"must name one of lcm_buses ({sorted(buses)}), got {self.lcm_bus!r}")
        channels = ("status_channel", "command_channel", "spheres_channel")
        for name in channels:
            v = getattr(self, name)
            require(isinstance(v, str) and re.fullmatch(r"[A-Za-z0-9_.-]+", v) is not None,
                    where, join(path, name), f"must be a channel name (letters, digits, _.-), "
                    f"got {v!r}")
        names = [getattr(self, c) for c in channels]
        require(len(set(names)) == len(names), where, path,
                f"channels must differ, got {names}")
        modes = ("position_only", "torque_only", "position_and_torque")
        require(self.control_mode in modes, where, join(path, "control_mode"),
                f"must be one of {modes}, got {self.control_mode!r}")
        for name in ("status_period_s", "status_max_age_s", "first_message_timeout_s"):
            v = getattr(self, name)
            require(finite([v]) and v > 0, where, join(path, name), f"must be > 0, got {v}")
        require(self.status_max_age_s >= self.status_period_s, where,
                join(path, "status_max_age_s"),
                f"must be >= status_period_s ({self.status_period_s}), got "
                f"{self.status_max_age_s}")
