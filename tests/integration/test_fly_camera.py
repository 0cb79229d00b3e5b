"""End to end with a camera: ``uav-agent --id 1 fly`` flies a plan whose mission has a
``camera`` object on the built-in simulator (real processes, MAVLink 2 over loopback UDP,
speedup 50): a hold and a DO_DIGICAM_CONTROL at every PoI, the simulator's
CAMERA_FEEDBACK for each shot, one confirmed photo per PoI within 5 m; with
``--fault-drop-shots`` a lost shot is retaken, and a PoI whose retakes are all lost named.

The plan is made with ``ground-station plan`` (no camera table), then the ``camera``
object the planner writes is added to it, so the test does not depend on the planning
side's camera support.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from fleet_support import mission_toml

from uavcov.common.argv import option

pytest.importorskip("uavcov.onboard.sim.cli", reason="needs the built-in simulator")

RUN_TIMEOUT_S = 120
MISSION_TOML = mission_toml("fly-camera", seed=4, outer_m=(300.0, 240.0), base_m=(-30.0, -30.0),
                            footprint_m=70.0, pois=6, uavs=1, altitude_m=35.0,
                            origin=(-42.88, 147.33))
CAMERA = {"name": "test-cam", "sensor_width_mm": 13.2, "sensor_height_mm": 8.8,
          "focal_length_mm": 8.8, "image_width_px": 5472, "image_height_px": 3648,
          "altitude_m": 35.0, "gsd_cm": 0.96, "yaw_deg": 0.0, "hold_s": 2.0,
          "trigger": "digicam", "image_footprint_m": [52.5, 35.0], "footprint_m": [42.0, 28.0]}
PHOTO = re.compile(r"photo (\d+) at PoI (\d+) \((\d+\.\d) m from it\)")


def run(module: str, *args: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False)


def explain(r: subprocess.CompletedProcess[str]) -> str:
    return f"exit {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}"


@pytest.fixture(scope="module")
def plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("fly-camera")
    (folder / "mission.toml").write_text(MISSION_TOML, encoding="utf-8")
    r = run("uavcov.ground", "plan", "mission.toml", option("out", "out"), cwd=folder)
    assert r.returncode == 0, explain(r)
    doc: dict[str, Any] = json.loads((folder / "out" / "plan.json").read_text("utf-8"))
    doc["mission"]["camera"] = CAMERA
    path = folder / "plan-camera.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def tour(plan: Path) -> list[int]:
    doc: dict[str, Any] = json.loads(plan.read_text(encoding="utf-8"))
    return [int(i) for i in doc["uavs"][0]["tour"]["poi_ids"]]


def fly(plan: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return run("uavcov.onboard", option("id", 1), "fly", plan, option("speedup", 50),
               option("timeout", 90), *args, cwd=plan.parent)


def test_every_poi_gets_one_confirmed_photo_within_5_m(plan: Path) -> None:
    r = fly(plan)
    assert r.returncode == 0, explain(r)
    pois = tour(plan)
    photos = [(int(k), int(p), float(d)) for k, p, d in PHOTO.findall(r.stdout)]
    assert [p for _, p, _ in photos] == pois, explain(r)
    assert [k for k, _, _ in photos] == list(range(1, len(pois) + 1))
    assert max(d for _, _, d in photos) <= 5.0
    assert f"photos: {len(pois)}/{len(pois)} PoIs captured" in r.stdout
    assert "no confirmed photo" not in r.stdout
    assert f"{len(pois)}/{len(pois)} with a confirmed photo" in r.stdout


def test_a_dropped_shot_is_retaken_and_a_poi_past_its_retakes_is_named(plan: Path) -> None:
    # shot 2 (the 2nd PoI) is lost once: retaken as shot 3; shots 4, 5, 6 (the 3rd PoI
    # and its two retakes) are all lost: it is given up and named
    r = fly(plan, option("sim-arg", "--fault-drop-shots=2,4,5,6"))
    assert r.returncode == 0, explain(r)
    pois = tour(plan)
    retaken, missing = pois[1], pois[2]
    photos = [(int(k), int(p), float(d)) for k, p, d in PHOTO.findall(r.stdout)]
    assert [p for _, p, _ in photos] == [p for p in pois if p != missing], explain(r)
    assert max(d for _, _, d in photos) <= 5.0
    assert f"no photo confirmed at PoI {retaken} after 1 shot: retaking it" in r.stdout
    assert r.stdout.count(f"retaking the photo at PoI {retaken}:") == 1
    assert r.stdout.count(f"retaking the photo at PoI {missing}:") == 2
    assert (f"warning: no photo confirmed at PoI {missing} after 3 shots; flying on without "
            "it") in r.stdout
    # the retakes happen where the PoIs are: before the next PoI is visited
    out = r.stdout
    assert out.index(f"retaking the photo at PoI {retaken}") < \
        out.index(f"PoI 3/{len(pois)} visited")
    assert f"warning: no confirmed photo at PoI {missing}" in r.stdout
    assert f"photos: {len(pois) - 1}/{len(pois)} PoIs captured" in r.stdout
