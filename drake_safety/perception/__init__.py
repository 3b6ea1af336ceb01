"""The camera perception pipeline: depth images -> person spheres -> tracks (issue #9).

camera_model.py (pinhole intrinsics, camera poses, stereo depth noise), pipeline.py (depth image
-> foreground points -> clusters -> enveloping spheres), tracker.py (tracks across frames),
depth_camera.py (the Drake cameras). The Drake systems are in systems/: the camera's sensor
model (depth_camera_sensor.py, the world side: noise and faults -> the delivered image and its
capture time) and the algorithm (camera_perception.py, the controller side: images -> tracked
spheres). docs/perception.md describes the whole chain.
"""
