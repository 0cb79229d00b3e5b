"""Zenoh across the link cutter: a ground router process, an agent-side client session
connected through tests/integration/link_relay.py, the link cut or silenced and restored.

The ground is a router in a process of its own (``python -c GROUND port``: the ground
station's session, with its subscribers, liveliness watch and assignment queryable in the
router itself), printing one JSON line per thing it sees, stamped with the system's
monotonic clock (the same in every process on Linux). The agent side is this test's
:func:`open_bus` client session, opened the way ``uav-agent`` opens it
(``ZenohSettings(mode="client", connect=...)``: the retry of :class:`ConnectRetry`), with
a 3 s lease, through the relay. It declares its token and puts a progress message every
50 ms. Then:

* ``cut()`` (every connection reset): the ground sees the token go at once;
* ``hold()`` (silence, nothing closed): the ground sees it go within the lease;
* ``restore()``: the session comes back by itself, its token and its puts reach the ground
  again and the ground's queryable answers it, within ``period_max_ms`` (1 s) and a margin,
  whether the outage lasted 1 s or 20 s (the back-off is capped, not growing).

Every wait has a deadline; the measured times are in the test's output
(``pytest -s``) and in docs/protocol.md, "Quality of service".
"""

from __future__ import annotations

import json
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from link_relay import LinkRelay

from uavcov.common.zenoh_bus import ConnectRetry, ZenohBus, ZenohSettings, open_bus
from uavcov.ground.local_fleet import free_loopback_port

DEADLINE_S = 15.0
LEASE_MS = 3000
PUT_PERIOD_S = 0.05
#: The agent's reconnection after the link is back: at most one retry period
#: (ConnectRetry.period_max_ms) plus the handshake; the margin covers a busy machine.
RECONNECT_BUDGET_S = ConnectRetry().period_max_ms / 1000.0 + 1.0

GROUND = """
import json, signal, sys, threading, time
from uavcov.common.zenoh_bus import ZenohSettings, open_bus
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
lock = threading.Lock()
def say(**doc):
    with lock:
        print(json.dumps({"t": time.monotonic(), **doc}), flush=True)
bus = open_bus(ZenohSettings(mode="router", listen=(f"tcp/127.0.0.1:{sys.argv[1]}",)), 5.0)
try:
    bus.watch_alive("it/alive/uav/*", lambda key, alive: say(kind="alive", key=key, alive=alive))
    bus.subscribe("it/uav/*/progress",
                  lambda key, payload: say(kind="put", key=key, seq=int(payload)))
    bus.serve("it/uav/*/assignment", lambda key: [(key, b"plan")])
    say(kind="ready")
    sys.stdin.read()
finally:
    bus.close()
"""


class Ground:
    """The ground router process and what it has printed, with its monotonic stamps."""

    def __init__(self, port: int, err: Path) -> None:
        self._err = err.open("wb")
        self.proc = subprocess.Popen([sys.executable, "-c", GROUND, str(port)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self._err, text=True)
        self.lines: list[dict[str, Any]] = []
        self.cond = threading.Condition()
        assert self.proc.stdout is not None
        readable, _, _ = select.select([self.proc.stdout], [], [], DEADLINE_S)
        first = self.proc.stdout.readline() if readable else ""
        if not first:
            self.stop()
            raise AssertionError(f"ground not ready:\n{err.read_text()}")
        assert json.loads(first)["kind"] == "ready"
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self.cond:
                self.lines.append(json.loads(line))
                self.cond.notify_all()

    def wait_for(self, pred: Callable[[dict[str, Any]], bool], after: float,
                 timeout_s: float = DEADLINE_S) -> dict[str, Any]:
        """The first line stamped after ``after`` (monotonic s) satisfying ``pred``."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while True:
                for doc in self.lines:
                    if doc["t"] > after and pred(doc):
                        return doc
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"the ground never saw it; it saw {self.lines[-5:]}")
                self.cond.wait(left)

    def seqs(self, since: float, until: float) -> list[int]:
        with self.cond:
            return [d["seq"] for d in self.lines if d["kind"] == "put" and since < d["t"] <= until]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._err.close()


class Agent:
    """The agent-side session through the relay: its token, and a progress put every 50 ms
    (``seq`` 1, 2, ...), each sent at a recorded monotonic time."""

    def __init__(self, endpoint: str) -> None:
        self.bus: ZenohBus = open_bus(ZenohSettings(mode="client", connect=(endpoint,),
                                                    lease_ms=LEASE_MS), DEADLINE_S)
        self.bus.declare_alive("it/alive/uav/1")
        self.sent: list[tuple[int, float]] = []
        self.longest_put_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._pump)
        self._thread.start()

    def _pump(self) -> None:
        seq = 0
        while not self._stop.wait(PUT_PERIOD_S):
            seq += 1
            start = time.monotonic()
            self.bus.put("it/uav/1/progress", str(seq).encode())
            self.longest_put_s = max(self.longest_put_s, time.monotonic() - start)
            self.sent.append((seq, start))

    def sent_between(self, since: float, until: float) -> list[int]:
        return [seq for seq, t in self.sent if since < t <= until]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(DEADLINE_S)
        self.bus.close()


@dataclass
class Link:
    ground: Ground
    relay: LinkRelay
    agent: Agent


@pytest.fixture
def link(tmp_path: Path) -> Iterator[Link]:
    port = free_loopback_port()
    ground = Ground(port, tmp_path / "ground.err")
    relay = LinkRelay(port)
    agent: Agent | None = None
    try:
        relay.start()
        agent = Agent(relay.endpoint)
        yield Link(ground, relay, agent)
    finally:
        if agent is not None:
            agent.close()
        relay.stop()
        ground.stop()


def token(alive: bool) -> Callable[[dict[str, Any]], bool]:
    return lambda d: d["kind"] == "alive" and d["key"] == "it/alive/uav/1" and d["alive"] is alive


def is_put(d: dict[str, Any]) -> bool:
    return bool(d["kind"] == "put")


def answered(agent: Agent, deadline_s: float) -> float:
    """Monotonic time at which the ground's queryable first answers the agent."""
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        if agent.bus.query("it/uav/1/assignment", 0.5) == [("it/uav/1/assignment", b"plan")]:
            return time.monotonic()
        time.sleep(0.02)
    raise AssertionError("the ground's queryable never answered after the link came back")


def outage(link: Link, how: str, outage_s: float) -> dict[str, float]:
    """Cut or hold the link for ``outage_s``, restore it; what the ground saw, when (s)."""
    ground, relay, agent = link.ground, link.relay, link.agent
    start = time.monotonic()
    ground.wait_for(token(True), after=0.0)
    ground.wait_for(is_put, after=start)  # flowing before
    t_cut = time.monotonic()
    if how == "cut":
        relay.cut()
    else:
        relay.hold()
    gone = ground.wait_for(token(False), after=t_cut)["t"] - t_cut
    time.sleep(max(0.0, t_cut + outage_s - time.monotonic()))  # the outage under test
    t_back = time.monotonic()
    relay.restore()
    back = ground.wait_for(token(True), after=t_back)["t"] - t_back
    first_put = ground.wait_for(is_put, after=t_back)
    query = answered(agent, DEADLINE_S) - t_back
    figures = {"token_gone_s": round(gone, 3), "token_back_s": round(back, 3),
               "first_put_back_s": round(first_put["t"] - t_back, 3),
               "query_answered_s": round(query, 3)}
    print(f"{how} {outage_s:g} s: {figures}, longest put {agent.longest_put_s:.3f} s")
    # the puts made while the link was gone never arrive (Zenoh drops them: no route)
    lost_window = agent.sent_between(t_cut + gone + 0.2, t_back)
    assert lost_window, "no put was made during the outage"
    assert not set(ground.seqs(0.0, time.monotonic())) & set(lost_window)
    return figures


def test_a_cut_link_drops_the_token_at_once_and_the_agent_comes_back_by_itself(
        link: Link) -> None:
    figures = outage(link, "cut", 3.0)
    assert figures["token_gone_s"] < 0.5  # a reset link: no lease to wait for
    assert figures["token_back_s"] < RECONNECT_BUDGET_S
    assert figures["first_put_back_s"] < RECONNECT_BUDGET_S
    assert figures["query_answered_s"] < RECONNECT_BUDGET_S + 0.5
    assert link.agent.longest_put_s < 0.5  # a put never blocks on a link that is gone


def test_a_silent_link_loses_the_token_within_the_lease_and_the_agent_comes_back(
        link: Link) -> None:
    figures = outage(link, "hold", 6.0)
    lease_s = LEASE_MS / 1000.0
    # expired between the lease minus one keep-alive period (lease / 4) and the lease
    assert lease_s * 0.75 - 0.1 <= figures["token_gone_s"] < lease_s + 1.0
    assert figures["token_back_s"] < RECONNECT_BUDGET_S
    assert figures["first_put_back_s"] < RECONNECT_BUDGET_S


def test_after_a_long_outage_the_agent_still_comes_back_within_one_retry_period(
        link: Link) -> None:
    figures = outage(link, "cut", 20.0)  # long enough for the back-off to reach its cap
    assert figures["token_back_s"] < RECONNECT_BUDGET_S
    assert figures["first_put_back_s"] < RECONNECT_BUDGET_S
    assert link.relay.stats().refused >= 10  # it kept retrying all along
