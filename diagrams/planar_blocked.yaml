# Paper Fig. 6: the robot cannot clear the obstacles (Table 1 parameters).
# Same task as planar_clear ([0,0,0] -> [pi/2,0,0] in 4 s). The higher obstacle, stationary at
# (1.0, 0, 0.6), sits right above the arm's outer links and blocks joint 1's escape upwards;
# the lower one rises 0.5 m from rest at (1.0, 0, -0.7) to (1.0, 0, -0.2), stopping at t = 4 s.
# The arm is squeezed between them: it settles where the danger indices of the two obstacles
# balance (eq 8), without oscillating, and holds there: the "safest" stable trajectory.
name: planar_blocked
description: "Fig. 6: the upper obstacle blocks joint 1; the arm settles between the two."
task:
  waypoints: [[0.0, 0.0, 0.0], [1.5707963267948966, 0.0, 0.0]]
  times: [0.0, 4.0]
obstacles:
  - name: upper
    radius: 0.2
    positions: [[1.0, 0.0, 0.6]]
    times: [0.0]
  - name: lower
    radius: 0.2
    positions: [[1.0, 0.0, -0.7], [1.0, 0.0, -0.2]]
    times: [0.0, 4.0]
simulation:
  duration_s: 8.0
controller:  # the planar arm's gains (kd dt / M_jj well below 0.5 on every joint)
  kp: [400.0, 250.0, 100.0]
  ki: [0.0, 0.0, 0.0]
  kd: [40.0, 25.0, 10.0]
visualization:
  show_grid: false  # the arm and the obstacles reach below z = 0
