"""Depth image -> world points -> foreground -> clusters -> enveloping spheres (issue #9).

Pure, vectorised NumPy (no Drake systems; ``systems/camera_perception.py`` wraps it). One frame
of one camera goes through ``DepthPipeline.process``:

1. Status. A frame with NaN, +-inf or negative depths is "invalid" (after the stereo noise model
   "no return" is 0; a real driver never sends NaN, and a frame that does is not trustworthy);
   a frame with no return at all (e.g. all zeros), or with fewer valid returns than
   ``pipeline.min_valid_fraction`` of its pixels (a covered lens, IR wash-out), is "empty".
   Neither is processed further.
2. Foreground (``BackgroundModel``). The background is the per-pixel median of the valid returns
   of frames captured without people; a pixel never valid there (too far, a hole in every frame)
   is "far", so any valid return in it is foreground. A pixel is foreground when its return z
   is nearer than the background z_bg by more than a tolerance,
   ``z < z_bg - (background_tolerance_m + BACKGROUND_NOISE_SIGMAS sigma_z(z_bg))``: the noise
   term (sigma_z = z^2 sigma_d / (f_x b), camera_model.py) keeps the stereo noise of a far wall
   (sigma_z(3 m) = 6.7 cm for the default 320 x 240 camera) from turning into speckle. The price:
   a body surface closer to the background than that tolerance (a hand flat on the table) is not
   seen; the tracker keeps the last spheres of a person whose points vanish.
3. Points (``depth_to_points``): the pinhole back-projection p_C = z ((c - c_x)/f_x, (r - c_y)/f_y,
   1) of every ``pixel_stride``-th row and column, then p_W = X_WC p_C.
4. Robot points (``robot_point_mask``): points inside a robot sphere (the robot's sphere set at
   the measured state) grown by ``robot_margin_m`` are removed.
5. Clusters (``cluster_points``): the points' voxels (edge ``voxel_size_m``, grid aligned with
   W's origin), connected components of the occupied voxels in the 26-neighbourhood; components
   with fewer than ``min_cluster_points`` points are noise. Each cluster is one Detection.
6. Enveloping spheres (``enveloping_spheres``), per cluster. D = ``unseen_depth_m`` is the
   depth assumed behind the visible surface, u_i the unit ray from the camera through the point
   p_i. The points are split into groups, and the sphere of a group, whatever its centre c, has

       radius = max_i max(|p_i - c|, |p_i + D u_i - c|) + radius_margin_m.

   Conservative by construction: |p_i + t u_i - c| is convex in t, so on t in [0, D] it is
   largest at an end, and both ends are inside; every point, and everything up to D behind it
   along its camera ray, lies in the sphere of its group, with radius_margin_m extra for the
   depth noise. Taking the maximum over both ends (rather than max_i |p_i - c| + D / 2, which
   fails when c sits at the front of a group and a point at its back) is what makes the proof
   go through. ``CameraPipelineConfig.merge_along_rays`` chooses the groups and centres:

   a. False: one group per occupied voxel; m the centroid of its points, u the unit ray through
      m, c = m + (D / 2) u.
   b. True (the default): pieces of runs along the camera rays. Per cluster a frame: the axis
      from the camera p_WC to the cluster's centroid, "right" (axis x z_W) and "down", as a
      camera's image axes. Ray cells: the unit rays' components along right and down, binned
      in squares of RAY_CELL_VOXELS (1.5) voxel sizes at the cluster's mean distance rho_m
      (1.5 voxel_size_m / rho_m rad, one cell centred on the axis), the ray's side of the
      camera a separate cell; range slabs: |p - p_WC| in steps of voxel_size_m /
      SLABS_PER_VOXEL (2.5 cm). A run is the points of one cell whose slabs follow one another
      without a gap of a voxel size (SLABS_PER_VOXEL empty slabs) or more; a run of L slabs is
      cut into ceil(L / MAX_PIECE_SLABS) pieces of (nearly) equal slab counts, so a piece's
      points span at most 1.5 voxel sizes in range. The centre lies on the piece's mean ray g
      (towards the centroid of its points), midway between its nearest and farthest point along
      g, plus D / 2: c = p_WC + ((a_min + a_max + D) / 2) g, a_i = (p_i - p_WC) . g (for points
      on one ray: the middle of the segment from the nearest point to D behind the farthest).
      Bound: a merged sphere's radius is at most MERGED_RADIUS_VOXELS (1.5) voxel_size_m + D / 2
      + radius_margin_m (0.245 m by default); the points of a piece whose sphere would be larger
      (a cell far beyond the cluster's mean distance, points all around the camera) get the
      spheres of their voxels as in (a) instead. For a person that never happened.

   Measured (a standing person 1.73 m tall facing the default 320 x 240 camera at 1.2 m height,
   0.1 m voxels, D = 0.15 m, margin 0.02 m; 5 frames with the default stereo noise, sigma_z =
   2-9 cm, which spreads the surface over 2-4 voxel layers along the rays; union volume by
   Monte Carlo):

       distance            1.5 m       2 m         3 m         3.5 m
       (a) spheres         212         263         340         412
       (a) union volume    408 l       440 l       585 l       674 l
       (b) spheres         69 (65-71)  81 (79-83)  123 (120-125)  142 (140-143)
       (b) union volume    479 l +17%  504 l +14%  670 l +14%  769 l +14%
       (b) median radius   0.17 m (a: 0.13-0.14 m); largest 0.22 m (a: 0.20 m)

   Without noise (a) gives ~130 spheres (radii 0.10-0.18 m), (b) 43-52 with an 8-12 % larger
   union. Merging trades union volume for count (with noise, at 1.5-3.5 m, against (a)):
   1-voxel cells and 1.5-voxel pieces 109-280 spheres, +4-9 %; 1.5-voxel cells and 2-voxel
   pieces 49-118, +19-21 %; 1-voxel cells and unlimited runs 81-111, +13-51 % (radii up to
   0.39 m). process() costs about the same either way (1.5-3.5 ms per 320 x 240 frame here).

7. What the camera cannot see is not free space (issue #15). A body that leaves the view
   through the image's edge or the depth range's end goes on where the camera has no pixel,
   and the spheres of step 6 cover only what it saw. A point of a cluster is an *edge point*
   when

   * its pixel lies within ``border_band_px`` of the image's edge (at least the outermost
     sampled row or column, b = max(border_band_px, pixel_stride)), or
   * its depth z lies within voxel_size_m + RANGE_END_NOISE_SIGMAS sigma_z(z) of the depth
     range's end (the stereo noise pushes returns near the end out of the range, so the last
     return seen may lie that far before it).

   The model: the part of a person the camera does not see lies within R =
   ``border_reach_m`` of the edge points of his cluster (and of the D = unseen_depth_m behind
   them on their rays). A body is connected: where it leaves the view it crosses the view's
   boundary, and the camera sees it there (unless something nearer hides it at exactly that
   pixel: an occlusion, not this rule's concern). The default R = 0.55 m is ISO 13857's
   distance for reaching around an edge with the arm free from the elbow (a forearm and hand
   out of view, the elbow or anything nearer the body seen: 0.25 H = 0.44 m for H = 1.75 m
   in Drillis and Contini's segment table); a whole arm out of view, from the shoulder,
   reaches 850 mm (ISO 13857's distance from the shoulder, ISO 13855's C for a field that
   detects a body but not an arm): R = 0.85.

   The unseen part lies outside the view, so only the part of those balls beyond one of the
   six planes that bound the view needs a cover (``frustum_planes``: the image's four edges
   through the camera centre, the depth range's two ends; a corner needs two). For each
   plane within R' of an edge point (R' = sqrt(R^2 + D^2 / 4): every point within R of the
   segment from p to p + D u lies within R' of one of its ends, so the balls go around both
   ends), ``edge_cover`` puts the plane's frame (u, v, w; w the height beyond the plane) on
   the balls B(q, R'), cuts the space beyond the plane into cubes of side EDGE_CELL_M (0.3 m)
   and gives every cube a ball meets one sphere: the circumscribed sphere of the bounding box
   of the balls' parts inside the cube (per ball and axis exact: the ball's extent at the
   cube's nearest point in the other two axes), + radius_margin_m. Every point beyond a plane
   within R of an edge point (or its unseen depth) lies in such a box, so in its sphere: the
   perceived distance to the arm is at most the true one for a person whose unseen part obeys
   the model. A box on the plane is first made taller, so that no sphere reaches more than
   EDGE_INTRUSION_M (0.1 m) + radius_margin_m back into the view, where the camera did see
   free space; past the balls a sphere reaches at most its diameter (it holds a point of
   them; a radius is at most max(sqrt(3) c / 2, sqrt(c^2 / 2 + h^2 / 4)) = 0.28 m for the
   cube side c and the raised height h = (c^2 / 2 - i^2) / i). The cover spheres come after
   the cluster's own in its Detection (``num_seen``: the tracker follows the centroid of the
   seen ones, so a cover that grows as a person leaves the view does not move his track). A
   cluster with no edge point gets no cover: a person wholly in view, away from the edge and
   the range's end, gets the same spheres as before.

   Pixels with no return next to a cluster are not edge points: a random stereo hole (1 %
   of the pixels) is one, and a body that goes out of range through them crosses the range's
   end at a return near it (its depth is continuous), which the second condition catches.

Determinism: clusters come in the order of their centroids (x, then y, then z); spheres in a
cluster in the order of their voxels (6a) or of (ray cell, range slab) (6b); the display cloud
is evenly decimated in pixel order. Merged spheres do not depend on the order of the points
(beyond rounding).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drake_safety.perception.camera_model import CameraIntrinsics, stereo_depth_sigma
from drake_safety.perception.config import CameraPipelineConfig, DepthCameraConfig
from drake_safety.perception.tracker import Detection

#: The display cloud of a frame holds at most this many points.
MAX_CLOUD_POINTS = 500
#: The foreground tolerance grows by this many depth-noise stds of the background (step 2).
BACKGROUND_NOISE_SIGMAS = 3.0
#: Step 7: a return within voxel_size_m + this many depth-noise stds of the depth range's end
#: is an edge point.
RANGE_END_NOISE_SIGMAS = 3.0
#: Step 7's cover: the side of the squares of its grid in a plane of the view [m].
EDGE_CELL_M = 0.3
#: Step 7's cover: its spheres reach at most this far (+ radius_margin_m) into the view [m].
EDGE_INTRUSION_M = 0.1
#: Step 7's cover: points per block of the (points x cubes) arrays.
_EDGE_COVER_BLOCK = 256
#: FrameResult.status values.
STATUSES = ("ok", "invalid", "empty")

#: Voxel (i, j, k) has the code (i + B) 2^42 + (j + B) 2^21 + (k + B), B = 2^20, |i|, |j|, |k|
#: <= _MAX_VOXEL_INDEX: a neighbour's code is the code plus a constant, with no wrap-around.
_VOXEL_BIAS = 1 << 20
_MAX_VOXEL_INDEX = _VOXEL_BIAS - 2
_CODE_STRIDES = np.array([1 << 42, 1 << 21, 1], dtype=np.int64)
#: Half of the 26-neighbourhood (the other half is the same edges reversed), as code offsets.
_NEIGHBOUR_CODE_OFFSETS = np.array(
    [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
     if (dx, dy, dz) > (0, 0, 0)], dtype=np.int64) @ _CODE_STRIDES
#: Points per block of the point-sphere distance matrix (bounds its memory).
_ROBOT_MASK_BLOCK = 16384
#: merge_along_rays (step 6b): the side of a ray cell at the cluster's mean distance, in voxel
#: sizes.
RAY_CELL_VOXELS = 1.5
#: merge_along_rays: range slabs (along the ray) per voxel size.
SLABS_PER_VOXEL = 4
#: merge_along_rays: a piece of a run spans at most this many slabs (1.5 voxel sizes).
MAX_PIECE_SLABS = 6
#: merge_along_rays: a merged sphere's radius is at most MERGED_RADIUS_VOXELS voxel_size_m +
#: unseen_depth_m / 2 + radius_margin_m; the points of a piece whose sphere would be larger are
#: enveloped per voxel (step 6a) instead.
MERGED_RADIUS_VOXELS = 1.5
#: Range slabs are int64 indices: points farther than this many voxel sizes from the camera
#: are rejected.
_MAX_SLAB_INDEX = 1 << 40


def _as_depth(depth, intrinsics: CameraIntrinsics) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim == 3 and d.shape[2] == 1:  # Drake's ImageDepth32F.data is (H, W, 1)
        d = d[:, :, 0]
    if d.shape != intrinsics.shape:
        raise ValueError(f"depth image must have shape {intrinsics.shape}, got {d.shape}")
    if not np.issubdtype(d.dtype, np.floating):
        raise ValueError(f"depth image must hold floats [m], got dtype {d.dtype}")
    return d


def _check_stride(stride) -> int:
    if isinstance(stride, bool) or int(stride) != stride or stride < 1:
        raise ValueError(f"pixel stride must be an integer >= 1, got {stride!r}")
    return int(stride)


def _pose(X_WC) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X_WC.GetAsMatrix4(), dtype=float)
    return X[:3, :3].copy(), X[:3, 3].copy()


def _points(name: str, points) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.size == 0:
        return p.reshape(0, 3)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite")
    return p


def _positive(name: str, value) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be positive, got {value!r}")
    return v


def _non_negative(name: str, value) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return v


def _pixel_rays(intrinsics: CameraIntrinsics, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image coordinates ((c - c_x)/f_x, (r - c_y)/f_y) of the strided pixels."""
    cols = (np.arange(0, intrinsics.width, stride) - intrinsics.cx) / intrinsics.fx
    rows = (np.arange(0, intrinsics.height, stride) - intrinsics.cy) / intrinsics.fy
    xn, yn = np.meshgrid(cols, rows)
    return xn, yn


def _back_project(z: np.ndarray, mask: np.ndarray, xn: np.ndarray, yn: np.ndarray,
                  R_WC: np.ndarray, p_WC: np.ndarray) -> np.ndarray:
    zz = z[mask].astype(float)
    p_C = np.column_stack((xn[mask] * zz, yn[mask] * zz, zz))
    return p_C @ R_WC.T + p_WC


def depth_to_points(depth: np.ndarray, intrinsics: CameraIntrinsics, X_WC,
                    stride: int = 1) -> np.ndarray:
    """(N, 3) world points p_W of the valid returns of every ``stride``-th row and column.

    0, NaN and +-inf (and negative values) are no return and dropped. Points come in row-major
    pixel order. ``X_WC`` is a RigidTransform (camera_model.camera_pose).
    """
    d = _as_depth(depth, intrinsics)
    s = _check_stride(stride)
    R_WC, p_WC = _pose(X_WC)
    ds = d[::s, ::s]
    xn, yn = _pixel_rays(intrinsics, s)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(ds) & (ds > 0.0)
    return _back_project(ds, valid, xn, yn, R_WC, p_WC)


@dataclasses.dataclass(frozen=True, eq=False)
class BackgroundModel:
    """Per-pixel background depth [m]; +inf where no background frame had a valid return.

    Build it with ``FromFrames``.
    """

    depth: np.ndarray

    def __post_init__(self):
        d = np.array(self.depth, dtype=float, copy=True)
        if d.ndim != 2 or np.isnan(d).any() or (d <= 0.0).any():
            raise ValueError("BackgroundModel.depth must be (H, W) with values > 0 (+inf: far)")
        d.setflags(write=False)
        object.__setattr__(self, "depth", d)

    @classmethod
    def FromFrames(cls, frames) -> BackgroundModel:
        """The median of each pixel's valid returns over ``frames`` ((H, W) depth images).

        Raises ValueError for no frames, frames of different shapes or frames with NaN.
        """
        stack = [np.asarray(f, dtype=float) for f in frames]
        stack = [f[:, :, 0] if f.ndim == 3 and f.shape[2] == 1 else f for f in stack]
        if not stack:
            raise ValueError("BackgroundModel.FromFrames needs at least one frame")
        if any(f.ndim != 2 or f.shape != stack[0].shape for f in stack):
            raise ValueError("background frames must all be (H, W) images of one shape, got "
                             f"{sorted({f.shape for f in stack})}")
        z = np.stack(stack)
        if np.isnan(z).any():
            raise ValueError("a background frame contains NaN")
        valid = np.isfinite(z) & (z > 0.0)
        z = np.where(valid, z, np.nan)
        background = np.full(z.shape[1:], np.inf)
        seen = valid.any(axis=0)
        background[seen] = np.nanmedian(z[:, seen], axis=0)
        return cls(background)

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape

    def foreground(self, depth: np.ndarray, tolerance_m) -> np.ndarray:
        """Bool (H, W): a valid return nearer than the background by more than tolerance_m.

        ``tolerance_m`` is a scalar or an (H, W) array [m], >= 0. NaN, inf, 0 are no return
        (never foreground); a pixel whose background is far counts any valid return.
        """
        d = np.asarray(depth)
        if d.ndim == 3 and d.shape[2] == 1:
            d = d[:, :, 0]
        if d.shape != self.shape:
            raise ValueError(f"depth image must have shape {self.shape}, got {d.shape}")
        tol = np.asarray(tolerance_m, dtype=float)
        if tol.shape not in ((), self.shape) or not np.all(np.isfinite(tol)) or (tol < 0).any():
            raise ValueError("tolerance_m must be finite, >= 0, a scalar or of the image's shape")
        with np.errstate(invalid="ignore"):
            return (d > 0.0) & np.isfinite(d) & (d < self.depth - tol)


def robot_point_mask(points: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                     margin_m: float) -> np.ndarray:
    """Bool (N,): points inside (or on) some robot sphere grown by ``margin_m`` [m]."""
    p = _points("points", points)
    c = _points("robot centres", centres)
    r = np.asarray(radii, dtype=float).reshape(-1)
    if r.shape != (c.shape[0],) or not np.all(np.isfinite(r)) or (r < 0.0).any():
        raise ValueError(f"robot radii must be {c.shape[0]} finite values >= 0, got {r.shape}")
    margin = _non_negative("robot margin_m", margin_m)
    inside = np.zeros(p.shape[0], dtype=bool)
    if p.shape[0] == 0 or c.shape[0] == 0:
        return inside
    reach = r + margin
    # Only points in the spheres' bounding box can be inside one.
    lo = (c - reach[:, None]).min(axis=0)
    hi = (c + reach[:, None]).max(axis=0)
    near = np.flatnonzero((p[:, 0] >= lo[0]) & (p[:, 0] <= hi[0]) & (p[:, 1] >= lo[1])
                          & (p[:, 1] <= hi[1]) & (p[:, 2] >= lo[2]) & (p[:, 2] <= hi[2]))
    # |p - c|^2 <= reach^2  <=>  -2 p.c + (|c|^2 - reach^2) <= -|p|^2, minimised over spheres.
    bias = np.einsum("ij,ij->i", c, c) - reach * reach
    for start in range(0, near.size, _ROBOT_MASK_BLOCK):
        index = near[start:start + _ROBOT_MASK_BLOCK]
        block = p[index]
        lhs = (block @ (-2.0 * c.T) + bias[None, :]).min(axis=1)
        inside[index] = lhs <= -np.einsum("ij,ij->i", block, block)
    return inside


@dataclasses.dataclass(frozen=True)
class _Voxels:
    """Points grouped by voxel: ``order`` sorts the points by voxel code (stably), voxel v
    holds ``order[starts[v]:starts[v] + counts[v]]``; ``codes`` are sorted and unique."""

    order: np.ndarray
    starts: np.ndarray
    counts: np.ndarray
    codes: np.ndarray
    voxel_of_sorted: np.ndarray
    sums: np.ndarray  # (V, 3) sum of each voxel's points


def _voxel_indices(p: np.ndarray, voxel_size_m: float) -> np.ndarray:
    """(N, 3) int64 voxel indices (i, j, k) + B of the points (grid aligned with W's origin)."""
    ijk = np.floor(p / voxel_size_m)
    if np.abs(ijk).max() > _MAX_VOXEL_INDEX:
        raise ValueError("the points lie too far from the origin for the voxel size "
                         f"({voxel_size_m} m)")
    return ijk.astype(np.int64) + _VOXEL_BIAS


def _voxel_codes(p: np.ndarray, voxel_size_m: float) -> np.ndarray:
    """The int64 code of each point's voxel (grid aligned with W's origin)."""
    ijk = _voxel_indices(p, voxel_size_m)
    return (ijk[:, 0] * _CODE_STRIDES[0] + ijk[:, 1] * _CODE_STRIDES[1]) + ijk[:, 2]


def _changes(sorted_keys) -> np.ndarray:
    """Bool (N,): True at 0 and wherever any of the (N,) sorted key arrays changes."""
    new = np.empty(sorted_keys[0].shape[0], dtype=bool)
    new[0] = True
    np.not_equal(sorted_keys[0][1:], sorted_keys[0][:-1], out=new[1:])
    for key in sorted_keys[1:]:
        new[1:] |= key[1:] != key[:-1]
    return new


def _voxelise(p: np.ndarray, voxel_size_m: float) -> _Voxels:
    """The occupied voxels of (N >= 1, 3) finite points (grid aligned with W's origin)."""
    ijk = _voxel_indices(p, voxel_size_m)
    codes = (ijk[:, 0] * _CODE_STRIDES[0] + ijk[:, 1] * _CODE_STRIDES[1]) + ijk[:, 2]
    # The same order as sorting the codes: (i, j, k) lexicographic, by a radix sort when the
    # points span few voxels.
    order, _ = _cell_order([ijk[:, 0] - ijk[:, 0].min(), ijk[:, 1] - ijk[:, 1].min(),
                            ijk[:, 2] - ijk[:, 2].min()])
    sorted_codes = codes[order]
    new = _changes([sorted_codes])
    starts = np.flatnonzero(new)
    counts = np.diff(np.append(starts, sorted_codes.shape[0]))
    sums = np.add.reduceat(np.take(p, order, axis=0).T, starts, axis=1).T
    return _Voxels(order=order, starts=starts, counts=counts, codes=sorted_codes[starts],
                   voxel_of_sorted=np.cumsum(new) - 1, sums=sums)


def _components(occupied: np.ndarray) -> np.ndarray:
    """Connected-component root (the smallest member index) of each sorted occupied code."""
    n = occupied.shape[0]
    neighbour = (occupied[:, None] + _NEIGHBOUR_CODE_OFFSETS[None, :]).ravel()
    pos = np.minimum(np.searchsorted(occupied, neighbour), n - 1)
    hit = np.flatnonzero(occupied[pos] == neighbour)
    a = hit // _NEIGHBOUR_CODE_OFFSETS.shape[0]  # edges a -> b between occupied voxels
    b = pos[hit]
    parent = np.arange(n)
    while True:  # hook roots onto smaller roots, then compress (Shiloach-Vishkin style)
        ra, rb = parent[a], parent[b]
        differ = ra != rb
        if not differ.any():
            return parent
        np.minimum.at(parent, np.maximum(ra[differ], rb[differ]),
                      np.minimum(ra[differ], rb[differ]))
        while True:
            grand = parent[parent]
            if np.array_equal(grand, parent):
                break
            parent = grand


def _voxel_clusters(voxels: _Voxels, min_points: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """(component of each voxel, [sorted voxel indices of each kept cluster, in order])."""
    roots = _components(voxels.codes)
    root_ids, component = np.unique(roots, return_inverse=True)
    points_in = np.bincount(component, weights=voxels.counts, minlength=root_ids.shape[0])
    keep = np.flatnonzero(points_in >= min_points)
    if keep.size == 0:
        return component, []
    centroid = np.column_stack([np.bincount(component, weights=voxels.sums[:, k],
                                            minlength=root_ids.shape[0])
                                for k in range(3)]) / points_in[:, None]
    first_code = voxels.codes[root_ids]  # the smallest voxel code of each component
    ordered = keep[np.lexsort((first_code[keep], centroid[keep, 2], centroid[keep, 1],
                               centroid[keep, 0]))]
    by_component = np.argsort(component, kind="stable")
    starts = np.concatenate(([0], np.cumsum(np.bincount(component))))
    return component, [by_component[starts[k]:starts[k + 1]] for k in ordered]


def _rays(p: np.ndarray, camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(p - camera, |p - camera|); ValueError for a point at the camera (its ray is undefined)."""
    ray = p - camera
    distance = np.sqrt(np.einsum("ij,ij->i", ray, ray))
    if distance.min() < 1e-9:
        raise ValueError("a point (or a voxel's centroid) coincides with the camera: its ray "
                         "is undefined")
    return ray, distance


def _reach(ps: np.ndarray, ray: np.ndarray, distance: np.ndarray, starts: np.ndarray,
           group_of: np.ndarray, centres: np.ndarray, unseen: float) -> np.ndarray:
    """max over each group's (sorted) points p_i of max(|p_i - c|, |p_i + D u_i - c|)."""
    offset = ps - centres[group_of]
    near2 = np.einsum("ij,ij->i", offset, offset)
    offset += ray * (unseen / distance)[:, None]
    far2 = np.einsum("ij,ij->i", offset, offset)
    return np.sqrt(np.maximum.reduceat(np.maximum(near2, far2), starts))


def _centroid_spheres(ps: np.ndarray, starts: np.ndarray, group_of: np.ndarray,
                      centroid: np.ndarray, camera: np.ndarray, unseen: float,
                      margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Step 6a for groups of sorted points ps (group g: ps[starts[g]:starts[g + 1]])."""
    ray_m, distance_m = _rays(centroid, camera)
    ray, distance = _rays(ps, camera)
    centres = centroid + ray_m * (0.5 * unseen / distance_m)[:, None]
    return centres, _reach(ps, ray, distance, starts, group_of, centres, unseen) + margin


def _voxel_spheres(p: np.ndarray, voxels: _Voxels, camera: np.ndarray, unseen: float,
                   margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The enveloping sphere of every voxel (module docstring, step 6a)."""
    return _centroid_spheres(np.take(p, voxels.order, axis=0), voxels.starts,
                             voxels.voxel_of_sorted, voxels.sums / voxels.counts[:, None],
                             camera, unseen, margin)


def _cell_frame(p: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """Rows: the unit axis from the camera to the points' centroid, then "right" (horizontal,
    axis x up_W) and "down" (axis x right), as a camera's image axes (x_W for a degenerate
    axis; right = axis x x_W when the axis is vertical)."""
    x, y, z = (np.ones(p.shape[0]) @ p / p.shape[0] - camera).tolist()
    norm = math.sqrt(x * x + y * y + z * z)
    x, y, z = (x / norm, y / norm, z / norm) if norm > 1e-9 else (1.0, 0.0, 0.0)
    a, b, c = y, -x, 0.0  # axis x z_W
    if a * a + b * b < 1e-12:
        a, b, c = 0.0, z, -y  # axis x x_W
    norm = math.sqrt(a * a + b * b + c * c)
    a, b, c = a / norm, b / norm, c / norm
    return np.array([[x, y, z], [a, b, c], [y * c - z * b, z * a - x * c, x * b - y * a]])


def _cell_order(keys: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
    """The stable lexicographic order of (N,) non-negative int64 key arrays (first key most
    significant) and the sorted packed codes sum_i key_i prod_{j > i} size_j (sizes: max + 1;
    uint16, a radix sort, when they fit), or None when they do not fit an int64 (then
    np.lexsort)."""
    sizes = [int(k.max()) + 1 for k in keys]
    total = math.prod(sizes)
    if total >= (1 << 62):
        return np.lexsort(keys[::-1]), None
    code = keys[0]
    for key, size in zip(keys[1:], sizes[1:], strict=True):
        code = code * size + key
    if total < (1 << 16):
        code = code.astype(np.uint16)
    order = np.argsort(code, kind="stable")
    return order, code[order]


def _ray_spheres(p: np.ndarray, camera: np.ndarray, voxel: float, unseen: float,
                 margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 6b for the (N >= 1, 3) points of one cluster: one sphere per piece of a run along
    a camera ray. Returns (centres (M, 3), radii (M,), the sphere of each point (N,)), spheres
    in the order of (ray cell, range slab)."""
    frame = _cell_frame(p, camera)
    q = frame @ p.T  # (3, N): p - p_WC in the cluster's frame (axis, right, down)
    q -= (frame @ camera)[:, None]
    distance = np.sqrt(np.einsum("ij,ij->j", q, q))
    if distance.min() < 1e-9:
        raise ValueError("a point coincides with the camera: its ray is undefined")
    if distance.max() > _MAX_SLAB_INDEX * voxel:
        raise ValueError(f"the points lie too far from the camera for the voxel size ({voxel} m)")
    # Ray cells: the unit ray's components along right and down in squares of side
    # RAY_CELL_VOXELS voxel_size_m / (the mean distance), one centred on the axis; range slabs
    # of voxel_size_m / SLABS_PER_VOXEL.
    cell = (RAY_CELL_VOXELS * voxel / distance.mean()) * distance
    m = np.floor(q[1] / cell + 0.5).astype(np.int64)
    n = np.floor(q[2] / cell + 0.5).astype(np.int64)
    k = np.floor(distance * (SLABS_PER_VOXEL / voxel)).astype(np.int64)
    m -= m.min()
    n -= n.min()
    k -= k.min()
    behind = (q[0] < 0.0).astype(np.int64)
    order, code = _cell_order([behind, m, n, k])
    if code is None:  # (rare) keys too wide to pack
        ks = k[order]
        new_run = _changes([behind[order], m[order], n[order]])
    else:
        slabs = np.asarray(k.max() + 1, dtype=code.dtype)
        column = code // slabs
        ks = (code - column * slabs).astype(np.int64)
        new_run = _changes([column])  # a new ray cell
    new_run[1:] |= ks[1:] - ks[:-1] > SLABS_PER_VOXEL  # a gap of a voxel size ends a run
    run_starts = np.flatnonzero(new_run)
    run_counts = np.diff(np.append(run_starts, order.shape[0]))
    first = ks[run_starts]
    length = np.maximum.reduceat(ks, run_starts) - first + 1  # slabs
    pieces = -(-length // MAX_PIECE_SLABS)  # the fewest pieces of at most MAX_PIECE_SLABS
    piece = ((ks - np.repeat(first, run_counts)) * np.repeat(pieces, run_counts)
             // np.repeat(length, run_counts))  # equal pieces
    new_group = new_run
    new_group[1:] |= piece[1:] != piece[:-1]
    starts = np.flatnonzero(new_group)
    counts = np.diff(np.append(starts, order.shape[0]))
    qs, rho = np.take(q, order, axis=1), np.take(distance, order)
    # The centre c = lambda g: on the piece's mean ray g (towards its centroid), midway between
    # its nearest and farthest point along g, plus D / 2.
    g = np.add.reduceat(qs, starts, axis=1)
    norm = np.sqrt(np.einsum("ij,ij->j", g, g))
    degenerate = norm < 1e-9  # points all around the camera: any direction is conservative
    g[:, degenerate], norm[degenerate] = [[1.0], [0.0], [0.0]], 1.0
    g /= norm
    gs = np.repeat(g, counts, axis=1)
    along = np.einsum("ij,ij->j", qs, gs)
    lam = 0.5 * (np.minimum.reduceat(along, starts) + np.maximum.reduceat(along, starts)
                 + unseen)
    offset = qs - gs * np.repeat(lam, counts)  # q - c (no cancellation of large terms)
    near2 = np.einsum("ij,ij->j", offset, offset)
    offset += qs * (unseen / rho)  # q + D u - c
    far2 = np.einsum("ij,ij->j", offset, offset)
    reach = np.sqrt(np.maximum.reduceat(np.maximum(near2, far2), starts))
    centres = camera + (g * lam).T @ frame
    group_of = np.cumsum(new_group) - 1
    big = reach > MERGED_RADIUS_VOXELS * voxel + 0.5 * unseen
    if not big.any():
        owner = np.empty(order.shape[0], dtype=np.int64)
        owner[order] = group_of
        return centres, reach + margin, owner
    return _split_big(np.take(p, order, axis=0), order, group_of, big, centres, reach + margin,
                      camera, voxel, unseen, margin)


def _split_big(ps, order, group_of, big, centres, radii, camera, voxel, unseen, margin):
    """The pieces flagged ``big`` replaced by the spheres of their points in each voxel (step
    6a), in place (in the order of the voxels' codes); ps: the points sorted by piece."""
    kept = np.flatnonzero(~big)
    sphere_of_group = np.full(big.shape[0], -1, dtype=np.int64)
    sphere_of_group[kept] = np.arange(kept.shape[0])
    sphere_of_sorted = sphere_of_group[group_of]
    sub = np.flatnonzero(big[group_of])
    codes = _voxel_codes(ps[sub], voxel)
    j = np.lexsort((codes, group_of[sub]))
    sub = sub[j]
    new = _changes([group_of[sub], codes[j]])
    sub_starts = np.flatnonzero(new)
    sub_of = np.cumsum(new) - 1
    counts = np.diff(np.append(sub_starts, sub.shape[0]))
    centroid = np.add.reduceat(ps[sub], sub_starts, axis=0) / counts[:, None]
    c2, r2 = _centroid_spheres(ps[sub], sub_starts, sub_of, centroid, camera, unseen, margin)
    sphere_of_sorted[sub] = kept.shape[0] + sub_of
    parent = np.concatenate((kept, group_of[sub][sub_starts]))
    final = np.argsort(parent, kind="stable")
    rank = np.empty_like(final)
    rank[final] = np.arange(final.shape[0])
    owner = np.empty(order.shape[0], dtype=np.int64)
    owner[order] = rank[sphere_of_sorted]
    return (np.vstack((centres[kept], c2))[final], np.concatenate((radii[kept], r2))[final],
            owner)


def _check_min_points(min_points, name: str = "min_points") -> int:
    if isinstance(min_points, bool) or int(min_points) != min_points or min_points < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {min_points!r}")
    return int(min_points)


def cluster_points(points: np.ndarray, voxel_size_m: float, min_points: int) -> list[np.ndarray]:
    """Clusters of points: connected components of their occupied voxels (26-neighbourhood).

    Returns one sorted int array of point indices per cluster with at least ``min_points``
    points, clusters ordered by centroid (x, then y, then z; ties by their first voxel), so the
    result does not depend on the order of the points beyond their indices.
    """
    p = _points("points", points)
    voxel = _positive("voxel_size_m", voxel_size_m)
    minimum = _check_min_points(min_points)
    if p.shape[0] == 0:
        return []
    voxels = _voxelise(p, voxel)
    component, clusters = _voxel_clusters(voxels, minimum)
    if not clusters:
        return []
    label = np.empty(p.shape[0], dtype=np.int64)
    label[voxels.order] = component[voxels.voxel_of_sorted]
    by_label = np.argsort(label, kind="stable")
    starts = np.concatenate(([0], np.cumsum(np.bincount(label))))
    return [by_label[starts[k]:starts[k + 1]] for k in (component[c[0]] for c in clusters)]


def enveloping_spheres(points: np.ndarray, voxel_size_m: float, camera_position,
                       unseen_depth_m: float, radius_margin_m: float, *,
                       merge_along_rays: bool = True, return_owner: bool = False):
    """Conservative spheres around the points of one cluster (module docstring, step 6).

    Returns (centres (M, 3), radii (M,)), and with ``return_owner`` also owner (N,): the index
    of the sphere of each point. Every point p_i, and every point p_i + t u_i, 0 <= t <=
    unseen_depth_m, u_i the unit ray from the camera through p_i, lies within its owner's
    sphere shrunk by radius_margin_m, and each sphere shrunk so touches one of its points or
    far ends. With ``merge_along_rays=False`` one sphere per occupied voxel, in the order of
    the voxels' codes (step 6a); with True one per piece of a run along a camera ray (step 6b),
    in the order of (ray cell, range slab), each of radius at most MERGED_RADIUS_VOXELS
    voxel_size_m + unseen_depth_m / 2 + radius_margin_m unless it is a voxel's sphere.
    """
    p = _points("points", points)
    voxel = _positive("voxel_size_m", voxel_size_m)
    unseen = _non_negative("unseen_depth_m", unseen_depth_m)
    margin = _non_negative("radius_margin_m", radius_margin_m)
    camera = np.asarray(camera_position, dtype=float)
    if camera.shape != (3,) or not np.all(np.isfinite(camera)):
        raise ValueError(f"camera_position must be 3 finite numbers, got {camera_position!r}")
    if p.shape[0] == 0:
        centres, radii, owner = np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64)
    elif merge_along_rays:
        _voxel_codes(p, voxel)  # the same range check as without merging
        centres, radii, owner = _ray_spheres(p, camera, voxel, unseen, margin)
    else:
        voxels = _voxelise(p, voxel)
        centres, radii = _voxel_spheres(p, voxels, camera, unseen, margin)
        owner = np.empty(p.shape[0], dtype=np.int64)
        owner[voxels.order] = voxels.voxel_of_sorted
    return (centres, radii, owner) if return_owner else (centres, radii)


def _check_band(band_px) -> int:
    if isinstance(band_px, bool) or int(band_px) != band_px or band_px < 1:
        raise ValueError(f"pipeline.border_band_px must be an integer >= 1, got {band_px!r}")
    return int(band_px)


def edge_pixel_mask(shape: tuple[int, int], stride: int, band_px: int) -> np.ndarray:
    """Bool (ceil(H / stride), ceil(W / stride)): which of the sampled pixels (every
    ``stride``-th row and column of an H x W image) lie within b = max(band_px, stride) pixels
    of the image's edge (row or column < b, or >= H - b, W - b), so the outermost sampled row
    and column of each side are always in the band. Step 7."""
    s = _check_stride(stride)
    band = max(_check_band(band_px), s)
    height, width = (int(n) for n in shape)
    rows = np.arange(0, height, s)
    cols = np.arange(0, width, s)
    row_edge = (rows < band) | (rows >= height - band)
    col_edge = (cols < band) | (cols >= width - band)
    return row_edge[:, None] | col_edge[None, :]


def frustum_planes(intrinsics: CameraIntrinsics, min_depth_m: float, max_depth_m: float):
    """The six planes that bound what the camera sees, in its frame C (step 7).

    Returns (normals (6, 3), offsets (6,), t1 (6, 3), t2 (6, 3)): plane k is n_k . p + o_k = 0
    with n_k pointing out of the view (w = n_k . p + o_k > 0: beyond it, unseen), and t1_k,
    t2_k, n_k an orthonormal frame, so p = u t1_k + v t2_k + (w - o_k) n_k. In order: the
    left, right, top and bottom edges of the image (planes through the camera centre and the
    outer boundary of the outermost pixels, c = -1/2, W - 1/2, r = -1/2, H - 1/2), then the
    depth range's near (z = min_depth_m) and far (z = max_depth_m) ends.
    """
    near, far = _positive("min_depth_m", min_depth_m), _positive("max_depth_m", max_depth_m)
    if not near < far:
        raise ValueError(f"need min_depth_m < max_depth_m, got {min_depth_m}, {max_depth_m}")
    k = intrinsics
    x_left, x_right = (-0.5 - k.cx) / k.fx, (k.width - 0.5 - k.cx) / k.fx
    y_top, y_bottom = (-0.5 - k.cy) / k.fy, (k.height - 0.5 - k.cy) / k.fy
    normals = np.array([[-1.0, 0.0, x_left], [1.0, 0.0, -x_right], [0.0, -1.0, y_top],
                        [0.0, 1.0, -y_bottom], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = np.array([0.0, 0.0, 0.0, 0.0, near, -far])
    t1 = np.array([[0.0, 1.0, 0.0]] * 2 + [[1.0, 0.0, 0.0]] * 4)
    t2 = np.cross(normals, t1)
    return normals, offsets, t1, t2


def _edge_cover_boxes(q: np.ndarray, reach: float, cell: float):
    """Step 7's cover in one plane's frame: q (N, 3) the points' (u, v, w) (w: height beyond
    the plane). Returns (lo (M, 3), hi (M, 3)): per cube of the grid of side ``cell`` above
    the plane (w >= 0) that some ball B(q_i, reach) meets, the bounding box of the balls'
    parts inside it (cubes in (i, j, k) order). The points go in blocks of
    _EDGE_COVER_BLOCK (bounds the (block, cubes, 3) temporaries)."""
    span = int(math.ceil(2.0 * reach / cell)) + 2  # cubes per axis in the plane around a ball
    layers = int(math.ceil((max(float(q[:, 2].max()), 0.0) + reach) / cell))
    di, dj, dk = np.meshgrid(np.arange(span), np.arange(span), np.arange(layers),
                             indexing="ij")
    offsets = np.stack((di.ravel(), dj.ravel(), dk.ravel()), axis=1)  # (C, 3)
    cells, box_lo, box_hi = [], [], []
    for start in range(0, q.shape[0], _EDGE_COVER_BLOCK):
        qq = q[start:start + _EDGE_COVER_BLOCK, None, :]  # (B, 1, 3)
        base = np.floor((qq[:, :, :2] - reach) / cell).astype(np.int64)
        ijk = offsets[None, :, :] + np.concatenate(
            (base, np.zeros((qq.shape[0], 1, 1), np.int64)), axis=2)  # (B, C, 3)
        lo = ijk * cell
        hi = lo + cell
        gap = np.maximum(np.maximum(lo - qq, 0.0), qq - hi)  # per axis, from q to the cube
        gap2 = gap * gap
        total = gap2.sum(axis=2)
        hit = total <= reach * reach
        # The ball's extent along each axis at the cube's nearest point in the other two:
        # sqrt(R^2 - the other two gaps^2), clipped to the cube.
        half = np.sqrt(np.maximum(reach * reach - (total[..., None] - gap2), 0.0))
        cells.append(ijk[hit])
        box_lo.append(np.maximum(lo, qq - half)[hit])
        box_hi.append(np.minimum(hi, qq + half)[hit])
    cells, box_lo, box_hi = np.vstack(cells), np.vstack(box_lo), np.vstack(box_hi)
    if cells.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    order = np.lexsort((cells[:, 2], cells[:, 1], cells[:, 0]))
    cells, box_lo, box_hi = cells[order], box_lo[order], box_hi[order]
    starts = np.flatnonzero(_changes([cells[:, 0], cells[:, 1], cells[:, 2]]))
    return (np.minimum.reduceat(box_lo, starts, axis=0),
            np.maximum.reduceat(box_hi, starts, axis=0))


def edge_cover(points_C: np.ndarray, planes, reach_m: float, margin_m: float = 0.0,
               cell_m: float | None = None, intrusion_m: float | None = None):
    """Spheres covering every point beyond a plane of the view within ``reach_m`` of a point
    of ``points_C`` (step 7), in the camera frame C.

    For each plane k of ``planes`` (``frustum_planes``) that some point comes within reach_m
    of, in the plane's frame (u, v, w) (w: the height beyond it): the cubes of a grid of side
    ``cell_m`` (EDGE_CELL_M) above the plane (w >= 0) that a ball B(q_i, reach_m) meets; per
    cube, the bounding box of the balls' parts inside it (per ball and axis exact: the ball's
    extent at the cube's nearest point in the other two axes, clipped to the cube); one
    sphere per box, its circumscribed sphere + ``margin_m``. A box on the plane (lowest w =
    w0) is first raised to a height of at least (d^2 / 4 - (i + w0)^2) / (i + w0) (d its
    diagonal in the plane), so that no sphere reaches more than i = ``intrusion_m``
    (EDGE_INTRUSION_M) + margin_m back into the view. Every point beyond plane k within
    reach_m of a point lies in its cube's box, so in its sphere. Returns (centres (M, 3),
    radii (M,)): the planes in order, each plane's cubes in (i, j, k) order.
    """
    q = _points("points_C", points_C)
    reach = _non_negative("reach_m", reach_m)
    margin = _non_negative("margin_m", margin_m)
    cell = _positive("cell_m", EDGE_CELL_M if cell_m is None else cell_m)
    intrusion = _positive("intrusion_m", EDGE_INTRUSION_M if intrusion_m is None
                          else intrusion_m)
    normals, offsets, t1, t2 = planes
    centres, radii = [np.zeros((0, 3))], [np.zeros(0)]
    if q.shape[0] == 0 or reach == 0.0:
        return centres[0], radii[0]
    for k in range(normals.shape[0]):
        w = q @ normals[k] + offsets[k]
        near = w >= -reach
        if not near.any():
            continue
        qk = q[near]
        lo, hi = _edge_cover_boxes(np.column_stack((qk @ t1[k], qk @ t2[k], w[near])), reach,
                                   cell)
        d2 = ((hi[:, :2] - lo[:, :2]) ** 2).sum(axis=1)
        floor = intrusion + lo[:, 2]
        hi[:, 2] = np.maximum(hi[:, 2], lo[:, 2] + (0.25 * d2 - floor * floor) / floor)
        mid = 0.5 * (lo + hi)
        centres.append(mid[:, :1] * t1[k] + mid[:, 1:2] * t2[k]
                       + (mid[:, 2] - offsets[k])[:, None] * normals[k])
        radii.append(0.5 * np.sqrt(((hi - lo) ** 2).sum(axis=1)) + margin)
    return np.vstack(centres), np.concatenate(radii)


@dataclasses.dataclass(frozen=True, eq=False)
class FrameResult:
    """What one depth frame gave.

    Attributes:
        detections: one Detection per cluster (regions -1, hint_id -1); empty unless "ok".
        cloud: (K, 3) foreground points (robot points removed) for display, K <=
            MAX_CLOUD_POINTS, evenly decimated in pixel order.
        valid_fraction: fraction of the frame's pixels with a valid return (finite, > 0).
        status: "ok"; "invalid" (NaN, inf or negative depths present: nothing processed);
            "empty" (no valid return at all, e.g. an all-zero frame, or fewer than
            ``min_valid_fraction`` of the pixels).
    """

    detections: tuple
    cloud: np.ndarray
    valid_fraction: float
    status: str

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"FrameResult.status must be one of {STATUSES}, got {self.status!r}")
        cloud = np.array(self.cloud, dtype=float, copy=True).reshape(-1, 3)
        cloud.setflags(write=False)
        object.__setattr__(self, "cloud", cloud)
        object.__setattr__(self, "detections", tuple(self.detections))
        fraction = float(self.valid_fraction)
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"FrameResult.valid_fraction must lie in [0, 1], got {fraction}")
        object.__setattr__(self, "valid_fraction", fraction)


def _decimate(points: np.ndarray, limit: int = MAX_CLOUD_POINTS) -> np.ndarray:
    if points.shape[0] <= limit:
        return points
    return points[np.linspace(0, points.shape[0] - 1, limit).astype(np.int64)]


class DepthPipeline:
    """One camera's depth frames -> Detections (the module docstring's steps 1-6).

    Args:
        intrinsics: the camera's intrinsics (its shape must be camera.height x camera.width).
        X_WC: the camera's pose (a RigidTransform, camera_model.camera_pose).
        pipeline: the pipeline parameters (tolerances, voxel size, margins, stride).
        camera: the camera (its noise model sets the foreground tolerance's noise term).
    """

    def __init__(self, intrinsics: CameraIntrinsics, X_WC, pipeline: CameraPipelineConfig,
                 camera: DepthCameraConfig):
        if (camera.height, camera.width) != intrinsics.shape:
            raise ValueError(f"camera {camera.name!r} is {camera.width} x {camera.height} but "
                             f"the intrinsics are {intrinsics.width} x {intrinsics.height}")
        self._intrinsics = intrinsics
        self._R_WC, self._p_WC = _pose(X_WC)
        self._pipeline = pipeline
        self._camera = camera
        pipeline.Validate("DepthPipeline", "pipeline")  # one rule per field: perception/config.py
        self._stride = int(pipeline.pixel_stride)
        self._tolerance = float(pipeline.background_tolerance_m)
        self._robot_margin = float(pipeline.robot_margin_m)
        self._voxel = float(pipeline.voxel_size_m)
        self._unseen = float(pipeline.unseen_depth_m)
        self._radius_margin = float(pipeline.radius_margin_m)
        self._min_points = int(pipeline.min_cluster_points)
        self._merge = pipeline.merge_along_rays
        self._min_valid = float(pipeline.min_valid_fraction)
        stereo_depth_sigma(1.0, intrinsics, camera.noise)  # validates the noise model
        self._reach = float(pipeline.border_reach_m)
        self._edge_pixels = edge_pixel_mask(intrinsics.shape, self._stride,
                                            pipeline.border_band_px)
        near, far = camera.min_depth_m, camera.max_depth_m
        self._planes = frustum_planes(intrinsics, near, far)
        # Every point within R of a point's unseen segment (length D, step 6) lies within
        # R' = sqrt(R^2 + D^2 / 4) of one of the segment's ends.
        self._edge_reach = math.hypot(self._reach, 0.5 * self._unseen) if self._reach else 0.0
        self._range_ends = (  # step 7: returns nearer than [0] or farther than [1]
            near + self._voxel + RANGE_END_NOISE_SIGMAS * float(
                stereo_depth_sigma(near, intrinsics, camera.noise)),
            far - self._voxel - RANGE_END_NOISE_SIGMAS * float(
                stereo_depth_sigma(far, intrinsics, camera.noise)))
        self._xn, self._yn = _pixel_rays(intrinsics, self._stride)
        self._background: BackgroundModel | None = None
        self._threshold: np.ndarray | None = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    @property
    def background(self) -> BackgroundModel | None:
        return self._background

    def foreground_tolerance(self) -> np.ndarray:
        """(H, W) per-pixel tolerance [m] (module docstring, step 2); needs a background."""
        bg = self._require_background().depth
        sigma = stereo_depth_sigma(np.where(np.isfinite(bg), bg, 0.0), self._intrinsics,
                                   self._camera.noise)
        return self._tolerance + BACKGROUND_NOISE_SIGMAS * sigma

    def set_background(self, frames) -> None:
        """Capture the background from frames without people (BackgroundModel.FromFrames)."""
        background = BackgroundModel.FromFrames(frames)
        if background.shape != self._intrinsics.shape:
            raise ValueError(f"background frames must have shape {self._intrinsics.shape}, "
                             f"got {background.shape}")
        self._background = background
        threshold = background.depth - self.foreground_tolerance()  # +inf stays +inf
        s = self._stride
        self._threshold = np.ascontiguousarray(threshold[::s, ::s]).astype(np.float32)

    def _require_background(self) -> BackgroundModel:
        if self._background is None:
            raise RuntimeError("DepthPipeline has no background: call set_background(frames) "
                               "with frames captured without people before process()")
        return self._background

    def process(self, depth: np.ndarray, robot_centres: np.ndarray,
                robot_radii: np.ndarray) -> FrameResult:
        """One depth frame (H, W) [m] and the robot's spheres (W) -> FrameResult."""
        self._require_background()
        d = _as_depth(depth, self._intrinsics)
        centres = _points("robot_centres", robot_centres)
        radii = np.asarray(robot_radii, dtype=float).reshape(-1)
        if radii.shape != (centres.shape[0],) or not np.all(np.isfinite(radii)) \
                or (radii < 0.0).any():
            raise ValueError(f"robot_radii must be {centres.shape[0]} finite values >= 0 "
                             f"(shape {radii.shape} given, or NaN / negative)")
        with np.errstate(invalid="ignore"):
            finite = np.isfinite(d)
            valid = finite & (d > 0.0)
            n_valid = int(np.count_nonzero(valid))
            fraction = n_valid / d.size
            if not finite.all() or (d < 0.0).any():
                return FrameResult((), np.zeros((0, 3)), fraction, "invalid")
        if n_valid == 0 or fraction < self._min_valid:  # nothing, or too little, to trust
            return FrameResult((), np.zeros((0, 3)), fraction, "empty")
        s = self._stride
        ds = d[::s, ::s]
        foreground = (ds > 0.0) & (ds < self._threshold)
        points = _back_project(ds, foreground, self._xn, self._yn, self._R_WC, self._p_WC)
        edge = self._edge_points(ds, foreground)
        if centres.shape[0] > 0 and points.shape[0] > 0:
            kept = ~robot_point_mask(points, centres, radii, self._robot_margin)
            points, edge = points[kept], edge[kept]
        detections = []
        if points.shape[0] > 0:
            voxels = _voxelise(points, self._voxel)
            component, clusters = _voxel_clusters(voxels, self._min_points)
            if clusters and self._merge:
                detections = self._merged_detections(points, voxels, component, clusters, edge)
            elif clusters:
                p_WS, r_S = _voxel_spheres(points, voxels, self._p_WC, self._unseen,
                                           self._radius_margin)
                label = np.empty(points.shape[0], dtype=np.int64)
                label[voxels.order] = component[voxels.voxel_of_sorted]
                detections = [self._with_edge_cover(p_WS[v], r_S[v],
                                                    points[edge & (label == component[v[0]])])
                              for v in clusters]
        return FrameResult(tuple(detections), _decimate(points), fraction, "ok")

    def _with_edge_cover(self, centres: np.ndarray, radii: np.ndarray,
                         edge_W: np.ndarray) -> Detection:
        """A cluster's Detection: its spheres, then (step 7) the cover of what lies beyond the
        view within border_reach_m of its edge points and of the unseen depth behind them."""
        if edge_W.shape[0] == 0 or self._reach == 0.0:
            return _detection(centres, radii)
        p_C = (edge_W - self._p_WC) @ self._R_WC
        ends = p_C * (1.0 + self._unseen / np.linalg.norm(p_C, axis=1))[:, None]
        c_C, r_C = edge_cover(np.vstack((p_C, ends)), self._planes, self._edge_reach,
                              self._radius_margin)
        if r_C.shape[0] == 0:
            return _detection(centres, radii)
        return _detection(np.vstack((centres, c_C @ self._R_WC.T + self._p_WC)),
                          np.concatenate((radii, r_C)), num_seen=radii.shape[0])

    def _edge_points(self, ds: np.ndarray, foreground: np.ndarray) -> np.ndarray:
        """Step 7: which foreground points (in pixel order) are edge points."""
        near, far = self._range_ends
        return (self._edge_pixels[foreground] | (ds[foreground] <= near)
                | (ds[foreground] >= far))

    def _merged_detections(self, points, voxels, component, clusters, edge) -> list:
        """Step 6b for each kept cluster (its points in pixel order, as cluster_points), step 7
        for its edge points."""
        rank = np.full(component.max() + 1, -1, dtype=np.int64)
        rank[component[[v[0] for v in clusters]]] = np.arange(len(clusters))
        label = np.empty(points.shape[0], dtype=np.int64)
        label[voxels.order] = rank[component[voxels.voxel_of_sorted]]
        detections = []
        for c in range(len(clusters)):
            mine = label == c
            p_WS, r_S, _ = _ray_spheres(np.take(points, np.flatnonzero(mine), axis=0),
                                        self._p_WC, self._voxel, self._unseen,
                                        self._radius_margin)
            detections.append(self._with_edge_cover(p_WS, r_S, points[mine & edge]))
        return detections


def _detection(centres: np.ndarray, radii: np.ndarray, num_seen: int | None = None
               ) -> Detection:
    return Detection(centres=centres, radii=radii, regions=np.full(radii.shape[0], -1, np.int64),
                     hint_id=-1, num_seen=num_seen)
