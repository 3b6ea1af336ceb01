"""``drake-safety bench``: how fast the safety system is, measured in one run.

Sections (keys of the JSON ``run_benchmarks`` returns; ``format_table`` prints them):

* ``safety_tick``: everything the safety systems compute in one control tick (the danger
  evaluations at the measured and planned states, at the commanded state while evasive, the
  planner's update), timed as the Simulator calls it: the real diagram (``MakeSafetySimulation``
  with loggers on ``run.LOGGED_PORTS``) runs headless over nominal and evasive phases while
  timing wrappers accumulate ``perf_counter`` time per (subsystem, tick). The wrappers are put
  on the callbacks the systems hand to Drake (output-port calcs, periodic / per-step events):
  those are bound at construction, so the bench patches the ``Declare*`` methods of the
  diagram's Python system classes while it builds the diagram and restores them at once; the
  wrappers time only while the bench runs the simulator. Time is exclusive (a calc that pulls an
  upstream calc is not charged for it), keyed by subsystem name (``SAFETY_SYSTEMS``) and by the
  context time in control periods. ``DangerEvaluation.evaluate`` is also wrapped per instance,
  to count evaluations per tick. Primary scenario crs_two_people, also planar_clear.
* ``closed_loop``: ``SimulateScenario`` (headless, its loggers) against a bare Drake loop of
  the same world and duration (discrete MultibodyPlant + SceneGraph from ``world.AddWorld``,
  PidController with the diagram's gains, gravity compensation when the scenario has it, a
  TrajectorySource of the nominal task trajectory, two loggers), built and timed in this run,
  in pairs back to back: the median of the pairs' ratios (a slow phase of a shared machine
  slows both runs of a pair).
* ``scaling``: three evaluations per tick (measured, planned, commanded with the mass matrix)
  timed directly against obstacle sphere count (CRS arm) and joint count (planar 3, CRS 6,
  generated 12- and 24-joint chains).
* ``distances``: sphere-set distances against SceneGraph's exact signed distances for the CRS
  arm and the two people of crs_two_people (conservativeness and speed: the pair queries and
  the evaluations alternated, each the best of three passes).
* ``startup``: ``python -c`` subprocesses from start to the first simulated tick of crs_fig7.
* ``micro``: the pure-math micro-benchmarks (vectorised against loops).
* ``replanning``: every replan request of a run of ``REPLAN_SCENARIOS``, planned again by each
  planner (planning/planners.py) with several seeds: planning time and success.
* ``floor``: what the 1 kHz path costs before the safety system computes anything: a Python
  LeafSystem that only reads a 12-vector input and writes an 80-vector state each tick
  (periodic discrete update; unrestricted update with an abstract state, as the planner and
  the perception have), and the package's three 1 kHz Python systems wired as in the
  diagram with empty callbacks, per tick of the simulator's wall time; the run's loggers
  (``run.LOGGED_PORTS``' widths at 1 kHz); and one crs_two_people
  evaluation (measured state, 76 obstacle spheres) in a tight loop, whole and its Drake calls
  (SetPositions + CalcMassMatrix) and its compiled kernel call alone (also for planar_clear's
  2 obstacle spheres: the call's fixed cost), to set against ``safety_tick``'s in-simulator
  ``evaluate_mean_us``.
* ``camera``: the depth-camera pipeline's cost per frame (``CAMERA_SCENARIOS`` headless: the
  wall time of each ``CameraPerception`` update, i.e. depth pipeline and tracker, from the
  frame log; since issue #16 the render and the stereo noise are the sensor model's update,
  ``DepthCameraSensor``, and not in it), the spheres it delivers and the run's real-time
  factor.

The machines this runs on are shared and noisy: comparisons are ratios of timings taken back
to back in the same process; nothing here is asserted in the tests.

Modules: one per section (``safety_tick``, ``closed_loop``, ``scaling``, ``distances``,
``startup``, ``micro``, ``replanning``, ``floor``, ``camera``), ``common`` (the scenarios,
``_Settings``, statistics helpers), ``timing`` (the per-tick timer and the patching of the
``Declare*`` methods while the diagram is built), ``suite`` (``run_benchmarks``),
``formatting`` (``format_table``) and ``profiling`` (``profile_scenario``). This package
re-exports the names other code uses (``from drake_safety import bench; bench._bench_floor``).
"""

from drake_safety.bench.camera import _bench_camera
from drake_safety.bench.closed_loop import _bare_loop, _bench_closed_loop, _pid_gains
from drake_safety.bench.common import (
    CAMERA_SCENARIOS,
    CRS_MODEL,
    CRS_SPHERES,
    PLANAR_MODEL,
    PLANAR_SPHERES,
    PRIMARY,
    REPLAN_SCENARIOS,
    SAFETY_SYSTEMS,
    SCENARIOS,
    TRAJOPT_SCENARIOS,
    _Settings,
)
from drake_safety.bench.distances import _bench_distances
from drake_safety.bench.floor import _bench_floor
from drake_safety.bench.formatting import format_table
from drake_safety.bench.micro import _bench_micro, _bench_safety_step
from drake_safety.bench.profiling import profile_scenario
from drake_safety.bench.replanning import _bench_replanning
from drake_safety.bench.safety_tick import _bench_safety_tick
from drake_safety.bench.scaling import _bench_scaling
from drake_safety.bench.startup import _bench_startup
from drake_safety.bench.suite import run_benchmarks

__all__ = [
    "CAMERA_SCENARIOS", "CRS_MODEL", "CRS_SPHERES", "PLANAR_MODEL", "PLANAR_SPHERES", "PRIMARY",
    "REPLAN_SCENARIOS", "SAFETY_SYSTEMS", "SCENARIOS", "TRAJOPT_SCENARIOS", "_Settings",
    "_bare_loop", "_bench_camera", "_bench_closed_loop", "_bench_distances", "_bench_floor",
    "_bench_micro", "_bench_replanning", "_bench_safety_step", "_bench_safety_tick",
    "_bench_scaling", "_bench_startup", "_pid_gains", "format_table", "profile_scenario",
    "run_benchmarks",
]
