"""The camera perception pipeline: depth images -> person spheres -> tracks (issue #9).

camera_model.py (pinhole intrinsics, camera poses, stereo depth noise), pipeline.py (depth image
-> foreground points -> clusters -> enveloping spheres), tracker.py (tracks across frames),
depth_camera.py (the Drake cameras). docs/perception.md describes the whole chain.
"""
