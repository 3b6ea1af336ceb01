"""SpherePerception: what the robot knows of the obstacles (rate, latency, noise, faults).

The "truth" perception kind: a simple perception model between the ground truth
(``HumanBodies.true_spheres``) and the safety system. It samples its input periodically; each
sample is

* centres + Gaussian noise (std ``noise_std_m`` per axis), drawn from
  ``np.random.default_rng([seed, k])`` with k the index of the sampling tick
  (``k = floor(t / sample_period)``), so a run is reproducible and the noise at a tick does not
  depend on what happened before it (dropouts, start time);
* radii + ``radius_inflation_m``;
* velocities from a ``PersonTracker`` (perception/tracker.py) with ``per_sphere_velocity``:
  the sample's spheres are grouped by obstacle id into one ``Detection`` each (hint_id = the
  obstacle id, so the track ids are the obstacle ids); each sphere is paired with the previous
  sphere of its obstacle and body region by mutual nearest neighbour and its velocity is the
  difference of the two (noisy) centres over the time between them (the true velocities are
  never read). So velocities do not depend on the order or the number of spheres: spheres
  re-ordered or added in a static scene get 0, not 1000 m/s. With the same spheres in the
  same order every sample this is exactly the plain differencing (c_k - c_(k-1)) / h. A
  sphere with no partner (new, or its obstacle's first sample) gets its obstacle's velocity
  (the mean of the paired spheres' velocities; 0 on the first sample);
* ``stamp`` = the time the sample was taken.

The output lists the sample's spheres in the input's order (an obstacle that leaves the input
leaves the output: the truth knows; its track is kept for ``tracker.track_timeout_s``, so if
it returns within that time its velocities difference over the gap).

The output is the newest sample whose delivery time, stamp + ``latency_s`` (+ a latency
spike's extra), is at most ``now`` (a time-tolerance of ``TIME_TOLERANCE_S`` absorbs
floating-point round-off of event times). Before such a sample exists the output is an empty
``SphereSet`` with stamp ``NO_SAMPLE_STAMP`` (a very old time; a SphereSet needs a finite
stamp): consumers checking staleness treat it as stale.

Faults (``PerceptionConfig``; windows are [start, end) in sampling time):

* ``dropouts``: in a window no sample is taken: the output keeps the last one and its stamp
  ages, which is how stale perception is injected. The first sample after a dropout
  differences against the last one before it (over the whole gap).
* ``drop_probability`` p: each sample is lost (as in a dropout) with probability p, decided
  by the first uniform of ``np.random.default_rng(np.random.SeedSequence([seed, k],
  spawn_key=(1,)))`` (a stream apart from the noise's), so a run is reproducible.
* ``frozen``: the sensor repeats its last sample, content and stamp: nothing new arrives, the
  output keeps the last sample and its stamp ages (at the output the same as a dropout).
* ``invalid``: the sample's centres and velocities are NaN; it is delivered (after the
  latency) as an invalid set (``SphereSet.problems()``), which the safety planner treats as
  a fault at once. The tracker never sees it.
* ``latency_spikes`` [start, end, extra_s]: samples taken in the window are delivered extra_s
  later than ``latency_s`` (overlapping spikes: the largest extra). A later sample delivered
  before them supersedes them (the newest stamp wins).
* ``zero_frames`` are camera frames: a ValueError for this kind.

Where windows overlap, a dropout wins over a random loss, which wins over frozen, which wins
over invalid (``fault_at``); a latency spike delays whatever sample is taken.

A corrupt measured scene (NaN or inf centres or radii, negative radii) is passed on the same
way as an invalid sample (validate=False; the safety planner stops on ``problems()``), never
raised inside a Drake event, and not fed to the tracker.

The first sample is taken at initialization (``DeclareInitializationUnrestrictedUpdateEvent``), so
the output is valid at t = 0; the periodic event at the same tick is then skipped. A forced
event runs the same sampling (``context.SetTime(t); system.ExecuteForcedEvents(context)``), for
stepping the system by hand; it samples only if t is in a tick not sampled yet (a tick before
the last one sampled restarts the perception state: time went back).

Timing in a Simulator: the sample of tick t_k enters the state by the update at t_k. A system
whose periodic update runs at the same tick reads the state from before it (Drake's updates at
one time are simultaneous), i.e. the sample of t_(k-1); ``Simulator.AdvanceTo(t_k)`` likewise
stops before the events at t_k. With latency 0 a 1 kHz consumer thus sees data one period old.

Note: differencing noisy centres amplifies the noise: the velocity noise std is
``sqrt(2) * noise_std_m * rate_hz`` (14 m/s for 1 cm at 1 kHz). ``velocity_filter_s`` > 0 runs
the differenced velocities through a first-order low-pass with that time constant
(v <- v_prev + alpha (v_raw - v_prev), alpha = h / (tau + h), h the sample interval).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_safety.core.spheres import SphereSet, _kernels
from drake_safety.perception.config import PerceptionConfig
from drake_safety.perception.fault_windows import FaultWindows, NewestDelivered
from drake_safety.perception.tracker import Detection, PersonTracker, TrackerState

#: Stamp of the output before any sample is old enough to be delivered [s].
NO_SAMPLE_STAMP = -1e9



def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class PerceptionState:
    """The abstract state of ``SpherePerception`` (immutable).

    Attributes:
        samples: the samples still needed (for latency), oldest first; the last one is the
            newest measurement.
        deliver_at: the delivery time of each sample (stamp + latency + spike) [s].
        last_tick: sampling tick index of the newest sample, -1 before the first.
        tracker: the tracker's state after the newest valid sample.
    """

    samples: tuple[SphereSet, ...] = ()
    deliver_at: tuple[float, ...] = ()
    last_tick: int = -1
    tracker: TrackerState = dataclasses.field(default_factory=TrackerState)

    def __deepcopy__(self, memo):
        # Immutable (frozen dataclass of read-only SphereSets): contexts may share it. This keeps
        # Drake's state copies cheap at 1 kHz.
        return self


class SpherePerception(LeafSystem):
    """Samples a ``SphereSet`` at a rate, with latency, noise, inflation and faults.

    Input ports:
        true_spheres: ``SphereSet`` (abstract), e.g. ``HumanBodies.true_spheres``.

    Output ports:
        perceived_spheres: ``SphereSet`` (abstract): the newest sample delivered by now (see
            the module docstring).
    """

    def __init__(self, config: PerceptionConfig):
        """
        Args:
            config: rate, latency, noise, inflation, seed, velocity filter, tracker and the
                fault windows (``kind`` must be "truth").

        Raises:
            ValueError: another kind, or a config that ``PerceptionConfig.Validate`` refuses
                (a ``ScenarioError`` naming the field: a non-positive rate, a drop
                probability outside [0, 1], a malformed fault window, zero_frames, ...).
        """
        super().__init__()
        if config.kind != "truth":
            raise ValueError(f"PerceptionConfig.kind must be 'truth' for SpherePerception, "
                             f"got {config.kind!r}")
        config.Validate("SpherePerception")  # the rules of every field (perception/config.py)
        self._config = config
        self._period = 1.0 / config.rate_hz
        self._windows = FaultWindows.FromConfig(config)
        self._tracker = PersonTracker(config.tracker, per_sphere_velocity=True,
                                      velocity_filter_s=config.velocity_filter_s)
        self._groups_cache = None
        _kernels()  # compile or load the validity kernel now, not inside the first event

        self.true_spheres_input = self.DeclareAbstractInputPort(
            "true_spheres", AbstractValue.Make(SphereSet.empty()))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(PerceptionState()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._sample)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._sample)
        # Manual stepping without a Simulator: context.SetTime(t); ExecuteForcedEvents(context).
        self.DeclareForcedUnrestrictedUpdateEvent(self._sample)
        self.perceived_spheres_output = self.DeclareAbstractOutputPort(
            "perceived_spheres", lambda: AbstractValue.Make(SphereSet.empty(NO_SAMPLE_STAMP)),
            self._calc_perceived,
            prerequisites_of_calc={self.time_ticket(),
                                   self.abstract_state_ticket(self._state_index)})

    @property
    def sample_period(self) -> float:
        """Time between two samples, 1 / rate_hz [s]."""
        return self._period

    @property
    def config(self) -> PerceptionConfig:
        return self._config

    def in_dropout(self, t: float) -> bool:
        """Whether t lies in a dropout window [start, end)."""
        return self._windows.holds("dropouts", t)

    def fault_at(self, t: float, tick: int) -> str | None:
        """The fault injected at sampling time t (tick index ``tick``): "dropout", "drop"
        (drop_probability), "frozen", "invalid" (in this order of precedence) or None."""
        if self.in_dropout(t):
            return "dropout"
        p = self._config.drop_probability
        if p > 0 and self._rng(tick, stream=1).random() < p:
            return "drop"
        if self._windows.holds("frozen", t):
            return "frozen"
        if self._windows.holds("invalid", t):
            return "invalid"
        return None

    def delivery_delay(self, t: float) -> float:
        """latency_s plus the largest extra_s of the latency spikes holding t [s]."""
        return self._config.latency_s + self._windows.extra_latency(t)

    def get_state(self, context) -> PerceptionState:
        """The perception state in this system's context."""
        return context.get_abstract_state(self._state_index).get_value()

    def _tick(self, t: float) -> int:
        return math.floor(t / self._period + 1e-6)

    def _rng(self, tick: int, stream: int = 0) -> np.random.Generator:
        entropy = [self._config.seed, tick] if tick >= 0 else [self._config.seed, 0, -tick]
        if stream == 0:
            return np.random.default_rng(entropy)
        return np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(stream,)))

    def measure(self, truth: SphereSet, t: float, tick: int,
                tracker: TrackerState | None = None) -> tuple[SphereSet, TrackerState]:
        """One sample of ``truth`` taken at time t (tick index ``tick``).

        Args:
            truth: the true spheres (their velocities are not read).
            t: the sampling time (the sample's stamp) [s], after the tracker's last stamp.
            tick: the sampling tick index (selects the noise).
            tracker: the tracker's state after the previous valid sample (None: the start).

        Returns:
            (the sample, the tracker's state after it). A corrupt scene (NaN or inf centres
            or radii, negative radii) gives an invalid sample (NaN velocities, problems()
            set) and the tracker state unchanged.
        """
        cfg = self._config
        tracker = TrackerState() if tracker is None else tracker
        p_WC = truth.p_WC
        if cfg.noise_std_m > 0 and len(truth):
            p_WC = _read_only(p_WC + self._rng(tick).normal(0.0, cfg.noise_std_m,
                                                             size=p_WC.shape))
        radii = (_read_only(truth.radii + cfg.radius_inflation_m) if cfg.radius_inflation_m
                 else truth.radii)
        # finite, radii >= 0 (known for the truth's own arrays when it has no problems)
        unchanged = p_WC is truth.p_WC and radii is truth.radii and not truth.problems()
        if not (unchanged or _kernels().spheres_valid(p_WC, radii, p_WC)):
            # validate=False: a corrupt measurement is passed on, not raised inside a Drake
            # event; the safety planner sees it through SphereSet.problems() and stops.
            return truth.moved(p_WC, np.full(p_WC.shape, np.nan), t, radii=radii), tracker
        if not len(truth):
            tracker = self._tracker.advance(tracker, t, ()).state
            return truth.moved(p_WC, p_WC, t, radii=radii), tracker
        hints, members = self._groups(truth)
        regions = truth.regions
        detections = [Detection.trusted(p_WC[m], radii[m], regions[m], hint)
                      for hint, m in zip(hints, members, strict=True)]
        result = self._tracker.advance(tracker, t, detections)
        tracks = result.tracks
        if len(members) == 1:
            v_WC = tracks[0].v_WC
        elif self._groups_cache[3]:  # consecutive slices: concatenate
            v_WC = np.concatenate([track.v_WC for track in tracks])
        else:
            v_WC = np.empty_like(p_WC)
            for m, track in zip(members, tracks, strict=True):
                v_WC[m] = track.v_WC
        # the truth's own centres and radii are kept by moved (no copy)
        return truth.moved(p_WC, v_WC, t, radii=radii), result.state

    def _groups(self, truth: SphereSet):
        """(hint per obstacle, rows per obstacle) of a set's obstacle ids (a slice per
        obstacle when the ids come in blocks). Cached for the last ids array: a 1 kHz source
        (``SphereSet.moved``) shares one read-only ids array between its sets."""
        ids_array = truth.obstacle_ids
        cached = self._groups_cache
        if cached is not None and cached[0] is ids_array:
            return cached[1], cached[2]
        ids, group = truth.obstacle_groups
        blocks = len(ids) <= 1 or bool((group[1:] >= group[:-1]).all())
        if blocks:
            bounds = np.searchsorted(group, np.arange(len(ids) + 1)).tolist()
            members = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        else:
            members = [np.flatnonzero(group == k) for k in range(len(ids))]
        hints = [int(i) if i >= 0 else -1 for i in ids.tolist()]
        # The array itself is kept (read-only, so its content cannot change under the cache
        # and its id cannot be reused while it is held).
        self._groups_cache = (ids_array, hints, members, blocks)
        return hints, members

    def _sample(self, context, state):
        t = context.get_time()
        old = context.get_abstract_state(self._state_index).get_value()
        tick = self._tick(t)
        if tick == old.last_tick:
            return EventStatus.DidNothing()
        restart = tick < old.last_tick
        if restart:  # time went back (manual stepping): start again
            old = PerceptionState()
        fault = self.fault_at(t, tick)
        if fault in ("dropout", "drop", "frozen"):
            # Nothing new arrives (a frozen sensor repeats its last sample, stamp included,
            # which adds nothing): the output keeps the last sample and its stamp ages.
            if not restart:
                return EventStatus.DidNothing()
            state.get_mutable_abstract_state(self._state_index).set_value(old)
            return EventStatus.Succeeded()
        truth = self.true_spheres_input.Eval(context)
        tracker = old.tracker
        if fault == "invalid":
            nan = np.full(truth.p_WC.shape, np.nan)
            radii = truth.radii + self._config.radius_inflation_m
            sample = truth.moved(nan, nan, t, radii=radii)
        else:
            sample, tracker = self.measure(truth, t, tick, tracker)
        samples = old.samples + (sample,)
        deliver_at = old.deliver_at + (t + self.delivery_delay(t),)
        # Outputs at times >= t never need samples older than the one delivered at t.
        keep_from = max(NewestDelivered(deliver_at, t), 0)
        state.get_mutable_abstract_state(self._state_index).set_value(
            PerceptionState(samples[keep_from:], deliver_at[keep_from:], tick, tracker))
        return EventStatus.Succeeded()

    def _calc_perceived(self, context, output):
        state = self.get_state(context)
        i = NewestDelivered(state.deliver_at, context.get_time())
        output.set_value(state.samples[i] if i >= 0 else SphereSet.empty(NO_SAMPLE_STAMP))
