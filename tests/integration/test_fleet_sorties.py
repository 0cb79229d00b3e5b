"""A mission longer than one battery, end to end over loopback Zenoh with real processes:
``ground-station start`` and two ``uav-agent`` processes whose simulators drain their
batteries by the mission's energy model, photograph each PoI and swap a landed UAV's
battery after a while (``--swap-after-s``). Each UAV flies at least three sorties; every
PoI gets one confirmed photo within 5 m, ``geo.txt`` has one line per photo, no PoI is
flown twice, the sorties are in the report, even though the ground station is killed
while a UAV swaps and an agent between two sorties, in the same run (one run: it is the
suite's longest fleet flight)."""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fleet_support import Proc, ground, report, uav_sim

from uavcov.common.argv import option
from uavcov.common.mission_file import load_mission
from uavcov.ground.fleet_plan import pad_offsets
from uavcov.ground.local_fleet import free_loopback_port, simulator_args

MISSION = Path(__file__).resolve().parents[1] / "data" / "missions" / "sorties-camera.toml"
#: simulated s on the pad before its simulator swaps a landed UAV's battery
SWAP_AFTER_S = 30.0
#: slower than the other fleet tests: each sortie's climbs and landings are 10 Hz of
#: telemetry the agents filter and publish, and the three sorties of two UAVs at 60x kept
#: this 2-core machine's agents seconds behind their vehicles
SPEEDUP = "20"


def sim_flags() -> list[str]:
    """The simulator flags of the mission's energy model and the swap (as --sim-arg)."""
    return simulator_args(load_mission(MISSION).energy, SWAP_AFTER_S)


def sortie_agent(procs: list[Proc], tmp_path: Path, uav: int, port: int, *,
                 mavlink: str | None = None, log: str | None = None) -> Proc:
    """``uav-agent`` for UAV ``uav`` with its outbox in ``tmp_path/store`` (a restarted
    one finds what it flew), on its own simulator or the vehicle at ``mavlink``."""
    args = ["-m", "uavcov.onboard", option("id", uav),
            option("connect", f"tcp/127.0.0.1:{port}"), option("speedup", SPEEDUP),
            option("timeout", 240), option("store-dir", tmp_path / "store")]
    args += [option("mavlink", mavlink)] if mavlink else sim_flags()
    p = Proc(args, tmp_path, tmp_path / (log or f"agent-{uav}.err"))
    procs.append(p)
    return p


def check_sortie_mission(tmp_path: Path) -> dict[str, Any]:
    """What the issue asks of the flown mission; the report."""
    doc = report(tmp_path)
    assert doc["complete"], doc
    assert doc["pois_captured"] == doc["pois"] == 12
    assert doc["pois_flown_twice"] == 0
    state = tmp_path / "state"
    geo = (state / "geo.txt").read_text().splitlines()
    assert len(geo) - 1 == doc["captures"]  # a header line, then one per photo
    features = json.loads((state / "photos.geojson").read_text())["features"]
    shown = [f["properties"]["poi_id"] for f in features]
    assert sorted(p for p in shown if p is not None) == list(range(12))  # each PoI once
    assert all(f["properties"]["distance_m"] <= 5.0 for f in features)
    by_uav: dict[int, list[dict[str, Any]]] = {}
    for row in doc["sorties"]:
        by_uav.setdefault(row["uav"], []).append(row)
    assert sorted(by_uav) == [1, 2]
    flown: list[int] = []
    for uav, rows in by_uav.items():
        assert len(rows) >= 3, (uav, rows)
        assert [r["index"] for r in rows] == list(range(1, len(rows) + 1))
        assert all(r["state"] in ("done", "cut") for r in rows)
        flown += [p for r in rows for p in r["visited"]]
        for r in rows:  # measured; above the prediction by the hover while a UAV holds
            # for its landing clearance behind the other (not in the plan)
            if r["used_wh"] is not None and r["state"] == "done":
                assert 0.8 < r["used_over_predicted"] < 2.0, r
    assert sorted(flown) == list(range(12))  # every PoI in exactly one sortie
    return doc


def swapping(log: Path) -> bool:
    """The agent whose log this is waits on its pad for a battery swap right now."""
    text = log.read_text(encoding="utf-8", errors="replace") if log.exists() else ""
    return text.count("swapping: waiting for a battery swap") > text.count("battery swapped")


def wait_until(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``cond`` (a file the agent writes) until it holds; AssertionError after
    ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"timeout waiting until {what}"
        time.sleep(0.02)  # polling a file: a condition check, not a readiness sleep


def test_a_ground_killed_during_a_swap_and_an_agent_killed_between_sorties_lose_nothing(
        procs: list[Proc], tmp_path: Path) -> None:
    mission = load_mission(MISSION)
    de, dn = pad_offsets(2, 5.0)[1]  # UAV 2's pad, beside the base
    pad = mission.frame.to_geodetic([[mission.base_m[0] + de, mission.base_m[1] + dn]])[0]
    # UAV 2's vehicle outlives its agent: a simulator of its own, slower to swap (120 s),
    # and a PX4 (UAV 1 flies ArduPilot)
    flags = [f.split("=", 1)[1] for f in simulator_args(mission.energy, 120.0)]
    _, url = uav_sim(procs, tmp_path, "sim-2", (float(pad[0]), float(pad[1])), SPEEDUP,
                     *flags, option("autopilot", "px4"))
    port = free_loopback_port()
    first = ground(procs, tmp_path, MISSION, port)
    first.wait_for(lambda line: line.startswith("ground station on"), 60)
    one = sortie_agent(procs, tmp_path, 1, port)
    two = sortie_agent(procs, tmp_path, 2, port, mavlink=url)

    # the ground dies while UAV 1 swaps, and comes back on the same state folder
    wait_until(lambda: swapping(tmp_path / "agent-1.err"), 120, "UAV 1 swaps")
    first.proc.send_signal(signal.SIGKILL)
    first.proc.wait(timeout=10)
    second = ground(procs, tmp_path, MISSION, port)
    second.wait_for(lambda line: line.startswith("resuming mission"), 60)

    # UAV 2's agent dies on its pad between two sorties, and is started again
    wait_until(lambda: swapping(tmp_path / "agent-2.err"), 120, "UAV 2 swaps")
    two.kill_group()  # the agent only: its vehicle is the other process
    again = sortie_agent(procs, tmp_path, 2, port, mavlink=url, log="agent-2-again.err")
    assert second.finish(240) == 0, "\n".join(second.lines)
    for p in (one, again):
        assert p.finish(60) == 0, "\n".join(p.lines)
    check_sortie_mission(tmp_path)
    events = [json.loads(line) for line in (tmp_path / "state" / "events.jsonl").open()]
    assert "mission_resumed" in [e["kind"] for e in events]
    swaps = [e for e in events if e["kind"] == "state" and e.get("to") == "swapping"]
    assert len({e["uav"] for e in swaps}) == 2  # both swapped on their pads
    restarted = (tmp_path / "agent-2-again.err").read_text()
    assert "sorties go on from an earlier run of this agent" in restarted
    assert "resumed in flight" not in restarted  # it was on its pad
