"""A fake link for driving :class:`~uavcov.onboard.sim.mavlink_server.SimServer` in-process:
no socket; what the server sends is kept, one ``bytes`` a datagram (tests pair it with a
fake clock: ``SimServer(..., clock=lambda: now[0])``)."""

from __future__ import annotations

import socket

__all__ = ["MemoryLink"]


class MemoryLink:
    """A :class:`~uavcov.onboard.sim.mavlink_server.Link` that keeps every datagram
    written in :attr:`datagrams` (oldest first) and never has anything to read."""

    def __init__(self) -> None:
        self.datagrams: list[bytes] = []

    def readers(self) -> list[socket.socket]:
        return []

    def writers(self) -> list[socket.socket]:
        return []

    def on_readable(self, sock: socket.socket) -> list[bytes]:
        return []

    def on_writable(self, sock: socket.socket) -> None:
        return None

    def write(self, data: bytes) -> None:
        self.datagrams.append(data)

    def connected(self) -> bool:
        return True

    def close(self) -> None:
        return None
