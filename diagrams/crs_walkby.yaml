# A person walks past the working CRS A460 at about 1.2 m/s and leaves: along the far side of
# the table (x = 1.4 m, 0.35 m beyond its edge) from y = -2.5 m to y = +2.5 m, t = 1-5.7 s,
# at a constant 1.2 m/s between 0.5 s speed ramps (bodies/person.py, profile: constant). The
# arm moves from upright towards the table (as crs_fig7) in 4 s, evades as needed, replans and
# completes its task (goal_reached). World, Table 2 and the effective-mass cap as in
# crs_fig7.yaml.
name: crs_walkby
description: "A person walks past at 1.2 m/s; the arm evades as needed and completes its task."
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
  - name: passer_by
    height: 1.75
    position: [1.4, -2.5]
    heading_deg: 90
    motions:
      - {action: walk, start: 1.0, duration: 4.6667, to: [1.4, 2.5], profile: constant,
         ramp_s: 0.5}
safety:
  d_min: 0.6
  d_max: 1.0
  v_min: -0.5
  v_max: 0.5
  threshold: 0.3
  effective_mass_cap_kg: 6.0
simulation:
  duration_s: 14.0
