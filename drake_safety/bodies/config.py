"""The plain obstacles of a scenario (``obstacles:``) and the check of all its obstacles.

A plain obstacle is a sphere or a capsule on minimum-jerk keyframes (systems/human_bodies.py,
bodies/motion.py, bodies/obstacle_spheres.py): a ball, a box on a cart, a forearm without a
body. People (``people:``) are articulated skeletons with body regions: bodies/person.py's
``PersonConfig``, checked there (``validate_person``).
"""

import dataclasses
import math
from dataclasses import field

from drake_safety.bodies.person import validate_person
from drake_safety.validation import ScenarioError, finite, require

#: ``obstacles[k].shape``.
OBSTACLE_SHAPES = ("sphere", "capsule")


@dataclasses.dataclass
class ObstacleConfig:
    """One plain obstacle (an object, or a body part on its own): a sphere or a capsule.

    The body's reference point follows ``positions`` [m, world] reached at ``times`` [s]; each
    segment between two keyframes is a minimum-jerk (quintic) move that starts and stops at
    rest, so "moves 0.5 m up from rest, stopping halfway through" is two keyframes. Before the
    first and after the last keyframe the body holds still.

    A capsule is ``length`` long along ``axis`` (centred on the reference point) and is made of
    spheres for perception (``sphere_count``, 0 = chosen from the length).
    """

    name: str = "obstacle"
    shape: str = "sphere"  # "sphere" | "capsule"
    radius: float = 0.2
    length: float = 0.0
    axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])
    sphere_count: int = 0
    positions: list[list[float]] = field(default_factory=lambda: [[0.0, 0.0, 0.0]])
    times: list[float] = field(default_factory=lambda: [0.0])
    rgba: list[float] = field(default_factory=lambda: [0.9, 0.6, 0.4, 0.6])

    def Validate(self, where: str = "<config>", path: str = "obstacles[0]"):
        f = path
        require(self.shape in OBSTACLE_SHAPES, where, f"{f}.shape",
                f"must be 'sphere' or 'capsule', got {self.shape!r}")
        require(finite([self.radius]) and self.radius > 0, where, f"{f}.radius", "must be > 0")
        require(finite([self.length]) and self.length >= 0, where, f"{f}.length",
                "must be >= 0")
        require(self.shape != "capsule" or self.length > 0, where, f"{f}.length",
                "must be > 0 for a capsule")
        require(self.shape != "sphere" or self.length == 0, where, f"{f}.length",
                "applies to capsules only (a sphere has just a radius)")
        require(len(self.axis) == 3 and finite(self.axis) and math.hypot(*self.axis) > 1e-9,
                where, f"{f}.axis", "must be a non-zero 3-vector")
        require(self.sphere_count >= 0, where, f"{f}.sphere_count", "must be >= 0")
        require(len(self.positions) == len(self.times) and len(self.times) >= 1, where,
                f"{f}.times", "must have one time per position (at least one)")
        for j, p in enumerate(self.positions):
            require(len(p) == 3 and finite(p), where, f"{f}.positions[{j}]",
                    "must be a finite 3-vector")
        require(finite(self.times)
                and all(b > a for a, b in zip(self.times, self.times[1:], strict=False)),
                where, f"{f}.times", "must be finite and strictly increasing")
        require(len(self.rgba) == 4 and all(0 <= c <= 1 for c in self.rgba), where,
                f"{f}.rgba", "must be 4 numbers in [0, 1]")


#: The old name of ``ObstacleConfig`` (the scenario key was ``humans:``).
HumanBodyConfig = ObstacleConfig


def ValidateObstacles(obstacles, people, where: str = "<config>"):
    """The plain obstacles (``obstacles[k]``), the people (``people[k]``, bodies/person.py)
    and their names: one name per obstacle, unique across both lists."""
    names = [h.name for h in obstacles] + [person.name for person in people]
    require(len(set(names)) == len(names), where, "obstacles[*].name",
            f"and people[*].name must be unique (one name per obstacle), got {names}")
    for k, person in enumerate(people):
        try:
            validate_person(person, k)
        except ValueError as e:
            raise ScenarioError(f"{where}: {e}") from None
    for k, h in enumerate(obstacles):
        h.Validate(where, f"obstacles[{k}]")
