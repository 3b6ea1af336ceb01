"""Compiled (numba) kernels for the hot spots of the 1 kHz safety tick.

* ``critical_points``: the closest (robot sphere, obstacle sphere) pair of every (robot link,
  obstacle id) pair, the search ``spheres.find_critical_points`` defines (it calls this kernel;
  ``spheres.find_critical_points_numpy`` is the NumPy reference). Same floating-point
  operations in the same order as the reference, so the results are bit-identical.
* ``effective_masses``: 1 / (u^T J M^-1 J^T u) for all points with one Cholesky factorisation
  of M per call (``inertia.effective_masses`` calls it).
* ``spheres_valid``: SphereSet's finiteness and radius checks in one pass.
* ``danger_summary``: the per-tick summary the safety planner logs (max DI, min distance, the
  worst DI and its body region per obstacle).
* ``danger_terms``: at every critical point, the approach velocity (eq 3's v), dd/dq, and the
  factors and danger index of eqs (1)-(6) (``danger_evaluation.DangerEvaluation.evaluate``
  calls it; ``danger.distance_factor`` & co. are the vectorised NumPy reference).

Kernels are written as scalar loops (an array expression inside a loop allocates) with
explicit signatures, so there is exactly one machine-code version of each: every input is
typed as a read-only C-contiguous array, which writable arrays convert to at no cost, and a
call never compiles. The wrappers pass C-contiguous float64 / int64 arrays.

Compilation. Numba compiles the kernels when this module is first imported, or loads them
from its on-disk cache (``cache=True``): a cold compile takes ~2.7 s on the 2 shared cores
of the development machine, a cached load ~0.15 s (plus ~0.2 s to import numba). Neither
may happen inside a 1 kHz control tick, so call ``warm_up()`` before the first tick:
``MakeSafetyController`` calls it when it builds the systems. The cache lives in
``drake_safety/core/__pycache__`` (``*.nbi``, ``*.nbc``; ignored by git) when that directory
is writable (an editable install), otherwise in numba's user-wide cache directory
(``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``); ``NUMBA_CACHE_DIR``, when set, takes
precedence over both. With no writable cache directory at all the kernels are compiled on
every import, without warnings.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

_F1 = types.Array(types.float64, 1, "C", readonly=True)
_F2 = types.Array(types.float64, 2, "C", readonly=True)
_F3 = types.Array(types.float64, 3, "C", readonly=True)
_I1 = types.Array(types.int64, 1, "C", readonly=True)

_CP_SIG = (_F2, _F1, _I1, _F2, _F1, _F2, _I1, types.float64, types.float64, types.float64,
           types.float64)
_EM_SIG = (_F3, _F2, _F2, types.float64)
_DT_SIG = (_F3, _F1, _F2, _F2, _F1, _F1, _F1) + (types.float64,) * 7


def _compiled(*signature, **options):
    """``njit`` with numba's on-disk cache, or without it where numba finds no writable cache
    directory (neither next to this file nor a user-wide one): compiled each run then."""

    def decorate(fn):
        try:
            return njit(*signature, cache=True, **options)(fn)
        except RuntimeError as e:  # "cannot cache function ...: no locator available ..."
            if "no locator" not in str(e):
                raise
            return njit(*signature, **options)(fn)

    return decorate


@_compiled()
def _stable_argsort(keys):
    """np.argsort(keys, kind="stable") as a bottom-up merge sort (numba's compiles slowly)."""
    n = keys.shape[0]
    a = np.empty(n, np.int64)
    b = np.empty(n, np.int64)
    for k in range(n):
        a[k] = k
    width = 1
    while width < n:
        lo = 0
        while lo < n:
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i = lo
            j = mid
            k = lo
            while i < mid and j < hi:
                if keys[a[j]] < keys[a[i]]:
                    b[k] = a[j]
                    j += 1
                else:
                    b[k] = a[i]
                    i += 1
                k += 1
            while i < mid:
                b[k] = a[i]
                i += 1
                k += 1
            while j < hi:
                b[k] = a[j]
                j += 1
                k += 1
            lo = hi
        a, b = b, a
        width *= 2
    return a


#: Above this many distinct keys, _groups sorts the keys instead of counting them.
_MAX_KEYS = 64


@_compiled(inline="always")
def _lower_bound(sorted_keys, n, key):
    """The first index i < n with sorted_keys[i] >= key (n if none): a binary search."""
    lo = 0
    hi = n
    while lo < hi:
        mid = (lo + hi) // 2
        if sorted_keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo


@_compiled()
def _groups(keys):
    """Stable grouping of equal keys: (order, starts, unique keys).

    ``order`` sorts ``keys`` stably (ascending key, then ascending index); the members of
    group g are ``order[starts[g]:starts[g + 1]]``, all with key ``unique[g]``. A few distinct
    keys (links, obstacles) are counted: O(n log u) with a shortcut for runs of equal keys;
    more than ``_MAX_KEYS`` take a stable sort, O(n log n).
    """
    n = keys.shape[0]
    order = np.empty(n, np.int64)
    unique = np.empty(min(n, _MAX_KEYS), np.int64)
    n_u = 0
    for k in range(n):  # the distinct keys, sorted
        key = keys[k]
        if k > 0 and key == keys[k - 1]:
            continue
        lo = _lower_bound(unique, n_u, key)
        if lo < n_u and unique[lo] == key:
            continue
        if n_u == _MAX_KEYS:
            n_u = -1
            break
        for q in range(n_u, lo, -1):
            unique[q] = unique[q - 1]
        unique[lo] = key
        n_u += 1
    if n_u < 0:  # many distinct keys
        order = _stable_argsort(keys)
        starts = np.empty(n + 1, np.int64)
        many = np.empty(n, np.int64)
        g = -1
        for k in range(n):
            key = keys[order[k]]
            if g < 0 or key != many[g]:
                g += 1
                many[g] = key
                starts[g] = k
        starts[g + 1] = n
        return order, starts[:g + 2], many[:g + 1]
    # Runs of equal consecutive keys: the group of each run, the group sizes, then a stable
    # counting sort run by run (no per-key read-modify-write of a counter).
    run_group = np.empty(n, np.int64)
    run_start = np.empty(n + 1, np.int64)
    n_runs = 0
    for k in range(n):
        key = keys[k]
        if k == 0 or key != keys[k - 1]:
            run_group[n_runs] = _lower_bound(unique, n_u, key)
            run_start[n_runs] = k
            n_runs += 1
    run_start[n_runs] = n
    starts = np.zeros(n_u + 1, np.int64)
    for r in range(n_runs):
        starts[run_group[r] + 1] += run_start[r + 1] - run_start[r]
    for q in range(n_u):
        starts[q + 1] += starts[q]
    fill = starts[:n_u].copy()
    for r in range(n_runs):
        g = run_group[r]
        k0 = run_start[r]
        pos = fill[g] - k0
        for k in range(k0, run_start[r + 1]):
            order[pos + k] = k
        fill[g] = pos + run_start[r + 1]
    return order, starts, unique[:n_u]


@_compiled(error_model="numpy")
def _min_skip_nan(buf, n):
    """min(buf[:n]) ignoring NaN (+inf if there is none), in four independent lanes."""
    m0 = np.inf
    m1 = np.inf
    m2 = np.inf
    m3 = np.inf
    t = 0
    while t + 4 <= n:
        d0 = buf[t]
        d1 = buf[t + 1]
        d2 = buf[t + 2]
        d3 = buf[t + 3]
        m0 = d0 if d0 < m0 else m0
        m1 = d1 if d1 < m1 else m1
        m2 = d2 if d2 < m2 else m2
        m3 = d3 if d3 < m3 else m3
        t += 4
    while t < n:
        d0 = buf[t]
        m0 = d0 if d0 < m0 else m0
        t += 1
    m0 = m1 if m1 < m0 else m0
    m2 = m3 if m3 < m2 else m2
    return m2 if m2 < m0 else m0


@_compiled(_CP_SIG, nogil=True, error_model="numpy")
def critical_points(p_WR, r_R, link_of_sphere, p_WC, r_H, v_WC, obstacle_ids,
                    coincident, ux0, uy0, uz0):
    """The critical point of every (link, obstacle id) pair; see ``spheres.find_critical_points``.

    Args:
        p_WR (N_r, 3), r_R (N_r,), link_of_sphere (N_r,): robot spheres.
        p_WC (N_h, 3), r_H (N_h,), v_WC (N_h, 3), obstacle_ids (N_h,): obstacle spheres.
        coincident: centres closer than this take the fallback direction (ux0, uy0, uz0).

    Returns:
        (ints, floats): M = (number of links) x (number of obstacle ids) rows sorted by
        (link, obstacle id); ``ints`` (4, M) holds link, obstacle id, robot sphere, obstacle
        sphere; ``floats`` (13 M,) holds distance (M), u, p_robot, p_obstacle, v_obstacle
        (M x 3 each, row-major). Two buffers: returning nine arrays costs ~3 us more.
        Within a group the smallest d wins, ties the smallest flat index i_r * N_h + i_h
        (the order of a stable sort of d); NaN sorts last.
    """
    # |c_h - c_r|^2 is summed as (dx^2 + dz^2) + dy^2 throughout: the order of NumPy's
    # einsum over a length-3 axis, which keeps d bit-identical to the reference.
    n_r = p_WR.shape[0]
    n_h = p_WC.shape[0]
    if n_h == 0:  # no obstacle: no group, whatever the robot (and vice versa below)
        n_r = 0
    if n_r == 0:
        n_h = 0
    l_order, l_start, links = _groups(link_of_sphere[:n_r])
    o_order, o_start, ids = _groups(obstacle_ids[:n_h])
    n_l = links.shape[0]
    n_o = ids.shape[0]
    m = n_l * n_o
    ints = np.empty((4, m), np.int64)
    floats = np.empty(13 * m)

    # The spheres of one obstacle id (ascending index), as a structure of arrays starting
    # at 0: the distance loop below is then unit-stride and vectorises (sqrt included).
    widest = 0
    for b in range(n_o):
        widest = max(widest, o_start[b + 1] - o_start[b])
    ox = np.empty(widest)
    oy = np.empty(widest)
    oz = np.empty(widest)
    orad = np.empty(widest)
    dbuf = np.empty(widest)

    for b in range(n_o):
        t0 = o_start[b]
        nt = o_start[b + 1] - t0
        for t in range(nt):
            j = o_order[t0 + t]
            ox[t] = p_WC[j, 0]
            oy[t] = p_WC[j, 1]
            oz[t] = p_WC[j, 2]
            orad[t] = r_H[j]
        for a in range(n_l):
            # Robot spheres ascending, obstacle spheres ascending: ascending flat index, so
            # a strict "<" keeps the first of equal minima. Starting from +inf, a NaN never
            # wins; a group with no d below +inf is searched again with NaN ordered last.
            best_d = np.inf
            best_i = -1
            best_t = -1
            for s in range(l_start[a], l_start[a + 1]):
                i = l_order[s]
                xi = p_WR[i, 0]
                yi = p_WR[i, 1]
                zi = p_WR[i, 2]
                ri = r_R[i]
                for t in range(nt):
                    dx = ox[t] - xi
                    dy = oy[t] - yi
                    dz = oz[t] - zi
                    dbuf[t] = math.sqrt(dx * dx + dz * dz + dy * dy) - ri - orad[t]
                d = _min_skip_nan(dbuf, nt)
                if d < best_d:
                    best_d = d
                    best_i = i
                    best_t = 0
                    while not dbuf[best_t] == d:  # the first of equal minima (-0.0 == 0.0)
                        best_t += 1
            if best_i < 0:  # every d is +inf or NaN: the first +inf, else the first NaN
                for s in range(l_start[a], l_start[a + 1]):
                    i = l_order[s]
                    for t in range(nt):
                        dx = ox[t] - p_WR[i, 0]
                        dy = oy[t] - p_WR[i, 1]
                        dz = oz[t] - p_WR[i, 2]
                        d = math.sqrt(dx * dx + dz * dz + dy * dy) - r_R[i] - orad[t]
                        if best_i < 0 or (d == d and best_d != best_d):
                            best_d = d
                            best_i = i
                            best_t = t
            best_j = o_order[t0 + best_t]

            i = best_i
            j = best_j
            g = a * n_o + b
            dx = p_WC[j, 0] - p_WR[i, 0]
            dy = p_WC[j, 1] - p_WR[i, 1]
            dz = p_WC[j, 2] - p_WR[i, 2]
            c = math.sqrt(dx * dx + dz * dz + dy * dy)
            if c > coincident:
                ux = dx / c
                uy = dy / c
                uz = dz / c
            else:
                ux = ux0
                uy = uy0
                uz = uz0
            ri = r_R[i]
            rj = r_H[j]
            ints[0, g] = link_of_sphere[i]
            ints[1, g] = obstacle_ids[j]
            ints[2, g] = i
            ints[3, g] = j
            floats[g] = c - ri - rj
            k = m + 3 * g
            floats[k] = ux
            floats[k + 1] = uy
            floats[k + 2] = uz
            k += 3 * m
            floats[k] = p_WR[i, 0] + ri * ux
            floats[k + 1] = p_WR[i, 1] + ri * uy
            floats[k + 2] = p_WR[i, 2] + ri * uz
            k += 3 * m
            floats[k] = p_WC[j, 0] - rj * ux
            floats[k + 1] = p_WC[j, 1] - rj * uy
            floats[k + 2] = p_WC[j, 2] - rj * uz
            k += 3 * m
            floats[k] = v_WC[j, 0]
            floats[k + 1] = v_WC[j, 1]
            floats[k + 2] = v_WC[j, 2]
    return ints, floats


@_compiled(_EM_SIG, nogil=True, error_model="numpy")
def effective_masses(J, M, u, cap):
    """1 / max(u^T J M^-1 J^T u, 1/cap) for every point; see ``inertia.effective_masses``.

    Args:
        J (K, 3, n), M (n, n), u (K, 3), cap > 0.

    Returns:
        (masses (K,), ok): ok is False (and masses undefined) when M is not exactly
        symmetric, not numerically positive definite, or a denominator is not finite; the
        caller then uses a general solve.
    """
    n = M.shape[0]
    n_k = J.shape[0]
    out = np.empty(n_k)
    for i in range(n):
        for j in range(i):
            if M[i, j] != M[j, i]:
                return out, False
    # Cholesky M = L L^T (lower triangle of L)
    L = np.zeros((n, n))
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return out, False
        ljj = math.sqrt(s)
        L[j, j] = ljj
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / ljj
    floor = 1.0 / cap
    w = np.empty(n)
    for p in range(n_k):
        u0 = u[p, 0]
        u1 = u[p, 1]
        u2 = u[p, 2]
        for c in range(n):  # w = J^T u
            w[c] = J[p, 0, c] * u0 + J[p, 1, c] * u1 + J[p, 2, c] * u2
        denom = 0.0  # w^T M^-1 w = |z|^2 with L z = w
        for i in range(n):
            s = w[i]
            for k in range(i):
                s -= L[i, k] * w[k]
            z = s / L[i, i]
            w[i] = z
            denom += z * z
        if not math.isfinite(denom):
            return out, False  # NaN or inf inputs: the caller's general solve decides
        out[p] = 1.0 / max(denom, floor)
    return out, True


@_compiled(_DT_SIG, nogil=True, error_model="numpy")
def danger_terms(J, v, v_obstacle, u, distance, m_u, weight, d_floor, d_max, k_d, v_min, k_v,
                 v_clip, i_max):
    """Eqs (1)-(6) at K critical points (DangerEvaluation's per-point arithmetic).

    Args:
        J (K, 3, n): translational Jacobians at the points; v (n,): joint velocities;
        v_obstacle (K, 3), u (K, 3): obstacle velocities and unit vectors robot -> obstacle;
        distance (K,), m_u (K,): d and the effective mass; weight (K,): the region weight;
        the DangerParams' d_floor, d_max, k_d, v_min, k_v, the velocity clip and i_max.

    Returns:
        out (K, 5 + n): columns approach velocity v = (J v - v_h) . u, f_D (eq 1), f_V (eq 3),
        f_I (eq 5), DI = f_D f_V f_I w (eq 6), then dd/dq = -u^T J. A non-finite v (overflow)
        is returned as it is, for the caller to refuse.
    """
    n_k, _, n = J.shape
    out = np.empty((n_k, 5 + n))
    for k in range(n_k):
        vx = 0.0
        vy = 0.0
        vz = 0.0
        for j in range(n):
            vx += J[k, 0, j] * v[j]
            vy += J[k, 1, j] * v[j]
            vz += J[k, 2, j] * v[j]
            out[k, 5 + j] = -(u[k, 0] * J[k, 0, j] + u[k, 1] * J[k, 1, j]
                              + u[k, 2] * J[k, 2, j])
        vel = ((vx - v_obstacle[k, 0]) * u[k, 0] + (vy - v_obstacle[k, 1]) * u[k, 1]
               + (vz - v_obstacle[k, 2]) * u[k, 2])
        d = distance[k]
        f_d = 0.0
        if d <= d_max:
            inv = 1.0 / (d if d > d_floor else d_floor) - 1.0 / d_max
            f_d = k_d * inv * inv
        f_v = 0.0
        if vel >= v_min:
            w = (vel if vel < v_clip else v_clip) - v_min
            f_v = k_v * w * w
        f_i = m_u[k] / i_max
        out[k, 0] = vel
        out[k, 1] = f_d
        out[k, 2] = f_v
        out[k, 3] = f_i
        out[k, 4] = f_d * f_v * f_i * weight[k]
    return out


@_compiled((_F1, _I1, _I1, types.float64, types.Array(types.float64, 1, "C")), nogil=True,
           error_model="numpy")
def danger_summary(di, obstacle, region, min_distance, out):
    """One tick's danger summary written into ``out`` (2 + 2K): [max DI, min distance (capped
    at 1e3 m), DI per obstacle id 0..K-1 (the worst critical point on it; 0 unseen), the
    body region of that point (-1 while its DI is 0)]. Rows with an obstacle id outside
    0..K-1 count in the max only."""
    k = (out.shape[0] - 2) // 2
    out[0] = 0.0
    out[1] = min(min_distance, 1e3)
    for i in range(k):
        out[2 + i] = 0.0
        out[2 + k + i] = -1.0
    for m in range(di.shape[0]):
        d = di[m]
        if d > out[0]:
            out[0] = d
        o = obstacle[m]
        if 0 <= o < k and d > out[2 + o]:
            out[2 + o] = d
            out[2 + k + o] = region[m]


@_compiled(types.boolean(_F2, _F1, _F2), nogil=True)
def spheres_valid(p_WC, radii, v_WC):
    """Every centre and velocity finite, every radius finite and >= 0 (SphereSet's checks of
    its arrays, in one pass)."""
    for i in range(p_WC.shape[0]):
        r = radii[i]
        if not (r >= 0.0 and r < np.inf):
            return False
        for k in range(3):
            if not (abs(p_WC[i, k]) < np.inf and abs(v_WC[i, k]) < np.inf):
                return False
    return True


def warm_up() -> None:
    """Compile (or load from the cache) and run every kernel once on tiny inputs.

    Call it before the first control tick; ``MakeSafetyController`` does. Importing this module
    already compiles or loads the kernels; the calls here also run each of them once.
    """
    p = np.zeros((2, 3))
    p[1, 0] = 1.0
    r = np.full(2, 0.1)
    ids = np.array([0, 1], np.int64)
    critical_points(p, r, ids, p, r, p, ids, 1e-9, 0.0, 0.0, 1.0)
    J = np.zeros((1, 3, 2))
    J[0, 0, 0] = 1.0
    effective_masses(J, np.eye(2), np.array([[1.0, 0.0, 0.0]]), 100.0)
    one = np.ones(1)
    danger_terms(J, np.ones(2), np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]), 0.5 * one,
                 one, one, 1e-3, 0.8, 1.0, -0.2, 1.0, 1e6, 1.0)
    danger_summary(one, ids[:1], ids[:1], 0.5, np.zeros(4))
    spheres_valid(p, r, p)
    from drake_safety.core import clearance_kernels  # compiled on import, run once here

    clearance_kernels.warm_up()
