"""Conformance of the autopilot emulator, with pymavlink as the outside client, per personality.

Each check names the firmware behaviour it stands for (the emulator's source
comments name the firmware file).  The simulator runs as its own process, as
in the demo; the ground station listens on its GCS link.
"""

import math
import socket
import struct
import time

import pytest

from groundstation import GroundStation, item_tuple, mav
from soarguide.closedloop import DEFAULT_WORLD, free_port, start_sim_vehicle

SPEEDUP = 4.0
HOME_LAT_E7, HOME_LON_E7 = 473977000, 85456000


@pytest.fixture(params=["px4", "ardupilot"])
def sim(request):
    gcs_port = free_port(socket.SOCK_DGRAM)
    gcs = GroundStation(gcs_port)
    proc = start_sim_vehicle(DEFAULT_WORLD, SPEEDUP, 1e6, autopilot=request.param, gcs_port=gcs_port)
    assert gcs.wait_heartbeat() is not None, "no heartbeat on the GCS link"
    yield request.param, gcs, proc
    gcs.close()
    proc.stop()


def release(proc) -> socket.socket:
    """Connect a camera client: the glider is released and simulated time starts."""
    s = socket.create_connection(("127.0.0.1", proc.frame_port))
    return s


def is_ap(kind: str) -> bool:
    return kind == "ardupilot"


# ------------------------------------------------------------------ heartbeat
def test_heartbeat_says_which_firmware_and_mode(sim):
    kind, gcs, _ = sim
    hb = gcs.wait("HEARTBEAT")
    assert hb.type == mav.MAV_TYPE_FIXED_WING
    assert hb.autopilot == (mav.MAV_AUTOPILOT_ARDUPILOTMEGA if is_ap(kind) else mav.MAV_AUTOPILOT_PX4)
    assert hb.system_status == mav.MAV_STATE_ACTIVE
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    if is_ap(kind):
        assert hb.custom_mode == 10                          # ArduPlane AUTO (mode.h)
        assert hb.base_mode & mav.MAV_MODE_FLAG_GUIDED_ENABLED and not hb.base_mode & mav.MAV_MODE_FLAG_AUTO_ENABLED
    else:
        assert hb.custom_mode == (4 << 16) | (4 << 24)       # PX4 AUTO / MISSION (px4_custom_mode.h)
        assert hb.base_mode & mav.MAV_MODE_FLAG_AUTO_ENABLED
    assert gcs.modes[-1] == ("AUTO" if is_ap(kind) else "MISSION")   # as pymavlink / MAVProxy name it


# -------------------------------------------------------------------- streams
def test_telemetry_messages_and_consistent_boot_time(sim):
    kind, gcs, _ = sim
    for name in ("SYS_STATUS", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "MISSION_CURRENT"):
        assert gcs.wait(name, 5.0) is not None, name
    gps = gcs.wait("GPS_RAW_INT")
    assert gps.fix_type == 3 and gps.satellites_visible > 0 and gps.lat == HOME_LAT_E7
    pos = gcs.wait("GLOBAL_POSITION_INT")
    assert pos.relative_alt == pytest.approx(250_000, abs=10) and pos.alt == pytest.approx(738_000, abs=10)
    t = time.monotonic()
    a = gcs.wait("ATTITUDE", since=t)
    p = gcs.wait("GLOBAL_POSITION_INT", since=t)
    assert abs(a.time_boot_ms - p.time_boot_ms) < 2000 * SPEEDUP   # one clock since boot for both
    assert a.time_boot_ms < 120_000                                  # not the wall clock
    cur = gcs.wait("MISSION_CURRENT")
    assert cur.seq == (1 if is_ap(kind) else 0) and cur.total == 1   # ArduPilot's total leaves out home
    # ArduPlane streams EXTENDED_SYS_STATE in no default group (GCS_MAVLink_Parameters.cpp STREAM_*_msgs):
    # a client learns in_air only by asking for it (SET_MESSAGE_INTERVAL, as MAVSDK's set_rate_in_air does)
    assert (gcs.wait("EXTENDED_SYS_STATE", 3.0, since=time.monotonic()) is None) == is_ap(kind)
    # HOME_POSITION is streamed by PX4 (0.5 Hz), sent only on request by ArduPilot.
    home = gcs.wait("HOME_POSITION", 3.0 / SPEEDUP + 1.0)
    assert (home is None) == is_ap(kind)


def _rate(gcs, kind: str, seconds: float = 2.0) -> float:
    start = gcs.count(kind)
    time.sleep(seconds)
    return (gcs.count(kind) - start) / seconds


def test_default_rates_and_set_message_interval(sim):
    kind, gcs, _ = sim
    time.sleep(0.5)
    default_hz = 1.0 if is_ap(kind) else 5.0      # SRn_POSITION = 1; PX4 normal mode GLOBAL_POSITION_INT 5 Hz
    assert _rate(gcs, "GLOBAL_POSITION_INT") == pytest.approx(default_hz * SPEEDUP, rel=0.35)
    ack = gcs.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    time.sleep(0.3)
    assert _rate(gcs, "GLOBAL_POSITION_INT") == pytest.approx(10.0 * SPEEDUP, rel=0.35)
    ack = gcs.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    time.sleep(0.3)
    assert _rate(gcs, "GLOBAL_POSITION_INT", 1.0) == 0.0


def test_request_message_home_and_autopilot_version(sim):
    kind, gcs, _ = sim
    time.sleep(1.0)
    assert gcs.count("AUTOPILOT_VERSION") == 0            # never sent unrequested
    ack = gcs.command_long(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    v = gcs.wait("AUTOPILOT_VERSION")
    assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    # ArduPilot never sets PARAM_ENCODE_C_CAST (GCS_MAVLINK::capabilities; a client knows its encoding by
    # the autopilot type); PX4 sets BYTEWISE.  Neither advertises FTP here: the emulator serves none.
    assert bool(v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST) is False
    assert bool(v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) is (not is_ap(kind))
    assert not v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_FTP
    assert v.flight_sw_version >> 24 in (1, 4) and v.flight_sw_version & 0xFF == 255
    t = time.monotonic()
    ack = gcs.command_long(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    home = gcs.wait("HOME_POSITION", since=t)
    assert (home.latitude, home.longitude, home.altitude) == (HOME_LAT_E7, HOME_LON_E7, 488_000)
    assert gcs.command_long(mav.MAV_CMD_REQUEST_MESSAGE, 9999).result == mav.MAV_RESULT_FAILED


# ----------------------------------------------------------------- parameters
def _params(gcs) -> dict:
    t = time.monotonic()
    gcs.conn.mav.param_request_list_send(1, 1)
    first = gcs.wait("PARAM_VALUE", since=t)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        with gcs._lock:
            got = [m for ts, m in gcs.messages.get("PARAM_VALUE", []) if ts >= t]
        if len({m.param_index for m in got}) == first.param_count:
            return {m.param_id: m for m in got}
        time.sleep(0.05)
    raise AssertionError("incomplete parameter list")


def test_parameter_list_types_and_encodings(sim):
    kind, gcs, _ = sim
    params = _params(gcs)
    assert len({m.param_index for m in params.values()}) == next(iter(params.values())).param_count
    if is_ap(kind):
        assert params["SOAR_ENABLE"].param_type == mav.MAV_PARAM_TYPE_INT8
        assert params["SOAR_ENABLE"].param_value == 1.0                     # C cast, not 1.4e-45
        assert params["SOAR_VSPEED"].param_value == pytest.approx(0.7)
        assert params["SOAR_POLAR_K"].param_value == pytest.approx(25.6)
        assert params["SOAR_MIN_THML_S"].param_type == mav.MAV_PARAM_TYPE_INT16
        assert params["SOAR_ALT_MIN"].param_value == pytest.approx(100.0)  # the world's floor
        assert "NAV_LOITER_RAD" not in params
    else:
        assert not any(name.startswith("SOAR_") for name in params)
        sysid = params["MAV_SYS_ID"]
        assert sysid.param_type == mav.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", sysid.param_value))[0] == 1   # bytewise int32
        assert params["NAV_LOITER_RAD"].param_value == pytest.approx(80.0)
        assert "FW_AIRSPD_TRIM" in params
    assert params["SIM_SPEEDUP"].param_value == pytest.approx(SPEEDUP)


def test_param_set_is_echoed_and_read_back(sim):
    kind, gcs, _ = sim
    name = b"SOAR_ALT_MAX" if is_ap(kind) else b"NAV_LOITER_RAD"
    echo = gcs.request(lambda: gcs.conn.mav.param_set_send(1, 1, name, 123.0, mav.MAV_PARAM_TYPE_REAL32),
                       "PARAM_VALUE", lambda m: m.param_id == name.decode())
    assert echo is not None and echo.param_value == pytest.approx(123.0)
    read = gcs.request(lambda: gcs.conn.mav.param_request_read_send(1, 1, name, -1), "PARAM_VALUE",
                       lambda m: m.param_id == name.decode())
    assert read.param_value == pytest.approx(123.0)
    silent = gcs.request(lambda: gcs.conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1), "PARAM_VALUE",
                         lambda m: m.param_id == "NO_SUCH_PARAM", timeout=1.0)
    assert silent is None


# ------------------------------------------------------------------- missions
def five_items():
    """Waypoint, waypoint, DO_JUMP back to the first (2 times), waypoint, loiter: frames and altitudes mixed."""
    g, rel = mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return [
        (rel, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 474000000, 85460000, 200.0),
        (g, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 474100000, 85470000, 700.0),
        (mav.MAV_FRAME_MISSION, mav.MAV_CMD_DO_JUMP, 1, 2, 0, 0, 0, 0, 0.0),
        (rel, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 474200000, 85480000, 180.0),
        (rel, mav.MAV_CMD_NAV_LOITER_UNLIM, 0, 0, 60, 0, 474300000, 85490000, 150.0),
    ]


def test_mission_upload_download_round_trip(sim):
    kind, gcs, _ = sim
    before = gcs.download_mission()
    if is_ap(kind):
        assert len(before) == 2 and (before[0].x, before[0].y) == (HOME_LAT_E7, HOME_LON_E7)  # home is item 0
    else:
        assert len(before) == 1
    body = five_items()
    upload = ([(0, 16, 0, 0, 0, 0, 1, 2, 3.0)] + body) if is_ap(kind) else body   # ArduPilot: item 0 is home
    assert gcs.upload_mission(upload) == mav.MAV_MISSION_ACCEPTED
    after = gcs.download_mission()
    offset = 1 if is_ap(kind) else 0
    assert len(after) == len(body) + offset
    if is_ap(kind):
        assert (after[0].x, after[0].y) == (HOME_LAT_E7, HOME_LON_E7)   # an uploaded item 0 does not replace home
    for sent, got in zip(body, after[offset:]):
        frame, command, p1, p2, p3, p4, x, y, z = sent
        if is_ap(kind):
            # AP_Mission::mission_cmd_to_mavlink_int: relative items come back in frame 3, others in frame 0
            frame = {mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(
                frame, mav.MAV_FRAME_GLOBAL)
        assert (got.frame, got.command, got.param1, got.param2, got.param3, got.x, got.y) == \
               (frame, command, p1, p2, p3, x, y)
        assert got.z == pytest.approx(z)
    if is_ap(kind):
        # MissionItemProtocol_Waypoints::get_item compares the command id with the current index: no item
        # of this mission is flagged current (a MAVSDK upload of it as downloaded is refused: CURRENT_INVALID)
        assert [m.current for m in after] == [0] * len(after)
    else:
        assert sum(m.current for m in after) == 1
    assert [item_tuple(m) for m in after] == [item_tuple(m) for m in gcs.download_mission()]


def test_an_upload_cut_off_half_way(sim):
    """ArduPilot writes items as they arrive (MissionItemProtocol::handle_mission_count truncates, then
    replace_item/append_item per item): a transfer that stops after two items leaves a half-written mission,
    and until the transfer times out (8 s without an item: "Mission upload timeout", MISSION_ACK
    OPERATION_CANCELLED) nobody may even read it.  PX4 keeps the old mission whole until the last item
    (mavlink_mission.cpp, the dataman's other slot)."""
    kind, gcs, _ = sim
    body = five_items()
    upload = ([(0, 16, 0, 0, 0, 0, 0, 0, 0.0)] + body) if is_ap(kind) else body
    assert gcs.upload_mission(upload) == mav.MAV_MISSION_ACCEPTED
    before = [item_tuple(m) for m in gcs.download_mission()]
    t = time.monotonic()
    new_wp = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 475000000, 85500000, 123.45)
    gcs.conn.mav.mission_count_send(1, 1, 4, 0)        # four items announced...
    for seq in range(2):                                 # ...two sent, then the link goes quiet
        assert gcs.wait_request(seq, 3.0, since=t) is not None
        gcs.conn.mav.mission_item_int_send(1, 1, seq, *new_wp[:2], 0, 1, *new_wp[2:], 0)
    assert gcs.wait_request(2, 3.0, since=t) is not None
    if is_ap(kind):
        denied = gcs.request(lambda: gcs.conn.mav.mission_request_list_send(1, 1, 0), "MISSION_ACK")
        assert denied is not None and denied.type == mav.MAV_MISSION_DENIED
        cancelled = gcs.wait("MISSION_ACK", 15.0, since=t, cond=lambda m: m.type == mav.MAV_MISSION_OPERATION_CANCELLED)
        assert cancelled is not None and "Mission upload timeout" in gcs.texts
    after = gcs.download_mission()
    if is_ap(kind):
        assert len(after) == 4                                             # truncated at MISSION_COUNT
        assert (after[1].x, after[1].y, after[1].z) == (475000000, 85500000, pytest.approx(123.45))
        assert item_tuple(after[2]) == before[2] and item_tuple(after[3]) == before[3]   # old items left
    else:
        # MavlinkMissionManager::send: "Operation timeout", back to idle, no MISSION_ACK
        assert gcs.wait("STATUSTEXT", 15.0, since=t, cond=lambda m: m.text == "Operation timeout") is not None
        assert gcs.wait("MISSION_ACK", 0.0, since=t) is None
        assert [item_tuple(m) for m in after] == before


def test_px4_ignores_an_item_out_of_turn_or_from_another_sender_and_keeps_its_upload(sim):
    """PX4 (mavlink_mission.cpp handle_mission_item_both): an item other than the one asked for is ignored
    ("Item sequence not expected, ignore item") and the item is asked for again within the 250 ms retry; one
    from another system on the same link gets "REJ. MIS ITEM: partner id mismatch" and no MISSION_ACK; a
    second MISSION_COUNT from the uploader after item 0 gets "WPM: REJ. CMD: Busy" and MAV_MISSION_ERROR
    (handle_mission_count); the upload goes on and completes."""
    kind, gcs, _ = sim
    if is_ap(kind):
        pytest.skip("PX4's rule")
    assert gcs.upload_mission(five_items()) == mav.MAV_MISSION_ACCEPTED
    items = gcs.download_mission()
    t = time.monotonic()
    gcs.conn.mav.mission_count_send(1, 1, len(items), 0)
    assert gcs.wait_request(0, 3.0, since=t) is not None

    def send(m, seq):
        gcs.conn.mav.mission_item_int_send(1, 1, seq, m.frame, m.command, 0, m.autocontinue, m.param1, m.param2,
                                           m.param3, m.param4, m.x, m.y, m.z, 0)

    sent = time.monotonic()
    send(items[1], 1)
    assert gcs.wait_request(0, 3.0, since=sent) is not None                  # asked again ...
    gcs.conn.mav.srcSystem = 7                                               # ... another system, same link
    sent = time.monotonic()
    send(items[0], 0)
    gcs.conn.mav.srcSystem = 255
    assert gcs.wait("STATUSTEXT", 3.0, since=sent, cond=lambda m: "partner id mismatch" in m.text) is not None
    send(items[0], 0)
    assert gcs.wait_request(1, 3.0, since=sent) is not None
    sent = time.monotonic()
    gcs.conn.mav.mission_count_send(1, 1, 1, 0)
    busy = gcs.wait("MISSION_ACK", 3.0, since=sent)
    assert busy is not None and busy.type == mav.MAV_MISSION_ERROR and "WPM: REJ. CMD: Busy" in gcs.texts
    assert gcs.wait("MISSION_ACK", 0.0, since=t, cond=lambda a: a.type != mav.MAV_MISSION_ERROR) is None
    for m in items[1:]:
        send(m, m.seq)
        time.sleep(0.05)
    assert gcs.wait("MISSION_ACK", 5.0, since=sent, cond=lambda a: a.type == mav.MAV_MISSION_ACCEPTED) is not None
    assert [item_tuple(m) for m in gcs.download_mission()] == [item_tuple(m) for m in items]


def test_an_upload_holds_ardupilots_mission_against_every_other_link(sim):
    """ArduPilot has one MissionItemProtocol per item type, shared by every link, and "the GCS uploading a set
    of items has a mutex over the mission" (MissionItemProtocol.h): while a person's ground station uploads,
    a download (its count or an item), another sender's upload and a clear are all refused, so soarguide can
    neither read a half-written mission nor write over it.  PX4 answers the other link from the old
    mission, which stays whole until the upload's last item."""
    kind, gcs, proc = sim
    other = GroundStation(proc.port, source_system=1)     # on the app's link, as soarguide would be
    try:
        assert other.wait_heartbeat() is not None
        items = other.download_mission()
        before = [item_tuple(m) for m in items]
        t = time.monotonic()
        gcs.conn.mav.mission_count_send(1, 1, len(items), 0)      # the person's upload begins ...
        assert gcs.wait_request(0, 3.0, since=t) is not None         # ... and waits for its first item
        count = other.request(lambda: other.conn.mav.mission_request_list_send(1, 1, 0),
                              "MISSION_ACK" if is_ap(kind) else "MISSION_COUNT")
        item = other.request(lambda: other.conn.mav.mission_request_int_send(1, 1, 0, 0),
                             "MISSION_ACK" if is_ap(kind) else "MISSION_ITEM_INT")
        if is_ap(kind):
            assert count.type == item.type == mav.MAV_MISSION_DENIED
            upload = other.request(lambda: other.conn.mav.mission_count_send(1, 1, 2, 0), "MISSION_ACK")
            clear = other.request(lambda: other.conn.mav.mission_clear_all_send(1, 1, 0), "MISSION_ACK")
            assert upload.type == mav.MAV_MISSION_DENIED and clear.type == mav.MAV_MISSION_ERROR
            # An item from the other sender, the very one asked for: DENIED, answered on the uploading link
            # (MissionItemProtocol::handle_mission_item), and the person's upload goes on.
            m = items[0]
            sent = time.monotonic()
            other.conn.mav.mission_item_int_send(1, 1, 0, m.frame, m.command, 0, m.autocontinue, m.param1,
                                                 m.param2, m.param3, m.param4, m.x, m.y, m.z, 0)
            denied = gcs.wait("MISSION_ACK", 3.0, since=sent, cond=lambda a: a.type == mav.MAV_MISSION_DENIED)
            assert denied is not None and denied.target_system == 1
        else:
            assert count.count == len(items) and item.seq == 0
        for m in items:                                              # the person's upload goes on, whole
            gcs.conn.mav.mission_item_int_send(1, 1, m.seq, m.frame, m.command, 0, m.autocontinue, m.param1,
                                               m.param2, m.param3, m.param4, m.x, m.y, m.z, 0)
            time.sleep(0.05)
        done = gcs.wait("MISSION_ACK", 5.0, since=t, cond=lambda m: m.type == mav.MAV_MISSION_ACCEPTED)
        assert done is not None
        assert [item_tuple(m) for m in other.download_mission()] == before    # and may be read again
    finally:
        other.close()


def test_ardupilot_answers_an_item_out_of_turn_and_asks_again(sim):
    """An item other than the one asked for: ArduPilot answers MISSION_ACK INVALID_SEQUENCE and keeps the
    upload (MissionItemProtocol::handle_mission_item), then asks again for the item it waits for after a
    second without one (MissionItemProtocol::update); the upload then completes."""
    kind, gcs, _ = sim
    if not is_ap(kind):
        pytest.skip("ArduPilot's rule")
    items = gcs.download_mission()
    t = time.monotonic()
    gcs.conn.mav.mission_count_send(1, 1, len(items), 0)
    assert gcs.wait_request(0, 3.0, since=t) is not None
    m = items[1]
    sent = time.monotonic()
    gcs.conn.mav.mission_item_int_send(1, 1, 1, m.frame, m.command, 0, m.autocontinue, m.param1, m.param2,
                                       m.param3, m.param4, m.x, m.y, m.z, 0)
    wrong = gcs.wait("MISSION_ACK", 3.0, since=sent)
    assert wrong is not None and wrong.type == mav.MAV_MISSION_INVALID_SEQUENCE
    assert gcs.wait_request(0, 3.0, since=sent) is not None                  # asked again, not given up
    for m in items:
        gcs.conn.mav.mission_item_int_send(1, 1, m.seq, m.frame, m.command, 0, m.autocontinue, m.param1,
                                           m.param2, m.param3, m.param4, m.x, m.y, m.z, 0)
        time.sleep(0.05)
    assert gcs.wait("MISSION_ACK", 5.0, since=sent, cond=lambda a: a.type == mav.MAV_MISSION_ACCEPTED) is not None


def test_mission_rules_set_current_clear_and_validation(sim):
    kind, gcs, _ = sim
    body = five_items()
    upload = ([(0, 16, 0, 0, 0, 0, 0, 0, 0.0)] + body) if is_ap(kind) else body
    assert gcs.upload_mission(upload) == mav.MAV_MISSION_ACCEPTED
    cur = gcs.request(lambda: gcs.conn.mav.mission_set_current_send(1, 1, 0), "MISSION_CURRENT")
    assert cur.seq == (1 if is_ap(kind) else 0)        # ArduPilot maps 0 to 1 (AP_Mission::set_current_cmd)
    cur = gcs.request(lambda: gcs.conn.mav.mission_set_current_send(1, 1, 3), "MISSION_CURRENT")
    assert cur.seq == 3
    if is_ap(kind):
        nan_item = [(0, 16, 0, 0, 0, 0, 0, 0, 0.0), (6, 16, float("nan"), 0, 0, 0, 474000000, 85460000, 100.0)]
        assert gcs.upload_mission(nan_item) == mav.MAV_MISSION_INVALID_PARAM1
        nan_yaw = [(0, 16, 0, 0, 0, 0, 0, 0, 0.0), (6, 16, 0, 0, 0, float("nan"), 474000000, 85460000, 100.0)]
        assert gcs.upload_mission(nan_yaw) == mav.MAV_MISSION_ACCEPTED   # param4 of a waypoint may be NaN
    bad_frame = [(mav.MAV_FRAME_LOCAL_NED, 16, 0, 0, 0, 0, 0, 0, 0.0)] * (2 if is_ap(kind) else 1)
    assert gcs.upload_mission(bad_frame) == mav.MAV_MISSION_UNSUPPORTED_FRAME
    if is_ap(kind):
        # AP_Mission::clear refuses while the mission runs (AUTO); out of AUTO it leaves _cmd_total 0
        ack = gcs.request(lambda: gcs.conn.mav.mission_clear_all_send(1, 1, 0), "MISSION_ACK")
        assert ack.type == mav.MAV_MISSION_ERROR
        assert gcs.set_mode("RTL").result == mav.MAV_RESULT_ACCEPTED
    ack = gcs.request(lambda: gcs.conn.mav.mission_clear_all_send(1, 1, 0), "MISSION_ACK")
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    assert len(gcs.download_mission()) == 0            # ArduPilot counts not even home after a clear


# ------------------------------------------------------------------- commands
def test_mode_commands_and_results(sim):
    kind, gcs, _ = sim
    assert gcs.set_mode("RTL").result == mav.MAV_RESULT_ACCEPTED
    assert gcs.wait("HEARTBEAT", 3, since=time.monotonic(), cond=lambda m: m.custom_mode ==
                    (11 if is_ap(kind) else (4 << 16) | (5 << 24))) is not None
    assert gcs.command_long(mav.MAV_CMD_MISSION_START).result == mav.MAV_RESULT_ACCEPTED
    assert gcs.wait("HEARTBEAT", 3, since=time.monotonic(), cond=lambda m: m.custom_mode ==
                    (10 if is_ap(kind) else (4 << 16) | (4 << 24))) is not None
    assert gcs.command_long(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == mav.MAV_RESULT_ACCEPTED
    # Disarming in the air is refused without the force code.
    refused = mav.MAV_RESULT_FAILED if is_ap(kind) else mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert gcs.command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == refused
    assert gcs.command_long(mav.MAV_CMD_DO_SET_MODE, 1, 99, 0).result in (mav.MAV_RESULT_FAILED,
                                                                         mav.MAV_RESULT_UNSUPPORTED)
    # Without the custom-mode flag: ArduPilot _set_mode_common DENIED; PX4 kept UNSUPPORTED (see autopilot.py)
    assert gcs.command_long(mav.MAV_CMD_DO_SET_MODE, 0, 10, 0).result == (
        mav.MAV_RESULT_DENIED if is_ap(kind) else mav.MAV_RESULT_UNSUPPORTED)
    assert gcs.command_long(mav.MAV_CMD_DO_FLIGHTTERMINATION, 1).result == mav.MAV_RESULT_UNSUPPORTED
    # SET_MODE (the message): ArduPilot acks it as command 11, PX4 as DO_SET_MODE.
    custom = 10 if is_ap(kind) else (4 << 16) | (4 << 24)
    ack = gcs.request(lambda: gcs.conn.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom),
                      "COMMAND_ACK")
    assert ack.command == (11 if is_ap(kind) else mav.MAV_CMD_DO_SET_MODE) and ack.result == mav.MAV_RESULT_ACCEPTED


def test_reposition_as_each_firmware_takes_it(sim):
    kind, gcs, _ = sim
    lat, lon = 474000000, 85470000
    rel = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    if is_ap(kind):
        # ArduPlane: not in GUIDED and no CHANGE_MODE flag -> FAILED; bad frame -> DENIED; with the flag -> GUIDED.
        assert gcs.command_int(mav.MAV_CMD_DO_REPOSITION, rel, -1, 0, 0, 0, lat, lon, 200).result == \
            mav.MAV_RESULT_FAILED
        assert gcs.command_int(mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_LOCAL_NED, -1, 1, 0, 0, lat, lon, 200).result \
            == mav.MAV_RESULT_DENIED
    else:
        # PX4 main (Commander.cpp): no CHANGE_MODE flag -> UNSUPPORTED, and no mode change
        assert gcs.command_int(mav.MAV_CMD_DO_REPOSITION, rel, -1, 0, 0, 0, lat, lon, 200).result == \
            mav.MAV_RESULT_UNSUPPORTED
        assert gcs.modes[-1] != "LOITER"
    ack = gcs.command_int(mav.MAV_CMD_DO_REPOSITION, rel, -1, 1, 0, 0, lat, lon, 200)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    want = 15 if is_ap(kind) else (4 << 16) | (3 << 24)       # GUIDED / PX4 Hold (AUTO.LOITER)
    assert gcs.wait("HEARTBEAT", 3, since=time.monotonic(), cond=lambda m: m.custom_mode == want) is not None
    # COMMAND_LONG form (lat/lon in degrees in params 5/6): real ArduPlane 4.7-dev answers UNSUPPORTED
    # (COMMAND_INT only; seen against its SITL); PX4 takes it.
    ack = gcs.command_long(mav.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, 47.40, 8.547, 200)
    assert ack.result == (mav.MAV_RESULT_UNSUPPORTED if is_ap(kind) else mav.MAV_RESULT_ACCEPTED)


def test_guided_mission_item(sim):
    kind, gcs, _ = sim

    def guided_item():
        return gcs.request(lambda: gcs.conn.mav.mission_item_int_send(
            1, 1, 0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 2, 1, 0, 0, 0, 0,
            474000000, 85470000, 200.0, 0), "MISSION_ACK")
    if not is_ap(kind):
        assert guided_item().type == mav.MAV_MISSION_UNSUPPORTED
        return
    assert guided_item().type == mav.MAV_MISSION_ERROR        # only in GUIDED (Mode::handle_guided_request)
    assert gcs.set_mode("GUIDED").result == mav.MAV_RESULT_ACCEPTED
    assert guided_item().type == mav.MAV_MISSION_ACCEPTED


def test_mode_change_takes_effect_in_the_physics(sim):
    kind, gcs, proc = sim
    cam = release(proc)
    try:
        time.sleep(1.0)
        p0 = gcs.wait("GLOBAL_POSITION_INT", since=time.monotonic())
        assert p0.vx > 1000 and abs(p0.vy) < 200       # flying north, toward F, in the mission
        east = gcs.command_int(mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 1, 0, 0,
                               HOME_LAT_E7, HOME_LON_E7 + 400000, 200)   # about 3 km east of home
        assert east.result == mav.MAV_RESULT_ACCEPTED

        def from_home_m(p) -> float:
            return math.hypot((p.lat - HOME_LAT_E7) * 0.0111, (p.lon - HOME_LON_E7) * 0.0111 * math.cos(0.8273))
        # Waits on what the vehicle reports, not on a guess at how long it takes (a 90 deg turn at 45 deg
        # of bank is about 4 simulated seconds; the way back some 40): each ends as soon as it is seen.
        t = time.monotonic()
        p1 = gcs.wait("GLOBAL_POSITION_INT", 60.0, since=t, cond=lambda p: p.vy > 1000 and abs(p.vx) < 400)
        assert p1 is not None                          # now east
        p1 = gcs.wait("GLOBAL_POSITION_INT", 60.0, since=t, cond=lambda p: from_home_m(p) > 350 and p.vy > 1000)
        assert p1 is not None
        assert gcs.set_mode("RTL").result == mav.MAV_RESULT_ACCEPTED
        t = time.monotonic()
        p2 = gcs.wait("GLOBAL_POSITION_INT", 120.0, since=t, cond=lambda p: from_home_m(p) < 200)
        assert p2 is not None                           # back, circling home
        assert gcs.modes[-2:] == (["GUIDED", "RTL"] if is_ap(kind) else ["LOITER", "RTL"])
    finally:
        cam.close()
