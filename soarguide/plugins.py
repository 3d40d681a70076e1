"""Mission plugins: small classes with a name and a few hooks that return intents.

A plugin never talks to MAVSDK.  It returns ``Intent`` objects from its
hooks; the app turns the surviving intents into vehicle commands in one
place (``soarguide.app``).  A plugin that raises is disabled with a log line;
the others go on.

Hooks (all optional):

- ``on_start(ctx)``: once, after the vehicle is connected;
- ``on_detection(ctx, record)``: after each detected frame entered the sky map;
- ``on_tick(ctx) -> list[Intent]``: about twice a second;
- ``filter_intent(ctx, intent) -> Intent | None``: veto or change another
  plugin's intent (a geofence);
- ``on_command_result(ctx, intent, ok)``: after every intent was carried
  out or not, whichever plugin proposed it (``intent.source``; the app's
  own hand-backs say ``"app"``), so that a plugin whose plan another one
  replaced knows it; ``intent.data["superseded"]`` marks one that lost the
  arbitration (not sent, not refused by the vehicle);
- ``wants_vehicle(ctx) -> bool``: whether the plugin still wants the
  divert or orbit it had carried out; the app hands back for an owner that
  wants nothing any more (without the hook a plugin is taken at its word);
- ``on_stop(ctx)``: at shutdown (flush files).

Plugins are found by name in the shipped ``plugins/`` folder (a module
``plugins/NAME.py`` defining ``PLUGIN``), in folders named in
``app.plugin_dirs``, or in the ``soarguide.plugins`` entry-point group, so
a third party can ship one in its own package.  Never in the current
working directory.
"""

from __future__ import annotations

import copy
import importlib.util
import logging
import math
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Protocol

from soarguide.resources import shipped_path

log = logging.getLogger("soarguide.plugins")

# The shipped plugins only: never the current working directory, so that starting soarguide from a folder
# that happens to hold a plugins/ directory runs nobody's code.  More folders come from ``app.plugin_dirs``.
PLUGIN_DIRS = [shipped_path("plugins")]


@dataclass
class Intent:
    """What a plugin wants the vehicle to do."""

    kind: str                       # "divert", "orbit", "resume"
    reason: str
    north_m: float = 0.0            # target in the local frame (divert, orbit)
    east_m: float = 0.0
    source: str = ""
    data: dict[str, Any] = field(default_factory=dict)


# One voice to the vehicle: vetoes act first (``filter_intent``), then at most one intent per decision, by
# kind: handing back (the operator's plan) before thermalling or an overview (orbit) before diverting.
INTENT_PRIORITY = {"resume": 3, "orbit": 2, "divert": 1}


def arbitrate(intents: list[Intent], on_event=None) -> list[Intent]:
    """The one intent of this decision (the highest priority, the first among equals); others dropped, said."""
    if len(intents) <= 1:
        return intents
    winner = max(intents, key=lambda i: INTENT_PRIORITY.get(i.kind, 0))
    for other in intents:
        if other is not winner and on_event is not None:
            on_event("intent_superseded", f"{other.source}: {other.kind} ({other.reason}) gave way to "
                                          f"{winner.source}: {winner.kind}")
    return [winner]


class PluginContext:
    """What a plugin sees: the vehicle's state (a copy), the sky map, the settings, notes shared between
    plugins, and a way to say things.  Not the vehicle and not the app's internals: a plugin returns intents
    and the app alone turns them into commands."""

    def __init__(self, app: Any) -> None:
        self._app = app

    @property
    def settings(self) -> Any:
        return self._app.settings

    @property
    def vehicle_state(self) -> Any:
        return copy.copy(self._app.vehicle.state)

    @property
    def sky(self) -> Any:
        return self._app.sky

    @property
    def shared(self) -> dict[str, Any]:
        return self._app.shared

    @property
    def guidance_enabled(self) -> bool:
        return self._app.guidance_enabled

    def may_divert(self) -> Any:
        """Whether soarguide may command the aircraft now, with the reason (soarguide.vehicle.authority)."""
        return self._app.authority.may_divert()

    def lift_mps(self) -> float:
        """The aircraft's climb that is lift, m/s: 0 while the motor runs and just after (soarguide.lift)."""
        return self._app.lift.lift_mps

    def wind_estimate(self) -> tuple[float, float] | None:
        """The autopilot's wind estimate (north, east, m/s the air moves toward), None when it sends none."""
        return self._app.wind_estimate()

    def latest_pose(self) -> Any:
        return self._app.latest_pose()

    def ground_speed_mps(self) -> float:
        """The aircraft's ground speed from its NED velocity (12 m/s, a typical cruise, until one is known)."""
        vn, ve, _ = self._app.vehicle.state.velocity_ned
        speed = math.hypot(vn, ve)
        return speed if math.isfinite(speed) and speed > 1.0 else 12.0

    def flight_time(self) -> float:
        return self._app.flight_time()

    def detection_age(self) -> float:
        return self._app.detection_age()

    def link_ok(self) -> bool:
        return self._app.link_ok()

    def take_scan_request(self) -> bool:
        return self._app.take_scan_request()

    def ranking_settings(self) -> Any:
        return self._app.ranking_settings()

    def settings_dict(self) -> dict:
        return self._app.settings_dict()

    def event(self, kind: str, message: str) -> None:
        self._app.event(kind, message)


class MissionPlugin(Protocol):
    name: str


class PluginError(RuntimeError):
    pass


def _from_folder(name: str, dirs: list[Path]) -> Any | None:
    for d in dirs:
        path = d / f"{name}.py"
        if path.is_file():
            spec = importlib.util.spec_from_file_location(f"soarguide_plugin_{name}", path)
            if spec is None or spec.loader is None:
                continue
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            if not hasattr(module, "PLUGIN"):
                raise PluginError(f"plugin {name!r} ({path}) defines no PLUGIN class")
            return module.PLUGIN
    return None


def _from_entry_points(name: str) -> Any | None:
    for ep in entry_points(group="soarguide.plugins"):
        if ep.name == name:
            return ep.load()
    return None


def load_plugins(names: tuple[str, ...] | list[str], extra_dirs: tuple[str, ...] | list[str] = ()) -> list[Any]:
    """Instantiate the plugins named in ``app.plugins`` from the shipped folder, the folders named in
    ``app.plugin_dirs`` and the ``soarguide.plugins`` entry points; unknown names are an error."""
    dirs = PLUGIN_DIRS + [Path(d).expanduser() for d in extra_dirs]
    out = []
    for name in names:
        cls = _from_folder(name, dirs) or _from_entry_points(name)
        if cls is None:
            raise PluginError(f"app.plugins: no plugin named {name!r} in {', '.join(map(str, dirs))} "
                              "or the soarguide.plugins entry points")
        out.append(cls())
    return out


class PluginHost:
    """Calls hooks on every live plugin; a plugin that raises is disabled, not fatal."""

    def __init__(self, plugins: list[Any], on_event=None) -> None:
        self.plugins = list(plugins)
        self.disabled: dict[str, str] = {}
        self._on_event = on_event or (lambda *a, **k: None)

    def _call(self, plugin: Any, hook: str, *args: Any) -> Any:
        fn = getattr(plugin, hook, None)
        if fn is None:
            return None
        try:
            return fn(*args)
        except Exception as exc:
            name = getattr(plugin, "name", type(plugin).__name__)
            self.disabled[name] = f"{hook}: {exc!r}"
            self.plugins.remove(plugin)
            log.error("event=plugin_disabled plugin=%s hook=%s error=%r", name, hook, exc)
            self._on_event("plugin_disabled", f"{name} disabled after {hook} raised {exc!r}")
            return None

    def broadcast(self, hook: str, *args: Any) -> None:
        for p in list(self.plugins):
            self._call(p, hook, *args)

    def wants_vehicle(self, name: str, ctx: Any) -> bool:
        """Whether the live plugin ``name`` still wants what it had the vehicle fly (True without the hook;
        False when it is not live: a disabled plugin wants nothing)."""
        for p in list(self.plugins):
            if getattr(p, "name", None) == name:
                if not hasattr(p, "wants_vehicle"):
                    return True
                return bool(self._call(p, "wants_vehicle", ctx)) and p in self.plugins
        return False

    def tick(self, ctx: Any) -> list[Intent]:
        intents: list[Intent] = []
        for p in list(self.plugins):
            for intent in self._call(p, "on_tick", ctx) or []:
                intent.source = intent.source or getattr(p, "name", "?")
                intents.append(intent)
        kept = []
        for proposed in intents:
            intent = proposed
            for p in list(self.plugins):
                if intent is None:
                    break
                if hasattr(p, "filter_intent"):
                    result = self._call(p, "filter_intent", ctx, intent)
                    intent = result if p in self.plugins else intent
            if intent is not None:
                kept.append(intent)
            else:   # vetoed: its plugin learns it was not carried out, as for a refused command
                self.broadcast("on_command_result", ctx, proposed, False)
        chosen = arbitrate(kept, self._on_event)
        for intent in kept:
            if intent not in chosen:   # not sent, and not for the vehicle's sake: its plugin may ask again
                intent.data["superseded"] = True
                self.broadcast("on_command_result", ctx, intent, False)
        return chosen
