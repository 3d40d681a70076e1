"""cloud_divert: the main behaviour.  Scan, rank, divert, hand back.

Runs soarguide's guidance state machine (``soarguide.guidance``) on the
app's sky map and returns its intents.  Settings: ``[guidance]`` and
``[ranking]`` of the configuration.
"""

from __future__ import annotations

import math

from soarguide.guidance import GuidanceMachine, Inputs, hold_reason


class CloudDivert:
    name = "cloud_divert"

    def __init__(self) -> None:
        self.machine: GuidanceMachine | None = None
        self._reported = 0

    def on_start(self, ctx) -> None:
        ranking = ctx.ranking_settings()
        self.machine = GuidanceMachine(ctx.settings.guidance, ranking, ctx.sky)
        ctx.shared["guidance"] = self.machine

    def on_tick(self, ctx):
        if self.machine is None:
            self.on_start(ctx)
        v = ctx.vehicle_state
        pose = ctx.latest_pose()
        if pose is None or not math.isfinite(v.alt_rel_m):
            return []
        climb = ctx.lift_mps()   # the aircraft's climb, but not the motor's (soarguide.lift)
        a = ctx.settings.app
        # Guidance proposes diverts only where soarguide may command (armed, in the air, a take-over mode, no
        # operator override): soarguide.vehicle.authority.
        may = ctx.may_divert()
        hold = hold_reason(ctx.guidance_enabled, may.ok, may.reason)
        inputs = Inputs(t=ctx.flight_time(), north_m=pose.north_m, east_m=pose.east_m, alt_m=v.alt_rel_m,
                        heading_deg=pose.heading_deg, climb_mps=climb, detection_age_s=ctx.detection_age(),
                        enabled=not hold, hold_reason=hold, paused=not ctx.guidance_enabled,
                        scan_requested=ctx.take_scan_request(),
                        link_ok=ctx.link_ok(), destination=(a.destination_north_m, a.destination_east_m),
                        wind_ne_mps=ctx.wind_estimate(), ground_speed_mps=ctx.ground_speed_mps())
        intents = self.machine.tick(inputs)
        # Transitions go to the app's event log (dashboard, structured logs) too.
        new = self.machine.transition_count - self._reported
        for tr in self.machine.transitions[-new:] if new > 0 else []:
            ctx.event("guidance", f"{tr.from_state} -> {tr.to_state}: {tr.reason}")
        self._reported = self.machine.transition_count
        return intents

    def wants_vehicle(self, ctx) -> bool:
        return self.machine is not None and self.machine.wants_vehicle()

    def on_command_result(self, ctx, intent, ok: bool) -> None:
        if self.machine is None:
            return
        if intent.source == self.name:
            self.machine.command_result(ctx.flight_time(), intent, ok)
        elif ok:   # another plugin (or the app) now has the vehicle: one owner at a time
            self.machine.other_command(ctx.flight_time(), intent)


PLUGIN = CloudDivert
