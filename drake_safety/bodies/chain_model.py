"""SDFormat serial chains of N revolute joints: test arms (7 joints) and benchmark arms (12, 24).

The chain (all numbers are the keyword arguments of :func:`ChainSdfText`):

* Root link ``base`` with a visual only, NOT welded: the loader welds it (e.g.
  :func:`drake_safety.bodies.sphere_generation.WeldFloatingRoots` or a scenario directive).
* ``joint1`` .. ``jointN`` revolute, axes alternating z, y, z, y, ... in their link frames
  (joint1, the waist, about the base's +z), so the chain moves in 3-D like an iiwa-style arm.
* ``link1`` .. ``linkN``: each link frame coincides with its inboard joint frame; joint i+1 sits
  at ``z = link_length`` in link i. At q = 0 the chain stands straight up and the tool frame
  (``tool``, attached to linkN at ``z = link_length``) is at ``(0, 0, N * link_length)``.
* Collision and visual: a capsule of ``link_radius`` whose axis spans ``z ∈ [0, link_length]``.
* Inertia: a solid cylinder of the capsule's radius r and length l, mass m, COM at l/2:
  ``Ixx = Iyy = m (3 r² + l²) / 12``, ``Izz = m r² / 2``.
* Drives: ``<drake:gear_ratio>`` ``gear_ratio`` and ``<drake:rotor_inertia>``
  ``reflected_inertia / gear_ratio²``, so every mass-matrix diagonal entry is
  ``M_jj(q) >= reflected_inertia`` (explicit PID at 1 ms: ``kd * dt / M_jj < 0.5``).
* Effort limit of joint i: ``effort_margin`` times a bound on its static gravity torque, the
  whole outboard chain stretched horizontally, ``g m l Σ_{j=0}^{N-i} (j + 1/2)
  = g m l (N - i + 1)² / 2`` (g = 9.81 m/s²), rounded up to 0.1 N m.
* Position limits ``±position_limit``, velocity limits ``velocity_limit``, viscous damping
  ``damping`` on every joint.
"""

from __future__ import annotations

import math
import os
import pathlib

import numpy as np

GRAVITY = 9.81


def ChainEffortLimits(num_joints: int, link_length: float = 0.15, link_mass: float = 1.0,
                      effort_margin: float = 2.0) -> np.ndarray:
    """The chain's effort limits [N m] (module docstring), joint 1 first."""
    remaining = num_joints - np.arange(num_joints)  # N - i + 1 for i = 1..N
    bound = GRAVITY * link_mass * link_length * remaining**2 / 2.0
    return np.ceil(effort_margin * bound * 10.0 - 1e-9) / 10.0


def ChainSdfText(num_joints: int, *, link_length: float = 0.15, link_radius: float = 0.04,
                 link_mass: float = 1.0, position_limit: float = math.radians(170.0),
                 velocity_limit: float = 3.0, reflected_inertia: float = 0.1,
                 gear_ratio: float = 100.0, effort_margin: float = 2.0, damping: float = 0.1,
                 model_name: str | None = None) -> str:
    """The SDFormat text of a serial chain of ``num_joints`` revolute joints.

    Args:
        num_joints: N >= 1.
        link_length: l [m], joint to joint.
        link_radius: r [m], the capsules' radius.
        link_mass: m [kg] per link.
        position_limit: [rad], symmetric.
        velocity_limit: [rad/s].
        reflected_inertia: rotor_inertia * gear_ratio² [kg m²], the lower bound of each M_jj.
        gear_ratio: the reducer ratio (> 0).
        effort_margin: effort limit / static gravity torque bound (>= 1).
        damping: viscous joint damping [N m s/rad].
        model_name: default ``chain_<N>dof``.

    Raises:
        ValueError: On a non-positive size, mass, limit or ratio, or a margin below 1.
    """
    if not isinstance(num_joints, int | np.integer) or num_joints < 1:
        raise ValueError(f"num_joints must be an integer >= 1, got {num_joints!r}")
    for name, value in (("link_length", link_length), ("link_radius", link_radius),
                        ("link_mass", link_mass), ("position_limit", position_limit),
                        ("velocity_limit", velocity_limit),
                        ("reflected_inertia", reflected_inertia), ("gear_ratio", gear_ratio)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if not (math.isfinite(effort_margin) and effort_margin >= 1):
        raise ValueError(f"effort_margin must be >= 1, got {effort_margin!r}")
    if not (math.isfinite(damping) and damping >= 0):
        raise ValueError(f"damping must be >= 0, got {damping!r}")
    n = int(num_joints)
    name = model_name or f"chain_{n}dof"
    length, r, m = float(link_length), float(link_radius), float(link_mass)
    position_limit, velocity_limit = float(position_limit), float(velocity_limit)
    gear_ratio, damping = float(gear_ratio), float(damping)
    ixx = m * (3 * r**2 + length**2) / 12.0
    izz = m * r**2 / 2.0
    rotor = reflected_inertia / gear_ratio**2
    effort = ChainEffortLimits(n, length, m, effort_margin)
    out = [
        '<?xml version="1.0"?>',
        "<!--",
        f"  {name}: a serial chain of {n} revolute joints written by",
        "  drake_safety.bodies.chain_model.ChainSdfText (see its module docstring). The root",
        "  link `base` is not welded: the loader welds it. q = 0 stands straight up.",
        f"  link_length {length:g} m, link_radius {r:g} m, link_mass {m:g} kg, axes z, y, z, ...;",
        f"  reflected inertia {reflected_inertia:g} kg m^2 per joint (rotor {rotor:g} kg m^2,",
        f"  gear ratio {gear_ratio:g}); effort limits {effort_margin:g} x the stretched-chain",
        "  gravity torque bound.",
        "-->",
        '<sdf version="1.9" xmlns:drake="http://drake.mit.edu">',
        f'  <model name="{name}">',
        '    <link name="base">',
        "      <inertial><mass>1</mass><inertia><ixx>0.001</ixx><ixy>0</ixy><ixz>0</ixz>"
        "<iyy>0.001</iyy><iyz>0</iyz><izz>0.001</izz></inertia></inertial>",
        '      <visual name="base_visual">',
        "        <pose>0 0 -0.025 0 0 0</pose>",
        f"        <geometry><cylinder><radius>{1.5 * r:.6g}</radius><length>0.05</length>"
        "</cylinder></geometry>",
        "      </visual>",
        "    </link>",
    ]
    parent = "base"
    for i in range(1, n + 1):
        axis = "0 0 1" if i % 2 == 1 else "0 1 0"
        offset = 0.0 if i == 1 else length
        out += [
            f'    <joint name="joint{i}" type="revolute">',
            f'      <pose relative_to="{parent}">0 0 {offset!r} 0 0 0</pose>',
            f"      <parent>{parent}</parent>",
            f"      <child>link{i}</child>",
            "      <axis>",
            f"        <xyz>{axis}</xyz>",
            f"        <limit><lower>{-position_limit!r}</lower><upper>{position_limit!r}</upper>"
            f"<effort>{float(effort[i - 1])!r}</effort>"
            f"<velocity>{velocity_limit!r}</velocity></limit>",
            f"        <dynamics><damping>{damping!r}</damping></dynamics>",
            "      </axis>",
            f"      <drake:rotor_inertia>{rotor!r}</drake:rotor_inertia>",
            f"      <drake:gear_ratio>{gear_ratio!r}</drake:gear_ratio>",
            "    </joint>",
            f'    <link name="link{i}">',
            f'      <pose relative_to="joint{i}">0 0 0 0 0 0</pose>',
            "      <inertial>",
            f"        <pose>0 0 {length / 2!r} 0 0 0</pose>",
            f"        <mass>{m!r}</mass>",
            f"        <inertia><ixx>{ixx!r}</ixx><ixy>0</ixy><ixz>0</ixz><iyy>{ixx!r}</iyy>"
            f"<iyz>0</iyz><izz>{izz!r}</izz></inertia>",
            "      </inertial>",
        ]
        for role in ("visual", "collision"):
            out += [
                f'      <{role} name="link{i}_{role}">',
                f"        <pose>0 0 {length / 2!r} 0 0 0</pose>",
                f"        <geometry><capsule><radius>{r!r}</radius><length>{length!r}</length>"
                "</capsule></geometry>",
                f"      </{role}>",
            ]
        out.append("    </link>")
        parent = f"link{i}"
    out += [
        f'    <frame name="tool" attached_to="link{n}">',
        f'      <pose relative_to="link{n}">0 0 {length!r} 0 0 0</pose>',
        "    </frame>",
        "  </model>",
        "</sdf>",
    ]
    return "\n".join(out) + "\n"


def WriteChainSdf(path: str | os.PathLike, num_joints: int, **kwargs) -> pathlib.Path:
    """Writes :func:`ChainSdfText` (same keyword arguments) to path; returns the path."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(ChainSdfText(num_joints, **kwargs), encoding="utf-8")
    return path
