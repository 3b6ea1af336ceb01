# crs_fig7 (the paper's experiment, Fig. 7) seen by a depth camera instead of the simulator's
# truth (perception.kind: camera; docs/perception.md). Everything else as crs_fig7.yaml below.
#
# The camera: a RealSense D435-like stereo depth camera (Intel's D435: 50 mm baseline, 87 x 58
# deg depth field of view, depth modes up to 848 x 480 at 90 fps) mounted in front
# of the robot base, 0.45 m to its right (-y) so that the arm reaching for the table hides as
# little of the person as possible, 1.5 m above the floor, facing the person across the table.
# 424 x 240 depth at 30 Hz (a D435 mode); vertical field of view 57 deg: f = 221 px, 88 x 57
# deg (the D435's 87 x 58 deg); baseline 50 mm; disparity noise 0.08 px, so sigma_z = z^2
# sigma_d / (f b) = 16 mm at 1.5 m, 29 mm at 2 m; 1 % holes. Latency 0.09 s from exposure to
# spheres (D415 at 30 fps, librealsense #4955).
#
# stale_timeout_s: the delivered frame is at most latency + 1/fps + one control period old
# (0.09 + 0.0333 + 0.001 = 0.124 s); 0.15 s leaves 26 ms of margin, so a single lost frame
# (0.157 s) already stops the arm.
#
# --- crs_fig7.yaml's notes ---
# The paper's experiment (section IV, Fig. 7, Table 2): a CRS A460 beside a person.
#
# World (world frame W, metres; floor at z = 0): the arm's base on a 0.75 m pedestal at the
# origin, the work table (models/table.sdf, top 0.8 x 1.2 m at z = 0.73) in front of it along
# +x, the person across the table facing the arm. The paper gives no coordinates; these are
# chosen so the run shows what Fig. 7 describes.
#
# The default trajectory moves the arm from upright (q = 0) towards the table in front of the
# person (tool from (0, 0, 1.79) to (0.62, 0, 0.99)) in 4 s. The person steps 0.25 m towards
# the table at t = 1 s and raises his hands towards the arm's goal (t = 1.5-2.7 s); the safety
# system moves the arm upwards and away from him. He lowers his hands at t = 6 s and steps back
# 0.6 m at t = 7 s; the arm then replans and completes its task.
#
# Table 2: D_min 0.6, D_max 1.0, v_min -0.5, v_max 0.5, DI_t 0.3 (I_max = 1 kg as everywhere).
# effective_mass_cap_kg 6: the waist housing's spheres sit on joint 1's axis, where the
# effective mass is infinite and any cap is reached; 6 kg is about the median effective mass of
# the flange over random configurations and directions (4.96 kg; docs/algorithm.md), so a point
# the arm cannot move weighs no more than a typical moving one (the default, the arm's moving
# mass of 18 kg, makes the arm lean back over its base and lower its tool instead).
name: crs_fig7_camera
description: "Fig. 7 seen by a depth camera: depth image -> spheres -> tracks -> the safety system."
robot:
  model_url: package://drake_safety/crs_a460.sdf
  spheres_url: package://drake_safety/crs_a460.spheres.yaml
  initial_q: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
directives:
  - add_model: {name: pedestal, file: package://drake_safety/pedestal.sdf}
  - add_weld: {parent: world, child: pedestal::pedestal_top, X_PC: {translation: [0.0, 0.0, 0.75]}}
  - add_weld: {parent: pedestal::pedestal_top, child: crs_a460::base}
  - add_model: {name: table, file: package://drake_safety/table.sdf}
  - add_weld: {parent: world, child: table::table_top, X_PC: {translation: [0.65, 0.0, 0.73]}}
task:
  waypoints: [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 1.2, 0.8, 0.0, 0.6, 0.0]]
  times: [0.0, 4.0]
people:
  - name: operator
    height: 1.75
    position: [1.55, 0.0]
    heading_deg: 180
    motions:
      - {action: walk, start: 1.0, duration: 1.2, to: [1.3, 0.0], face_deg: 180}
      - {action: raise_hands, start: 1.5, duration: 1.2, target: [0.65, 0.0, 1.05]}
      - {action: lower_hands, start: 6.0, duration: 1.0}
      - {action: step_back, start: 7.0, duration: 1.2, distance: 0.6}
perception:
  kind: camera
  stale_timeout_s: 0.15
  cameras:
    - name: front
      position: [0.15, -0.45, 1.5]
      look_at: [1.3, 0.0, 1.1]
      width: 424
      height: 240
      fov_y_deg: 57.0
      min_depth_m: 0.2
      max_depth_m: 5.0
      fps: 30.0
      noise: {baseline_m: 0.05, sigma_disparity_px: 0.08, hole_fraction: 0.01, seed: 0}
  pipeline:
    latency_s: 0.09
    # Every 2nd row and column (1.4 cm between samples at 1.5 m, fine for 10 cm voxels): a
    # quarter of the points and of the pipeline's cost. A cluster of 8 such samples is the
    # default's 30 pixels at full resolution (a foot seen under the table is about that).
    pixel_stride: 2
    min_cluster_points: 8
  # A person lost from view is kept, grown at 2 m/s, for track_timeout_s; then the output is
  # held (stale: a controlled stop) if he was lost within reach of the arm. 0.3 s bounds the
  # growth to 0.6 m (the default 1 s lets a phantom 2 m larger swallow the arm, and the arm
  # evades it at speed before the stop); these runs are the same with either.
  tracker:
    track_timeout_s: 0.3
safety:
  d_min: 0.6
  d_max: 1.0
  v_min: -0.5
  v_max: 0.5
  threshold: 0.3
  effective_mass_cap_kg: 6.0
# 2 s longer than crs_fig7: the camera's spheres (covering what it cannot see behind the
# visible surface) are nearer than the truth's, so the arm evades farther and its replanned
# path home is longer (the goal is reached at about 14.6 s).
simulation:
  duration_s: 16.0
