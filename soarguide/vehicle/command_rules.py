"""How an intent becomes vehicle calls, per firmware: the one statement of these rules.

Written without I/O (a generator that yields each vehicle call and is sent
its result), so that the service (``App.execute``, async, MAVSDK) and the
Monte Carlo (``SimCommandLink``, the emulator's firmware core, no MAVLink)
run exactly the same rules and cannot drift apart:

- permission first (``CommandAuthority``): a divert or orbit needs
  ``may_divert``, a hand-back ``may_hand_back``; the operator's own mission
  text back (``restore``) is never withheld;
- ArduPilot (``mission_style``): a divert is a waypoint inserted in the AUTO
  mission (``reaim_mission``: upload, permission asked again, the item made
  current; no mode command, since soarguide diverts only from AUTO), so
  ArduSoar keeps working; the hand-back
  uploads the operator's mission (``restore_mission``) with no mode command,
  and only an overview orbit, which put the aircraft in GUIDED, also needs
  AUTO back (``resume_mission``);
- PX4 (and orbits everywhere): DO_REPOSITION (``reposition``), which leaves
  the aircraft in PX4's LOITER (Hold) or ArduPlane's GUIDED; the hand-back
  is MISSION_START (``resume_mission``);
- every mode change a call will cause is told to the authority first
  (``expect``), so that it is not taken for an operator override; the mode
  the operator flew before the first divert is kept to hand back to.

The calls are in the local frame (metres north and east of home); each
caller turns them into its own (latitude and longitude for MAVSDK).
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Generator
from dataclasses import dataclass

from soarguide.plugins import Intent
from soarguide.vehicle.authority import CommandAuthority

REPOSITION_MODES = ("LOITER", "HOLD", "GUIDED")   # what a DO_REPOSITION leaves the aircraft in, by firmware


@dataclass(frozen=True)
class Call:
    """One vehicle call: ``name`` is a vehicle method (reaim_mission, reposition, resume_mission,
    restore_mission); ``north_m``/``east_m`` the target for the first two."""

    name: str
    north_m: float = 0.0
    east_m: float = 0.0
    search_radius_m: float | None = None


@dataclass(frozen=True)
class Outcome:
    ok: bool
    refused: str = ""       # why the command was not sent (permission), empty when it was
    unknown: bool = False   # an intent kind no rule covers


def command_calls(intent: Intent, authority: CommandAuthority, mission_style: bool,
                  wall: float) -> Generator[Call, bool, Outcome]:
    """The vehicle calls that carry out ``intent``, one at a time: send each call's result (True when the
    vehicle took it) back in; the generator's return value says how it ended.  ``wall``: the clock the
    authority's expectations use (monotonic seconds in the service, flight seconds in the Monte Carlo)."""
    a = authority
    if intent.kind == "restore":            # the operator's own mission back: never withheld
        return Outcome((yield Call("restore_mission")))
    if intent.kind not in ("divert", "orbit", "resume"):
        return Outcome(False, unknown=True)
    permission = a.may_divert() if intent.kind in ("divert", "orbit") else a.may_hand_back()
    if not permission.ok:
        return Outcome(False, refused=permission.reason)
    if intent.kind in ("divert", "orbit"):
        if a.held_mode is None and a.operator_mode is None:
            a.operator_mode = a.mode
        if mission_style and intent.kind == "divert":
            # No mode command: a divert only from AUTO makes an item current (MISSION_SET_CURRENT), so
            # nothing is expected of the mode (a change now is a person's or ArduSoar's).
            return Outcome((yield Call("reaim_mission", intent.north_m, intent.east_m,
                                       intent.data.get("search_radius_m"))))
        a.expect(REPOSITION_MODES, wall)
        ok = yield Call("reposition", intent.north_m, intent.east_m)
        if ok:
            a.held_mode = "LOITER" if a.firmware == "px4" else "GUIDED"
        return Outcome(ok)
    if mission_style:
        ok = yield Call("restore_mission")
        if ok and a.held_mode is not None and a.mode != (a.operator_mode or "AUTO"):
            # An overview orbit put the aircraft in GUIDED, where no mission flies: AUTO back at the operator's
            # current item (ArduPlane's AUTO resumes the mission, MIS_RESTART 0).
            a.expect((a.operator_mode or "AUTO",), wall)
            ok = yield Call("resume_mission")
    elif a.mode == (a.operator_mode or "MISSION"):
        ok = True   # already flying the operator's mission: no mode command to send (and none to race)
    else:
        a.expect((a.operator_mode or "MISSION",), wall)
        ok = yield Call("resume_mission")
    if ok:
        a.held_mode, a.operator_mode = None, None
    return Outcome(ok)


def run_calls(steps: Generator[Call, bool, Outcome], call: Callable[[Call], bool]) -> Outcome:
    """Drive ``command_calls`` with a synchronous vehicle (the Monte Carlo's firmware core)."""
    try:
        step = next(steps)
        while True:
            step = steps.send(call(step))
    except StopIteration as done:
        return done.value


async def run_calls_async(steps: Generator[Call, bool, Outcome], call: Callable[[Call], Awaitable[bool]]) -> Outcome:
    """Drive ``command_calls`` with an asynchronous vehicle (the service's MAVSDK vehicle)."""
    try:
        step = next(steps)
        while True:
            step = steps.send(await call(step))
    except StopIteration as done:
        return done.value
