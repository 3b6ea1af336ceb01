"""Robot sphere sets, obstacle spheres and keyframe motions (and, later, people)."""
