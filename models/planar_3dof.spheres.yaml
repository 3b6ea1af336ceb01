# Sphere sets of planar_3dof (models/planar_3dof.sdf), one set per link, in the link's body
# frame B: center = p_BS (metres), radius in metres.
#
# Each link's collision geometry is a capsule of radius r = 0.04 m whose axis spans x in
# [0, 0.4] of the link frame. The spheres sit on that axis at spacing s = 0.1 m, the first and
# last at the axis ends, with radius R = 0.065 m >= sqrt(r^2 + (s/2)^2) = 0.06403 m, so the
# union of the spheres ENVELOPS the capsule (sphere distances never exceed true distances).
# No sphere surface point lies more than R - r = 0.025 m outside the capsule.
#
# Note: link1's first sphere is centred on the base joint axis (x = 0). It barely moves and has
# a huge effective inertia there (its inertia factor f_I >> 1 though it barely moves), but
# envelopment requires it:
# without it the capsule's inner end (x in [-0.04, 0.05]) would not be covered.
model: planar_3dof
links:
  - body: link1
    spheres:
      - {center: [0.0, 0.0, 0.0], radius: 0.065}
      - {center: [0.1, 0.0, 0.0], radius: 0.065}
      - {center: [0.2, 0.0, 0.0], radius: 0.065}
      - {center: [0.3, 0.0, 0.0], radius: 0.065}
      - {center: [0.4, 0.0, 0.0], radius: 0.065}
  - body: link2
    spheres:
      - {center: [0.0, 0.0, 0.0], radius: 0.065}
      - {center: [0.1, 0.0, 0.0], radius: 0.065}
      - {center: [0.2, 0.0, 0.0], radius: 0.065}
      - {center: [0.3, 0.0, 0.0], radius: 0.065}
      - {center: [0.4, 0.0, 0.0], radius: 0.065}
  - body: link3
    spheres:
      - {center: [0.0, 0.0, 0.0], radius: 0.065}
      - {center: [0.1, 0.0, 0.0], radius: 0.065}
      - {center: [0.2, 0.0, 0.0], radius: 0.065}
      - {center: [0.3, 0.0, 0.0], radius: 0.065}
      - {center: [0.4, 0.0, 0.0], radius: 0.065}
