"""Tracks of people across frames: data association and velocities (issue #9).

Perception delivers, per frame, a list of ``Detection``s: the spheres of one person (or
object) each. ``PersonTracker`` associates them with the tracks of earlier frames and
estimates velocities, so that no velocity depends on the order or the number of spheres or
detections in a frame (differencing sphere i of this frame with sphere i of the last one,
as the first ``SpherePerception`` did, gives 1000 m/s at 1 kHz for re-ordered ids in a
static scene).

Association (each update, deterministic and independent of the input order):

1. A detection with a ``hint_id`` (>= 0: the truth perception's obstacle id) goes to the
   live track created with the same hint, whatever the distance (the hint is authoritative).
2. The rest: gated nearest neighbour on centroids (c = mean of a detection's sphere centres;
   of its seen ones, ``Detection.num_seen``, when the rest only cover what was not seen).
   A pair (track, detection) is eligible when the detection's centroid lies within
   ``gate_m`` of the track's predicted centroid p + v (t - t_seen) and their hints do not
   contradict (both >= 0 and different); eligible pairs are taken greedily, smallest
   distance first (ties by track id, then by the detection's centroid x, y, z).
3. A detection left over starts a new track. Its id: the ``hint_id`` with
   ``per_sphere_velocity=True`` (truth perception: obstacle ids stay the scenario's ids) when
   the hint is given and no live track has that id; otherwise the next id of a counter that
   starts at 0 and only grows (it jumps past every hint id used). New tracks of one frame
   draw their ids in the order of their centroids (x, y, z), not of the input.

Velocities:

* ``per_sphere_velocity=False`` (camera): a constant-velocity Kalman filter per track on
  the centroid, per axis (the axes are independent and share one 2x2 covariance):
  state x = [p, v], x_k = F x_(k-1) + w with F = [[1, h], [0, 1]] and white acceleration of
  spectral density q = ``process_noise``, Q = q [[h^3/3, h^2/2], [h^2/2, h]]; measurement
  z = p + n, n ~ N(0, ``measurement_noise_m``^2). A new track starts at x = [c, 0] with
  P = diag(sigma_z^2, s^2), s = ``unseen_growth_m_s`` (the prior on a person's speed). Every
  sphere of the track gets the track's velocity. For a centroid moving at constant speed,
  sampled at 30 Hz with 1 cm noise (q = 4, sigma_z = 1 cm) the velocity error after 1 s is
  zero-mean with std 0.195 m/s per axis (the steady state: Riccati iteration and
  Monte-Carlo in tests/test_tracker.py); q trades this noise for the lag on a person who
  accelerates.
* ``per_sphere_velocity=True`` (truth perception: the same spheres every frame, only
  noisier): each sphere is paired with the previous sphere of its track of the same region
  by mutual nearest neighbour (i's nearest previous sphere is j and j's nearest current
  sphere is i, on the (M x M') distance matrix of the track); its velocity is the
  difference over the interval h = t - t_seen, v_raw = (c_i - c'_j) / h, low-passed when
  ``velocity_filter_s`` = tau > 0: v = v'_j + alpha (v_raw - v'_j), alpha = h / (tau + h).
  With the spheres in the same order every frame (and moving less than half their spacing
  per frame) this is exactly the differencing of the first ``SpherePerception``, bit for
  bit. An unmatched sphere gets the track velocity (the mean of the matched spheres'
  velocities; the previous track velocity if none matched; 0 on a track's first frame).
  Exact distance ties (two coincident spheres of one region) are broken by index.

Unseen tracks (no detection this frame, or ``predict_only``) keep their last spheres and
velocities; their radii grow by ``unseen_growth_m_s`` * (t - t_seen) (a person out of view
is not "no person": ISO 13855's 1.6-2.0 m/s bound the motion). A track unseen for more than
``track_timeout_s`` is dropped and reported once, in ``TrackerOutput.lost`` and
``lost_spheres``, by the update that drops it.

State: ``PersonTracker`` is a thin wrapper over a pure function, ``step(state, stamp,
detections)``, of an immutable ``TrackerState``: a Drake system keeps the ``TrackerState``
in its context and calls ``step`` (or ``advance``, the same without building the output
``SphereSet``s, for a 1 kHz caller that reads the velocities from the returned ``Track``s);
a script calls ``update`` and ``predict_only``.

Cost: the per-sphere pairing is a compiled kernel (tracker_kernels.py; the (M x M')
distance matrix with the argmin both ways, in one pass), compiled or loaded when a
per-sphere tracker is made. ``SpherePerception`` on crs_two_people (76 spheres, 2 people)
pays ~20 us more per 1 kHz sample than the old differencing.

Bad input (NaN or inf, negative radii, wrong shapes, a stamp not after the last one,
duplicate hints in a frame) raises ValueError: no NaN leaves the tracker.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import numpy as np

from drake_safety.core.spheres import SphereSet
from drake_safety.perception.config import TrackerConfig


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Detection:
    """The spheres of one person (or object) in one frame, in the world frame W.

    Attributes:
        centres: (M, 3) sphere centres p_WC [m], M >= 1.
        radii: (M,) radii [m], >= 0.
        regions: (M,) body-region codes (``bodies/body_regions.py``), -1 when unknown; None
            gives -1 for every sphere.
        hint_id: the obstacle id when the source knows it (truth perception), else -1.
        num_seen: the first num_seen spheres are what the source saw, the rest cover where
            it could not see (the camera pipeline's step 7: beyond the image's edge); the
            centroid the tracker follows is the mean of the seen ones' centres. None: all.

    The arrays are copied read-only (float64, int64).

    Raises:
        ValueError: wrong shapes, no sphere, NaN or inf, negative radii, a hint < -1,
            num_seen not in [1, M].
    """

    centres: np.ndarray
    radii: np.ndarray
    regions: np.ndarray | None = None
    hint_id: int = -1
    num_seen: int | None = None

    def __post_init__(self):
        c = np.array(self.centres, dtype=np.float64, copy=True)
        r = np.array(self.radii, dtype=np.float64, copy=True).reshape(-1)
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] == 0:
            raise ValueError(f"Detection.centres must have shape (M, 3) with M >= 1, "
                             f"got {c.shape}")
        m = c.shape[0]
        if r.shape != (m,):
            raise ValueError(f"Detection.radii has {r.shape[0]} entries; centres has {m}")
        if self.regions is None:
            g = np.full(m, -1, np.int64)
        else:
            g = np.asarray(self.regions)
            if g.size and not np.issubdtype(g.dtype, np.integer):
                raise ValueError("Detection.regions must be integers")
            g = np.array(g, dtype=np.int64, copy=True).reshape(-1)
            if g.shape != (m,):
                raise ValueError(f"Detection.regions has {g.shape[0]} entries; centres has {m}")
        if not (np.isfinite(c).all() and np.isfinite(r).all()):
            raise ValueError("Detection.centres and radii must be finite (NaN or inf given)")
        if (r < 0).any():
            raise ValueError("Detection.radii must be >= 0")
        hint = self.hint_id
        if isinstance(hint, bool) or int(hint) != hint or hint < -1:
            raise ValueError(f"Detection.hint_id must be an integer >= -1, got {hint}")
        seen = self.num_seen
        if seen is not None:
            if isinstance(seen, bool) or int(seen) != seen or not 1 <= seen <= m:
                raise ValueError(f"Detection.num_seen must be an integer in [1, {m}] (or "
                                 f"None), got {seen!r}")
            seen = None if int(seen) == m else int(seen)
        object.__setattr__(self, "centres", np.ascontiguousarray(_read_only(c)))
        object.__setattr__(self, "radii", _read_only(r))
        object.__setattr__(self, "regions", _read_only(g))
        object.__setattr__(self, "hint_id", int(hint))
        object.__setattr__(self, "num_seen", seen)

    @staticmethod
    def trusted(centres, radii, regions, hint_id: int) -> Detection:
        """A Detection from arrays the caller has checked: read-only, C-contiguous, (M, 3)
        float64 finite centres (M >= 1), (M,) float64 finite radii >= 0, (M,) int64 regions,
        hint_id >= -1. No copy, no check: for a 1 kHz source that validated the whole frame
        at once (``SpherePerception``)."""
        d = object.__new__(Detection)
        object.__setattr__(d, "centres", centres)
        object.__setattr__(d, "radii", radii)
        object.__setattr__(d, "regions", regions)
        object.__setattr__(d, "hint_id", hint_id)
        object.__setattr__(d, "num_seen", None)
        return d

    @functools.cached_property
    def centroid(self) -> np.ndarray:
        """(3,) the mean of the seen spheres' centres (``num_seen``; all by default) [m]."""
        return _read_only(self.centres[:self.num_seen].mean(axis=0))

    def __len__(self) -> int:
        return self.radii.shape[0]


@dataclasses.dataclass(frozen=True, eq=False)
class TrackerState:
    """What ``PersonTracker.step`` carries from one frame to the next (immutable).

    Attributes:
        tracks: the live tracks, by id.
        next_id: the next counter id.
        stamp: the stamp of the last update (-inf before the first).
    """

    tracks: tuple[Track, ...] = ()
    next_id: int = 0
    stamp: float = -math.inf

    def __deepcopy__(self, memo):
        return self  # immutable: Drake contexts may share it

    @functools.cached_property
    def by_id(self) -> dict[int, Track]:
        """The live tracks by id."""
        return {t.track_id: t for t in self.tracks}


class Track(NamedTuple):
    """One tracked obstacle (immutable; a named tuple, cheap to make at 1 kHz: compare
    tracks by ``track_id``, not with ==).

    Attributes:
        track_id: the id (``SphereSet.obstacle_ids`` of its spheres).
        hint_id: the hint of the detection that started it (-1: none).
        centres, radii, regions: its spheres as last seen (read-only arrays).
        v_WC: (M, 3) the velocity of each sphere [m/s].
        velocity: (3,) the track velocity [m/s] (camera: the Kalman filter's).
        position: (3,) the Kalman filter's posterior centroid at ``last_seen`` (camera); None
            with per-sphere velocities (then the centroid of the spheres).
        P: (p_pp, p_pv, p_vv) the Kalman filter's per-axis covariance (camera; else unused).
        last_seen: stamp of the last detection [s].
        num_seen: the first num_seen spheres are the ones seen (``Detection.num_seen``; None:
            all).
    """

    track_id: int
    hint_id: int
    centres: np.ndarray
    radii: np.ndarray
    regions: np.ndarray
    v_WC: np.ndarray
    velocity: np.ndarray
    position: np.ndarray | None
    P: tuple[float, float, float]
    last_seen: float
    num_seen: int | None = None

    @property
    def centroid(self) -> np.ndarray:
        """(3,) ``position``, or the mean of the seen centres when that is None [m]."""
        return (self.centres[:self.num_seen].mean(axis=0) if self.position is None
                else self.position)

    def predicted_centroid(self, stamp: float) -> np.ndarray:
        """centroid + velocity (stamp - last_seen) [m]."""
        return self.centroid + self.velocity * (stamp - self.last_seen)

    def grown_radii(self, stamp: float, growth_m_s: float) -> np.ndarray:
        """radii + growth_m_s (stamp - last_seen) [m]."""
        return self.radii + growth_m_s * (stamp - self.last_seen)


class Advance(NamedTuple):
    """What ``PersonTracker.advance`` returns.

    Attributes:
        state: the tracker's new state.
        assignments: the track id of each input detection, in the input's order.
        tracks: the updated (or new) track of each input detection, in the input's order.
        lost: the tracks dropped at this update (unseen longer than the timeout).
    """

    state: TrackerState
    assignments: tuple[int, ...]
    tracks: tuple[Track, ...]
    lost: tuple[Track, ...]


@dataclasses.dataclass(frozen=True, eq=False)
class TrackerOutput:
    """One update's result.

    Attributes:
        spheres: the spheres of all live tracks, by track id (a seen track's spheres in its
            detection's order; an unseen track's last spheres, grown), obstacle_ids = track
            ids, velocities from the filter, stamp = the update's stamp.
        lost: ids of the tracks that timed out at this update (reported once).
        lost_spheres: their last spheres, grown by the time unseen.
        assignments: the track id of each input detection, in the input's order.
        unseen: ids of the live tracks with no detection at this update.
    """

    spheres: SphereSet
    lost: tuple[int, ...] = ()
    lost_spheres: SphereSet = dataclasses.field(default_factory=SphereSet.empty)
    assignments: tuple[int, ...] = ()
    unseen: tuple[int, ...] = ()

    def rows_of(self, track_id: int) -> slice:
        """The rows of ``spheres`` that belong to a track (empty if it is not live)."""
        ids = self.spheres.obstacle_ids
        return slice(int(np.searchsorted(ids, track_id, "left")),
                     int(np.searchsorted(ids, track_id, "right")))


def _check_config(config: TrackerConfig, velocity_filter_s: float):
    config.Validate("PersonTracker", "TrackerConfig")  # one rule per field: perception/config.py
    # velocity_filter_s is PersonTracker's argument (PerceptionConfig's field is checked there)
    if not (math.isfinite(velocity_filter_s) and velocity_filter_s >= 0):
        raise ValueError(f"PerceptionConfig.velocity_filter_s must be >= 0, "
                         f"got {velocity_filter_s}")


def _spheres_of(parts, stamp: float) -> SphereSet:
    """A SphereSet from (centres, radii, v_WC, track id, regions) parts."""
    if not parts:
        return SphereSet.empty(stamp)
    ids = np.concatenate([np.full(p[0].shape[0], p[3], np.int64) for p in parts])
    return SphereSet(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                     np.concatenate([p[2] for p in parts]), ids, stamp,
                     regions=np.concatenate([p[4] for p in parts]))


def _detection_key(d: Detection):
    """An order-independent sort key of a detection (centroid x, y, z first)."""
    return (tuple(d.centroid.tolist()), d.hint_id, len(d), float(d.radii.sum()))


class PersonTracker:
    """Associates ``Detection``s with tracks and estimates velocities (module docstring)."""

    def __init__(self, config: TrackerConfig, per_sphere_velocity: bool,
                 velocity_filter_s: float = 0.0):
        """
        Args:
            config: process and measurement noise, gate, timeout, growth of unseen tracks.
            per_sphere_velocity: True for the truth perception (per-sphere differencing),
                False for the camera (Kalman filter on the centroid).
            velocity_filter_s: time constant of the low-pass on the differenced velocities
                (per_sphere_velocity only; the camera's Kalman filter ignores it) [s].

        Raises:
            ValueError: a non-positive noise, gate or timeout, a negative growth or filter.
        """
        _check_config(config, velocity_filter_s)
        self._config = config
        self._per_sphere = bool(per_sphere_velocity)
        self._tau = float(velocity_filter_s)
        self._r2 = float(config.measurement_noise_m) ** 2
        self._q = float(config.process_noise)
        self._growth = float(config.unseen_growth_m_s)
        self._gate = float(config.gate_m)
        self._timeout = float(config.track_timeout_s)
        self._kernel = None
        if self._per_sphere:  # compile or load now, never inside a tick
            from drake_safety.perception.tracker_kernels import sphere_velocities

            self._kernel = sphere_velocities
        self.state = TrackerState()

    @property
    def config(self) -> TrackerConfig:
        return self._config

    @property
    def per_sphere_velocity(self) -> bool:
        return self._per_sphere

    def update(self, stamp: float, detections) -> TrackerOutput:
        """One frame's detections at ``stamp`` (updates ``self.state``)."""
        self.state, out = self.step(self.state, stamp, detections)
        return out

    def predict_only(self, stamp: float) -> TrackerOutput:
        """No measurement at ``stamp``: every track is unseen (updates ``self.state``)."""
        self.state, out = self.step(self.state, stamp, ())
        return out

    def step(self, state: TrackerState, stamp: float,
             detections) -> tuple[TrackerState, TrackerOutput]:
        """The pure update: (new state, output) from ``state`` and a frame.

        Args:
            state: the state after the previous frame (``TrackerState()`` at the start).
            stamp: the frame's time [s], after ``state.stamp``.
            detections: the frame's ``Detection``s (any order; empty: predict only).

        Raises:
            ValueError: a non-finite stamp or one not after the last, a non-Detection, two
                detections with the same hint.
        """
        new, assigned, _, lost = self.advance(state, stamp, detections)
        stamp = new.stamp
        seen = set(assigned)
        parts = []
        for t in new.tracks:
            radii = t.radii if t.track_id in seen else t.grown_radii(stamp, self._growth)
            parts.append((t.centres, radii, t.v_WC, t.track_id, t.regions))
        lost_parts = [(t.centres, t.grown_radii(stamp, self._growth), t.v_WC, t.track_id,
                       t.regions) for t in lost]
        out = TrackerOutput(
            spheres=_spheres_of(parts, stamp),
            lost=tuple(t.track_id for t in lost),
            lost_spheres=_spheres_of(lost_parts, stamp),
            assignments=assigned,
            unseen=tuple(t.track_id for t in new.tracks if t.track_id not in seen))
        return new, out

    def advance(self, state: TrackerState, stamp: float, detections) -> Advance:
        """``step`` without building the output sets (arguments and errors as ``step``).

        For a 1 kHz caller that reads the velocities from the returned tracks
        (``SpherePerception``)."""
        stamp = float(stamp)
        if not math.isfinite(stamp):
            raise ValueError(f"PersonTracker: stamp must be finite, got {stamp}")
        if stamp <= state.stamp:
            raise ValueError(f"PersonTracker: stamp {stamp} must be after the last update's "
                             f"{state.stamp}")
        detections = tuple(detections)
        old = state.tracks
        steady = len(detections) == len(old)  # each detection has the hint of its track
        hints = []
        for k, d in enumerate(detections):
            if not isinstance(d, Detection):
                raise ValueError(f"PersonTracker: detections must be Detection, got {type(d)}")
            hint = d.hint_id
            if hint >= 0:
                hints.append(hint)
            steady = steady and hint >= 0 and old[k].hint_id == hint
        if len(set(hints)) != len(hints):
            raise ValueError(f"PersonTracker: two detections with the same hint_id in {hints}")
        if steady:
            # The steady truth perception: one detection per track, in the tracks' order.
            updated = tuple(self._updated(t, d, stamp)
                            for t, d in zip(old, detections, strict=True))
            assigned = tuple(t.track_id for t in updated)
            return Advance(TrackerState(updated, state.next_id, stamp), assigned, updated, ())

        assigned = [-1] * len(detections)
        per_detection = [None] * len(detections)
        tracks = {}
        for ti, di in self._associate(old, detections, stamp):
            track = self._updated(old[ti], detections[di], stamp)
            tracks[track.track_id] = per_detection[di] = track
            assigned[di] = track.track_id
        next_id = state.next_id
        fresh = [di for di in range(len(detections)) if assigned[di] < 0]
        if fresh:
            # New tracks, in the order of their centroids (independent of the input order).
            live_ids = set(state.by_id)
            for di in sorted(fresh, key=lambda di: _detection_key(detections[di])):
                d = detections[di]
                if self._per_sphere and d.hint_id >= 0 and d.hint_id not in live_ids:
                    tid = d.hint_id
                else:
                    tid = next_id
                next_id = max(next_id, tid + 1)
                live_ids.add(tid)
                tracks[tid] = per_detection[di] = self._new_track(tid, d, stamp)
                assigned[di] = tid
        lost = []
        for t in old:
            if t.track_id in tracks:
                continue
            if stamp - t.last_seen > self._timeout:
                lost.append(t)
            else:
                tracks[t.track_id] = t
        ordered = tuple(tracks[k] for k in sorted(tracks))
        return Advance(TrackerState(ordered, next_id, stamp), tuple(assigned),
                       tuple(per_detection), tuple(lost))

    def _associate(self, tracks, detections, stamp) -> list[tuple[int, int]]:
        """(track index, detection index) pairs: hints first, then gated nearest neighbour."""
        pairs = []
        if not tracks or not detections:
            return pairs
        by_hint = {t.hint_id: i for i, t in enumerate(tracks) if t.hint_id >= 0}
        free_tracks = set(range(len(tracks)))
        free_dets = []
        for di, d in enumerate(detections):
            ti = by_hint.get(d.hint_id) if d.hint_id >= 0 else None
            if ti is not None:
                pairs.append((ti, di))
                free_tracks.discard(ti)
            else:
                free_dets.append(di)
        if not free_tracks or not free_dets:
            return pairs
        ti_list = sorted(free_tracks)
        predicted = np.array([tracks[i].predicted_centroid(stamp) for i in ti_list])
        centroids = np.array([detections[i].centroid for i in free_dets])
        dist = np.linalg.norm(predicted[:, None, :] - centroids[None, :, :], axis=2)
        t_hint = np.array([tracks[i].hint_id for i in ti_list])[:, None]
        d_hint = np.array([detections[i].hint_id for i in free_dets])[None, :]
        eligible = (dist <= self._gate) & ~((t_hint >= 0) & (d_hint >= 0) & (t_hint != d_hint))
        candidates = sorted(
            (float(dist[a, b]), tracks[ti_list[a]].track_id,
             _detection_key(detections[free_dets[b]]), ti_list[a], free_dets[b])
            for a, b in zip(*np.nonzero(eligible), strict=True))
        used_t, used_d = set(), set()
        for _, _, _, ti, di in candidates:
            if ti not in used_t and di not in used_d:
                pairs.append((ti, di))
                used_t.add(ti)
                used_d.add(di)
        return pairs

    def _new_track(self, tid: int, d: Detection, stamp: float) -> Track:
        zero = _read_only(np.zeros(3))
        v = _read_only(np.zeros((len(d), 3)))
        if self._per_sphere:
            return Track(tid, d.hint_id, d.centres, d.radii, d.regions, v, zero, None,
                         (0.0, 0.0, 0.0), stamp, d.num_seen)
        return Track(tid, d.hint_id, d.centres, d.radii, d.regions, v, zero, d.centroid,
                     (self._r2, 0.0, self._growth ** 2), stamp, d.num_seen)

    def _updated(self, t: Track, d: Detection, stamp: float) -> Track:
        h = stamp - t.last_seen
        if self._per_sphere:
            m = d.radii.shape[0]
            out = np.empty((m + 1, 3))
            self._kernel(d.centres, d.regions, t.centres, t.regions, t.v_WC, t.velocity, h,
                         self._tau, out)
            out.setflags(write=False)
            return Track(t.track_id, t.hint_id, d.centres, d.radii, d.regions, out[:m], out[m],
                         None, t.P, stamp, d.num_seen)
        position, velocity, P = self._kalman(t.centroid, t.velocity, t.P, d.centroid, h)
        v = np.broadcast_to(velocity, (len(d), 3))
        return Track(t.track_id, t.hint_id, d.centres, d.radii, d.regions, v, velocity,
                     position, P, stamp, d.num_seen)

    def _kalman(self, p, v, P, z, h):
        """Constant-velocity Kalman filter, per axis: predict [p, v] over h, update with z.
        Returns (position, velocity, (p_pp, p_pv, p_vv))."""
        q = self._q
        p00, p01, p11 = P
        p00 = p00 + 2.0 * h * p01 + h * h * p11 + q * h ** 3 / 3.0
        p01 = p01 + h * p11 + q * h * h / 2.0
        p11 = p11 + q * h
        s = p00 + self._r2
        k0, k1 = p00 / s, p01 / s
        predicted = p + h * v
        innovation = z - predicted
        position = _read_only(predicted + k0 * innovation)
        velocity = _read_only(v + k1 * innovation)
        return position, velocity, (p00 - k0 * p00, p01 - k0 * p01, p11 - k1 * p01)
