"""Hardware (LCM) interfaces: the messages and systems between a safety station (the real
or simulated world) and the safety controller, after Drake's hardware_sim pattern.

* ``sphere_messages``: obstacle spheres as ``lcmt_point_cloud`` (encode/decode).
* ``lcm_systems``: the LeafSystems and builder functions that put them, the arm's
  ``lcmt_iiwa_status``/``lcmt_iiwa_command`` and depth images on LCM channels.
"""
