"""SpherePerception: rate, latency, noise, inflation, velocity estimate (the tracker), and the
faults of the truth kind (dropouts, drop_probability, frozen, invalid, latency spikes)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.geometry import SceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from drake_safety.core.spheres import SphereSet
from drake_safety.scenario import HumanBodyConfig, PerceptionConfig
from drake_safety.systems.human_bodies import HumanBodies
from drake_safety.systems.sphere_perception import NO_SAMPLE_STAMP, SpherePerception

MOVING = HumanBodyConfig(name="walker", radius=0.2,
                         positions=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.5]], times=[0.0, 0.5])


class _ScriptedSpheres(LeafSystem):
    """Outputs ``script(t)`` (a SphereSet) on a port named true_spheres."""

    def __init__(self, script):
        super().__init__()
        self._script = script
        self.true_spheres_output = self.DeclareAbstractOutputPort(
            "true_spheres", lambda: AbstractValue.Make(SphereSet.empty()),
            lambda context, output: output.set_value(self._script(context.get_time())),
            prerequisites_of_calc={self.time_ticket()})


class _Rig:
    """A source (HumanBodies or scripted) feeding a SpherePerception, run by a Simulator.

    ``at(t)`` advances the simulator to t and evaluates the output. Samples due exactly at t are
    not taken yet (Drake handles the events at t in the next step), so most queries below are
    half a period after a tick.
    """

    def __init__(self, config: PerceptionConfig, humans=None, script=None):
        builder = DiagramBuilder()
        if script is None:
            scene_graph = builder.AddSystem(SceneGraph())
            self.source = builder.AddSystem(HumanBodies(humans, scene_graph))
            builder.Connect(self.source.geometry_pose_output,
                            scene_graph.get_source_pose_port(self.source.source_id()))
        else:
            self.source = builder.AddSystem(_ScriptedSpheres(script))
        self.perception = builder.AddSystem(SpherePerception(config))
        builder.Connect(self.source.true_spheres_output, self.perception.true_spheres_input)
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.perception.GetMyContextFromRoot(self.simulator.get_mutable_context())
        self.simulator.Initialize()

    def at(self, t: float) -> SphereSet:
        if t > self.simulator.get_context().get_time():
            self.simulator.AdvanceTo(t)
        return self.perception.perceived_spheres_output.Eval(self.context)


def _constant_velocity(p0, v, radii=None):
    p0 = np.atleast_2d(np.asarray(p0, float))
    v = np.atleast_2d(np.asarray(v, float))
    r = np.full(len(p0), 0.1) if radii is None else np.asarray(radii, float)
    ids = np.arange(len(p0))
    return lambda t: SphereSet(p0 + v * t, r, np.broadcast_to(v, p0.shape), ids, t)


def test_ports_and_sample_period():
    perception = SpherePerception(PerceptionConfig(rate_hz=250.0))
    assert perception.sample_period == pytest.approx(0.004)
    assert perception.GetInputPort("true_spheres") is perception.true_spheres_input
    assert perception.GetOutputPort("perceived_spheres") is perception.perceived_spheres_output


def test_first_sample_is_valid_at_t0():
    rig = _Rig(PerceptionConfig(), humans=[MOVING])
    out = rig.at(0.0)
    assert out.stamp == 0.0
    np.testing.assert_allclose(out.p_WC, [[1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(out.v_WC, 0.0)
    rig.at(0.001)
    assert len(rig.perception.get_state(rig.context).samples) == 1  # latency 0: one kept


def test_a_tick_sees_the_previous_sample():
    # Drake's simultaneous updates: at t = 5 ms exactly the 5 ms sample is still pending.
    rig = _Rig(PerceptionConfig(rate_hz=1000.0), humans=[MOVING])
    assert rig.at(0.005).stamp == pytest.approx(0.004)
    rig.simulator.AdvancePendingEvents()
    assert rig.perception.perceived_spheres_output.Eval(rig.context).stamp == pytest.approx(0.005)


def test_manual_stepping_with_forced_events():
    perception = SpherePerception(PerceptionConfig(rate_hz=100.0, radius_inflation_m=0.01))
    context = perception.CreateDefaultContext()
    output = perception.perceived_spheres_output
    assert output.Eval(context).stamp == NO_SAMPLE_STAMP  # no initialization without events
    script = _constant_velocity([[0, 0, 0]], [[1.0, 0, 0]])
    for t, stamp in ((0.0, 0.0), (0.004, 0.0), (0.01, 0.01), (0.015, 0.01), (0.02, 0.02)):
        context.SetTime(t)
        perception.true_spheres_input.FixValue(context, script(t))
        perception.ExecuteForcedEvents(context)
        out = output.Eval(context)
        assert out.stamp == pytest.approx(stamp)
        np.testing.assert_allclose(out.p_WC, [[stamp, 0, 0]], atol=1e-12)
        np.testing.assert_allclose(out.radii, [0.11])
    np.testing.assert_allclose(out.v_WC, [[1.0, 0, 0]], atol=1e-9)


def test_manual_stepping_back_in_time_starts_again():
    perception = SpherePerception(PerceptionConfig(rate_hz=100.0))
    context = perception.CreateDefaultContext()
    script = _constant_velocity([[0, 0, 0]], [[1.0, 0, 0]])
    for t in (0.0, 0.01, 0.02, 0.005):
        context.SetTime(t)
        perception.true_spheres_input.FixValue(context, script(t))
        perception.ExecuteForcedEvents(context)
    out = perception.perceived_spheres_output.Eval(context)
    assert out.stamp == pytest.approx(0.005)
    np.testing.assert_array_equal(out.v_WC, 0.0)  # a first sample again
    assert len(perception.get_state(context).samples) == 1


def test_obstacles_leaving_the_input_leave_the_output():
    both = _constant_velocity([[0, 0, 0], [0, 1, 0]], [[1.0, 0, 0], [0, 1.0, 0]])

    def script(t):
        s = both(t)
        if 0.0095 < t < 0.0195:
            return SphereSet(s.p_WC[:1], s.radii[:1], s.v_WC[:1], s.obstacle_ids[:1], t)
        if 0.0295 < t < 0.0395:
            return SphereSet.empty(t)
        return s

    rig = _Rig(PerceptionConfig(rate_hz=1000.0), script=script)
    out = rig.at(0.0155)
    np.testing.assert_array_equal(out.obstacle_ids, [0])
    np.testing.assert_allclose(out.v_WC, [[1.0, 0, 0]], atol=1e-9)
    out = rig.at(0.0255)  # obstacle 1 back after 10 ms: its track differences over the gap
    np.testing.assert_allclose(out.v_WC, [[1.0, 0, 0], [0, 1.0, 0]], atol=1e-9)
    assert len(rig.at(0.0355)) == 0  # the truth is empty: so is the output
    np.testing.assert_allclose(rig.at(0.0405).v_WC, [[1.0, 0, 0], [0, 1.0, 0]], atol=1e-9)


def test_rate_holds_the_sample_between_ticks():
    rig = _Rig(PerceptionConfig(rate_hz=100.0), humans=[MOVING])
    truth = rig.source.true_spheres_at
    for k in range(1, 120):
        t = 0.001 * k + 0.0005
        out = rig.at(t)
        stamp = 0.01 * np.floor(t / 0.01 + 1e-6)
        assert out.stamp == pytest.approx(stamp, abs=1e-12)
        np.testing.assert_allclose(out.p_WC, truth(out.stamp).p_WC, atol=1e-12)
        assert len(out) == 1


def test_latency_delays_the_output():
    latency = 0.025
    rig = _Rig(PerceptionConfig(rate_hz=1000.0, latency_s=latency), humans=[MOVING])
    for t in (0.0, 0.01, 0.024):
        out = rig.at(t)
        assert len(out) == 0 and out.stamp == NO_SAMPLE_STAMP
    for t in (0.025, 0.0255, 0.1005, 0.3005, 0.6005):
        out = rig.at(t)
        expected = 0.001 * np.floor((t - latency) / 0.001 + 1e-6)
        assert out.stamp == pytest.approx(expected, abs=1e-12)
        np.testing.assert_allclose(out.p_WC, rig.source.true_spheres_at(expected).p_WC,
                                   atol=1e-12)
        # The buffer holds only what the latency needs.
        assert len(rig.perception.get_state(rig.context).samples) <= latency * 1000 + 2


def test_noise_statistics_and_determinism():
    std, seed = 0.01, 42
    humans = [HumanBodyConfig(name="wall", shape="capsule", radius=0.05, length=1.0,
                              sphere_count=100, positions=[[0.5, 0.2, 0.3]])]
    config = PerceptionConfig(rate_hz=1000.0, noise_std_m=std, seed=seed)
    rig = _Rig(config, humans=humans)
    truth = rig.source.true_spheres_at(0.0)
    errors = []
    for k in range(50):
        out = rig.at(0.001 * k + 0.0005)
        assert out.stamp == pytest.approx(0.001 * k, abs=1e-12)
        # Exactly the documented stream: default_rng([seed, tick]).
        expected = np.random.default_rng([seed, k]).normal(0.0, std, size=(100, 3))
        np.testing.assert_allclose(out.p_WC - truth.p_WC, expected, atol=1e-14)
        errors.append(out.p_WC - truth.p_WC)
    errors = np.array(errors)  # 15000 draws
    assert errors.std() == pytest.approx(std, rel=0.03)
    assert abs(errors.mean()) < 3 * std / np.sqrt(errors.size)
    # Independent per axis and per sample: no correlation between successive samples.
    assert abs(np.corrcoef(errors[1:].ravel(), errors[:-1].ravel())[0, 1]) < 0.05
    # Another run with the same seed is identical, another seed differs.
    again = _Rig(config, humans=humans)
    np.testing.assert_array_equal(again.at(0.0205).p_WC, rig.perception.measure(
        truth, 0.02, 20)[0].p_WC)
    other = _Rig(PerceptionConfig(rate_hz=1000.0, noise_std_m=std, seed=seed + 1),
                 humans=humans)
    assert not np.allclose(other.at(0.0205).p_WC, again.at(0.0205).p_WC)


def test_radius_inflation():
    humans = [MOVING, HumanBodyConfig(name="arm", shape="capsule", radius=0.05, length=0.3,
                                      positions=[[0.0, 0.0, 1.0]])]
    rig = _Rig(PerceptionConfig(radius_inflation_m=0.03), humans=humans)
    out = rig.at(0.01)
    np.testing.assert_allclose(out.radii, rig.source.true_spheres_at(0.01).radii + 0.03)
    np.testing.assert_array_equal(out.obstacle_ids, rig.source.true_spheres_at(0.0).obstacle_ids)


def test_velocity_estimate_of_constant_velocity_motion():
    v = np.array([[0.3, -0.2, 0.1], [0.0, 0.0, -1.0]])
    rig = _Rig(PerceptionConfig(rate_hz=500.0),
               script=_constant_velocity([[1, 0, 0], [0, 1, 0]], v))
    assert np.array_equal(rig.at(0.0).v_WC, np.zeros((2, 3)))  # first sample: no estimate
    for t in (0.003, 0.011, 0.101):
        np.testing.assert_allclose(rig.at(t).v_WC, v, atol=1e-9)


def test_velocity_estimate_tracks_a_minimum_jerk_motion():
    rig = _Rig(PerceptionConfig(rate_hz=1000.0), humans=[MOVING])
    motion = rig.source.motions[0]
    for t in (0.1, 0.25, 0.4):
        out = rig.at(t + 0.0005)
        assert out.stamp == pytest.approx(t)
        # A backward difference estimates the velocity half a sample earlier.
        np.testing.assert_allclose(out.v_WC[0], motion.velocity(t - 0.0005), atol=2e-5)


def test_velocity_estimate_ignores_true_velocities():
    # The scripted source lies about its velocities: the estimate must not read them.
    def script(t):
        return SphereSet([[t, 0.0, 0.0]], [0.1], [[50.0, 50.0, 50.0]], [0], t)

    rig = _Rig(PerceptionConfig(rate_hz=1000.0), script=script)
    np.testing.assert_allclose(rig.at(0.01).v_WC, [[1.0, 0.0, 0.0]], atol=1e-9)


def test_a_new_obstacle_starts_at_rest_and_the_others_keep_their_velocity():
    one = _constant_velocity([[0, 0, 0]], [[1.0, 0, 0]])
    two = _constant_velocity([[0, 0, 0], [0, 1, 0]], [[1.0, 0, 0], [0, 1.0, 0]])

    def script(t):
        return one(t) if t < 0.0495 else two(t)

    rig = _Rig(PerceptionConfig(rate_hz=1000.0), script=script)
    np.testing.assert_allclose(rig.at(0.0495).v_WC, [[1.0, 0, 0]], atol=1e-9)
    out = rig.at(0.0505)
    assert len(out) == 2
    np.testing.assert_allclose(out.v_WC, [[1.0, 0, 0], [0, 0, 0]], atol=1e-9)
    assert (out.v_WC[1] == 0.0).all()
    np.testing.assert_allclose(rig.at(0.0515).v_WC, [[1.0, 0, 0], [0, 1.0, 0]], atol=1e-9)


def test_reordered_spheres_in_a_static_scene_have_zero_velocity():
    """The issue's failure: the old differencing of sphere i with sphere i of the last
    sample gave |c_a - c_b| * 1 kHz (here 1000 m/s) when the source lists its spheres in
    another order; the tracker pairs spheres by position."""
    p = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [2.0, 0, 0]])
    ids = np.array([0, 0, 1, 1, 2])

    def script(t):
        order = np.random.default_rng(round(t * 1000)).permutation(5)
        return SphereSet(p[order], np.full(5, 0.1), np.zeros((5, 3)), ids[order], t)

    rig = _Rig(PerceptionConfig(rate_hz=1000.0), script=script)
    for t in (0.0105, 0.0205, 0.0305):
        out = rig.at(t)
        np.testing.assert_array_equal(out.v_WC, 0.0)
        np.testing.assert_array_equal(out.p_WC, script(out.stamp).p_WC)  # input order kept


def test_velocities_equal_the_plain_differencing_on_a_person_stream():
    """crs_two_people's two people (76 spheres, 1 kHz), with 2 mm noise and a velocity
    filter: the sample's velocities are bit for bit the old differencing of the same
    noisy centres (its formula copied here as the reference)."""
    from drake_safety.scenario import LoadScenario

    s = LoadScenario("crs_two_people")
    source = HumanBodies(s.obstacles, None, people=s.people)
    tau = 0.02
    per = SpherePerception(PerceptionConfig(noise_std_m=0.002, velocity_filter_s=tau, seed=5))
    state, previous = None, None
    for k in range(600, 1100):
        t = k * 1e-3
        sample, state = per.measure(source.true_spheres_at(t), t, k, state)
        v = np.zeros_like(sample.p_WC)
        if previous is not None:  # the reference: SpherePerception.measure before issue #9
            h = t - previous.stamp
            v = (sample.p_WC - previous.p_WC) / h
            alpha = h / (tau + h)
            v = previous.v_WC + alpha * (v - previous.v_WC)
        np.testing.assert_array_equal(sample.v_WC, v)
        previous = sample
    assert len(sample) == 76 and np.abs(sample.v_WC).max() > 0.1


def test_a_noise_free_sample_keeps_the_truths_checked_arrays():
    """Without noise or inflation a sample is the truth's own (checked, read-only) centres and
    radii with the tracker's velocities (no copy, no second check), and the velocities are
    still bit for bit the plain differencing; with inflation the sample has its own radii."""
    from drake_safety.scenario import LoadScenario

    s = LoadScenario("crs_two_people")
    source = HumanBodies(s.obstacles, None, people=s.people, sample_period=1e-3)
    plain = SpherePerception(PerceptionConfig(velocity_filter_s=0.0))
    inflated = SpherePerception(PerceptionConfig(velocity_filter_s=0.0,
                                                 radius_inflation_m=0.01))
    state = state_inflated = previous = None
    for k in range(1500, 1600):  # the people walking
        t = k * 1e-3
        truth = source.true_spheres_at(t)
        sample, state = plain.measure(truth, t, k, state)
        assert sample.p_WC is truth.p_WC and sample.radii is truth.radii
        assert sample.problems() == [] and not sample.v_WC.flags.writeable
        if previous is not None:
            np.testing.assert_array_equal(sample.v_WC, (sample.p_WC - previous.p_WC)
                                          / (t - previous.stamp))
        big, state_inflated = inflated.measure(truth, t, k, state_inflated)
        np.testing.assert_array_equal(big.radii, truth.radii + 0.01)
        np.testing.assert_array_equal(big.v_WC, sample.v_WC)
        assert big.problems() == []
        previous = sample
    assert np.abs(sample.v_WC).max() > 0.1


def test_dropout_makes_the_stamp_age():
    config = PerceptionConfig(rate_hz=1000.0, dropouts=[[0.02, 0.05]])
    script = _constant_velocity([[0, 0, 0]], [[2.0, 0, 0]])
    rig = _Rig(config, script=script)
    assert rig.at(0.0195).stamp == pytest.approx(0.019)
    for t in (0.02, 0.03, 0.0499):
        out = rig.at(t)
        assert out.stamp == pytest.approx(0.019)  # ages: t - stamp grows through the window
        np.testing.assert_allclose(out.p_WC, [[2 * 0.019, 0, 0]], atol=1e-12)
    out = rig.at(0.0505)  # the window is [start, end): a sample at its end is taken
    assert out.stamp == pytest.approx(0.05)
    # The first sample after it differences against the last one before it, over the gap.
    np.testing.assert_allclose(out.v_WC, [[2.0, 0, 0]], atol=1e-9)
    assert rig.perception.in_dropout(0.02) and not rig.perception.in_dropout(0.05)


def test_dropout_at_start_outputs_no_sample():
    rig = _Rig(PerceptionConfig(dropouts=[[0.0, 0.01]]), humans=[MOVING])
    out = rig.at(0.005)
    assert len(out) == 0 and out.stamp == NO_SAMPLE_STAMP
    assert rig.at(0.0105).stamp == pytest.approx(0.01)


def test_empty_input():
    rig = _Rig(PerceptionConfig(noise_std_m=0.01, radius_inflation_m=0.02), humans=[])
    for t in (0.0, 0.005):
        out = rig.at(t + 0.0005 if t else t)
        assert len(out) == 0 and out.stamp == pytest.approx(t)


def test_long_run_is_cheap_and_bounded():
    rig = _Rig(PerceptionConfig(rate_hz=1000.0, latency_s=0.01, noise_std_m=0.002),
               humans=[MOVING])
    out = rig.at(1.0)
    assert out.stamp == pytest.approx(0.99)
    assert len(rig.perception.get_state(rig.context).samples) <= 12


@pytest.mark.parametrize("field, value", [
    ("rate_hz", 0.0), ("rate_hz", float("nan")), ("latency_s", -0.1), ("noise_std_m", -1.0),
    ("radius_inflation_m", -0.01), ("seed", -1), ("dropouts", [[1.0, 0.5]]),
    ("dropouts", [[1.0]]),
])
def test_invalid_config(field, value):
    config = PerceptionConfig(**{field: value})
    with pytest.raises(ValueError, match=field):
        SpherePerception(config)


def test_velocity_filter_reduces_noise_and_tracks_constant_velocity():
    """A low-pass on the differenced velocities: less noise, same mean for a steady motion."""

    def run(tau):
        cfg = PerceptionConfig(noise_std_m=0.005, velocity_filter_s=tau, seed=3)
        per = SpherePerception(cfg)
        state, vs = None, []
        for k in range(2000):
            t = k * 1e-3
            truth = SphereSet([[0.5 * t, 0.0, 0.0]], [0.1], [[0.5, 0.0, 0.0]], [0], stamp=t)
            sample, state = per.measure(truth, t, k, state)
            vs.append(sample.v_WC[0, 0])
        return np.array(vs[1000:])

    raw, filtered = run(0.0), run(0.05)
    assert filtered.std() < 0.1 * raw.std()
    assert abs(filtered.mean() - 0.5) < 0.05


def test_corrupt_truth_is_passed_on_as_a_problem_not_raised():
    """NaN in the measured scene must reach the safety planner as SphereSet.problems()
    (a controlled stop), not raise inside a Drake event; it is not fed to the tracker, so
    the next good sample differences against the last good one, over the gap."""
    per = SpherePerception(PerceptionConfig(velocity_filter_s=0.0))
    good = SphereSet([[1.0, 0.0, 0.0]], [0.1], [[0.0, 0.0, 0.0]], [0], stamp=0.0)
    bad = SphereSet([[np.nan, 0.0, 0.0]], [0.1], [[0.0, 0.0, 0.0]], [0], stamp=0.001,
                    validate=False)
    later = SphereSet([[1.004, 0.0, 0.0]], [0.1], [[0.0, 0.0, 0.0]], [0], stamp=0.002)
    first, state = per.measure(good, 0.0, 0)
    corrupt, after_corrupt = per.measure(bad, 0.001, 1, state)
    assert corrupt.problems() and np.isnan(corrupt.v_WC).all()
    assert after_corrupt is state
    after, _ = per.measure(later, 0.002, 2, after_corrupt)
    assert not after.problems()
    np.testing.assert_allclose(after.v_WC, [[2.0, 0.0, 0.0]])  # 4 mm over 2 ms
    negative = SphereSet([[1.0, 0.0, 0.0]], [-0.1], [[0.0, 0.0, 0.0]], [0], validate=False)
    assert per.measure(negative, 0.003, 3, state)[0].problems()


# ------------------------------------------------------------------------------------ faults


def test_drop_probability_loses_samples_reproducibly():
    config = PerceptionConfig(rate_hz=1000.0, drop_probability=0.3, noise_std_m=0.001, seed=7)
    rig = _Rig(config, script=_constant_velocity([[0, 0, 0]], [[1.0, 0, 0]]))
    per = rig.perception
    stamps = [rig.at(0.001 * k + 0.0005).stamp for k in range(1, 400)]
    dropped = [per.fault_at(0.001 * k, k) == "drop" for k in range(400)]
    # the output after a tick is that tick's sample unless it was lost (then an older one)
    kept = [k for k in range(400) if not dropped[k]]
    for k, stamp in zip(range(1, 400), stamps, strict=True):
        expected = max((j for j in kept if j <= k), default=None)
        assert stamp == (NO_SAMPLE_STAMP if expected is None
                         else pytest.approx(0.001 * expected, abs=1e-12))
    assert np.mean(dropped) == pytest.approx(0.3, abs=0.07)
    # the decision is the documented stream, apart from the noise's
    expected = [np.random.default_rng(np.random.SeedSequence([7, k], spawn_key=(1,))).random()
                < 0.3 for k in range(400)]
    assert dropped == expected
    out = rig.at(0.4005)
    # noise unchanged by the drops: default_rng([seed, tick]) as without them
    noise = np.random.default_rng([7, round(out.stamp * 1000)]).normal(0.0, 0.001, (1, 3))
    np.testing.assert_allclose(out.p_WC - [[out.stamp, 0, 0]], noise, atol=1e-12)


def test_frozen_window_repeats_the_last_sample_and_the_stamp_ages():
    config = PerceptionConfig(rate_hz=1000.0, frozen=[[0.02, 0.05]])
    rig = _Rig(config, script=_constant_velocity([[0, 0, 0]], [[2.0, 0, 0]]))
    before = rig.at(0.0195)
    for t in (0.0205, 0.035, 0.0495):
        out = rig.at(t)
        assert out is before or (out.stamp == before.stamp
                                 and np.array_equal(out.p_WC, before.p_WC))
        assert t - out.stamp > 0.0  # ages
    out = rig.at(0.0505)
    assert out.stamp == pytest.approx(0.05)
    np.testing.assert_allclose(out.v_WC, [[2.0, 0, 0]], atol=1e-9)  # over the gap
    assert rig.perception.fault_at(0.02, 20) == "frozen"
    assert rig.perception.fault_at(0.05, 50) is None


def test_invalid_window_delivers_nan_sets_then_recovers():
    config = PerceptionConfig(rate_hz=1000.0, latency_s=0.002, invalid=[[0.02, 0.03]])
    rig = _Rig(config, script=_constant_velocity([[0, 0, 0], [0, 1, 0]], [[2.0, 0, 0]] * 2))
    assert not rig.at(0.0215).problems()  # the sample of 0.019 (latency 2 ms)
    for t in (0.0225, 0.0265, 0.0315):
        out = rig.at(t)
        assert out.problems() and np.isnan(out.p_WC).all() and np.isnan(out.v_WC).all()
        assert out.stamp == pytest.approx(np.floor((t - 0.002) * 1000) / 1000)
        np.testing.assert_array_equal(out.obstacle_ids, [0, 1])
    out = rig.at(0.0325)  # the sample of 0.030
    assert not out.problems() and out.stamp == pytest.approx(0.030)
    np.testing.assert_allclose(out.v_WC, [[2.0, 0, 0]] * 2, atol=1e-9)  # 0.019 -> 0.030


def test_latency_spike_delays_the_samples_of_its_window():
    config = PerceptionConfig(rate_hz=1000.0, latency_s=0.001,
                              latency_spikes=[[0.02, 0.04, 0.015]])
    rig = _Rig(config, script=_constant_velocity([[0, 0, 0]], [[1.0, 0, 0]]))
    per = rig.perception
    assert per.delivery_delay(0.025) == pytest.approx(0.016)
    assert per.delivery_delay(0.04) == pytest.approx(0.001)
    for t, stamp in ((0.0205, 0.019), (0.0345, 0.019),  # the spiked samples are on the way
                     (0.0365, 0.020), (0.0375, 0.021),  # 0.020 + 0.016 = 0.036
                     (0.0405, 0.024),
                     # after the window: no spike, and the newest stamp supersedes the
                     # spiked samples still on the way
                     (0.0415, 0.040), (0.0455, 0.044)):
        out = rig.at(t)
        assert out.stamp == pytest.approx(stamp, abs=1e-12), t
        np.testing.assert_allclose(out.p_WC, [[stamp, 0, 0]], atol=1e-12)
        np.testing.assert_allclose(out.v_WC, [[1.0, 0, 0]], atol=1e-9)


def test_zero_frames_and_the_camera_kind_are_refused():
    with pytest.raises(ValueError, match="zero_frames"):
        SpherePerception(PerceptionConfig(zero_frames=[[1.0, 2.0]]))
    with pytest.raises(ValueError, match="kind"):
        SpherePerception(PerceptionConfig(kind="camera"))


@pytest.mark.parametrize("field, value", [
    ("drop_probability", 1.5), ("drop_probability", -0.1), ("frozen", [[1.0, 0.5]]),
    ("invalid", [[1.0]]), ("latency_spikes", [[1.0, 2.0]]),
    ("latency_spikes", [[1.0, 2.0, -0.1]]), ("velocity_filter_s", -1.0),
])
def test_invalid_fault_config(field, value):
    with pytest.raises(ValueError, match=field):
        SpherePerception(PerceptionConfig(**{field: value}))
