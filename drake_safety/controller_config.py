"""The arm's controller config (``controller:`` of a scenario) and its validation."""

import dataclasses
from dataclasses import field

from drake_safety.validation import finite, join, require


@dataclasses.dataclass
class ControllerConfig:
    """PID gains per joint (Drake's PidController), plus a feedforward torque: the controller
    plant's inverse dynamics at the commanded acceleration (or gravity compensation alone).

    An empty list (the default) sizes that gain from the controller plant's mass matrix
    (``diagram.AutoPidGains``: a critically damped joint at ``auto_bandwidth_rad_s``, kd capped
    well inside the discrete stability bound, ki = 0), so an arm a user brings runs without
    tuning; give one number per joint to set them.
    """

    kp: list[float] = field(default_factory=list)
    ki: list[float] = field(default_factory=list)
    kd: list[float] = field(default_factory=list)
    #: Closed-loop bandwidth of the auto-sized gains [rad/s].
    auto_bandwidth_rad_s: float = 25.0
    gravity_compensation: bool = True
    #: The feedforward is the inverse dynamics M(q) qddot_c + C(q, qdot) qdot - tau_g(q) at the
    #: safety planner's commanded acceleration (Drake's InverseDynamics), not gravity alone: a
    #: PD lags a commanded deceleration a by about a / bandwidth^2 (3 cm rad at 20 rad/s^2 and
    #: 25 rad/s), which carried the arm past a braking curve's stop. Needs
    #: ``gravity_compensation`` (the inverse dynamics include gravity).
    acceleration_feedforward: bool = True


    def Validate(self, where: str = "<config>", path: str = "controller",
                 num_joints: int | None = None):
        """Args: num_joints: the arm's joints (None: any gain list's size)."""
        for name in ("kp", "ki", "kd"):
            g = getattr(self, name)
            n = len(g) if num_joints is None else num_joints
            require(len(g) in (0, n) and finite(g) and all(x >= 0 for x in g), where,
                    join(path, name),
                    f"must be {n} finite numbers >= 0 (or [] to size it from the mass matrix)")
        require(finite([self.auto_bandwidth_rad_s]) and self.auto_bandwidth_rad_s > 0, where,
                join(path, "auto_bandwidth_rad_s"), "must be > 0")
        require(self.gravity_compensation or not self.acceleration_feedforward, where,
                join(path, "acceleration_feedforward"),
                f"needs {join(path, 'gravity_compensation')} (the inverse dynamics include "
                "gravity): set both to false for a PID alone")
