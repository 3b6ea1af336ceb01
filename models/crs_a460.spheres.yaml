# Sphere sets of crs_a460, one set per link, in the link's body frame B:
# center = p_BS (metres), radius in metres. GENERATED, do not edit: regenerate with
#   drake-safety spheres package://drake_safety/crs_a460.sdf --out models/crs_a460.spheres.yaml --max-excess 0.02
# (drake_safety/bodies/sphere_generation.py). Each link's spheres envelop its collision
# geometry (sphere distances never exceed true distances); no sphere point lies more
# than the link's excess outside the geometry.
# max excess: 0.02 m; spheres: 17; worst excess: 0.019982 m
#   link1    2 spheres, worst excess 0.0094 m (capsule)
#   link2    4 spheres, worst excess 0.0186 m (capsule)
#   link3    3 spheres, worst excess 0.0096 m (capsule)
#   link4    4 spheres, worst excess 0.0110 m (capsule)
#   link5    1 sphere,  worst excess 0.0000 m (sphere)
#   link6    3 spheres, worst excess 0.0200 m (cylinder)
model: crs_a460
links:
  - body: link1
    spheres:
      - {center: [0.0, 0.0, 0.25], radius: 0.089443}
      - {center: [0.0, 0.0, 0.33], radius: 0.089443}
  - body: link2
    spheres:
      - {center: [0.0, 0.0, 0.0], radius: 0.078639}
      - {center: [0.0, 0.0, 0.101667], radius: 0.078639}
      - {center: [0.0, 0.0, 0.203333], radius: 0.078639}
      - {center: [0.0, 0.0, 0.305], radius: 0.078639}
  - body: link3
    spheres:
      - {center: [0.0, 0.0, 0.0], radius: 0.059635}
      - {center: [0.0, 0.0, 0.065], radius: 0.059635}
      - {center: [0.0, 0.0, 0.13], radius: 0.059635}
  - body: link4
    spheres:
      - {center: [0.0, 0.0, 0.0], radius: 0.056001}
      - {center: [0.0, 0.0, 0.066667], radius: 0.056002}
      - {center: [0.0, 0.0, 0.133333], radius: 0.056002}
      - {center: [0.0, 0.0, 0.2], radius: 0.056001}
  - body: link5
    spheres:
      - {center: [0.0, 0.0, 0.0], radius: 0.05}
  - body: link6
    spheres:
      - {center: [0.0175, 0.0, 0.013], radius: 0.032982}
      - {center: [-0.00875, 0.015155, 0.013], radius: 0.032982}
      - {center: [-0.00875, -0.015155, 0.013], radius: 0.032982}
