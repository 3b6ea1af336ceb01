# A person crosses the arm's path while it moves, then leaves.
# The task is the paper's ([0,0,0] -> [pi/2,0,0] in 4 s). The person's torso is a capsule of
# radius 0.2 m and 0.6 m long across the arm's plane (axis y). It walks in from (1.5, 0, 1.4),
# outside the arm's reach, to (0.7, 0, 0.7), right in the arm's sweep, by t = 1.5 s, stands
# there until t = 2.5 s and walks back out by t = 4 s. The arm evades; once the way is free
# (every DI below DI_t with the arm at rest for the hold time) it asks for a new plan and
# completes the task.
name: planar_pass
description: "A person steps into the arm's path and leaves; the arm evades, replans, finishes."
task:
  waypoints: [[0.0, 0.0, 0.0], [1.5707963267948966, 0.0, 0.0]]
  times: [0.0, 4.0]
  replan_speed_rad_s: 1.0
obstacles:
  - name: person
    shape: capsule
    radius: 0.2
    length: 0.6
    axis: [0.0, 1.0, 0.0]
    positions: [[1.5, 0.0, 1.4], [0.7, 0.0, 0.7], [0.7, 0.0, 0.7], [1.5, 0.0, 1.4]]
    times: [0.0, 1.5, 2.5, 4.0]
simulation:
  duration_s: 9.0
controller:  # the planar arm's gains (kd dt / M_jj well below 0.5 on every joint)
  kp: [400.0, 250.0, 100.0]
  ki: [0.0, 0.0, 0.0]
  kd: [40.0, 25.0, 10.0]
visualization:
  show_grid: false  # the arm and the obstacles reach below z = 0
