"""Tests of drake_safety.core.danger: eqs (1)-(6) of Kulić & Croft and DangerParams validation."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from drake_safety.core.danger import (
    DEFAULT_CONTACT_FLOOR_M,
    PRESETS,
    TABLE1,
    TABLE2,
    DangerParams,
    danger_index,
    distance_factor,
    inertia_factor,
    velocity_factor,
)

SETTINGS = settings(max_examples=100, deadline=None)


def _finite(lo, hi):
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


@st.composite
def danger_params(draw) -> DangerParams:
    """Any valid DangerParams (not only the presets)."""
    d_min = draw(_finite(0.01, 2.0))
    d_max = d_min + draw(_finite(0.01, 2.0))
    v_min = draw(_finite(-2.0, -0.01))
    v_max = v_min + draw(_finite(0.01, 3.0))  # may be negative too: only v_min < v_max matters
    i_max = draw(_finite(0.1, 100.0))
    threshold = draw(_finite(0.0, 5.0))
    d_floor = draw(_finite(1e-5, 0.99)) * d_min
    return DangerParams(d_min=d_min, d_max=d_max, v_min=v_min, v_max=v_max, i_max=i_max,
                        threshold=threshold, d_floor=d_floor)


params_st = st.one_of(st.sampled_from([TABLE1, TABLE2]), danger_params())
# Physically meaningful ranges, wide enough to cover every branch of eqs (1) and (3).
dist_st = _finite(-10.0, 10.0)
vel_st = _finite(-100.0, 100.0)
inertia_st = _finite(0.0, 1e3)


# --------------------------------------------------------------------------- eqs (2), (4)

def test_scaling_constants_table1_by_hand():
    # k_D = (0.4 * 0.8 / (0.4 - 0.8))^2 = (0.32 / -0.4)^2 = 0.64
    assert TABLE1.k_d == pytest.approx(0.64, rel=1e-12)
    # k_V = (1 / (1 - (-0.2)))^2 = 1 / 1.44
    assert TABLE1.k_v == pytest.approx(1.0 / 1.44, rel=1e-12)


def test_scaling_constants_table2_by_hand():
    # k_D = (0.6 * 1.0 / (0.6 - 1.0))^2 = 1.5^2 = 2.25
    assert TABLE2.k_d == pytest.approx(2.25, rel=1e-12)
    # k_V = (1 / (0.5 - (-0.5)))^2 = 1
    assert TABLE2.k_v == pytest.approx(1.0, rel=1e-12)


def test_presets_are_the_paper_tables():
    assert (TABLE1.d_min, TABLE1.d_max, TABLE1.v_min, TABLE1.v_max, TABLE1.threshold) == (
        0.4, 0.8, -0.2, 1.0, 0.3)
    assert (TABLE2.d_min, TABLE2.d_max, TABLE2.v_min, TABLE2.v_max) == (0.6, 1.0, -0.5, 0.5)
    assert PRESETS["table1"] is TABLE1 and PRESETS["table2"] is TABLE2


@SETTINGS
@given(p=danger_params())
def test_scaling_constants_match_eqs_2_and_4(p):
    assert p.k_d == pytest.approx((p.d_min * p.d_max / (p.d_min - p.d_max)) ** 2, rel=1e-12)
    assert p.k_v == pytest.approx(1.0 / (p.v_max - p.v_min) ** 2, rel=1e-12)


def test_factor_values_by_hand_table1():
    # f_D(0.5) = 0.64 (2 - 1.25)^2 = 0.36 ; f_V(0) = (0.2 / 1.2)^2 = 1/36 ; f_I(2) = 2
    assert distance_factor(0.5, TABLE1) == pytest.approx(0.36, rel=1e-12)
    assert velocity_factor(0.0, TABLE1) == pytest.approx(1.0 / 36.0, rel=1e-12)
    assert inertia_factor(2.0, TABLE1) == pytest.approx(2.0, rel=1e-12)
    assert danger_index(0.5, 0.0, 2.0, TABLE1) == pytest.approx(0.36 * 2.0 / 36.0, rel=1e-12)
    # f_D(0.2) = 0.64 (5 - 1.25)^2 = 9
    assert distance_factor(0.2, TABLE1) == pytest.approx(9.0, rel=1e-12)


# --------------------------------------------------------------------------- end points

@SETTINGS
@given(p=params_st)
def test_factor_end_points(p):
    assert distance_factor(p.d_min, p) == pytest.approx(1.0, rel=1e-9)
    assert distance_factor(p.d_max, p) == pytest.approx(0.0, abs=1e-12)
    assert velocity_factor(p.v_max, p) == pytest.approx(1.0, rel=1e-9)
    assert velocity_factor(p.v_min, p) == 0.0
    assert inertia_factor(p.i_max, p) == pytest.approx(1.0, rel=1e-12)
    # DI = 1 exactly at (D_min, V_max, I_max)
    assert danger_index(p.d_min, p.v_max, p.i_max, p) == pytest.approx(1.0, rel=1e-9)


# --------------------------------------------------------------------------- monotonicity

@SETTINGS
@given(p=params_st, a=dist_st, b=dist_st)
def test_distance_factor_non_increasing(p, a, b):
    lo, hi = min(a, b), max(a, b)
    assert distance_factor(lo, p) >= distance_factor(hi, p)


@SETTINGS
@given(p=params_st, a=vel_st, b=vel_st)
def test_velocity_factor_non_decreasing(p, a, b):
    lo, hi = min(a, b), max(a, b)
    assert velocity_factor(lo, p) <= velocity_factor(hi, p)


@SETTINGS
@given(p=params_st)
def test_monotone_on_dense_grids(p):
    d = np.linspace(-0.5, 2 * p.d_max, 2001)
    fd = distance_factor(d, p)
    assert np.all(np.diff(fd) <= 0.0)
    v = np.linspace(p.v_min - 1.0, p.v_max + 1.0, 2001)
    fv = velocity_factor(v, p)
    assert np.all(np.diff(fv) >= 0.0)
    # strictly monotone inside the active ranges
    inside = (d > p.d_floor) & (d < p.d_max)
    assert np.all(np.diff(fd[inside]) < 0.0)
    assert np.all(np.diff(fv[v > p.v_min]) > 0.0)


# --------------------------------------------------------------------------- signs and zeros

@SETTINGS
@given(p=params_st, d=dist_st, v=vel_st, i=inertia_st)
def test_all_factors_non_negative_and_finite(p, d, v, i):
    fd, fv, fi = distance_factor(d, p), velocity_factor(v, p), inertia_factor(i, p)
    di = danger_index(d, v, i, p)
    for value in (fd, fv, fi, di):
        assert math.isfinite(value)
        assert value >= 0.0
    assert di == pytest.approx(fd * fv * fi, rel=1e-12, abs=0.0)


@SETTINGS
@given(p=params_st, excess=_finite(1e-9, 1e6))
def test_distance_factor_exactly_zero_beyond_d_max(p, excess):
    d = p.d_max + excess
    assume(d > p.d_max)
    assert distance_factor(d, p) == 0.0
    assert danger_index(d, p.v_max, p.i_max, p) == 0.0


@SETTINGS
@given(p=params_st, deficit=_finite(1e-9, 1e6))
def test_velocity_factor_exactly_zero_below_v_min(p, deficit):
    v = p.v_min - deficit
    assume(v < p.v_min)
    assert velocity_factor(v, p) == 0.0
    assert danger_index(p.d_min, v, p.i_max, p) == 0.0


def test_distance_and_velocity_factor_infinities():
    assert distance_factor(np.inf, TABLE1) == 0.0
    assert velocity_factor(-np.inf, TABLE1) == 0.0
    assert distance_factor(-np.inf, TABLE1) == pytest.approx(
        distance_factor(TABLE1.d_floor, TABLE1))
    with pytest.raises(ValueError):
        velocity_factor(np.inf, TABLE1)
    with pytest.raises(ValueError):
        inertia_factor(np.inf, TABLE1)
    with pytest.raises(ValueError):
        inertia_factor(-1.0, TABLE1)


@SETTINGS
@given(p=params_st, d=dist_st, v=vel_st, i=inertia_st)
def test_danger_index_zero_unless_all_three_conditions(p, d, v, i):
    di = danger_index(d, v, i, p)
    if d > p.d_max or v < p.v_min or i == 0.0:
        assert di == 0.0
    # Converse, with a margin so that rounding cannot make a factor vanish:
    if d < p.d_max * (1 - 1e-6) and v > p.v_min + 1e-6 and i > 1e-6:
        assert di > 0.0


# --------------------------------------------------------------------------- contact

@SETTINGS
@given(p=params_st, d=_finite(-1e6, 0.0))
def test_contact_is_finite_large_and_clamped(p, d):
    fd = distance_factor(d, p)
    assert math.isfinite(fd)
    assert fd == distance_factor(p.d_floor, p)
    assert fd > 1.0  # inside D_min: an unsafe distance
    di = danger_index(d, p.v_max, p.i_max, p)
    assert math.isfinite(di) and di == pytest.approx(fd, rel=1e-9)


def test_contact_value_table1_by_hand():
    assert TABLE1.d_floor == DEFAULT_CONTACT_FLOOR_M == 1e-3
    # 0.64 (1000 - 1.25)^2
    expected = 0.64 * (1000.0 - 1.25) ** 2
    for d in (0.0, -0.0, -0.05, 1e-4, 1e-3):
        assert distance_factor(d, TABLE1) == pytest.approx(expected, rel=1e-12)
    assert distance_factor(0.0, TABLE1) > 6e5


@SETTINGS
@given(p=params_st,
       d=st.floats(allow_nan=False, allow_infinity=False),
       v=_finite(-1e6, 1e6),
       i=_finite(0.0, 1e6))
def test_never_nan_for_finite_inputs(p, d, v, i):
    value = danger_index(d, v, i, p)
    assert not math.isnan(value)
    assert math.isfinite(value)


# For huge but finite approach velocities eq (3) could overflow to inf and DI become
# 0 * inf = NaN where another factor is exactly zero; danger.py clips v and multiplies only
# where every factor is non-zero.
def test_never_nan_for_extreme_finite_velocity():
    assert danger_index(1.0, 1e200, 1.0, TABLE1) == 0.0  # d > d_max
    assert danger_index(0.5, 1e200, 0.0, TABLE1) == 0.0  # zero inertia
    assert math.isfinite(velocity_factor(1e200, TABLE1))
    assert math.isfinite(danger_index(0.5, 1e200, 1e300, TABLE1))


def test_extreme_finite_inputs_raise_no_floating_point_warning():
    """At 1 kHz a warning per tick would flood the log: extreme but finite inputs are clipped
    or capped without any RuntimeWarning (overflow of the product is expected and handled)."""
    d = np.array([-1e300, 0.0, 0.5, 1e300])[:, None]
    v = np.array([-1e300, 0.0, 1e300])[None, :]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fv = velocity_factor(v, TABLE1)
        di = danger_index(d, v, 1e300, TABLE1)
    # f_V = 0 below V_min; f_V(0) = (0.2 / 1.2)^2 = 1/36; f_V(v >= 1e6) = (1e6 + 0.2)^2 / 1.44
    np.testing.assert_allclose(fv, [[0.0, 1.0 / 36.0, (1e6 + 0.2) ** 2 / 1.44]], rtol=1e-12)
    # f_D(0.5) = 0.36: DI = 0.36 / 36 * 1e300 = 1e298 ; beyond D_max or below V_min: 0
    assert di[2, 1] == pytest.approx(1e298, rel=1e-12)
    np.testing.assert_array_equal(di[3], 0.0)
    np.testing.assert_array_equal(di[:, 0], 0.0)
    # at contact, closing fast, with 1e300 kg: 6.4e5 * 6.9e11 * 1e300 overflows: capped
    assert di[0, 2] == di[1, 2] == np.finfo(float).max


def test_overflowing_factor_never_meets_a_zero_one():
    """DI is 0 wherever one factor is 0, even when another factor overflows to inf (where the
    product would be 0 * inf = NaN), and the largest float where all three are non-zero."""
    tiny_floor = TABLE1.replace(d_floor=1e-200)  # f_D(contact) = 0.64 (1e200 - 1.25)^2 = inf
    tiny_i_max = TABLE1.replace(i_max=1e-300)  # f_I(1e10 kg) = 1e310 = inf
    with np.errstate(over="ignore", invalid="ignore"):  # the factors themselves overflow
        assert distance_factor(0.0, tiny_floor) == math.inf
        assert inertia_factor(1e10, tiny_i_max) == math.inf
        # f_D = inf, f_V = 0 (v < V_min)
        assert danger_index(0.0, -1.0, 1.0, tiny_floor) == 0.0
        # f_D = inf, f_I = 0
        assert danger_index(0.0, 1.0, 0.0, tiny_floor) == 0.0
        # f_D = 0 (d > D_max), f_I = inf
        assert danger_index(1.0, 1.0, 1e10, tiny_i_max) == 0.0
        # f_V = 0, f_I = inf
        assert danger_index(0.5, -1.0, 1e10, tiny_i_max) == 0.0
        # all three non-zero, one infinite: capped
        assert danger_index(0.0, 1.0, 1.0, tiny_floor) == np.finfo(float).max
        assert danger_index(0.5, 1.0, 1e10, tiny_i_max) == np.finfo(float).max
        # f_D and f_V finite (6.4e299, 6.9e11) but their product overflows; f_I = 0
        huge_fd = TABLE1.replace(d_floor=1e-150)
        assert danger_index(0.0, 1e6, 0.0, huge_fd) == 0.0
        assert danger_index(0.0, 1e6, 1.0, huge_fd) == np.finfo(float).max


# --------------------------------------------------------------------------- NaN

@pytest.mark.parametrize("func", [distance_factor, velocity_factor, inertia_factor])
@pytest.mark.parametrize("value", [np.nan, [0.5, np.nan], np.array([[np.nan]])])
def test_nan_input_raises(func, value):
    with pytest.raises(ValueError, match="NaN"):
        func(value, TABLE1)


@pytest.mark.parametrize("which", [0, 1, 2])
def test_danger_index_nan_input_raises(which):
    args = [0.5, 0.1, 1.0]
    args[which] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        danger_index(*args, TABLE1)


@pytest.mark.parametrize("which, name", [(0, "distance d"), (1, "approach velocity v"),
                                         (2, "effective inertia")])
def test_danger_index_error_names_the_bad_input(which, name):
    """danger_index takes three inputs: its error starts by saying which one is bad."""
    args = [0.5, 0.1, 1.0]
    args[which] = math.nan
    with pytest.raises(ValueError, match=rf"^{name} contains NaN"):
        danger_index(*args, TABLE1)
    with pytest.raises(ValueError, match=r"^approach velocity v is \+inf"):
        danger_index(0.5, math.inf, 1.0, TABLE1)
    for bad_inertia in (-1.0, math.inf):
        with pytest.raises(ValueError, match=r"^effective inertia must be finite and >= 0"):
            danger_index(0.5, 0.1, bad_inertia, TABLE1)


# --------------------------------------------------------------------------- vectorisation

def test_scalar_in_scalar_out():
    for value in (distance_factor(0.5, TABLE1), velocity_factor(0.1, TABLE1),
                  inertia_factor(2.0, TABLE1), danger_index(0.5, 0.1, 2.0, TABLE1)):
        assert np.ndim(value) == 0
        assert isinstance(value, float)  # np.float64 is a float
    assert np.ndim(distance_factor(np.float64(0.5), TABLE1)) == 0


@SETTINGS
@given(p=params_st,
       d=st.lists(dist_st, min_size=1, max_size=6),
       v=st.lists(vel_st, min_size=1, max_size=5),
       i=inertia_st)
def test_vectorised_matches_scalar(p, d, v, i):
    d_arr = np.array(d)[:, None]
    v_arr = np.array(v)[None, :]
    di = danger_index(d_arr, v_arr, i, p)
    assert isinstance(di, np.ndarray)
    assert di.shape == (len(d), len(v))
    fd = distance_factor(np.array(d), p)
    fv = velocity_factor(np.array(v), p)
    assert fd.shape == (len(d),) and fv.shape == (len(v),)
    for a, dd in enumerate(d):
        assert fd[a] == pytest.approx(distance_factor(dd, p), rel=1e-12, abs=0.0)
        for b, vv in enumerate(v):
            assert di[a, b] == pytest.approx(danger_index(dd, vv, i, p), rel=1e-12, abs=0.0)
            if a == 0:
                assert fv[b] == pytest.approx(velocity_factor(vv, p), rel=1e-12, abs=0.0)


def test_single_precision_inputs_are_computed_in_double():
    """float32 readings (exactly representable values here) give the float64 factors of the
    hand calculation of test_factor_values_by_hand_table1, not float32-rounded ones."""
    d, v, i = np.float32([0.5, 0.25]), np.float32([0.0, 0.5]), np.float32([2.0, 0.5])
    fd, fv, fi = distance_factor(d, TABLE1), velocity_factor(v, TABLE1), inertia_factor(i, TABLE1)
    di = danger_index(d, v, i, TABLE1)
    for value in (fd, fv, fi, di):
        assert value.dtype == np.float64
    # f_D: 0.64 (2 - 1.25)^2 = 0.36, 0.64 (4 - 1.25)^2 = 4.84 ; f_V: (0.2/1.2)^2, (0.7/1.2)^2
    np.testing.assert_allclose(fd, [0.36, 4.84], rtol=1e-14)
    np.testing.assert_allclose(fv, [1.0 / 36.0, 0.49 / 1.44], rtol=1e-14)
    np.testing.assert_allclose(fi, [2.0, 0.5], rtol=0)
    np.testing.assert_allclose(di, [0.36 / 36.0 * 2.0, 4.84 * 0.49 / 1.44 * 0.5], rtol=1e-14)


def test_vectorised_list_input_and_inertia_array():
    i = np.array([0.0, 1.0, 2.0])
    di = danger_index([0.4, 0.4, 0.4], [1.0, 1.0, 1.0], i, TABLE1)
    np.testing.assert_allclose(di, [0.0, 1.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(inertia_factor(i, TABLE1.replace(i_max=2.0)), [0.0, 0.5, 1.0])


# --------------------------------------------------------------------------- DangerParams

GOOD = dict(d_min=0.4, d_max=0.8, v_min=-0.2, v_max=1.0, i_max=1.0, threshold=0.3)


@pytest.mark.parametrize(
    "changes, field",
    [
        (dict(d_min=0.0), "d_min"),
        (dict(d_min=-0.5), "d_min"),
        (dict(d_max=0.4), "d_max"),
        (dict(d_max=0.3), "d_max"),
        (dict(i_max=0.0), "i_max"),
        (dict(i_max=-1.0), "i_max"),
        (dict(threshold=-0.01), "threshold"),
        (dict(d_floor=0.0), "d_floor"),
        (dict(d_floor=0.4), "d_floor"),
    ],
)
def test_params_bad_field_named(changes, field):
    with pytest.raises(ValueError, match=rf"DangerParams\.{field}\b"):
        DangerParams(**{**GOOD, **changes})


@pytest.mark.parametrize("v_min, v_max", [(0.5, 0.2), (1.0, 1.0), (-0.2, -0.3)])
def test_params_v_min_not_below_v_max(v_min, v_max):
    with pytest.raises(ValueError, match=r"DangerParams\.v_m(in|ax)\b") as info:
        DangerParams(**{**GOOD, "v_min": v_min, "v_max": v_max})
    assert "v_min" in str(info.value)


def test_params_v_min_equal_to_v_max_rejected():
    # both negative, so only the v_min < v_max check can refuse it (k_V = 1 / 0^2 otherwise)
    with pytest.raises(ValueError, match=r"DangerParams\.v_max\b"):
        DangerParams(**{**GOOD, "v_min": -0.5, "v_max": -0.5})


@pytest.mark.parametrize("v_min", [0.0, 0.1])
def test_params_v_min_non_negative_mentions_stability(v_min):
    with pytest.raises(ValueError, match=r"DangerParams\.v_min\b") as info:
        DangerParams(**{**GOOD, "v_min": v_min, "v_max": 1.0})
    assert "stability" in str(info.value)


@pytest.mark.parametrize("field", list(GOOD) + ["d_floor"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_params_non_finite_field_named(field, bad):
    with pytest.raises(ValueError, match=rf"DangerParams\.{field}\b"):
        DangerParams(**{**GOOD, field: bad})


@pytest.mark.parametrize("bad", ["0.4", None, True])
def test_params_non_number_rejected(bad):
    with pytest.raises(ValueError, match=r"DangerParams\.d_min\b"):
        DangerParams(**{**GOOD, "d_min": bad})


def test_params_replace_validates_and_is_frozen():
    p = TABLE1.replace(threshold=0.5)
    assert p.threshold == 0.5 and p.d_min == TABLE1.d_min
    with pytest.raises(ValueError, match=r"DangerParams\.d_max"):
        TABLE1.replace(d_max=0.1)
    with pytest.raises(AttributeError):
        TABLE1.d_min = 0.1  # type: ignore[misc]


@SETTINGS
@given(p=danger_params())
def test_generated_params_are_valid_and_roundtrip(p):
    assert p.d_floor < p.d_min < p.d_max
    assert p.v_min < 0 and p.v_min < p.v_max
    assert DangerParams(**{f: getattr(p, f) for f in (
        "d_min", "d_max", "v_min", "v_max", "i_max", "threshold", "d_floor")}) == p
