# A person steps into the arm's way and out again within 2.5 s, waits beside it, then leaves
# (Table 2's parameters, as crs_fig7.yaml states them: D_min 0.6, D_max 1.0, v_min -0.5,
# v_max 0.5, DI_t 0.3). The task is the paper's ([0,0,0] -> [pi/2,0,0] in 4 s). The person's
# torso is a capsule of radius 0.2 m and 0.6 m long across the arm's plane (axis y): from
# (1.5, 0, 1.4), just outside the arm's reach, it steps to (0.7, 0, 0.7), right in the arm's
# sweep, by t = 1 s, stands there for 0.5 s and is out of the way by t = 2.5 s, low beside the
# arm's start at (1.6, 0, 0.4) (within D_max of the arm). At t = 5 s it walks off to
# (2.6, 0, 0), beyond D_max of anything the arm can reach, by t = 6 s.
# The arm evades, asks for a way to the goal once calm (the person still moving out: a straight
# plan), evades again when he stops beside it, and asks again at about 4.1 s: with him beside
# the start, the way found is a detour the other way round (q1 down to about -1.7 rad, q2 up
# to about 1.7 rad), still running after he has gone. docs/planning.md ("The way back"): the
# detour timed by Toppra, and a shortcut asked for from the running plan once he has gone.
name: planar_step_in_out
description: "A person steps into the arm's way and out within 2.5 s, waits beside it and leaves (Table 2); the arm takes the short way back once he has gone."
task:
  waypoints: [[0.0, 0.0, 0.0], [1.5707963267948966, 0.0, 0.0]]
  times: [0.0, 4.0]
obstacles:
  - name: person
    shape: capsule
    radius: 0.2
    length: 0.6
    axis: [0.0, 1.0, 0.0]
    positions: [[1.5, 0.0, 1.4], [0.7, 0.0, 0.7], [0.7, 0.0, 0.7], [1.6, 0.0, 0.4],
                [1.6, 0.0, 0.4], [2.6, 0.0, 0.0]]
    times: [0.0, 1.0, 1.5, 2.5, 5.0, 6.0]
safety:
  d_min: 0.6
  d_max: 1.0
  v_min: -0.5
  v_max: 0.5
  threshold: 0.3
simulation:
  duration_s: 25.0
controller:  # the planar arm's gains (kd dt / M_jj well below 0.5 on every joint)
  kp: [400.0, 250.0, 100.0]
  ki: [0.0, 0.0, 0.0]
  kd: [40.0, 25.0, 10.0]
visualization:
  show_grid: false  # the arm and the obstacles reach below z = 0
