"""A link cutter for the tests: a TCP relay on 127.0.0.1 that agents connect through instead
of the ground's port, controlled from the test process.

``LinkRelay(upstream_port)`` listens on a free loopback port (``start()`` returns once it
listens; ``endpoint`` is the Zenoh endpoint to give the agents) and forwards every
connection's bytes both ways to ``127.0.0.1:upstream_port``. On command it

* **cuts** the link (:meth:`LinkRelay.cut`): every open connection is reset at once (both
  sides see the connection drop) and every new one is accepted and reset straight away,
  until :meth:`LinkRelay.restore`; what a dead radio link ends up as once TCP or Zenoh gives
  up on it;
* **holds** it (:meth:`LinkRelay.hold`): nothing closes, but no byte goes either way until
  :meth:`LinkRelay.restore` (a radio out of range: silence, which only a lease detects); the
  bytes wait in the relay (up to ``buffer_bytes`` per direction, then TCP's own buffers fill
  and the senders stall) and flow again, in order, once restored;
* **delays** every chunk it reads by :meth:`LinkRelay.set_delay` seconds, in each direction
  (a round trip gains twice that);
* adds **loss** (:meth:`LinkRelay.set_loss`): on TCP a lost segment is not lost but sent
  again, after the retransmission timeout (Linux's minimum is 200 ms), and everything behind
  it on the connection waits for it. So a "lost" chunk is one held ``penalty_s`` (0.2 s)
  longer than the others, and the chunks after it on the same connection and direction
  queue behind it (head-of-line blocking, in order, nothing dropped). Which chunks are lost
  is drawn from ``random.Random(seed)``, one draw per chunk in the order they are read;
  a chunk is what one read of the socket returns (up to 64 KiB: at a fleet's rates one
  Zenoh batch or a few), so the fraction is of chunks, not of IP packets;
* limits the **rate** (:meth:`LinkRelay.set_rate`, bytes per second per direction): a
  narrow radio link, which congests its senders.

All of it runs on an asyncio loop in a daemon thread; every control method waits until the
loop has applied it (``cut()`` returns once every connection is closed). :meth:`stats`
counts connections, bytes and chunks. Loopback only: it listens on 127.0.0.1 and connects
to 127.0.0.1.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import random
import socket
import struct
import threading
from collections.abc import Coroutine
from dataclasses import dataclass
from types import TracebackType
from typing import Any, TypeVar

__all__ = ["LinkRelay", "RelayStats"]

HOST = "127.0.0.1"
CHUNK_BYTES = 65536
#: How long a "lost" chunk waits longer than the others (s): Linux's minimum TCP
#: retransmission timeout.
LOSS_PENALTY_S = 0.2
CONTROL_TIMEOUT_S = 10.0

T = TypeVar("T")


@dataclass(frozen=True)
class RelayStats:
    """What the relay has seen since it started. ``up`` is client → upstream (agent →
    ground), ``down`` the other way."""

    accepted: int
    refused: int
    open: int
    bytes_up: int
    bytes_down: int
    chunks: int
    lost_chunks: int


def _reset(writer: asyncio.StreamWriter) -> None:
    """Close at once with a TCP reset (SO_LINGER 0): the other side sees the link drop now,
    not after a FIN handshake or a timeout."""
    sock = writer.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    writer.transport.abort()


class _Pipe:
    """One direction of one connection: a reader task stamps each chunk with its release
    time, a writer task forwards the chunks in order once released (and the link flows)."""

    def __init__(self, relay: LinkRelay, conn: _Connection, reader: asyncio.StreamReader,
                 writer: asyncio.StreamWriter, up: bool) -> None:
        self.relay, self.conn, self.reader, self.writer, self.up = relay, conn, reader, writer, up
        self.queue: collections.deque[tuple[float, bytes]] = collections.deque()
        self.buffered = 0
        self.changed = asyncio.Event()  # a chunk queued or taken, or the link changed

    async def read(self) -> None:
        relay = self.relay
        try:
            while True:
                while self.buffered >= relay.buffer_bytes:
                    self.changed.clear()
                    await self.changed.wait()
                rate = relay._rate_bps  # a narrow link reads 10 ms of it at a time
                data = await self.reader.read(CHUNK_BYTES if rate is None else
                                              max(1024, min(CHUNK_BYTES, int(rate / 100))))
                if not data:
                    break
                now = asyncio.get_running_loop().time()
                release = now + relay._delay_s
                relay._chunks += 1
                if relay._loss > 0.0 and relay._rng.random() < relay._loss:
                    relay._lost_chunks += 1
                    release += relay._penalty_s
                self.queue.append((release, data))
                self.buffered += len(data)
                self.changed.set()
        except (ConnectionError, OSError):
            pass
        self.queue.append((0.0, b""))  # end of stream: the writer closes after the rest
        self.changed.set()

    async def write(self) -> None:
        relay = self.relay
        loop = asyncio.get_running_loop()
        link_free = 0.0  # when the narrow link has sent what it was given (loop time)
        try:
            while True:
                while not self.queue:
                    self.changed.clear()
                    await self.changed.wait()
                release, data = self.queue[0]
                if not data:
                    break
                while not relay._flowing.is_set() or loop.time() < release:
                    if not relay._flowing.is_set():
                        await relay._flowing.wait()
                    else:
                        await asyncio.sleep(release - loop.time())
                if relay._rate_bps is not None:  # n bytes take n / rate to cross
                    link_free = max(link_free, loop.time()) + len(data) / relay._rate_bps
                    await asyncio.sleep(link_free - loop.time())
                self.queue.popleft()
                self.buffered -= len(data)
                self.changed.set()
                self.writer.write(data)
                await self.writer.drain()
                if self.up:
                    relay._bytes_up += len(data)
                else:
                    relay._bytes_down += len(data)
        except (ConnectionError, OSError):
            pass
        self.conn.close()


class _Connection:
    def __init__(self, relay: LinkRelay, client: tuple[asyncio.StreamReader,
                 asyncio.StreamWriter], upstream: tuple[asyncio.StreamReader,
                 asyncio.StreamWriter]) -> None:
        self.relay = relay
        self.writers = (client[1], upstream[1])
        self.pipes = (_Pipe(relay, self, client[0], upstream[1], up=True),
                      _Pipe(relay, self, upstream[0], client[1], up=False))
        self.tasks: list[asyncio.Task[None]] = []
        self.closed = False

    def start(self) -> None:
        for pipe in self.pipes:
            self.tasks += [asyncio.create_task(pipe.read()), asyncio.create_task(pipe.write())]

    def close(self, reset: bool = False) -> None:
        """Close both sockets (with a reset when ``reset``) and stop the pipes."""
        if self.closed:
            return
        self.closed = True
        self.relay._connections.discard(self)
        for writer in self.writers:
            if reset:
                _reset(writer)
            else:
                writer.close()
        current = asyncio.current_task()
        for task in self.tasks:
            if task is not current:
                task.cancel()


class LinkRelay:
    """A TCP relay from a free port on 127.0.0.1 to ``127.0.0.1:upstream_port`` (see the
    module docstring). ``seed`` draws the lost chunks; ``buffer_bytes`` bounds what each
    direction of a connection holds before it stops reading (TCP then pushes back);
    ``socket_buffer_bytes`` fixes the kernel's send and receive buffers of the relay's
    sockets (None: Linux autotunes them, up to megabytes), so that a narrow link
    (:meth:`set_rate`) pushes back on its senders soon."""

    def __init__(self, upstream_port: int, *, seed: int = 0, buffer_bytes: int = 4 << 20,
                 socket_buffer_bytes: int | None = None) -> None:
        self.upstream_port = upstream_port
        self.buffer_bytes = buffer_bytes
        self.socket_buffer_bytes = socket_buffer_bytes
        self.port = 0
        self._rng = random.Random(seed)
        self._delay_s = 0.0
        self._loss = 0.0
        self._penalty_s = LOSS_PENALTY_S
        self._rate_bps: float | None = None
        self._refusing = False
        self._connections: set[_Connection] = set()
        self._accepted = self._refused = 0
        self._bytes_up = self._bytes_down = self._chunks = self._lost_chunks = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: asyncio.Server | None = None
        self._flowing: asyncio.Event

    # ---- lifecycle ----------------------------------------------------------------------

    @property
    def endpoint(self) -> str:
        """The Zenoh endpoint to connect through the relay (``tcp/127.0.0.1:PORT``)."""
        if not self.port:
            raise RuntimeError("relay not started")
        return f"tcp/{HOST}:{self.port}"

    def start(self) -> LinkRelay:
        """Listen; returns once the port accepts connections."""
        if self._thread is not None:
            raise RuntimeError("relay already started")
        loop = asyncio.new_event_loop()
        self._loop = loop
        self._thread = threading.Thread(target=loop.run_forever, name="link-relay",
                                        daemon=True)
        self._thread.start()
        self._call(self._listen())
        return self

    def stop(self) -> None:
        """Close every connection and the listening socket; stop the loop. Idempotent."""
        loop, thread = self._loop, self._thread
        if loop is None or thread is None:
            return
        with contextlib.suppress(RuntimeError):
            self._call(self._shutdown())
        loop.call_soon_threadsafe(loop.stop)
        thread.join(CONTROL_TIMEOUT_S)
        if not thread.is_alive():
            loop.close()
        self._loop = self._thread = None

    def __enter__(self) -> LinkRelay:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    # ---- control ------------------------------------------------------------------------

    def cut(self) -> None:
        """Reset every open connection and refuse (accept and reset) new ones until
        :meth:`restore`; returns once every connection is closed."""
        async def apply() -> None:
            self._refusing = True
            for conn in list(self._connections):
                conn.close(reset=True)
        self._call(apply())

    def hold(self) -> None:
        """Forward nothing either way, close nothing, until :meth:`restore`."""
        async def apply() -> None:
            self._flowing.clear()
        self._call(apply())

    def restore(self) -> None:
        """Undo :meth:`cut` and :meth:`hold`: accept and forward again."""
        async def apply() -> None:
            self._refusing = False
            self._flowing.set()
        self._call(apply())

    def set_delay(self, delay_s: float) -> None:
        """Forward each chunk read from now on ``delay_s`` after it was read (each
        direction; 0 for none)."""
        if not delay_s >= 0.0:
            raise ValueError(f"delay {delay_s} s must be >= 0")

        async def apply() -> None:
            self._delay_s = delay_s
        self._call(apply())

    def set_loss(self, fraction: float, penalty_s: float = LOSS_PENALTY_S) -> None:
        """Hold ``fraction`` of the chunks read from now on (drawn from the seeded
        generator) ``penalty_s`` longer: TCP's retransmission of a lost segment."""
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"loss fraction {fraction} must be within [0, 1]")
        if not penalty_s >= 0.0:
            raise ValueError(f"loss penalty {penalty_s} s must be >= 0")

        async def apply() -> None:
            self._loss, self._penalty_s = fraction, penalty_s
        self._call(apply())

    def set_rate(self, bytes_per_s: float | None) -> None:
        """Forward at most ``bytes_per_s`` per direction of each connection (None: no
        limit)."""
        if bytes_per_s is not None and not bytes_per_s > 0:
            raise ValueError(f"rate {bytes_per_s} B/s must be positive")

        async def apply() -> None:
            self._rate_bps = bytes_per_s
        self._call(apply())

    def stats(self) -> RelayStats:
        async def read() -> RelayStats:
            return RelayStats(self._accepted, self._refused, len(self._connections),
                              self._bytes_up, self._bytes_down, self._chunks,
                              self._lost_chunks)
        return self._call(read())

    # ---- the loop's side ----------------------------------------------------------------

    def _call(self, coro: Coroutine[Any, Any, T]) -> T:
        loop = self._loop
        if loop is None:
            coro.close()
            raise RuntimeError("relay not started")
        return asyncio.run_coroutine_threadsafe(coro, loop).result(CONTROL_TIMEOUT_S)

    async def _listen(self) -> None:
        self._flowing = asyncio.Event()
        self._flowing.set()
        sock = self._socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((HOST, 0))  # accepted sockets inherit the buffer sizes
        self._server = await asyncio.start_server(self._accept, sock=sock)
        self.port = int(self._server.sockets[0].getsockname()[1])

    def _socket(self) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if self.socket_buffer_bytes is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.socket_buffer_bytes)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.socket_buffer_bytes)
        return sock

    async def _connect_upstream(self) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
        sock = self._socket()
        sock.setblocking(False)
        try:
            await asyncio.get_running_loop().sock_connect(sock, (HOST, self.upstream_port))
        except OSError:
            sock.close()
            raise
        return await asyncio.open_connection(sock=sock)

    async def _shutdown(self) -> None:
        if self._server is not None:
            self._server.close()
        tasks = [t for conn in self._connections for t in conn.tasks]
        for conn in list(self._connections):
            conn.close(reset=True)
        await asyncio.gather(*tasks, return_exceptions=True)
        if self._server is not None:
            await self._server.wait_closed()

    async def _accept(self, reader: asyncio.StreamReader,
                      writer: asyncio.StreamWriter) -> None:
        if self._refusing:
            self._refused += 1
            _reset(writer)
            return
        try:
            upstream = await self._connect_upstream()
        except OSError:
            self._refused += 1
            _reset(writer)
            return
        if self._refusing:  # cut while connecting upstream
            self._refused += 1
            _reset(writer)
            _reset(upstream[1])
            return
        self._accepted += 1
        conn = _Connection(self, (reader, writer), upstream)
        self._connections.add(conn)
        conn.start()
