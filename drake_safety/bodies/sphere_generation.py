"""Sphere sets generated from an arm's collision geometry (``drake-safety spheres``).

Any model that loads into a MultibodyPlant can be protected: for every body B with collision
geometry, each geometry G (posed at ``X_BG`` in B) is covered by spheres, and the spheres are
written in B's frame (``p_BS = X_BG * p_GS``) in the format of
:mod:`drake_safety.bodies.robot_spheres`.

Two properties hold for every sphere set made here.

*Conservative by construction (envelopment).* Each shape K is split into pieces (slabs, sectors,
grid cells) that together contain K, and every piece lies inside the sphere made for it. So the
union U of a body's spheres contains its geometry, and for any obstacle O: if O touches K, a
point common to both lies in some sphere (sphere distance <= 0); if O is apart, its nearest
point of K lies in some sphere S, so ``|p_O - c_S| - R_S <= dist(O, K)``. Sphere distances never
exceed the true (non-negative) distance.

*Bounded excess.* The excess of a sphere S (centre c, radius R) is the largest distance from a
point of S to K. If K contains the ball of radius rho around c (rho = the depth of c in K, the
distance from c to K's boundary), every point p of S satisfies
``dist(p, K) <= dist(p, B(c, rho)) = |p - c| - rho <= R - rho``; if c lies outside K at distance
d, ``dist(p, K) <= |p - c| + d <= R + d``. In both cases ``excess(S) <= R + sd(c)`` with sd the
signed distance (negative inside). A shape's reported excess is the largest such bound over its
spheres (an upper bound, tight for capsules and box corners), and the covering with the fewest
spheres whose bound is <= ``max_excess`` is chosen. For a point obstacle outside every sphere,
the sphere distance underestimates the true one by at most the excess.

Shapes (geometry frame G, Drake's conventions: capsules and cylinders along G's z):

* Sphere: itself, excess 0.
* Capsule (radius r, length L between the cap centres): n spheres centred evenly on the axis
  segment, spacing s = L / (n - 1), radius ``R = sqrt(r² + (s/2)²)`` (as
  :func:`drake_safety.bodies.obstacle_spheres.capsule_spheres`): a capsule point lies within r of
  its nearest segment point, which is within s/2 along the axis of a centre (or is an end
  centre), so within R of that centre. Excess ``R - r`` exactly (the centres are at depth r).
  One sphere: ``R = r + L/2``, excess L/2.
* Cylinder (radius r, length L): stacked slabs; the two end slabs (thickness t_e) and the
  interior slabs (equal thickness t_i) are each covered by m sector spheres over the annulus
  ``rho0 <= rho <= r`` (sectors of half-angle ``D = pi / m``; rho0 = 0: pie sectors) plus,
  optionally, one on-axis sphere over the inner disc ``rho <= rho0``. A sector's sphere sits on
  its bisector at radius rho_c, in the slab's mid-plane. The squared distance from it to a
  sector point (rho, theta) is ``rho_c² + rho² - 2 rho_c rho cos(theta)``, convex in rho and
  growing with |theta|, so the farthest points are the outline's corners and
  ``R = sqrt(max(rho_c² + rho0² - 2 rho_c rho0 cos D, rho_c² + r² - 2 rho_c r cos D) + (t/2)²)``
  encloses the piece; the inner sphere has ``R0 = sqrt(rho0² + (t/2)²)``. Depth of a centre:
  ``min(r - rho_c, distance to the nearer end face)``. rho0 and rho_c are picked on grids to
  minimise the bound. (With on-axis spheres alone an end face cannot get an excess below
  ``(sqrt(2) - 1) r``, hence the sectors.) A wide disc that this cannot cover within the sphere
  budget falls back to adaptive cells (below) with the cylinder's exact signed distance.
* Box (half sizes h): a grid of n_x × n_y × n_z equal cells, one sphere per cell at its centre
  with the cell's half-diagonal ``|δ|`` (``δ_k = h_k / n_k``) as radius. Depth of a cell centre
  ``>= min_k δ_k``, so excess ``<= |δ| - min_k δ_k`` (attained at a corner cell).
* Ellipsoid (semi-axes a, b, c): the fewer of (1) spheres on the longest axis, one per equal
  slab (:func:`_ellipsoid_axis_cover`, exact radii and depths), and (2) adaptive cells: the
  bounding box is halved (longest side first) until each cell either certainly misses the shape
  or its circumscribed sphere's bound ``R + sd(c)`` is <= max_excess. There, with
  ``s = sqrt(x²/a² + y²/b² + z²/c²)`` at c and ``m = min(a, b, c)``: inside,
  ``depth >= (1 - s) m`` (``c + B(0, (1 - s) m) ⊆ c + (1 - s)E ⊆ sE + (1 - s)E = E``);
  outside, ``dist <= |c| (1 - 1/s)`` (the radial point c/s is on the surface) and
  ``dist >= (s - 1) m`` (used to drop cells).
* Mesh / Convex, by the convex hull Drake itself uses for their proximity queries: the fewer
  of a grid of equal cells over the hull's bounding box and adaptive cells, where each cell's
  sphere encloses the hull's part inside the cell (from the vertices of hull ∩ cell: vertices
  of one inside the other and edge-face crossings) and sd is the exact signed distance to the
  hull. Valid, but not minimal: fat or pointed hulls take many spheres.
* HalfSpace, MeshcatCone and anything else: a ValueError naming the body and geometry.

Every number written is rounded to 1 µm: a centre moved by rounding adds its displacement to the
radius, and radii are rounded up, so the written spheres contain the computed ones; the bound is
raised accordingly (and the coverings aim ``3e-6`` m below ``max_excess`` to leave room).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import pathlib

import numpy as np

from drake_safety.bodies.robot_spheres import RobotSpheres
from drake_safety.resources import AddDrakeSafetyPackage, resolve_package_url

#: The default largest excess of a sphere over the geometry it covers [m].
DEFAULT_MAX_EXCESS = 0.02

#: The default largest number of spheres for one collision geometry.
DEFAULT_MAX_SPHERES_PER_GEOMETRY = 64

_DECIMALS = 6  # 1 µm
_ROUND_SLACK = 3e-6  # >= 1e-6 (radius ceil) + 2 * sqrt(3)/2 * 1e-6 (centre rounding, twice)


@dataclasses.dataclass(frozen=True, eq=False)
class ShapeCover:
    """Spheres enveloping one shape, in the shape's geometry frame G.

    Attributes:
        p_GS: (n, 3) sphere centres in G [m].
        radii: (n,) radii [m].
        excess: An upper bound on the distance from any point of the spheres to the shape [m].
        kind: The shape's kind, e.g. ``"capsule"``.
    """

    p_GS: np.ndarray
    radii: np.ndarray
    excess: float
    kind: str

    @property
    def num_spheres(self) -> int:
        return int(self.radii.shape[0])


@dataclasses.dataclass(frozen=True, eq=False)
class LinkSpheres:
    """The generated spheres of one body B, as written (rounded to 1 µm).

    Attributes:
        body_name: The body's name.
        p_BS: (n, 3) sphere centres in the body frame B [m].
        radii: (n,) radii [m].
        excess: An upper bound on the distance from any point of the spheres to the body's
            collision geometry [m].
        geometry_kinds: The kind of each collision geometry covered, in Drake's order.
    """

    body_name: str
    p_BS: np.ndarray
    radii: np.ndarray
    excess: float
    geometry_kinds: tuple[str, ...]

    @property
    def num_spheres(self) -> int:
        return int(self.radii.shape[0])


@dataclasses.dataclass(frozen=True, eq=False)
class GeneratedSpheres:
    """A model's generated sphere sets.

    Attributes:
        model_name: The model instance the bodies belong to.
        max_excess: The requested largest excess [m].
        links: One entry per body with collision geometry, in body-index order.
    """

    model_name: str
    max_excess: float
    links: tuple[LinkSpheres, ...]

    @property
    def num_spheres(self) -> int:
        return sum(link.num_spheres for link in self.links)

    @property
    def worst_excess(self) -> float:
        return max(link.excess for link in self.links)

    def to_robot_spheres(self) -> RobotSpheres:
        """The same spheres as :class:`RobotSpheres` (what ``LoadRobotSpheres`` gives)."""
        return RobotSpheres(
            body_names=tuple(link.body_name for link in self.links),
            link_of_sphere=np.concatenate([np.full(link.num_spheres, k, dtype=np.intp)
                                           for k, link in enumerate(self.links)]),
            p_BS=np.concatenate([link.p_BS for link in self.links]),
            radii=np.concatenate([link.radii for link in self.links]),
            model_name=self.model_name,
        )


# ---------------------------------------------------------------- shapes


def _check_excess(max_excess: float) -> float:
    if not (isinstance(max_excess, int | float) and math.isfinite(max_excess)
            and max_excess > 0):
        raise ValueError(f"max_excess must be a finite number > 0 m, got {max_excess!r}")
    return float(max_excess)


def _too_many(kind: str, dims: str, max_excess: float, max_spheres: int) -> ValueError:
    return ValueError(
        f"{kind} ({dims}) cannot be covered with excess <= {max_excess:g} m by at most "
        f"{max_spheres} spheres; allow a larger max excess (or more spheres per geometry)")


def SphereCover(radius: float) -> ShapeCover:
    """A sphere covers itself: one sphere, excess 0."""
    return ShapeCover(np.zeros((1, 3)), np.array([float(radius)]), 0.0, "sphere")


def CapsuleCover(radius: float, length: float, max_excess: float,
                 max_spheres: int = DEFAULT_MAX_SPHERES_PER_GEOMETRY) -> ShapeCover:
    """The fewest on-axis spheres enveloping a capsule along G's z with excess <= max_excess.

    Args:
        radius: r > 0 [m].
        length: L >= 0 [m], between the centres of the two caps.
        max_excess: The bound on ``R - r`` (``L / 2`` for a single sphere) [m].
        max_spheres: The largest number of spheres allowed.

    Raises:
        ValueError: If no n <= max_spheres meets the bound.
    """
    r, L, e = float(radius), float(length), _check_excess(max_excess)
    for n in range(1, max_spheres + 1):
        if n == 1:
            R, excess = r + 0.5 * L, 0.5 * L
        else:
            R = math.hypot(r, 0.5 * L / (n - 1))
            excess = R - r
        if excess <= e:
            z = np.linspace(-0.5 * L, 0.5 * L, n) if n > 1 else np.zeros(1)
            p_GS = np.column_stack([np.zeros(n), np.zeros(n), z])
            return ShapeCover(p_GS, np.full(n, R), excess, "capsule")
    raise _too_many("capsule", f"radius {r:g} m, length {L:g} m", e, max_spheres)


_RHO0_SAMPLES = 17
_RHOC_SAMPLES = 33


def _slab_spheres(r: float, t: np.ndarray, zdepth: np.ndarray, m: int, inner: bool):
    """Best sphere layout for slabs of a cylinder (radius r) of thickness t.

    A slab is covered by m sector spheres of half-angle ``D = pi / m`` over the annulus
    ``[rho0, r]`` (rho0 = 0: pie sectors), plus, if ``inner``, one on-axis sphere over the disc
    ``rho <= rho0``. rho0 and the sector centres' radius rho are picked on grids to minimise
    the slab's excess bound.

    Args:
        r: The cylinder radius.
        t: (k,) slab thicknesses.
        zdepth: (k,) distance from each slab's mid-plane to the cylinder's nearer end face.
        m: Number of sectors.
        inner: Whether an on-axis sphere covers the inner disc.

    Returns:
        (rho0 (k,), rho (k,), R0 (k,), R (k,), excess (k,)).
    """
    t = np.asarray(t, dtype=float)[:, None, None]
    zdepth = np.asarray(zdepth, dtype=float)[:, None, None]
    if inner:
        rho0 = np.linspace(0.0, r, _RHO0_SAMPLES)[1:][None, :, None]
    else:
        rho0 = np.zeros((1, 1, 1))
    if m == 1 and not inner:
        rho = np.zeros((1, 1, 1))
    else:
        rho = np.linspace(0.0, r, _RHOC_SAMPLES)[None, None, :]
    cos_d = math.cos(math.pi / m)
    w2 = np.maximum(rho**2 + rho0**2 - 2.0 * rho * rho0 * cos_d,
                    rho**2 + r**2 - 2.0 * rho * r * cos_d)
    R = np.sqrt(np.maximum(w2, 0.0) + 0.25 * t**2)
    excess = R - np.minimum(r - rho, zdepth)
    R0 = np.sqrt(rho0**2 + 0.25 * t**2)
    if inner:
        excess = np.maximum(excess, R0 - np.minimum(r, zdepth))
    k = excess.shape[0]
    flat = excess.reshape(k, -1)
    best = np.argmin(flat, axis=1)
    i0, ic = np.unravel_index(best, excess.shape[1:])
    rows = np.arange(k)
    full = excess.shape
    return (np.broadcast_to(rho0, full)[rows, i0, ic], np.broadcast_to(rho, full)[rows, i0, ic],
            np.broadcast_to(R0, full)[rows, i0, ic], np.broadcast_to(R, full)[rows, i0, ic],
            flat[rows, best])


def _slab_layout(r, t, zdepth, z, m, inner):
    rho0, rho, R0, R, excess = (float(v[0]) for v in _slab_spheres(r, [t], [zdepth], m, inner))
    theta = 2.0 * math.pi * np.arange(m) / m
    centres = [np.column_stack([rho * np.cos(theta), rho * np.sin(theta), np.full(m, z)])]
    radii = [np.full(m, R)]
    if inner:
        centres.append(np.array([[0.0, 0.0, z]]))
        radii.append(np.array([R0]))
    return np.concatenate(centres), np.concatenate(radii), excess


@functools.lru_cache(maxsize=256)
def _cylinder_plan(r: float, L: float, e: float, max_spheres: int, max_sectors: int):
    """The cheapest (count, excess, t_e, end variant, k_i, interior variant) or None."""
    hl = 0.5 * L
    variants = [(m, inner) for m in range(1, max_sectors + 1) for inner in (False, True)
                if not (m == 1 and inner)]
    best = None

    def consider(plan):
        nonlocal best
        if plan[1] <= e and plan[0] <= max_spheres and (best is None or plan[:2] < best[:2]):
            best = plan

    for m, inner in variants:  # one slab
        ex = _slab_spheres(r, [L], [hl], m, inner)[-1][0]
        consider((m + inner, float(ex), L, (m, inner), 0, None))
    t_e = np.array(sorted({L / k for k in range(2, 17)} | {hl * j / 24 for j in range(1, 25)}))
    ends = {v: _slab_spheres(r, t_e, 0.5 * t_e, *v)[-1] for v in variants}
    middle = L - 2.0 * t_e
    k_i = np.arange(1, 33)
    has_middle = middle > 1e-12 * max(L, 1.0)
    tt_e, kk = np.meshgrid(t_e[has_middle], k_i, indexing="ij")
    t_i = (L - 2.0 * tt_e) / kk
    interiors = {v: _slab_spheres(r, t_i.ravel(), (tt_e + 0.5 * t_i).ravel(), *v)[-1]
                 .reshape(t_i.shape) for v in variants}
    rows = np.flatnonzero(has_middle)
    for v_e in variants:
        n_e = 2 * (v_e[0] + v_e[1])
        for j in np.flatnonzero((ends[v_e] <= e) & ~has_middle):
            consider((n_e, float(ends[v_e][j]), float(t_e[j]), v_e, 0, None))
        for v_i in variants:
            ok = interiors[v_i] <= e
            for row, j in enumerate(rows):
                if ends[v_e][j] > e or not ok[row].any():
                    continue
                col = int(np.argmax(ok[row]))
                count = n_e + int(k_i[col]) * (v_i[0] + v_i[1])
                excess = max(float(ends[v_e][j]), float(interiors[v_i][row, col]))
                consider((count, excess, float(t_e[j]), v_e, int(k_i[col]), v_i))
    return best


def CylinderCover(radius: float, length: float, max_excess: float,
                  max_spheres: int = DEFAULT_MAX_SPHERES_PER_GEOMETRY,
                  max_sectors: int = 12) -> ShapeCover:
    """The fewest slab spheres enveloping a cylinder along G's z (module docstring).

    Searches one slab, or two end slabs of thickness t_e around k_i equal interior slabs, each
    slab covered by m sector spheres (and optionally one on-axis sphere for an inner disc), for
    the fewest spheres with excess <= max_excess (ties: the smaller excess).

    Raises:
        ValueError: If no such covering has at most max_spheres spheres.
    """
    r, L, e = float(radius), float(length), _check_excess(max_excess)
    plan = _cylinder_plan(r, L, e, int(max_spheres), int(max_sectors))
    if plan is None:  # e.g. a wide disc, which needs several rings: halve cells instead
        hl = 0.5 * L

        def sd_bounds(p):
            radial = np.hypot(p[:, 0], p[:, 1]) - r
            axial = np.abs(p[:, 2]) - hl
            outside = np.hypot(np.maximum(radial, 0.0), np.maximum(axial, 0.0))
            sd = np.where((radial <= 0) & (axial <= 0), np.maximum(radial, axial), outside)
            return sd, sd

        return _adaptive_cover("cylinder", f"radius {r:g} m, length {L:g} m",
                               np.array([r, r, hl]), sd_bounds, e, max_spheres)
    _, _, t_e, v_e, k_i, v_i = plan
    hl = 0.5 * L
    if t_e >= L:  # one slab
        slabs = [(0.0, L, hl, v_e)]
    else:
        slabs = [(-hl + 0.5 * t_e, t_e, 0.5 * t_e, v_e), (hl - 0.5 * t_e, t_e, 0.5 * t_e, v_e)]
        if k_i:
            t_i = (L - 2.0 * t_e) / k_i
            slabs += [(-hl + t_e + t_i * (j + 0.5), t_i, t_e + 0.5 * t_i, v_i)
                      for j in range(k_i)]
    parts = [_slab_layout(r, t, zd, z, *v) for z, t, zd, v in slabs]
    excess = max(p[2] for p in parts)
    return ShapeCover(np.concatenate([p[0] for p in parts]),
                      np.concatenate([p[1] for p in parts]), excess, "cylinder")


def BoxCover(size, max_excess: float,
             max_spheres: int = DEFAULT_MAX_SPHERES_PER_GEOMETRY) -> ShapeCover:
    """The fewest grid-cell spheres enveloping a box centred in G (module docstring).

    Args:
        size: (3,) full side lengths along G's x, y, z [m].

    Raises:
        ValueError: If no grid of at most max_spheres cells meets the bound.
    """
    e = _check_excess(max_excess)
    h = 0.5 * np.asarray(size, dtype=float).reshape(3)
    # Cells thinner than e/4 never pay off (searched up to that; a box thinner than that keeps
    # one cell across).
    limit = [int(min(max_spheres, math.ceil(hk / (0.25 * e)) + 1)) for hk in h]
    best = None  # (count, excess, cells)
    for nx in range(1, limit[0] + 1):
        ny, nz = np.meshgrid(np.arange(1, limit[1] + 1), np.arange(1, limit[2] + 1),
                             indexing="ij")
        count = nx * ny * nz
        dx, dy, dz = h[0] / nx, h[1] / ny, h[2] / nz
        excess = np.sqrt(dx**2 + dy**2 + dz**2) - np.minimum(dx, np.minimum(dy, dz))
        ok = np.flatnonzero(((count <= max_spheres) & (excess <= e)).ravel())
        if ok.size == 0:
            continue
        j = ok[np.lexsort((excess.ravel()[ok], count.ravel()[ok]))[0]]
        candidate = (int(count.ravel()[j]), float(excess.ravel()[j]),
                     (nx, int(ny.ravel()[j]), int(nz.ravel()[j])))
        if best is None or candidate[:2] < best[:2]:
            best = candidate
    if best is None:
        raise _too_many("box", "size " + " x ".join(f"{2 * v:g}" for v in h) + " m", e,
                        max_spheres)
    cells = np.array(best[2])
    delta = h / cells
    axes = [-h[k] + delta[k] * (2 * np.arange(cells[k]) + 1) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    R = float(np.linalg.norm(delta))
    return ShapeCover(grid, np.full(grid.shape[0], R), best[1], "box")


def _adaptive_cover(kind: str, dims: str, half: np.ndarray, sd_bounds, max_excess: float,
                    max_spheres: int, clip=None) -> ShapeCover:
    """Cells of the box [-half, half] halved until each misses the shape or meets the bound.

    ``sd_bounds(centres) -> (lower, upper)`` bounds the signed distance of each centre. Each
    cell's sphere is the cell's circumscribed sphere, or, with ``clip(centres, halves) ->
    (centres, radii, empty)``, a sphere enclosing the part of the shape inside the cell.
    """
    centres = np.zeros((1, 3))
    halves = half.reshape(1, 3).copy()
    out_c, out_r, out_e = [], [], []
    for _ in range(64):
        if centres.shape[0] == 0:
            break
        if clip is None:
            balls, R = centres, np.linalg.norm(halves, axis=1)
            lower, upper = sd_bounds(centres)
            keep = lower <= R
        else:
            balls, R, empty = clip(centres, halves)
            lower, upper = sd_bounds(balls)
            keep = ~empty
        bound = R + upper
        done = keep & (bound <= max_excess)
        out_c.append(balls[done])
        out_r.append(R[done])
        out_e.append(bound[done])
        split = keep & ~done
        if sum(c.shape[0] for c in out_c) + 2 * np.count_nonzero(split) > max_spheres:
            raise _too_many(kind, dims, max_excess, max_spheres)
        c, hh = centres[split], halves[split]
        axis = np.argmax(hh, axis=1)
        rows = np.arange(c.shape[0])
        hh = hh.copy()
        hh[rows, axis] *= 0.5
        offset = np.zeros_like(c)
        offset[rows, axis] = hh[rows, axis]
        centres = np.concatenate([c - offset, c + offset])
        halves = np.concatenate([hh, hh])
    else:  # pragma: no cover - the sphere budget stops it long before
        raise _too_many(kind, dims, max_excess, max_spheres)
    p = np.concatenate(out_c)
    if p.shape[0] == 0:
        raise ValueError(f"{kind} ({dims}) is empty")
    return ShapeCover(p, np.concatenate(out_r), float(np.max(np.concatenate(out_e))), kind)


def _fewest(kind: str, dims: str, max_excess: float, max_spheres: int, *builders) -> ShapeCover:
    """The cover with the fewest spheres (ties: smaller excess) among those that succeed."""
    covers = []
    for build in builders:
        try:
            covers.append(build())
        except ValueError:
            continue
    covers = [c for c in covers if c.excess <= max_excess and c.num_spheres <= max_spheres]
    if not covers:
        raise _too_many(kind, dims, max_excess, max_spheres)
    return min(covers, key=lambda c: (c.num_spheres, c.excess))


def _ellipsoid_axis_cover(axes: np.ndarray, max_excess: float, max_spheres: int) -> ShapeCover:
    """Spheres on the longest axis of an ellipsoid, one per equal slab across that axis.

    With a the longest semi-axis (along x here), q the larger other one and a slab
    ``|x - x_j| <= h``: a point of the slab's part of E has ``y² + z² <= q² (1 - x²/a²)``, so
    its squared distance to ``(x_j, 0, 0)`` is at most ``f(x) = (x - x_j)² + q² (1 - x²/a²)``,
    convex in x (q <= a): R_j² = max(f(x_j - h), f(x_j + h)). The depth of an on-axis centre is
    exact: for a surface point at x the smallest ``y² + z²`` is ``p² (1 - x²/a²)`` with p the
    smaller other semi-axis, so with ``u = x / a`` the squared depth is the minimum over
    ``u ∈ [-1, 1]`` of ``(a u - |x_j|)² + p² (1 - u²)``, convex in u, at
    ``u = min(1, a |x_j| / (a² - p²))``.
    """
    k = int(np.argmax(axes))
    a = float(axes[k])
    others = np.delete(axes, k)
    q, p = float(np.max(others)), float(np.min(others))
    for n in range(1, max_spheres + 1):
        h = a / n
        x = -a + h * (2 * np.arange(n) + 1)
        ends = np.stack([x - h, x + h])
        f = (ends - x) ** 2 + q**2 * np.maximum(1.0 - ends**2 / a**2, 0.0)
        R = np.sqrt(np.max(f, axis=0))
        ax = np.abs(x)
        gap = a**2 - p**2
        u = np.minimum(1.0, a * ax / gap) if gap > 0 else np.ones_like(ax)
        depth = np.sqrt(np.maximum((a * u - ax) ** 2 + p**2 * (1.0 - u**2), 0.0))
        excess = float(np.max(R - depth))
        if excess <= max_excess:
            p_GS = np.zeros((n, 3))
            p_GS[:, k] = x
            return ShapeCover(p_GS, R, excess, "ellipsoid")
    raise _too_many("ellipsoid", "on its axis", max_excess, max_spheres)


def EllipsoidCover(a: float, b: float, c: float, max_excess: float,
                   max_spheres: int = DEFAULT_MAX_SPHERES_PER_GEOMETRY) -> ShapeCover:
    """Spheres enveloping an ellipsoid with semi-axes a, b, c along G's axes.

    The fewer of: spheres on the longest axis (:func:`_ellipsoid_axis_cover`), or adaptive
    cells (module docstring).
    """
    e = _check_excess(max_excess)
    axes = np.array([a, b, c], dtype=float)
    m = float(np.min(axes))

    def sd_bounds(p):
        s = np.sqrt(np.sum((p / axes) ** 2, axis=1))
        inside = s <= 1.0
        norm = np.linalg.norm(p, axis=1)
        safe = np.where(s > 0, s, 1.0)
        out_upper = np.where(s > 0, norm * (1.0 - 1.0 / safe), 0.0)
        lower = np.where(inside, -np.inf, (s - 1.0) * m)
        upper = np.where(inside, -(1.0 - s) * m, out_upper)
        return lower, upper

    dims = f"semi-axes {a:g}, {b:g}, {c:g} m"
    return _fewest("ellipsoid", dims, e, max_spheres,
                   lambda: _ellipsoid_axis_cover(axes, e, max_spheres),
                   lambda: _adaptive_cover("ellipsoid", dims, axes, sd_bounds, e, max_spheres))


class _Polytope:
    """A convex polytope from a Drake PolygonSurfaceMesh (its faces, outward normals)."""

    def __init__(self, mesh):
        self.vertices = np.array([mesh.vertex(i) for i in range(mesh.num_vertices())])
        self.faces = []
        for f in range(mesh.num_faces()):
            element = mesh.element(f)
            idx = [element.vertex(k) for k in range(element.num_vertices())]
            n = np.asarray(mesh.face_normal(f), dtype=float)
            self.faces.append((self.vertices[idx], n / np.linalg.norm(n)))
        self.normals = np.array([n for _, n in self.faces])
        self.offsets = np.array([n @ v[0] for v, n in self.faces])
        edges = set()
        for f in range(mesh.num_faces()):
            element = mesh.element(f)
            idx = [element.vertex(k) for k in range(element.num_vertices())]
            edges |= {tuple(sorted(pair)) for pair in zip(idx, idx[1:] + idx[:1], strict=True)}
        self.edges = np.array(sorted(edges), dtype=np.intp).reshape(-1, 2)
        # Per face edge: its start and the in-plane normal pointing out of the face polygon.
        starts, outs, first = [], [], []
        for verts, n in self.faces:
            first.append(len(starts))
            centroid = verts.mean(axis=0)
            for a, b in zip(verts, np.roll(verts, -1, axis=0), strict=True):
                m = np.cross(b - a, n)
                m /= np.linalg.norm(m)
                starts.append(a)
                outs.append(m if m @ (centroid - a) < 0 else -m)
        self._edge_start, self._edge_out = np.array(starts), np.array(outs)
        self._face_first = np.array(first, dtype=np.intp)
        self.tolerance = 1e-9 * max(1.0, float(np.max(np.abs(self.vertices))))

    def _inside(self, p: np.ndarray) -> np.ndarray:
        return np.all(p @ self.normals.T <= self.offsets[None, :] + self.tolerance, axis=1)

    def box_intersection_vertices(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """A superset of the vertices of (polytope ∩ box [lo, hi]).

        A vertex of the intersection of two convex polytopes is a vertex of one inside the
        other, or where an edge of one crosses a face of the other; all four kinds are
        collected (with a small tolerance, which can only add points). The intersection is the
        convex hull of these points, so a ball enclosing them encloses it.
        """
        tol = self.tolerance
        V = self.vertices
        out = [V[np.all((V >= lo - tol) & (V <= hi + tol), axis=1)]]
        corners = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                            for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        out.append(corners[self._inside(corners)])
        A, B = V[self.edges[:, 0]], V[self.edges[:, 1]]
        D = B - A
        for axis in range(3):  # polytope edges x box faces
            for value in (lo[axis], hi[axis]):
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = (value - A[:, axis]) / D[:, axis]
                ok = np.isfinite(t) & (t >= -1e-12) & (t <= 1 + 1e-12)
                P = A[ok] + np.clip(t[ok], 0, 1)[:, None] * D[ok]
                P[:, axis] = value
                out.append(P[np.all((P >= lo - tol) & (P <= hi + tol), axis=1)])
        box_edges = [(a, b) for a in range(8) for b in range(a + 1, 8)
                     if bin(a ^ b).count("1") == 1]
        C0 = corners[[a for a, _ in box_edges]]
        C1 = corners[[b for _, b in box_edges]]
        E = C1 - C0  # (12, 3)
        num = self.offsets[None, :] - C0 @ self.normals.T  # (12, F)
        den = E @ self.normals.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        ok = np.isfinite(t) & (t >= -1e-12) & (t <= 1 + 1e-12)
        rows, _ = np.nonzero(ok)
        P = C0[rows] + np.clip(t[ok], 0, 1)[:, None] * E[rows]
        out.append(P[self._inside(P)])
        return np.concatenate(out)

    def clip_cells(self, centres: np.ndarray, halves: np.ndarray):
        """Per cell, a ball enclosing (polytope ∩ cell): (centres, radii, empty).

        The centre is picked among points on the segment from the piece's bounding-box centre
        towards the polytope's vertex centroid (deeper inside) to minimise ``R + sd(centre)``;
        R is the largest distance to the piece's vertices, so the ball encloses the piece.
        """
        balls = np.zeros_like(centres)
        radii = np.zeros(centres.shape[0])
        empty = np.zeros(centres.shape[0], dtype=bool)
        inner = self.vertices.mean(axis=0)
        steps = np.linspace(0.0, 1.0, 11)[:, None]
        for i, (c, h) in enumerate(zip(centres, halves, strict=True)):
            pts = self.box_intersection_vertices(c - h, c + h)
            if pts.shape[0] == 0:
                empty[i] = True
                continue
            mid = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            candidates = mid + steps * (inner - mid)
            R = np.max(np.linalg.norm(pts[None] - candidates[:, None], axis=2), axis=1)
            best = int(np.argmin(R + self.signed_distance(candidates)))
            balls[i] = candidates[best]
            radii[i] = R[best]
        return balls, radii, empty

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """The exact signed distance of points p (k, 3) to the polytope (negative inside).

        Inside: the smallest face-plane slack. Outside: the distance to the nearest face
        polygon, which is ``|h|`` (h the plane distance) where p projects inside the polygon,
        else the distance to one of the polygon's edges.
        """
        p = np.asarray(p, dtype=float).reshape(-1, 3)
        slack = self.offsets[None, :] - p @ self.normals.T  # (k, F), >= 0 inside a face plane
        inside = np.all(slack >= 0.0, axis=1)
        side = np.einsum("kej,ej->ke", p[:, None, :] - self._edge_start[None], self._edge_out)
        in_polygon = np.maximum.reduceat(side, self._face_first, axis=1) <= 0.0  # (k, F)
        on_faces = np.min(np.where(in_polygon, np.abs(slack), np.inf), axis=1)
        A = self.vertices[self.edges[:, 0]]
        D = self.vertices[self.edges[:, 1]] - A
        rel = p[:, None, :] - A[None]
        t = np.clip(np.einsum("kej,ej->ke", rel, D) / np.sum(D**2, axis=1)[None], 0.0, 1.0)
        to_edges = np.min(np.linalg.norm(rel - t[..., None] * D[None], axis=2), axis=1)
        return np.where(inside, -np.min(slack, axis=1), np.minimum(on_faces, to_edges))


def ConvexHullCover(hull_mesh, max_excess: float, kind: str = "convex",
                    max_spheres: int = DEFAULT_MAX_SPHERES_PER_GEOMETRY) -> ShapeCover:
    """Spheres enveloping a convex hull (a ``PolygonSurfaceMesh`` in G).

    The fewer of: a grid of equal cells over the hull's bounding box, or adaptive cells (module
    docstring); either way each cell's sphere encloses the hull's part inside the cell (found
    from the vertices of hull ∩ cell) and its excess bound is ``R + sd(c)`` with sd the exact
    signed distance to the hull.
    """
    e = _check_excess(max_excess)
    poly = _Polytope(hull_mesh)
    lo, hi = poly.vertices.min(axis=0), poly.vertices.max(axis=0)
    mid = 0.5 * (lo + hi)
    dims = f"{poly.vertices.shape[0]} hull vertices, extent " + " x ".join(
        f"{v:.3g}" for v in hi - lo) + " m"

    def sd_bounds(p):
        sd = poly.signed_distance(p + mid)
        return sd, sd

    def clip(centres, halves):
        balls, radii, empty = poly.clip_cells(centres + mid, halves)
        return balls - mid, radii, empty

    def grid():
        # Grids of n_x × n_y × n_z equal cells of the bounding box, by increasing count; each
        # cell's sphere encloses the hull's part in it. The first count with a grid meeting
        # the bound wins (ties: the smaller excess).
        extent = hi - lo
        limit = [int(min(max_spheres, math.ceil(0.5 * x / (0.25 * e)) + 1)) for x in extent]
        grids = sorted((nx * ny * nz, (nx, ny, nz))
                        for nx in range(1, limit[0] + 1) for ny in range(1, limit[1] + 1)
                        for nz in range(1, limit[2] + 1) if nx * ny * nz <= max_spheres)
        found = None
        for count, cells in grids:
            if found is not None and count > found.num_spheres:
                break
            delta = 0.5 * extent / np.array(cells)
            axes = [lo[k] + delta[k] * (2 * np.arange(cells[k]) + 1) for k in range(3)]
            centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            # Outer cells first: most grids fail there, and the search moves on at once.
            centres = centres[np.argsort(-np.linalg.norm((centres - mid) / extent, axis=1),
                                         kind="stable")]
            balls, radii, worst = [], [], 0.0
            for c in centres:
                ball, radius, empty = poly.clip_cells(c[None], delta[None])
                if empty[0]:
                    continue
                worst = max(worst, float(radius[0] + poly.signed_distance(ball)[0]))
                if worst > e:
                    break
                balls.append(ball[0])
                radii.append(radius[0])
            if worst <= e and balls and (found is None or (len(balls), worst)
                                         < (found.num_spheres, found.excess)):
                found = ShapeCover(np.array(balls) - mid, np.array(radii), worst, kind)
        if found is None:
            raise _too_many(kind, dims, e, max_spheres)
        return found

    def adaptive():
        return dataclasses.replace(
            _adaptive_cover(kind, dims, 0.5 * (hi - lo), sd_bounds, e, max_spheres, clip),
            kind=kind)

    cover = _fewest(kind, dims, e, max_spheres, grid, adaptive)
    return dataclasses.replace(cover, p_GS=cover.p_GS + mid)


def CoverShape(shape, max_excess: float = DEFAULT_MAX_EXCESS,
               max_spheres: int = DEFAULT_MAX_SPHERES_PER_GEOMETRY) -> ShapeCover:
    """Spheres enveloping a Drake shape in its own frame G with excess <= max_excess.

    Args:
        shape: A ``pydrake.geometry`` Sphere, Capsule, Cylinder, Box, Ellipsoid, Convex or Mesh.
        max_excess: The largest allowed excess [m] (module docstring).
        max_spheres: The largest number of spheres for this shape.

    Raises:
        ValueError: For another shape (e.g. HalfSpace), or when the bound needs more spheres.
    """
    from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, Mesh, Sphere

    e = _check_excess(max_excess)
    if isinstance(shape, Sphere):
        return SphereCover(shape.radius())
    if isinstance(shape, Capsule):
        return CapsuleCover(shape.radius(), shape.length(), e, max_spheres)
    if isinstance(shape, Cylinder):
        return CylinderCover(shape.radius(), shape.length(), e, max_spheres)
    if isinstance(shape, Box):
        return BoxCover(shape.size(), e, max_spheres)
    if isinstance(shape, Ellipsoid):
        return EllipsoidCover(shape.a(), shape.b(), shape.c(), e, max_spheres)
    if isinstance(shape, Convex | Mesh):
        kind = "convex" if isinstance(shape, Convex) else "mesh"
        return ConvexHullCover(shape.GetConvexHull(), e, kind, max_spheres)
    raise ValueError(f"unsupported collision shape {type(shape).__name__}: spheres can be "
                     "generated for Sphere, Capsule, Cylinder, Box, Ellipsoid, Convex and Mesh")


# ---------------------------------------------------------------- bodies and models


def _round_spheres(p_BS: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Rounds centres to 1 µm and radii up so each written sphere contains its original.

    Returns:
        (p_BS, radii, growth) where growth bounds the added excess (radius increase plus centre
        displacement) over all spheres.
    """
    scale = 10.0**_DECIMALS
    p = np.round(p_BS, _DECIMALS) + 0.0  # + 0.0 turns -0.0 into 0.0
    moved = np.linalg.norm(p - p_BS, axis=1)
    R = np.ceil((radii + moved) * scale - 1e-9) / scale
    R = np.where(R < radii + moved, R + 1.0 / scale, R)
    growth = float(np.max(R - radii + moved))
    return p, R, growth


def _body_spheres(plant, inspector, body, max_excess, max_spheres):
    p_list, r_list, excess, kinds = [], [], 0.0, []
    for geometry_id in plant.GetCollisionGeometriesForBody(body):
        shape = inspector.GetShape(geometry_id)
        try:
            cover = CoverShape(shape, max_excess - _ROUND_SLACK, max_spheres)
        except ValueError as e:
            raise ValueError(f"body {body.name()!r}, geometry "
                             f"{inspector.GetName(geometry_id)!r}: {e}") from None
        X_BG = inspector.GetPoseInFrame(geometry_id)
        p_list.append(X_BG.multiply(cover.p_GS.T).T)
        r_list.append(cover.radii)
        excess = max(excess, cover.excess)
        kinds.append(cover.kind)
    p, R, growth = _round_spheres(np.concatenate(p_list), np.concatenate(r_list))
    for a in (p, R):
        a.setflags(write=False)
    return LinkSpheres(body.name(), p, R, excess + growth, tuple(kinds))


def GenerateRobotSpheres(plant, scene_graph_or_inspector, model_instance=None,
                         max_excess: float = DEFAULT_MAX_EXCESS,
                         max_spheres_per_geometry: int = DEFAULT_MAX_SPHERES_PER_GEOMETRY
                         ) -> GeneratedSpheres:
    """Spheres for every body with collision geometry of a finalized plant.

    Args:
        plant: A finalized MultibodyPlant registered with a SceneGraph.
        scene_graph_or_inspector: That SceneGraph, or its ``model_inspector()``.
        model_instance: The model whose bodies to cover; None: the one model instance (other
            than world and default) whose bodies carry collision geometry.
        max_excess: The largest excess of any sphere over its geometry [m].
        max_spheres_per_geometry: The largest number of spheres for one geometry.

    Returns:
        The spheres, rounded to 1 µm, in each body's frame B (``p_BS``).

    Raises:
        ValueError: No body with collision geometry, bodies of several models with
            model_instance None, an unsupported shape, or a bound that needs too many spheres.
    """
    from pydrake.multibody.tree import BodyIndex, default_model_instance, world_model_instance

    e = _check_excess(max_excess)
    if e <= 2 * _ROUND_SLACK:
        raise ValueError(f"max_excess must be > {2 * _ROUND_SLACK:g} m, got {e:g}")
    if not plant.is_finalized():
        raise ValueError("GenerateRobotSpheres: finalize the plant first")
    inspector = scene_graph_or_inspector
    if callable(getattr(inspector, "model_inspector", None)):
        inspector = inspector.model_inspector()
    bodies = [plant.get_body(BodyIndex(i)) for i in range(plant.num_bodies())]
    bodies = [b for b in bodies if plant.GetCollisionGeometriesForBody(b)]
    if model_instance is None:
        skip = {world_model_instance(), default_model_instance()}
        models = sorted({b.model_instance() for b in bodies if b.model_instance() not in skip},
                        key=int)
        if not models:
            raise ValueError("no body carries collision geometry: nothing to cover with spheres")
        if len(models) > 1:
            names = [plant.GetModelInstanceName(m) for m in models]
            raise ValueError(f"bodies with collision geometry belong to several models {names}; "
                             "choose one")
        model_instance = models[0]
    bodies = [b for b in bodies if b.model_instance() == model_instance]
    name = plant.GetModelInstanceName(model_instance)
    if not bodies:
        raise ValueError(f"model {name!r}: no body carries collision geometry")
    links = tuple(_body_spheres(plant, inspector, b, e, max_spheres_per_geometry)
                  for b in bodies)
    return GeneratedSpheres(model_name=name, max_excess=e, links=links)


def WeldFloatingRoots(plant, model_instances) -> list:
    """Welds each root body of the models (a body no joint has as child) to the world.

    Call before ``Finalize`` (a floating root would otherwise get a free joint). Each body is
    welded at its default free-body pose ``X_WB`` (identity unless the model file poses it).

    Returns:
        The welded bodies.
    """
    welded = []
    for model in model_instances:
        children = {int(plant.get_joint(j).child_body().index())
                    for j in plant.GetJointIndices(model)}
        for index in plant.GetBodyIndices(model):
            if int(index) in children:
                continue
            body = plant.get_body(index)
            default_pose = getattr(plant, "GetDefaultFloatingBaseBodyPose", None)
            if default_pose is None:  # pragma: no cover - drake < 1.51
                default_pose = plant.GetDefaultFreeBodyPose
            plant.WeldFrames(plant.world_frame(), body.body_frame(), default_pose(body))
            welded.append(body)
    return welded


def LoadWeldedModel(url_or_file: str | os.PathLike, time_step: float = 0.0):
    """Loads a model file (or ``package://drake_safety/...`` URL), welds floating roots.

    Returns:
        (diagram, plant, scene_graph, model_instances) with the plant finalized.

    Raises:
        FileNotFoundError: If the file does not exist.
        ValueError: If Drake cannot parse it.
    """
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    text = os.fspath(url_or_file)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    parser = Parser(plant)
    AddDrakeSafetyPackage(parser)
    if text.startswith("package://"):
        path = resolve_package_url(text) if text.startswith("package://drake_safety/") else None
        if path is not None and not path.is_file():
            raise FileNotFoundError(f"{text}: model file not found ({path})")
        load = dict(url=text)
    else:
        if not pathlib.Path(text).is_file():
            raise FileNotFoundError(f"{text}: model file not found")
        load = dict(file_name=text)
    try:
        models = parser.AddModels(**load)
    except RuntimeError as e:
        raise ValueError(f"{text}: Drake could not load the model: {e}") from None
    WeldFloatingRoots(plant, models)
    plant.Finalize()
    return builder.Build(), plant, scene_graph, models


def GenerateRobotSpheresForModel(url_or_file: str | os.PathLike,
                                 max_excess: float = DEFAULT_MAX_EXCESS,
                                 max_spheres_per_geometry: int = DEFAULT_MAX_SPHERES_PER_GEOMETRY
                                 ) -> GeneratedSpheres:
    """:func:`LoadWeldedModel` then :func:`GenerateRobotSpheres` (the CLI's work)."""
    _, plant, scene_graph, _ = LoadWeldedModel(url_or_file)
    return GenerateRobotSpheres(plant, scene_graph, max_excess=max_excess,
                                max_spheres_per_geometry=max_spheres_per_geometry)


# ---------------------------------------------------------------- output


def _number(x: float) -> str:
    return repr(float(round(float(x), _DECIMALS)) + 0.0)


def FormatReport(generated: GeneratedSpheres) -> list[str]:
    """One line per link (spheres, worst excess, shapes) and a total line."""
    lines = []
    width = max(len(link.body_name) for link in generated.links)
    for link in generated.links:
        kinds = ", ".join(link.geometry_kinds)
        noun = "sphere," if link.num_spheres == 1 else "spheres,"
        lines.append(f"{link.body_name:<{width}}  {link.num_spheres:3d} {noun:<8} worst excess "
                     f"{link.excess:.4f} m ({kinds})")
    lines.append(f"total: {generated.num_spheres} spheres, worst excess "
                 f"{generated.worst_excess:.4f} m (max excess {generated.max_excess:g} m)")
    return lines


def FormatRobotSpheresYaml(generated: GeneratedSpheres, command: str = "") -> str:
    """The sphere file's text (robot_spheres format) with a header comment.

    Args:
        generated: The spheres.
        command: The command line that made them, written into the header.
    """
    header = [
        f"# Sphere sets of {generated.model_name}, one set per link, in the link's body frame B:",
        "# center = p_BS (metres), radius in metres. GENERATED, do not edit: regenerate with",
        f"#   {command}" if command else "#   drake-safety spheres MODEL --out FILE",
        "# (drake_safety/bodies/sphere_generation.py). Each link's spheres envelop its collision",
        "# geometry (sphere distances never exceed true distances); no sphere point lies more",
        "# than the link's excess outside the geometry.",
        f"# max excess: {generated.max_excess:g} m; spheres: {generated.num_spheres}; "
        f"worst excess: {generated.worst_excess:.6f} m",
    ]
    header += [f"#   {line}" for line in FormatReport(generated)[:-1]]
    body = [f"model: {generated.model_name}", "links:"]
    for link in generated.links:
        body += [f"  - body: {link.body_name}", "    spheres:"]
        for p, R in zip(link.p_BS, link.radii, strict=True):
            centre = ", ".join(_number(v) for v in p)
            body.append(f"      - {{center: [{centre}], radius: {_number(R)}}}")
    return "\n".join(header + body) + "\n"


def WriteRobotSpheresYaml(generated: GeneratedSpheres, path: str | os.PathLike,
                          command: str = "") -> pathlib.Path:
    """Writes :func:`FormatRobotSpheresYaml` to path (parent folders created)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(FormatRobotSpheresYaml(generated, command), encoding="utf-8")
    return path
