"""A camera mission end to end over loopback Zenoh: real ``ground-station start`` and two
``uav-agent`` processes, each with its built-in simulator's camera. Every photo goes to
the ground as a ``capture``; the mission ends with photos.geojson and geo.txt holding one
photo per PoI; a shot a simulator drops is retaken, and a PoI whose retakes are all
dropped too is reported without a photo."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fleet_support import SPEEDUP, Proc, ground, mission_toml, report

from uavcov.common.argv import option
from uavcov.ground import cli
from uavcov.ground.local_fleet import free_loopback_port

#: fleet_support's two-UAV mission file with a [camera] table instead of [sensor]: a
#: 80 m x 50 m field photographed from 30 m (9 PoIs)
CAMERA_TOML = mission_toml(
    "fleet-camera", seed=5, outer_m=(80.0, 50.0), base_m=(-20.0, -20.0), footprint_m=1.0,
    pois=9, uavs=2, altitude_m=30.0).replace(
    '[sensor]\nfootprint = "circle:1"\n',
    '[camera]\npreset = "dji-phantom-4-pro"\naltitude_m = 30.0\n'
    "front_overlap_pct = 10.0\nside_overlap_pct = 10.0\nhold_s = 1.0\n")


def camera_agent(procs: list[Proc], tmp_path: Path, uav: int, port: int,
                 *sim_args: str, speedup: str = SPEEDUP) -> Proc:
    """``uav-agent`` for UAV ``uav`` with extra flags for its simulator."""
    p = Proc(["-m", "uavcov.onboard", option("id", uav),
              option("connect", f"tcp/127.0.0.1:{port}"), option("speedup", speedup),
              option("timeout", 150), *(option("sim-arg", a) for a in sim_args)],
             tmp_path, tmp_path / f"agent-{uav}.err")
    procs.append(p)
    return p


def fly(procs: list[Proc], tmp_path: Path, uav1_sim: tuple[str, ...] = (),
        uav2_sim: tuple[str, ...] = (),
        speedup: str = SPEEDUP) -> tuple[int, dict[str, Any], list[Proc]]:
    mission = tmp_path / "fleet-camera.toml"
    assert "[camera]" in CAMERA_TOML
    assert "[sensor]" not in CAMERA_TOML
    mission.write_text(CAMERA_TOML)
    port = free_loopback_port()
    gs = ground(procs, tmp_path, mission, port)
    gs.wait_for(lambda line: line.startswith("ground station on"), 60)
    agents = [camera_agent(procs, tmp_path, 1, port, *uav1_sim, speedup=speedup),
              camera_agent(procs, tmp_path, 2, port, *uav2_sim, speedup=speedup)]
    status = gs.finish(150)
    for p in agents:
        assert p.finish(30) == 0, "\n".join(p.lines)
    return status, report(tmp_path), [gs, *agents]


def photos(tmp_path: Path) -> tuple[dict[str, Any], list[str]]:
    state = tmp_path / "state"
    doc: dict[str, Any] = json.loads((state / "photos.geojson").read_text())
    return doc, (state / "geo.txt").read_text().splitlines()


def test_a_camera_mission_ends_with_one_confirmed_photo_per_poi(
        procs: list[Proc], tmp_path: Path) -> None:
    # a mixed fleet: UAV 2's photos confirmed by PX4's CAMERA_IMAGE_CAPTURED, UAV 1's by
    # ArduPilot's CAMERA_FEEDBACK
    status, doc, (gs, *_) = fly(procs, tmp_path, uav2_sim=("--autopilot=px4",))
    assert status == 0, "\n".join(gs.lines)
    n = doc["pois"]
    assert 6 <= n <= 12
    assert doc["camera"] is True
    assert doc["complete"]
    assert doc["pois_captured"] == doc["captures"] == n
    assert doc["uncaptured"] == []
    assert sum(u["captures"] for u in doc["uavs"]) == n
    geo, lines = photos(tmp_path)
    assert geo["type"] == "FeatureCollection"
    poi_ids = [f["properties"]["poi_id"] for f in geo["features"]]
    assert sorted(poi_ids) == list(range(n))  # one photo per PoI, each at its PoI
    for f in geo["features"]:
        lon, lat, _ = f["geometry"]["coordinates"]
        assert -180 <= lon <= 180
        assert abs(lat - -33.45) < 0.01
        assert abs(lon - -70.66) < 0.01
    assert lines[0] == "EPSG:4326"
    assert len(lines) == 1 + n
    names = [line.split(" ")[0] for line in lines[1:]]
    assert len(set(names)) == n
    assert all(name.startswith(("uav1_", "uav2_")) and name.endswith(".jpg") for name in names)
    assert f"{n} of {n} PoIs covered" in "\n".join(gs.lines)


def test_dropped_shots_are_retaken_and_a_poi_past_its_retakes_is_reported(
        procs: list[Proc], tmp_path: Path) -> None:
    # UAV 1's first shot is lost once (retaken); UAV 2's first PoI (its camera trigger is
    # mission item 4, after TAKEOFF, MOUNT_PITCH and the PoI's WAYPOINT) loses its shot and
    # both retakes (2 by default), whenever they come: reported without a photo
    # at 25x: a retake is the agent's answer to its vehicle's telemetry, and at 60x the
    # vehicle has flown a few PoIs on before this 2-core machine's agents answer
    status, doc, (gs, *_) = fly(procs, tmp_path,
                                uav1_sim=("--fault-drop-shots=1", "--autopilot=px4"),
                                uav2_sim=("--fault-drop-shots-at=4",), speedup="25")
    assert status == 1, "\n".join(gs.lines)  # incomplete: one PoI has no photo
    n = doc["pois"]
    assert not doc["complete"]
    assert doc["pois_visited"] == n  # every PoI was flown to ...
    assert len(doc["uncaptured"]) == 1  # ... and all but one photographed
    assert doc["pois_captured"] == doc["captures"] == n - 1
    rows = {u["uav"]: u for u in doc["uavs"]}
    assert rows[1]["pois_captured"] == rows[1]["pois_assigned"]  # thanks to its retake
    assert rows[2]["pois_captured"] == rows[2]["pois_assigned"] - 1
    one, two = ((tmp_path / f"agent-{k}.err").read_text() for k in (1, 2))  # agents' logs
    assert one.count("retaking the photo at PoI") == 1, one
    assert two.count("retaking the photo at PoI") == 2, two
    missing = doc["uncaptured"][0]
    assert f"warning: no photo confirmed at PoI {missing} after 3 shots" in two
    geo, lines = photos(tmp_path)
    shown = {f["properties"]["poi_id"] for f in geo["features"]}
    assert shown == set(range(n)) - {missing}
    assert len(lines) == n  # EPSG line + n - 1 photos
    assert "1 without a photo: PoI" in "\n".join(gs.lines)
    # the mission report lists it too
    assert cli.main(["report", str(tmp_path / "state")]) == 0
    md = (tmp_path / "state" / "mission-report.md").read_text()
    assert f"PoIs without a confirmed photo (1): {missing}." in md
    assert "| Camera | DJI Phantom 4 Pro (preset `dji-phantom-4-pro`): GSD " in md
