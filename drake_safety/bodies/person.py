"""A person: a kinematic skeleton covered by 38 spheres, scaled by height, moved by a script
(pure NumPy).

Sources: capsule human models (MarcToussaint/rai's ``man.g``: radii torso 0.10, arms 0.05,
wrist 0.045, neck 0.05 m; sara-shield's capsules per body segment) and anthropometry vs height
(Winter, "Biomechanics and Motor Control of Human Movement", Fig. 4.1 after Drillis & Contini,
as PyExPhys and anthropometric-model tabulate it; "Winter" below). Lengths are fractions of the
stature H; radii are given for H = 1.75 m and scaled by H / 1.75 (every part of the model
scales with H). Values marked "unverified" are plausible assumptions no primary source was read
for.

Frames (monogram notation). W: world (z up). P: the person frame, origin on the floor under
the pelvis centre, z up, x the direction the person faces (``heading``), y to the person's left;
``X_WP = (Rz(ψ), [x, y, 0])``. Rigid parts (one SceneGraph frame each in ``HumanBodies``):
``torso`` (= P: head, neck, shoulders, chest, abdomen, pelvis), ``upper_arm_{left,right}``
(frame A at the shoulder joint, ``R_PA = Ry(-f) Rx(a)``, the arm along A's -z),
``forearm_{left,right}`` (frame F at the elbow, the forearm and the hand along F's -z; the hand
is rigid with the forearm) and ``leg_{left,right}`` (frame L at the hip joint, ``R_PL = Ry(λ)``,
thigh and lower leg along L's -z: the knee stays straight). A segment's geometry frame G sits at
its capsule's centre with the capsule along G's z (Drake's ``Capsule`` convention).

Standing pose (t before any motion; arms hanging straight, legs straight), heights above the
floor as fractions of H (Winter Fig. 4.1):

    shoulder joints 0.818 (at ±0.259/2 = ±0.1295 sideways: Winter's shoulder width)
    elbow 0.818 - 0.186 = 0.632 (Winter: 0.630)      wrist 0.632 - 0.146 = 0.486 (0.485)
    fingertip 0.486 - 0.108 = 0.378 (0.377)          hip joints 0.530    knee 0.285
    ankle 0.039 (thigh 0.245, shank 0.246)           chin 0.870          top of the head 1.0

Segments, spheres and radii (r at H = 1.75 m; "n" spheres per segment, from
``obstacle_spheres.capsule_spheres`` along the segment; a joint shared by two segments gets
one sphere, the larger of the two, named after the proximal segment, as ISO/TS 15066 names its
regions "upper arm/elbow", "lower arm/wrist", "thigh/knee"):

    segment     shape, ends                              r [m]  n  region           r source
    head        sphere r at (0, 0, H - r)               0.10   2  skull_forehead,   Winter (head)
                (spheres at ∓0.3 r along (1, 0, -1/2):         face (front)     (unverified)
                 a capsule of length 0.6 r containing the sphere)
    neck        capsule 0.818 H → 0.870 H (chin)         0.05   2  neck             rai man.g
    shoulders   capsule between the shoulder joints      0.06   4  back_shoulders   unverified
    chest       capsule along y at 0.720 H (nipple),     0.12   2  chest            Winter (torso)
                breadth 0.259 H - 2 r_upper_arm                                   (unverified)
    abdomen     capsule along y at 0.625 H (between      0.12   2  abdomen          as chest
                nipple and hip), breadth 0.191 H (hip width)
    pelvis      capsule along y at 0.530 H, breadth      0.12   2  pelvis           as chest
                0.191 H
    upper arm   capsule shoulder → elbow (0.186 H)       0.05   4  upper_arm        Winter, rai
    forearm     capsule elbow → wrist (0.146 H)          0.04   3  forearm          Winter
    hand        capsule from the wrist, 0.108 H long     0.045  1  hand             rai (wrist)
                overall (sphere radius 0.054 H)
    thigh       capsule hip joint → knee (0.245 H)       0.08   4  thigh            unverified
    lower leg   capsule knee → ankle (0.246 H)           0.055  3  lower_leg        unverified

Hip joints sit at ±(0.191 H / 2 - r_thigh): Winter's hip width taken as the outer breadth
across the thighs (an assumption). Feet are not modelled (ISO/TS 15066 has no foot region; the
lower leg's spheres reach the ankle). 14 torso + 2 × 6 arm + 2 × 6 leg = **38 spheres**.

Conservative cover: each segment's visual capsule (radius r, the length between its ends) is
enveloped by its n spheres (``capsule_spheres``' argument: radius sqrt(r² + (s/2)²) for the
spacing s); a merged joint sphere is the larger of two concentric spheres, so it still
envelops both; the head's visual sphere lies inside the head capsule its two spheres envelop.
Sphere centres are affine combinations of skeleton points (``p_PS = Σ_j M_sj p_Pj``), so
``v_PS = Σ_j M_sj v_Pj`` exactly.

Evaluation. ``evaluate(t)`` runs in the 1 kHz loop (``HumanBodies``), so everything constant is
built at construction: the motion's interval table (``JointTrajectory``), the fixed points'
share of every sphere and one matrix A such that all spheres' [p_WS | v_WS] are ``A @ G`` with
G (17 × 6) made of the base pose and the 10 moving skeleton points (``_world``): per call a
scalar skeleton (only the limbs that move in the current interval; a held limb is computed
once per interval, a fully held interval once altogether) and two small matrix products.
``spheres_at_times`` / ``root_positions_at_times`` evaluate many times at once (post-run
analysis), vectorised over the time axis in chunks.

Motion (``PersonMotionConfig``): generalized coordinates q = [x, y, ψ, c, (f, a, φ, θ)_left,
(f, a, φ, θ)_right], every scripted move a ``person_motion`` time profile in these joint
coordinates: pelvis floor point (x, y), heading ψ, gait phase c (steps taken; a leg's swing is
``λ = ±A sin(π c)`` with A = asin(step / (2 leg)) ≈ 24°, step length 0.4 H (unverified), so the
legs are together whenever a walk ends), and per arm shoulder flexion f, abduction a, elbow
direction φ and elbow flexion θ (``person_motion.arm_frame``). Hand targets are solved by
``person_motion.two_link_ik`` (shoulder → elbow → hand centre, elbow flexion at most 150°,
unverified) for the base pose at the end of the move. Velocities are exact (chain rule).

Modules: ``person_config`` (the YAML schema ``PersonConfig`` / ``PersonMotionConfig`` and
``validate_person``), ``skeleton`` (the anthropometry above, the segments and spheres, the
evaluation tables, the limbs' kinematics), ``person_compile`` (the motions compiled to a
``JointTrajectory``, the hand-target IK), ``person_batch`` (the time-batch queries) and this
one (``PersonModel``, its per-time queries). Every name of those modules other code uses is
importable from here (``__all__``).
"""

import math
import typing

import numpy as np

from drake_safety.bodies.person_batch import _PersonTimeBatch
from drake_safety.bodies.person_compile import (
    ELBOW_HINT,
    MAX_ELBOW_FLEXION,
    WALK_TURN_FRACTION,
    WALK_TURN_MAX_S,
    _PersonMotionCompiler,
)
from drake_safety.bodies.person_config import (
    ACTIONS,
    HANDS,
    HEIGHT_RANGE_M,
    SIDES,
    PersonConfig,
    PersonMotionConfig,
    validate_person,
)
from drake_safety.bodies.skeleton import (
    ABDOMEN_HEIGHT,
    ANKLE_HEIGHT,
    CHIN_HEIGHT,
    FOREARM_LENGTH,
    HAND_LENGTH,
    HEAD_AXIS,
    HEAD_OFFSET,
    HIP_HEIGHT,
    HIP_WIDTH,
    KNEE_HEIGHT,
    NIPPLE_HEIGHT,
    PART_NAMES,
    RADII_M,
    REFERENCE_HEIGHT_M,
    SHANK_LENGTH,
    SHOULDER_HEIGHT,
    SHOULDER_WIDTH,
    STEP_LENGTH,
    THIGH_LENGTH,
    UPPER_ARM_LENGTH,
    SegmentShape,
    _PersonSkeleton,
)

#: The names this module has always had (the schema, the validation, the anthropometry, the
#: skeleton's parts and shapes), kept importable from here.
__all__ = [
    "ABDOMEN_HEIGHT", "ACTIONS", "ANKLE_HEIGHT", "CHIN_HEIGHT", "ELBOW_HINT", "FOREARM_LENGTH",
    "HANDS", "HAND_LENGTH", "HEAD_AXIS", "HEAD_OFFSET", "HEIGHT_RANGE_M", "HIP_HEIGHT",
    "HIP_WIDTH", "KNEE_HEIGHT", "MAX_ELBOW_FLEXION", "NIPPLE_HEIGHT", "PART_NAMES", "RADII_M",
    "REFERENCE_HEIGHT_M", "SHANK_LENGTH", "SHOULDER_HEIGHT", "SHOULDER_WIDTH", "SIDES",
    "STEP_LENGTH", "THIGH_LENGTH", "UPPER_ARM_LENGTH", "WALK_TURN_FRACTION", "WALK_TURN_MAX_S",
    "PersonConfig", "PersonModel", "PersonMotionConfig", "PersonState", "SegmentShape",
    "validate_person",
]

class PersonState(typing.NamedTuple):
    """Everything at one time t (world frame W)."""

    p_WS: np.ndarray  # (N, 3) sphere centres [m]
    v_WS: np.ndarray  # (N, 3) their velocities [m/s]
    p_WR: np.ndarray  # (3,) root point: the pelvis centre, at hip height [m]
    v_WR: np.ndarray  # (3,)
    R_WF: np.ndarray | None  # (7, 3, 3) rotations of the rigid parts (PART_NAMES)
    p_WF: np.ndarray | None  # (7, 3) origins of the rigid parts [m]



class PersonModel(_PersonSkeleton, _PersonMotionCompiler, _PersonTimeBatch):
    """The skeleton, spheres and scripted motion of one ``PersonConfig``.

    Args:
        cfg: the person.
        index: its index in ``scenario.people`` (for error messages).

    Raises:
        ValueError: impossible values (``validate_person``), naming the person and the field.

    Attributes:
        name, height: from the config.
        radii: (N,) sphere radii [m]; regions: (N,) region codes (``body_regions``);
        sphere_names: (N,) the segment (or joint) each sphere covers.
        segment_shapes: the visual segments (``SegmentShape``), in the order of
            ``segment_poses_at``; R_FG, p_FG: (S, 3, 3), (S, 3) each segment's geometry frame
            G in its part's frame F (``PART_NAMES[segment_part[s]]``).
        point_names: the skeleton points of ``points_at``.
    """

    def __init__(self, cfg: PersonConfig, index: int = 0):
        validate_person(cfg, index)
        self.config = cfg
        self.name = cfg.name
        self.height = float(cfg.height)
        self._build_skeleton()
        self._traj = self._compile_motions()
        self._row_blocks = tuple(tuple(bool(coords & moving) for _, coords in self._blocks)
                                 for moving in self._traj.row_moving)

    # ---------------------------------------------------------------------------- queries

    @property
    def num_spheres(self) -> int:
        return self.radii.shape[0]

    @property
    def event_times(self) -> list[float]:
        """Every motion start and end [s] (plus a walk's turn end), sorted."""
        return self._traj.event_times

    def coordinates_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) at t: q = [x, y, ψ, c, f, a, φ, θ (left), f, a, φ, θ (right)]."""
        return self._traj(t)

    def _skeleton(self, t: float, frames: bool):
        """The moving points' rows of X (p_P, v_P, 0; a flat list) at t, q, q̇ (lists) and,
        with frames, the parts' R_PF as a flat list (7 × 9, row-major; else None)."""
        r, q, qd = self._traj.at(t)
        vals = []
        R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] if frames else None  # torso: R_PP = I
        for b, moving in enumerate(self._row_blocks[r]):
            if moving:
                v, Rb = self._blocks[b][0](q, qd, frames)
            else:  # held over the whole row: computed once
                held = self._held_blocks.get((r, b))
                if held is None:
                    held = self._held_blocks[(r, b)] = self._blocks[b][0](q, qd, True)
                v, Rb = held
            vals += v
            if frames:
                R += Rb
        return vals, q, qd, R

    def _world(self, t: float, frames: bool, out=None):
        """[p_WS | v_WS] at t into ``out`` ((N, 6), a new array when None). Returns (out, q, q̇,
        R_WF, p_WF); the part poses are None unless ``frames``, and read-only arrays shared
        between calls when nothing moves at t (a time interval where every coordinate is held
        is computed once)."""
        r = self._traj.row(t)
        if not self._traj.row_moving[r]:
            held = self._held_rows.get(r)
            if held is None:
                held = self._held_rows[r] = self._world_moving(t, True)
                for a in held[0], held[3], held[4]:
                    a.setflags(write=False)
            if out is None:
                out = held[0].copy()
            else:
                out[...] = held[0]
            _, q, qd, R_WF, p_WF = held
            return (out, q, qd, R_WF, p_WF) if frames else (out, q, qd, None, None)
        return self._world_moving(t, frames, out)

    def _world_moving(self, t: float, frames: bool, out=None):
        """``_world`` computed: G = [T; X @ T] at t (``_build_evaluation_tables``) and
        [p_WS | v_WS] = A @ G."""
        vals, q, qd, R_PF = self._skeleton(t, frames)
        x, y, psi = q[0], q[1], q[2]
        xd, yd, psid = qd[0], qd[1], qd[2]
        c, s = math.cos(psi), math.sin(psi)
        vals += (c, s, 0.0, -psid * s, psid * c, 0.0,  # T, after X in the buffer
                 -s, c, 0.0, -psid * c, -psid * s, 0.0,
                 0.0, 0.0, 1.0, 0.0, 0.0, 0.0,
                 0.0, 0.0, 0.0, c, s, 0.0,
                 0.0, 0.0, 0.0, -s, c, 0.0,
                 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                 x, y, 0.0, xd, yd, 0.0)
        self._pack_XT(self._XT_bytes, 0, *vals)
        G = self._G
        np.matmul(self._X, self._G_T, out=self._G_X)
        out = np.matmul(self._A, G, out=out)
        if not frames:
            return out, q, qd, None, None
        R_WP = self._G_T[:3, :3].T
        self._pack_R(self._R_PF_bytes, 0, *R_PF)
        R_WF = np.matmul(R_WP, self._R_PF)
        p_WF = (self._A_parts @ G)[:, :3]
        return out, q, qd, R_WF, p_WF

    def evaluate(self, t: float, frames: bool = True) -> PersonState:
        """Spheres (and, with ``frames``, the rigid parts' poses) at time t [s]."""
        out, q, qd, R_WF, p_WF = self._world(t, frames)
        if frames and not R_WF.flags.writeable:  # shared by a held interval: the caller's own
            R_WF, p_WF = R_WF.copy(), p_WF.copy()
        p_WR = np.array((q[0], q[1], self._z_root))
        v_WR = np.array((qd[0], qd[1], 0.0))
        return PersonState(out[:, :3], out[:, 3:], p_WR, v_WR, R_WF, p_WF)

    def evaluate_into(self, t: float, out: np.ndarray, frames: bool = False):
        """``evaluate`` writing the spheres' [p_WS | v_WS] into ``out`` ((N, 6), e.g. rows of a
        larger array) instead of new arrays. Returns (p_WR as an (x, y, z) tuple, R_WF, p_WF);
        the part poses are None unless ``frames``, and may be read-only arrays shared between
        calls (an interval where nothing moves is computed once)."""
        _, q, _, R_WF, p_WF = self._world(t, frames, out)
        return (q[0], q[1], self._z_root), R_WF, p_WF

    def spheres_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(p_WS (N, 3) [m], v_WS (N, 3) [m/s]) of the spheres at time t [s]."""
        out = self._world(t, False)[0]
        return out[:, :3], out[:, 3:]

    def root_position_at(self, t: float) -> np.ndarray:
        """p_WR: the pelvis centre (at hip height above the floor point) [m]."""
        _, q, _ = self._traj.at(t)
        return np.array((q[0], q[1], self._z_root))

    def root_velocity_at(self, t: float) -> np.ndarray:
        """v_WR: the pelvis centre's velocity [m/s]."""
        _, _, qd = self._traj.at(t)
        return np.array((qd[0], qd[1], 0.0))

    def part_poses_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(R_WF (7, 3, 3), p_WF (7, 3)) of the rigid parts ``PART_NAMES``."""
        state = self.evaluate(t)
        return state.R_WF, state.p_WF

    def segment_poses_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(R_WG (S, 3, 3), p_WG (S, 3)) of every visual segment's geometry frame G
        (``segment_shapes``): X_WG = X_WF X_FG."""
        R_WF, p_WF = self.part_poses_at(t)
        R = R_WF[self.segment_part]
        return R @ self.R_FG, p_WF[self.segment_part] + np.einsum("sij,sj->si", R, self.p_FG)

    def points_at(self, t: float) -> np.ndarray:
        """(J, 3) world positions of the skeleton points ``point_names`` [m]."""
        vals, q, _, _ = self._skeleton(t, frames=False)
        self._X_flat[:] = vals
        c, s = math.cos(q[2]), math.sin(q[2])
        R_WP = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        p_P = np.concatenate([self._p_P_fixed, self._X[:, :3]])
        return p_P @ R_WP.T + (q[0], q[1], 0.0)
