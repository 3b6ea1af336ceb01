"""The whole danger evaluation at one robot state as one compiled call.

``DangerEvaluation.evaluate`` (danger_evaluation.py) at a state x = [q; v] runs, in order:

1. forward kinematics of the arm (``chain.link_poses``) and the world centres of its spheres
   (``chain.points_in_world``);
2. the critical point of every (link, obstacle) pair (``kernels.critical_points``, paper
   section II.C);
3. the translational Jacobians at the critical spheres' centres (``chain.point_jacobians``);
4. the effective masses I_CP of eq (5) (``kernels.effective_masses``, M from Drake);
5. eqs (1)-(6) and dd/dq at every critical point (``kernels.danger_terms``), with the body
   region's weight;
6. the tick's danger summary (``kernels.danger_summary``), when asked for.

Called one by one from Python these cost ~10 Python round trips and a dozen small array
wrappers per evaluation, twice per 1 kHz tick: more than the arithmetic. ``evaluate_state``
calls the same kernels in the same order from compiled code, so its numbers are bit-identical
to the step-by-step path (tests/test_evaluation_kernel.py checks both against each other and
against Drake). The mass matrix stays Drake's (``CalcMassMatrix``, C++): what Drake has in C++
stays there.
"""

from __future__ import annotations

import numpy as np
from numba import types

from drake_safety.core import chain, kernels
from drake_safety.core.chain import _B2, _F1, _F2, _F3, _I1, _W2, _W3
from drake_safety.core.kernels import _compiled

#: ``evaluate_state`` status codes.
OK, MASS_MATRIX_REFUSED, VELOCITY_OVERFLOW, NONFINITE_STATE = 0, 1, 2, 3

_W1 = types.Array(types.float64, 1, "C")
_F = types.float64

_SIG = (
    # state
    _F1, _F1,
    # the chain (ChainModel) and its work buffers X_WB, axis_W, origin_W
    _I1, _I1, _F2, _F3, _F3, _I1, _B2, _W3, _W2, _W2,
    # robot spheres: chain link of each sphere, p_BS, radii, body (report link) of each
    # sphere, the chain link of each body, and the p_WS buffer
    _I1, _F2, _F1, _I1, _I1, _W2,
    # obstacle spheres: p_WC, radii, v_WC, ids, region codes, the region weight table
    _F2, _F1, _F2, _I1, _I1, _F1,
    # M, cap, the eq (1)-(5) constants, the coincidence tolerance and fallback direction
    _F2, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F,
    # the summary buffer (length 2 + 2K; length 0 = none)
    _W1,
)


@_compiled(_SIG, nogil=True, error_model="numpy")
def evaluate_state(q, v, parent, joint_type, axis, X_PF, X_MB, q_index, ancestor, X_WB, axis_W,
                   origin_W, sphere_link, p_BS, r_R, sphere_body, link_of_body, p_WS, p_WC, r_H,
                   v_WC, obstacle_ids, regions, region_weight, M, cap, d_floor, d_max, k_d, v_min,
                   k_v, v_clip, i_max, coincident, ux0, uy0, uz0, summary):
    """Steps 1-6 of the module docstring at (q, v) against one obstacle SphereSet.

    Returns:
        (status, ints, floats, terms, m_u, region): ``ints`` (4, M) and ``floats`` (13 M) as
        ``kernels.critical_points`` returns them (rows sorted by (body, obstacle id)),
        ``terms`` (M, 5 + n) as ``kernels.danger_terms`` returns them, ``m_u`` (M,) the
        effective masses and ``region`` (M,) the obstacle sphere's region code per row.
        status OK; MASS_MATRIX_REFUSED when the Cholesky kernel refuses M (not exactly
        symmetric or not positive definite: the caller solves in NumPy and calls the
        step-by-step path); VELOCITY_OVERFLOW when an approach velocity (or any other term:
        the factors, DI, dd/dq) is not finite.
        NONFINITE_STATE (and nothing computed) when q or v holds NaN or inf.
        ``summary`` is written only with status OK.
    """
    for i in range(q.shape[0]):
        if not np.isfinite(q[i]):
            return NONFINITE_STATE, np.empty((4, 0), np.int64), np.empty(0), \
                np.empty((0, 5 + v.shape[0])), np.empty(0), np.empty(0, np.int64)
    for i in range(v.shape[0]):
        if not np.isfinite(v[i]):
            return NONFINITE_STATE, np.empty((4, 0), np.int64), np.empty(0), \
                np.empty((0, 5 + v.shape[0])), np.empty(0), np.empty(0, np.int64)
    chain.link_poses(q, parent, joint_type, axis, X_PF, X_MB, q_index, X_WB, axis_W, origin_W)
    chain.points_in_world(X_WB, sphere_link, p_BS, p_WS)
    ints, floats = kernels.critical_points(p_WS, r_R, sphere_body, p_WC, r_H, v_WC,
                                           obstacle_ids, coincident, ux0, uy0, uz0)
    m = ints.shape[1]
    n = v.shape[0]
    region = np.empty(m, np.int64)
    weight = np.empty(m)
    n_w = region_weight.shape[0]
    for k in range(m):
        code = regions[ints[3, k]]
        region[k] = code
        weight[k] = region_weight[code if code >= 0 else n_w + code]
    # centres of the critical robot spheres, then their Jacobians
    p_C = np.empty((m, 3))
    cp_link = np.empty(m, np.int64)
    for k in range(m):
        i = ints[2, k]
        p_C[k, 0] = p_WS[i, 0]
        p_C[k, 1] = p_WS[i, 1]
        p_C[k, 2] = p_WS[i, 2]
        cp_link[k] = link_of_body[ints[0, k]]
    J = np.empty((m, 3, n))
    chain.point_jacobians(p_C, cp_link, ancestor, joint_type, q_index, axis_W, origin_W, J)
    u = np.empty((m, 3))
    v_h = np.empty((m, 3))
    distance = floats[:m].copy()
    for k in range(m):
        for c in range(3):
            u[k, c] = floats[m + 3 * k + c]
            v_h[k, c] = floats[10 * m + 3 * k + c]
    m_u, ok = kernels.effective_masses(J, M, u, cap)
    if not ok:
        return MASS_MATRIX_REFUSED, ints, floats, np.empty((0, 5 + n)), m_u, region
    terms = kernels.danger_terms(J, v, v_h, u, distance, m_u, weight, d_floor, d_max, k_d,
                                 v_min, k_v, v_clip, i_max)
    for k in range(m):  # every term (v, the factors, DI, dd/dq): a NaN DI must never pass
        for c in range(terms.shape[1]):
            if not np.isfinite(terms[k, c]):
                return VELOCITY_OVERFLOW, ints, floats, terms, m_u, region
    if summary.shape[0] >= 2:
        d_min = np.inf
        for k in range(m):
            d_min = min(d_min, distance[k])
        di = terms[:, 4].copy()
        kernels.danger_summary(di, ints[1].copy(), region, d_min, summary)
    return OK, ints, floats, terms, m_u, region
