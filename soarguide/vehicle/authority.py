"""Permission to command: soarguide acts only on an aircraft it may take over, and yields to people.

Pure logic, fed by the vehicle's state each tick (``update``) and told
before each command which mode that command will cause (``expect``):

- soarguide may command only with a live link, armed, in the air, and in a
  mode it may take over from (``vehicle.takeover_modes_px4`` /
  ``vehicle.takeover_modes_ardupilot``), or in the mode its own divert put
  the aircraft in (PX4's LOITER after a reposition);
- a mode change soarguide did not make, and that is not the firmware's own
  soaring logic (ArduSoar entering THERMAL from a take-over mode and
  leaving it again), is an **operator override**: a person's RTL, LAND or
  manual mode, or a failsafe.  From then on soarguide sends nothing to the
  aircraft that changes how it flies, says so, and stays hands-off until
  the aircraft is back in a take-over mode for ``vehicle.override_clear_s``
  flight seconds, or a person re-enables it from the dashboard.
"""

from __future__ import annotations

from dataclasses import dataclass, field

REPOSITION_MODES = {"px4": ("LOITER",), "ardupilot": ("GUIDED",)}   # where a DO_REPOSITION leaves the aircraft
EXPECT_WINDOW_S = 10.0   # wall seconds in which a commanded mode change counts as ours (the heartbeat
                         # reports it within about a second, whatever the simulation's speed-up)


@dataclass
class Permission:
    ok: bool
    reason: str


@dataclass
class CommandAuthority:
    takeover_modes: dict[str, tuple[str, ...]]
    override_clear_s: float
    mode: str = "UNKNOWN"
    firmware: str = "generic"
    override: str | None = None
    operator_mode: str | None = None      # the take-over mode the aircraft was in before soarguide's first divert
    held_mode: str | None = None          # the mode soarguide's divert put it in (PX4: LOITER)
    events: list[tuple[str, str]] = field(default_factory=list)   # (kind, message), drained by the app
    _expected: dict[str, float] = field(default_factory=dict)
    _armed: bool = False
    _in_air: bool = False
    _allowed_since: float | None = None
    _thermal_from: str | None = None
    soaring_off: bool = False             # ArduPilot with SOAR_ENABLE = 0: nobody would thermal at the cloud

    def allowed(self) -> tuple[str, ...]:
        return self.takeover_modes.get(self.firmware, ())

    def expect(self, modes: tuple[str, ...], wall: float) -> None:
        """The next mode change to any of ``modes`` (within EXPECT_WINDOW_S of ``wall``) is soarguide's own."""
        for m in modes:
            self._expected[m] = wall

    def withdraw_expectations(self) -> None:
        """The command that would have caused the expected modes was refused: a change to one of them now
        is not soarguide's (a person choosing Hold a moment after a refused reposition)."""
        self._expected.clear()

    def _own_change(self, prev: str, new: str, wall: float) -> bool:
        if new in self._expected and wall - self._expected[new] <= EXPECT_WINDOW_S:
            del self._expected[new]
            if new in REPOSITION_MODES.get(self.firmware, ()):
                # soarguide's own reposition put the aircraft here, whatever its command reported (the
                # effect check missed the heartbeat, the answer came late): it is soarguide's to hand back.
                self.held_mode = new
            return True
        if self.firmware == "ardupilot":
            # ArduSoar's own switches (ArduPlane/soaring.cpp, mode_thermal.cpp): into THERMAL from AUTO, FBWB
            # or CRUISE, and back to the mode it came from.
            if new == "THERMAL" and prev in ("AUTO", "FBWB", "CRUISE"):
                self._thermal_from = prev
                return True
            if prev == "THERMAL" and new == self._thermal_from:
                return True
        return False

    def update(self, t: float, firmware: str, mode: str, armed: bool, in_air: bool, wall: float) -> None:
        """``t``: flight seconds (for override_clear_s); ``wall``: monotonic seconds (for expectations)."""
        self.firmware = firmware
        self._armed, self._in_air = armed, in_air
        prev, self.mode = self.mode, mode
        if prev != mode and prev != "UNKNOWN":
            if not self._own_change(prev, mode, wall) and self.override is None:
                self.override = f"mode changed to {mode} (from {prev}), not by soarguide"
                self.held_mode = None
                self.events.append(("operator_override", f"{self.override}: hands off"))
        if self.override is not None:
            if mode in self.allowed() and armed and in_air:
                self._allowed_since = t if self._allowed_since is None else self._allowed_since
                if t - self._allowed_since >= self.override_clear_s:
                    self.events.append(("override_cleared", f"back in {mode} for {self.override_clear_s:.0f} s: "
                                                            "soarguide may command again"))
                    self.override = None
                    self._allowed_since = None
            else:
                self._allowed_since = None

    def raise_override(self, why: str) -> None:
        """A person acted without changing the mode (a new mission uploaded from a ground station): hands off,
        as for a mode change."""
        if self.override is None:
            self.override = why
            self.held_mode = None
            self.events.append(("operator_override", f"{why}: hands off"))

    def reenable(self) -> None:
        """A person re-enables soarguide from the dashboard."""
        if self.override is not None:
            self.events.append(("override_cleared", "re-enabled from the dashboard"))
        self.override = None
        self._allowed_since = None

    def may_divert(self) -> Permission:
        if self.override is not None:
            return Permission(False, f"operator override ({self.override})")
        if not self._armed:
            return Permission(False, "not armed")
        if not self._in_air:
            return Permission(False, "not in the air")
        if self.firmware == "ardupilot" and self.soaring_off:
            return Permission(False, "SOAR_ENABLE is 0: ArduSoar would not thermal at the cloud")
        if self.mode in self.allowed() or (self.held_mode is not None and self.mode == self.held_mode):
            return Permission(True, f"in {self.mode}")
        if self.firmware == "ardupilot" and self.mode == "THERMAL":
            return Permission(False, "ArduSoar is thermalling (THERMAL); soarguide waits for it to return")
        return Permission(False, f"{self.mode} is not a mode soarguide takes over from "
                                 f"({', '.join(self.allowed()) or 'none configured'})")

    def may_restore_journal(self) -> Permission:
        """Whether a mission edit left by an earlier soarguide may be undone now (its current item moved):
        armed, in the air, and in a take-over mode, so that a restart on the ground or on a landing approach
        (RTL, LAND, manual) never sends the aircraft back to an old waypoint.  An override does not forbid
        it: the operator's own mission is what goes back, in the mode the operator chose."""
        if not (self._armed and self._in_air):
            return Permission(False, "not armed and in the air")
        # ArduSoar's own THERMAL, entered from AUTO, counts as AUTO: the restore sends no mode command, and
        # ArduSoar returns to AUTO on the operator's mission by itself.
        if self.mode not in self.allowed() and not (self.firmware == "ardupilot" and self.mode == "THERMAL"):
            return Permission(False, f"in {self.mode}, not a take-over mode ({', '.join(self.allowed()) or 'none'})")
        return Permission(True, f"in {self.mode}")

    def may_hand_back(self) -> Permission:
        """Handing back (resume) after an override is never sent: the person has the aircraft."""
        if self.override is not None:
            return Permission(False, f"operator override ({self.override})")
        if self.held_mode is not None and self.mode == self.held_mode:
            return Permission(True, f"in {self.mode}, where soarguide's divert put it")
        if self.mode in self.allowed() or self.mode == "THERMAL":
            return Permission(True, f"in {self.mode}")
        return Permission(False, f"in {self.mode}: not soarguide's to hand back")
