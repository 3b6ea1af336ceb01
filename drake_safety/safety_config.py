"""The safety system's config (``safety:`` of a scenario: the danger index, the virtual-force
planner, the clearance to fixed bodies and to the arm itself) and its validation.

``SafetyConfig.danger_params()`` is the core's ``DangerParams`` (core/danger.py, which checks
eqs 1-6's parameters: their rule lives there once); ``region_weights`` are checked by
bodies/body_regions.py's table. Every other field is checked here (``Validate(where, path)``).
"""

import dataclasses
from dataclasses import field

from drake_safety.bodies.body_regions import region_weight_table
from drake_safety.core.danger import DangerParams
from drake_safety.validation import ScenarioError, finite, join, require


@dataclasses.dataclass
class ClearanceConfig:
    """What the arm can hit besides people (issue 15; docs/algorithm.md, "What the arm can hit"):
    the world's fixed bodies (whatever ``directives`` add: a table, a pedestal, walls) and the
    arm's own non-adjacent links. They repel the safety trajectory (a distance-only repulsion,
    not eq 6: they do not move and are not people), every approach to them is a braking curve
    that stops ``standoff_m`` short, and the replanner's paths keep that far from them.
    Distances are the robot spheres' (``robot.spheres_url``), which never exceed the true ones.
    """

    #: Keep clear of the world's fixed bodies.
    world: bool = True
    #: Keep the arm's non-adjacent links clear of one another.
    self_collision: bool = True
    #: Approaches brake to a stop this far from a fixed body or from the arm itself [m].
    standoff_m: float = 0.005
    #: The repulsion acts below this clearance [m] ...
    influence_m: float = 0.05
    #: ... and equals one unit of the danger index at this clearance [m].
    full_m: float = 0.02
    #: The largest deceleration of an approach to a fixed body or to the arm itself [m/s^2].
    approach_deceleration_m_s2: float = 5.0

    def Validate(self, where: str = "<config>", path: str = "safety.clearance"):
        require(finite([self.standoff_m]) and self.standoff_m >= 0, where,
                join(path, "standoff_m"), f"must be >= 0, got {self.standoff_m}")
        require(finite([self.full_m]) and self.full_m > self.standoff_m, where,
                join(path, "full_m"), f"must be > {join(path, 'standoff_m')} "
                f"({self.standoff_m}), got {self.full_m}")
        require(finite([self.influence_m]) and self.influence_m > self.full_m, where,
                join(path, "influence_m"), f"must be > {join(path, 'full_m')} "
                f"({self.full_m}), got {self.influence_m}")
        require(finite([self.approach_deceleration_m_s2]) and self.approach_deceleration_m_s2 > 0,
                where, join(path, "approach_deceleration_m_s2"),
                f"must be > 0, got {self.approach_deceleration_m_s2}")


@dataclasses.dataclass
class SafetyConfig:
    """Danger index (eqs 1-6, Table 1 by default) and the virtual-force planner (eqs 7-10)."""

    enabled: bool = True
    d_min: float = 0.4
    d_max: float = 0.8
    v_min: float = -0.2
    v_max: float = 1.0
    i_max: float = 1.0
    threshold: float = 0.3
    #: Virtual-force gain Km [N m] (eqs 7, 8).
    km: float = 20.0
    #: Joint damping B [N m s/rad] of eq (10) when no critical point acts on a joint.
    damping: float = 20.0
    #: Extra damping [N m s/rad] added to eqs (7)/(8) (an extension, docs/algorithm.md).
    extra_damping: float = 2.0
    #: Critical points act on joints only above this DI; None = the threshold DI_t.
    activation: float | None = None
    #: Joint acceleration limit of the safety trajectory [rad/s^2] (scalar for all joints);
    #: also the deceleration of its braking curves towards the joint limits.
    max_acceleration: float = 20.0
    #: Joint velocity limit scale (fraction of the model's limits) for the safety trajectory.
    velocity_limit_scale: float = 1.0
    #: The largest Cartesian speed of any robot sphere while the safety trajectory drives the
    #: arm [m/s] (docs/algorithm.md has the reason for the default).
    max_point_speed_m_s: float = 1.0
    #: The safety trajectory brakes to a stop this far inside each joint limit [rad].
    joint_limit_margin_rad: float = 0.01
    #: The world's fixed bodies and the arm itself as obstacles (ClearanceConfig).
    clearance: ClearanceConfig = field(default_factory=ClearanceConfig)
    #: Cap on the effective mass at a critical point [kg] (inertia.py); None = the total mass
    #: of the arm's moving links (a point backed by the fixed base cannot be moved anyway).
    effective_mass_cap_kg: float | None = None
    #: |dd/dq_j| below this [m/rad] means joint j cannot move the point: skipped.
    min_distance_gradient: float = 1e-3
    #: Time all DI < DI_t with the arm at rest before a replan is requested [s].
    hold_time_s: float = 0.5
    #: Joint speed below which the arm counts as at rest [rad/s].
    rest_speed_rad_s: float = 0.02
    #: At rest this long with DI still above DI_t = blocked: hold, goal unreachable [s].
    blocked_time_s: float = 2.0
    #: A factor on DI per ISO/TS 15066 body region (bodies/body_regions.py), e.g.
    #: ``{skull_forehead: 2.0, hand: 0.8}``; regions not named weigh 1 (the paper's DI). An
    #: extension beyond the paper (docs/algorithm.md). Weights must be > 0.
    region_weights: dict[str, float] = field(default_factory=dict)

    def danger_params(self) -> DangerParams:
        return DangerParams(self.d_min, self.d_max, self.v_min, self.v_max, self.i_max,
                            self.threshold)

    def Validate(self, where: str = "<config>", path: str = "safety"):
        try:
            self.danger_params()
        except ValueError as e:
            raise ScenarioError(f"{where}: {path}: {e}".replace("DangerParams.", f"{path}.")
                                ) from None
        require(self.effective_mass_cap_kg is None or (finite([self.effective_mass_cap_kg])
                                                       and self.effective_mass_cap_kg > 0),
                where, join(path, "effective_mass_cap_kg"), "must be > 0 (or null)")
        for name in ("km", "damping", "max_acceleration", "velocity_limit_scale",
                     "min_distance_gradient", "hold_time_s", "rest_speed_rad_s",
                     "blocked_time_s", "max_point_speed_m_s"):
            v = getattr(self, name)
            require(finite([v]) and v > 0, where, join(path, name), f"must be > 0, got {v}")
        for name in ("extra_damping", "joint_limit_margin_rad"):
            v = getattr(self, name)
            require(finite([v]) and v >= 0, where, join(path, name), f"must be >= 0, got {v}")
        require(self.activation is None or (finite([self.activation]) and self.activation >= 0),
                where, join(path, "activation"), "must be >= 0 (or null for the threshold)")
        require(self.activation is None or self.activation <= self.threshold, where,
                join(path, "activation"),
                f"must be <= {join(path, 'threshold')} ({self.threshold}): points between the "
                "two would trigger evasion but never push the arm")
        require(self.velocity_limit_scale <= 1.0, where, join(path, "velocity_limit_scale"),
                "must be <= 1")
        self.clearance.Validate(where, join(path, "clearance"))
        try:
            region_weight_table(self.region_weights)
        except ValueError as e:
            raise ScenarioError(f"{where}: {join(path, 'region_weights')}: {e}") from None
