# Paper Fig. 5: the robot clears the obstacles (Table 1 parameters).
# Trajectory [0,0,0] (stretched out along +x) -> [pi/2,0,0] (upright) in 4 s. The arm turns in
# the x-z plane about the shoulder at the origin (links 0.4 m: reach 1.2 m). Obstacles of
# radius 0.2 m (centres in metres, world frame):
#   upper: stationary at (0.9, 0, 1.0), in the way of the rising arm's outer links;
#   lower: starts at rest at (0.8, 0, -0.6) and moves 0.5 m up to (0.8, 0, -0.1), stopping
#          at t = 4 s.
# The arm evades both, staying further from the lower, approaching obstacle (its velocity
# factor is higher). Once it is calm the replanner finds a way to the goal that folds the outer
# links under the upper obstacle (RRT-Connect, each step checked with the danger index), and
# the arm reaches its goal (summary.json: goal_reached, replans_executed).
name: planar_clear
description: "Fig. 5: higher obstacle stationary, lower one rises 0.5 m; the arm clears both."
task:
  waypoints: [[0.0, 0.0, 0.0], [1.5707963267948966, 0.0, 0.0]]
  times: [0.0, 4.0]
obstacles:
  - name: upper
    radius: 0.2
    positions: [[0.9, 0.0, 1.0]]
    times: [0.0]
  - name: lower
    radius: 0.2
    positions: [[0.8, 0.0, -0.6], [0.8, 0.0, -0.1]]
    times: [0.0, 4.0]
simulation:
  duration_s: 16.0
controller:  # the planar arm's gains (kd dt / M_jj well below 0.5 on every joint)
  kp: [400.0, 250.0, 100.0]
  ki: [0.0, 0.0, 0.0]
  kd: [40.0, 25.0, 10.0]
visualization:
  show_grid: false  # the arm and the obstacles reach below z = 0
