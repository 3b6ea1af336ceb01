# Paper Fig. 5: the robot clears the obstacles.
# Trajectory [0,0,0] -> [pi/2,0,0]; obstacles of radius 0.2 m (Table 1 parameters).
# The arm rotates in the x-z plane about the shoulder at the origin (links 0.4 m, reach 1.2 m).
# The higher obstacle is stationary; the lower one moves 0.5 m up from rest, stopping halfway
# through the run.
name: planar_clear
description: "Fig. 5: higher obstacle stationary, lower one rises 0.5 m; the arm clears both."
task:
  waypoints: [[0.0, 0.0, 0.0], [1.5707963267948966, 0.0, 0.0]]
  times: [0.0, 4.0]
humans:
  - name: upper
    radius: 0.2
    positions: [[0.9, 0.0, 0.75]]
    times: [0.0]
  - name: lower
    radius: 0.2
    positions: [[0.7, 0.0, -0.75], [0.7, 0.0, -0.25]]
    times: [0.0, 4.0]
simulation:
  duration_s: 8.0
