"""The firmware command rules the service and the Monte Carlo share (soarguide.vehicle.command_rules)."""

from soarguide.plugins import Intent
from soarguide.vehicle.authority import CommandAuthority
from soarguide.vehicle.command_rules import command_calls, run_calls


def authority(firmware, mode):
    a = CommandAuthority({"px4": ("MISSION",), "ardupilot": ("AUTO", "CRUISE", "FBWB")}, 30.0)
    a.update(0.0, firmware, mode, True, True, 0.0)
    return a


def calls(intent, a, mission_style, accept=True):
    seen = []

    def vehicle(call):
        seen.append(call.name)
        return accept
    return run_calls(command_calls(intent, a, mission_style, 0.0), vehicle), seen


def test_ardupilot_diverts_inside_auto_and_hands_back_without_a_mode_command():
    a = authority("ardupilot", "AUTO")
    out, seen = calls(Intent("divert", "cloud", 900.0, 100.0, data={"search_radius_m": 150.0}), a, True)
    assert out.ok and seen == ["reaim_mission"] and a.held_mode is None and a.operator_mode == "AUTO"
    out, seen = calls(Intent("resume", "lift ended"), a, True)
    assert out.ok and seen == ["restore_mission"] and a.operator_mode is None   # AUTO continues, THERMAL too


def test_an_overview_orbit_on_ardupilot_needs_auto_back_after_the_mission():
    a = authority("ardupilot", "AUTO")
    out, seen = calls(Intent("orbit", "360 deg overview"), a, True)
    assert out.ok and seen == ["reposition"] and a.held_mode == "GUIDED"
    a.update(1.0, "ardupilot", "GUIDED", True, True, 0.5)        # expected: not an override
    assert a.override is None
    out, seen = calls(Intent("resume", "overview done"), a, True)
    assert out.ok and seen == ["restore_mission", "resume_mission"] and a.held_mode is None


def test_px4_repositions_into_loiter_and_hands_back_with_mission_start():
    a = authority("px4", "MISSION")
    out, seen = calls(Intent("divert", "cloud", 900.0, 100.0), a, False)
    assert out.ok and seen == ["reposition"] and a.held_mode == "LOITER"
    a.update(1.0, "px4", "LOITER", True, True, 0.5)
    assert a.override is None and a.may_divert().ok               # its own LOITER is soarguide's to command
    out, seen = calls(Intent("resume", "lift ended"), a, False)
    assert out.ok and seen == ["resume_mission"] and a.held_mode is None and a.operator_mode is None


def test_a_failed_hand_back_keeps_what_soarguide_holds():
    a = authority("px4", "MISSION")
    calls(Intent("divert", "cloud", 900.0, 100.0), a, False)
    a.update(1.0, "px4", "LOITER", True, True, 0.5)
    out, seen = calls(Intent("resume", "lift ended"), a, False, accept=False)
    assert not out.ok and seen == ["resume_mission"] and a.held_mode == "LOITER"   # still ours to hand back


def test_after_an_override_only_the_operators_mission_text_goes_out():
    a = authority("ardupilot", "AUTO")
    calls(Intent("divert", "cloud", 900.0, 100.0), a, True)
    a.update(1.0, "ardupilot", "RTL", True, True, 100.0)
    assert a.override is not None
    for kind in ("divert", "orbit", "resume"):
        out, seen = calls(Intent(kind, "x"), a, True)
        assert not out.ok and out.refused.startswith("operator override") and seen == []
    out, seen = calls(Intent("restore", "operator override: the operator's mission back"), a, True)
    assert out.ok and seen == ["restore_mission"]
    out, seen = calls(Intent("land", "?"), a, True)
    assert out.unknown and seen == []


def test_no_mode_command_when_the_aircraft_already_flies_the_operators_mode():
    """PX4 back in MISSION already (the loiter's orbit never took): no MISSION_START to send, none to race a
    person's choice of mode with."""
    a = authority("px4", "MISSION")
    calls(Intent("divert", "cloud", 900.0, 100.0), a, False)
    out, seen = calls(Intent("resume", "lift ended"), a, False)
    assert out.ok and seen == []
    a = authority("ardupilot", "AUTO")
    calls(Intent("orbit", "360 deg overview"), a, True)      # held GUIDED, but the aircraft reads AUTO
    out, seen = calls(Intent("resume", "overview done"), a, True)
    assert out.ok and seen == ["restore_mission"]


def test_a_refused_reposition_withdraws_what_it_expected_and_a_late_one_is_soarguides():
    a = authority("px4", "MISSION")
    a.expect(("LOITER",), 0.0)
    a.withdraw_expectations()                                 # the reposition was refused
    a.update(1.0, "px4", "LOITER", True, True, 0.5)           # a person chose Hold a moment later
    assert a.override is not None and a.held_mode is None
    b = authority("px4", "MISSION")
    out, _ = calls(Intent("divert", "cloud", 900.0, 100.0), b, False, accept=False)   # counted as failed...
    assert not out.ok and b.held_mode is None
    b.update(1.0, "px4", "LOITER", True, True, 0.5)           # ...but the aircraft went to Hold all the same
    assert b.override is None and b.held_mode == "LOITER" and b.may_hand_back().ok


def test_a_mission_changed_from_the_ground_is_an_override():
    a = authority("ardupilot", "AUTO")
    a.raise_override("the mission on the aircraft was changed by someone else")
    assert a.override and not a.may_divert().ok and not a.may_hand_back().ok
    out, seen = calls(Intent("divert", "cloud", 900.0, 100.0), a, True)
    assert not out.ok and seen == [] and "operator override" in out.refused


def test_missions_compare_by_meaning_as_a_real_arduplane_reads_them_back():
    """Real ArduPlane returns a frame-6 item in frame 3, home and DO_JUMP in frame 0, altitudes cut to the
    centimetre, and flags no item current: still the same mission (a field-by-field comparison made the
    next start call the journal's edit 'neither soarguide's edit nor the original')."""
    from soarguide.vehicle import journal
    sent = [dict(seq=0, frame=0, command=16, current=1, autocontinue=1, param1=0.0, param2=0.0, param3=0.0,
                 param4=0.0, x=473977000, y=85456000, z=488.0, mission_type=0),
            dict(seq=1, frame=6, command=16, current=0, autocontinue=1, param1=0.0, param2=15.0, param3=0.0,
                 param4=0.0, x=474000000, y=85460000, z=123.456, mission_type=0),
            dict(seq=2, frame=2, command=177, current=0, autocontinue=1, param1=1.0, param2=1.0, param3=0.0,
                 param4=0.0, x=0, y=0, z=0.0, mission_type=0)]
    back = [dict(d, frame={6: 3, 2: 0}.get(d["frame"], d["frame"]), current=0,
                 z=int(d["z"] * 100) / 100.0) for d in sent]
    back[0]["x"] += 5                      # home moved (ArduPilot rewrites item 0)
    assert journal.same_items(sent, back, skip_home=True)
    assert not journal.same_items(sent, back)                                       # home counts when asked
    moved = [dict(d) for d in back]
    moved[1]["z"] = 123.5
    assert not journal.same_items(sent, moved, skip_home=True)                       # a real change is one
    # 629.16 m goes out as float32 629.15997 and ArduPilot keeps 62915 cm: still the same item
    cut = [dict(d) for d in sent]
    cut[1]["z"], back[1]["z"] = 629.16, 629.15
    assert journal.same_items(cut, back, skip_home=True)
    absolute = [dict(d) for d in back]
    absolute[1]["frame"] = 0
    assert not journal.same_items(sent, absolute, skip_home=True)                    # AMSL is not relative
    one = journal.with_one_current(back, 2, lambda **f: f)
    assert [d["current"] for d in one] == [0, 0, 1] and [d["seq"] for d in one] == [0, 1, 2]


def test_the_hand_back_goes_to_the_item_the_aircraft_would_be_on_now():
    """Once ArduPlane has passed soarguide's divert waypoint it flies on through the operator's items: the
    hand-back must not send it back to the item it was on at the first divert."""
    from soarguide.vehicle.mavsdk_vehicle import MavsdkVehicle
    v = MavsdkVehicle("udpin://0.0.0.0:1")
    v._original_current, v._divert_at, v._edit = 2, 2, [object()] * 7   # divert inserted before item 2
    v.state.mission_current = 2            # flying to the divert: the operator's item 2 is next
    assert v._operator_item_now() == 2
    v.state.mission_current = 4            # past it, on the edit's item 4 = the operator's item 3
    assert v._operator_item_now() == 3


def test_an_upload_cut_off_by_a_crash_is_recognised_as_soarguides_own():
    """soarguide killed mid-upload on ArduPilot (items written as they arrive): the mission on board is
    half the new edit over the one before.  The next start must recognise it as its own and restore, not
    call it 'neither soarguide's edit nor the original' and leave it flying."""
    from soarguide.vehicle import journal
    wp = lambda n, z: dict(seq=0, frame=6, command=16, current=0, autocontinue=1, param1=0.0, param2=0.0,
                           param3=0.0, param4=0.0, x=474000000 + n, y=85460000, z=z, mission_type=0)
    home = dict(wp(0, 488.0), frame=0)
    previous = [home, wp(1, 200.0), wp(2, 210.0), wp(3, 220.0)]
    new = [home, wp(1, 200.0), wp(9, 300.0), wp(2, 210.0), wp(3, 220.0)]
    cut = [home, wp(1, 200.0), wp(9, 300.0), wp(3, 220.0)]        # items 0-2 written, 3 still the old one
    assert journal.half_written(cut, new, previous, skip_home=True)
    assert journal.half_written(new, new, previous, skip_home=True) and journal.half_written(previous, new, previous, True)
    someone = [home, wp(5, 250.0), wp(6, 260.0)]
    assert not journal.half_written(someone, new, previous, skip_home=True)


def test_a_divert_never_goes_in_after_the_operators_last_item():
    """Seen under load in the ArduPilot closed loop: a divert right after soarguide's own hand-back read a
    MISSION_CURRENT still counting the edit's items (2 in a home + one waypoint mission), appended the divert
    after the operator's last item, and ArduPlane went to RTL on reaching it."""
    from soarguide.vehicle.mavsdk_vehicle import MavsdkVehicle
    real = MavsdkVehicle._real_item
    assert real(2, 2) == 1          # stale: the operator's only waypoint, not after it
    assert real(1, 2) == 1 and real(3, 5) == 3 and real(0, 5) == 1
    assert real(7, 5) == 4 and real(1, 1) == 1
