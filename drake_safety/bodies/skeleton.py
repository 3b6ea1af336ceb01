"""A person's skeleton (``drake_safety.bodies.person``, whose docstring gives the frames, the
segments, the radii and their sources): the anthropometry, the rigid parts and segments, the
spheres as affine combinations of skeleton points, the constant tables of the 1 kHz
evaluation, and the limbs' kinematics (``_arm_points``, ``_leg_points``).
"""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np

from drake_safety.bodies.body_regions import region_code
from drake_safety.bodies.obstacle_spheres import capsule_spheres
from drake_safety.bodies.person_config import SIDES

# --------------------------------------------------------------------------- anthropometry

#: Heights above the floor, fractions of the stature H (Winter Fig. 4.1).
SHOULDER_HEIGHT = 0.818
NIPPLE_HEIGHT = 0.720
HIP_HEIGHT = 0.530
KNEE_HEIGHT = 0.285
ANKLE_HEIGHT = 0.039
CHIN_HEIGHT = 0.870
#: Lengths, fractions of H (Winter Fig. 4.1).
SHOULDER_WIDTH = 0.259
HIP_WIDTH = 0.191
UPPER_ARM_LENGTH = 0.186
FOREARM_LENGTH = 0.146
HAND_LENGTH = 0.108
THIGH_LENGTH = 0.245
SHANK_LENGTH = 0.246
#: Abdomen capsule height: midway between nipple and hip (an assumption).
ABDOMEN_HEIGHT = 0.5 * (NIPPLE_HEIGHT + HIP_HEIGHT)

#: The stature the radii below are given for [m]; radii scale by H / REFERENCE_HEIGHT_M.
REFERENCE_HEIGHT_M = 1.75
#: Radii at 1.75 m [m] (see the module docstring for each one's source).
RADII_M = {
    "head": 0.10,       # head ≈ 0.10 (unverified; rai: 0.14)
    "neck": 0.05,       # rai man.g neck 0.05
    "shoulders": 0.06,  # unverified
    "torso": 0.12,      # torso half-depth ≈ 0.12 (unverified)
    "upper_arm": 0.05,  # (unverified; rai arms 0.05)
    "forearm": 0.04,    # (unverified)
    "hand": 0.045,      # rai man.g wrist 0.045
    "thigh": 0.08,      # unverified
    "lower_leg": 0.055,  # unverified
}
#: Head spheres: skull and face at ∓HEAD_OFFSET r_head along HEAD_AXIS (front-down).
HEAD_OFFSET = 0.3
HEAD_AXIS = np.array([1.0, 0.0, -0.5]) / math.hypot(1.0, 0.5)
#: Step length of the gait, fraction of H (unverified; a common rule of thumb is 0.4-0.45 H).
STEP_LENGTH = 0.4


@dataclasses.dataclass(frozen=True)
class SegmentShape:
    """A segment's visual shape: ``kind`` "sphere" (radius) or "capsule" (radius, length
    between the cap centres, along its geometry frame's z); ``region`` its ISO/TS 15066 region
    name (the head: "skull_forehead"; its spheres are skull_forehead and face)."""

    name: str
    kind: str
    radius: float
    length: float
    region: str
    part: str


#: Rigid parts, in the order of ``part_poses_at``.
PART_NAMES = ("torso", "upper_arm_left", "forearm_left", "upper_arm_right", "forearm_right",
              "leg_left", "leg_right")
#: Moving skeleton points (P frame), after the fixed ones in ``point_names``.
_MOVING_POINTS = ("elbow_left", "wrist_left", "hand_left", "elbow_right", "wrist_right",
                  "hand_right", "knee_left", "ankle_left", "knee_right", "ankle_right")



class _PersonSkeleton:
    """``PersonModel``'s construction of the skeleton, the spheres and the evaluation tables
    (a mixin: ``PersonModel`` sets ``height`` and calls ``_build_skeleton``)."""

    def _build_skeleton(self):
        H = self.height
        sc = H / REFERENCE_HEIGHT_M
        r = {k: v * sc for k, v in RADII_M.items()}
        self.l_upper_arm = UPPER_ARM_LENGTH * H
        self.l_forearm = FOREARM_LENGTH * H
        self.l_hand = HAND_LENGTH * H
        self.l_thigh = THIGH_LENGTH * H
        self.l_shank = SHANK_LENGTH * H
        #: Elbow → hand centre: the IK's second link.
        self.l_reach = self.l_forearm + 0.5 * self.l_hand
        leg = self.l_thigh + self.l_shank
        self.gait_amplitude = math.asin(min(STEP_LENGTH * H / (2.0 * leg), 0.5))
        self.step_length = STEP_LENGTH * H
        z_sh, z_hip = SHOULDER_HEIGHT * H, HIP_HEIGHT * H
        y_sh = 0.5 * SHOULDER_WIDTH * H
        y_hip = 0.5 * HIP_WIDTH * H - r["thigh"]
        self.p_P_shoulder = {"left": np.array([0.0, y_sh, z_sh]),
                             "right": np.array([0.0, -y_sh, z_sh])}
        self.p_P_hip = {"left": np.array([0.0, y_hip, z_hip]),
                        "right": np.array([0.0, -y_hip, z_hip])}
        self.p_P_root = np.array([0.0, 0.0, z_hip])
        self._z_root = float(z_hip)
        c_head = np.array([0.0, 0.0, H - r["head"]])
        a_head = HEAD_OFFSET * r["head"]
        half_chest = 0.5 * SHOULDER_WIDTH * H - r["upper_arm"] - r["torso"]
        half_hip = 0.5 * HIP_WIDTH * H - r["torso"]

        def across(z, half):
            return [np.array([0.0, -half, z]), np.array([0.0, half, z])]

        fixed = {
            "head_back": c_head - a_head * HEAD_AXIS, "head_front": c_head + a_head * HEAD_AXIS,
            "neck_base": np.array([0.0, 0.0, z_sh]),
            "neck_top": np.array([0.0, 0.0, CHIN_HEIGHT * H]),
            "shoulder_right": self.p_P_shoulder["right"],
            "shoulder_left": self.p_P_shoulder["left"],
        }
        for name, z, half in (("chest", NIPPLE_HEIGHT * H, half_chest),
                              ("abdomen", ABDOMEN_HEIGHT * H, half_hip),
                              ("pelvis", z_hip, half_hip)):
            fixed[f"{name}_right"], fixed[f"{name}_left"] = across(z, half)
        fixed["hip_left"], fixed["hip_right"] = self.p_P_hip["left"], self.p_P_hip["right"]
        self.point_names = list(fixed) + list(_MOVING_POINTS)
        idx = {n: k for k, n in enumerate(self.point_names)}
        # Standing pose of the moving points (arms hanging, legs straight).
        down = np.array([0.0, 0.0, -1.0])
        standing = dict(fixed)
        for side in SIDES:
            s = self.p_P_shoulder[side]
            standing[f"elbow_{side}"] = s + self.l_upper_arm * down
            standing[f"wrist_{side}"] = s + (self.l_upper_arm + self.l_forearm) * down
            standing[f"hand_{side}"] = s + (self.l_upper_arm + self.l_reach) * down
            h = self.p_P_hip[side]
            standing[f"knee_{side}"] = h + self.l_thigh * down
            standing[f"ankle_{side}"] = h + (self.l_thigh + self.l_shank) * down
        self._num_fixed = len(fixed)
        self._p_P_fixed = np.array([fixed[n] for n in fixed])
        self._shoulder_xyz = {k: tuple(v.tolist()) for k, v in self.p_P_shoulder.items()}
        self._hip_xyz = {k: tuple(v.tolist()) for k, v in self.p_P_hip.items()}

        # Segments: (name, kind, part, (A, B) skeleton points the spheres lie between, radius
        # key, sphere count, region(s), R_FG, p_FG of the visual geometry in its part frame F).
        I3 = np.eye(3)
        R_along_y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # z → +y
        segs = [("head", "sphere", "torso", ("head_back", "head_front"), "head", 2,
                 ("skull_forehead", "face"), I3, c_head)]
        segs.append(("neck", "capsule", "torso", ("neck_base", "neck_top"), "neck", 2,
                     ("neck",), I3, 0.5 * (fixed["neck_base"] + fixed["neck_top"])))
        for name, region, rkey, n in (("shoulders", "back_shoulders", "shoulders", 4),
                                      ("chest", "chest", "torso", 2),
                                      ("abdomen", "abdomen", "torso", 2),
                                      ("pelvis", "pelvis", "torso", 2)):
            ends = ((f"{name}_right", f"{name}_left") if name != "shoulders"
                    else ("shoulder_right", "shoulder_left"))
            mid = 0.5 * (fixed[ends[0]] + fixed[ends[1]])
            segs.append((name, "capsule", "torso", ends, rkey, n, (region,), R_along_y, mid))
        for side in SIDES:
            segs += [
                (f"upper_arm_{side}", "capsule", f"upper_arm_{side}",
                 (f"shoulder_{side}", f"elbow_{side}"), "upper_arm", 4, ("upper_arm",), I3,
                 np.array([0.0, 0.0, -0.5 * self.l_upper_arm])),
                (f"forearm_{side}", "capsule", f"forearm_{side}",
                 (f"elbow_{side}", f"wrist_{side}"), "forearm", 3, ("forearm",), I3,
                 np.array([0.0, 0.0, -0.5 * self.l_forearm])),
                (f"hand_{side}", "capsule", f"forearm_{side}", (f"hand_{side}", f"hand_{side}"),
                 "hand", 1, ("hand",), I3, np.array([0.0, 0.0, -self.l_reach])),
            ]
        for side in SIDES:
            segs += [
                (f"thigh_{side}", "capsule", f"leg_{side}", (f"hip_{side}", f"knee_{side}"),
                 "thigh", 4, ("thigh",), I3, np.array([0.0, 0.0, -0.5 * self.l_thigh])),
                (f"lower_leg_{side}", "capsule", f"leg_{side}",
                 (f"knee_{side}", f"ankle_{side}"), "lower_leg", 3, ("lower_leg",), I3,
                 np.array([0.0, 0.0, -(self.l_thigh + 0.5 * self.l_shank)])),
            ]

        shapes, R_FG, p_FG, seg_part = [], [], [], []
        rows, radii, regions, names, anchor_row = [], [], [], [], {}
        for name, kind, part, (A, B), rkey, n, regs, R, p in segs:
            rad = r[rkey]
            if name.startswith("hand_"):
                length = self.l_hand - 2.0 * rad  # cap centres r inside the hand's two ends
            else:
                length = float(np.linalg.norm(standing[B] - standing[A]))
            shapes.append(SegmentShape(name, kind, rad, 0.0 if kind == "sphere" else length,
                                       regs[0], part))
            R_FG.append(R)
            p_FG.append(p)
            seg_part.append(PART_NAMES.index(part))
            # The head's spheres cover the capsule between its two points (which contains the
            # visual sphere); every other segment's cover its visual capsule.
            p_BS, r_S = capsule_spheres(length, rad, [0.0, 0.0, 1.0], n)
            fractions = (p_BS[:, 2] / length + 0.5) if length > 0 and n > 1 \
                else np.full(n, 0.5)
            for j, (frac, r_s) in enumerate(zip(fractions, r_S, strict=True)):
                region = regs[j] if len(regs) > 1 else regs[0]
                anchor = A if frac <= 1e-12 else (B if frac >= 1 - 1e-12 else None)
                if anchor is not None and A != B and anchor in anchor_row:
                    k = anchor_row[anchor]  # a joint already covered: keep the larger sphere
                    radii[k] = max(radii[k], float(r_s))
                    continue
                row = np.zeros(len(self.point_names))
                row[idx[A]] += 1.0 - frac
                row[idx[B]] += frac
                if anchor is not None and A != B:
                    anchor_row[anchor] = len(rows)
                rows.append(row)
                radii.append(float(r_s))
                regions.append(region_code(region))
                names.append(anchor if anchor is not None and A != B else name)
        self._M = np.array(rows)
        self.radii = np.array(radii)
        self.regions = np.array(regions, dtype=np.int64)
        self.sphere_names = names
        self.segment_shapes = shapes
        self.segment_part = np.array(seg_part, dtype=np.int64)
        self.R_FG = np.array(R_FG)
        self.p_FG = np.array(p_FG)
        self._build_evaluation_tables(idx)
        for a in (self._M, self.radii, self.regions, self.R_FG, self.p_FG, self.segment_part):
            a.setflags(write=False)

    def _build_evaluation_tables(self, idx):
        """The constant matrices of ``evaluate`` (see ``_world``).

        A sphere centre is ``p_PS = Σ_j M_sj p_Pj`` over the skeleton points; the fixed
        points' share is a constant ``C = M_fixed p_fixed``. With the moving points' rows
        ``X = [p_P, v_P, 0]`` (10 × 7) and the base's 7 × 6 map
        ``T = [[R^T, ψ̇ (z × R)^T], [0, R^T], [p_WP^T, v_WP^T]]`` (rows: p_P, v_P,
        homogeneous 1; columns: p_W, v_W), every sphere's [p_WS | v_WS] is one row of
        ``A @ G``: ``A = [C, 0, 1 | M_moving]`` (N × 17) and ``G = [T; X @ T]`` (17 × 6).
        The homogeneous column carries the translation with weight exactly 1.
        """
        nf = self._num_fixed
        n = self._M.shape[0]
        A = np.zeros((n, 7 + len(_MOVING_POINTS)))
        A[:, 0:3] = self._M[:, :nf] @ self._p_P_fixed
        A[:, 6] = 1.0
        A[:, 7:] = self._M[:, nf:]
        self._A = A
        # The parts' origins as rows of the same kind: P's origin (torso), the shoulders and
        # hips (fixed points), the elbows (moving points).
        A_parts = np.zeros((len(PART_NAMES), A.shape[1]))
        A_parts[:, 6] = 1.0
        for row, name in ((1, "shoulder_left"), (3, "shoulder_right"), (5, "hip_left"),
                          (6, "hip_right")):
            A_parts[row, 0:3] = self._p_P_fixed[idx[name]]
        for row, name in ((2, "elbow_left"), (4, "elbow_right")):
            A_parts[row, 7 + idx[name] - nf] = 1.0
        self._A_parts = A_parts
        # Work buffers, one block of memory [X | G] so that one write fills X (the moving
        # points' rows) and T (the top of G = [T; X @ T]). The write packs the Python floats
        # straight into the buffer's memory (struct.pack_into: about 2.5 times faster than a
        # slice assignment from a list); R_PF (7 × 3 × 3) likewise.
        n_x = 7 * len(_MOVING_POINTS)
        buf = np.zeros(n_x + 6 * A.shape[1])
        self._X = buf[:n_x].reshape(-1, 7)
        self._X_flat = buf[:n_x]
        self._G = buf[n_x:].reshape(-1, 6)
        self._G_T = self._G[:7]
        self._G_X = self._G[7:]
        self._XT_bytes = memoryview(buf).cast("B")
        self._pack_XT = struct.Struct(f"{n_x + 42}d").pack_into
        self._R_PF = np.zeros((len(PART_NAMES), 3, 3))
        self._R_PF_bytes = memoryview(self._R_PF.reshape(-1)).cast("B")
        self._pack_R = struct.Struct(f"{self._R_PF.size}d").pack_into
        for a in (self._A, self._A_parts):
            a.setflags(write=False)
        l1, l2, lr = self.l_upper_arm, self.l_forearm, self.l_reach
        lt, ll = self.l_thigh, self.l_thigh + self.l_shank
        amp = self.gait_amplitude
        sl, sr = self._shoulder_xyz["left"], self._shoulder_xyz["right"]
        hl, hr = self._hip_xyz["left"], self._hip_xyz["right"]

        # The three moving blocks (left arm, right arm, legs), each a function of (q, q̇)
        # giving its points' rows of X (flat) and its parts' R_PF (flat, row-major).
        def left(q, qd, frames, cos=math.cos, sin=math.sin):
            return _arm_points(q[4:8], qd[4:8], sl, l1, l2, lr, cos, sin, frames)

        def right(q, qd, frames, cos=math.cos, sin=math.sin):
            return _arm_points(q[8:12], qd[8:12], sr, l1, l2, lr, cos, sin, frames)

        def legs(q, qd, frames, cos=math.cos, sin=math.sin):
            return _leg_points(q[3], qd[3], amp, hl, hr, lt, ll, cos, sin, frames)

        #: (function, the coordinates it depends on) per block; ``_row_blocks`` says per
        #: trajectory row which blocks move there. A block held over a row is computed once
        #: per row (``_held_blocks``).
        self._blocks = ((left, frozenset(range(4, 8))), (right, frozenset(range(8, 12))),
                        (legs, frozenset((3,))))
        self._held_blocks: dict[tuple[int, int], tuple] = {}
        #: Per trajectory row that moves nothing, ``_world``'s result (on first use).
        self._held_rows: dict[int, tuple] = {}
        self._batch_tables = None


def _arm_points(q, qd, shoulder, l1, l2, lr, cos, sin, frames):
    """One arm's elbow, wrist and hand centre in P (``person_motion.arm_frame``): their rows
    [p_P (3), v_P (3), 0] of the moving-point block as one flat list (21), and with frames its
    parts' R_PA, R_PF (18, row-major; else None). q, qd: (f, a, φ, θ) and their rates, as
    floats (cos, sin: math's) or arrays over time (NumPy's)."""
    f, a, ph, th = q
    fd, ad, phd, thd = qd
    cf, sf, ca, sa = cos(f), sin(f), cos(a), sin(a)
    cp, sp, ct, st = cos(ph), sin(ph), cos(th), sin(th)
    ux, uy, uz = ca * sf, sa, -ca * cf  # upper arm direction
    Xx, Xz = cf, sf  # arm frame x (Xy = 0)
    Yx, Yy, Yz = -sa * sf, ca, sa * cf
    ox, oy, oz = ad * cf, -fd, ad * sf  # ω_PA = -ḟ y + ȧ X
    wa, wb, wc = st * cp, st * sp, ct  # w = wa X + wb Y + wc u
    wx = wa * Xx + wb * Yx + wc * ux
    wy = wb * Yy + wc * uy
    wz = wa * Xz + wb * Yz + wc * uz
    # d/dt in A: (θ̇ (ct cp, ct sp, st) + φ̇ (-st sp, st cp, 0)) in A's (x, y, z = -u).
    da = thd * ct * cp - phd * st * sp
    db = thd * ct * sp + phd * st * cp
    dc = -thd * st  # coefficient on u (= -z component)
    wdx = oy * wz - oz * wy + da * Xx + db * Yx + dc * ux
    wdy = oz * wx - ox * wz + db * Yy + dc * uy
    wdz = ox * wy - oy * wx + da * Xz + db * Yz + dc * uz
    udx, udy, udz = oy * uz - oz * uy, oz * ux - ox * uz, ox * uy - oy * ux
    sx, sy, sz = shoulder
    ex, ey, ez = sx + l1 * ux, sy + l1 * uy, sz + l1 * uz
    edx, edy, edz = l1 * udx, l1 * udy, l1 * udz
    points = [ex, ey, ez, edx, edy, edz, 0.0,
              ex + l2 * wx, ey + l2 * wy, ez + l2 * wz,
              edx + l2 * wdx, edy + l2 * wdy, edz + l2 * wdz, 0.0,
              ex + lr * wx, ey + lr * wy, ez + lr * wz,
              edx + lr * wdx, edy + lr * wdy, edz + lr * wdz, 0.0]
    if not frames:
        return points, None
    kx, ky, kz = sp * Xx - cp * Yx, -cp * Yy, sp * Xz - cp * Yz  # elbow axis
    # F = [k, (-w) × k, -w]
    yx, yy, yz = -(wy * kz - wz * ky), -(wz * kx - wx * kz), -(wx * ky - wy * kx)
    return points, [Xx, Yx, -ux, 0.0, Yy, -uy, Xz, Yz, -uz,
                    kx, yx, -wx, ky, yy, -wy, kz, yz, -wz]


def _leg_points(c, cd, amplitude, hip_left, hip_right, lt, ll, cos, sin, frames):
    """The knees and ankles in P for gait phase c (rate cd): rows as ``_arm_points`` (28),
    and with frames R_PL of both legs (18). Floats or arrays, as ``_arm_points``."""
    lam = amplitude * sin(math.pi * c)
    lamd = amplitude * math.pi * cos(math.pi * c) * cd
    points, R = [], []
    for (hx, hy, hz), sign in ((hip_left, 1.0), (hip_right, -1.0)):
        la, lad = sign * lam, sign * lamd
        cl, sl = cos(la), sin(la)
        points += [hx + lt * sl, hy, hz - lt * cl, lt * cl * lad, 0.0, lt * sl * lad, 0.0,
                   hx + ll * sl, hy, hz - ll * cl, ll * cl * lad, 0.0, ll * sl * lad, 0.0]
        if frames:
            R += [cl, 0.0, -sl, 0.0, 1.0, 0.0, sl, 0.0, cl]
    return points, (R if frames else None)
