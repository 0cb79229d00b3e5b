"""An agent killed and restarted mid-flight, with real processes: a ground station, one
``uav-sim`` per UAV started on its own (a vehicle that outlives its agent) and agents
flying them with ``--mavlink``. UAV 1's agent is SIGKILLed after its second PoI and
started again with the same command: it reads the mission and the current item back
from the vehicle, flies on without uploading or re-visiting anything, and the mission
completes with every PoI visited once."""

from __future__ import annotations

import json
import re
from pathlib import Path

from fleet_support import Proc, ground, mission_toml, uav_sim, wait_for_file_line

from uavcov.common.argv import option
from uavcov.common.geometry import EnuFrame
from uavcov.ground.fleet_plan import pad_offsets
from uavcov.ground.local_fleet import free_loopback_port

SPEEDUP = "20"
BASE_M = (-40.0, -40.0)
ORIGIN = (64.15, -21.94)  # Reykjavik: high latitude, west of Greenwich
MISSION_TOML = mission_toml("restart", seed=11, outer_m=(700.0, 500.0), base_m=BASE_M,
                            footprint_m=60.0, pois=20, uavs=2, origin=ORIGIN)
#: "PoI 3/10 visited: id 7 (mission item 4)" in an agent's log
VISITED = re.compile(r"PoI (\d+)/(\d+) visited: id (\d+) \(mission item (\d+)\)")
RESUMED = re.compile(r"resumed in flight at mission item (\d+) of (\d+)")


def _messages(path: Path) -> list[str]:
    """The ``msg`` of every JSON log line of an agent's stderr."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("{"):
            out.append(str(json.loads(line).get("msg", "")))
    return out


def _visits(messages: list[str]) -> list[tuple[int, int]]:
    """(PoI id, mission seq) of each visit the vehicle reported, in order."""
    return [(int(m[3]), int(m[4])) for msg in messages if (m := VISITED.search(msg))]


def _agent(procs: list[Proc], tmp_path: Path, uav: int, port: int, url: str,
           log_name: str) -> Proc:
    p = Proc(["-m", "uavcov.onboard", "--id", str(uav), "--connect", f"tcp/127.0.0.1:{port}",
              "--mavlink", url, "--speedup", SPEEDUP, "--timeout", "150",
              "--log-format", "json"], tmp_path, tmp_path / log_name)
    procs.append(p)
    return p


def test_a_restarted_agent_resumes_its_vehicle_without_revisiting(procs: list[Proc],
                                                                   tmp_path: Path) -> None:
    mission = tmp_path / "restart.toml"
    mission.write_text(MISSION_TOML)
    port = free_loopback_port()
    gs = ground(procs, tmp_path, mission, port, "--lost-after", "20")
    gs.wait_for(lambda line: line.startswith("ground station on"), 60)

    frame = EnuFrame(*ORIGIN)
    urls = {}
    # the restarted agent's vehicle is a PX4 (its mission read back from seq 0), the other
    # an ArduCopter
    for uav, (de, dn) in zip((1, 2), pad_offsets(2, 5.0), strict=True):
        pad = frame.to_geodetic([[BASE_M[0] + de, BASE_M[1] + dn]])[0]
        _, urls[uav] = uav_sim(procs, tmp_path, f"sim-{uav}", (float(pad[0]), float(pad[1])),
                               SPEEDUP, "--seed", str(uav),
                               option("autopilot", "px4" if uav == 1 else "ardupilot"))
    first = _agent(procs, tmp_path, 1, port, urls[1], "agent-1.err")
    other = _agent(procs, tmp_path, 2, port, urls[2], "agent-2.err")

    wait_for_file_line(tmp_path / "agent-1.err",
                       lambda line: re.search(r"PoI 2/\d+ visited", line) is not None, 90,
                       alive=lambda: first.proc.poll() is None)
    first.kill_group()
    before = _visits(_messages(tmp_path / "agent-1.err"))
    total = int(next(m for msg in _messages(tmp_path / "agent-1.err")
                     if (m := VISITED.search(msg)))[2])
    assert 2 <= len(before) < total, before

    again = _agent(procs, tmp_path, 1, port, urls[1], "agent-1-restarted.err")
    gs.wait_for(lambda line: "UAV 1 agent is back after" in line, 30)
    assert gs.finish(150) == 0, "\n".join(gs.lines)
    assert again.finish(60) == 0, "\n".join(again.lines)
    assert other.finish(60) == 0, "\n".join(other.lines)

    report = json.loads((tmp_path / "state" / "report.json").read_text())
    assert report["complete"]
    assert report["pois_visited"] == report["pois"] == 20
    by_uav = {u["uav"]: u for u in report["uavs"]}
    assert by_uav[1]["state"] == "done"
    assert by_uav[1]["revision"] == 0  # resumed, not re-planned
    assert report["replans"] == []
    assert sum(u["pois_visited"] for u in report["uavs"]) == 20
    events = [json.loads(line) for line in
              (tmp_path / "state" / "events.jsonl").read_text().splitlines()]
    counted = [e["poi"] for e in events if e["kind"] == "poi_visited"]
    assert sorted(counted) == sorted(set(counted))
    assert len(counted) == 20

    after_log = _messages(tmp_path / "agent-1-restarted.err")
    (resumed,) = [m for msg in after_log if (m := RESUMED.search(msg))]
    assert int(resumed[1]) > max(seq for _, seq in before)
    assert not any(msg.startswith("uploaded mission") for msg in after_log)
    assert not any(msg.startswith("armed, taking off") for msg in after_log)
    after = _visits(after_log)
    assert {p for p, _ in after}.isdisjoint({p for p, _ in before})
    assert all(seq > max(s for _, s in before) for _, seq in after)
    already = _already(after_log)  # before the kill, and while no agent ran
    assert already >= len(before)
    assert already + len(after) == total
    assert any(msg.startswith("done: ") for msg in after_log)


def _already(messages: list[str]) -> int:
    """How many PoIs the restarted agent found visited (``resumed ...: k/n PoIs already
    visited``): the vehicle's items below its current one."""
    for msg in messages:
        if (m := re.search(r"(\d+)/\d+ PoIs already visited", msg)) and RESUMED.search(msg):
            return int(m[1])
    return 0
