"""Ground station restart without loss, over loopback Zenoh with real processes: the
ground station is SIGKILLed mid-mission and restarted on the same state folder; the
agents fly on, reconnect, and the final report counts every PoI exactly once."""

from __future__ import annotations

import json
import re
import signal
from pathlib import Path

from fleet_support import MISSION_TOML, Proc, agent

from uavcov.ground.local_fleet import free_loopback_port

COVERAGE = re.compile(r"fleet: coverage\s+([0-9.]+) %")


def start_ground(procs: list[Proc], tmp_path: Path, mission: Path, port: int,
                 log: str) -> Proc:
    p = Proc(["-m", "uavcov.ground", "start", str(mission), "--listen",
              f"tcp/127.0.0.1:{port}", "--state-dir", str(tmp_path / "state"), "--timeout",
              "150", "--no-figure", "--status-interval", "0.5"], tmp_path, tmp_path / log)
    procs.append(p)
    return p


def test_a_killed_ground_station_resumes_the_mission_and_counts_each_poi_once(
        procs: list[Proc], tmp_path: Path) -> None:
    mission = tmp_path / "fleet-small.toml"
    mission.write_text(MISSION_TOML)
    port = free_loopback_port()
    first = start_ground(procs, tmp_path, mission, port, "ground-1.err")
    first.wait_for(lambda line: line.startswith("ground station on"), 60)
    agent(procs, tmp_path, 1, port)
    agent(procs, tmp_path, 2, port, autopilot="px4")  # a mixed fleet
    # mid-mission: some PoIs visited, not all
    first.wait_for(lambda line: (m := COVERAGE.search(line)) is not None
                   and 0.0 < float(m.group(1)) < 60.0, 120)
    first.proc.send_signal(signal.SIGKILL)
    first.proc.wait(timeout=10)

    second = start_ground(procs, tmp_path, mission, port, "ground-2.err")
    second.wait_for(lambda line: line.startswith("resuming mission"), 60)
    assert second.finish(150) == 0, "\n".join(second.lines)

    report = json.loads((tmp_path / "state" / "report.json").read_text())
    assert report["complete"]
    assert report["pois_visited"] == report["pois"] == 12
    assert sum(u["pois_visited"] for u in report["uavs"]) == 12  # nobody counted twice
    assert all(u["state"] == "done" for u in report["uavs"])
    events = [json.loads(line) for line in (tmp_path / "state" / "events.jsonl").open()]
    kinds = [e["kind"] for e in events]
    assert "mission_resumed" in kinds
    for p in procs[1:3]:
        assert p.finish(60) == 0, "\n".join(p.lines)
