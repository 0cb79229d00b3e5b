"""An agent's sorties (pure): their records, the battery swap between two, and what an
earlier run of the agent left of them.

A mission with an energy model (``Assignment.energy``) is flown in sorties, each from the
UAV's pad back to its pad (:mod:`uavcov.common.planning.sorties` splits the share; see
docs/sorties.md). Between two the UAV is ``swapping``: landed and disarmed on its pad,
waiting for a fresh battery. This module decides, without I/O or clocks of its own:

* :class:`SortieBook` numbers the sorties 1, 2, ... per UAV and mission (on from an
  earlier run's last, read back from the outbox) and makes the
  :class:`~uavcov.common.schema.Sortie` message of each start and end, with the energy
  the battery gave (from its remaining percentage and ``battery_wh``);
* :class:`SwapWait` is the wait on the pad: the battery counts as swapped when the
  operator says so (the ``battery_swapped`` command, refused while the battery reads less
  than the next sortie needs) or when the disarmed vehicle's battery reads fresh
  (at least :data:`FRESH_PCT`, or :data:`SWAP_RISE_PCT` above its reading on landing:
  a swapped battery, as the simulator's ``--swap-after-s`` gives); the operator's ``rtl``
  there ends the UAV's run (``recalled``: its PoIs left go to the other UAVs);
* :func:`restored` reads an earlier run's Progress and Sortie records: the PoIs it
  visited and the sortie it left open.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from uavcov.common.schema import Progress, Sortie

from .flight import CommandAnswer

__all__ = ["FRESH_PCT", "SWAP_RISE_PCT", "Restored", "SortieBook", "SwapWait", "restored"]

#: A disarmed vehicle's battery reading at least this (%) is a fresh one.
FRESH_PCT = 95.0
#: ... or reading this much (% points) above what it read when the UAV landed.
SWAP_RISE_PCT = 30.0


class SortieBook:
    """The sorties of UAV ``uav`` on mission ``mission_id``: numbered on from
    ``last_index`` (0: none yet); ``open`` is a sortie started and not ended (an earlier
    run of the agent stopped during it). ``battery_wh`` converts the battery's
    percentage into the energy used (None: not said)."""

    def __init__(self, uav: int, mission_id: str, battery_wh: float | None, *,
                 last_index: int = 0, open_sortie: Sortie | None = None) -> None:
        self.uav, self.mission_id, self.battery_wh = uav, mission_id, battery_wh
        self.last_index = last_index
        self.open: Sortie | None = open_sortie
        self._start_pct: float | None = None
        # an earlier run's open sortie: its battery at the start is not known here
        self._measured = open_sortie is None

    def start(self, *, revision: int, poi_ids: Sequence[int], predicted_wh: float,
              t_s: float, battery_pct: float | None, sent_unix_s: float) -> Sortie:
        """The next sortie starts (``poi_ids`` in flight order): its ``flying`` message."""
        self.last_index += 1
        self._start_pct, self._measured = battery_pct, True
        self.open = Sortie(uav=self.uav, mission_id=self.mission_id, revision=revision,
                           index=self.last_index, state="flying",
                           poi_ids=tuple(int(p) for p in poi_ids), visited=(),
                           predicted_wh=max(0.0, float(predicted_wh)), used_wh=None,
                           start_t_s=max(0.0, t_s), end_t_s=None,
                           sent_unix_s=max(0.0, sent_unix_s))
        return self.open

    def note_battery(self, battery_pct: float | None) -> None:
        """A battery reading during the open sortie: the first one is its start's when
        the start had none (no telemetry yet when it began); not for a sortie an earlier
        run of the agent began (its energy stays unmeasured)."""
        if self.open is not None and self._start_pct is None and self._measured:
            self._start_pct = battery_pct

    def end(self, *, visited: Sequence[int], t_s: float, battery_pct: float | None,
            sent_unix_s: float) -> Sortie | None:
        """The open sortie ended, landed (``visited``: every PoI reached so far; those of
        this sortie are kept): ``done`` when it visited all of its PoIs, else ``cut``.
        None when no sortie is open."""
        s = self.open
        if s is None:
            return None
        self.open = None
        seen = set(int(p) for p in visited)
        mine = tuple(p for p in s.poi_ids if p in seen)
        used = None
        if self.battery_wh is not None and self._start_pct is not None \
                and battery_pct is not None:
            used = max(0.0, (self._start_pct - battery_pct) / 100.0 * self.battery_wh)
        self._start_pct = None
        return Sortie(uav=s.uav, mission_id=s.mission_id, revision=s.revision, index=s.index,
                      state="done" if len(mine) == len(s.poi_ids) else "cut",
                      poi_ids=s.poi_ids, visited=mine, predicted_wh=s.predicted_wh,
                      used_wh=used, start_t_s=s.start_t_s,
                      end_t_s=max(s.start_t_s, t_s), sent_unix_s=max(0.0, sent_unix_s))


class SwapWait:
    """Landed on the pad before sortie ``next_index`` (``pois_left`` PoIs still to fly),
    waiting for the battery to be swapped; see the module docstring. ``need_pct``: what
    the battery must read for the next sortie (its energy plus the reserve, % of a full
    battery; None: not checked); ``landed_pct``: its reading on landing (None: unknown).
    Answers commands like a flight's core (:meth:`command`; ``outcome`` stays None)."""

    outcome = None

    def __init__(self, *, next_index: int, pois_left: int, need_pct: float | None,
                 landed_pct: float | None) -> None:
        self.next_index, self.pois_left = next_index, pois_left
        self.need_pct, self.landed_pct = need_pct, landed_pct
        self.battery_pct: float | None = landed_pct
        self.swapped: str | None = None   # how the swap was known, once it is
        self.recalled = False

    @property
    def over(self) -> bool:
        """The wait ended: swapped, or recalled."""
        return self.swapped is not None or self.recalled

    def observe(self, *, armed: bool, battery_pct: float | None) -> list[str]:
        """A vehicle sample: a fresh battery on a disarmed vehicle ends the wait."""
        if battery_pct is None:
            return []
        if self.landed_pct is None and self.battery_pct is None:
            self.landed_pct = battery_pct
        self.battery_pct = battery_pct
        if self.over or armed:
            return []
        rise = None if self.landed_pct is None else battery_pct - self.landed_pct
        if battery_pct >= FRESH_PCT or (rise is not None and rise >= SWAP_RISE_PCT):
            self.swapped = f"battery reads {battery_pct:.0f} %"
            return [f"battery swapped ({self.swapped}): sortie {self.next_index} next"]
        return []

    def command(self, name: str, now_s: float) -> CommandAnswer:
        """The operator's ``battery_swapped`` or ``rtl`` (or any other) while waiting."""
        del now_s
        if name == "battery_swapped":
            if self.swapped is not None:
                return CommandAnswer(True, f"already swapped ({self.swapped})")
            pct, need = self.battery_pct, self.need_pct
            if pct is not None and need is not None and pct < need:
                return CommandAnswer(False, f"the battery reads {pct:.0f} %: sortie "
                                            f"{self.next_index} needs {need:.0f} %; swap it, "
                                            "then say so again")
            self.swapped = "the operator said so"
            line = f"battery swapped (the operator said so): sortie {self.next_index} next"
            return CommandAnswer(True, f"flying sortie {self.next_index}", (line,))
        if name == "rtl":
            self.recalled = True
            line = (f"recalled by the operator while swapping: {self.pois_left} PoIs left "
                    "unflown")
            return CommandAnswer(True, "staying on its pad: its PoIs left go to the others",
                                 (line,))
        if name == "land":
            return CommandAnswer(True, "already landed on its pad: no change")
        if name in ("pause", "resume"):
            return CommandAnswer(False, "on its pad waiting for a battery swap: nothing to "
                                        f"{name}")
        raise ValueError(f"unknown command {name!r}")


@dataclass(frozen=True)
class Restored:
    """What an earlier run of the agent left of a mission: the PoIs it visited (in
    order), its last state (None: no record), its last sortie number, the sortie it left
    open (started, not ended; None) and the sorties it ended (the PoIs each reached, its
    predicted Wh)."""

    visited: tuple[int, ...]
    state: str | None
    last_index: int
    open_sortie: Sortie | None
    flown: tuple[tuple[tuple[int, ...], float], ...] = ()


def restored(progress: Sequence[Progress], sorties: Sequence[Sortie]) -> Restored:
    """:class:`Restored` from an earlier run's records, in the order kept."""
    visited: list[int] = []
    seen: set[int] = set()
    state = None
    for p in progress:
        state = p.state
        for poi in (*p.visited, *(() if p.poi_id is None else (p.poi_id,))):
            if poi not in seen:
                seen.add(poi)
                visited.append(poi)
    last, open_sortie = 0, None
    ended: dict[int, tuple[tuple[int, ...], float]] = {}
    for s in sorties:
        if s.state != "flying":
            ended[s.index] = (s.visited, s.predicted_wh)
        if s.index >= last:
            last = s.index
            open_sortie = s if s.state == "flying" else None
    return Restored(tuple(visited), state, last, open_sortie,
                    tuple(ended[i] for i in sorted(ended)))
