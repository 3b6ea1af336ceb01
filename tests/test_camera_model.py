"""camera_model: intrinsics (vs Drake's CameraInfo), camera_pose, the stereo depth noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.sensors import CameraInfo

from drake_safety.perception.camera_model import (
    CameraIntrinsics,
    apply_stereo_noise,
    camera_pose,
    stereo_depth_sigma,
)
from drake_safety.scenario import StereoNoiseConfig

QVGA = CameraIntrinsics.FromFov(320, 240, 58.0)


# --- intrinsics -------------------------------------------------------------------------------

@pytest.mark.parametrize("width, height, fov_y_deg", [(320, 240, 58.0), (848, 480, 42.5),
                                                      (641, 479, 90.0), (16, 9, 1.0)])
def test_from_fov_matches_drake_camera_info(width, height, fov_y_deg):
    mine = CameraIntrinsics.FromFov(width, height, fov_y_deg)
    drake = CameraInfo(width, height, math.radians(fov_y_deg))
    assert (mine.width, mine.height) == (drake.width(), drake.height())
    assert mine.fx == pytest.approx(drake.focal_x(), rel=1e-14)
    assert mine.fy == pytest.approx(drake.focal_y(), rel=1e-14)
    assert mine.cx == pytest.approx(drake.center_x(), rel=1e-14)
    assert mine.cy == pytest.approx(drake.center_y(), rel=1e-14)


def test_from_fov_by_hand():
    # fov_y 90 deg: f = (240 / 2) / tan(45 deg) = 120; principal point at the image centre
    # with pixel (0, 0)'s centre at (0, 0).
    k = CameraIntrinsics.FromFov(320, 240, 90.0)
    assert (k.fx, k.fy, k.cx, k.cy) == pytest.approx((120.0, 120.0, 159.5, 119.5), abs=1e-12)
    assert k.shape == (240, 320)


def test_to_camera_info_round_trip():
    info = CameraIntrinsics(width=64, height=48, fx=50.0, fy=60.0, cx=30.0, cy=20.0) \
        .to_camera_info()
    assert (info.width(), info.height(), info.focal_x(), info.focal_y(), info.center_x(),
            info.center_y()) == (64, 48, 50.0, 60.0, 30.0, 20.0)


def test_project_by_hand():
    k = CameraIntrinsics(width=4, height=3, fx=2.0, fy=4.0, cx=1.5, cy=1.0)
    uv = k.project([[0.0, 0.0, 5.0], [1.0, -0.5, 2.0]])
    np.testing.assert_allclose(uv, [[1.5, 1.0], [2.0 * 1.0 / 2.0 + 1.5, 4.0 * -0.5 / 2.0 + 1.0]])
    with pytest.raises(ValueError, match="z > 0"):
        k.project([[0.0, 0.0, 0.0]])


@pytest.mark.parametrize("kwargs, match", [
    (dict(width=0), "width"), (dict(height=2.5), "height"), (dict(fx=0.0), "focal"),
    (dict(fy=-1.0), "focal"), (dict(cx=float("nan")), "cx"), (dict(width=True), "width"),
])
def test_intrinsics_validation(kwargs, match):
    args = dict(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0) | kwargs
    with pytest.raises(ValueError, match=match):
        CameraIntrinsics(**args)


@pytest.mark.parametrize("fov", [0.0, 180.0, -5.0, float("nan")])
def test_from_fov_rejects_bad_fov(fov):
    with pytest.raises(ValueError, match="fov_y_deg"):
        CameraIntrinsics.FromFov(320, 240, fov)


# --- camera_pose ------------------------------------------------------------------------------

def _axes(X_WC):
    R = X_WC.rotation().matrix()
    return R[:, 0], R[:, 1], R[:, 2]


def test_camera_pose_by_hand_horizontal():
    # At (2, 0, 1) looking at (0, 0, 1): forward -x_W; right = forward x up = -x_W x z_W = +y_W;
    # down = -z_W.
    X_WC = camera_pose([2.0, 0.0, 1.0], [0.0, 0.0, 1.0])
    x_C, y_C, z_C = _axes(X_WC)
    np.testing.assert_allclose(z_C, [-1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(x_C, [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(y_C, [0.0, 0.0, -1.0], atol=1e-15)
    np.testing.assert_allclose(X_WC.translation(), [2.0, 0.0, 1.0])


def test_camera_pose_by_hand_tilted():
    # At (0, 0, 1) looking at (1, 0, 0): forward (1, 0, -1)/sqrt2, right = -y_W, and
    # down = forward x right = (-1, 0, -1)/sqrt2 (down and back: the image's down direction).
    x_C, y_C, z_C = _axes(camera_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]))
    s = 1.0 / math.sqrt(2.0)
    np.testing.assert_allclose(z_C, [s, 0.0, -s], atol=1e-15)
    np.testing.assert_allclose(x_C, [0.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(y_C, [-s, 0.0, -s], atol=1e-15)


def test_camera_pose_properties_random():
    rng = np.random.default_rng(3)
    for _ in range(50):
        position, look_at = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        X_WC = camera_pose(position, look_at)
        R = X_WC.rotation().matrix()
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        x_C, y_C, _ = _axes(X_WC)
        assert abs(x_C[2]) < 1e-12  # image rows are level
        assert y_C[2] < 0.0  # image down has a downward component
        # look_at lies on the optical axis: it projects onto the principal point.
        p_CT = X_WC.inverse().multiply(look_at)
        np.testing.assert_allclose(p_CT[:2], [0.0, 0.0], atol=1e-12)
        assert p_CT[2] == pytest.approx(np.linalg.norm(look_at - position))
        np.testing.assert_allclose(QVGA.project(p_CT[None])[0], [QVGA.cx, QVGA.cy], atol=1e-9)


def test_camera_pose_straight_down_fallback_is_the_limit_of_tilting_to_plus_x():
    x_C, y_C, z_C = _axes(camera_pose([0.0, 0.0, 3.0], [0.0, 0.0, 0.0]))
    np.testing.assert_allclose(z_C, [0.0, 0.0, -1.0], atol=1e-15)
    np.testing.assert_allclose(y_C, [-1.0, 0.0, 0.0], atol=1e-15)  # image top points to +x_W
    np.testing.assert_allclose(x_C, [0.0, -1.0, 0.0], atol=1e-15)
    tilted = camera_pose([0.0, 0.0, 3.0], [1e-3, 0.0, 0.0]).rotation().matrix()
    np.testing.assert_allclose(tilted, np.column_stack((x_C, y_C, z_C)), atol=1e-3)
    x_up, y_up, z_up = _axes(camera_pose([0.0, 0.0, 0.0], [0.0, 0.0, 2.0]))
    np.testing.assert_allclose(z_up, [0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(np.cross(x_up, y_up), z_up, atol=1e-15)


def test_camera_pose_rejects_bad_input():
    with pytest.raises(ValueError, match="coincide"):
        camera_pose([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="position"):
        camera_pose([1.0, float("nan"), 3.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="look_at"):
        camera_pose([1.0, 2.0, 3.0], [0.0, 0.0])


# --- stereo noise -----------------------------------------------------------------------------

def test_stereo_sigma_reference_example():
    # A RealSense D435 at 848 px across its 87 deg field of view: f = 424 / tan(43.5 deg) = 447 px;
    # baseline b = 50 mm; sigma_d = 0.08 px (assumed). Z = f b / d, so sigma_z = z^2 sigma_d / (f b)
    # (Intel, "Subpixel Linearity Improvement for Intel RealSense Depth Cameras"): ~14 mm at 2 m.
    k = CameraIntrinsics(width=848, height=480, fx=447.0, fy=447.0, cx=423.5, cy=239.5)
    noise = StereoNoiseConfig(baseline_m=0.05, sigma_disparity_px=0.08)
    assert stereo_depth_sigma(2.0, k, noise) == pytest.approx(4.0 * 0.08 / (447.0 * 0.05))
    assert stereo_depth_sigma(2.0, k, noise) == pytest.approx(0.0143, abs=1e-4)


@pytest.mark.parametrize("z", [1.0, 3.0])
def test_noise_std_matches_the_formula(z):
    noise = StereoNoiseConfig(baseline_m=0.05, sigma_disparity_px=0.08, hole_fraction=0.0,
                              seed=7)
    depth = np.full(QVGA.shape, z, dtype=np.float32)
    noisy = apply_stereo_noise(depth, QVGA, noise, 0, 0.1, 10.0).astype(float)
    assert np.all(noisy > 0.0)
    expected = z * z * 0.08 / (QVGA.fx * 0.05)  # 4.6e-3 m at 1 m, 4.2e-2 m at 3 m
    error = noisy - z
    n = error.size
    assert error.std() == pytest.approx(expected, rel=0.02)  # sampling error 1/sqrt(2n) = 0.3 %
    assert abs(error.mean()) < 5.0 * expected / math.sqrt(n)


def test_hole_fraction_and_range():
    noise = StereoNoiseConfig(sigma_disparity_px=0.0, hole_fraction=0.1, seed=1)
    depth = np.full(QVGA.shape, 2.0, dtype=np.float32)
    out = apply_stereo_noise(depth, QVGA, noise, 5, 0.2, 5.0)
    holes = float(np.mean(out == 0.0))
    assert holes == pytest.approx(0.1, abs=4.0 * math.sqrt(0.1 * 0.9 / out.size))
    np.testing.assert_array_equal(np.unique(out), [0.0, 2.0])  # no noise: unchanged or a hole


def test_out_of_range_and_renderer_codes_become_zero():
    noise = StereoNoiseConfig(sigma_disparity_px=0.0, hole_fraction=0.0)
    k = CameraIntrinsics(width=6, height=1, fx=100.0, fy=100.0, cx=2.5, cy=0.0)
    depth = np.array([[0.0, np.inf, 0.1, 0.2, 5.0, 5.5]], dtype=np.float32)
    out = apply_stereo_noise(depth, k, noise, 0, 0.2, 5.0)
    np.testing.assert_array_equal(out, np.array([[0.0, 0.0, 0.0, 0.2, 5.0, 0.0]], np.float32))
    assert out.dtype == np.float32 and np.all(np.isfinite(out))


def test_noise_pushes_returns_out_of_range():
    # At z = max_depth, half of the noisy returns exceed the range and become 0.
    noise = StereoNoiseConfig(sigma_disparity_px=0.1, hole_fraction=0.0, seed=3)
    depth = np.full(QVGA.shape, 5.0, dtype=np.float32)
    out = apply_stereo_noise(depth, QVGA, noise, 0, 0.2, 5.0)
    assert np.mean(out == 0.0) == pytest.approx(0.5, abs=0.01)
    assert out.max() <= 5.0


def test_noise_is_deterministic_per_seed_and_frame():
    noise = StereoNoiseConfig(seed=11)
    depth = np.full(QVGA.shape, 2.0, dtype=np.float32)
    before = depth.copy()
    a = apply_stereo_noise(depth, QVGA, noise, 4, 0.2, 5.0)
    b = apply_stereo_noise(depth, QVGA, noise, 4, 0.2, 5.0)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(depth, before)  # input untouched
    assert not np.array_equal(a, apply_stereo_noise(depth, QVGA, noise, 5, 0.2, 5.0))
    assert not np.array_equal(a, apply_stereo_noise(depth, QVGA, StereoNoiseConfig(seed=12), 4,
                                                    0.2, 5.0))
    # The draws are np.random.default_rng([seed, frame]): normals first, then hole uniforms.
    rng = np.random.default_rng([11, 4])
    n = rng.standard_normal(QVGA.shape, dtype=np.float32)
    holes = rng.random(QVGA.shape, dtype=np.float32) < noise.hole_fraction
    sigma = np.float32(4.0 * noise.sigma_disparity_px / (QVGA.fx * noise.baseline_m))
    expected = np.where(holes, 0.0, np.float32(2.0) + sigma * n)
    np.testing.assert_allclose(a, expected, rtol=1e-6)


def test_noise_accepts_drake_image_layout():
    noise = StereoNoiseConfig()
    depth = np.full(QVGA.shape + (1,), 2.0, dtype=np.float32)
    out = apply_stereo_noise(depth, QVGA, noise, 0, 0.2, 5.0)
    assert out.shape == QVGA.shape
    np.testing.assert_array_equal(out, apply_stereo_noise(depth[:, :, 0], QVGA, noise, 0, 0.2,
                                                          5.0))


@pytest.mark.parametrize("depth, noise, frame, lo, hi, match", [
    (np.full((240, 320), np.nan), StereoNoiseConfig(), 0, 0.2, 5.0, "NaN"),
    (np.full((240, 320), -1.0), StereoNoiseConfig(), 0, 0.2, 5.0, "negative"),
    (np.ones((240, 321)), StereoNoiseConfig(), 0, 0.2, 5.0, "shape"),
    (np.ones((240, 320)), StereoNoiseConfig(baseline_m=0.0), 0, 0.2, 5.0, "baseline"),
    (np.ones((240, 320)), StereoNoiseConfig(sigma_disparity_px=-1.0), 0, 0.2, 5.0, "sigma"),
    (np.ones((240, 320)), StereoNoiseConfig(hole_fraction=1.5), 0, 0.2, 5.0, "hole"),
    (np.ones((240, 320)), StereoNoiseConfig(seed=-1), 0, 0.2, 5.0, "seed"),
    (np.ones((240, 320)), StereoNoiseConfig(), -1, 0.2, 5.0, "frame_index"),
    (np.ones((240, 320)), StereoNoiseConfig(), 0, 5.0, 0.2, "min_depth"),
    (np.ones((240, 320)), StereoNoiseConfig(), 0, 0.2, float("inf"), "min_depth"),
])
def test_noise_rejects_bad_input(depth, noise, frame, lo, hi, match):
    with pytest.raises(ValueError, match=match):
        apply_stereo_noise(depth, QVGA, noise, frame, lo, hi)
