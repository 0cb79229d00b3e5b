"""Operator commands to the fleet (pure): ``rtl``, ``pause``, ``resume``, and their acks.

An operator request (from the dashboard or ``ground-station rtl/pause/resume``) names a
command and its UAVs (or all of them). :class:`CommandTracker` turns it into one
:class:`~uavcov.common.schema.Command` per UAV (each with its own ``seq``), re-sends those
not acknowledged every ``resend_s``, and completes the request when every UAV has answered
with a :class:`~uavcov.common.schema.CommandAck` or ``timeout_s`` has passed. A UAV out of
contact (its radio link dropped) is not skipped: its command is *queued*, answered at
once as such, and sent again every ``resend_s`` until the agent acknowledges it or
``queue_s`` has passed (:meth:`CommandTracker.tick` returns what expired). It reads no
clock (``now_s`` is the ground's wall time) and does no I/O; the station sends what it
returns and hands each finished request's :class:`CommandResult` to its ``done``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from uavcov.common.errors import InputError
from uavcov.common.schema import Command, CommandAck

__all__ = ["OPERATOR_COMMANDS", "CommandRequest", "CommandResult", "CommandTracker", "Queued",
           "UavAnswer", "parse_request"]

#: What an operator may ask (``land`` is the ground's own landing clearance);
#: ``battery_swapped`` tells a UAV waiting on its pad between two sorties that its
#: battery was changed.
OPERATOR_COMMANDS = ("rtl", "pause", "resume", "battery_swapped")


@dataclass(frozen=True)
class UavAnswer:
    """One UAV's answer: ``accepted`` and the agent's ``message``; ``answered`` False when
    no ack came (or the command was not sent: the UAV is done, lost or offline)."""

    uav: int
    accepted: bool
    answered: bool
    message: str
    queued: bool = False  # out of contact: sent again until it answers or expires

    def to_dict(self) -> dict[str, Any]:
        return {"uav": self.uav, "accepted": self.accepted, "answered": self.answered,
                "message": self.message, "queued": self.queued}


@dataclass(frozen=True)
class CommandResult:
    """A finished request: its command and every targeted UAV's answer."""

    command: str
    answers: tuple[UavAnswer, ...]

    @property
    def ok(self) -> bool:
        """Every UAV answered and accepted (and there was at least one)."""
        return bool(self.answers) and all(a.accepted for a in self.answers)

    @property
    def queued(self) -> tuple[int, ...]:
        """The UAVs whose command waits for them to be back in contact."""
        return tuple(a.uav for a in self.answers if a.queued)

    def to_dict(self) -> dict[str, Any]:
        return {"command": self.command, "ok": self.ok,
                "answers": [a.to_dict() for a in self.answers]}


@dataclass
class CommandRequest:
    """``command`` for ``uavs`` (None: every UAV of the mission); ``done`` is called once,
    on the station's thread, with the result."""

    command: str
    uavs: tuple[int, ...] | None
    done: Callable[[CommandResult], None] = field(default=lambda _result: None)
    source: str = "operator"


def parse_request(doc: Any, fleet: tuple[int, ...], source: str) -> tuple[str, tuple[int, ...] |
                                                                          None]:
    """``(command, uavs)`` of a request document ``{"command": "rtl", "uavs": [2]}`` or
    ``{"command": "pause", "all": true}``; InputError naming ``source`` and the field."""
    if not isinstance(doc, dict):
        raise InputError(source, "request", "must be a JSON object")
    command = doc.get("command")
    if command not in OPERATOR_COMMANDS:
        raise InputError(source, "command", f"{command!r} is not one of "
                                            f"{', '.join(OPERATOR_COMMANDS)}")
    every = doc.get("all", False)
    if not isinstance(every, bool):
        raise InputError(source, "all", f"{every!r} must be true or false")
    unknown = set(doc) - {"command", "uavs", "all"}
    if unknown:
        raise InputError(source, sorted(unknown)[0], "unknown field")
    uavs = doc.get("uavs")
    if every:
        if uavs is not None:
            raise InputError(source, "uavs", "give either uavs or all, not both")
        return command, None
    if not isinstance(uavs, list) or not uavs:
        raise InputError(source, "uavs", f"{uavs!r} must be a non-empty list of UAV ids "
                                         "(or give all: true)")
    out: list[int] = []
    for u in uavs:
        if isinstance(u, bool) or not isinstance(u, int) or u not in fleet:
            raise InputError(source, "uavs", f"{u!r} is not a UAV of this mission "
                                             f"(ids {list(fleet)})")
        if u not in out:
            out.append(u)
    return command, tuple(out)


#: A request and its result, once every targeted UAV answered (or timed out).
Finished = tuple[CommandRequest, CommandResult]


@dataclass
class Queued:
    """A command to a UAV out of contact, sent again until ``deadline_s``."""

    uav: int
    seq: int
    command: str
    queued_s: float
    deadline_s: float


@dataclass
class _Pending:
    request: CommandRequest
    targets: tuple[int, ...]
    started_s: float
    seqs: dict[int, int]                      # uav -> seq of its Command
    answers: dict[int, UavAnswer]
    last_sent_s: float


class CommandTracker:
    """Requests in flight; see the module docstring. ``mission_id`` goes into every
    Command; ``resend_s`` and ``timeout_s`` are wall seconds; Commands are numbered from
    ``first_seq`` (the station starts from its start time in ms, so that the numbers keep
    growing across its restarts and an agent never takes a new command for a resend)."""

    def __init__(self, mission_id: str, *, resend_s: float = 1.0, timeout_s: float = 5.0,
                 queue_s: float = 120.0, first_seq: int = 1) -> None:
        self.mission_id = mission_id
        self.resend_s = resend_s
        self.timeout_s = timeout_s
        self.queue_s = queue_s
        self._seq = first_seq - 1
        self._pending: list[_Pending] = []
        self._by_seq: dict[int, tuple[_Pending, int]] = {}
        self.queued: dict[int, Queued] = {}  # seq -> a command waiting for its UAV
        self._queue_sent_s = 0.0

    def next_seq(self) -> int:
        """A fresh Command sequence number (shared with the ground's landing clearances)."""
        self._seq += 1
        return self._seq

    def start(self, request: CommandRequest, reachable: dict[int, str | None],
              now_s: float, out_of_contact: frozenset[int] = frozenset()) -> tuple[
                  list[Command], list[Finished]]:
        """Begin ``request``. ``reachable``: every UAV of the mission -> None if a command
        can reach it now, else why not ("lost", "done", ...); a UAV of ``out_of_contact``
        gets its command queued. Returns the Commands to send and, if nothing waits for
        an answer, the request's result at once."""
        targets = tuple(reachable) if request.uavs is None else request.uavs
        pending = _Pending(request, targets, now_s, {}, {}, now_s)
        commands = []
        for uav in targets:
            why_not = reachable.get(uav, "not in this mission")
            if why_not is None and uav in out_of_contact:
                seq = self.next_seq()
                self.queued[seq] = Queued(uav, seq, request.command, now_s,
                                          now_s + self.queue_s)
                pending.answers[uav] = UavAnswer(
                    uav, False, False, f"queued: UAV {uav} is out of contact; sent again "
                    f"every {self.resend_s:g} s until it answers, for {self.queue_s:g} s",
                    queued=True)
                commands.append(self._command(uav, seq, request.command, now_s))
                continue
            if why_not is not None:
                pending.answers[uav] = UavAnswer(uav, False, False, f"not sent: UAV {uav} "
                                                                    f"is {why_not}")
                continue
            seq = self.next_seq()
            pending.seqs[uav] = seq
            self._by_seq[seq] = (pending, uav)
            commands.append(self._command(uav, seq, request.command, now_s))
        if not commands:
            return [], [(request, self._result(pending))]
        self._pending.append(pending)
        return commands, []

    def on_ack(self, ack: CommandAck) -> tuple[UavAnswer | None, list[Finished]]:
        """An agent's ack: its answer (None if it matches no request in flight: a late or
        repeated ack, or the ack of a landing clearance) and the requests it completed."""
        if ack.mission_id != self.mission_id:
            return None, []
        q = self.queued.get(ack.seq)
        if q is not None and q.uav == ack.uav and q.command == ack.command:
            del self.queued[ack.seq]
            return UavAnswer(q.uav, ack.accepted, True, ack.message), []
        found = self._by_seq.get(ack.seq)
        if found is None:
            return None, []
        pending, uav = found
        if uav != ack.uav or ack.command != pending.request.command or uav in pending.answers:
            return None, []
        answer = UavAnswer(uav, ack.accepted, True, ack.message)
        pending.answers[uav] = answer
        return answer, self._completed()

    def tick_queued(self, now_s: float) -> tuple[list[Command], list[Queued]]:
        """Time passing for the queued commands: those to send again, and those whose
        deadline passed without an answer (no longer sent)."""
        expired = [q for q in self.queued.values() if now_s >= q.deadline_s]
        for q in expired:
            del self.queued[q.seq]
        if not self.queued or now_s - self._queue_sent_s < self.resend_s:
            return [], expired
        self._queue_sent_s = now_s
        return [self._command(q.uav, q.seq, q.command, now_s)
                for q in self.queued.values()], expired

    def tick(self, now_s: float) -> tuple[list[Command], list[Finished]]:
        """Time passing: the Commands to send again, and the requests timed out now."""
        resend: list[Command] = []
        for p in self._pending:
            if now_s - p.started_s >= self.timeout_s:
                for uav in p.targets:
                    p.answers.setdefault(uav, UavAnswer(
                        uav, False, False, f"no answer from UAV {uav} within "
                                           f"{self.timeout_s:g} s"))
            elif now_s - p.last_sent_s >= self.resend_s:
                p.last_sent_s = now_s
                resend += [self._command(u, s, p.request.command, now_s)
                           for u, s in p.seqs.items() if u not in p.answers]
        return resend, self._completed()

    @property
    def in_flight(self) -> int:
        """Requests still waiting for answers."""
        return len(self._pending)

    def _completed(self) -> list[Finished]:
        done = [p for p in self._pending if len(p.answers) == len(p.targets)]
        for p in done:
            self._pending.remove(p)
            for seq in p.seqs.values():
                self._by_seq.pop(seq, None)
        return [(p.request, self._result(p)) for p in done]

    def _command(self, uav: int, seq: int, command: str, now_s: float) -> Command:
        return Command(uav=uav, mission_id=self.mission_id, seq=seq, command=command,
                       sent_unix_s=now_s)

    @staticmethod
    def _result(p: _Pending) -> CommandResult:
        return CommandResult(p.request.command, tuple(p.answers[u] for u in p.targets))
