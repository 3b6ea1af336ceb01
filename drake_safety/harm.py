"""What the arm touched or overran, judged after the run from the logs.

Like the people's ground truth (clearance.py), nothing here runs inside the 1 kHz loop: the
simulation logs the measured arm state, the mode and the effort at every control tick, and
:func:`JudgeHarm` then goes through every logged tick with the world plant (the simulated
arm, not the controllers' model of it):

* **contacts with the world and with itself**, from Drake's exact signed distances on the
  scenario's world (:class:`HarmWorld`: the arm plus whatever the directives add, each body's
  collision geometry in its own SceneGraph, with the collision filters the simulated world
  has: MultibodyPlant filters bodies adjacent through a joint and bodies welded together).
  A pair of an arm geometry and a geometry of another (anchored) model is a *world* pair, a
  pair of two arm geometries a *self* pair. A pair is in contact at a tick when its signed
  distance is <= 0; its penetration depth is then the negated distance;
* the **clearances**, the smallest signed distance over the world pairs and over the self
  pairs at every tick, exact (not capped at a query range, see :meth:`HarmWorld.trace`);
* **joint-limit impacts**: each arrival of a measured joint angle at its limit, and the
  speed it arrived with (:func:`JointLimitImpacts`);
* the **speeds**: the measured joint speeds against the model's velocity limits, and the
  Cartesian speed |v_WS| = |J_S(q) q̇| of every robot sphere centre S (the safety planner's
  spheres) at the measured state;
* the time the **effort** was saturated.

The run is ``harmless`` when it touched no person, nothing of the world and not itself,
arrived at no joint limit faster than :data:`HARMLESS_IMPACT_SPEED_RAD_S`, and every logged
state was finite (a diverged simulation cannot be judged, so it is not called harmless).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.geometry import Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from drake_safety.bodies.robot_spheres import RobotSpheres
from drake_safety.danger_evaluation import SphereBodies
from drake_safety.diagram import JointLimits
from drake_safety.planning.mode_machine import Mode
from drake_safety.world import AddWorld, ArmInstance

#: A joint arriving at its limit faster than this makes a run harmful [rad/s].
HARMLESS_IMPACT_SPEED_RAD_S = 0.2
#: A joint within this of its limit, or beyond it, is at the limit [rad] (the tolerance of
#: ``joint_limits_respected``).
LIMIT_TOLERANCE_RAD = 1e-3
#: An effort at or above this fraction of its limit is saturated (the effort limiter clamps
#: at exactly the limit).
EFFORT_SATURATION_FRACTION = 0.999
#: The modes whose ticks count for ``max_point_speed_evasive_m_s`` (the arm escaping, holding
#: or stopping; not following its plan).
EVASIVE_MODES = (Mode.EVASIVE, Mode.HOLDING, Mode.FAULT)
#: Added to the query range of :meth:`HarmWorld.trace` so that round-off between Drake's
#: one-pair and all-pairs distance queries cannot drop the closest pair [m].
_RANGE_MARGIN_M = 1e-6

WORLD, SELF = "world", "self"


@dataclasses.dataclass
class Contact:
    """One geometry pair's contact over a run: the ticks where its signed distance was <= 0.

    ``pair`` names the bodies (world pairs: the arm's body, then the other body as
    ``model::body``; self pairs: the two arm bodies in the model's order), ``geometries`` the
    two collision geometries (SceneGraph names). ``stretches`` counts the separate runs of
    consecutive contact ticks between ``first_s`` and ``last_s``.
    """

    pair: tuple[str, str]
    geometries: tuple[str, str]
    first_s: float
    last_s: float
    deepest_m: float
    ticks: int
    stretches: int
    _last_tick: int = -2

    def as_dict(self) -> dict:
        return {"pair": list(self.pair), "geometries": list(self.geometries),
                "first_s": self.first_s, "last_s": self.last_s, "deepest_m": self.deepest_m,
                "ticks": self.ticks, "stretches": self.stretches}


@dataclasses.dataclass
class GeometryTrace:
    """:meth:`HarmWorld.trace`: per-tick clearances (T,) [m] (NaN where the world has no
    such pair or the state is not finite) and the contacts of each class."""

    world_clearance: np.ndarray
    self_clearance: np.ndarray
    world_contacts: list[Contact]
    self_contacts: list[Contact]


class HarmWorld:
    """The scenario's world (world.py ``AddWorld``) in a small diagram of its own, for exact
    distance queries and kinematics after the run.

    Args:
        robot_url, directives, model_name: the scenario's ``robot.model_url``,
            ``directives`` and ``robot.model_name``.
        time_step: the world plant's time step (the simulated world's: the same plant).
    """

    def __init__(self, robot_url: str, directives=(), model_name: str = "",
                 time_step: float = 0.0):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
        self.arm = AddWorld(plant, robot_url, list(directives), model_name)
        plant.Finalize()  # the default collision filters, as in MakeSafetySimulation's world
        self.plant, self._scene_graph = plant, scene_graph
        self._diagram = builder.Build()
        self._root = self._diagram.CreateDefaultContext()
        self.context = plant.GetMyMutableContextFromRoot(self._root)
        self._sg_context = scene_graph.GetMyContextFromRoot(self._root)
        self._query = scene_graph.get_query_output_port()
        self._nq = plant.num_positions()
        inspector = scene_graph.model_inspector()
        self._names = {}
        self._body = {}
        for g in inspector.GetAllGeometryIds(Role.kProximity):
            self._body[g] = plant.GetBodyFromFrameId(inspector.GetFrameId(g))
            self._names[g] = inspector.GetName(g)
        # The unfiltered pairs do not depend on q: order and classify them once, looked up by
        # the ids' values as the query returns them (either order; ints hash and compare
        # without a call into Drake).
        self.pair_class = {}
        self._lookup = {}
        for p in self._query_object().ComputeSignedDistancePairwiseClosestPoints(math.inf):
            key, cls = self._ordered(p.id_A, p.id_B)
            a, b = p.id_A.get_value(), p.id_B.get_value()
            self._lookup[(a, b)] = self._lookup[(b, a)] = (key, cls)
            if cls is not None:
                self.pair_class[key] = cls

    @classmethod
    def from_scenario(cls, scenario) -> HarmWorld:
        return cls(scenario.robot.model_url, scenario.directives, scenario.robot.model_name,
                   scenario.simulation.time_step)

    def _is_arm(self, g) -> bool:
        return self._body[g].model_instance() == self.arm

    def _ordered(self, a, b):
        """The pair in report order (a world pair: the arm's geometry first; a self pair: the
        body declared first in the model first) and its class (None: two fixed bodies)."""
        arm_a, arm_b = self._is_arm(a), self._is_arm(b)
        if not (arm_a or arm_b):
            return (a, b), None
        if arm_a and arm_b:
            if self._body[b].index() < self._body[a].index():
                a, b = b, a
            return (a, b), SELF
        return ((a, b) if arm_a else (b, a)), WORLD

    def body_name(self, g) -> str:
        """An arm body's own name; any other body as ``model::body``."""
        body = self._body[g]
        if self._is_arm(g):
            return body.name()
        return f"{self.plant.GetModelInstanceName(body.model_instance())}::{body.name()}"

    def num_pairs(self, cls: str) -> int:
        """Unfiltered geometry pairs of class WORLD or SELF."""
        return sum(c == cls for c in self.pair_class.values())

    def _query_object(self):
        return self._query.Eval(self._sg_context)

    def signed_distances(self, q) -> dict:
        """{(geometry A, geometry B): signed distance [m]} of every unfiltered pair at q, from
        one all-pairs query without a range (what :meth:`trace` gives per class, per tick)."""
        self.plant.SetPositions(self.context, np.asarray(q, float))
        out = {}
        for p in self._query_object().ComputeSignedDistancePairwiseClosestPoints(math.inf):
            key, cls = self._lookup[(p.id_A.get_value(), p.id_B.get_value())]
            if cls is not None:
                out[key] = p.distance
        return out

    def trace(self, t, measured_state) -> GeometryTrace:
        """Exact clearances and contacts at every logged tick.

        Warm-started, and still exact: at each tick the one-pair query gives the current
        distance of the pair that was closest in each class at the tick before; no pair of
        that class can be closer than the smallest of those, so the all-pairs query with that
        range (Drake's ``ComputeSignedDistancePairwiseClosestPoints(max_distance)``, which
        respects the collision filters) returns the closest pair of each class and every pair
        in contact. The first tick, and the tick after a non-finite state, query every pair.
        """
        t = np.asarray(t, float)
        n = len(t)
        clearance = {WORLD: np.full(n, np.nan), SELF: np.full(n, np.nan)}
        classes = [c for c in (WORLD, SELF) if self.num_pairs(c)]
        contacts = {}
        closest = {}  # class -> the pair closest at the tick before
        q_log = np.asarray(measured_state, float)[:, : self._nq]
        finite = np.isfinite(q_log).all(axis=1)
        for k in range(n):
            if not finite[k]:
                closest = {}
                continue
            self.plant.SetPositions(self.context, q_log[k])
            query = self._query_object()
            best = self._tick(query, closest, classes, k, t[k], contacts, full=False)
            if any(c not in best for c in classes):  # cannot happen; never trust it blindly
                best = self._tick(query, {}, classes, k, t[k], contacts, full=True)
            for c in classes:
                closest[c] = best[c][1]
                clearance[c][k] = best[c][0]
        by_class = {WORLD: [], SELF: []}
        for key, contact in contacts.items():
            by_class[self.pair_class[key]].append(contact)
        for c in by_class:
            by_class[c].sort(key=lambda r: (r.first_s, r.pair))
        return GeometryTrace(clearance[WORLD], clearance[SELF], by_class[WORLD],
                             by_class[SELF])

    def _tick(self, query, closest, classes, k, t_k, contacts, full):
        """One tick's all-pairs query; returns {class: (distance, pair)} of the closest pair
        per class and records the pairs in contact (unless ``full`` repeats a tick)."""
        if full or any(c not in closest for c in classes):
            reach = math.inf
        else:
            reach = max(query.ComputeSignedDistancePairClosestPoints(*closest[c]).distance
                        for c in classes)
        best = {}
        for p in query.ComputeSignedDistancePairwiseClosestPoints(
                max(reach, 0.0) + _RANGE_MARGIN_M):
            key, cls = self._lookup[(p.id_A.get_value(), p.id_B.get_value())]
            if cls is None:
                continue
            d = p.distance
            if cls not in best or d < best[cls][0]:
                best[cls] = (d, key)
            if d <= 0.0 and not full:
                self._record(contacts, key, k, t_k, d)
        return best

    def _record(self, contacts, key, k, t_k, d):
        contact = contacts.get(key)
        if contact is None:
            contact = contacts[key] = Contact(
                (self.body_name(key[0]), self.body_name(key[1])),
                (self._names[key[0]], self._names[key[1]]), t_k, t_k, 0.0, 0, 0)
        if contact._last_tick != k - 1:
            contact.stretches += 1
        contact._last_tick = k
        contact.last_s = t_k
        contact.ticks += 1
        contact.deepest_m = max(contact.deepest_m, -d)

    def point_speeds(self, spheres: RobotSpheres, measured_state) -> np.ndarray:
        """(T, N) speed |v_WS| of every robot sphere centre S at every logged state [m/s]
        (NaN where the state is not finite): v_WS = v_WBo + ω_WB × R_WB p_BS with the body
        B's spatial velocity at [q; v] (the same as J_S(q) q̇)."""
        bodies = SphereBodies(self.plant, spheres, self.arm)
        x = np.asarray(measured_state, float)
        n, nb = len(x), len(bodies)
        finite = np.isfinite(x).all(axis=1)
        plant, context = self.plant, self.context
        poses, velocities = [], []  # per finite tick and body: [R_WB | p_WB], [ω_WB; v_WBo]
        for k in np.flatnonzero(finite):
            plant.SetPositionsAndVelocities(context, x[k])
            for body in bodies:
                poses.append(plant.EvalBodyPoseInWorld(context, body).GetAsMatrix34())
                velocities.append(plant.EvalBodySpatialVelocityInWorld(context, body)
                                  .get_coeffs())
        X = np.zeros((n, nb, 3, 4))
        V = np.zeros((n, nb, 6))
        if poses:
            X[finite] = np.reshape(poses, (-1, nb, 3, 4))
            V[finite] = np.reshape(velocities, (-1, nb, 6))
        link = np.asarray(spheres.link_of_sphere)
        p_BS_W = np.einsum("tsij,sj->tsi", X[:, link, :, :3], spheres.p_BS)
        v_WS = V[:, link, 3:] + np.cross(V[:, link, :3], p_BS_W)
        speed = np.linalg.norm(v_WS, axis=2)
        speed[~finite] = np.nan
        return speed


def JointNames(plant) -> list[str]:
    """The plant's joint names in velocity order (each 1-DoF joint at its velocity index)."""
    names = [""] * plant.num_velocities()
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities() == 1:
            names[joint.velocity_start()] = joint.name()
    return names


def JointLimitImpacts(t, q, v, lower, upper, names,
                      tolerance: float = LIMIT_TOLERANCE_RAD) -> list[dict]:
    """Every arrival of a measured joint angle at its limit, in time order.

    A joint is *at* its lower (upper) limit at a tick when q_j <= lower_j + tolerance
    (q_j >= upper_j - tolerance). An *arrival* is a tick at the limit whose tick before is not
    (the first logged tick counts if it is at the limit). Its speed is the largest measured
    |q̇_j| over the tick of arrival and the tick before (the approach speed: the stop may
    already have slowed the joint at the tick of arrival).

    Returns:
        [{"joint", "time_s", "speed_rad_s", "limit": "lower" | "upper"}, ...]
    """
    t, q, v = np.asarray(t, float), np.asarray(q, float), np.asarray(v, float)
    out = []
    for side, at in (("lower", q <= np.asarray(lower) + tolerance),
                     ("upper", q >= np.asarray(upper) - tolerance)):
        before = np.vstack([np.zeros((1, q.shape[1]), bool), at[:-1]])
        for k, j in np.argwhere(at & ~before):
            speed = np.abs(v[max(k - 1, 0): k + 1, j]).max()
            out.append((k, j, {"joint": names[j], "time_s": float(t[k]),
                               "speed_rad_s": float(speed), "limit": side}))
    return [impact for _, _, impact in sorted(out, key=lambda r: r[:2])]


def JointSpeedPeak(v, v_limit, names) -> tuple[float, str | None]:
    """(max over ticks and joints of |q̇_j| / v_limit_j, that joint's name); (0, None) with no
    finite sample."""
    ratio = np.abs(np.asarray(v, float)) / np.asarray(v_limit, float)
    ratio = np.where(np.isfinite(ratio), ratio, -1.0)
    if ratio.size == 0 or ratio.max() < 0:
        return 0.0, None
    _, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return float(ratio.max()), names[j]


def EffortSaturatedTime(effort, effort_limit, dt: float) -> float:
    """Time with any joint's |effort| >= EFFORT_SATURATION_FRACTION x its limit [s] (each
    logged tick counts ``dt``)."""
    saturated = np.abs(np.asarray(effort, float)) >= (EFFORT_SATURATION_FRACTION
                                                       * np.asarray(effort_limit, float))
    return float(saturated.any(axis=1).sum() * dt)


def _min_or_none(x: np.ndarray):
    x = x[np.isfinite(x)]
    return float(x.min()) if x.size else None


def _max_or_none(x: np.ndarray):
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else None


@dataclasses.dataclass
class Harm:
    """What :func:`JudgeHarm` found; ``summary`` gives its summary.json keys, ``signals`` its
    per-tick log.npz signals."""

    trace: GeometryTrace
    point_speed: np.ndarray  # (T, N) per robot sphere [m/s]
    evasive: np.ndarray  # (T,) bool: mode in EVASIVE_MODES
    joint_limit_impacts: list[dict]
    max_joint_speed_fraction: float
    max_joint_speed_joint: str | None
    effort_saturated_s: float
    finite: bool

    def signals(self) -> dict:
        peak = np.full(len(self.evasive), np.nan)
        rows = np.isfinite(self.point_speed).all(axis=1)
        if self.point_speed.shape[1]:
            peak[rows] = self.point_speed[rows].max(axis=1)
        return {"world_clearance": self.trace.world_clearance[:, None],
                "self_clearance": self.trace.self_clearance[:, None],
                "max_point_speed": peak[:, None]}

    def summary(self, person_contact: bool) -> dict:
        peak = self.signals()["max_point_speed"][:, 0]
        world = [c.as_dict() for c in self.trace.world_contacts]
        own = [c.as_dict() for c in self.trace.self_contacts]
        fast = [i for i in self.joint_limit_impacts
                if i["speed_rad_s"] > HARMLESS_IMPACT_SPEED_RAD_S]
        return {
            "person_contact": bool(person_contact),
            "collision": bool(person_contact or world or own),
            "harmless": bool(self.finite and not (person_contact or world or own or fast)),
            "world_contacts": world,
            "self_contacts": own,
            "world_clearance_m": _min_or_none(self.trace.world_clearance),
            "self_clearance_m": _min_or_none(self.trace.self_clearance),
            "joint_limit_impacts": self.joint_limit_impacts,
            "max_joint_speed_fraction": self.max_joint_speed_fraction,
            "max_joint_speed_joint": self.max_joint_speed_joint,
            "max_point_speed_m_s": _max_or_none(peak),
            "max_point_speed_evasive_m_s": _max_or_none(peak[self.evasive]),
            "effort_saturated_s": self.effort_saturated_s,
        }


def JudgeHarm(scenario, robot_spheres: RobotSpheres, log: dict,
              world: HarmWorld | None = None) -> Harm:
    """Judges a run from its logs (``t``, ``measured_state``, ``mode``, ``effort``) with the
    scenario's world (``world``: a :class:`HarmWorld` of it, built if not given)."""
    world = HarmWorld.from_scenario(scenario) if world is None else world
    plant = world.plant
    if ArmInstance(plant, scenario.robot) != world.arm:
        raise ValueError("JudgeHarm: world is not the scenario's world (its arm differs)")
    x = np.asarray(log["measured_state"], float)
    n = plant.num_positions()
    q, v = x[:, :n], x[:, n:]
    lower, upper, v_limit, effort_limit = JointLimits(plant)
    names = JointNames(plant)
    mode = np.asarray(log["mode"], float)[:, 0].round().astype(int)
    fraction, joint = JointSpeedPeak(v, v_limit, names)
    return Harm(
        trace=world.trace(log["t"], x),
        point_speed=world.point_speeds(robot_spheres, x),
        evasive=np.isin(mode, [int(m) for m in EVASIVE_MODES]),
        joint_limit_impacts=JointLimitImpacts(log["t"], q, v, lower, upper, names),
        max_joint_speed_fraction=fraction,
        max_joint_speed_joint=joint,
        effort_saturated_s=EffortSaturatedTime(log["effort"], effort_limit,
                                               scenario.simulation.control_period),
        finite=bool(np.isfinite(x).all()),
    )
