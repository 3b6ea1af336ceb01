"""Compiled (numba) kernel of the tracker's per-sphere velocities (perception/tracker.py).

``sphere_velocities`` pairs the spheres of a track's new detection with its previous spheres
by mutual nearest neighbour within body regions and differences the pairs. It runs at the
truth perception's rate (1 kHz, ~40 spheres per person), where the NumPy version (an (M x M')
distance matrix, two argmins, fancy indexing) costs ~10x more on small arrays. The arithmetic
of a pair is the NumPy expression's, element by element: v_raw = (c - c') / h, then
v = v' + alpha (v_raw - v') with alpha = h / (tau + h) when tau > 0 (IEEE operations in the
same order, no fast-math, so the results are bit-identical to NumPy's).

Compiled (or loaded from numba's on-disk cache) when this module is imported; the tracker
imports it when a per-sphere tracker is made, never inside a tick. Caching as in
core/kernels.py.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types

_F1 = types.Array(types.float64, 1, "C", readonly=True)
_F2 = types.Array(types.float64, 2, "C", readonly=True)
_I1 = types.Array(types.int64, 1, "C", readonly=True)
_F2W = types.Array(types.float64, 2, "C")
_SIG = types.int64(_F2, _I1, _F2, _I1, _F2, _F1, types.float64, types.float64, _F2W)


def _compiled(signature):
    def decorate(fn):
        try:
            return njit(signature, cache=True, nogil=True)(fn)
        except RuntimeError as e:  # "cannot cache function ...: no locator available ..."
            if "no locator" not in str(e):
                raise
            return njit(signature, nogil=True)(fn)

    return decorate


@_compiled(_SIG)
def sphere_velocities(cur, cur_regions, prev, prev_regions, v_prev, v_track_prev, h, tau, out):
    """Per-sphere velocities of a track (tracker.py's module docstring).

    Args:
        cur, cur_regions: (M, 3) the new centres, (M,) their region codes.
        prev, prev_regions, v_prev: (M', 3) the previous centres, their regions, (M', 3)
            their velocities.
        v_track_prev: (3,) the previous track velocity (for unmatched spheres when none
            matched).
        h: the time since the previous spheres [s], > 0.
        tau: the low-pass time constant [s] (0: none).
        out: (M + 1, 3) output: rows 0..M-1 the velocity of each new sphere, row M the
            track velocity (mean over the matched spheres; the previous one if none matched).

    Returns:
        The number of matched spheres. Ties of distance go to the lower index.
    """
    m, n = cur.shape[0], prev.shape[0]
    v_out = out[:m]
    fwd = np.full(m, -1, np.int64)
    fwd_d = np.full(m, np.inf)
    bwd = np.full(n, -1, np.int64)
    bwd_d = np.full(n, np.inf)
    for i in range(m):
        ci0, ci1, ci2 = cur[i, 0], cur[i, 1], cur[i, 2]
        gi = cur_regions[i]
        for j in range(n):
            if prev_regions[j] != gi:
                continue
            d0 = ci0 - prev[j, 0]
            d1 = ci1 - prev[j, 1]
            d2 = ci2 - prev[j, 2]
            d = d0 * d0 + d1 * d1 + d2 * d2
            if d < fwd_d[i]:
                fwd_d[i] = d
                fwd[i] = j
            if d < bwd_d[j]:
                bwd_d[j] = d
                bwd[j] = i
    alpha = h / (tau + h) if tau > 0.0 else 1.0
    matched = 0
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for i in range(m):
        j = fwd[i]
        if j < 0 or bwd[j] != i:
            continue
        matched += 1
        for k in range(3):
            raw = (cur[i, k] - prev[j, k]) / h
            if tau > 0.0:
                vp = v_prev[j, k]
                raw = vp + alpha * (raw - vp)
            v_out[i, k] = raw
        s0 += v_out[i, 0]
        s1 += v_out[i, 1]
        s2 += v_out[i, 2]
    if matched:
        out[m, 0] = s0 / matched
        out[m, 1] = s1 / matched
        out[m, 2] = s2 / matched
    else:
        for k in range(3):
            out[m, k] = v_track_prev[k]
    if matched < m:
        for i in range(m):
            j = fwd[i]
            if j < 0 or bwd[j] != i:
                for k in range(3):
                    v_out[i, k] = out[m, k]
    return matched
