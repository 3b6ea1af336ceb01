"""HumanBodies: people and objects that move on scripts, shown in SceneGraph.

Two kinds of obstacle, each with one obstacle id:

* plain bodies, a scenario's ``humans`` list (a sphere or a capsule on minimum-jerk keyframes):
  obstacle ids 0 .. H-1, in list order;
* people, a scenario's ``people`` list (``bodies/person.py``: a skeleton of 38 spheres with
  ISO/TS 15066 body regions, scripted motions): obstacle ids H .. H+P-1.

The system is a SceneGraph geometry source. Every geometry has an illustration role (Meshcat)
and a perception role (an ``RgbdSensor`` sees it, render label
``HUMAN_RENDER_LABEL_BASE + obstacle id``), but no proximity role: human geometry with a
proximity role that overlaps the robot makes the MultibodyPlant throw ("GeometryId ... not
known to this plant"). Distances to the robot come from the sphere sets instead.

Frames. A plain body's frame B has its origin at the body's reference point (``KeyframeMotion``)
and its axes parallel to the world's (bodies translate only), so ``X_WB = (I, p_WB(t))`` and the
spheres of ``obstacle_spheres.body_spheres`` sit at ``p_WS = p_WB + p_BS``. A capsule's geometry
G is posed in B with ``R_BG`` mapping Drake's capsule axis (G's z) onto ``cfg.axis``. A person
has one frame F per rigid part (``person.PART_NAMES``: torso, upper arms, forearms with hands,
legs) posed at ``X_WF(t)``, and one geometry per visual segment (``PersonModel.segment_shapes``)
fixed in its part's frame at ``X_FG``: 7 frames and 16 geometries per person (a frame per
segment would cost 16 poses per tick for nothing: segments of one part never move relative to
one another).

Per tick, one evaluation per time (a cache entry) feeds all three output ports; the people's
part poses are computed only when geometry is registered (``scene_graph`` given). Post-run
analysis (``clearance.py``) should use ``true_sphere_centres_at_times`` and
``body_positions_at_times``: the same values at many times at once, vectorised over the times
(about 1 µs per person per time instead of tens of µs per call).
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Capsule,
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    IllustrationProperties,
    PerceptionProperties,
    RenderLabel,
    Rgba,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem, ValueProducer

from drake_safety.bodies.body_regions import NO_REGION
from drake_safety.bodies.config import ObstacleConfig
from drake_safety.bodies.motion import KeyframeMotion
from drake_safety.bodies.obstacle_spheres import body_spheres
from drake_safety.bodies.person import PART_NAMES, PersonModel
from drake_safety.core.spheres import SphereSet

#: Render label of obstacle i is ``RenderLabel(HUMAN_RENDER_LABEL_BASE + i)``: far above the
#: labels MultibodyPlant assigns (its body indices), below ``RenderLabel.kMaxUnreserved``.
HUMAN_RENDER_LABEL_BASE = 10000


def _shape_and_pose(cfg: ObstacleConfig):
    """Drake shape of a body and its pose X_BG in the body frame."""
    if cfg.shape == "sphere":
        return Sphere(cfg.radius), RigidTransform()
    if cfg.shape == "capsule":
        axis = np.asarray(cfg.axis, dtype=float)
        R_BG = RotationMatrix.MakeFromOneVector(axis / np.linalg.norm(axis), 2)
        return Capsule(cfg.radius, cfg.length), RigidTransform(R_BG, np.zeros(3))
    raise ValueError(f"{cfg.name}: shape must be 'sphere' or 'capsule', got {cfg.shape!r}")


def _roles(scene_graph, source_id, geometry_id, rgba, obstacle_id):
    """Illustration and perception roles (never proximity) for one geometry."""
    color = Rgba(*rgba)
    illustration = IllustrationProperties()
    illustration.AddProperty("phong", "diffuse", color)
    scene_graph.AssignRole(source_id, geometry_id, illustration)
    perception = PerceptionProperties()
    perception.AddProperty("phong", "diffuse", color)
    perception.AddProperty("label", "id", RenderLabel(HUMAN_RENDER_LABEL_BASE + obstacle_id))
    scene_graph.AssignRole(source_id, geometry_id, perception)


class _Snapshot:
    """Everything at one time: the sphere set, the obstacles' reference points and the
    people's part poses (R_WF (7, 3, 3), p_WF (7, 3) per person)."""

    __slots__ = ("spheres", "positions", "part_poses")

    def __init__(self, spheres, positions, part_poses):
        self.spheres = spheres
        self.positions = positions
        self.part_poses = part_poses


class HumanBodies(LeafSystem):
    """Obstacles moving on scripts (plain bodies on keyframes, people); a SceneGraph geometry
    source.

    Output ports:
        geometry_pose: ``FramePoseVector`` of every frame of every obstacle; connect it to
            ``scene_graph.get_source_pose_port(self.source_id())``.
        true_spheres: ``SphereSet`` (abstract) of every obstacle's spheres at the context time
            (ground truth: stamp = t, exact velocities, ``regions``: a person's spheres carry
            their body region codes, a plain body's -1).
        positions: vector ``[p_W0; p_W1; ...]`` (3 per obstacle) of the reference points [m]
            (a plain body's reference point, a person's pelvis centre), for logging.

    Attributes:
        body_names: one name per obstacle (plain bodies, then people); index = obstacle id.
        frame_ids, geometry_ids: SceneGraph ids of each plain body's frame and geometry.
        motions: the ``KeyframeMotion`` of each plain body.
        person_models: the ``PersonModel`` of each person (obstacle id = num_plain_bodies + k).
        obstacle_frame_ids, obstacle_geometry_ids: per obstacle, the list of its frame ids
            (a person: one per ``person.PART_NAMES``) and geometry ids (a person: one per
            ``PersonModel.segment_shapes``).
        obstacle_is_person: per obstacle, whether it is a person.
        sphere_obstacle_ids, sphere_regions: (N,) obstacle id and region code of every sphere
            of ``true_spheres`` (fixed order); sphere_labels: (N,) "obstacle/part" names
            (a plain body: its name).
        obstacle_regions: per obstacle, the sorted region codes of its spheres.
    """

    #: Ticks per block of the sampled table (``sample_period``): a block of two people costs
    #: ~2.6 ms once (~10 µs per tick); 1,024 ticks cost 16 ms at once, 128 hardly less than
    #: 256 (the time-batch API's fixed cost per call).
    TABLE_BLOCK = 256

    def __init__(self, humans: list[ObstacleConfig], scene_graph: SceneGraph | None,
                 people=(), source_name: str = "human_bodies",
                 sample_period: float | None = None):
        """Registers the obstacles with ``scene_graph``.

        Args:
            humans: the plain bodies; body i gets obstacle id i. May be empty.
            scene_graph: the SceneGraph to register with (before its context is created), or
                None for no geometry at all: a headless run wants that, as SceneGraph
                evaluates every source's poses on every plant step. The ``geometry_pose``
                port then holds no frames and must not be connected.
            people: ``person.PersonConfig`` list; person k gets obstacle id len(humans) + k.
            source_name: the geometry source's name (unique per SceneGraph).
            sample_period: the control period [s], or None. When given, ``true_spheres`` at
                the times k · sample_period (where a 1 kHz perception samples it) are read
                from a table computed ``TABLE_BLOCK`` ticks at a time by the time-batch API
                (``true_spheres_at_times``), validated
                once per block: the same values up to rounding (~1e-16 m), at a fraction of
                a per-call evaluation's cost. Other times are evaluated directly.

        Raises:
            ValueError: A body with an unknown shape, impossible dimensions or motion; a person
                with impossible values (the message names ``people[k] (name).field``) or a
                name used twice among the people.
        """
        super().__init__()
        if sample_period is not None and not (math.isfinite(sample_period)
                                              and sample_period > 0):
            raise ValueError(f"HumanBodies sample_period must be finite and > 0, got "
                             f"{sample_period}")
        self._sample_period = None if sample_period is None else float(sample_period)
        self._table = None  # (block index, p_WC (B, N, 3), v_WC (B, N, 3), valid)
        self._humans = list(humans)
        people = list(people)
        names = [p.name for p in people]
        for k, name in enumerate(names):
            if name in names[:k]:
                raise ValueError(f"people[{k}] ({name}).name is used by people"
                                 f"[{names.index(name)}] too: names must be unique")
        self.person_models = [PersonModel(p, k) for k, p in enumerate(people)]
        num_plain = len(self._humans)
        self.body_names = [h.name for h in self._humans] + names
        self.motions = [KeyframeMotion.from_config(h) for h in self._humans]
        spheres = [body_spheres(h) for h in self._humans]
        counts = np.array([len(r) for _, r in spheres], dtype=np.int64)
        self._body_of_sphere = np.repeat(np.arange(num_plain, dtype=np.int64), counts)
        self._p_BS = (np.concatenate([p for p, _ in spheres]) if spheres
                      else np.zeros((0, 3)))
        self._plain_radii = (np.concatenate([r for _, r in spheres]) if spheres
                             else np.zeros(0))
        ids = [self._body_of_sphere] + [np.full(m.num_spheres, num_plain + k, np.int64)
                                        for k, m in enumerate(self.person_models)]
        regions = [np.full(len(self._plain_radii), NO_REGION, np.int64)] + [
            m.regions for m in self.person_models]
        self._radii = np.concatenate([self._plain_radii] + [m.radii for m in self.person_models])
        self.sphere_obstacle_ids = np.concatenate(ids)
        self.sphere_regions = np.concatenate(regions)
        for a in (self._radii, self.sphere_obstacle_ids, self.sphere_regions):
            a.setflags(write=False)
        n = self._radii.shape[0]
        self._template = SphereSet(np.zeros((n, 3)), self._radii, np.zeros((n, 3)),
                                   self.sphere_obstacle_ids, regions=self.sphere_regions)
        self.sphere_labels = [self._humans[i].name for i in self._body_of_sphere] + [
            f"{m.name}/{label}" for m in self.person_models for label in m.sphere_names]
        self.obstacle_is_person = [False] * num_plain + [True] * len(people)
        self.obstacle_regions = [
            np.unique(self.sphere_regions[self.sphere_obstacle_ids == i])
            for i in range(len(self.body_names))]
        # Per-call tables: the plain bodies' keyframes as Python floats (``_plain_at``), and
        # each person's rows in the sphere arrays.
        self._plain_tables = []
        for m in self.motions:
            times = m.times.tolist()
            durations = np.diff(m.times).tolist()
            deltas = np.diff(m.positions, axis=0).tolist()
            self._plain_tables.append((times, m.positions.tolist(), durations, deltas))
        counts = [m.num_spheres for m in self.person_models]
        starts = np.cumsum([len(self._plain_radii)] + counts).tolist()
        self._person_rows = [slice(a, b) for a, b in zip(starts[:-1], starts[1:], strict=True)]

        self._source_id = None
        self.frame_ids = []
        self.geometry_ids = []
        self.obstacle_frame_ids = [[] for _ in self.body_names]
        self.obstacle_geometry_ids = [[] for _ in self.body_names]
        if scene_graph is not None:  # headless runs register nothing (see Args)
            self._source_id = scene_graph.RegisterSource(source_name)
            for i, h in enumerate(self._humans):
                frame_id = scene_graph.RegisterFrame(self._source_id, GeometryFrame(h.name))
                shape, X_BG = _shape_and_pose(h)
                geometry_id = scene_graph.RegisterGeometry(
                    self._source_id, frame_id,
                    GeometryInstance(X_BG, shape, f"{h.name}_visual"))
                _roles(scene_graph, self._source_id, geometry_id, h.rgba, i)
                self.frame_ids.append(frame_id)
                self.geometry_ids.append(geometry_id)
            self.obstacle_frame_ids = [[f] for f in self.frame_ids]
            self.obstacle_geometry_ids = [[g] for g in self.geometry_ids]
            for k, (cfg, model) in enumerate(zip(people, self.person_models, strict=True)):
                frames = [scene_graph.RegisterFrame(self._source_id,
                                                    GeometryFrame(f"{cfg.name}/{part}"))
                          for part in PART_NAMES]
                geometries = []
                for s, shape in enumerate(model.segment_shapes):
                    drake_shape = (Sphere(shape.radius) if shape.kind == "sphere"
                                   else Capsule(shape.radius, shape.length))
                    X_FG = RigidTransform(RotationMatrix(model.R_FG[s]), model.p_FG[s])
                    geometry_id = scene_graph.RegisterGeometry(
                        self._source_id, frames[model.segment_part[s]],
                        GeometryInstance(X_FG, drake_shape, f"{cfg.name}/{shape.name}"))
                    _roles(scene_graph, self._source_id, geometry_id, cfg.rgba, num_plain + k)
                    geometries.append(geometry_id)
                self.obstacle_frame_ids.append(frames)
                self.obstacle_geometry_ids.append(geometries)

        time_only = {self.time_ticket()}
        # Everything at the context time, computed once per time for all three ports.
        self._snapshot_cache = self.DeclareCacheEntry(
            "snapshot_at_t",
            ValueProducer(allocate=lambda: AbstractValue.Make(self._snapshot_at(0.0)),
                          calc=lambda context, value: value.set_value(
                              self._snapshot_at(context.get_time()))),
            prerequisites_of_calc=time_only)
        self.geometry_pose_output = self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()),
            self._calc_geometry_pose, prerequisites_of_calc=time_only)
        self.true_spheres_output = self.DeclareAbstractOutputPort(
            "true_spheres", lambda: AbstractValue.Make(SphereSet.empty()),
            self._calc_true_spheres, prerequisites_of_calc=time_only)
        self.positions_output = self.DeclareVectorOutputPort(
            "positions", 3 * len(self.body_names), self._calc_positions,
            prerequisites_of_calc=time_only)

    def source_id(self):
        """The SceneGraph ``SourceId`` of this geometry source (None without geometry)."""
        return self._source_id

    @property
    def num_bodies(self) -> int:
        """Number of obstacles (plain bodies and people)."""
        return len(self.body_names)

    @property
    def num_plain_bodies(self) -> int:
        return len(self._humans)

    @property
    def num_people(self) -> int:
        return len(self.person_models)

    @property
    def num_spheres(self) -> int:
        return self._radii.shape[0]

    def _plain_at(self, t: float) -> tuple[list, list]:
        """The plain bodies' reference points and velocities at t, as lists of 3-tuples:
        ``KeyframeMotion.position`` / ``velocity`` in scalar Python (the same operations)."""
        p_rows, v_rows = [], []
        for times, positions, durations, deltas in self._plain_tables:
            if len(times) == 1:
                p_rows.append(positions[0])
                v_rows.append((0.0, 0.0, 0.0))
                continue
            k = min(max(bisect.bisect_right(times, t) - 1, 0), len(times) - 2)
            duration = durations[k]
            tau = (t - times[k]) / duration
            tau = 0.0 if tau < 0.0 else (1.0 if tau > 1.0 else tau)
            tau2 = tau * tau
            s = tau2 * tau * (10.0 - 15.0 * tau + 6.0 * tau2)
            g = 30.0 * tau2 * (1.0 - 2.0 * tau + tau2) / duration
            (px, py, pz), (dx, dy, dz) = positions[k], deltas[k]
            p_rows.append((px + s * dx, py + s * dy, pz + s * dz))
            v_rows.append((g * dx, g * dy, g * dz))
        return p_rows, v_rows

    def body_positions_at(self, t: float) -> np.ndarray:
        """(num_bodies, 3) reference points [m] at time t (a person: the pelvis centre)."""
        rows = self._plain_at(t)[0]
        rows += [m.root_position_at(t) for m in self.person_models]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def body_velocities_at(self, t: float) -> np.ndarray:
        """(num_bodies, 3) reference point velocities [m/s] at time t."""
        rows = self._plain_at(t)[1]
        rows += [m.root_velocity_at(t) for m in self.person_models]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def _snapshot_at(self, t: float) -> _Snapshot:
        frames = self._source_id is not None  # part poses only for registered geometry
        both = np.empty((self.num_spheres, 6))  # [p_WC | v_WC]
        positions = np.empty((self.num_bodies, 3))
        num_plain = len(self._humans)
        if num_plain:
            p_rows, v_rows = self._plain_at(t)
            p_WB, v_WB = np.array(p_rows), np.array(v_rows)
            body = self._body_of_sphere
            np.add(p_WB[body], self._p_BS, out=both[:len(body), :3])
            both[:len(body), 3:] = v_WB[body]
            positions[:num_plain] = p_WB
        part_poses = []
        for k, model in enumerate(self.person_models):
            p_WR, R_WF, p_WF = model.evaluate_into(t, both[self._person_rows[k]], frames)
            positions[num_plain + k] = p_WR
            if frames:
                part_poses.append((R_WF, p_WF))
        # The ids, radii and regions were validated once (the template); only motion is new.
        spheres = self._template.moved(both[:, :3], both[:, 3:], t)
        return _Snapshot(spheres, positions, part_poses)

    # ------------------------------------------------------------------ many times at once

    def true_sphere_centres_at_times(self, times) -> np.ndarray:
        """(T, N, 3) the centres of ``true_spheres_at(t).p_WC`` (the same sphere order) at
        every time of ``times`` (T,) [s], vectorised over the times (post-run analysis)."""
        return self.true_spheres_at_times(times, with_velocities=False)[0]

    def true_spheres_at_times(self, times, with_velocities: bool = True):
        """(p_WC, v_WC): (T, N, 3) the centres and (unless not ``with_velocities``: None) the
        velocities of ``true_spheres_at(t)`` at every time of ``times`` (T,) [s], vectorised
        over the times."""
        t = np.asarray(times, dtype=float).reshape(-1)
        p_WC = np.empty((t.size, self.num_spheres, 3))
        v_WC = np.empty((t.size, self.num_spheres, 3)) if with_velocities else None
        body = self._body_of_sphere
        if self.motions:
            p_WB = np.stack([m.position(t) for m in self.motions], axis=1)  # (T, H, 3)
            np.add(p_WB[:, body], self._p_BS, out=p_WC[:, :len(body)])
            if with_velocities:
                v_WB = np.stack([m.velocity(t) for m in self.motions], axis=1)
                v_WC[:, :len(body)] = v_WB[:, body]
        for k, model in enumerate(self.person_models):
            rows = self._person_rows[k]
            model.spheres_into(t, p_WC[:, rows], None if v_WC is None else v_WC[:, rows])
        return p_WC, v_WC

    def body_positions_at_times(self, times) -> np.ndarray:
        """(T, num_bodies, 3) ``body_positions_at`` at every time of ``times`` (T,) [s]."""
        t = np.asarray(times, dtype=float).reshape(-1)
        out = np.empty((t.size, self.num_bodies, 3))
        for i, m in enumerate(self.motions):
            out[:, i] = m.position(t)
        num_plain = len(self._humans)
        for k, model in enumerate(self.person_models):
            out[:, num_plain + k] = model.root_positions_at_times(t)
        return out

    def true_spheres_at(self, t: float) -> SphereSet:
        """The ground-truth ``SphereSet`` at time t (stamp t); empty without obstacles. The
        ``true_spheres`` port's value at that time (the sampled table on its grid)."""
        spheres = self._sampled_spheres(t)
        return spheres if spheres is not None else self._snapshot_at(t).spheres

    def _sampled_spheres(self, t: float) -> SphereSet | None:
        """``true_spheres`` at t from the sampled table, or None (no table, t off its grid,
        or a block with a non-finite value: the direct evaluation then reports it)."""
        period = self._sample_period
        if period is None or not math.isfinite(t):  # a non-finite time: evaluated (and
            return None  # reported as a problem of the set) directly
        k = round(t / period)
        if k < 0 or abs(t - k * period) > 1e-9:
            return None
        block, row = divmod(k, self.TABLE_BLOCK)
        table = self._table
        if table is None or table[0] != block:
            table = self._table = self._table_block(block)
        _, p_WC, v_WC, valid = table
        if not valid:
            return None
        return self._template.moved_checked(p_WC[row], v_WC[row], t)

    def _table_block(self, block: int):
        """(block, p_WC, v_WC, valid) of the ticks block · TABLE_BLOCK + 0 .. TABLE_BLOCK - 1
        (one block is kept: a simulation asks for increasing times)."""
        size = self.TABLE_BLOCK
        p_WC, v_WC = self.true_spheres_at_times(
            np.arange(block * size, (block + 1) * size) * self._sample_period)
        for a in (p_WC, v_WC):
            a.setflags(write=False)
        valid = bool(np.isfinite(p_WC).all() and np.isfinite(v_WC).all())
        return block, p_WC, v_WC, valid

    def _calc_geometry_pose(self, context, output):
        poses = output.get_mutable_value()
        poses.clear()
        if self._source_id is None:  # no geometry registered
            return
        snapshot = self._snapshot_cache.Eval(context)
        for frame_id, p in zip(self.frame_ids, snapshot.positions, strict=False):
            poses.set_value(frame_id, RigidTransform(p))
        num_plain = len(self._humans)
        for k, (R_WF, p_WF) in enumerate(snapshot.part_poses):
            for frame_id, R, p in zip(self.obstacle_frame_ids[num_plain + k], R_WF, p_WF,
                                      strict=True):
                poses.set_value(frame_id, RigidTransform(RotationMatrix(R), p))

    def _calc_true_spheres(self, context, output):
        spheres = self._sampled_spheres(context.get_time())
        output.set_value(spheres if spheres is not None
                         else self._snapshot_cache.Eval(context).spheres)

    def _calc_positions(self, context, output):
        output.SetFromVector(self._snapshot_cache.Eval(context).positions.reshape(-1))
