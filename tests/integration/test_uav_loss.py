"""UAV loss over loopback Zenoh with real processes: one of the four agents of the paper's
scenario 2 is SIGKILLed (with its simulator) mid-mission; the ground re-plans its
unvisited PoIs onto the three others, which amend their missions in flight, and every
PoI is still visited."""

from __future__ import annotations

import json
import re
from importlib import resources
from pathlib import Path

from fleet_support import Proc, agent

from uavcov.ground.local_fleet import free_loopback_port

COVERAGE = re.compile(r"fleet: coverage\s+([0-9.]+) %")


def test_a_killed_agent_s_pois_are_flown_by_the_others(procs: list[Proc],
                                                       tmp_path: Path) -> None:
    scenario = resources.files("uavcov.ground.scenarios") / "paper_scenario_2.toml"
    mission = tmp_path / "scenario-2.toml"
    mission.write_text(scenario.read_text())
    port = free_loopback_port()
    gs = Proc(["-m", "uavcov.ground", "start", str(mission), "--listen",
               f"tcp/127.0.0.1:{port}", "--state-dir", str(tmp_path / "state"),
               "--timeout", "240", "--no-figure", "--status-interval", "0.5",
               "--lost-after=3"],
              tmp_path, tmp_path / "ground.err")
    procs.append(gs)
    gs.wait_for(lambda line: line.startswith("ground station on"), 60)
    # a mixed fleet: UAVs 2 (the one lost) and 4 fly PX4, 1 and 3 ArduPilot
    agents = {uav: agent(procs, tmp_path, uav, port, speedup="60",
                         autopilot="px4" if uav % 2 == 0 else "ardupilot")
              for uav in (1, 2, 3, 4)}
    gs.wait_for(lambda line: (m := COVERAGE.search(line)) is not None
                and 20.0 <= float(m.group(1)) < 70.0, 180)
    agents[2].kill_group()

    # out of contact first (the ground cannot tell a dead agent from a dropped link),
    # presumed lost after the 3 s grace
    gs.wait_for(lambda line: "UAV 2 out of contact while" in line, 10)
    replan = gs.wait_for(lambda line: "re-plan (UAV 2" in line, 15)
    assert "moved" in replan
    assert gs.finish(240) == 0, "\n".join(gs.lines)

    report = json.loads((tmp_path / "state" / "report.json").read_text())
    assert report["complete"]
    assert report["pois_visited"] == report["pois"] == 80
    assert report["unassigned"] == []
    (rp,) = report["replans"]
    assert rp["from_uav"] == 2
    moved = {int(u): ids for u, ids in rp["moved"].items()}
    assert set(moved) <= {1, 3, 4}
    assert moved
    by_uav = {u["uav"]: u for u in report["uavs"]}
    assert by_uav[2]["state"] == "lost"
    for uav, ids in moved.items():
        assert by_uav[uav]["state"] == "done"
        assert by_uav[uav]["revision"] == 1
        assert by_uav[uav]["pois_visited"] >= len(ids)
    for uav in (1, 3, 4):
        assert agents[uav].finish(60) == 0, "\n".join(agents[uav].lines)
