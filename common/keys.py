"""Every Zenoh key expression uavcov uses, built in one place (see docs/protocol.md).

Under a namespace (default ``uavcov``, ``--namespace``)::

    <ns>/uav/<id>/assignment   ground -> agent (also a queryable, for late joiners)
    <ns>/uav/<id>/tour         agent -> ground
    <ns>/uav/<id>/telemetry    agent -> ground, >= 10 Hz
    <ns>/uav/<id>/progress     agent -> ground: visited PoIs and state changes
    <ns>/uav/<id>/capture      agent -> ground: each photo the vehicle confirmed
    <ns>/uav/<id>/track        agent -> ground: the track flown while the ground was
                               out of reach, once it is back
    <ns>/uav/<id>/sortie       agent -> ground: each sortie's start and end
    <ns>/uav/<id>/command      ground -> agent: commands (landing clearance, rtl, pause,
                               resume)
    <ns>/uav/<id>/ack          agent -> ground: the answer to each command received
    <ns>/ground/mission        ground: the mission summary (also a queryable)
    <ns>/alive/uav/<id>        liveliness token of agent <id>
    <ns>/alive/ground          liveliness token of the ground station
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

__all__ = ["BEST_EFFORT_TOPICS", "DEFAULT_NAMESPACE", "UAV_TOPICS", "Delivery", "KeySpace",
           "UavTopic", "delivery"]

DEFAULT_NAMESPACE = "uavcov"

UavTopic = Literal["assignment", "tour", "telemetry", "progress", "capture", "track", "sortie",
                   "command", "ack"]
UAV_TOPICS: tuple[UavTopic, ...] = ("assignment", "tour", "telemetry", "progress", "capture",
                                    "track", "sortie", "command", "ack")

_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


@dataclass(frozen=True)
class KeySpace:
    """The key expressions of one uavcov deployment, under ``namespace``.

    ``namespace`` is one or more ``/``-separated chunks of letters, digits, ``_ . -``
    (no wildcards); ValueError names the bad chunk.
    """

    namespace: str = DEFAULT_NAMESPACE

    def __post_init__(self) -> None:
        chunks = self.namespace.split("/")
        for chunk in chunks:
            if not _CHUNK.match(chunk):
                raise ValueError(f"namespace {self.namespace!r}: chunk {chunk!r} must be "
                                 "letters, digits, '_', '.' or '-' (no wildcards)")

    # ---- one UAV ----------------------------------------------------------------------

    def uav(self, uav_id: int, topic: UavTopic) -> str:
        """``<ns>/uav/<id>/<topic>``."""
        if uav_id < 1:
            raise ValueError(f"UAV id {uav_id} must be >= 1")
        return f"{self.namespace}/uav/{uav_id}/{topic}"

    def assignment(self, uav_id: int) -> str:
        return self.uav(uav_id, "assignment")

    def tour(self, uav_id: int) -> str:
        return self.uav(uav_id, "tour")

    def telemetry(self, uav_id: int) -> str:
        return self.uav(uav_id, "telemetry")

    def progress(self, uav_id: int) -> str:
        return self.uav(uav_id, "progress")

    def capture(self, uav_id: int) -> str:
        """``<ns>/uav/<id>/capture``: the photos the vehicle confirmed."""
        return self.uav(uav_id, "capture")

    def track(self, uav_id: int) -> str:
        """``<ns>/uav/<id>/track``: the track flown out of the ground's reach."""
        return self.uav(uav_id, "track")

    def sortie(self, uav_id: int) -> str:
        """``<ns>/uav/<id>/sortie``: each sortie's start and end (energy missions)."""
        return self.uav(uav_id, "sortie")

    def command(self, uav_id: int) -> str:
        return self.uav(uav_id, "command")

    def ack(self, uav_id: int) -> str:
        """``<ns>/uav/<id>/ack``: the agent's answers to its commands."""
        return self.uav(uav_id, "ack")

    def alive_uav(self, uav_id: int) -> str:
        """The liveliness token of agent ``uav_id``."""
        if uav_id < 1:
            raise ValueError(f"UAV id {uav_id} must be >= 1")
        return f"{self.namespace}/alive/uav/{uav_id}"

    # ---- the ground -------------------------------------------------------------------

    def mission(self) -> str:
        """The mission summary (``<ns>/ground/mission``)."""
        return f"{self.namespace}/ground/mission"

    def alive_ground(self) -> str:
        """The ground station's liveliness token."""
        return f"{self.namespace}/alive/ground"

    # ---- wildcards and parsing --------------------------------------------------------

    def every_uav(self, topic: UavTopic) -> str:
        """``<ns>/uav/*/<topic>``: that topic of every UAV."""
        return f"{self.namespace}/uav/*/{topic}"

    def every_alive_uav(self) -> str:
        """``<ns>/alive/uav/*``: every agent's liveliness token."""
        return f"{self.namespace}/alive/uav/*"

    def parse_uav(self, key: str) -> tuple[int, str] | None:
        """``(uav_id, topic)`` of a ``<ns>/uav/<id>/<topic>`` or ``<ns>/alive/uav/<id>``
        key (topic ``"alive"`` for the latter); None for any other key."""
        prefix = self.namespace + "/"
        if not key.startswith(prefix):
            return None
        rest = key[len(prefix):].split("/")
        topic: str
        if len(rest) == 3 and rest[0] == "uav" and rest[2] in UAV_TOPICS:
            uav, topic = rest[1], rest[2]
        elif len(rest) == 3 and rest[0] == "alive" and rest[1] == "uav":
            uav, topic = rest[2], "alive"
        else:
            return None
        # Only the canonical spelling: "01" or non-ASCII digits would alias UAV 1's keys
        # (and slip past access-control rules written for "<ns>/uav/1/**").
        if not (uav.isascii() and uav.isdigit()) or uav.startswith("0"):
            return None
        return int(uav), topic


# ---- quality of service ---------------------------------------------------------------------

Delivery = Literal["best_effort", "reliable"]
"""How a put travels (docs/protocol.md, "Quality of service"): ``"best_effort"`` may be
dropped when the link is congested and never makes its caller wait; ``"reliable"`` is never
dropped while a link carries it, and may make its caller wait for room on a congested one."""

#: The UAV topics that may be dropped under congestion: telemetry only (10 Hz, each sample
#: supersedes the one before and carries every PoI visited so far). Every other topic,
#: those of today and any added later, is reliable.
BEST_EFFORT_TOPICS: frozenset[str] = frozenset({"telemetry"})


def delivery(key: str) -> Delivery:
    """The :data:`Delivery` of a put on ``key``, from its topic name alone:
    ``"best_effort"`` for a ``<ns>/uav/<id>/<topic>`` key whose topic is in
    :data:`BEST_EFFORT_TOPICS`, ``"reliable"`` for every other key. Every
    :class:`~uavcov.common.bus.Bus` decides each put with it (the namespace does not matter,
    so a bus needs no :class:`KeySpace`)."""
    chunks = key.split("/")
    if len(chunks) >= 4 and chunks[-3] == "uav" and chunks[-1] in BEST_EFFORT_TOPICS:
        return "best_effort"
    return "reliable"
