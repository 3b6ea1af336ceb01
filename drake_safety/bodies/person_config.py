"""A person's YAML schema (``PersonConfig``, ``PersonMotionConfig``) and its validation
(``validate_person``); the model itself is ``drake_safety.bodies.person``.

This module does not use ``from __future__ import annotations``: pydrake's ``yaml_load_typed``
reads the dataclasses' field types at run time.
"""

import dataclasses
import math
from dataclasses import field

from drake_safety.bodies.person_motion import (
    PROFILES,
)

#: Allowed statures [m].
HEIGHT_RANGE_M = (1.0, 2.2)

#: Actions of a motion; see PersonMotionConfig.
ACTIONS = ("stand", "walk", "turn", "step_back", "raise_hands", "reach", "lower_hands")
_BASE_ACTIONS = ("walk", "turn", "step_back")
_ARM_ACTIONS = ("raise_hands", "reach", "lower_hands")
HANDS = ("left", "right", "both")
SIDES = ("left", "right")

# ------------------------------------------------------------------------------- schema


@dataclasses.dataclass
class PersonMotionConfig:
    """One scripted move of a person, over [start, start + duration] [s].

    Every move is a time profile (``profile``: ``min_jerk``, rest to rest, peak speed 1.875 ×
    mean; or ``constant``: cruise at distance / (duration - ramp_s) with min-jerk speed ramps
    of ``ramp_s`` at both ends) in the joint coordinates (pelvis position, heading, arm
    angles); the person holds still between moves. Moves of one limb (the base, the left arm,
    the right arm) must not overlap; an arm may move while the person walks.

    Actions and their fields (a field another action does not use must stay unset):

    * ``stand``: hold everything still (occupies the base and both arms).
    * ``walk``: pelvis to the floor point ``to: [x, y]`` [m, world]. Without ``face_deg`` the
      person turns to the walking direction in the first quarter of the walk (at most 0.5 s);
      with ``face_deg`` [deg, 0 = +x] the heading turns to it over the whole walk (a sideways or
      backwards walk). A walk-by at ≈ 1.2 m/s: ``profile: constant`` with
      duration = distance / 1.2 + ramp_s (3 m: ``duration: 3.0, ramp_s: 0.5``).
    * ``turn``: the heading to ``face_deg`` (the short way round).
    * ``step_back``: ``distance`` [m] > 0 backwards (along -heading at ``start``).
    * ``raise_hands``: the hands (``hand``: ``both`` by default) to the world point
      ``target: [x, y, z]`` [m]: the hand centre is put at the target if the arm reaches it,
      else the arm is stretched towards it (solved for the pose at the end of the move).
    * ``reach``: as raise_hands, one hand (``hand``: ``right`` by default).
    * ``lower_hands``: the hands (``both`` by default) back to hanging straight.
    """

    action: str = "stand"
    start: float = 0.0
    duration: float = 1.0
    #: raise_hands / reach: the world point [m] the hand centre goes to.
    target: list[float] = field(default_factory=list)
    #: raise_hands / reach / lower_hands: "left", "right" or "both"; "" = the action's default.
    hand: str = ""
    #: step_back: how far [m].
    distance: float | None = None
    #: walk: the floor point [x, y] [m] the pelvis goes to.
    to: list[float] = field(default_factory=list)
    #: walk (optional) / turn (required): the final heading [deg], 0 = facing +x.
    face_deg: float | None = None
    #: "min_jerk" or "constant" (see above).
    profile: str = "min_jerk"
    #: "constant" profile: duration of each speed ramp [s], 0 < ramp_s <= duration / 2.
    ramp_s: float = 0.5


@dataclasses.dataclass
class PersonConfig:
    """A person standing on the floor (``scenario.people``). YAML::

        people:
          - name: operator
            height: 1.75              # stature H [m], in [1.0, 2.2]
            position: [0.9, 0.0]      # floor point under the pelvis, world x, y [m]
            heading_deg: 180          # facing direction, 0 = +x (180: faces the origin from +x)
            rgba: [0.9, 0.7, 0.5, 0.8]
            motions:
              - {action: raise_hands, start: 1.0, duration: 1.0, target: [0.45, 0.0, 1.1]}
              - {action: lower_hands, start: 3.0, duration: 1.0}
              - {action: step_back, start: 4.0, duration: 1.0, distance: 0.5}
              - {action: walk, start: 5.0, duration: 3.0, to: [0.4, -2.0],
                 profile: constant, ramp_s: 0.5}

    See ``PersonMotionConfig`` for every action.
    """

    name: str = "person"
    height: float = 1.75
    position: list[float] = field(default_factory=lambda: [0.9, 0.0])
    heading_deg: float = 180.0
    rgba: list[float] = field(default_factory=lambda: [0.9, 0.7, 0.5, 0.8])
    motions: list[PersonMotionConfig] = field(default_factory=list)


# --------------------------------------------------------------------------- validation


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _channels(m: PersonMotionConfig) -> tuple[str, ...]:
    """The limbs a motion moves: "base", "left", "right"."""
    if m.action == "stand":
        return ("base", "left", "right")
    if m.action in _BASE_ACTIONS:
        return ("base",)
    return SIDES if _hand(m) == "both" else (_hand(m),)


def _hand(m: PersonMotionConfig) -> str:
    if m.hand:
        return m.hand
    return "right" if m.action == "reach" else "both"


def validate_person(cfg: PersonConfig, index: int = 0) -> None:
    """Raises ValueError naming the person and the field, e.g.
    ``people[0] (operator).motions[2].duration must be > 0, got -1.0``."""
    who = f"people[{index}] ({getattr(cfg, 'name', '?')})"

    def require(cond, name, message):
        if not cond:
            raise ValueError(f"{who}.{name} {message}")

    require(isinstance(cfg.name, str) and cfg.name != "", "name", "must be a non-empty string")
    lo, hi = HEIGHT_RANGE_M
    require(_is_number(cfg.height) and lo <= cfg.height <= hi, "height",
            f"must be in [{lo}, {hi}] m, got {cfg.height!r}")
    require(len(cfg.position) == 2 and all(map(_is_number, cfg.position)), "position",
            f"must be a finite floor point [x, y], got {cfg.position!r}")
    require(_is_number(cfg.heading_deg), "heading_deg",
            f"must be a finite angle [deg], got {cfg.heading_deg!r}")
    require(len(cfg.rgba) == 4 and all(_is_number(c) and 0 <= c <= 1 for c in cfg.rgba),
            "rgba", f"must be 4 numbers in [0, 1], got {cfg.rgba!r}")
    for k, m in enumerate(cfg.motions):
        f = f"motions[{k}]"
        require(m.action in ACTIONS, f"{f}.action",
                f"must be one of {', '.join(ACTIONS)}, got {m.action!r}")
        require(_is_number(m.start) and m.start >= 0, f"{f}.start",
                f"must be a finite time >= 0, got {m.start!r}")
        require(_is_number(m.duration) and m.duration > 0, f"{f}.duration",
                f"must be > 0, got {m.duration!r}")
        require(m.profile in PROFILES, f"{f}.profile",
                f"must be one of {', '.join(PROFILES)}, got {m.profile!r}")
        if m.profile == "constant":
            require(_is_number(m.ramp_s) and 0 < m.ramp_s <= 0.5 * m.duration, f"{f}.ramp_s",
                    f"must be in (0, duration / 2 = {0.5 * m.duration}] s, got {m.ramp_s!r}")
        hands = m.action in _ARM_ACTIONS
        require(m.hand in (("",) + HANDS if hands else ("",)), f"{f}.hand",
                f"must be one of {', '.join(HANDS)}" if hands
                else f"applies to {', '.join(_ARM_ACTIONS)} only, got {m.hand!r}")
        if m.action in ("raise_hands", "reach"):
            require(len(m.target) == 3 and all(map(_is_number, m.target)), f"{f}.target",
                    f"must be a finite world point [x, y, z], got {m.target!r}")
        else:
            require(len(m.target) == 0, f"{f}.target", "applies to raise_hands and reach only")
        if m.action == "walk":
            require(len(m.to) == 2 and all(map(_is_number, m.to)), f"{f}.to",
                    f"must be a finite floor point [x, y], got {m.to!r}")
        else:
            require(len(m.to) == 0, f"{f}.to", "applies to walk only")
        if m.action == "step_back":
            require(m.distance is not None and _is_number(m.distance) and m.distance > 0,
                    f"{f}.distance", f"must be > 0 [m], got {m.distance!r}")
        else:
            require(m.distance is None, f"{f}.distance", "applies to step_back only")
        if m.action == "turn":
            require(m.face_deg is not None, f"{f}.face_deg", "is required by turn")
        if m.action in ("walk", "turn"):
            require(m.face_deg is None or _is_number(m.face_deg), f"{f}.face_deg",
                    f"must be a finite angle [deg], got {m.face_deg!r}")
        else:
            require(m.face_deg is None, f"{f}.face_deg", "applies to walk and turn only")
    # Moves of one limb must not overlap.
    busy: dict[str, list[tuple[float, float, int]]] = {"base": [], "left": [], "right": []}
    for k, m in enumerate(cfg.motions):
        for ch in _channels(m):
            for s, e, j in busy[ch]:
                if m.start < e - 1e-9 and s < m.start + m.duration - 1e-9:
                    limb = "base (walk/turn/step_back)" if ch == "base" else f"{ch} arm"
                    raise ValueError(
                        f"{who}.motions[{k}] ({m.action}, {m.start} s + {m.duration} s) overlaps "
                        f"motions[{j}] ({cfg.motions[j].action}, {s} s - {e} s) on the {limb}")
            busy[ch].append((m.start, m.start + m.duration, k))
