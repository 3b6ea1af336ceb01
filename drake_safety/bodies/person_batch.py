"""A person's spheres at many times at once (post-run analysis): ``spheres_at`` vectorised
over the time axis in chunks; see ``drake_safety.bodies.person``.
"""

from __future__ import annotations

import numpy as np

from drake_safety.bodies.skeleton import _MOVING_POINTS


class _PersonTimeBatch:
    """``PersonModel``'s time-batch queries (a mixin: uses the skeleton's tables and the
    compiled trajectory)."""

    #: Times per chunk of the time-batch queries (bounds their work arrays to a few MB).
    TIME_CHUNK = 2048

    def spheres_at_times(self, times) -> tuple[np.ndarray, np.ndarray]:
        """(p_WS (T, N, 3) [m], v_WS (T, N, 3) [m/s]) at every time of ``times`` (T,) [s]:
        ``spheres_at`` vectorised over the times (the same values to rounding)."""
        t = np.asarray(times, dtype=float).reshape(-1)
        p = np.empty((t.size, self.num_spheres, 3))
        v = np.empty_like(p)
        self.spheres_into(t, p, v)
        return p, v

    def root_positions_at_times(self, times) -> np.ndarray:
        """(T, 3) the pelvis centre at every time of ``times`` (T,) [s]."""
        t = np.asarray(times, dtype=float).reshape(-1)
        out = np.empty((t.size, 3))
        out[:, :2] = self._traj.at_times(t, slice(0, 2))[0]
        out[:, 2] = self._z_root
        return out

    def spheres_into(self, times, p_out, v_out=None) -> None:
        """Writes the sphere centres (and, unless ``v_out`` is None, velocities) at the
        times (T,) into ``p_out`` / ``v_out`` ((T, N, 3) arrays or views).

        Per time, the world quantities are linear in a few features: with R = Rz(ψ), the
        moving points' R p_P (a) and R v_P + ψ̇ z × R p_P (b), and the fixed share C of every
        sphere (``_build_evaluation_tables``),

            p_WS = R C + Σ_i M_si a_i + p_WP,   v_WS = ψ̇ z × R C + Σ_i M_si b_i + v_WP,

        so each chunk of times is one matrix product per quantity, (T, 37) @ (37, 3N) and
        (T, 36) @ (36, 3N), whose columns are already in (sphere, component) order.
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        B_p, B_v = self._time_batch_tables()
        n, k = self.num_spheres, len(_MOVING_POINTS)
        for lo in range(0, t.size, self.TIME_CHUNK):
            tc = t[lo:lo + self.TIME_CHUNK]
            hi = lo + tc.size
            q, qd = self._traj.at_times(tc)
            qT, qdT = q.T, qd.T
            vals = []
            for fn, _ in self._blocks:
                vals += fn(qT, qdT, False, np.cos, np.sin)[0]
            # X[j][:, i]: component j (p: 0-2, v: 3-5) of moving point i over the times.
            X = np.empty((6 if v_out is not None else 3, tc.size, k))
            for j in range(X.shape[0]):
                for i in range(k):
                    X[j, :, i] = vals[7 * i + j]
            c, s = np.cos(q[:, 2:3]), np.sin(q[:, 2:3])
            ax, ay = c * X[0] - s * X[1], s * X[0] + c * X[1]
            F = np.empty((tc.size, B_p.shape[0]))
            F[:, 0:1], F[:, 1:2], F[:, 2], F[:, 3:13] = c, s, q[:, 0], ax
            F[:, 13:14], F[:, 14:15], F[:, 15], F[:, 16:26] = c, s, q[:, 1], ay
            F[:, 26], F[:, 27:37] = 1.0, X[2]
            p_out[lo:hi] = (F @ B_p).reshape(tc.size, n, 3)
            if v_out is None:
                continue
            psid = qd[:, 2:3]
            F = np.empty((tc.size, B_v.shape[0]))
            F[:, 0:1], F[:, 1:2], F[:, 2] = psid * c, psid * s, qd[:, 0]
            F[:, 3:13] = c * X[3] - s * X[4] - psid * ay
            F[:, 13:14], F[:, 14:15], F[:, 15] = F[:, 0:1], F[:, 1:2], qd[:, 1]
            F[:, 16:26] = s * X[3] + c * X[4] + psid * ax
            F[:, 26:36] = X[5]
            v_out[lo:hi] = (F @ B_v).reshape(tc.size, n, 3)

    def _time_batch_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """The constant right-hand sides B_p (37, 3N), B_v (36, 3N) of ``spheres_into``
        (column 3 s + j: component j of sphere s); built on first use."""
        if self._batch_tables is None:
            n = self.num_spheres
            m_moving = self._M[:, self._num_fixed:].T  # (10, N)
            cx, cy, cz = self._A[:, 0], self._A[:, 1], self._A[:, 2]
            B_p = np.zeros((37, n, 3))
            # p_x: [c, s, x, a_x]; p_y: [c, s, y, a_y]; p_z: [1, a_z].
            B_p[0, :, 0], B_p[1, :, 0], B_p[2, :, 0], B_p[3:13, :, 0] = cx, -cy, 1.0, m_moving
            B_p[13, :, 1], B_p[14, :, 1], B_p[15, :, 1], B_p[16:26, :, 1] = cy, cx, 1.0, m_moving
            B_p[26, :, 2], B_p[27:37, :, 2] = cz, m_moving
            B_v = np.zeros((36, n, 3))
            # v_x: [ψ̇ c, ψ̇ s, ẋ, b_x]; v_y: [ψ̇ c, ψ̇ s, ẏ, b_y]; v_z: [b_z].
            B_v[0, :, 0], B_v[1, :, 0], B_v[2, :, 0], B_v[3:13, :, 0] = -cy, -cx, 1.0, m_moving
            B_v[13, :, 1], B_v[14, :, 1], B_v[15, :, 1], B_v[16:26, :, 1] = cx, -cy, 1.0, \
                m_moving
            B_v[26:36, :, 2] = m_moving
            self._batch_tables = (B_p.reshape(37, -1), B_v.reshape(36, -1))
        return self._batch_tables
