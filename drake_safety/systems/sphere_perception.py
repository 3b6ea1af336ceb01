"""SpherePerception: what the robot knows of the obstacles (rate, latency, noise, dropouts).

A simple perception model between the ground truth (``HumanBodies.true_spheres``) and the safety
system. It samples its input periodically; each sample is

* centres + Gaussian noise (std ``noise_std_m`` per axis), drawn from
  ``np.random.default_rng([seed, k])`` with k the index of the sampling tick
  (``k = floor(t / sample_period)``), so a run is reproducible and the noise at a tick does not
  depend on what happened before it (dropouts, start time);
* radii + ``radius_inflation_m``;
* velocities estimated by differencing the sample's own noisy centres with the previous sample's,
  over the time between the two samples (the true velocities are never read). The estimate is
  zero on the first sample and whenever the spheres change (count or obstacle ids differ);
* ``stamp`` = the time the sample was taken.

The output is the newest sample whose stamp is at most ``now - latency_s`` (a time-tolerance of
``TIME_TOLERANCE_S`` absorbs floating-point round-off of event times). Before such a sample
exists the output is an empty ``SphereSet`` with stamp ``NO_SAMPLE_STAMP`` (a very old time; a
SphereSet needs a finite stamp): consumers checking staleness treat it as stale.

During a dropout window ``[start, end)`` of ``dropouts`` no sample is taken: the output keeps the
last one and its stamp ages, which is how stale perception is injected. The first sample after a
dropout differences against the last one before it (over the whole gap).

The first sample is taken at initialization (``DeclareInitializationUnrestrictedUpdateEvent``), so
the output is valid at t = 0; the periodic event at the same tick is then skipped. A forced
event runs the same sampling (``context.SetTime(t); system.ExecuteForcedEvents(context)``), for
stepping the system by hand; it samples only if t is in a tick not sampled yet.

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

from drake_safety.core.spheres import SphereSet
from drake_safety.scenario import PerceptionConfig

#: Stamp of the output before any sample is old enough to be delivered [s].
NO_SAMPLE_STAMP = -1e9

#: Tolerance [s] of the time comparisons (latency and dropouts) against event-time round-off.
TIME_TOLERANCE_S = 1e-9


def _dropout_windows(dropouts) -> np.ndarray:
    """The dropout windows as a (D, 2) array of [start, end); raises ValueError if malformed."""
    windows = [tuple(w) for w in dropouts]
    if any(len(w) != 2 for w in windows):
        raise ValueError(f"PerceptionConfig.dropouts must be [start, end] pairs, got {dropouts}")
    d = np.array(windows, dtype=float).reshape(-1, 2)
    if not np.isfinite(d).all() or (d[:, 1] <= d[:, 0]).any():
        raise ValueError(f"PerceptionConfig.dropouts must be finite [start, end] with "
                         f"end > start, got {dropouts}")
    return d


@dataclasses.dataclass(frozen=True, eq=False)
class PerceptionState:
    """The abstract state of ``SpherePerception`` (immutable).

    Attributes:
        samples: the samples still needed (for latency), oldest first; the last one is the
            newest measurement (also the reference for the next velocity estimate).
        last_tick: sampling tick index of the newest sample, -1 before the first.
    """

    samples: tuple[SphereSet, ...] = ()
    last_tick: int = -1

    def __deepcopy__(self, memo):
        # Immutable (frozen dataclass of read-only SphereSets): contexts may share it. This keeps
        # Drake's state copies cheap at 1 kHz.
        return self


class SpherePerception(LeafSystem):
    """Samples a ``SphereSet`` at a rate, with latency, noise, inflation and dropouts.

    Input ports:
        true_spheres: ``SphereSet`` (abstract), e.g. ``HumanBodies.true_spheres``.

    Output ports:
        perceived_spheres: ``SphereSet`` (abstract): the newest sample at least ``latency_s``
            old (see the module docstring).
    """

    def __init__(self, config: PerceptionConfig):
        """
        Args:
            config: rate, latency, noise, inflation, seed and dropout windows.

        Raises:
            ValueError: A non-positive rate, negative latency/noise/inflation/seed or a malformed
                dropout window.
        """
        super().__init__()
        for name in ("rate_hz", "latency_s", "noise_std_m", "radius_inflation_m"):
            value = getattr(config, name)
            if not math.isfinite(value) or value < 0 or (name == "rate_hz" and value == 0):
                raise ValueError(f"PerceptionConfig.{name} is invalid: {value}")
        if config.seed < 0:
            raise ValueError(f"PerceptionConfig.seed must be >= 0, got {config.seed}")
        dropouts = _dropout_windows(config.dropouts)
        self._config = config
        self._period = 1.0 / config.rate_hz
        self._dropouts = dropouts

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
        d = self._dropouts
        if not len(d):
            return False
        return bool(((t >= d[:, 0] - TIME_TOLERANCE_S) & (t < d[:, 1] - TIME_TOLERANCE_S)).any())

    def get_state(self, context) -> PerceptionState:
        """The perception state in this system's context."""
        return context.get_abstract_state(self._state_index).get_value()

    def _tick(self, t: float) -> int:
        return math.floor(t / self._period + 1e-6)

    def _rng(self, tick: int) -> np.random.Generator:
        entropy = [self._config.seed, tick] if tick >= 0 else [self._config.seed, 0, -tick]
        return np.random.default_rng(entropy)

    def measure(self, truth: SphereSet, t: float, tick: int,
                previous: SphereSet | None) -> SphereSet:
        """One sample of ``truth`` taken at time t (tick index ``tick``).

        Args:
            truth: the true spheres.
            t: the sampling time (the sample's stamp) [s].
            tick: the sampling tick index (selects the noise).
            previous: the previous sample (for the velocity estimate), or None.
        """
        cfg = self._config
        p_WC = truth.p_WC
        if cfg.noise_std_m > 0 and len(truth):
            p_WC = p_WC + self._rng(tick).normal(0.0, cfg.noise_std_m, size=p_WC.shape)
        v_WC = np.zeros_like(p_WC)
        if (previous is not None and not previous.problems() and len(previous) == len(truth)
                and np.array_equal(previous.obstacle_ids, truth.obstacle_ids)
                and t > previous.stamp):
            h = t - previous.stamp
            v_WC = (p_WC - previous.p_WC) / h
            if cfg.velocity_filter_s > 0:  # first-order low-pass, time constant tau
                alpha = h / (cfg.velocity_filter_s + h)
                v_WC = previous.v_WC + alpha * (v_WC - previous.v_WC)
        # validate=False: a corrupt measurement (NaN, inf) is passed on, not raised inside a
        # Drake event; the safety planner sees it through SphereSet.problems() and stops.
        radii = truth.radii + cfg.radius_inflation_m if cfg.radius_inflation_m else None
        return truth.moved(p_WC, v_WC, t, radii=radii)

    def _delivered_index(self, samples: tuple[SphereSet, ...], now: float) -> int:
        """Index of the newest sample old enough to be delivered at ``now``, or -1."""
        cutoff = now - self._config.latency_s + TIME_TOLERANCE_S
        for i in range(len(samples) - 1, -1, -1):  # newest first: few samples are kept
            if samples[i].stamp <= cutoff:
                return i
        return -1

    def _sample(self, context, state):
        t = context.get_time()
        old = context.get_abstract_state(self._state_index).get_value()
        tick = self._tick(t)
        if tick == old.last_tick or self.in_dropout(t):
            return EventStatus.DidNothing()
        truth = self.true_spheres_input.Eval(context)
        previous = old.samples[-1] if old.samples else None
        samples = old.samples + (self.measure(truth, t, tick, previous),)
        # Outputs at times >= t never need samples older than the one delivered at t.
        keep_from = max(self._delivered_index(samples, t), 0)
        state.get_mutable_abstract_state(self._state_index).set_value(
            PerceptionState(samples[keep_from:], tick))
        return EventStatus.Succeeded()

    def _calc_perceived(self, context, output):
        samples = self.get_state(context).samples
        i = self._delivered_index(samples, context.get_time())
        output.set_value(samples[i] if i >= 0 else SphereSet.empty(NO_SAMPLE_STAMP))
