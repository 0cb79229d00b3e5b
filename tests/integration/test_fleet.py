"""End to end over loopback Zenoh: real ``ground-station start`` and ``uav-agent`` processes,
each agent with its own built-in simulator (MAVLink over loopback UDP).

Readiness is always a condition with a deadline (a line on the ground's stdout, a file),
never a fixed sleep; ports are chosen at run time; every process is stopped at the end.
"""

from __future__ import annotations

import json
from pathlib import Path

import msgpack
from fleet_support import Proc, agent, assert_small_mission_complete, ground, report

from uavcov.common.keys import KeySpace, UavTopic
from uavcov.common.zenoh_bus import ZenohSettings, open_bus
from uavcov.ground.local_fleet import free_loopback_port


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

    doc = assert_small_mission_complete(tmp_path, gs, procs[1:])
    for row in doc["uavs"]:
        assert row["flown_distance_m"] > 0.5 * row["planned_tour_m"]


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
