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
                                  armed=True, in_air=True, firmware="px4", firmware_mode="MISSION",
                                  fence_read=True)
        self.poses = PoseHistory()
        self.poses.add(Pose(time.monotonic(), 0.0, alt_m=300.0))
        self.accept = accept
        self.commands: list[tuple] = []
        self.commands_sent = 0
        self.commands_acked = 0

    async def read_soaring_params(self):
        return {}

    def _set(self, mode: str) -> None:
        """The mode a command the vehicle took leaves it in, as the heartbeat would report it."""
        if self.accept:
            self.state.firmware_mode = mode

    async def reposition(self, lat, lon, alt):
        self.commands_sent += 1
        self.commands.append(("reposition", lat, lon, alt))
        self.commands_acked += int(self.accept)
        self._set("LOITER")         # PX4 Hold
        return self.accept

    async def resume_mission(self):
        self.commands_sent += 1
        self.commands.append(("resume",))
        self.commands_acked += int(self.accept)
        self._set("MISSION")
        return self.accept


class FakeArduPilot(FakeVehicle):
    """Mission-style diverts (ArduPilot): mode changes are applied as the firmware would make them."""

    divert_method = "mission"
    has_mission_edit = True

    def __init__(self, accept: bool = True) -> None:
        super().__init__(accept)
        self.state.firmware, self.state.firmware_mode, self.state.flight_mode = "ardupilot", "AUTO", "MISSION"
        self.state.autopilot = "ARDUPILOT"

    async def reposition(self, lat, lon, alt):
        ok = await super().reposition(lat, lon, alt)
        self._set("GUIDED")
        return ok

    async def resume_mission(self):
        ok = await super().resume_mission()
        self._set("AUTO")
        return ok

    async def reaim_mission(self, lat, lon, alt, search_radius_m=None, may_fly=None):
        self.commands_sent += 1
        self.commands.append(("reaim", lat, lon, alt, search_radius_m))
        self.commands_acked += int(self.accept)
        return self.accept

    async def restore_mission(self):
        self.commands.append(("restore",))
        return True
