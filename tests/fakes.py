"""Test doubles: a vehicle that records commands instead of talking MAVLink."""

from __future__ import annotations

import time

from soarguide.geo import GeoOrigin
from soarguide.pose import Pose, PoseHistory
from soarguide.vehicle.mavsdk_vehicle import VehicleState


class FakeVehicle:
    url = "fake://"

    def __init__(self, accept: bool = True) -> None:
        self.state = VehicleState(connected=True, autopilot="GENERIC", lat_deg=47.0, lon_deg=8.0, alt_rel_m=300.0,
                                  alt_amsl_m=800.0, heading_deg=0.0, climb_mps=-0.37, flight_mode="MISSION",
                                  home=GeoOrigin(47.0, 8.0, 500.0), last_update=time.monotonic(),
                                  armed=True, in_air=True, firmware="px4", firmware_mode="MISSION")
        self.poses = PoseHistory()
        self.poses.add(Pose(time.monotonic(), 0.0, alt_m=300.0))
        self.accept = accept
        self.commands: list[tuple] = []
        self.commands_sent = 0
        self.commands_acked = 0

    async def read_soaring_params(self):
        return {}

    async def reposition(self, lat, lon, alt):
        self.commands_sent += 1
        self.commands.append(("reposition", lat, lon, alt))
        self.commands_acked += int(self.accept)
        return self.accept

    async def resume_mission(self):
        self.commands_sent += 1
        self.commands.append(("resume",))
        self.commands_acked += int(self.accept)
        return self.accept
