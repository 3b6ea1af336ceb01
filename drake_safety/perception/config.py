"""The perception configs (``perception:`` of a scenario) and their validation.

``PerceptionConfig`` is what ``SpherePerception`` (kind "truth") and ``CameraPerception`` (kind
"camera") read; its cameras, pipeline and tracker are ``DepthCameraConfig`` (with its
``StereoNoiseConfig``), ``CameraPipelineConfig`` and ``TrackerConfig``. Each validates its own
fields in its ``Validate(where, path)``, one rule per field: scenario.py calls them when it
loads a file, and the systems and functions that take one of these configs call the same
method (never a check of their own), so a rule is stated once.
"""

import dataclasses
import math
from dataclasses import field

from drake_safety.validation import finite, join, require

#: ``perception.kind``: samples of the simulator's spheres, or depth cameras -> spheres.
PERCEPTION_KINDS = ("truth", "camera")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


@dataclasses.dataclass
class StereoNoiseConfig:
    """Depth noise of a stereo camera (docs/perception.md).

    Depth z = f b / d from the disparity d [px], so a disparity error of std sigma_d gives
    sigma_z = z^2 sigma_d / (f b), f the focal length in pixels (from the field of view).
    """

    #: Stereo baseline b [m] (RealSense D435: 0.050).
    baseline_m: float = 0.05
    #: Disparity noise std sigma_d [px] (0.08 px gives ~14 mm at 2 m for f = 447 px).
    sigma_disparity_px: float = 0.08
    #: Fraction of pixels with no return (depth 0), drawn independently per frame.
    hole_fraction: float = 0.01
    #: Seed of the noise and holes (frame k uses np.random.default_rng([seed, k])).
    seed: int = 0

    def Validate(self, where: str = "<config>", path: str = "noise"):
        """Raises ScenarioError naming ``where`` and the field (``path.baseline_m``, ...)."""
        require(finite([self.baseline_m]) and self.baseline_m > 0, where,
                join(path, "baseline_m"), f"must be > 0, got {self.baseline_m}")
        require(finite([self.sigma_disparity_px]) and self.sigma_disparity_px >= 0, where,
                join(path, "sigma_disparity_px"), f"must be >= 0, got {self.sigma_disparity_px}")
        # [0, 1): a noise model of a working camera; a camera with no return at all is a fault,
        # injected with perception.zero_frames (or dropouts), not noise.
        require(finite([self.hole_fraction]) and 0 <= self.hole_fraction < 1, where,
                join(path, "hole_fraction"), f"must be in [0, 1), got {self.hole_fraction}")
        require(_is_int(self.seed) and self.seed >= 0, where, join(path, "seed"),
                f"must be an integer >= 0, got {self.seed}")


@dataclasses.dataclass
class DepthCameraConfig:
    """One depth camera (a Drake ``RgbdSensor``, VTK renderer) for ``perception.kind: camera``."""

    name: str = "camera"
    #: Camera position in the world frame W [m] and the point it looks at [m].
    position: list[float] = field(default_factory=lambda: [1.6, 0.0, 1.2])
    look_at: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.6])
    width: int = 320
    height: int = 240
    #: Vertical field of view [deg].
    fov_y_deg: float = 58.0
    #: Depth range [m]: nearer or farther returns are "no return".
    min_depth_m: float = 0.2
    max_depth_m: float = 5.0
    fps: float = 30.0
    noise: StereoNoiseConfig = field(default_factory=StereoNoiseConfig)

    def Validate(self, where: str = "<config>", path: str = "camera"):
        """The camera's own fields (its name's uniqueness is the list's: ``ValidateCameras``)."""
        for name in ("position", "look_at"):
            v = getattr(self, name)
            require(len(v) == 3 and finite(v), where, join(path, name),
                    "must be a finite 3-vector")
        require(math.dist(self.position, self.look_at) > 1e-6, where, join(path, "look_at"),
                "must differ from the position (it sets the viewing direction)")
        for name in ("width", "height"):
            v = getattr(self, name)
            require(_is_int(v) and v >= 8, where, join(path, name),
                    f"must be >= 8 pixels, got {v}")
        require(finite([self.fov_y_deg]) and 0 < self.fov_y_deg < 180, where,
                join(path, "fov_y_deg"), f"must be in (0, 180) degrees, got {self.fov_y_deg}")
        require(finite([self.min_depth_m]) and self.min_depth_m > 0, where,
                join(path, "min_depth_m"), f"must be > 0, got {self.min_depth_m}")
        require(finite([self.max_depth_m]) and self.max_depth_m > self.min_depth_m, where,
                join(path, "max_depth_m"),
                f"must be finite and > min_depth_m ({self.min_depth_m}), got {self.max_depth_m}")
        require(finite([self.fps]) and self.fps > 0, where, join(path, "fps"),
                f"must be > 0, got {self.fps}")
        self.noise.Validate(where, join(path, "noise"))


@dataclasses.dataclass
class CameraPipelineConfig:
    """Depth image -> spheres (perception/pipeline.py)."""

    #: Time from exposure to spheres at the safety system (exposure + processing + link) [s].
    latency_s: float = 0.09
    #: Frames rendered without people for the background model, before t = 0.
    background_frames: int = 5
    #: A pixel is foreground if it is nearer than the background by more than this [m].
    background_tolerance_m: float = 0.05
    #: Robot points removed inside the robot's spheres (at the measured state) grown by this [m].
    robot_margin_m: float = 0.05
    #: Voxel edge for clustering and the enveloping spheres [m].
    voxel_size_m: float = 0.1
    #: Clusters with fewer points are noise.
    min_cluster_points: int = 30
    #: Depth assumed behind the visible surface (the side the camera cannot see) [m].
    unseen_depth_m: float = 0.15
    #: Extra radius for the depth noise and the voxel's own extent [m].
    radius_margin_m: float = 0.02
    #: Every k-th pixel (rows and columns) is used.
    pixel_stride: int = 1
    #: Merge the voxel spheres that lie behind one another along the camera ray into one
    #: conservative sphere per run (fewer spheres, a larger envelope).
    merge_along_rays: bool = True
    #: A frame with a smaller share of valid returns is "empty" (no data: a covered lens, IR
    #: wash-out); the CRS camera scenes have 0.22-0.35.
    min_valid_fraction: float = 0.02
    #: What the camera cannot see is not free space: beyond the view, everything within this
    #: of a cluster's points at the image's edge or the depth range's end is covered by
    #: spheres [m] (perception/pipeline.py step 7). 0.55: ISO 13857's distance for reaching
    #: around an edge with the arm free from the elbow; 0.85 from the shoulder. 0: no cover.
    border_reach_m: float = 0.55
    #: A sampled pixel within this many pixels of the image's edge (at least pixel_stride:
    #: the outermost sampled row and column) is at the edge (step 7).
    border_band_px: int = 1

    def Validate(self, where: str = "<config>", path: str = "pipeline"):
        for name, low, strict in (("latency_s", 0, False), ("background_frames", 1, False),
                                  ("background_tolerance_m", 0, True),
                                  ("robot_margin_m", 0, False), ("voxel_size_m", 0, True),
                                  ("min_cluster_points", 1, False), ("unseen_depth_m", 0, False),
                                  ("radius_margin_m", 0, False), ("pixel_stride", 1, False)):
            v = getattr(self, name)
            integer = low == 1  # the counts (frames, points, pixels)
            require(finite([v]) and (v > low if strict else v >= low)
                    and (not integer or _is_int(v)), where, join(path, name),
                    f"must be {'an integer ' if integer else ''}{'>' if strict else '>='} "
                    f"{low}, got {v}")
        require(isinstance(self.merge_along_rays, bool), where, join(path, "merge_along_rays"),
                f"must be true or false, got {self.merge_along_rays!r}")
        require(finite([self.min_valid_fraction]) and 0 <= self.min_valid_fraction < 1, where,
                join(path, "min_valid_fraction"),
                f"must be in [0, 1), got {self.min_valid_fraction}")
        require(finite([self.border_reach_m]) and self.border_reach_m >= 0, where,
                join(path, "border_reach_m"),
                f"must be finite and >= 0 (0: no growth at the image's edge), got "
                f"{self.border_reach_m}")
        require(_is_int(self.border_band_px) and self.border_band_px >= 1, where,
                join(path, "border_band_px"),
                f"must be an integer >= 1 (pixels), got {self.border_band_px}")


@dataclasses.dataclass
class TrackerConfig:
    """Data association and velocities across frames (perception/tracker.py)."""

    #: Constant-velocity Kalman filter: white-acceleration spectral density [m^2/s^3].
    process_noise: float = 4.0
    #: Measurement noise std of a track's position [m].
    measurement_noise_m: float = 0.02
    #: A measurement farther than this from a track's prediction starts a new track [m].
    gate_m: float = 0.4
    #: A track unseen for longer than this is dropped, and a person lost this long is a
    #: fault (controlled stop) [s].
    track_timeout_s: float = 1.0
    #: A track unseen for a while is kept, grown by this speed times the time unseen [m/s]
    #: (ISO 13855: 1.6 m/s walking, 2.0 m/s hand).
    unseen_growth_m_s: float = 2.0

    def Validate(self, where: str = "<config>", path: str = "tracker"):
        for name, strict in (("process_noise", True), ("measurement_noise_m", True),
                             ("gate_m", True), ("track_timeout_s", True),
                             ("unseen_growth_m_s", False)):
            v = getattr(self, name)
            require(finite([v]) and (v > 0 if strict else v >= 0), where, join(path, name),
                    f"must be {'>' if strict else '>='} 0, got {v}")


@dataclasses.dataclass
class PerceptionConfig:
    """What the robot sees of the obstacles (``SpherePerception`` or the camera pipeline)."""

    #: "truth": samples of the simulator's spheres; "camera": depth camera(s) -> spheres.
    kind: str = "truth"
    rate_hz: float = 1000.0
    latency_s: float = 0.0
    noise_std_m: float = 0.0
    #: Time constant of a first-order low-pass on the differenced velocities [s] (0 = none).
    #: Differencing amplifies noise (std sqrt(2) noise_std_m rate_hz), so set it with noise.
    velocity_filter_s: float = 0.0
    radius_inflation_m: float = 0.0
    seed: int = 0
    #: Perception older than this (measured against the control clock) is a fault [s].
    stale_timeout_s: float = 0.05
    #: Fault injection: [start, end] time windows [s] in which perception delivers nothing
    #: new (the robot's view goes stale), e.g. [[2.0, 2.5]].
    dropouts: list[list[float]] = field(default_factory=list)
    #: Fault injection: each sample (frame) is lost with this probability (seeded by ``seed``).
    drop_probability: float = 0.0
    #: Fault injection: [start, end] windows in which the sensor repeats its last sample
    #: (a frozen camera: same content, same stamp).
    frozen: list[list[float]] = field(default_factory=list)
    #: Fault injection: [start, end] windows of NaN/inf data (camera: NaN/inf depth).
    invalid: list[list[float]] = field(default_factory=list)
    #: Fault injection: [start, end] windows of all-zero depth frames (kind "camera" only: an
    #: error for "truth").
    zero_frames: list[list[float]] = field(default_factory=list)
    #: Fault injection: [start, end, extra_s] windows with extra latency extra_s [s].
    latency_spikes: list[list[float]] = field(default_factory=list)
    cameras: list[DepthCameraConfig] = field(default_factory=list)
    pipeline: CameraPipelineConfig = field(default_factory=CameraPipelineConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)

    def Validate(self, where: str = "<config>", path: str = "perception",
                 control_period: float = 0.0):
        """Every field of ``perception``, its cameras, pipeline and tracker.

        Args:
            where: the file (or the system checking the config it was handed).
            path: the config's place in the scenario.
            control_period: the consumer's update period [s] (``simulation.control_period``):
                a camera frame is up to a control period older when the planner reads it.
        """
        for name, strict in (("rate_hz", True), ("latency_s", False), ("noise_std_m", False),
                             ("velocity_filter_s", False), ("radius_inflation_m", False),
                             ("stale_timeout_s", True)):
            v = getattr(self, name)
            require(finite([v]) and (v > 0 if strict else v >= 0), where, join(path, name),
                    f"must be {'>' if strict else '>='} 0, got {v}")
        require(_is_int(self.seed) and self.seed >= 0, where, join(path, "seed"),
                f"must be an integer >= 0, got {self.seed}")
        require(self.kind in PERCEPTION_KINDS, where, join(path, "kind"),
                f"must be 'truth' or 'camera', got {self.kind!r}")
        # [0, 1]: 1 loses every frame, a dead sensor from the start: a valid fault test (the
        # output is stale from t = 0, so the arm must never move: a controlled stop).
        require(finite([self.drop_probability]) and 0.0 <= self.drop_probability <= 1.0, where,
                join(path, "drop_probability"),
                f"must be in [0, 1] (1: every frame lost), got {self.drop_probability}")
        for name in ("dropouts", "frozen", "invalid", "zero_frames"):
            for k, w in enumerate(getattr(self, name)):
                require(len(w) == 2 and finite(w) and w[1] > w[0], where,
                        f"{join(path, name)}[{k}]",
                        f"must be [start, end] with end > start, got {w}")
        for k, w in enumerate(self.latency_spikes):
            require(len(w) == 3 and finite(w) and w[1] > w[0] and w[2] >= 0, where,
                    f"{join(path, 'latency_spikes')}[{k}]",
                    f"must be [start, end, extra_s] with end > start and extra_s >= 0, got {w}")
        require(not self.zero_frames or self.kind == "camera", where, join(path, "zero_frames"),
                f"are all-zero depth frames: they apply to {join(path, 'kind')} 'camera' only")
        require(self.stale_timeout_s > self.latency_s + 1.0 / self.rate_hz, where,
                join(path, "stale_timeout_s"),
                "must exceed latency_s + 1/rate_hz, or every measurement would be stale")
        cameras = join(path, "cameras")
        camera = self.kind == "camera"
        require(not camera or len(self.cameras) >= 1, where, cameras,
                f"needs at least one camera for {join(path, 'kind')} 'camera'")
        ValidateCameras(self.cameras, where, cameras)
        for k, c in enumerate(self.cameras[1:] if camera else (), 1):
            require(c.fps == self.cameras[0].fps, where, f"{cameras}[{k}].fps",
                    f"must equal {cameras}[0].fps ({self.cameras[0].fps}): the cameras share "
                    f"one fps (CameraPerception takes every camera's frame at one tick), got "
                    f"{c.fps}")
        self.pipeline.Validate(where, join(path, "pipeline"))
        self.tracker.Validate(where, join(path, "tracker"))
        if camera:
            slowest = min(c.fps for c in self.cameras)
            oldest = self.pipeline.latency_s + 1.0 / slowest + control_period  # fresh data's age
            require(self.stale_timeout_s > oldest + 1e-9, where, join(path, "stale_timeout_s"),
                    f"must exceed {join(path, 'pipeline.latency_s')} + 1/fps of the slowest "
                    f"camera + the control period ({oldest:.4g} s), or a healthy camera's "
                    f"frames would be stale")


def ValidateCameras(cameras, where: str = "<config>", path: str = "perception.cameras"):
    """Each camera's fields, and unique non-empty names (``AddDepthCameras`` names its
    sensors ``camera_<name>``)."""
    names = [c.name for c in cameras]
    for k, c in enumerate(cameras):
        require(isinstance(c.name, str) and bool(c.name) and c.name not in names[:k], where,
                f"{path}[{k}].name", f"must be a unique non-empty name, got {c.name!r}")
        c.Validate(where, f"{path}[{k}]")
