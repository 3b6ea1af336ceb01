"""The depth camera's model: pinhole intrinsics, the camera pose, stereo depth noise.

Conventions are Drake's (``pydrake.systems.sensors.CameraInfo``, ``RgbdSensor``):

- Camera frame C: origin at the aperture, +Cz forward along the optical axis, +Cx right and +Cy
  down in the image.
- Pinhole projection of a point Q with p_CQ = (x, y, z), z > 0: ``u = f_x x / z + c_x``,
  ``v = f_y y / z + c_y`` [px]; the centre of the pixel in row r, column c is at (u, v) = (c, r).
  ``CameraIntrinsics.FromFov`` matches ``CameraInfo(width, height, fov_y)``: f_x = f_y =
  (height / 2) / tan(fov_y / 2), c_x = width / 2 - 0.5, c_y = height / 2 - 0.5.
- Depth images (``ImageDepth32F``) hold the depth z along Cz in metres (not the range along the
  ray). The renderer reports 0 for a surface nearer than the camera's depth range and +inf for
  one farther (or nothing hit).

Stereo noise (Intel's "Subpixel Linearity Improvement" white paper): a stereo camera measures
the disparity d = f_x b / z [px] (b the baseline), so a disparity error of std sigma_d gives,
to first order,

    sigma_z = z^2 sigma_d / (f_x b).

``apply_stereo_noise`` adds that Gaussian error per pixel, then makes holes (a fraction of the
pixels with no return), then maps every return outside [min_depth_m, max_depth_m] (and the
renderer's 0 / +inf) to 0: after the noise model, 0 is the one "no return" value, as real
stereo drivers report it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from drake_safety.perception.config import StereoNoiseConfig

#: World up (+z_W): the image's up direction is the projection of it (camera_pose).
_UP_W = np.array([0.0, 0.0, 1.0])
#: Used instead of _UP_W when the optical axis is within this angle [rad] of vertical.
_VERTICAL_AXIS_RAD = 1e-6
#: The fallback "up" for a vertical optical axis: the image's top points to +x_W.
_FALLBACK_UP_W = np.array([1.0, 0.0, 0.0])


@dataclasses.dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a camera (Drake's CameraInfo; see the module docstring).

    Attributes:
        width, height: image size [px] (columns, rows).
        fx, fy: focal lengths [px].
        cx, cy: principal point [px] (the centre of pixel (row 0, column 0) is at (0, 0)).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self):
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"CameraIntrinsics.{name} must be a positive integer, "
                                 f"got {value!r}")
            object.__setattr__(self, name, int(value))
        for name in ("fx", "fy", "cx", "cy"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f"CameraIntrinsics.{name} must be finite, got {value!r}")
            object.__setattr__(self, name, value)
        if self.fx <= 0.0 or self.fy <= 0.0:
            raise ValueError(f"CameraIntrinsics focal lengths must be positive, got "
                             f"fx={self.fx}, fy={self.fy}")

    @classmethod
    def FromFov(cls, width: int, height: int, fov_y_deg: float) -> CameraIntrinsics:
        """Square pixels, centred principal point, as ``CameraInfo(width, height, fov_y)``."""
        fov_y = math.radians(float(fov_y_deg))
        if not (0.0 < fov_y < math.pi):
            raise ValueError(f"fov_y_deg must lie in (0, 180), got {fov_y_deg!r}")
        f = 0.5 * float(height) / math.tan(0.5 * fov_y)
        return cls(width=width, height=height, fx=f, fy=f, cx=width / 2.0 - 0.5,
                   cy=height / 2.0 - 0.5)

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width): the shape of the camera's images."""
        return (self.height, self.width)

    def to_camera_info(self):
        """The equivalent ``pydrake.systems.sensors.CameraInfo``."""
        from pydrake.systems.sensors import CameraInfo

        return CameraInfo(self.width, self.height, self.fx, self.fy, self.cx, self.cy)

    def project(self, p_CQ: np.ndarray) -> np.ndarray:
        """(N, 3) points in C (z > 0) -> (N, 2) image coordinates (u, v) [px]."""
        p = np.asarray(p_CQ, dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(p)) or np.any(p[:, 2] <= 0.0):
            raise ValueError("project needs finite points in front of the camera (z > 0)")
        return np.column_stack((self.fx * p[:, 0] / p[:, 2] + self.cx,
                                self.fy * p[:, 1] / p[:, 2] + self.cy))


def _vector3(name: str, value) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return v


def camera_pose(position, look_at) -> RigidTransform:
    """X_WC of a camera at ``position`` looking at ``look_at`` (both in W [m]).

    Cz points from the camera to ``look_at``; Cx = normalize(Cz x up) is horizontal (the image's
    rows are level) and Cy = Cz x Cx points down in the image, with up = +z_W. When the optical
    axis is vertical (looking straight down or up) Cz x z_W vanishes; then up = +x_W is used
    instead, so the image's top edge points to +x_W.
    """
    p_WC = _vector3("camera position", position)
    p_WT = _vector3("camera look_at", look_at)
    forward = p_WT - p_WC
    distance = float(np.linalg.norm(forward))
    if distance < 1e-9:
        raise ValueError(f"camera position and look_at coincide ({p_WC.tolist()})")
    z_C = forward / distance
    right = np.cross(z_C, _UP_W)
    if np.linalg.norm(right) < math.sin(_VERTICAL_AXIS_RAD):
        right = np.cross(z_C, _FALLBACK_UP_W)
    x_C = right / np.linalg.norm(right)
    y_C = np.cross(z_C, x_C)
    return RigidTransform(RotationMatrix(np.column_stack((x_C, y_C, z_C))), p_WC)


def stereo_depth_sigma(z_m, intrinsics: CameraIntrinsics, noise: StereoNoiseConfig):
    """sigma_z = z^2 sigma_d / (f_x b) [m] (the module docstring), elementwise in z."""
    _check_noise(noise)
    return np.square(z_m) * (noise.sigma_disparity_px / (intrinsics.fx * noise.baseline_m))


def _check_noise(noise: StereoNoiseConfig) -> None:
    noise.Validate("stereo noise", "noise")  # its one rule per field (perception/config.py)


def apply_stereo_noise(depth: np.ndarray, intrinsics: CameraIntrinsics,
                       noise: StereoNoiseConfig, frame_index: int, min_depth_m: float,
                       max_depth_m: float) -> np.ndarray:
    """A rendered depth image as a stereo camera would report it (a new float32 (H, W) array).

    Every return z > 0 gets z + sigma_z(z) n, n ~ N(0, 1); then a pixel is a hole with
    probability ``noise.hole_fraction``; then holes, noisy values outside [min_depth_m,
    max_depth_m] and the renderer's 0 (too near) and +inf (too far) all become 0 ("no return").
    The draws come from ``np.random.default_rng([noise.seed, frame_index])`` (first the H x W
    normals, then H x W uniforms for the holes), so a frame is reproducible from (seed, frame).

    Raises:
        ValueError: a NaN or negative input depth (a renderer never makes one), a shape that is
            not the camera's, a bad range or noise parameter, a negative frame_index.
    """
    z = np.asarray(depth)
    if z.ndim == 3 and z.shape[2] == 1:  # Drake's ImageDepth32F.data is (H, W, 1)
        z = z[:, :, 0]
    if z.shape != intrinsics.shape:
        raise ValueError(f"depth image must have shape {intrinsics.shape}, got {z.shape}")
    _check_noise(noise)
    if isinstance(frame_index, bool) or int(frame_index) != frame_index or frame_index < 0:
        raise ValueError(f"frame_index must be an integer >= 0, got {frame_index!r}")
    if not (math.isfinite(min_depth_m) and math.isfinite(max_depth_m)
            and 0.0 < min_depth_m < max_depth_m):
        raise ValueError(f"need 0 < min_depth_m < max_depth_m (finite), got "
                         f"[{min_depth_m!r}, {max_depth_m!r}]")
    z = z.astype(np.float32, copy=False)
    if np.isnan(z).any():
        raise ValueError("depth image contains NaN (a rendered image never does)")
    if (z < 0.0).any():
        raise ValueError("depth image contains negative depths")
    rng = np.random.default_rng([int(noise.seed), int(frame_index)])
    normals = rng.standard_normal(z.shape, dtype=np.float32)
    holes = rng.random(z.shape, dtype=np.float32) < noise.hole_fraction
    returns = np.isfinite(z) & (z > 0.0)
    z_returns = np.where(returns, z, np.float32(0.0))
    gain = np.float32(noise.sigma_disparity_px / (intrinsics.fx * noise.baseline_m))
    measured = z_returns + (z_returns * z_returns * gain) * normals
    keep = returns & ~holes & (measured >= min_depth_m) & (measured <= max_depth_m)
    out = np.where(keep, measured, np.float32(0.0)).astype(np.float32, copy=False)
    return out
