"""What differs between PX4 fixed-wing and ArduPlane, each rule with the firmware file it comes from."""

from __future__ import annotations

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

from soarguide.sim.emulator.params import FLOAT, INT8, INT16, INT32, Param, ParamTable

# What each mode makes the aircraft do (the emulator's own classification).
NAV_MISSION, NAV_LOITER_HERE, NAV_LOITER_TARGET, NAV_RTL, NAV_HEADING, NAV_THERMAL = (
    "mission", "loiter_here", "loiter_target", "rtl", "heading", "thermal")


@dataclass(frozen=True)
class Mode:
    name: str
    custom_mode: int
    nav: str
    base_flags: int   # base_mode bits besides CUSTOM_MODE_ENABLED and SAFETY_ARMED


@dataclass
class Personality:
    name: str
    autopilot: int
    modes: list[Mode]
    # (msg name, default rate in Hz of simulated time); 0 = sent only on request or on change
    default_streams: dict[str, float]
    params: list[Param]
    bytewise_params: bool
    home_item_zero: bool
    capabilities: int
    flight_sw_version: int
    soaring: bool                 # has ArduSoar
    wp_radius_m: float
    loiter_radius_m: float
    start_mode: str
    stream_groups: dict[int, list[str]] = field(default_factory=dict)   # REQUEST_DATA_STREAM (ArduPilot only)
    # An upload with no item for this long is abandoned, wall seconds (the peer's clock): ArduPilot's
    # MissionItemProtocol upload_timeout_ms 8000.  PX4's is MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT, 5 s from
    # the partner's last message (mavlink_mission.h, MavlinkMissionManager::send); 2 s here, stricter: a peer
    # that pauses longer loses its upload in the emulator before it would on PX4.
    mission_upload_timeout_s: float = 2.0

    def mode(self, name: str) -> Mode:
        return next(m for m in self.modes if m.name == name)

    def mode_from_custom(self, custom_mode: int) -> Mode | None:
        return next((m for m in self.modes if m.custom_mode == custom_mode), None)


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's custom_mode: main mode in byte 2, sub mode in byte 3 (px4_custom_mode.h, union px4_custom_mode)."""
    return (main << 16) | (sub << 24)


# src/modules/commander/px4_custom_mode.h: PX4_CUSTOM_MAIN_MODE_* and PX4_CUSTOM_SUB_MODE_AUTO_*.
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_RTL = 2, 3, 4, 5
_STAB = mav.MAV_MODE_FLAG_STABILIZE_ENABLED
_GUIDED = mav.MAV_MODE_FLAG_GUIDED_ENABLED
_AUTO = mav.MAV_MODE_FLAG_AUTO_ENABLED
_MANUAL = mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED

# PX4 base_mode flags per navigation state: streams/HEARTBEAT.hpp (from vehicle_control_mode since 1.12):
# manual modes MANUAL_INPUT (+STABILIZE for ALTCTL/POSCTL; the GUIDED bit of POSCTL was pre-1.12
# mavlink_messages.cpp's), auto modes AUTO | GUIDED | STABILIZE (flag_control_auto_enabled).
PX4_MODES = [
    Mode("MANUAL", px4_custom_mode(PX4_MAIN_MANUAL), NAV_HEADING, _MANUAL),
    Mode("ALTCTL", px4_custom_mode(PX4_MAIN_ALTCTL), NAV_HEADING, _MANUAL | _STAB),
    Mode("POSCTL", px4_custom_mode(PX4_MAIN_POSCTL), NAV_HEADING, _MANUAL | _STAB),   # no GUIDED since 1.12
    Mode("TAKEOFF", px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_TAKEOFF), NAV_LOITER_HERE, _AUTO | _GUIDED | _STAB),
    Mode("LOITER", px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LOITER), NAV_LOITER_TARGET, _AUTO | _GUIDED | _STAB),
    Mode("MISSION", px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_MISSION), NAV_MISSION, _AUTO | _GUIDED | _STAB),
    Mode("RTL", px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_RTL), NAV_RTL, _AUTO | _GUIDED | _STAB),
]

# ArduPlane/mode.h, enum Mode::Number.  base_mode: ArduPlane/GCS_Mavlink.cpp (Plane::send_heartbeat and
# GCS_MAVLINK_Plane::base_mode): MANUAL/TRAINING/ACRO manual input; STABILIZE/FBWA/FBWB/CRUISE/AUTOTUNE
# stabilize; AUTO/RTL/LOITER/GUIDED/CIRCLE (and THERMAL) guided + stabilize; every mode but MANUAL adds
# STABILIZE, and stick mixing (on by default) adds MANUAL_INPUT to every mode.
AP_MODES = [
    Mode("MANUAL", 0, NAV_HEADING, _MANUAL),
    Mode("CIRCLE", 1, NAV_LOITER_HERE, _GUIDED | _STAB | _MANUAL),
    Mode("STABILIZE", 2, NAV_HEADING, _STAB | _MANUAL),
    Mode("FBWA", 5, NAV_HEADING, _STAB | _MANUAL),
    Mode("FBWB", 6, NAV_HEADING, _STAB | _MANUAL),
    Mode("CRUISE", 7, NAV_HEADING, _STAB | _MANUAL),
    Mode("AUTO", 10, NAV_MISSION, _GUIDED | _STAB | _MANUAL),
    Mode("RTL", 11, NAV_RTL, _GUIDED | _STAB | _MANUAL),
    Mode("LOITER", 12, NAV_LOITER_HERE, _GUIDED | _STAB | _MANUAL),
    Mode("GUIDED", 15, NAV_LOITER_TARGET, _GUIDED | _STAB | _MANUAL),
    Mode("THERMAL", 24, NAV_THERMAL, _GUIDED | _STAB | _MANUAL),
]

_CAP = mav
# AUTOPILOT_VERSION capabilities as each firmware sets them (FTP left out on both: the emulator serves no
# MAVLink FTP, and a client that believed the bit would wait on it).
# ArduPlane: GCS_MAVLINK_Plane::capabilities (MISSION_FLOAT, COMMAND_INT, MISSION_INT,
# SET_POSITION_TARGET_GLOBAL_INT, SET_ATTITUDE_TARGET) | GCS_MAVLINK::capabilities (PARAM_FLOAT,
# COMPASS_CALIBRATION, MAVLINK2, MISSION_RALLY, MISSION_FENCE); never PARAM_ENCODE_C_CAST, and
# FLIGHT_TERMINATION only with AFS enabled (off by default).
AP_CAPS = (_CAP.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | _CAP.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
           | _CAP.MAV_PROTOCOL_CAPABILITY_MISSION_INT | _CAP.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
           | _CAP.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | _CAP.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
           | _CAP.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION | _CAP.MAV_PROTOCOL_CAPABILITY_MAVLINK2
           | _CAP.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY | _CAP.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE)
# PX4: mavlink_main.cpp send_autopilot_capabilities (no SET_POSITION_TARGET_GLOBAL_INT).
PX4_CAPS = (_CAP.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | _CAP.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | _CAP.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | _CAP.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | _CAP.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | _CAP.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | _CAP.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | _CAP.MAV_PROTOCOL_CAPABILITY_RESERVED3 | _CAP.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION  # RESERVED3: SET_ACTUATOR_TARGET
            | _CAP.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | _CAP.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | _CAP.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)


def _version(major: int, minor: int, patch: int) -> int:
    """flight_sw_version: major, minor, patch, FIRMWARE_VERSION_TYPE_OFFICIAL (255) in the low byte."""
    return (major << 24) | (minor << 16) | (patch << 8) | 255


def ardupilot_params(alt_min: float, alt_max: float, alt_cutoff: float, enable: int = 1) -> list[Param]:
    """ArduSoar's SOAR_* with their real defaults (libraries/AP_Soaring/AP_Soaring.cpp var_info) where the
    world does not set them, and a few ArduPlane ones (ArduPlane/Parameters.cpp)."""
    return [
        Param("SOAR_ENABLE", enable, INT8),
        Param("SOAR_VSPEED", 0.7), Param("SOAR_Q1", 0.001), Param("SOAR_Q2", 0.03), Param("SOAR_R", 0.45),
        Param("SOAR_DIST_AHEAD", 5.0), Param("SOAR_MIN_THML_S", 20, INT16), Param("SOAR_MIN_CRSE_S", 10, INT16),
        Param("SOAR_POLAR_CD0", 0.027), Param("SOAR_POLAR_B", 0.031), Param("SOAR_POLAR_K", 25.6),
        Param("SOAR_ALT_MAX", alt_max), Param("SOAR_ALT_MIN", alt_min), Param("SOAR_ALT_CUTOFF", alt_cutoff),
        Param("SOAR_MAX_DRIFT", -1, INT8),   # SOAR_ENABLE_CH is gone (now RCx_OPTION) Param("SOAR_MAX_RADIUS", -1, INT8),
        Param("SOAR_THML_BANK", 30.0), Param("SOAR_THML_ARSPD", 0.0), Param("SOAR_CRSE_ARSPD", 0.0),
        Param("SOAR_THML_FLAP", 0, INT8),
        Param("WP_RADIUS", 90, INT16), Param("WP_LOITER_RAD", 60, INT16), Param("RTL_RADIUS", 0, INT16),
        Param("AIRSPEED_CRUISE", 13.6), Param("ROLL_LIMIT_DEG", 45.0), Param("SYSID_THISMAV", 1, INT16),
        # libraries/AC_Fence/AC_Fence.cpp var_info: off by default; for ArduPlane FENCE_TYPE defaults to
        # polygon only (AC_FENCE_TYPE_POLYGON, 4; copters 7); 300 m circle radius.
        Param("FENCE_ENABLE", 0, INT8), Param("FENCE_TYPE", 4, INT8), Param("FENCE_RADIUS", 300.0),
        Param("SIM_SPEEDUP", 1.0),
    ]


def px4_params() -> list[Param]:
    """A few PX4 fixed-wing parameters with their defaults (module.yaml / *_params.c of navigator,
    fw_pos_control and commander)."""
    return [
        Param("NAV_LOITER_RAD", 80.0), Param("NAV_ACC_RAD", 10.0), Param("FW_AIRSPD_TRIM", 15.0),
        Param("FW_AIRSPD_MIN", 10.0), Param("FW_AIRSPD_MAX", 20.0), Param("FW_R_LIM", 50.0),
        Param("RTL_RETURN_ALT", 60.0), Param("MIS_TAKEOFF_ALT", 2.5), Param("MAV_SYS_ID", 1, INT32),
        Param("MAV_TYPE", 1, INT32), Param("SYS_AUTOSTART", 1040, INT32), Param("COM_RC_IN_MODE", 0, INT32),
        Param("GF_MAX_HOR_DIST", 0.0), Param("GF_ACTION", 2, INT32),   # geofence params.c: no limit; Hold
        Param("SIM_SPEEDUP", 1.0),
    ]


# PX4 MAVLINK_MODE_NORMAL defaults (src/modules/mavlink/mavlink_main.cpp, configure_streams_to_default);
# MISSION_CURRENT is sent by the mission manager (mavlink_mission.cpp) at 1 Hz and on change.
PX4_STREAMS = {"SYS_STATUS": 1.0, "GPS_RAW_INT": 1.0, "GLOBAL_POSITION_INT": 5.0, "ATTITUDE": 15.0,
               "VFR_HUD": 4.0, "HOME_POSITION": 0.5, "EXTENDED_SYS_STATE": 1.0, "MISSION_CURRENT": 1.0,
               "BATTERY_STATUS": 0.5, "POSITION_TARGET_GLOBAL_INT": 1.5,
               # WIND_COV.hpp, 0.5 Hz in the normal mode (the onboard mode streams it at 10 Hz)
               "WIND_COV": 0.5}
# ArduPilot stream groups (GCS_MAVLink/GCS_MAVLink_Parameters.cpp STREAM_*_msgs, formerly
# ArduPlane/GCS_Mavlink.cpp) at the SRn_* defaults (1 Hz).  HOME_POSITION is sent on request and when home
# changes, not streamed.  EXTENDED_SYS_STATE is in no group: only SET_MESSAGE_INTERVAL / REQUEST_MESSAGE
# bring it (mavlink_id_to_ap_message_id), so MAVSDK's in_air depends on its rate request being honoured.
AP_GROUPS = {
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: ["SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT", "POSITION_TARGET_GLOBAL_INT"],
    mav.MAV_DATA_STREAM_POSITION: ["GLOBAL_POSITION_INT"],
    mav.MAV_DATA_STREAM_EXTRA1: ["ATTITUDE"],
    mav.MAV_DATA_STREAM_EXTRA2: ["VFR_HUD"],
    # EXTRA3 carries WIND (MSG_WIND, AP_MAVLINK_MSG_WIND_ENABLED), SRn_EXTRA3 1 Hz on Plane
    mav.MAV_DATA_STREAM_EXTRA3: ["BATTERY_STATUS", "WIND"],
}
AP_STREAMS = {name: 1.0 for names in AP_GROUPS.values() for name in names}


def px4() -> Personality:
    return Personality("px4", mav.MAV_AUTOPILOT_PX4, PX4_MODES, dict(PX4_STREAMS), px4_params(), True, False,
                       PX4_CAPS, _version(1, 15, 4), False, wp_radius_m=50.0, loiter_radius_m=80.0,
                       start_mode="MISSION")


def ardupilot(alt_min: float, alt_max: float, alt_cutoff: float) -> Personality:
    return Personality("ardupilot", mav.MAV_AUTOPILOT_ARDUPILOTMEGA, AP_MODES, dict(AP_STREAMS),
                       ardupilot_params(alt_min, alt_max, alt_cutoff), False, True, AP_CAPS,
                       _version(4, 5, 7), True, wp_radius_m=90.0, loiter_radius_m=60.0, start_mode="AUTO",
                       stream_groups=AP_GROUPS, mission_upload_timeout_s=8.0)


def make_personality(name: str, alt_min: float, alt_max: float, alt_cutoff: float) -> Personality:
    if name == "px4":
        return px4()
    if name == "ardupilot":
        return ardupilot(alt_min, alt_max, alt_cutoff)
    raise ValueError(f"unknown autopilot personality {name!r} (px4 or ardupilot)")


def param_table(p: Personality) -> ParamTable:
    return ParamTable([Param(x.name, x.value, x.type) for x in p.params], bytewise=p.bytewise_params)


__all__ = ["Mode", "Personality", "make_personality", "param_table", "FLOAT", "INT32"]
