"""Flight-mode names from a HEARTBEAT, in each firmware's own words.

MAVSDK folds both firmwares' modes into one enum and loses the ones that
matter here (ArduPlane's THERMAL, CRUISE, FBWB), so soarguide decodes the
heartbeat's custom_mode itself:

- ArduPlane: the mode number (``ArduPlane/mode.h``, enum Mode::Number);
- PX4: main mode in byte 2, sub mode in byte 3 of custom_mode
  (``src/modules/commander/px4_custom_mode.h``), named as pymavlink and
  MAVProxy name them.
"""

from __future__ import annotations

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_SAFETY_ARMED = 128

ARDUPLANE = {0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB", 7: "CRUISE",
             8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF", 14: "AVOID_ADSB", 15: "GUIDED",
             16: "INITIALISING", 17: "QSTABILIZE", 18: "QHOVER", 19: "QLOITER", 20: "QLAND", 21: "QRTL",
             22: "QAUTOTUNE", 23: "QACRO", 24: "THERMAL", 25: "LOITER_ALT_QLAND", 26: "AUTOLAND"}
PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 7: "RTGS", 8: "FOLLOWME",
            9: "PRECLAND"}


def firmware_mode(autopilot: int, custom_mode: int) -> str:
    """The firmware's name of a heartbeat's mode ('UNKNOWN(n)' when it has none)."""
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ARDUPLANE.get(custom_mode, f"UNKNOWN({custom_mode})")
    if autopilot == MAV_AUTOPILOT_PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        if main == 4:
            return PX4_AUTO.get(sub, f"UNKNOWN({custom_mode})")
        return PX4_MAIN.get(main, f"UNKNOWN({custom_mode})")
    return f"UNKNOWN({custom_mode})"


def firmware_name(autopilot: int) -> str:
    return {MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", MAV_AUTOPILOT_PX4: "px4"}.get(autopilot, "generic")
