"""The :class:`~uavcov.common.bus.Bus` over Eclipse Zenoh 1.10 — the only module that imports zenoh.

:class:`ZenohSettings` says how to join the network (mode, listen/connect endpoints, an
operator's JSON5 config file for TLS, ACL and so on); :func:`zenoh_config` turns them into a
``zenoh.Config`` and :func:`open_bus` opens a :class:`ZenohBus` on it. Multicast scouting is
always off: sessions find each other only through explicit ``connect`` endpoints (gossip
over those links is allowed). docs/protocol.md describes the deployments.

Each put travels as :func:`uavcov.common.keys.delivery` says for its key, with the Zenoh
settings of :data:`QOS`: telemetry best effort (congestion control DROP), everything else
reliable (BLOCK, a higher priority, express); docs/protocol.md "Quality of service" gives
the reasons and what a congested or broken link does to each.

A process that opened a :class:`ZenohBus` must :meth:`~ZenohBus.close` it (``with`` or
``try/finally`` in the main thread): Zenoh's callback threads are non-daemon, and an
interpreter whose session is still open hangs at exit; ``atexit`` is too late.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, get_args

import zenoh

from .bus import AliveCallback, Entity, QueryHandler, SampleCallback
from .errors import InputError, UavcovError
from .keys import Delivery, delivery

__all__ = ["QOS", "ConnectRetry", "Mode", "ZenohBus", "ZenohSettings", "open_bus",
           "zenoh_config"]

log = logging.getLogger("uavcov.bus")

Mode = Literal["router", "peer", "client"]
MODES: tuple[str, ...] = get_args(Mode)

#: Where a router or a peer listens when neither the flags nor the config file say (loopback
#: only; Zenoh's own defaults are every interface, ``tcp/[::]:7447`` and ``tcp/[::]:0``).
DEFAULT_LISTEN: dict[str, tuple[str, ...]] = {
    "router": ("tcp/127.0.0.1:7447",),
    "peer": ("tcp/127.0.0.1:0",),
    "client": (),
}

#: Every payload uavcov puts is a msgpack map (common/schema.py).
ENCODING = "application/msgpack"

#: Pause between attempts of a client that finds no router (s).
CLIENT_RETRY_S = 0.1

#: The Zenoh settings of each :data:`~uavcov.common.keys.Delivery` class, given to every
#: ``Session.put`` (docs/protocol.md, "Quality of service"):
#:
#: * best effort (telemetry): congestion control DROP (a full transmission queue drops the
#:   sample after ``wait_before_drop``, 1 ms), priority DATA (Zenoh's default), batched;
#: * reliable (everything else): congestion control BLOCK (a full queue makes the put wait,
#:   at most ``wait_before_close``, 5 s, then Zenoh closes that link), priority DATA_HIGH
#:   (a queue of its own: never behind a backlog of telemetry, and a BLOCK put waiting
#:   there never holds up the DROP ones, zenoh#2584), express (sent at once, not held for a
#:   batch: these are the rare messages someone is waiting for).
#:
#: Every sample goes on the link's reliable channel (Zenoh's default): ``Session.put`` has
#: no reliability setting, and declared publishers, which have one, lost puts behind the
#: ground's access control (tests/integration/test_secure_fleet.py failed with them). DROP
#: is what makes telemetry droppable.
QOS: dict[Delivery, dict[str, Any]] = {
    "best_effort": {"congestion_control": zenoh.CongestionControl.DROP,
                    "priority": zenoh.Priority.DATA, "express": False},
    "reliable": {"congestion_control": zenoh.CongestionControl.BLOCK,
                 "priority": zenoh.Priority.DATA_HIGH, "express": True},
}

_ENDPOINT = re.compile(r"^(?P<proto>[a-z][a-z0-9-]*)/(?P<addr>[^?#]+)(?:[?#].*)?$")
_PORTED = ("tcp", "udp", "tls", "quic", "ws")


@dataclass(frozen=True)
class ConnectRetry:
    """How fast a lost or refused ``connect`` link is retried (Zenoh ``connect/retry``):
    first after ``period_init_ms``, then times ``period_increase_factor`` up to ``period_max_ms``.
    Zenoh's defaults (1 s, 4 s) resume a flow ~4 s after a router restart; these ~0.5 s.

    A client whose link is lost retries for as long as its session is open (Zenoh's
    reconnection loop has no limit; each round tries every ``connect`` endpoint once), so an
    agent is back within ``period_max_ms`` (plus the handshake) of the link's return,
    however long the outage (tests/integration/test_link_relay_zenoh.py measures it)."""

    period_init_ms: int = 250
    period_max_ms: int = 1000
    period_increase_factor: float = 2.0


@dataclass(frozen=True)
class ZenohSettings:
    """How one process joins the Zenoh network.

    ``mode``, ``listen`` and ``connect`` override the config file's only when given (None /
    empty); without either, the mode is Zenoh's default (peer) and a router or peer listens
    on loopback (:data:`DEFAULT_LISTEN`). ``config_file``: an operator's Zenoh JSON5 config
    (TLS, authentication, access control...). ``lease_ms``: how long a silent link is kept
    before its peer counts as gone (ms; Zenoh's default 10,000). ``connect_retry``: applied
    unless the file sets ``connect/retry``; None keeps Zenoh's default.
    """

    mode: Mode | None = None
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: Path | None = None
    lease_ms: int | None = None
    connect_retry: ConnectRetry | None = field(default_factory=ConnectRetry)


# ---- configuration ------------------------------------------------------------------------------


def _zenoh_message(exc: BaseException) -> str:
    """Zenoh's error text without its Rust source locations and wrappers."""
    text = str(exc)
    inner = re.search(r'msg: "((?:[^"\\]|\\.)*)"', text)
    if inner:
        text = inner.group(1).replace('\\"', '"')
    text = re.sub(r"\s+at \S+\.rs:\d+\.?", "", text)
    return " ".join(text.split()).strip()


def _check_endpoints(flag: str, endpoints: tuple[str, ...]) -> None:
    for endpoint in endpoints:
        m = _ENDPOINT.match(endpoint)
        ok = m is not None
        if m is not None and m.group("proto") in _PORTED:
            host, sep, port = m.group("addr").rpartition(":")
            ok = bool(sep and host and port.isdigit() and int(port) <= 65535)
        if not ok:
            raise InputError("zenoh settings", flag, f"{endpoint!r} is not an endpoint such as "
                             "tcp/127.0.0.1:7447 (<protocol>/<host>:<port>)")


def _insert(config: zenoh.Config, key: str, value: Any, flag: str) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise InputError("zenoh settings", flag, f"{value!r}: {_zenoh_message(exc)}") from None


def _get(config: zenoh.Config, key: str) -> Any:
    return json.loads(config.get_json(key))


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    """The ``zenoh.Config`` of ``settings``; InputError names the file or flag at fault
    (with zenoh's message) for a bad config file, mode, endpoint or lease."""
    if settings.mode is not None and settings.mode not in MODES:
        raise InputError("zenoh settings", "--mode", f"{settings.mode!r} is not one of "
                         f"{', '.join(MODES)}")
    if settings.lease_ms is not None and not settings.lease_ms > 0:
        raise InputError("zenoh settings", "--lease-ms", f"{settings.lease_ms} must be positive")
    _check_endpoints("--listen", settings.listen)
    _check_endpoints("--connect", settings.connect)
    if settings.config_file is not None:
        path = settings.config_file
        if not path.is_file():
            raise InputError(str(path), "--zenoh-config", "no such file")
        try:
            config = zenoh.Config.from_file(str(path))
        except zenoh.ZError as exc:
            raise InputError(str(path), "--zenoh-config", _zenoh_message(exc)) from None
    else:
        config = zenoh.Config()
    defaults = zenoh.Config()

    if settings.mode is not None:
        _insert(config, "mode", settings.mode, "--mode")
    mode = _get(config, "mode") or "peer"
    if settings.listen:
        _insert(config, "listen/endpoints", list(settings.listen), "--listen")
    elif _get(config, "listen/endpoints") == _get(defaults, "listen/endpoints"):
        _insert(config, "listen/endpoints", list(DEFAULT_LISTEN[mode]), "--listen")
    if settings.connect:
        _insert(config, "connect/endpoints", list(settings.connect), "--connect")
    if settings.lease_ms is not None:
        _insert(config, "transport/link/tx/lease", settings.lease_ms, "--lease-ms")
    retry = settings.connect_retry
    if retry is not None and _get(config, "connect/retry") is None:
        _insert(config, "connect/retry", {
            "period_init_ms": retry.period_init_ms, "period_max_ms": retry.period_max_ms,
            "period_increase_factor": retry.period_increase_factor}, "connect_retry")
    # Never multicast: it leaves loopback, is unreliable in containers and delays opening.
    _insert(config, "scouting/multicast/enabled", False, "scouting")
    # Without multicast there is nothing to wait for at open (zenoh's default waits 500 ms);
    # explicit endpoints and gossip work on in the background.
    if _get(config, "scouting/delay") in (None, _get(defaults, "scouting/delay")):
        _insert(config, "scouting/delay", 0, "scouting")
    return config


# ---- the bus ------------------------------------------------------------------------------------


class _Declared:
    """A subscriber, queryable or token; ``undeclare()`` is idempotent and never raises.

    The bus holds it until then: a zenoh ``LivelinessToken`` whose Python object is garbage
    collected is undeclared at once (callback subscribers and queryables would live on)."""

    def __init__(self, bus: ZenohBus, what: str, key_expr: str,
                 undeclare: Callable[[], object]) -> None:
        self._bus, self._what, self._key_expr, self._undeclare = bus, what, key_expr, undeclare
        self._lock = threading.Lock()
        self._done = False
        bus._hold(self)

    def undeclare(self) -> None:
        with self._lock:
            if self._done:
                return
            self._done = True
        self._bus._release(self)
        try:
            self._undeclare()
        except zenoh.ZError as exc:  # the session was closed meanwhile: already gone
            log.debug("undeclare failed", extra={"entity": self._what, "key_expr": self._key_expr,
                                                 "error": _zenoh_message(exc)})


class ZenohBus:
    """:class:`~uavcov.common.bus.Bus` over one Zenoh session (see the module docstring).

    ``put`` gives each sample the :data:`QOS` of :func:`~uavcov.common.keys.delivery`:
    telemetry may be dropped when the link's transmission queue is full and never blocks;
    anything else may wait for room (at most 5 s, after which Zenoh closes the congested
    link). While no router is reachable every
    put is dropped without an error. Each callback runs on the subscription's own Zenoh
    thread; an exception in one is logged on ``uavcov.bus`` and the next sample is still
    delivered.
    """

    def __init__(self, session: zenoh.Session, mode: str = "peer") -> None:
        self._session = session
        self.mode = mode
        self._lock = threading.Lock()
        self._declared: set[_Declared] = set()
        self.closed = False

    def _hold(self, entity: _Declared) -> None:
        with self._lock:
            self._declared.add(entity)

    def _release(self, entity: _Declared) -> None:
        with self._lock:
            self._declared.discard(entity)

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("bus session closed")

    def zid(self) -> str:
        """This session's Zenoh id (hex)."""
        return str(self._session.zid())

    def put(self, key: str, payload: bytes) -> None:
        if self.closed:
            return  # as after a lost link: dropped without an error
        try:
            self._session.put(key, payload, encoding=ENCODING, **QOS[delivery(key)])
        except zenoh.ZError as exc:
            if self._session.is_closed():
                return
            raise ValueError(f"cannot put on {key!r}: {_zenoh_message(exc)}") from None

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Entity:
        self._check_open()

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            try:
                callback(key, sample.payload.to_bytes())
            except Exception:
                log.exception("subscriber callback failed", extra={"key": key,
                                                                   "key_expr": key_expr})

        sub = self._session.declare_subscriber(key_expr, on_sample)
        return _Declared(self, "subscriber", key_expr, sub.undeclare)

    def serve(self, key_expr: str, handler: QueryHandler) -> Entity:
        self._check_open()

        def on_query(query: zenoh.Query) -> None:
            # The query ends when its object is dropped: drop it explicitly, since a logged
            # traceback would otherwise keep it (and the querier waiting to its timeout).
            asked = str(query.key_expr)
            try:
                replies = handler(asked)
                for reply_key, payload in replies:
                    try:
                        query.reply(reply_key, payload, encoding=ENCODING)
                    except zenoh.ZError as exc:
                        log.warning("query reply refused", extra={
                            "key": asked, "reply_key": reply_key, "error": _zenoh_message(exc)})
            except Exception:
                log.exception("query handler failed", extra={"key": asked, "key_expr": key_expr})
            finally:
                query.drop()  # type: ignore[no-untyped-call]  # stub lacks -> None

        queryable = self._session.declare_queryable(key_expr, on_query)
        return _Declared(self, "queryable", key_expr, queryable.undeclare)

    def query(self, selector: str, timeout_s: float) -> list[tuple[str, bytes]]:
        self._check_open()
        replies: list[tuple[str, bytes]] = []
        for reply in self._session.get(selector, target=zenoh.QueryTarget.ALL,
                                       consolidation=zenoh.ConsolidationMode.NONE,
                                       timeout=timeout_s):
            if reply.ok is not None:
                replies.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
            elif reply.err is not None:
                log.warning("query error reply", extra={
                    "selector": selector, "error": reply.err.payload.to_string()})
        return replies

    def declare_alive(self, key: str) -> Entity:
        self._check_open()
        token = self._session.liveliness().declare_token(key)
        return _Declared(self, "liveliness token", key, token.undeclare)

    def watch_alive(self, key_expr: str, callback: AliveCallback) -> Entity:
        self._check_open()

        def on_change(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            try:
                callback(key, sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                log.exception("liveliness callback failed", extra={"key": key,
                                                                   "key_expr": key_expr})

        sub = self._session.liveliness().declare_subscriber(key_expr, on_change, history=True)
        return _Declared(self, "liveliness subscriber", key_expr, sub.undeclare)

    def close(self) -> None:
        with self._lock:
            if self.closed:
                return
            self.closed = True
        self._session.close()  # type: ignore[no-untyped-call]  # undeclares all it declared
        with self._lock:
            self._declared.clear()
        log.info("zenoh session closed", extra={"mode": self.mode})


def open_bus(settings: ZenohSettings, timeout_s: float = 10.0) -> ZenohBus:
    """A :class:`ZenohBus` on ``settings``. A client retries every
    :data:`CLIENT_RETRY_S` until a router answers or ``timeout_s`` passes (a client finds
    no router at once, it does not wait); InputError for bad settings, UavcovError naming
    the endpoints when the session cannot be opened."""
    config = zenoh_config(settings)
    mode = json.loads(config.get_json("mode")) or "peer"
    connect = json.loads(config.get_json("connect/endpoints"))
    listen = json.loads(config.get_json("listen/endpoints"))
    # Zenoh's own log, on stdout, only when RUST_LOG is set.
    zenoh.try_init_log_from_env()  # type: ignore[no-untyped-call]
    deadline = time.monotonic() + timeout_s
    attempts = 0
    while True:
        attempts += 1
        try:
            session = zenoh.open(config)
        except zenoh.ZError as exc:
            message = _zenoh_message(exc)
            if mode == "client" and time.monotonic() + CLIENT_RETRY_S < deadline:
                if attempts == 1:
                    log.info("no zenoh router yet, retrying", extra={
                        "connect": connect, "timeout_s": timeout_s, "error": message})
                time.sleep(CLIENT_RETRY_S)
                continue
            if mode == "client":
                raise UavcovError(f"no Zenoh router reachable at {', '.join(connect) or '(none)'}"
                                  f" within {timeout_s:g} s ({attempts} attempts): "
                                  f"{message}") from None
            raise UavcovError(f"cannot open the Zenoh {mode} session (listen {listen}, connect "
                              f"{connect}): {message}") from None
        bus = ZenohBus(session, mode)
        log.info("zenoh session open", extra={"mode": mode, "zid": bus.zid(), "listen": listen,
                                              "connect": connect, "attempts": attempts})
        return bus
