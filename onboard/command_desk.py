"""The agent's desk for the ground's and the operator's commands (see
:mod:`uavcov.onboard.agent_node`, step 5): each command answered once, resends answered
alike, applied on the main thread to whatever answers them now (the flight's core, or
between two sorties the wait for a battery swap)."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Protocol

from uavcov.common.schema import Assignment, Command, CommandAck, SchemaError, decode_as

from .autopilot.base import ItemKind, MissionItem
from .flight import CommandAnswer, FlightCore, FlightMission, Outcome

__all__ = ["CommandDesk", "Responder"]

log = logging.getLogger("uavcov.onboard.agent")


class Responder(Protocol):
    """What answers commands: :class:`~uavcov.onboard.flight.FlightCore`, or
    :class:`~uavcov.onboard.sortie_book.SwapWait` between two sorties."""

    @property
    def outcome(self) -> Outcome | None: ...

    def command(self, name: str, now_s: float) -> CommandAnswer: ...


class CommandDesk:
    """This UAV's commands: each valid one for its mission gets exactly one CommandAck
    through ``ack``, and a resend (the same ``seq`` and command) the same answer again
    without being applied twice (a restarted ground numbers from 1 again:
    :meth:`forget`). Until :meth:`attach` gives it the flight's core, a command is
    answered at once, on the bus thread, by a stand-in core on the ground (a UAV that has
    not taken off) and kept, to be replayed into the real core; from then on it is queued
    and applied on the main thread by :meth:`handle`. After :meth:`close` an ended
    flight answers for itself."""

    def __init__(self, a: Assignment, ack: Callable[[CommandAck], None],
                 wall: Callable[[], float]) -> None:
        self.uav, self.mission_id = a.uav, a.mission_id
        self._ack, self._wall = ack, wall
        self._lock = threading.Lock()
        self._answers: dict[tuple[int, str], CommandAnswer] = {}
        self._queue: list[Command] = []
        self._applied_early: list[str] = []  # to replay into the real core
        stand_in = FlightMission(a.uav, 0.0, 0.0, 1.0, 1.0, tuple(
            MissionItem(ItemKind.WAYPOINT, poi_id=p) for p in a.poi_ids))
        self.early = FlightCore(stand_in)  # answers before the flight starts
        self._core: Responder | None = None
        self._closed = False

    def offer(self, key: str, payload: bytes) -> None:
        """A payload on the command key (a bus thread): decoded, checked, answered or
        queued. An invalid one, or one for another UAV or mission, is logged and dropped
        without an ack."""
        try:
            command = decode_as(payload, Command, key)
        except SchemaError as exc:
            log.warning("invalid command dropped: %s", exc, extra={
                "uav": self.uav, "key": exc.source, "field": exc.field,
                "problem": exc.problem})
            return
        if command.uav != self.uav or command.mission_id != self.mission_id:
            log.warning("command dropped: not for this UAV's mission", extra={
                "uav": self.uav, "key": key, "command_uav": command.uav,
                "mission_id": command.mission_id, "seq": command.seq})
            return
        with self._lock:
            if self._closed:  # an ended flight's answers no longer change
                ended = self._core or self.early
                self._answer(command, ended.command if ended.outcome is not None else
                             lambda name, now_s: CommandAnswer(False, "the flight is over"),
                             early=False)
            elif self._core is not None:
                self._queue.append(command)
            else:
                self._answer(command, self.early.command, early=True)

    def attach(self, core: Responder, now_s: float) -> list[str]:
        """The flight's core from now on (main thread), or between two sorties the wait
        for a battery swap: the commands applied before the first are replayed into it;
        its progress lines."""
        with self._lock:
            self._core = core
            replay, self._applied_early = self._applied_early, []
        lines: list[str] = []
        for name in replay:
            lines += core.command(name, now_s).lines
        return lines

    def handle(self, now_s: float) -> list[str]:
        """Apply and answer the commands queued since the last call (main thread, with a
        core attached); their progress lines."""
        with self._lock:
            queued, self._queue = self._queue, []
            core = self._core
        lines: list[str] = []
        for command in queued:
            assert core is not None
            with self._lock:
                lines += self._answer(command, core.command, early=False, now_s=now_s)
        return lines

    def close(self, now_s: float) -> list[str]:
        """The flight is over: the last queued commands are answered; later ones are
        answered at once (an ended flight's answers no longer change)."""
        lines = self.handle(now_s) if self._core is not None else []
        with self._lock:
            self._closed = True
        return lines

    def forget(self) -> None:
        """Forget the answered sequence numbers (the ground restarted)."""
        with self._lock:
            self._answers.clear()

    def _answer(self, command: Command, respond: Callable[[str, float], CommandAnswer], *,
                early: bool, now_s: float = 0.0) -> list[str]:
        """Apply ``command`` with ``respond`` (a core's :meth:`FlightCore.command`) unless
        it is a resend, and acknowledge it (under the lock); the progress lines of a first
        application."""
        key = (command.seq, command.command)
        answer = self._answers.get(key)
        repeat = answer is not None
        if answer is None:
            answer = respond(command.command, now_s)
            self._answers[key] = answer
            if early:
                self._applied_early.append(command.command)
        log.info("command %s (seq %d)%s: %s", command.command, command.seq,
                 " again" if repeat else "", answer.message, extra={
                     "uav": self.uav, "seq": command.seq, "command": command.command,
                     "accepted": answer.accepted, "repeat": repeat})
        self._ack(CommandAck(uav=self.uav, mission_id=self.mission_id, seq=command.seq,
                             command=command.command, accepted=answer.accepted,
                             message=answer.message[:500], sent_unix_s=max(0.0, self._wall())))
        return [] if repeat or early else list(answer.lines)
