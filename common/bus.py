"""The message bus the ground station and the agents talk through, and its in-memory fake.

:class:`Bus` is the small interface both sides use: put, subscribe, answer queries,
query, and liveliness (a token that exists while its process is alive). The real one,
:class:`uavcov.common.zenoh_bus.ZenohBus`, is the only module that imports zenoh;
:class:`MemoryBus` (several of them joined by one :class:`MemoryNetwork`) behaves the same
within one process, for unit tests. tests/unit/test_bus_contract.py runs the same contract
against both.

Callbacks run on the bus's own threads (Zenoh's), one at a time per subscription: keep
them short (decode, then hand over to a queue). Keys are slash-separated chunks; key
expressions may use ``*`` (one chunk) and ``**`` (any number of chunks).

How a put travels is decided by its key, the same way in both implementations:
:func:`uavcov.common.keys.delivery` says best effort (telemetry: may be dropped when the
link is congested, never makes the caller wait) or reliable (everything else: never dropped
while a link carries it, may make the caller wait on a congested link). The fake models a
congested link with :meth:`MemoryNetwork.set_congested`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Protocol

from .keys import delivery

__all__ = ["AliveCallback", "Bus", "Entity", "MemoryBus", "MemoryNetwork", "QueryHandler",
           "SampleCallback", "key_matches"]

log = logging.getLogger("uavcov.bus")

SampleCallback = Callable[[str, bytes], None]
"""``callback(key, payload)`` for each sample put on a matching key."""

AliveCallback = Callable[[str, bool], None]
"""``callback(token_key, alive)``: True when the token appears, False when it goes."""

QueryHandler = Callable[[str], list[tuple[str, bytes]]]
"""``handler(query_key) -> [(reply_key, payload), ...]`` for a query matching the queryable."""


class Entity(Protocol):
    """A declared subscriber, queryable or token; ``undeclare()`` removes it."""

    def undeclare(self) -> None: ...


class Bus(Protocol):
    """Publish/subscribe, queries and liveliness over one session."""

    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key`` (no wildcards). Never raises for no listener. Best
        effort or reliable as :func:`~uavcov.common.keys.delivery` says for ``key``."""
        ...

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Entity:
        """Call ``callback`` for every sample put on a key matching ``key_expr``."""
        ...

    def serve(self, key_expr: str, handler: QueryHandler) -> Entity:
        """Answer queries whose key intersects ``key_expr`` with ``handler``'s replies."""
        ...

    def query(self, selector: str, timeout_s: float) -> list[tuple[str, bytes]]:
        """The replies of every queryable matching ``selector`` within ``timeout_s``."""
        ...

    def declare_alive(self, key: str) -> Entity:
        """A liveliness token at ``key``; it disappears when undeclared or the process
        dies."""
        ...

    def watch_alive(self, key_expr: str, callback: AliveCallback) -> Entity:
        """Call ``callback`` for tokens matching ``key_expr``: first for those alive now,
        then as they appear and disappear."""
        ...

    def close(self) -> None:
        """Close the session (its tokens disappear); idempotent."""
        ...


def _match(expr: list[str], key: list[str]) -> bool:
    if not expr:
        return not key
    head = expr[0]
    if head == "**":
        return any(_match(expr[1:], key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    return (head == "*" or head == key[0]) and _match(expr[1:], key[1:])


def key_matches(key_expr: str, key: str) -> bool:
    """Whether the concrete ``key`` matches ``key_expr`` (``*`` one chunk, ``**`` any)."""
    return _match(key_expr.split("/"), key.split("/"))


def _intersects(a: list[str], b: list[str]) -> bool:
    """Whether two key expressions share a key (wildcards on both sides)."""
    if not a or not b:
        return (not a or a == ["**"]) and (not b or b == ["**"])
    if a[0] == "**":
        return _intersects(a[1:], b) or _intersects(a, b[1:])
    if b[0] == "**":
        return _intersects(a, b[1:]) or _intersects(a[1:], b)
    head_ok = a[0] == "*" or b[0] == "*" or a[0] == b[0]
    return head_ok and _intersects(a[1:], b[1:])


class _Entry:
    def __init__(self, network: MemoryNetwork, table: str, key_expr: str, target: object,
                 owner: MemoryBus) -> None:
        self.network, self.table, self.key_expr, self.target = network, table, key_expr, target
        self.owner = owner
        self.lock = threading.Lock()  # one callback at a time per entity, as in Zenoh

    def undeclare(self) -> None:
        self.network._remove(self)


class MemoryNetwork:
    """The shared medium of several :class:`MemoryBus` sessions in one process."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._entries: dict[str, list[_Entry]] = {"sub": [], "queryable": [], "token": [],
                                                  "watch": []}
        self.congested = False

    def set_congested(self, congested: bool) -> None:
        """Model a congested link (for tests): while ``congested``, every best-effort put
        (:func:`~uavcov.common.keys.delivery`) is dropped and reliable ones are delivered.
        A real link drops best-effort samples only once its queue is full, and delays the
        reliable ones; this is its worst case, without the wait."""
        self.congested = congested

    def session(self) -> MemoryBus:
        """A new session on this network."""
        return MemoryBus(self)

    def _add(self, entry: _Entry) -> _Entry:
        with self._lock:
            self._entries[entry.table].append(entry)
            existing = list(self._entries["token"]) if entry.table == "watch" else []
            watchers = list(self._entries["watch"]) if entry.table == "token" else []
        for token in existing:
            if key_matches(entry.key_expr, token.key_expr):
                _call_alive(entry, token.key_expr, True)
        for watch in watchers:
            if key_matches(watch.key_expr, entry.key_expr):
                _call_alive(watch, entry.key_expr, True)
        return entry

    def _remove(self, entry: _Entry) -> None:
        with self._lock:
            table = self._entries[entry.table]
            if entry not in table:
                return
            table.remove(entry)
            watchers = list(self._entries["watch"]) if entry.table == "token" else []
        for watch in watchers:
            if key_matches(watch.key_expr, entry.key_expr):
                _call_alive(watch, entry.key_expr, False)

    def _snapshot(self, table: str) -> list[_Entry]:
        with self._lock:
            return list(self._entries[table])

    def _close(self, owner: MemoryBus) -> None:
        for table in ("token", "sub", "queryable", "watch"):
            for entry in self._snapshot(table):
                if entry.owner is owner:
                    self._remove(entry)


def _call_alive(entry: _Entry, key: str, alive: bool) -> None:
    callback: AliveCallback = entry.target  # type: ignore[assignment]
    with entry.lock:
        try:
            callback(key, alive)
        except Exception:  # as in Zenoh: logged, the watch goes on
            log.exception("liveliness callback failed", extra={"key": key,
                                                               "key_expr": entry.key_expr})


class MemoryBus:
    """One in-process session of a :class:`MemoryNetwork`; delivers synchronously, on the
    caller's thread (callbacks must not block on the caller)."""

    def __init__(self, network: MemoryNetwork | None = None) -> None:
        self.network = network or MemoryNetwork()
        self.closed = False

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("bus session closed")

    def put(self, key: str, payload: bytes) -> None:
        if self.closed:
            return  # like Zenoh after a lost link: dropped without an error
        if self.network.congested and delivery(key) == "best_effort":
            return  # like Zenoh's congestion control DROP on a full queue
        for entry in self.network._snapshot("sub"):
            if key_matches(entry.key_expr, key):
                callback: SampleCallback = entry.target  # type: ignore[assignment]
                with entry.lock:
                    try:
                        callback(key, bytes(payload))
                    except Exception:  # as in Zenoh: logged, never raised into put()
                        log.exception("subscriber callback failed",
                                      extra={"key": key, "key_expr": entry.key_expr})

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Entity:
        self._check_open()
        return self.network._add(_Entry(self.network, "sub", key_expr, callback, self))

    def serve(self, key_expr: str, handler: QueryHandler) -> Entity:
        self._check_open()
        return self.network._add(_Entry(self.network, "queryable", key_expr, handler, self))

    def query(self, selector: str, timeout_s: float) -> list[tuple[str, bytes]]:
        self._check_open()
        key_expr = selector.split("?", 1)[0]
        replies: list[tuple[str, bytes]] = []
        for entry in self.network._snapshot("queryable"):
            if _intersects(entry.key_expr.split("/"), key_expr.split("/")):
                handler: QueryHandler = entry.target  # type: ignore[assignment]
                with entry.lock:
                    try:
                        replies += handler(key_expr)
                    except Exception:  # as in Zenoh: logged, that queryable gives no reply
                        log.exception("query handler failed",
                                      extra={"key": key_expr, "key_expr": entry.key_expr})
        return replies

    def declare_alive(self, key: str) -> Entity:
        self._check_open()
        return self.network._add(_Entry(self.network, "token", key, None, self))

    def watch_alive(self, key_expr: str, callback: AliveCallback) -> Entity:
        self._check_open()
        return self.network._add(_Entry(self.network, "watch", key_expr, callback, self))

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.network._close(self)
