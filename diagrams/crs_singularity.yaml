# The paper's claim that the joint-space method works at singularities (section V): the CRS
# A460's nominal path passes through the stretched elbow (q3 = 0) and the wrist singularity
# (q5 = 0: joints 4 and 6 aligned) together at t = 3 s, pointing at the person, while he
# steps in and reaches for the arm. Joint-space virtual forces need no Jacobian inverse, so
# the effective inertias and forces stay finite, the log holds no NaN and the efforts stay
# within their limits. World, Table 2 and the effective-mass cap as in crs_fig7.yaml.
name: crs_singularity
description: "The path crosses the stretched-elbow and wrist singularities while a person reaches in."
robot:
  model_url: package://drake_safety/crs_a460.sdf
  spheres_url: package://drake_safety/crs_a460.spheres.yaml
  initial_q: [-0.6, 0.5, 1.0, 0.5, 0.6, 0.0]
directives:
  - add_model: {name: pedestal, file: package://drake_safety/pedestal.sdf}
  - add_weld: {parent: world, child: pedestal::pedestal_top, X_PC: {translation: [0.0, 0.0, 0.75]}}
  - add_weld: {parent: pedestal::pedestal_top, child: crs_a460::base}
  - add_model: {name: table, file: package://drake_safety/table.sdf}
  - add_weld: {parent: world, child: table::table_top, X_PC: {translation: [0.65, 0.0, 0.73]}}
task:
  waypoints:
    - [-0.6, 0.5, 1.0, 0.5, 0.6, 0.0]
    - [0.0, 0.9, 0.0, 0.0, 0.0, 0.0]      # elbow stretched and wrist singular
    - [0.6, 0.6, 1.0, -0.5, -0.6, 0.0]
  times: [0.0, 3.0, 6.0]
people:
  - name: operator
    height: 1.75
    position: [2.0, -0.2]
    heading_deg: 175
    motions:
      - {action: walk, start: 1.8, duration: 1.4, to: [1.3, -0.1], face_deg: 175}
      - {action: raise_hands, start: 2.4, duration: 1.0, target: [0.6, 0.0, 1.45]}
      - {action: lower_hands, start: 6.0, duration: 1.0}
      - {action: step_back, start: 7.0, duration: 1.2, distance: 0.6}
safety:
  d_min: 0.6
  d_max: 1.0
  v_min: -0.5
  v_max: 0.5
  threshold: 0.3
  effective_mass_cap_kg: 6.0
simulation:
  duration_s: 18.0
