"""End to end: the app against the simulated glider over MAVLink on 127.0.0.1.

A few simulated minutes at high speed-up: the app connects, receives
telemetry, detects the rendered clouds, diverts with acknowledged commands
(PX4-style DO_REPOSITION), the glider enters a thermal and climbs, and its
flight lasts longer than the unguided baseline in the same world.
"""

import pytest

from soarguide.closedloop import DEFAULT_WORLD, fly_sim
from soarguide.settings import load_settings


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_guided_flight_outlasts_the_baseline(tmp_path, autopilot):
    """px4: DO_REPOSITION diverts; ardupilot: the mission is re-aimed inside AUTO (ArduSoar stays on)."""
    settings = load_settings(None, [f"app.recorder_path={str(tmp_path / 'rec.jsonl')!r}"])
    r = fly_sim(settings, DEFAULT_WORLD, duration_s=450.0, speedup=40.0, autopilot=autopilot)
    assert r["frames_processed"] > 10
    assert r["diversions"] >= 1
    assert r["commands_sent"] >= 1 and r["commands_acked"] == r["commands_sent"]
    assert r["thermals_entered"] >= 1 and r["max_alt_m"] > 260.0
    assert r["flight_time_s"] > r["baseline_flight_time_s"]
    recording = (tmp_path / "rec.jsonl").read_text().splitlines()
    assert recording[0].startswith('{"type": "start"') and any('"type": "detection"' in l for l in recording)
    import json
    times = [json.loads(line)["t"] for line in recording if '"t":' in line]
    assert max(times) < 450.0 * 1.3  # every record's t is flight time, not some other clock

    if autopilot == "ardupilot":
        assert any("mission of 1 waypoint" in e for e in r["sim_events"])
    else:
        assert any("reposition to" in e for e in r["sim_events"])
