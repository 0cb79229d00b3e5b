"""Camera tour benchmark: planning scenario 2 with a camera, and its tour times flown.

Prints one JSON object, every figure beside a reference measured in the same run:

* ``planning``: ``ground-station plan`` of the paper's scenario 2 with a camera (the
  ``dji-phantom-4-pro`` preset for 3 cm/px instead of the scenario's footprint, every UAV
  at the camera's altitude) against the same scenario without a camera: wall seconds
  from the command's start to its exit, start-up and figure included, each a separate
  process, the two alternating, the median of ``--runs`` each (target: < 2 s with the
  camera; ``camera_over_plain`` is the ratio of the medians);
* ``flights``: every UAV of the camera plan flies its mission, built from the written
  plan.json exactly as ``uav-agent fly`` builds it (:func:`mission_from_plan`, then the
  agent's MISSION_ITEM_INT fields as the simulator reads them), in the built-in
  simulator's vehicle model (:mod:`uavcov.onboard.sim.model`) in this process: stepped
  0.05 simulated s at a time, no MAVLink, no wall clock, speed as the plan's. ``flown_s``
  runs from the take-off item's completion (at the take-off altitude over the base) to
  the start of the landing (back over the base at rest), the span the plan's
  ``estimated_flight_s`` covers; ``ratio`` = estimate / flown (target: within 5 %).
  ``old_estimate_s`` is the estimate before the stops were modelled (tour length /
  speed + hold_s per PoI) and its ratio, the reference;
* ``without_camera``: the same flights for the plan without a camera, whose estimate is
  still the tour at cruise speed (no target: how far that is from the flight).

Deterministic: the scenario's seed plans; ``--seed`` seeds the simulator's generator (its
GPS noise, which the flown span does not depend on).

Run: ``python bench/bench_camera_tour.py [--runs N] [--seed S]`` (README, "Benchmarks").
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from uavcov.onboard.autopilot.mavlink_items import wire_item
from uavcov.onboard.mission_items import FlightMission, mission_from_plan
from uavcov.onboard.sim import model as sim
from uavcov.onboard.sim.mavlink_server import LOCATED_COMMANDS

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_2 = ROOT / "ground" / "scenarios" / "paper_scenario_2.toml"
PRESET = "dji-phantom-4-pro"
GSD_CM = 3.0
TARGET_WALL_S = 2.0
TARGET_TOLERANCE = 0.05
STEP_S = 0.05  # the vehicle model's own sub-step
TIMEOUT_S = 120


def camera_scenario(tmp: Path) -> Path:
    """Scenario 2 with the camera instead of its circle footprint; the UAVs' altitudes go
    (with a camera every UAV flies at the camera's)."""
    text = SCENARIO_2.read_text(encoding="utf-8")
    with_camera = text.replace('[sensor]\nfootprint = "circle:160"\n',
                               f'[camera]\npreset = "{PRESET}"\ngsd_cm = {GSD_CM}\n')
    if with_camera == text:
        raise RuntimeError(f"{SCENARIO_2}: no [sensor] footprint to replace by a camera")
    path = tmp / "scenario2-camera.toml"
    path.write_text(re.sub(r"(?m)^altitude_m = .*\n", "", with_camera), encoding="utf-8")
    return path


def _plan_s(mission: Path, out: Path) -> float:
    """One ``ground-station plan`` as its own process: wall seconds."""
    cmd = [sys.executable, "-m", "uavcov.ground", "--log-level", "warning", "plan",
           str(mission), "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, timeout=TIMEOUT_S)
    return time.perf_counter() - t0


def bench_planning(runs: int, tmp: Path) -> tuple[dict[str, Any], Path, Path]:
    """Wall times with and without the camera, alternating; the last plan.json of each."""
    camera_file = camera_scenario(tmp)
    with_camera, plain = [], []
    for i in range(runs):
        with_camera.append(_plan_s(camera_file, tmp / f"camera{i}"))
        plain.append(_plan_s(SCENARIO_2, tmp / f"plain{i}"))
    camera_s, plain_s = statistics.median(with_camera), statistics.median(plain)
    report = {"scenario": "paper-scenario-2", "camera": PRESET, "gsd_cm": GSD_CM,
              "runs": runs, "camera_median_wall_s": camera_s, "plain_median_wall_s": plain_s,
              "camera_over_plain": camera_s / plain_s, "camera_runs_s": with_camera,
              "plain_runs_s": plain, "target_wall_s": TARGET_WALL_S}
    last = runs - 1
    return report, tmp / f"camera{last}" / "plan.json", tmp / f"plain{last}" / "plan.json"


def sim_items(mission: FlightMission) -> list[sim.MissionItem]:
    """The mission as the simulator stores it: home at seq 0, then each item's
    MISSION_ITEM_INT fields (:func:`wire_item`) read back as its MAVLink shell does."""
    items = [sim.MissionItem(seq=0, frame=0, command=sim.CMD_NAV_WAYPOINT,
                             x_lat_deg=mission.home_lat_deg, y_lon_deg=mission.home_lon_deg)]
    for seq, item in enumerate(mission.items, start=1):
        w = wire_item(item)
        scale = 1e-7 if w.command in LOCATED_COMMANDS else 1.0
        items.append(sim.MissionItem(seq=seq, frame=w.frame, command=w.command,
                                     param1=w.param1, param2=w.param2, param3=w.param3,
                                     param4=w.param4, x_lat_deg=w.x * scale,
                                     y_lon_deg=w.y * scale, z_m=w.z))
    return items


def fly(mission: FlightMission, rng: np.random.Generator) -> dict[str, Any]:
    """Fly ``mission`` in the vehicle model: the simulated seconds from the take-off
    item's completion to the start of the landing, and the photos taken."""
    config = sim.SimConfig(home_lat_deg=mission.home_lat_deg,
                           home_lon_deg=mission.home_lon_deg, home_alt_m=0.0,
                           speed_mps=mission.cruise_speed_mps)
    vehicle = sim.Vehicle(config, rng)
    vehicle.set_mission(sim_items(mission))
    while not vehicle.ready:
        vehicle.step(STEP_S)
    for refusal in (vehicle.set_mode(sim.Mode.GUIDED), vehicle.arm(),
                    vehicle.set_mode(sim.Mode.AUTO)):
        if refusal is not None:
            raise RuntimeError(f"UAV {mission.uav_id}: {refusal.text}")
    took_off_s: float | None = None
    photos = 0
    limit_s = vehicle.time_s + 4 * 3600.0
    while vehicle.time_s < limit_s:
        vehicle.step(STEP_S)
        for event in vehicle.drain_events():
            if event.kind == "reached" and event.seq == 1:
                took_off_s = vehicle.time_s
            photos += event.kind == "shot"
        if vehicle.landed_state is sim.LandedState.LANDING:
            if took_off_s is None:
                raise RuntimeError(f"UAV {mission.uav_id}: landing before the take-off")
            return {"flown_s": vehicle.time_s - took_off_s, "photos": photos}
    raise RuntimeError(f"UAV {mission.uav_id}: still flying after 4 simulated hours")


def bench_flights(plan_json: Path, seed: int) -> dict[str, Any]:
    """Every UAV of ``plan_json`` flown; estimate / flown, old estimate / flown."""
    doc = json.loads(plan_json.read_text(encoding="utf-8"))
    camera = doc["mission"].get("camera")
    hold_s = float(camera["hold_s"]) if camera is not None else 0.0
    rows = []
    for k, uav in enumerate(doc["uavs"]):
        mission = mission_from_plan(doc, uav["id"], str(plan_json))
        flown = fly(mission, np.random.default_rng([seed, k]))
        estimate = float(uav["estimated_flight_s"])
        old = float(uav["estimated_tour_m"]) / float(uav["speed_mps"]) + \
            hold_s * int(uav["poi_count"])
        rows.append({"uav": uav["id"], "pois": uav["poi_count"],
                     "tour_m": uav["estimated_tour_m"], "speed_mps": uav["speed_mps"],
                     "estimated_s": estimate, "flown_s": flown["flown_s"],
                     "ratio": estimate / flown["flown_s"], "old_estimate_s": old,
                     "old_ratio": old / flown["flown_s"], "photos": flown["photos"]})
    ratios = [r["ratio"] for r in rows]
    old_ratios = [r["old_ratio"] for r in rows]
    return {"hold_s": hold_s, "uavs": rows, "ratio_min": min(ratios), "ratio_max": max(ratios),
            "old_ratio_min": min(old_ratios), "old_ratio_max": max(old_ratios)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5,
                        help="plans per variant for the wall-time medians (5)")
    parser.add_argument("--seed", type=int, default=0, help="the simulator's seed (0)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as name:
        planning, camera_json, plain_json = bench_planning(args.runs, Path(name))
        flights = bench_flights(camera_json, args.seed)
        plain = bench_flights(plain_json, args.seed)
    report = {
        "benchmark": "camera_tour",
        "seed": args.seed,
        "planning": planning,
        "flights": {**flights, "target_tolerance": TARGET_TOLERANCE},
        "without_camera": plain,
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
