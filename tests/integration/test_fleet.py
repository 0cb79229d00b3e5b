"""End to end over loopback Zenoh: real ``ground-station start`` and ``uav-agent`` processes,
each agent with its own built-in simulator (MAVLink over loopback UDP).

Readiness is always a condition with a deadline (a line on the ground's stdout, a file),
never a fixed sleep; ports are chosen at run time; every process is stopped at the end.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgpack
import pytest

from uavcov.common.keys import KeySpace, UavTopic
from uavcov.common.zenoh_bus import ZenohSettings, open_bus
from uavcov.ground.local_fleet import free_loopback_port

SPEEDUP = "60"
MISSION_TOML = """\
version = 1
name = "fleet-small"
seed = 5

[frame]
coordinates = "local"
origin_lat_deg = 45.0
origin_lon_deg = 7.6

[region]
outer = [[0.0, 0.0], [500.0, 0.0], [500.0, 400.0], [0.0, 400.0]]

[[no_fly]]
name = "mast"
polygon = [[200.0, 150.0], [260.0, 150.0], [260.0, 210.0], [200.0, 210.0]]

[base]
position = [-40.0, -40.0]

[sensor]
footprint = "circle:70"

[meshing]
pois = 12
max_iterations = 30

[routing]
ga = "paper"

[[uav]]
id = 1
speed_mps = 10.0
endurance_s = 1500.0
altitude_m = 30.0

[[uav]]
id = 2
speed_mps = 10.0
endurance_s = 1500.0
altitude_m = 30.0
"""


class Proc:
    """A child process whose stdout lines are collected; ``wait_for`` a line with a deadline."""

    def __init__(self, args: list[str], cwd: Path, log: Path) -> None:
        self._log = log.open("wb")
        self.proc = subprocess.Popen([sys.executable, "-u", *args], cwd=cwd,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=self._log, text=True)
        self.lines: list[str] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_for(self, pred: Callable[[str], bool], timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if pred(line):
                        return line
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and seen == len(self.lines)):
                    raise AssertionError("no such line; output so far:\n" +
                                         "\n".join(self.lines))
                self._cond.wait(min(left, 0.5))

    def finish(self, timeout_s: float) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            output = "\n".join(self.lines)
            raise AssertionError(f"did not finish in time; output:\n{output}") from None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


@pytest.fixture
def procs() -> Iterator[list[Proc]]:
    started: list[Proc] = []
    yield started
    for p in started:
        p.stop()


@pytest.fixture
def mission(tmp_path: Path) -> Path:
    path = tmp_path / "fleet-small.toml"
    path.write_text(MISSION_TOML)
    return path


def ground(procs: list[Proc], tmp_path: Path, mission: Path, port: int,
           *extra: str) -> Proc:
    p = Proc(["-m", "uavcov.ground", "start", str(mission), "--listen",
              f"tcp/127.0.0.1:{port}", "--state-dir", str(tmp_path / "state"),
              "--timeout", "150", "--no-figure", "--status-interval", "2", *extra],
             tmp_path, tmp_path / "ground.err")
    procs.append(p)
    return p


def agent(procs: list[Proc], tmp_path: Path, uav: int, port: int) -> Proc:
    p = Proc(["-m", "uavcov.onboard", "--id", str(uav), "--connect",
              f"tcp/127.0.0.1:{port}", "--speedup", SPEEDUP, "--timeout", "150"],
             tmp_path, tmp_path / f"agent-{uav}.err")
    procs.append(p)
    return p


def report(tmp_path: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((tmp_path / "state" / "report.json").read_text())
    return doc


def test_an_agent_that_starts_after_the_ground_published_still_gets_its_work(
        procs: list[Proc], tmp_path: Path, mission: Path) -> None:
    port = free_loopback_port()
    gs = ground(procs, tmp_path, mission, port)
    gs.wait_for(lambda line: line.startswith("ground station on"), 60)
    agent(procs, tmp_path, 1, port)
    # UAV 1's tour is in, so the assignments went out long before UAV 2's agent exists.
    gs.wait_for(lambda line: "UAV 1 tour:" in line, 60)
    agent(procs, tmp_path, 2, port)
    gs.wait_for(lambda line: "UAV 2 tour:" in line, 60)

    assert gs.finish(150) == 0, "\n".join(gs.lines)
    doc = report(tmp_path)
    assert doc["complete"]
    assert doc["pois_visited"] == doc["pois"] == 12
    for row in doc["uavs"]:
        assert row["state"] == "done"
        assert row["pois_visited"] == row["pois_assigned"] > 0
        assert row["flown_distance_m"] > 0.5 * row["planned_tour_m"]
    for p in procs[1:]:
        assert p.finish(30) == 0, "\n".join(p.lines)


def test_malformed_messages_on_every_key_are_dropped_and_the_mission_completes(
        procs: list[Proc], tmp_path: Path, mission: Path) -> None:
    port = free_loopback_port()
    gs = ground(procs, tmp_path, mission, port)
    gs.wait_for(lambda line: line.startswith("ground station on"), 60)
    keys = KeySpace()
    rogue = open_bus(ZenohSettings(mode="client", connect=(f"tcp/127.0.0.1:{port}",)),
                     timeout_s=10)
    try:
        junk: list[bytes] = [b"\xc1garbage", msgpack.packb({"v": 2, "kind": "telemetry"}),
                             msgpack.packb({"v": 1, "kind": "progress", "uav": 1}),
                             msgpack.packb([1, 2, 3])]
        agent(procs, tmp_path, 1, port)
        agent(procs, tmp_path, 2, port)
        gs.wait_for(lambda line: "UAV 1 agent joined" in line, 60)
        gs.wait_for(lambda line: "UAV 2 agent joined" in line, 60)
        topics: tuple[UavTopic, ...] = ("assignment", "tour", "telemetry", "progress",
                                        "command")
        for uav in (1, 2):
            for topic in topics:
                for payload in junk:
                    rogue.put(keys.uav(uav, topic), payload)
        assert gs.finish(150) == 0, "\n".join(gs.lines)
    finally:
        rogue.close()
    doc = report(tmp_path)
    assert doc["complete"]
    events = [json.loads(line) for line in (tmp_path / "state" / "events.jsonl").open()]
    dropped = [e for e in events if e["kind"] == "dropped"]
    assert len(dropped) == 2 * 3 * len(junk), [e["text"] for e in dropped]
    for uav in (1, 2):
        log_text = (tmp_path / f"agent-{uav}.err").read_text()
        assert "dropped" in log_text, log_text[-2000:]
