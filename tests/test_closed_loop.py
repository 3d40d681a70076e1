"""End to end: the app against the emulated autopilot over MAVLink on 127.0.0.1, both personalities.

A ground station on the simulator's second link watches what the vehicle did:
the mode sequence it flew, and the mission on board before and after, item
by item.  A few simulated minutes at high speed-up: the app connects, detects
the rendered clouds, diverts (PX4: DO_REPOSITION into Hold; ArduPlane: a
waypoint inserted in the mission, AUTO kept so ArduSoar can thermal), hands
back, and its flight outlasts the unguided baseline in the same world.  A third case flies PX4
with the thermal_loiter plugin, which circles the lift itself and shares the vehicle with guidance.
"""

import asyncio
import json
import socket

import pytest

from groundstation import GroundStation, item_tuple
from soarguide.closedloop import (DEFAULT_WORLD, baseline_flight_time, closed_loop_settings, free_port,
                                  start_sim_vehicle)
from soarguide.service import run_app
from soarguide.settings import load_settings
from soarguide.sim.scenario import load_scenario

DURATION_S, SPEEDUP = 560.0, 20.0   # long enough for ArduSoar to climb to SOAR_ALT_MAX and return to AUTO
# The ArduPilot case used to fail now and then (AUTO only, never THERMAL): the guidance loop ticked every
# 0.5 wall s, 20 flight s at 40x, and lift too weak for ArduSoar made the app give the cloud up.  Both are
# fixed (docs/app.md, "Guidance"); 20x is kept for margin on a slower machine.


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot", "px4+thermal_loiter"])
def test_guided_flight_on_each_firmware(tmp_path, autopilot):
    # PX4 has no soaring controller: with thermal_loiter, soarguide circles the lift itself, and the loiter
    # and the guidance machine must share the vehicle (one owner at a time, soarguide/vehicle/control.py).
    autopilot, _, extra_plugin = autopilot.partition("+")
    overrides = [f"app.recorder_path={str(tmp_path / 'rec.jsonl')!r}"]
    if extra_plugin:
        overrides.append(f"app.plugins=['cloud_divert','{extra_plugin}','geofence_guard','flight_recorder']")
    gcs_port = free_port(socket.SOCK_DGRAM)
    gcs = GroundStation(gcs_port)
    # The simulator's own end leaves time for the app's start and its hand-back on a loaded machine.
    sim = start_sim_vehicle(DEFAULT_WORLD, SPEEDUP, DURATION_S + 120.0, autopilot=autopilot, gcs_port=gcs_port)
    try:
        assert gcs.wait_heartbeat() is not None
        mission_before = [item_tuple(m) for m in gcs.download_mission()]
        current_before = gcs.wait("MISSION_CURRENT").seq
        settings = closed_loop_settings(load_settings(None, overrides), sim, SPEEDUP, load_scenario(str(DEFAULT_WORLD)))
        snap = asyncio.run(run_app(settings, DURATION_S, web=False))
        mission_after = [item_tuple(m) for m in gcs.download_mission()]
        current_after = gcs.request(lambda: None, "MISSION_CURRENT").seq
        modes = list(gcs.modes)
    finally:
        summary = sim.stop()
        gcs.close()

    assert snap["detector"]["frames"] > 10
    assert snap["detector"]["method"] == "tile_classifier", snap["detector"]   # the default, no fallback
    # Every frame analysed with its pose's horizon, and no tile flagged while mostly below it (the demo's
    # 900 s flight flagged 97 such tiles in banks before the detectors took the horizon; issue #25).
    assert snap["detector"]["frames_with_horizon"] > 10 and snap["detector"]["ground_flags"] == 0
    assert snap["guidance"]["diversions"] >= 1
    v = snap["vehicle"]
    # The autopilot's wind estimate arrives in its own message, through MAVSDK's raw MAVLink access.
    assert v["wind"] is not None and v["wind"]["source"] == ("WIND_COV" if autopilot == "px4" else "WIND"), v["wind"]
    assert v["autopilot"] == ("PX4" if autopilot == "px4" else "ARDUPILOT")
    assert v["commands_sent"] >= 1 and v["commands_acked"] == v["commands_sent"]
    # How soarguide diverted, as the autopilot received it: PX4 by DO_REPOSITION (192), ArduPilot by a
    # mission upload (the re-aim) and never a DO_REPOSITION, which would put ArduPlane in GUIDED.
    sent = summary["actions"]["app"]
    repositions = [a for a in sent if a[1] in ("COMMAND_INT", "COMMAND_LONG") and a[2] == 192]
    uploads = [a for a in sent if a[1] == "MISSION_COUNT"]
    if autopilot == "px4":
        assert repositions and not uploads
    else:
        assert uploads and not repositions
    # What the vehicle did, as the ground station saw it.
    if autopilot == "px4":
        assert modes[0] == "MISSION" and "LOITER" in modes and modes[-1] == "MISSION"
    else:
        assert modes[0] == "AUTO" and "THERMAL" in modes and "GUIDED" not in modes and modes[-1] == "AUTO"
    if extra_plugin:
        # The loiter circled the lift (its orbits are DO_REPOSITIONs too), guidance waited for it, and the
        # books say nobody holds the vehicle once the app has handed it back.
        assert any(c["source"] == "thermal_loiter" and c["kind"] == "orbit" and c["ok"] for c in snap["commands"])
        assert snap["commands"][-1]["kind"] == "resume" and snap["commands"][-1]["ok"]
        assert snap["control"] == {"owner": None, "handback_owed": None, "restore_owed": None}
    assert mission_after == mission_before                # the operator's mission, item by item
    assert current_after == current_before
    # And what it gained: it climbed, and outlasted the same glider left alone in the same world.
    assert summary["max_alt_m"] > 300.0
    assert min(summary["flight_time_s"], DURATION_S) > baseline_flight_time(DEFAULT_WORLD, DURATION_S, autopilot)
    recording = (tmp_path / "rec.jsonl").read_text().splitlines()
    assert recording[0].startswith('{"type": "start"') and any('"type": "detection"' in line for line in recording)
    times = [json.loads(line)["t"] for line in recording if '"t":' in line]
    assert max(times) < DURATION_S * 1.3     # every record's t is flight time, not some other clock


def test_only_the_flight_over_event_stops_a_demo_not_the_summary_line():
    """The sim's summary line carries a "flight_over" field too; taking it for the event called into the
    app's closed event loop after every fly-sim run (a traceback on stderr)."""
    import subprocess
    import sys

    from soarguide.closedloop import SimProcess

    lines = [json.dumps({"event": "ready"}), json.dumps({"event": "flight_over", "flight_time_s": 512.0}),
             json.dumps({"event": "summary", "flight_over": False, "flight_time_s": 900.0})]
    script = f"import time; time.sleep(0.5); print({chr(10).join(lines)!r})"   # after the callback is set
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    sim = SimProcess(proc, 0, 0)
    seen = []
    sim.on_flight_over(seen.append)
    proc.wait(timeout=30)
    summary = sim.stop()
    assert [m["flight_time_s"] for m in seen] == [512.0]
    assert summary["flight_time_s"] == 900.0
