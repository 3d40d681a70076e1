"""The simulated world, in one place: what stands in for the sky, the aircraft and its autopilot.

Below the experiments that use it (``soarguide.experiments``, the closed-loop
harness ``soarguide.closedloop``) and beside the service, which never
imports it (``tests/test_architecture.py``):

- ``scenario.py`` world and scenario files; ``world.py`` thermals and clouds;
- ``air.py`` Allen's updrafts, lean, drift and cloud life cycles;
- ``airframe.py`` the ArduSoar speed polar; ``glider.py`` the glider physics;
- ``emulator/`` the autopilot (PX4 and ArduPlane personalities over pymavlink);
- ``render.py`` the sky painter; ``camera.py`` the forward camera over a world;
  ``follow_camera.py`` that camera following any MAVLink vehicle (a real SITL);
- ``server.py`` ``soarguide sim-vehicle``: autopilot, physics and camera in one process.
"""
