"""Two ground-side Zenoh routers in separate processes, chained: what a relay deployment is.

Router A listens on 127.0.0.1:pA; router B listens on pB and connects to A (ports free at
run time, loopback only, multicast scouting off). An "agent" client session knows only B,
a "ground" client session only A; liveliness, telemetry puts and the assignment query
cross both routers. Every wait has a deadline; the routers stop on SIGTERM or stdin EOF
with status 0 (a router that hung at exit would fail the test) and are killed if not.
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import cast

import pytest

from uavcov.common.bus import Bus
from uavcov.common.keys import KeySpace
from uavcov.common.schema import Assignment, Telemetry, decode_as, encode
from uavcov.common.zenoh_bus import ZenohSettings, open_bus

DEADLINE_S = 10.0

#: A router process: ``python -c ROUTER listen [connect]``. It prints one JSON line once
#: open, then serves until stdin closes or SIGTERM, closing its session in ``finally`` (it
#: holds a callback subscriber, whose non-daemon thread would hang an unclosed exit).
ROUTER = """
import json, signal, sys
from uavcov.common.zenoh_bus import ZenohSettings, open_bus
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
listen, connect = sys.argv[1], tuple(sys.argv[2:])
bus = open_bus(ZenohSettings(mode="router", listen=(listen,), connect=connect), 5.0)
try:
    bus.subscribe("**", lambda key, payload: None)
    print(json.dumps({"zid": bus.zid(), "listen": listen, "connect": connect}), flush=True)
    sys.stdin.read()
finally:
    bus.close()
"""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(condition: Callable[[], bool], timeout_s: float = DEADLINE_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


class Router:
    """One router process."""

    def __init__(self, listen: str, connect: tuple[str, ...] = ()) -> None:
        self.listen = listen
        self.proc = subprocess.Popen(
            [sys.executable, "-c", ROUTER, listen, *connect], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ))

    def ready(self, timeout_s: float = DEADLINE_S) -> dict[str, object]:
        """Its ready line; AssertionError (with its stderr) if it exits or is silent."""
        assert self.proc.stdout is not None
        readable, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        line = self.proc.stdout.readline() if readable else ""
        if not line:
            self.stop()
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise AssertionError(f"router {self.listen} not ready: exit {self.proc.returncode}"
                                 f"\n{err}")
        doc = json.loads(line)
        assert isinstance(doc, dict)
        return doc

    def stop(self, how: str = "term") -> int:
        """Stop it (SIGTERM or closing stdin) and its exit status; killed after 5 s."""
        if self.proc.poll() is None:
            if how == "term":
                self.proc.send_signal(signal.SIGTERM)
            elif self.proc.stdin is not None:
                self.proc.stdin.close()
        try:
            return self.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5.0)
            raise AssertionError(f"router {self.listen} did not exit within 5 s") from None


def start_router(connect: tuple[str, ...] = ()) -> tuple[Router, str]:
    """A ready router on a free port (a port taken meanwhile is retried)."""
    for _ in range(3):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        router = Router(endpoint, connect)
        try:
            router.ready()
        except AssertionError:
            continue
        return router, endpoint
    raise AssertionError("could not start a router")


class Events:
    """Thread-safe record of callback calls."""

    def __init__(self) -> None:
        self.items: list[tuple[str, object]] = []
        self.lock = threading.Lock()

    def __call__(self, key: str, value: object) -> None:
        with self.lock:
            self.items.append((key, value))

    def has(self, item: tuple[str, object]) -> bool:
        with self.lock:
            return item in self.items

    def values(self, key: str) -> list[object]:
        with self.lock:
            return [v for k, v in self.items if k == key]


@pytest.fixture
def processes() -> Iterator[list[Router]]:
    started: list[Router] = []
    try:
        yield started
    finally:
        for router in started:
            if router.proc.poll() is None:
                router.proc.kill()
                router.proc.wait(5.0)


KEYS = KeySpace("it")


def telemetry(t_s: float) -> Telemetry:
    return Telemetry(uav=1, mission="two routers", mission_id="m1", t_s=t_s, lat_deg=47.39,
                     lon_deg=8.54, alt_m=30.0, vel_enu_mps=(5.0, 0.0, 0.0), pos_std_m=0.3,
                     vel_std_mps=0.1, mode="AUTO", armed=True, battery_pct=90.0, current_seq=2,
                     visited=(4,), sent_unix_s=time.time())


ASSIGNMENT = Assignment(
    uav=1, mission="two routers", mission_id="m1", revision=0, origin_lat_deg=47.39,
    origin_lon_deg=8.54, origin_alt_m=400.0, base_enu_m=(0.0, 0.0), pad_enu_m=(0.0, 0.0),
    poi_ids=(4, 5),
    pois_enu_m=((10.0, 0.0), (0.0, 10.0)), no_fly_enu_m=(), altitude_m=30.0, speed_mps=8.0,
    endurance_s=900.0, takeoff_delay_s=0.0, land_on_clearance=False, hold_timeout_s=600.0,
    ga="enhanced", population=None, generations=None,
    time_budget_s=0.2, clearance_m=5.0, seed=1)


@pytest.mark.parametrize("order", ["A first", "B first"])
def test_puts_liveliness_and_queries_cross_two_routers(processes: list[Router],
                                                       order: str) -> None:
    if order == "A first":
        router_a, endpoint_a = start_router()
        processes.append(router_a)
        router_b, endpoint_b = start_router(connect=(endpoint_a,))
        processes.append(router_b)
    else:  # B starts with A down and keeps retrying its connect in the background
        endpoint_a = f"tcp/127.0.0.1:{free_port()}"
        router_b, endpoint_b = start_router(connect=(endpoint_a,))
        processes.append(router_b)
        router_a = Router(endpoint_a)
        processes.append(router_a)
        router_a.ready()

    sessions: list[Bus] = []
    try:
        ground = open_bus(ZenohSettings(mode="client", connect=(endpoint_a,)), DEADLINE_S)
        sessions.append(ground)
        agent = open_bus(ZenohSettings(mode="client", connect=(endpoint_b,)), DEADLINE_S)
        sessions.append(agent)

        # Liveliness, both ways: each side's token reaches the other through A and B.
        fleet, station = Events(), Events()
        ground.watch_alive(KEYS.every_alive_uav(), fleet)
        agent.watch_alive(KEYS.alive_ground(), station)
        agent.declare_alive(KEYS.alive_uav(1))
        ground.declare_alive(KEYS.alive_ground())
        assert wait_until(lambda: fleet.has((KEYS.alive_uav(1), True))), "agent token not seen"
        assert wait_until(lambda: station.has((KEYS.alive_ground(), True)))

        # Telemetry agent -> ground (put until the subscription has crossed both routers).
        received = Events()
        ground.subscribe(KEYS.every_uav("telemetry"), received)
        deadline = time.monotonic() + DEADLINE_S
        sent = 0
        while not received.values(KEYS.telemetry(1)):
            assert time.monotonic() < deadline, "telemetry never reached the ground"
            sent += 1
            agent.put(KEYS.telemetry(1), encode(telemetry(float(sent))))
            wait_until(lambda: bool(received.values(KEYS.telemetry(1))), 0.05)
        for t in range(sent + 1, sent + 21):  # then 20 more, all delivered in order
            agent.put(KEYS.telemetry(1), encode(telemetry(float(t))))
        assert wait_until(lambda: len(received.values(KEYS.telemetry(1))) >= 21)
        times = [decode_as(cast(bytes, p), Telemetry, KEYS.telemetry(1)).t_s
                 for p in received.values(KEYS.telemetry(1))]
        assert times[-20:] == [float(t) for t in range(sent + 1, sent + 21)]

        # The assignment, ground -> agent, as a query from the agent (a late joiner).
        ground.serve(KEYS.every_uav("assignment"), lambda key: [
            (KEYS.assignment(1), encode(ASSIGNMENT))] if key in (
                KEYS.assignment(1), KEYS.every_uav("assignment")) else [])
        replies: list[tuple[str, bytes]] = []

        def answered() -> bool:
            replies[:] = agent.query(KEYS.assignment(1), 2.0)
            return bool(replies)

        assert wait_until(answered), "the assignment query was never answered"
        assert [k for k, _ in replies] == [KEYS.assignment(1)]
        assert decode_as(replies[0][1], Assignment, replies[0][0]) == ASSIGNMENT
        assert agent.query(KEYS.assignment(2), 2.0) == []

        # The agent goes: the ground sees its token disappear.
        agent.close()
        assert wait_until(lambda: fleet.has((KEYS.alive_uav(1), False)))
    finally:
        for bus in reversed(sessions):
            bus.close()
    assert router_b.stop("term") == 0
    assert router_a.stop("eof") == 0


def test_an_agent_sees_the_ground_station_go_when_its_router_dies(
        processes: list[Router]) -> None:
    router_a, endpoint_a = start_router()
    processes.append(router_a)
    router_b, endpoint_b = start_router(connect=(endpoint_a,))
    processes.append(router_b)
    with open_bus(ZenohSettings(mode="client", connect=(endpoint_a,)), DEADLINE_S) as ground, \
            open_bus(ZenohSettings(mode="client", connect=(endpoint_b,)), DEADLINE_S) as agent:
        station = Events()
        agent.watch_alive(KEYS.alive_ground(), station)
        ground.declare_alive(KEYS.alive_ground())
        assert wait_until(lambda: station.has((KEYS.alive_ground(), True)))
        router_a.proc.kill()  # the ground's router dies without closing anything
        router_a.proc.wait(5.0)
        assert wait_until(lambda: station.has((KEYS.alive_ground(), False)))
    assert router_b.stop("term") == 0
