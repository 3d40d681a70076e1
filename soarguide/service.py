"""The service's entry point: connect to the vehicle, run the app until it stops, hand the link back.

``soarguide run`` calls ``run_app`` against a real or SITL autopilot; the
closed-loop harness (``soarguide.closedloop``) calls the same function
against the simulated one.  Nothing here knows of the simulated world: a
simulator is only recognised by the speed-up it publishes (SIM_SPEEDUP), as
ArduPilot SITL does.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import signal
from typing import Any

from soarguide.settings import ConfigError, Settings


def agree_time_scale(settings: Settings, sim_speedup: float | None) -> tuple[Settings, str | None]:
    """Settings whose ``app.time_scale`` matches the simulator's SIM_SPEEDUP, and a note saying so.

    Flight-second timeouts (commit, search, override clearing) are wall seconds times ``app.time_scale``,
    so they are only right when it equals the simulator's speed-up.  A real aircraft publishes no
    SIM_SPEEDUP: the configured value stands.  The default 1.0 gives way to the simulator's figure; any
    other configured value that disagrees is refused (raises ``ConfigError``, exit 2) rather than guessed at.
    """
    configured = settings.app.time_scale
    if sim_speedup is None or math.isclose(configured, sim_speedup, rel_tol=1e-6):
        return settings, None
    if not math.isclose(configured, 1.0):
        raise ConfigError(f"the simulator runs {sim_speedup:g}x the wall clock (its SIM_SPEEDUP) but "
                           f"app.time_scale is {configured:g}: leave app.time_scale unset, or set it to "
                           f"{sim_speedup:g} (--set app.time_scale={sim_speedup:g})")
    note = (f"the simulator runs {sim_speedup:g}x the wall clock (its SIM_SPEEDUP): flight times and "
            f"timeouts use app.time_scale = {sim_speedup:g}")
    return dataclasses.replace(settings, app=dataclasses.replace(settings.app, time_scale=sim_speedup)), note


async def run_app(settings: Settings, duration_s: float | None, web: bool, on_ready=None) -> dict[str, Any]:
    """Connect, run the service (``duration_s`` flight seconds, or until SIGINT/SIGTERM), hand back; the
    final snapshot (with ``stopped_by``: the signal, if one stopped it).  Raises ``VehicleError`` when no
    autopilot is heard or another soarguide holds the link, ``ConfigError`` on a time-scale mismatch."""
    from soarguide.app import App
    from soarguide.vehicle.lock import LinkInUse, acquire as acquire_link_lock
    from soarguide.vehicle.mavsdk_vehicle import MavsdkVehicle, VehicleError, silence_mavsdk_logs

    silence_mavsdk_logs()
    try:
        link_lock = acquire_link_lock(settings.vehicle.url)
    except LinkInUse as exc:
        raise VehicleError(str(exc)) from None
    vehicle = MavsdkVehicle(settings.vehicle.url, settings.vehicle.connect_timeout_s, settings.vehicle.command_retries,
                            settings.vehicle.divert_method, settings.app.time_scale,
                            journal_path=settings.vehicle.journal_path)
    try:
        await vehicle.connect()
    except BaseException:
        link_lock.close()
        raise
    try:
        settings, time_note = agree_time_scale(settings, await vehicle.read_sim_speedup())
    except ConfigError:
        await vehicle.close()
        link_lock.close()
        raise
    vehicle.set_time_scale(settings.app.time_scale)
    vehicle.start_telemetry()
    app = App(settings, vehicle)
    if time_note:
        app.event("time_scale", time_note)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, app.stop, sig.name)
        except (NotImplementedError, RuntimeError):
            pass
    if on_ready is not None:
        on_ready(app)
    try:
        snap = await app.run(duration_s, web=web)
    finally:
        await vehicle.close()
        link_lock.close()
    return snap
