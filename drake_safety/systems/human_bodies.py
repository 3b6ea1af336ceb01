"""HumanBodies: people and objects that move on keyframes, shown in SceneGraph.

Each body of a scenario's ``humans`` list is one obstacle (its obstacle id is its index in the
list). The system is a SceneGraph geometry source: one frame per body, carrying the body's visual
shape with an illustration role (Meshcat) and a perception role (an ``RgbdSensor`` sees it), but
no proximity role: human geometry with a proximity role that overlaps the robot makes the
MultibodyPlant throw (DRAKE_NOTES.md). Distances to the robot come from the sphere sets instead.

Frames: the body frame B has its origin at the body's reference point (``KeyframeMotion``) and
its axes parallel to the world's (bodies translate only), so ``X_WB = (I, p_WB(t))`` and the
spheres of ``obstacle_spheres.body_spheres`` sit at ``p_WS = p_WB + p_BS``. A capsule's geometry
G is posed in B with ``R_BG`` mapping Drake's capsule axis (G's z) onto ``cfg.axis``.
"""

from __future__ import annotations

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

from drake_safety.bodies.motion import KeyframeMotion
from drake_safety.bodies.obstacle_spheres import body_spheres
from drake_safety.core.spheres import SphereSet
from drake_safety.scenario import HumanBodyConfig

#: Render label of body i is ``RenderLabel(HUMAN_RENDER_LABEL_BASE + i)``: far above the labels
#: MultibodyPlant assigns (its body indices), below ``RenderLabel.kMaxUnreserved``.
HUMAN_RENDER_LABEL_BASE = 10000


def _shape_and_pose(cfg: HumanBodyConfig):
    """Drake shape of a body and its pose X_BG in the body frame."""
    if cfg.shape == "sphere":
        return Sphere(cfg.radius), RigidTransform()
    if cfg.shape == "capsule":
        axis = np.asarray(cfg.axis, dtype=float)
        R_BG = RotationMatrix.MakeFromOneVector(axis / np.linalg.norm(axis), 2)
        return Capsule(cfg.radius, cfg.length), RigidTransform(R_BG, np.zeros(3))
    raise ValueError(f"{cfg.name}: shape must be 'sphere' or 'capsule', got {cfg.shape!r}")


class HumanBodies(LeafSystem):
    """Obstacles moving on minimum-jerk keyframes; a SceneGraph geometry source.

    Output ports:
        geometry_pose: ``FramePoseVector`` of the body frames; connect it to
            ``scene_graph.get_source_pose_port(self.source_id())``.
        true_spheres: ``SphereSet`` (abstract) of every body's spheres at the context time
            (ground truth: stamp = t, velocities = the bodies' velocities).
        positions: vector ``[p_WB_0; p_WB_1; ...]`` (3 per body) of the reference points [m],
            for logging.

    Attributes:
        frame_ids: SceneGraph ``FrameId`` of each body.
        geometry_ids: SceneGraph ``GeometryId`` of each body's visual geometry.
        body_names: the bodies' names (``cfg.name``).
        motions: the ``KeyframeMotion`` of each body.
    """

    def __init__(self, humans: list[HumanBodyConfig], scene_graph: SceneGraph,
                 source_name: str = "human_bodies"):
        """Registers the bodies with ``scene_graph``.

        Args:
            humans: the bodies; body i gets obstacle id i. May be empty.
            scene_graph: the SceneGraph to register with (before its context is created).
            source_name: the geometry source's name (unique per SceneGraph).

        Raises:
            ValueError: A body with an unknown shape, impossible dimensions or motion.
        """
        super().__init__()
        self._humans = list(humans)
        self.body_names = [h.name for h in self._humans]
        self.motions = [KeyframeMotion.from_config(h) for h in self._humans]
        spheres = [body_spheres(h) for h in self._humans]
        counts = np.array([len(r) for _, r in spheres], dtype=np.int64)
        self._body_of_sphere = np.repeat(np.arange(len(self._humans), dtype=np.int64), counts)
        self._p_BS = (np.concatenate([p for p, _ in spheres]) if spheres
                      else np.zeros((0, 3)))
        self._radii = (np.concatenate([r for _, r in spheres]) if spheres else np.zeros(0))
        self._first_sphere = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64) \
            if len(counts) else np.zeros(0, np.int64)

        self._source_id = scene_graph.RegisterSource(source_name)
        self.frame_ids = []
        self.geometry_ids = []
        for i, h in enumerate(self._humans):
            frame_id = scene_graph.RegisterFrame(self._source_id, GeometryFrame(h.name))
            shape, X_BG = _shape_and_pose(h)
            geometry_id = scene_graph.RegisterGeometry(
                self._source_id, frame_id, GeometryInstance(X_BG, shape, f"{h.name}_visual"))
            rgba = Rgba(*h.rgba)
            illustration = IllustrationProperties()
            illustration.AddProperty("phong", "diffuse", rgba)
            scene_graph.AssignRole(self._source_id, geometry_id, illustration)
            perception = PerceptionProperties()
            perception.AddProperty("phong", "diffuse", rgba)
            perception.AddProperty("label", "id", RenderLabel(HUMAN_RENDER_LABEL_BASE + i))
            scene_graph.AssignRole(self._source_id, geometry_id, perception)
            self.frame_ids.append(frame_id)
            self.geometry_ids.append(geometry_id)

        time_only = {self.time_ticket()}
        # The true spheres at the context time, computed once per time for all three ports.
        self._spheres_cache = self.DeclareCacheEntry(
            "true_spheres_at_t",
            ValueProducer(allocate=lambda: AbstractValue.Make(SphereSet.empty()),
                          calc=lambda context, value: value.set_value(
                              self.true_spheres_at(context.get_time()))),
            prerequisites_of_calc=time_only)
        self.geometry_pose_output = self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()),
            self._calc_geometry_pose, prerequisites_of_calc=time_only)
        self.true_spheres_output = self.DeclareAbstractOutputPort(
            "true_spheres", lambda: AbstractValue.Make(SphereSet.empty()),
            self._calc_true_spheres, prerequisites_of_calc=time_only)
        self.positions_output = self.DeclareVectorOutputPort(
            "positions", 3 * len(self._humans), self._calc_positions,
            prerequisites_of_calc=time_only)

    def source_id(self):
        """The SceneGraph ``SourceId`` of this geometry source."""
        return self._source_id

    @property
    def num_bodies(self) -> int:
        return len(self._humans)

    @property
    def num_spheres(self) -> int:
        return self._radii.shape[0]

    def body_positions_at(self, t: float) -> np.ndarray:
        """(num_bodies, 3) reference points p_WB [m] at time t."""
        if not self.motions:
            return np.zeros((0, 3))
        return np.stack([m.position(t) for m in self.motions])

    def body_velocities_at(self, t: float) -> np.ndarray:
        """(num_bodies, 3) reference point velocities v_WB [m/s] at time t."""
        if not self.motions:
            return np.zeros((0, 3))
        return np.stack([m.velocity(t) for m in self.motions])

    def true_spheres_at(self, t: float) -> SphereSet:
        """The ground-truth ``SphereSet`` at time t (stamp t); empty without bodies."""
        body = self._body_of_sphere
        return SphereSet(
            p_WC=self.body_positions_at(t)[body] + self._p_BS,
            radii=self._radii,
            v_WC=self.body_velocities_at(t)[body],
            obstacle_ids=body,
            stamp=t,
        )

    def _body_positions(self, context) -> np.ndarray:
        """(num_bodies, 3) reference points at the context time, from the cached spheres."""
        spheres = self._spheres_cache.Eval(context)
        return spheres.p_WC[self._first_sphere] - self._p_BS[self._first_sphere]

    def _calc_geometry_pose(self, context, output):
        poses = output.get_mutable_value()
        poses.clear()
        for frame_id, p in zip(self.frame_ids, self._body_positions(context), strict=True):
            poses.set_value(frame_id, RigidTransform(p))

    def _calc_true_spheres(self, context, output):
        output.set_value(self._spheres_cache.Eval(context))

    def _calc_positions(self, context, output):
        output.SetFromVector(self._body_positions(context).reshape(-1))
