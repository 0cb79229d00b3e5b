"""The link cutter (tests/integration/link_relay.py) against a plain TCP echo server on
127.0.0.1: bytes pass both ways unchanged; ``cut()`` resets every connection and refuses new
ones until ``restore()``; ``hold()`` stops the bytes without closing anything; the delay,
the "loss" (an extra delay on a seeded fraction of the chunks) and the rate limit are
measured on the wall clock, within tolerances wide enough for a busy machine."""

from __future__ import annotations

import os
import socket
import socketserver
import threading
import time
from collections.abc import Iterator

import pytest
from link_relay import LinkRelay

DEADLINE_S = 5.0


class _Echo(socketserver.BaseRequestHandler):
    def handle(self) -> None:
        sock: socket.socket = self.request
        server: EchoServer = self.server  # type: ignore[assignment]
        with server.lock:
            server.connections += 1
        try:
            while data := sock.recv(65536):
                sock.sendall(data)
        except OSError:
            pass
        with server.lock:
            server.closed += 1


class EchoServer(socketserver.ThreadingTCPServer):
    """Echoes every byte back; counts the connections it had and those that ended."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self) -> None:
        super().__init__(("127.0.0.1", 0), _Echo)
        self.lock = threading.Lock()
        self.connections = 0
        self.closed = 0

    @property
    def port(self) -> int:
        return int(self.server_address[1])


@pytest.fixture
def echo() -> Iterator[EchoServer]:
    server = EchoServer()  # listening once constructed
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05},
                              daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()
        thread.join(DEADLINE_S)


@pytest.fixture
def relay(echo: EchoServer) -> Iterator[LinkRelay]:
    with LinkRelay(echo.port, seed=7) as r:
        yield r


def connect(relay: LinkRelay) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", relay.port), timeout=DEADLINE_S)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def recv_exactly(sock: socket.socket, n: int) -> bytes:
    out = bytearray()
    while len(out) < n:
        chunk = sock.recv(n - len(out))
        if not chunk:
            raise ConnectionError(f"closed after {len(out)} of {n} bytes")
        out += chunk
    return bytes(out)


def round_trip(sock: socket.socket, payload: bytes = b"ping") -> float:
    """Seconds from sending ``payload`` to having it all back."""
    start = time.perf_counter()
    sock.sendall(payload)
    assert recv_exactly(sock, len(payload)) == payload
    return time.perf_counter() - start


def is_dropped(sock: socket.socket) -> bool:
    """Whether the other end has closed or reset ``sock`` (waits up to the deadline)."""
    sock.settimeout(DEADLINE_S)
    try:
        return sock.recv(1) == b""
    except (ConnectionResetError, BrokenPipeError):
        return True
    except TimeoutError:
        return False


def is_refused(relay: LinkRelay) -> bool:
    """Whether a new connection to ``relay`` is reset at once (accepted by the kernel, then
    reset by the relay: the reset may already be there when ``connect`` returns)."""
    try:
        sock = connect(relay)
    except ConnectionResetError:
        return True
    with sock:
        return is_dropped(sock)


def wait_until(condition: object, timeout_s: float = DEADLINE_S) -> bool:
    assert callable(condition)
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def test_bytes_pass_both_ways_unchanged(relay: LinkRelay) -> None:
    payload = os.urandom(1 << 20)
    with connect(relay) as sock:
        sender = threading.Thread(target=sock.sendall, args=(payload,))
        sender.start()  # the echo comes back while we still send: read concurrently
        assert recv_exactly(sock, len(payload)) == payload
        sender.join(DEADLINE_S)
    stats = relay.stats()
    assert stats.bytes_up == stats.bytes_down == len(payload)
    assert stats.accepted == 1
    assert stats.refused == stats.lost_chunks == 0
    assert relay.endpoint == f"tcp/127.0.0.1:{relay.port}"


def test_cut_resets_every_connection_and_refuses_new_ones_until_restored(
        relay: LinkRelay, echo: EchoServer) -> None:
    first, second = connect(relay), connect(relay)
    try:
        round_trip(first)
        round_trip(second)
        relay.cut()
        assert relay.stats().open == 0  # cut() returns once they are closed
        assert is_dropped(first)
        assert is_dropped(second)
        assert wait_until(lambda: echo.closed == 2)  # the upstream side is closed too
        assert is_refused(relay)
        assert relay.stats().refused == 1
        assert echo.connections == 2  # nothing reached the other side
        relay.restore()
        with connect(relay) as third:
            assert round_trip(third, b"back") < 1.0
        assert relay.stats().accepted == 3
    finally:
        first.close()
        second.close()


def test_hold_forwards_nothing_and_closes_nothing_until_restored(relay: LinkRelay) -> None:
    with connect(relay) as sock:
        round_trip(sock)
        relay.hold()
        sock.sendall(b"held-1")
        sock.sendall(b"held-2")
        sock.settimeout(0.3)
        with pytest.raises(TimeoutError):
            sock.recv(1)  # no echo: nothing went through ...
        assert relay.stats().open == 1  # ... and nothing closed
        relay.restore()
        sock.settimeout(DEADLINE_S)
        assert recv_exactly(sock, 12) == b"held-1held-2"  # in order, once restored


def test_delay_is_added_to_each_direction(relay: LinkRelay) -> None:
    relay.set_delay(0.1)
    with connect(relay) as sock:
        rtts = [round_trip(sock) for _ in range(5)]
        assert all(0.2 <= rtt < 0.3 for rtt in rtts), rtts
        # a delay, not a narrow pipe: chunks sent 20 ms apart arrive 20 ms apart, 0.2 s late
        sent = []
        for i in range(5):
            sent.append(time.perf_counter())
            sock.sendall(b"%d" % i)
            time.sleep(0.02)  # the spacing under test, not a wait for readiness
        arrived = []
        for i in range(5):
            assert recv_exactly(sock, 1) == b"%d" % i
            arrived.append(time.perf_counter())
        lags = [a - s for a, s in zip(arrived, sent, strict=True)]
        assert all(0.2 <= lag < 0.3 for lag in lags), lags
    relay.set_delay(0.0)
    with connect(relay) as sock:
        assert round_trip(sock) < 0.1


def test_loss_holds_a_seeded_fraction_of_the_chunks_for_the_penalty(relay: LinkRelay) -> None:
    penalty_s = 0.15
    relay.set_loss(0.25, penalty_s=penalty_s)
    rounds = 30
    with connect(relay) as sock:
        for _ in range(rounds):  # one chunk up and one down per round trip
            before = relay.stats().lost_chunks
            rtt = round_trip(sock)
            lost = relay.stats().lost_chunks - before
            assert lost * penalty_s <= rtt < lost * penalty_s + 0.12, (lost, rtt)
    stats = relay.stats()
    assert stats.chunks == 2 * rounds
    assert 5 <= stats.lost_chunks <= 25  # 25 % of 60, binomial within 3 sigma


def test_loss_is_reproducible_from_the_seed(echo: EchoServer) -> None:
    def pattern(seed: int) -> list[int]:
        with LinkRelay(echo.port, seed=seed) as r, connect(r) as sock:
            r.set_loss(0.5, penalty_s=0.0)
            lost = []
            for _ in range(20):
                before = r.stats().lost_chunks
                round_trip(sock)
                lost.append(r.stats().lost_chunks - before)
            return lost

    assert pattern(3) == pattern(3)
    assert pattern(3) != pattern(4)


def test_rate_limits_the_throughput(relay: LinkRelay) -> None:
    relay.set_rate(200_000.0)
    payload = os.urandom(100_000)
    with connect(relay) as sock:
        start = time.perf_counter()
        sender = threading.Thread(target=sock.sendall, args=(payload,))
        sender.start()
        assert recv_exactly(sock, len(payload)) == payload
        elapsed = time.perf_counter() - start
        sender.join(DEADLINE_S)
    # 100 kB each way at 200 kB/s: 0.5 s, the echo following 10 ms behind
    assert 0.5 <= elapsed < 0.8, elapsed


def test_bad_settings_are_refused(relay: LinkRelay) -> None:
    with pytest.raises(ValueError, match="delay"):
        relay.set_delay(-1.0)
    with pytest.raises(ValueError, match="loss"):
        relay.set_loss(1.5)
    with pytest.raises(ValueError, match="rate"):
        relay.set_rate(0.0)


def test_stop_closes_the_connections_and_the_port(echo: EchoServer) -> None:
    r = LinkRelay(echo.port).start()
    port = r.port
    sock = connect(r)
    try:
        round_trip(sock)
        r.stop()
        r.stop()  # idempotent
        assert is_dropped(sock)
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection(("127.0.0.1", port), timeout=DEADLINE_S).close()
        with pytest.raises(RuntimeError, match="not started"):
            r.cut()
    finally:
        sock.close()
