"""One contract for every :class:`~uavcov.common.bus.Bus`: MemoryBus and ZenohBus pass it alike.

The ``pair`` fixture gives two connected sessions ``a`` and ``b``: two sessions of one
MemoryNetwork; a real Zenoh router (listening on a loopback port free at run time) and a
client connected to it; and two Zenoh clients of an in-process router. Zenoh delivers on
its own threads and declarations travel asynchronously, so every wait has a deadline and
"not delivered" is checked against a later sentinel on the same session, never against a
fixed sleep. Order is kept within each delivery class of :func:`~uavcov.common.keys.delivery`
(best effort: telemetry; reliable: everything else), not across them, so a sentinel
vouches only for the puts of its own class. The ``narrow`` fixture congests a link (the
fake's :meth:`~uavcov.common.bus.MemoryNetwork.set_congested`; for Zenoh, a client
connected through tests/integration/link_relay.py at a low rate): telemetry is dropped,
the reliable puts all arrive, in order. Then :func:`zenoh_config` and :func:`open_bus`.
"""

from __future__ import annotations

import gc
import json
import logging
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh
from link_relay import LinkRelay

from uavcov.common.bus import Bus, MemoryNetwork
from uavcov.common.errors import InputError, UavcovError
from uavcov.common.keys import UAV_TOPICS, KeySpace, delivery
from uavcov.common.zenoh_bus import ZenohBus, ZenohSettings, open_bus, zenoh_config

DEADLINE_S = 5.0


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def open_router() -> tuple[ZenohBus, str]:
    """A router session on a free loopback port, and its endpoint (retries a taken port)."""
    for _ in range(5):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        try:
            return open_bus(ZenohSettings(mode="router", listen=(endpoint,)), 2.0), endpoint
        except UavcovError:
            continue
    raise AssertionError("no free port for a Zenoh router")


def open_client(endpoint: str) -> ZenohBus:
    return open_bus(ZenohSettings(mode="client", connect=(endpoint,)), DEADLINE_S)


def wait_until(condition: Callable[[], bool], timeout_s: float = DEADLINE_S) -> bool:
    """Poll ``condition`` every 5 ms until it holds (True) or ``timeout_s`` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if condition():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)


PROBE = b"probe"


@dataclass
class Recorder:
    """Thread-safe list of whatever a callback was called with; :meth:`snapshot` leaves out
    the readiness probes (payload :data:`PROBE`), which may arrive more than once."""

    events: list[tuple[str, object]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __call__(self, key: str, value: object) -> None:
        with self.lock:
            self.events.append((key, value))

    def raw(self) -> list[tuple[str, object]]:
        with self.lock:
            return list(self.events)

    def snapshot(self) -> list[tuple[str, object]]:
        return [e for e in self.raw() if e[1] != PROBE]

    def seen_keys(self) -> list[str]:
        return [k for k, _ in self.snapshot()]

    def wait_for(self, event: tuple[str, object], timeout_s: float = DEADLINE_S) -> bool:
        return wait_until(lambda: event in self.raw(), timeout_s)


@dataclass
class Pair:
    a: Bus
    b: Bus
    kind: str


@pytest.fixture(params=["memory", "zenoh-router-client", "zenoh-client-client"])
def pair(request: pytest.FixtureRequest) -> Iterator[Pair]:
    opened: list[Bus] = []
    try:
        if request.param == "memory":
            net = MemoryNetwork()
            opened += [net.session(), net.session()]
        elif request.param == "zenoh-router-client":
            router, endpoint = open_router()
            opened.append(router)
            opened.append(open_client(endpoint))
        else:
            router, endpoint = open_router()
            opened += [router, open_client(endpoint), open_client(endpoint)]
        yield Pair(opened[-2], opened[-1], request.param)
    finally:
        for bus in reversed(opened):
            bus.close()


def subscribe_ready(src: Bus, dst: Bus, key_expr: str, probe_key: str) -> Recorder:
    """Subscribe ``dst`` to ``key_expr``, then put ``probe_key`` from ``src`` until it
    arrives: the subscription has reached ``src``."""
    rec = Recorder()
    dst.subscribe(key_expr, rec)
    deadline = time.monotonic() + DEADLINE_S
    while True:
        src.put(probe_key, PROBE)
        if rec.wait_for((probe_key, PROBE), 0.05):
            return rec
        assert time.monotonic() < deadline, f"subscription {key_expr} never became ready"


def put_sentinel(src: Bus, rec: Recorder, key: str) -> None:
    """Put ``key`` from ``src`` and wait until ``rec`` has it: everything ``src`` put before
    has been delivered by then."""
    src.put(key, b"sentinel")
    assert rec.wait_for((key, b"sentinel")), f"sentinel {key} not delivered"


# ---- put / subscribe --------------------------------------------------------------------------


@pytest.mark.parametrize("direction", ["a->b", "b->a"])
def test_star_matches_exactly_one_chunk(pair: Pair, direction: str) -> None:
    src, dst = (pair.a, pair.b) if direction == "a->b" else (pair.b, pair.a)
    rec = subscribe_ready(src, dst, "ns/uav/*/telemetry", "ns/uav/0/telemetry")
    src.put("ns/uav/1/telemetry", b"\x01\x02")
    src.put("ns/uav/1/x/telemetry", b"deep")
    src.put("ns/uav/1/tour", b"other topic")
    src.put("nsx/uav/1/telemetry", b"other namespace")
    src.put("ns/uav/22/telemetry", b"")
    put_sentinel(src, rec, "ns/uav/99/telemetry")
    assert rec.snapshot() == [("ns/uav/1/telemetry", b"\x01\x02"), ("ns/uav/22/telemetry", b""),
                              ("ns/uav/99/telemetry", b"sentinel")]


def test_double_star_matches_any_depth(pair: Pair) -> None:
    rec = subscribe_ready(pair.a, pair.b, "ns/**", "ns/probe")
    for key in ("ns/uav/1/telemetry", "ns/a/b/c/d/e", "other/ns/x", "ns/alive/ground"):
        pair.a.put(key, key.encode())
    put_sentinel(pair.a, rec, "ns/uav/2/telemetry")  # a sentinel per class: telemetry ...
    put_sentinel(pair.a, rec, "ns/end")  # ... and the reliable rest
    assert sorted(rec.seen_keys()) == sorted(["ns/uav/1/telemetry", "ns/a/b/c/d/e",
                                              "ns/alive/ground", "ns/uav/2/telemetry",
                                              "ns/end"])
    payloads = dict(rec.snapshot())
    assert payloads["ns/a/b/c/d/e"] == b"ns/a/b/c/d/e"


def test_nothing_is_delivered_after_undeclare(pair: Pair) -> None:
    dropped = Recorder()
    entity = pair.b.subscribe("ns/u/*", dropped)
    keep = subscribe_ready(pair.a, pair.b, "ns/u/*", "ns/u/probe")
    assert dropped.wait_for(("ns/u/probe", PROBE))
    pair.a.put("ns/u/before", b"x")
    put_sentinel(pair.a, keep, "ns/u/mid")
    assert dropped.wait_for(("ns/u/mid", b"sentinel"))
    entity.undeclare()
    entity.undeclare()  # idempotent
    pair.a.put("ns/u/after", b"x")
    put_sentinel(pair.a, keep, "ns/u/end")
    assert keep.seen_keys() == ["ns/u/before", "ns/u/mid", "ns/u/after", "ns/u/end"]
    assert dropped.seen_keys() == ["ns/u/before", "ns/u/mid"]


def test_a_failing_callback_does_not_stop_later_deliveries(
        pair: Pair, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR, logger="uavcov.bus")
    seen = Recorder()

    def flaky(key: str, payload: bytes) -> None:
        seen(key, payload)
        if payload == b"boom":
            raise RuntimeError("callback bug")

    pair.b.subscribe("ns/f/*", flaky)
    keep = subscribe_ready(pair.a, pair.b, "ns/f/*", "ns/f/probe")
    pair.a.put("ns/f/1", b"boom")  # must not raise here either (MemoryBus is synchronous)
    pair.a.put("ns/f/2", b"fine")
    put_sentinel(pair.a, keep, "ns/f/3")
    assert seen.wait_for(("ns/f/3", b"sentinel"))
    assert ("ns/f/1", b"boom") in seen.snapshot()
    assert ("ns/f/2", b"fine") in seen.snapshot()
    assert wait_until(lambda: any("subscriber callback failed" in r.getMessage()
                                  for r in caplog.records))


# ---- quality of service -----------------------------------------------------------------------


def test_only_telemetry_is_best_effort_whatever_the_namespace() -> None:
    for keys in (KeySpace(), KeySpace("site-a/fleet.2")):
        for topic in UAV_TOPICS:
            expected = "best_effort" if topic == "telemetry" else "reliable"
            assert delivery(keys.uav(7, topic)) == expected, topic
        assert delivery(keys.every_uav("telemetry")) == "best_effort"
        for key in (keys.mission(), keys.alive_ground(), keys.alive_uav(3)):
            assert delivery(key) == "reliable", key
    # a topic added later is reliable without anyone listing it
    assert delivery("uavcov/uav/1/track") == delivery("uavcov/uav/1/anything-new") == "reliable"
    # "telemetry" is a UAV topic only as <ns>/uav/<id>/telemetry
    for key in ("telemetry", "ns/telemetry", "ns/x/1/telemetry", "ns/uav/1/telemetry/more"):
        assert delivery(key) == "reliable", key


def test_order_is_kept_within_each_delivery_class(pair: Pair) -> None:
    rec = subscribe_ready(pair.a, pair.b, "ns/uav/*/*", "ns/uav/9/progress")
    for i in range(50):
        pair.a.put("ns/uav/1/telemetry", b"t%d" % i)
        pair.a.put("ns/uav/1/progress", b"p%d" % i)
    put_sentinel(pair.a, rec, "ns/uav/2/telemetry")
    put_sentinel(pair.a, rec, "ns/uav/2/progress")
    seen = rec.snapshot()
    assert [p for k, p in seen if k == "ns/uav/1/telemetry"] == [b"t%d" % i for i in range(50)]
    assert [p for k, p in seen if k == "ns/uav/1/progress"] == [b"p%d" % i for i in range(50)]


@dataclass
class Narrow:
    """``src`` puts to ``dst`` over a link that ``congest(True)`` makes too narrow for the
    traffic and ``congest(False)`` widens again."""

    src: Bus
    dst: Bus
    congest: Callable[[bool], None]


#: Bytes per second of the congested Zenoh link: far less than a loop of puts sends.
NARROW_RATE = 500_000.0
#: Socket buffers of the narrow link (the relay's and the client's send buffer): small, so
#: that it pushes back after a fraction of a second rather than megabytes.
NARROW_BUFFER = 32768


@pytest.fixture(params=["memory", "zenoh-through-a-narrow-link"])
def narrow(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Narrow]:
    if request.param == "memory":
        net = MemoryNetwork()
        src, dst = net.session(), net.session()
        try:
            yield Narrow(src, dst, net.set_congested)
        finally:
            src.close()
            dst.close()
        return
    router, endpoint = open_router()
    relay = LinkRelay(int(endpoint.rsplit(":", 1)[1]), buffer_bytes=NARROW_BUFFER,
                      socket_buffer_bytes=NARROW_BUFFER)
    client: ZenohBus | None = None
    try:
        relay.start()
        conf = tmp_path / "narrow.json5"
        conf.write_text(f"{{ transport: {{ link: {{ tcp: {{ so_sndbuf: {NARROW_BUFFER} }} }} }} }}")
        client = open_bus(ZenohSettings(mode="client", connect=(relay.endpoint,),
                                        config_file=conf), DEADLINE_S)
        yield Narrow(client, router,
                     lambda on: relay.set_rate(NARROW_RATE if on else None))
    finally:
        if client is not None:
            client.close()
        router.close()
        relay.stop()


def test_a_congested_link_drops_telemetry_and_never_a_reliable_put(narrow: Narrow) -> None:
    rec = subscribe_ready(narrow.src, narrow.dst, "ns/uav/*/*", "ns/uav/9/progress")
    narrow.congest(True)
    fill = b"x" * 2000  # under Zenoh's 3 KiB shared-memory threshold: it crosses the link
    sent = 2000  # 4 MB of telemetry: 8 s of this link
    longest_telemetry_put_s = 0.0
    for i in range(sent):
        start = time.perf_counter()
        narrow.src.put("ns/uav/1/telemetry", b"%06d" % i + fill)
        longest_telemetry_put_s = max(longest_telemetry_put_s, time.perf_counter() - start)
        if i % 100 == 0:
            narrow.src.put("ns/uav/1/progress", b"%06d" % i)
    narrow.src.put("ns/uav/1/progress", b"sentinel")
    assert rec.wait_for(("ns/uav/1/progress", b"sentinel"), 30.0)
    seen = rec.snapshot()
    progress = [p for k, p in seen if k == "ns/uav/1/progress"]
    assert progress == [b"%06d" % i for i in range(0, sent, 100)] + [b"sentinel"]
    telemetry = [int(p[:6]) for k, p in seen
                 if k == "ns/uav/1/telemetry" and isinstance(p, bytes)]
    assert len(telemetry) < sent  # some were dropped ...
    assert telemetry == sorted(set(telemetry))  # ... the rest in order, once each
    assert longest_telemetry_put_s < 1.0  # a DROP put never waits for the link
    narrow.congest(False)
    put_sentinel(narrow.src, rec, "ns/uav/2/telemetry")  # and flows again once it is wide


def test_zenoh_samples_carry_the_qos_of_their_key() -> None:
    router, endpoint = open_router()
    raw = zenoh.open(zenoh_config(ZenohSettings(mode="client", connect=(endpoint,))))
    try:
        with open_client(endpoint) as client:
            seen: list[tuple[str, object, object, bool]] = []
            lock = threading.Lock()

            def on_sample(sample: zenoh.Sample) -> None:
                with lock:
                    seen.append((str(sample.key_expr), sample.congestion_control,
                                 sample.priority, sample.express))

            raw.declare_subscriber("ns/**", on_sample)
            keys = ["ns/uav/1/telemetry", "ns/uav/1/progress", "ns/uav/1/track",
                    "ns/uav/1/command", "ns/ground/mission"]

            def all_seen() -> bool:
                for key in keys:
                    client.put(key, b"qos")
                with lock:
                    return {k for k, *_ in seen} >= set(keys)

            assert wait_until(all_seen)
            with lock:
                qos = {k: rest for k, *rest in seen}
        assert qos["ns/uav/1/telemetry"] == [zenoh.CongestionControl.DROP, zenoh.Priority.DATA,
                                             False]
        for key in keys[1:]:
            assert qos[key] == [zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA_HIGH, True]
    finally:
        raw.close()  # type: ignore[no-untyped-call]
        router.close()


def test_zenoh_congestion_waits_are_what_docs_protocol_md_says() -> None:
    queue = get(ZenohSettings(mode="client"), "transport/link/tx/queue/congestion_control")
    assert queue == {"drop": {"wait_before_drop": 1000, "max_wait_before_drop_fragments": 50000},
                     "block": {"wait_before_close": 5_000_000}}  # microseconds


# ---- queries ----------------------------------------------------------------------------------


def serve_ready(server: Bus, client: Bus, key_expr: str, selector: str,
                handler: Callable[[str], list[tuple[str, bytes]]], expect: int = 1,
                ) -> list[tuple[str, bytes]]:
    """Declare a queryable on ``server`` and query from ``client`` until ``expect``
    replies come back (the declaration has propagated); those replies."""
    server.serve(key_expr, handler)
    replies: list[tuple[str, bytes]] = []

    def answered() -> bool:
        replies[:] = client.query(selector, 1.0)
        return len(replies) >= expect

    assert wait_until(answered), f"queryable {key_expr} never answered {selector}"
    return replies


def test_queryable_answers_exact_and_wildcard_queries(pair: Pair) -> None:
    asked: list[str] = []

    def assignment(uav: int) -> Callable[[str], list[tuple[str, bytes]]]:
        def handler(query_key: str) -> list[tuple[str, bytes]]:
            asked.append(query_key)
            return [(f"ns/uav/{uav}/assignment", f"plan {uav}".encode())]
        return handler

    replies = serve_ready(pair.b, pair.a, "ns/uav/1/assignment", "ns/uav/1/assignment",
                          assignment(1))
    assert replies == [("ns/uav/1/assignment", b"plan 1")]
    assert asked[-1] == "ns/uav/1/assignment"
    replies = serve_ready(pair.b, pair.a, "ns/uav/2/assignment", "ns/uav/*/assignment",
                          assignment(2), expect=2)
    assert sorted(replies) == [("ns/uav/1/assignment", b"plan 1"),
                               ("ns/uav/2/assignment", b"plan 2")]
    assert asked[-1] == "ns/uav/*/assignment"
    assert pair.a.query("ns/uav/3/assignment", 1.0) == []
    assert sorted(pair.a.query("ns/**", 1.0)) == sorted(replies)


def test_query_with_no_queryable_returns_nothing_quickly(pair: Pair) -> None:
    start = time.monotonic()
    assert pair.a.query("ns/nobody/home", 5.0) == []
    assert pair.b.query("ns/nobody/**", 5.0) == []
    assert time.monotonic() - start < 1.0


def test_a_failing_query_handler_gives_no_reply(pair: Pair,
                                                caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR, logger="uavcov.bus")

    def broken(query_key: str) -> list[tuple[str, bytes]]:
        raise ValueError("handler bug")

    serve_ready(pair.b, pair.a, "ns/q/ok", "ns/q/ok", lambda k: [(k, b"ok")])
    pair.b.serve("ns/q/bad", broken)
    assert wait_until(lambda: pair.a.query("ns/q/bad", 1.0) == [] and any(
        "query handler failed" in r.getMessage() for r in caplog.records))
    assert pair.a.query("ns/q/ok", 1.0) == [("ns/q/ok", b"ok")]


# ---- liveliness -------------------------------------------------------------------------------


def test_token_seen_by_an_earlier_watcher_then_gone_on_undeclare(pair: Pair) -> None:
    rec = Recorder()
    pair.a.watch_alive("ns/alive/uav/*", rec)
    token = pair.b.declare_alive("ns/alive/uav/7")
    pair.b.declare_alive("ns/alive/ground")  # not matching
    assert rec.wait_for(("ns/alive/uav/7", True))
    token.undeclare()
    assert rec.wait_for(("ns/alive/uav/7", False))
    token.undeclare()  # idempotent
    assert all(k == "ns/alive/uav/7" for k in rec.seen_keys())


def test_token_seen_by_a_later_watcher_through_history(pair: Pair) -> None:
    first = Recorder()
    pair.a.watch_alive("ns/alive/**", first)
    pair.b.declare_alive("ns/alive/uav/3")  # the handle is dropped: the token must live on
    gc.collect()
    assert first.wait_for(("ns/alive/uav/3", True))  # the token has reached a's side
    late = Recorder()
    pair.a.watch_alive("ns/alive/uav/*", late)
    assert late.wait_for(("ns/alive/uav/3", True))
    assert late.snapshot().count(("ns/alive/uav/3", True)) == 1


def test_token_gone_when_its_session_closes(pair: Pair) -> None:
    rec = Recorder()
    pair.a.watch_alive("ns/alive/uav/*", rec)
    pair.b.declare_alive("ns/alive/uav/5")
    assert rec.wait_for(("ns/alive/uav/5", True))
    pair.b.close()
    assert rec.wait_for(("ns/alive/uav/5", False))


def test_a_failing_alive_callback_does_not_stop_the_watch(pair: Pair) -> None:
    seen = Recorder()

    def flaky(key: str, alive: bool) -> None:
        seen(key, alive)
        if key.endswith("/1"):
            raise RuntimeError("callback bug")

    pair.a.watch_alive("ns/alive/uav/*", flaky)
    pair.b.declare_alive("ns/alive/uav/1")
    pair.b.declare_alive("ns/alive/uav/2")
    assert seen.wait_for(("ns/alive/uav/2", True))


# ---- closing ----------------------------------------------------------------------------------


def test_close_is_idempotent_and_put_after_close_is_dropped(pair: Pair) -> None:
    pair.b.close()
    pair.b.close()
    pair.b.put("ns/after/close", b"dropped")  # no error, like a lost link
    with pytest.raises(RuntimeError, match="closed"):
        pair.b.subscribe("ns/**", Recorder())
    with pytest.raises(RuntimeError, match="closed"):
        pair.b.declare_alive("ns/alive/x")


def test_zenoh_session_ids_differ() -> None:
    router, endpoint = open_router()
    try:
        with open_client(endpoint) as client:
            assert len(router.zid()) >= 16
            assert router.zid() != client.zid()
    finally:
        router.close()


# ---- zenoh_config and open_bus ----------------------------------------------------------------


def get(settings: ZenohSettings, key: str) -> object:
    return json.loads(zenoh_config(settings).get_json(key))


def test_multicast_scouting_is_always_off(tmp_path: Path) -> None:
    assert get(ZenohSettings(), "scouting/multicast/enabled") is False
    conf = tmp_path / "z.json5"
    conf.write_text('{ mode: "peer", scouting: { multicast: { enabled: true } } }')
    assert get(ZenohSettings(config_file=conf), "scouting/multicast/enabled") is False


def test_default_listen_is_loopback_per_mode() -> None:
    assert get(ZenohSettings(mode="peer"), "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert get(ZenohSettings(), "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert get(ZenohSettings(mode="router"), "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(ZenohSettings(mode="client"), "listen/endpoints") == []


def test_flags_override_the_file_only_when_given(tmp_path: Path) -> None:
    conf = tmp_path / "relay.json5"
    conf.write_text("""{ // an operator's file
        mode: "peer",
        listen: { endpoints: ["tcp/127.0.0.1:7500"] },
        connect: { endpoints: ["tcp/127.0.0.1:7501"], retry: { period_init_ms: 5000 } },
        transport: { link: { tx: { lease: 4000 } } },
    }""")
    plain = ZenohSettings(config_file=conf)
    assert get(plain, "mode") == "peer"
    assert get(plain, "listen/endpoints") == ["tcp/127.0.0.1:7500"]
    assert get(plain, "connect/endpoints") == ["tcp/127.0.0.1:7501"]
    assert get(plain, "transport/link/tx/lease") == 4000
    retry = get(plain, "connect/retry")
    assert isinstance(retry, dict)
    assert retry["period_init_ms"] == 5000
    flags = ZenohSettings(mode="client", connect=("tcp/127.0.0.1:9000", "tcp/127.0.0.1:9001"),
                          config_file=conf, lease_ms=1500)
    assert get(flags, "mode") == "client"
    assert get(flags, "connect/endpoints") == ["tcp/127.0.0.1:9000", "tcp/127.0.0.1:9001"]
    assert get(flags, "listen/endpoints") == ["tcp/127.0.0.1:7500"]
    assert get(flags, "transport/link/tx/lease") == 1500
    router = ZenohSettings(mode="router", listen=("tcp/127.0.0.1:7600",), config_file=conf)
    assert get(router, "listen/endpoints") == ["tcp/127.0.0.1:7600"]


def test_fast_connect_retry_by_default() -> None:
    retry = get(ZenohSettings(mode="client"), "connect/retry")
    assert isinstance(retry, dict)
    assert (retry["period_init_ms"], retry["period_max_ms"]) == (250, 1000)
    assert get(ZenohSettings(connect_retry=None), "connect/retry") is None


@pytest.mark.parametrize(("text", "zenoh_says"), [
    ('{ mode: "peer", bogus_key: 1 }', "unknown field `bogus_key`"),
    ('{ mode: "peer", ', "expected"),
    ('{ mode: "satellite" }', "satellite"),
])
def test_a_bad_config_file_is_an_input_error_naming_it(tmp_path: Path, text: str,
                                                       zenoh_says: str) -> None:
    conf = tmp_path / "bad.json5"
    conf.write_text(text)
    with pytest.raises(InputError, match=r"bad\.json5") as err:
        zenoh_config(ZenohSettings(config_file=conf))
    assert err.value.source == str(conf)
    assert err.value.field == "--zenoh-config"
    assert zenoh_says in str(err.value)
    assert ".rs:" not in str(err.value)


def test_a_missing_config_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"nope\.json5: --zenoh-config: no such file"):
        zenoh_config(ZenohSettings(config_file=tmp_path / "nope.json5"))


@pytest.mark.parametrize(("settings", "flag"), [
    (ZenohSettings(connect=("garbage",)), "--connect"),
    (ZenohSettings(connect=("tcp/127.0.0.1",)), "--connect"),
    (ZenohSettings(listen=("tcp/127.0.0.1:99999",)), "--listen"),
    (ZenohSettings(mode="satellite"), "--mode"),  # type: ignore[arg-type]
    (ZenohSettings(lease_ms=0), "--lease-ms"),
])
def test_bad_settings_are_input_errors_naming_the_flag(settings: ZenohSettings,
                                                       flag: str) -> None:
    with pytest.raises(InputError) as err:
        zenoh_config(settings)
    assert err.value.field == flag


def test_a_client_without_a_router_gives_up_at_its_timeout() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    start = time.monotonic()
    with pytest.raises(UavcovError, match=f"no Zenoh router reachable at {endpoint}"):
        open_bus(ZenohSettings(mode="client", connect=(endpoint,)), timeout_s=0.6)
    assert 0.3 < time.monotonic() - start < 3.0


def test_a_client_retries_until_the_router_comes_up() -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    first_failure = threading.Event()

    class OnRetry(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            if "no zenoh router yet" in record.getMessage():
                first_failure.set()

    handler = OnRetry()
    logger = logging.getLogger("uavcov.bus")
    logger.addHandler(handler)
    old_level = logger.level
    logger.setLevel(logging.INFO)
    result: list[ZenohBus | Exception] = []

    def connect() -> None:
        try:
            result.append(open_bus(ZenohSettings(mode="client", connect=(endpoint,)), 10.0))
        except Exception as exc:  # noqa: BLE001 -- handed to the test thread
            result.append(exc)

    thread = threading.Thread(target=connect)
    thread.start()
    router: ZenohBus | None = None
    try:
        assert first_failure.wait(DEADLINE_S)
        router = open_bus(ZenohSettings(mode="router", listen=(endpoint,)), 2.0)
        thread.join(DEADLINE_S)
        assert not thread.is_alive()
        assert isinstance(result[0], ZenohBus), result
    finally:
        thread.join(DEADLINE_S)
        logger.removeHandler(handler)
        logger.setLevel(old_level)
        for r in result:
            if isinstance(r, ZenohBus):
                r.close()
        if router is not None:
            router.close()


def test_a_taken_router_port_is_a_clear_error() -> None:
    router, endpoint = open_router()
    try:
        with pytest.raises(UavcovError, match="cannot open the Zenoh router session"):
            open_bus(ZenohSettings(mode="router", listen=(endpoint,)), 1.0)
    finally:
        router.close()
