# A person steps into the arm's way and back out three times, then stays calmly a step away.
# The task is the paper's ([0,0,0] -> [pi/2,0,0] in 4 s). The person's torso is a capsule of
# radius 0.2 m and 0.6 m long across the arm's plane (axis y). Three times it walks in from
# (1.5, 0, 1.4), just outside the arm's reach, to (0.7, 0, 0.7), right in the arm's sweep,
# stands there for 0.5 s and walks back out (visits at 0-3 s, 3.5-6 s, 6.5-9 s); after the
# third time it stays at (1.0, 0, 1.45), beside the arm's goal: about 0.77 m from the upright
# arm, within D_max (0.8 m), but with DI well below DI_t.
# Each time the arm evades; once calm it asks the replanner for a way to the goal, follows it
# until the person comes back, and finishes the task after the last visit. (A budget of
# replans would be used up by the visits; there is none: every plan is checked safe first.)
name: planar_return
description: "A person steps into the arm's way and out three times, then stays a step away; the task completes."
task:
  waypoints: [[0.0, 0.0, 0.0], [1.5707963267948966, 0.0, 0.0]]
  times: [0.0, 4.0]
obstacles:
  - name: person
    shape: capsule
    radius: 0.2
    length: 0.6
    axis: [0.0, 1.0, 0.0]
    positions: [[1.5, 0.0, 1.4], [0.7, 0.0, 0.7], [0.7, 0.0, 0.7], [1.5, 0.0, 1.4],
                [1.5, 0.0, 1.4], [0.7, 0.0, 0.7], [0.7, 0.0, 0.7], [1.5, 0.0, 1.4],
                [1.5, 0.0, 1.4], [0.7, 0.0, 0.7], [0.7, 0.0, 0.7], [1.0, 0.0, 1.45]]
    times: [0.0, 1.5, 2.0, 3.0,
            3.5, 4.5, 5.0, 6.0,
            6.5, 7.5, 8.0, 9.0]
simulation:
  duration_s: 20.0
controller:  # the planar arm's gains (kd dt / M_jj well below 0.5 on every joint)
  kp: [400.0, 250.0, 100.0]
  ki: [0.0, 0.0, 0.0]
  kd: [40.0, 25.0, 10.0]
visualization:
  show_grid: false  # the arm and the obstacles reach below z = 0
