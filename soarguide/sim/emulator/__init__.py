"""A MAVLink autopilot emulator with two personalities: PX4 fixed-wing and ArduPlane with ArduSoar.

Built on pymavlink so that every field on the wire is ours to set; the app
itself stays on MAVSDK.  Each firmware rule is written next to the source
file of the firmware it was read from.

- ``params``: parameter tables and each firmware's value encoding;
- ``mission``: the mission store and its upload/download protocol;
- ``personality``: what differs between PX4 and ArduPlane (modes, heartbeat,
  commands, mission rules, streams, soaring);
- ``flight``: the firmware's flight logic without MAVLink (modes, mission
  execution, ArduSoar, the glider physics it drives);
- ``autopilot``: the MAVLink side (links, streams, message handlers).
"""

import os

# MAVLink 2 on the wire, as both firmwares speak it (pymavlink picks its dialect module at import).
os.environ.setdefault("MAVLINK20", "1")
