"""The autopilot's wind estimate: each firmware's own message and convention (soarguide/vehicle/wind.py), the
emulator sending it as each firmware does, and the app's fallback when none is sent."""

import math

import pytest

from soarguide.vehicle.wind import wind_from_deg, wind_ne_from


def test_ardupilots_wind_gives_where_the_wind_comes_from_unwrapped():
    """GCS_MAVLINK_Plane::send_wind: direction = degrees(atan2f(-wind.y, -wind.x)) of the air's NED velocity.
    Air moving east (a west wind) is sent as -90, not 270."""
    air_n, air_e = 0.0, 4.0
    sent = math.degrees(math.atan2(-air_e, -air_n))
    assert sent == pytest.approx(-90.0)
    n, e = wind_ne_from("WIND", {"direction": sent, "speed": 4.0, "speed_z": 0.0})
    assert (n, e) == pytest.approx((air_n, air_e), abs=1e-9)
    assert wind_from_deg(n, e) == pytest.approx(270.0)


def test_px4s_wind_cov_is_the_airs_velocity():
    n, e = wind_ne_from("WIND_COV", {"wind_x": -3.0, "wind_y": 1.0, "wind_z": 0.0, "var_horiz": 0.1})
    assert (n, e) == (-3.0, 1.0)
    # The same air through both firmwares' messages reads the same.
    ap = wind_ne_from("WIND", {"direction": math.degrees(math.atan2(-1.0, 3.0)), "speed": math.hypot(3, 1)})
    assert ap == pytest.approx((n, e), abs=1e-9)


@pytest.mark.parametrize("message, fields", [("WIND", {"direction": float("nan"), "speed": 3.0}),
                                             ("WIND_COV", {"wind_x": float("inf"), "wind_y": 0.0}),
                                             ("WIND_COV", {"wind_x": 300.0, "wind_y": 0.0}),
                                             ("WIND", {"speed": 3.0})])
def test_an_unusable_estimate_is_refused(message, fields):
    with pytest.raises((ValueError, KeyError)):
        wind_ne_from(message, fields)


@pytest.mark.parametrize("firmware, message, absent", [("ardupilot", "WIND", "WIND_COV"), ("px4", "WIND_COV", "WIND")])
def test_the_emulator_streams_each_firmwares_own_wind_message(firmware, message, absent):
    """ArduPlane: WIND in its EXTRA3 stream group (1 Hz); PX4: WIND_COV (0.5 Hz in the normal mode); neither
    sends the other's."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from soarguide.sim.emulator.personality import make_personality
    p = make_personality(firmware, 50.0, 350.0, 250.0)
    assert message in p.default_streams and absent not in p.default_streams
    if firmware == "ardupilot":
        assert "WIND" in p.stream_groups[mav.MAV_DATA_STREAM_EXTRA3]


@pytest.mark.parametrize("firmware, message", [("ardupilot", "WIND"), ("px4", "WIND_COV")])
def test_the_emulator_encodes_the_wind_as_the_firmware_does(firmware, message):
    """The message the emulator sends decodes, by the app's rule for that firmware, to the wind its physics
    blows (3 m/s toward the south-east here)."""
    import numpy as np
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from soarguide.experiments.day import Day, load_day
    from soarguide.experiments.guided_flight import build_core
    from soarguide.sim.air import Atmosphere, Columns
    from soarguide.sim.emulator.autopilot import AutopilotEmulator

    sc = load_day("cumulus-day", [f"firmware={firmware}"])
    empty = Columns(*(np.zeros(0) for _ in Columns.__dataclass_fields__))
    day = Day(Atmosphere(1500.0, 2.0, -2.0, 2.2, empty), 1500.0, 1.0, 0.0, 3.0)
    core = build_core(sc, day, sc.airframe.polar_params())
    emu = AutopilotEmulator(core, [], lambda: 0.0)
    sent = {}

    class Mav:
        def __getattr__(self, name):
            return lambda *args: sent.setdefault(name, args)

    class Link:
        conn = type("Conn", (), {"mav": Mav()})()

    emu.send(Link(), message)
    args = sent[message.lower() + "_send"]
    cls = mav.MAVLink_wind_message if message == "WIND" else mav.MAVLink_wind_cov_message
    assert wind_ne_from(message, cls(*args).to_dict()) == pytest.approx((-2.0, 2.2), abs=1e-6)


def test_the_app_uses_a_fresh_estimate_and_says_when_it_has_none():
    """Guidance gets the autopilot's wind while it keeps coming (ctx.wind_estimate, the cloud_divert input);
    without one, or once it is older than WIND_MAX_AGE_S, guidance aims at the clouds and the app says so
    once per change."""
    import asyncio
    import time

    from fakes import FakeVehicle
    from soarguide.app import WIND_MAX_AGE_S, App
    from soarguide.settings import load_settings

    async def go():
        app = App(load_settings(None, ["app.plugins=['cloud_divert']"]), FakeVehicle())
        said = lambda: [e for e in app.events if e["kind"] == "wind_estimate"]  # noqa: E731
        assert app.plugin_ctx.wind_estimate() is None and app.plugin_ctx.wind_estimate() is None
        assert len(said()) == 1 and "aims at the clouds" in said()[0]["message"]
        s = app.vehicle.state
        s.wind_n_mps, s.wind_e_mps, s.wind_t, s.wind_source = 0.0, 4.0, time.monotonic(), "WIND"
        assert app.plugin_ctx.wind_estimate() == (0.0, 4.0)
        assert len(said()) == 2 and "from 270 deg at 4.0 m/s" in said()[1]["message"]
        assert app.snapshot()["vehicle"]["wind"] == {"from_deg": 270.0, "speed_mps": 4.0, "source": "WIND"}
        s.wind_t = time.monotonic() - WIND_MAX_AGE_S - 1.0
        assert app.plugin_ctx.wind_estimate() is None and len(said()) == 3
    asyncio.run(go())
