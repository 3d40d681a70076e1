"""Who holds the vehicle, and whether soarguide still owes the operator a hand-back.

Pure bookkeeping, fed by the app after each command it carried out (or
could not send), so that handing back never depends on one plugin's memory:

- **one owner at a time**: the plugin whose divert or orbit the vehicle flies
  now (``owner``).  Another plugin's command replaces it; a hand-back
  (resume) carried out ends it; a person taking over (an operator override)
  ends it at once, since the aircraft is theirs;
- **a hand-back is never dropped**: a resume the vehicle did not take (an
  error, a timeout after the vehicle layer's own retries, the link down)
  stays owed and is sent again, ``retry_s`` flight seconds later and then
  at doubling intervals up to ``max_retry_s`` (a vehicle that keeps
  refusing is not flooded), until it is carried out, a person takes over,
  or a new divert replaces the plan;
- **the operator's mission is never left edited**: while the aircraft carries
  soarguide's mission edit and nobody holds the vehicle, the restore is owed
  and sent again (``restore_due``), as a hand-back is;
- **nobody holds the vehicle without wanting it**: when the plugin holding
  the vehicle is disabled (it raised), or for ``unwanted_grace_s`` says it
  wants nothing any more (guidance IDLE after a re-aim the vehicle refused,
  while PX4 still holds at the earlier aim; an orbit carried out after the
  loiter had let go), the app owes the hand-back itself, because nobody
  else will send it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from soarguide.plugins import Intent

HANDBACK_RETRY_S = 5.0    # flight seconds before a hand-back the vehicle did not take is tried again
HANDBACK_MAX_RETRY_S = 60.0   # flight seconds: the longest wait between such attempts
UNWANTED_GRACE_S = 2.0    # flight seconds an owner may want nothing (four guidance ticks to choose again)
APP_SOURCE = "app"        # the source of intents the app sends on its own behalf


@dataclass
class VehicleControl:
    retry_s: float = HANDBACK_RETRY_S
    max_retry_s: float = HANDBACK_MAX_RETRY_S
    unwanted_grace_s: float = UNWANTED_GRACE_S
    owner: str | None = None      # the plugin whose divert or orbit the vehicle flies now
    owed: Intent | None = None    # a hand-back not carried out yet
    _tried_at: float = -math.inf
    _failures: int = 0            # hand-backs the vehicle has not taken in a row
    _unwanted_since: float | None = None   # when the owner began to want nothing
    _restore_tried_at: float = -math.inf
    _restore_failures: int = 0

    def carried_out(self, t: float, intent: Intent, ok: bool) -> None:
        """After ``App.execute``: what the vehicle now flies, and whether a hand-back is still owed."""
        if intent.kind in ("divert", "orbit") and ok:
            self.owner, self.owed, self._failures = intent.source or "?", None, 0
        elif intent.kind == "resume":
            if ok:
                self.owner, self.owed, self._failures = None, None, 0
            else:
                self.owed, self._tried_at, self._failures = intent, t, self._failures + 1

    def person_took_over(self) -> None:
        """An operator override: the aircraft is a person's; soarguide holds nothing and owes nothing but the
        operator's mission text, which the app restores on its own path."""
        self.owner, self.owed, self._failures = None, None, 0

    def _backoff_s(self, failures: int) -> float:
        """Flight seconds before the next attempt after ``failures`` in a row: doubling, capped."""
        return min(self.retry_s * 2.0 ** max(0, failures - 1), self.max_retry_s)

    def wait_s(self) -> float:
        """Flight seconds from the last failed attempt to the next."""
        return self._backoff_s(self._failures)

    def due(self, t: float, disabled: dict[str, str], owner_wants: bool = True,
            held_for_nobody: bool = False) -> Intent | None:
        """The hand-back to send now, if any (spaced as ``wait_s`` says).  ``disabled``: the plugin host's
        disabled plugins with why; ``owner_wants``: whether the owner still wants what it had flown;
        ``held_for_nobody``: the aircraft is in the mode soarguide's own reposition put it in although no
        command of soarguide's is counted as carried out (PX4's Hold after a reposition reported failed or
        answered late): handed back, since nobody else will."""
        if self.owner is None and held_for_nobody and self.owed is None:
            self.owed = Intent("resume", "the aircraft holds where soarguide sent it, for nobody: handed back to "
                               "its mission", source=APP_SOURCE)
            self._tried_at = -math.inf
        if self.owner is None or owner_wants:
            self._unwanted_since = None
        elif self._unwanted_since is None:
            self._unwanted_since = t
        if self.owner is not None and self.owed is None:
            why = None
            if self.owner in disabled:
                why = f"{self.owner} was disabled ({disabled[self.owner]})"
            elif self._unwanted_since is not None and t - self._unwanted_since >= self.unwanted_grace_s:
                why = f"{self.owner} no longer wants what the vehicle flies"
            if why is not None:
                self.owed = Intent("resume", f"{why}: the vehicle handed back to its mission", source=APP_SOURCE)
                self._tried_at = -math.inf
        if self.owed is None or t - self._tried_at < self.wait_s():
            return None
        self._tried_at = t
        return self.owed

    def restore_due(self, t: float, edit_on_board: bool) -> bool:
        """Whether to send the operator's mission back now: owed while the aircraft carries soarguide's
        mission edit and nobody holds the vehicle (a person took over, a hand-back or a restore did not
        take, an upload stopped half way when the link dropped), tried again at the hand-back's doubling
        intervals until the edit is gone."""
        if not edit_on_board:
            self._restore_tried_at, self._restore_failures = -math.inf, 0
            return False
        if self.owner is not None:
            return False
        if self._restore_failures and t - self._restore_tried_at < self._backoff_s(self._restore_failures):
            return False
        self._restore_tried_at, self._restore_failures = t, self._restore_failures + 1
        return True

    def snapshot(self, edit_on_board: bool = False) -> dict[str, str | None]:
        return {"owner": self.owner, "handback_owed": None if self.owed is None else self.owed.reason,
                "restore_owed": ("the operator's mission is not yet back on the aircraft (soarguide's edit is "
                                 "on board): it is sent again until it is") if edit_on_board and self.owner is None
                else None}
